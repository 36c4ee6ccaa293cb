"""Optional dependencies: the core runs without any extra, and a feature whose extra is missing
says which one to install (an ImportError from the API, one line and exit code 2 from the CLI)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import highway_crosswalk
from highway_crosswalk.cli import main
from highway_crosswalk.common import extras
from highway_crosswalk.common.extras import EXTRAS, MissingExtra, missing, require

ROOT = Path(__file__).resolve().parents[1]

#: What the core must run without. matplotlib is not here: highway-env 1.12 imports it itself;
#: nor filelock: the core's run-directory locks use it, and torch depends on it.
OPTIONAL = ("pettingzoo", "tensorboard", "optuna", "ray", "rl_zoo3")


def _block(monkeypatch: pytest.MonkeyPatch, *tops: str) -> None:
    """Make ``import top`` (and of its loaded submodules) fail as if it were not installed."""
    for name in list(sys.modules):
        if name.split(".")[0] in tops:
            monkeypatch.setitem(sys.modules, name, None)
    for top in tops:
        monkeypatch.setitem(sys.modules, top, None)


def _forget(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    """Drop already imported modules of ours, so that the next import runs them again."""
    for name in modules:
        monkeypatch.delitem(sys.modules, name, raising=False)


def test_require_returns_the_module() -> None:
    assert require("json", "plots", "figures") is json


def test_require_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "matplotlib")
    with pytest.raises(MissingExtra) as caught:
        require("matplotlib.pyplot", "plots", "figures")
    assert str(caught.value) == (
        "highway-crosswalk[plots] is needed for figures: pip install 'highway-crosswalk[plots]'"
    )
    assert isinstance(caught.value, ImportError)


def test_require_adds_the_alternative(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "tensorboard")
    with pytest.raises(MissingExtra, match=r"\[tensorboard\].*\(or pass --no-tensorboard\)$"):
        require("tensorboard", "tensorboard", "TensorBoard logs", "or pass --no-tensorboard")


def test_a_broken_installation_is_not_a_missing_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    def import_module(name: str):  # optuna installed, one of its own dependencies not
        raise ModuleNotFoundError("No module named 'sqlalchemy'", name="sqlalchemy")

    monkeypatch.setattr(extras.importlib, "import_module", import_module)
    with pytest.raises(ModuleNotFoundError) as caught:
        require("optuna", "tune", "the hyperparameter search")
    assert not isinstance(caught.value, MissingExtra)
    assert caught.value.name == "sqlalchemy"


def test_missing_rejects_an_unknown_extra() -> None:
    with pytest.raises(ValueError, match="Unknown extra 'plot'"):
        missing("plot", "figures")


def test_every_extra_is_declared_in_pyproject() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = project["optional-dependencies"]
    core = " ".join(project["dependencies"])
    for extra, modules in EXTRAS.items():
        requirements = " ".join(declared[extra]).replace("-", "_")
        for module in modules:
            assert module in requirements, (extra, module)
            assert module not in core.replace("-", "_"), f"{module} is an extra, not the core"
    assert set(declared["all"][0].partition("[")[2].rstrip("]").split(",")) == (
        set(EXTRAS) - {"zoo"}  # rl-zoo3 would downgrade pillow
    )


def test_parallel_env_without_pettingzoo(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "pettingzoo")
    with pytest.raises(MissingExtra, match=r"highway-crosswalk\[marl\]"):
        highway_crosswalk.parallel_env()


#: A training of one episode, quick: no final evaluation, a tiny network.
_ONE_EPISODE = {"episodes": 1, "eval_episodes": 0, "net_arch": [8], "progress": False}


def _block_tensorboard(monkeypatch: pytest.MonkeyPatch) -> None:
    """:func:`_block` TensorBoard, with SB3's logger imported first: imported while TensorBoard
    is blocked, it would remember it as missing for the rest of the test session."""
    import stable_baselines3.common.logger  # noqa: F401

    _block(monkeypatch, "tensorboard")


def test_train_without_tensorboard_logs_csv_with_one_notice(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The core trains by default: without TensorBoard, CSV logs and one notice on stderr;
    an explicit ``tensorboard=True`` without it is still refused before anything is written."""
    from highway_crosswalk.training.single import NO_TENSORBOARD_NOTICE, train

    _block_tensorboard(monkeypatch)
    with pytest.raises(MissingExtra, match=r"\[tensorboard\].*tensorboard=False"):
        train("1", 0.0, out=tmp_path / "refused", tensorboard=True, **_ONE_EPISODE)
    assert not (tmp_path / "refused").exists()
    capsys.readouterr()
    result = train("1", 0.0, out=tmp_path / "run", **_ONE_EPISODE)
    assert result.episodes == 1
    assert capsys.readouterr().err.splitlines() == [NO_TENSORBOARD_NOTICE]
    assert (tmp_path / "run" / "av_log.csv").is_file()
    assert not (tmp_path / "run" / "tensorboard").exists()


def test_train_with_tensorboard_installed_logs_it_by_default(tmp_path: Path, capsys) -> None:
    pytest.importorskip("tensorboard")
    from highway_crosswalk.training.single import NO_TENSORBOARD_NOTICE, train

    train("1", 0.0, out=tmp_path / "run", **_ONE_EPISODE)
    assert NO_TENSORBOARD_NOTICE not in capsys.readouterr().err
    assert list((tmp_path / "run" / "tensorboard" / "av").glob("events.out.tfevents.*"))


def test_cli_train_without_tensorboard_trains_with_csv_logs(monkeypatch, tmp_path, capsys) -> None:
    from highway_crosswalk.training.single import NO_TENSORBOARD_NOTICE

    _block_tensorboard(monkeypatch)
    code = main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "0", "--episodes", "1",
                 "--eval-episodes", "0", "--net-arch", "8", "--out", str(tmp_path / "run"),
                 "--no-progress"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0, err
    assert err.splitlines() == [NO_TENSORBOARD_NOTICE]
    assert "highway-crosswalk[tensorboard]" in err
    run = tmp_path / "run"
    assert (run / "av.zip").is_file() and not (run / "tensorboard").exists()
    # --no-tensorboard: no logs and no notice
    code = main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "0", "--episodes", "1",
                 "--eval-episodes", "0", "--net-arch", "8", "--out", str(tmp_path / "quiet"),
                 "--no-progress", "--no-tensorboard"])  # fmt: skip
    assert code == 0 and capsys.readouterr().err == ""


def test_cli_tune_without_optuna(monkeypatch, capsys) -> None:
    _block(monkeypatch, "optuna")
    _forget(monkeypatch, "highway_crosswalk.experiments.search_space")
    assert main(["tune", "--print-space"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "highway-crosswalk tune: error: highway-crosswalk[tune] is needed for the hyperparameter "
        "search (highway-crosswalk tune): pip install 'highway-crosswalk[tune]'\n"
    )


def test_sweep_ray_backend_without_ray(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from highway_crosswalk.experiments.sweep import run_sweep

    _block(monkeypatch, "ray")
    with pytest.raises(MissingExtra, match=r"highway-crosswalk\[ray\]"):
        run_sweep([], tmp_path / "sweep", backend="ray", progress=False)
    assert not (tmp_path / "sweep").exists()


def test_figures_without_matplotlib(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "matplotlib")
    _forget(monkeypatch, "highway_crosswalk.experiments.plotting")
    with pytest.raises(MissingExtra, match=r"highway-crosswalk\[plots\] is needed for figures"):
        import highway_crosswalk.experiments.plotting  # noqa: F401


#: Run in a fresh interpreter whose imports of OPTIONAL fail, as in a core-only install.
_CORE_ONLY = """
import importlib.abc, json, sys

BLOCKED = set(sys.argv[1].split(","))
attempted = set()

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            attempted.add(name.split(".")[0])
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())

import gymnasium
import highway_crosswalk
from highway_crosswalk.cli import build_parser
from highway_crosswalk.common.extras import MissingExtra

env = gymnasium.make("crosswalk-v0")
obs, info = env.reset(seed=0)
steps, done = 0, False
while not done:
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    steps, done = steps + 1, terminated or truncated
env.close()
build_parser()
result = highway_crosswalk.train("1", 0.0, episodes=2, out=sys.argv[2], progress=False,
                                 eval_episodes=0)  # TensorBoard left out: not installed
try:
    highway_crosswalk.parallel_env()
    marl = "no error"
except MissingExtra as error:
    marl = str(error)
print(json.dumps({"steps": steps, "episodes": result.episodes, "marl": marl,
                  "loaded": sorted(BLOCKED & {m.split(".")[0] for m in sys.modules})}))
"""


@pytest.mark.slow
def test_the_core_runs_without_any_extra(tmp_path: Path) -> None:
    env = {**os.environ, "SDL_VIDEODRIVER": os.environ.get("SDL_VIDEODRIVER", "offscreen")}
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_CORE_ONLY), ",".join(OPTIONAL),
         str(tmp_path / "run")],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["steps"] > 0 and report["episodes"] == 2
    assert report["marl"].startswith("highway-crosswalk[marl] is needed for")
    assert report["loaded"] == []
    assert (tmp_path / "run" / "av.zip").is_file()
