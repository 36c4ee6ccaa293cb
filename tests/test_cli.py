"""The ``highway-crosswalk`` command line: evaluate (JSON and table), errors, version, demo."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from highway_crosswalk import __version__
from highway_crosswalk.cli import build_parser, main

REQUIRED_KEYS = {
    "episodes",
    "collisions",
    "collision_rate",
    "timeout_rate",
    "av_duration_mean",
    "ped_duration_mean",
}


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": os.environ.get("SDL_VIDEODRIVER", "offscreen")}
    return subprocess.run(
        [sys.executable, "-m", "highway_crosswalk.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


def test_evaluate_json_subprocess() -> None:
    proc = _run_cli(
        "evaluate", "--setting", "X", "--ped-noise", "0.1", "--episodes", "50", "--json"
    )
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    data = json.loads(last)
    assert REQUIRED_KEYS <= set(data)
    assert data["episodes"] == 50
    assert 0.0 <= data["collision_rate"] <= 1.0 and 0.0 <= data["timeout_rate"] <= 1.0
    assert data["collision_rate"] == data["collisions"] / 50
    assert data["ped_noise"] == 0.1 and data["av_noise"] == 0.05 and data["setting"] == "X"
    assert "50/50" in proc.stderr  # the progress bar goes to stderr, not stdout


def test_evaluate_error_subprocess_is_one_line_without_traceback() -> None:
    proc = _run_cli("evaluate", "--setting", "1", "--ped-noise", "0.1", "--episodes", "5")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "av" in lines[0]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_evaluate_json_matches_function(capsys) -> None:
    from highway_crosswalk.evaluation.evaluator import evaluate

    assert (
        main(
            [
                "evaluate",
                "--setting",
                "x",
                "--ped-noise",
                "0.3",
                "--episodes",
                "40",
                "--seed",
                "2",
                "--json",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    direct = evaluate("X", ped_noise=0.3, episodes=40, seed=2, progress=False).to_dict()
    for key in REQUIRED_KEYS | {"seed", "setting"}:
        assert data[key] == direct[key]


def test_evaluate_no_progress_prints_no_bar(capsys) -> None:
    """``--no-progress``, as ``train`` and ``video`` have it: the same result, no tqdm bar."""
    argv = ["evaluate", "--setting", "X", "--ped-noise", "0.1", "--episodes", "20", "--json"]
    assert main(argv) == 0
    with_bar = capsys.readouterr()
    assert "20/20" in with_bar.err
    assert main([*argv, "--no-progress"]) == 0
    without = capsys.readouterr()
    assert "20/20" not in without.err and "it/s" not in without.err
    first, second = (json.loads(c.out.strip().splitlines()[-1]) for c in (with_bar, without))
    assert {k: first[k] for k in REQUIRED_KEYS} == {k: second[k] for k in REQUIRED_KEYS}


def test_evaluate_table_prints_every_metric(capsys) -> None:
    assert main(["evaluate", "--setting", "X", "--ped-noise", "0.2", "--episodes", "30"]) == 0
    out = capsys.readouterr().out
    for key in REQUIRED_KEYS:
        assert key in out
    assert "setting X" in out and "alpha_ped=0.2" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["evaluate", "--setting", "X", "--ped-noise", "-0.1"], "--ped-noise"),
        (["evaluate", "--setting", "X", "--ped-noise", "0.1", "--av-noise", "-1"], "--av-noise"),
        (["evaluate", "--setting", "X", "--ped-noise", "abc"], "--ped-noise"),
        (["evaluate", "--setting", "3", "--ped-noise", "0.1"], "--setting"),
        (["evaluate", "--ped-noise", "0.1"], "--setting"),
        (["evaluate", "--setting", "X", "--ped-noise", "0.1", "--episodes", "0"], "--episodes"),
        (["evaluate", "--setting", "1", "--ped-noise", "0.1"], "--av-model"),
        (
            ["evaluate", "--setting", "2", "--ped-noise", "0.1", "--av-model", "nowhere.zip"],
            "nowhere.zip",
        ),
        (["evaluate", "--setting", "X", "--ped-noise", "0.1", "--av-model", "m.zip"], "must not"),
        (["sweep", "--out", "o", "--seeds", "5-3"], "A <= B"),
        (["sweep", "--out", "o", "--seeds", "0"], "--seeds"),
        (["sweep", "--out", "o", "--seeds", "a-b"], "--seeds"),
        (["no-such-command"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv: list[str], fragment: str) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "error" in lines[0] and fragment in lines[0]
    assert captured.out == ""


def test_unloadable_model_file_exits_2(tmp_path, capsys) -> None:
    bad = tmp_path / "av.zip"
    bad.write_bytes(b"not a model")
    assert main(["evaluate", "--setting", "1", "--ped-noise", "0.1", "--av-model", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0] and "av.zip" in err[0]


def test_version(capsys) -> None:
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out


def test_subcommands_are_registered() -> None:
    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert {"evaluate", "demo"} <= set(choices)


def test_sweep_seeds_take_a_count_or_an_inclusive_range() -> None:
    parser = build_parser()
    assert parser.parse_args(["sweep", "--out", "o", "--seeds", "3"]).seeds == 3
    assert parser.parse_args(["sweep", "--out", "o", "--seeds", "100-103"]).seeds == [
        100,
        101,
        102,
        103,
    ]
    from highway_crosswalk.experiments.specs import make_specs

    specs = make_specs(["1"], [0.1], [100, 101, 102, 103])
    assert [spec.seed for spec in specs] == [100, 101, 102, 103]


def test_output_paths_the_system_refuses_are_one_line_errors(tmp_path, capsys) -> None:
    taken = tmp_path / "a-file"
    taken.write_text("not a directory")
    code = main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "0",
                 "--out", str(taken), "--episodes", "2"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "File exists" in err[0] and str(taken) in err[0]


@pytest.mark.slow
def test_train_ctrl_c_is_one_line_and_resume_continues(tmp_path) -> None:
    """A real SIGINT to `train`: exit 130 with one line naming --resume, a checkpoint
    (RUN/checkpoint.pt), and the same command with --resume finishes the run (with other
    options it is refused: a checkpoint resumes only the run it was written for)."""
    import signal
    import time

    out = tmp_path / "run"
    command = [sys.executable, "-m", "highway_crosswalk.cli", "train", "--setting", "1",
               "--ped-noise", "0", "--seed", "0", "--episodes", "200", "--out", str(out),
               "--no-progress", "--no-tensorboard", "--eval-episodes", "0",
               "--select", "final"]  # fmt: skip
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    log = out / "av_log.csv"
    deadline = time.monotonic() + 120
    while not (log.is_file() and len(log.read_text().splitlines()) > 5):
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--resume" in lines[0]
    assert (out / "checkpoint.pt").is_file()
    logged = len(log.read_text().splitlines()) - 1
    assert 5 < logged < 200
    other = [*command[: command.index("200")], "201", *command[command.index("200") + 1 :]]
    refused = subprocess.run([*other, "--resume"], capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "episodes differ" in refused.stderr, refused.stderr
    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert len(log.read_text().splitlines()) - 1 == 200
    assert not (out / "checkpoint.pt").exists()  # deleted once the run has finished


@pytest.mark.parametrize("raised, code, words", [
    (KeyboardInterrupt(), 130, "interrupted"),
    (ZeroDivisionError("a bug"), 1, "unexpected error: ZeroDivisionError: a bug (traceback: "),
])  # fmt: skip
def test_interrupts_and_bugs_end_with_one_line(monkeypatch, capsys, raised, code, words) -> None:
    from highway_crosswalk.cli import evaluate as evaluate_command

    def boom(args):
        raise raised

    monkeypatch.setattr(evaluate_command, "run", boom)
    assert main(["evaluate", "--setting", "X", "--ped-noise", "0"]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    if code == 1:  # the whole traceback is in the file named
        log = err[0].rsplit("(traceback: ", 1)[1].rstrip(")")
        assert "ZeroDivisionError: a bug" in open(log, encoding="utf-8").read()


def test_report_into_a_directory_is_one_line_naming_it_and_leaves_no_temporary_file(
    tmp_path, capsys
) -> None:
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    sweep, page = tmp_path / "sweep", tmp_path / "page"
    specs = make_specs(["X"], [0.0], 1, {"eval_episodes": 2})
    run_sweep(specs, sweep, workers=1, progress=False)
    page.mkdir()
    assert main(["report", str(sweep), "--out", str(page)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Is a directory" in err[0] and repr(str(page)) in err[0], err
    assert not list(tmp_path.glob(".*.tmp")) and not list(page.iterdir())


def test_exploration_zeta_none_on_the_command_line_turns_holding_off(tmp_path, capsys) -> None:
    """The default holds random actions (exploration_zeta 2); `--exploration-zeta none` gives
    the paper's per-decision epsilon-greedy, recorded as None; a bad value is a usage error."""
    import argparse

    from highway_crosswalk.agents import hyperparams as hp
    from highway_crosswalk.training.option_flags import add_flags, options_from_args
    from highway_crosswalk.training.options import resolve_options

    parser = argparse.ArgumentParser()
    add_flags(parser)
    assert hp.DEFAULTS["exploration_zeta"] == 2.0
    assert options_from_args(parser.parse_args([])) == resolve_options()
    off = options_from_args(parser.parse_args(["--exploration-zeta", "none"]))
    assert off == {**resolve_options(), "exploration_zeta": None}
    zeta = options_from_args(parser.parse_args(["--exploration-zeta", "1.5"]))
    assert zeta["exploration_zeta"] == 1.5
    for bad in ("1", "often"):  # (checked by the flag's type: argparse's usage error)
        with pytest.raises(SystemExit):
            parser.parse_args(["--exploration-zeta", bad])
    assert "argument --exploration-zeta: exploration_zeta must be" in capsys.readouterr().err
    out = tmp_path / "run"
    assert main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "0", "--episodes", "2",
                 "--eval-episodes", "0", "--no-progress", "--no-tensorboard", "--select", "final",
                 "--exploration-zeta", "none", "--out", str(out)]) == 0  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    assert config["hyperparameters"]["exploration_zeta"] is None
    assert config["hyperparameters"]["exploration_final_eps"] == hp.EXPLORATION_FINAL_EPS
