"""rl-zoo3: the shipped hyperparameter file matches the project's defaults, and (slow, where
rl-zoo3 is installed) ``python -m rl_zoo3.train`` trains and evaluates crosswalk-v0 with it."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from highway_crosswalk import ENV_IDS
from highway_crosswalk.agents import zoo
from highway_crosswalk.agents.hyperparams import DEFAULTS
from highway_crosswalk.envs.settings import PAPER_TRAIN_EPISODES

yaml = pytest.importorskip("yaml")  # the docs toolchain and rl-zoo3 both bring PyYAML

#: The file's keys that are rl-zoo3's or SB3's own, not a CrosswalkDQN argument of that name.
ZOO_ONLY = {"n_timesteps", "policy", "policy_kwargs", "exploration_fraction"}


@pytest.fixture(scope="module")
def zoo_params() -> dict:
    params = zoo.load_hyperparams()
    assert list(params) == ["crosswalk-v0"]
    assert ENV_IDS["crosswalk-v0"] == "av"  # the AV learns; the pedestrian is the TTC rule
    return params["crosswalk-v0"]


def test_the_file_matches_the_project_defaults(zoo_params: dict) -> None:
    shared = set(zoo_params) - ZOO_ONLY
    for name in shared:
        assert zoo_params[name] == DEFAULTS[name], name
        assert type(zoo_params[name]) is type(DEFAULTS[name]), name  # 1.0, not 1
    assert eval(zoo_params["policy_kwargs"]) == {"net_arch": list(DEFAULTS["net_arch"])}
    # epsilon reaches its floor at epsilon_decay_end of the paper's episodes; SB3 counts steps
    assert zoo_params["exploration_fraction"] == DEFAULTS["epsilon_decay_end"] / (
        PAPER_TRAIN_EPISODES
    )
    # SB3's DQN loss is smooth_l1_loss: a Huber loss with delta 1
    assert DEFAULTS["huber_delta"] == 1.0
    mapped = {"net_arch", "epsilon_decay_end", "huber_delta"}
    accounted = shared | mapped | set(zoo.NOT_IN_PLAIN_DQN)
    assert accounted == set(DEFAULTS), "every default is in the file or said to be missing"
    assert not shared & set(zoo.NOT_IN_PLAIN_DQN)


def test_the_file_holds_only_what_plain_dqn_takes(zoo_params: dict) -> None:
    from stable_baselines3 import DQN

    accepted = set(inspect.signature(DQN.__init__).parameters)
    assert set(zoo_params) - {"n_timesteps"} <= accepted
    assert zoo_params["policy"] == "MlpPolicy"


def test_rl_zoo3_reads_the_module_too() -> None:
    assert zoo.hyperparams == zoo.load_hyperparams()  # -conf highway_crosswalk.agents.zoo
    assert zoo.HYPERPARAMS_FILE.is_file()


@pytest.mark.slow
def test_rl_zoo3_trains_and_evaluates(tmp_path: Path) -> None:
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is not installed (the zoo extra)")
    import numpy as np
    from stable_baselines3 import DQN

    command = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "dqn", "--env", "crosswalk-v0",
        "--gym-packages", "highway_crosswalk", "-conf", str(zoo.HYPERPARAMS_FILE),
        "-n", "1000", "--eval-freq", "500", "--eval-episodes", "2", "--seed", "0",
        "-f", str(tmp_path / "logs"), "-params", "learning_starts:100",
    ]  # fmt: skip
    env = {**os.environ, "SDL_VIDEODRIVER": os.environ.get("SDL_VIDEODRIVER", "offscreen")}
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    run = tmp_path / "logs" / "dqn" / "crosswalk-v0_1"
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [500, 1000]
    assert evaluations["results"].shape == (2, 2)
    with warnings.catch_warnings():  # SB3 2.9 warns on loading an n-step model: n_steps is
        warnings.simplefilter("ignore", UserWarning)  # in the saved buffer's kwargs already
        model = DQN.load(run / "crosswalk-v0.zip", device="cpu")
    assert model.gamma == DEFAULTS["gamma"]
    assert model.replay_buffer_kwargs == {"n_steps": DEFAULTS["n_steps"], "gamma": model.gamma}
    assert model.batch_size == DEFAULTS["batch_size"]
    assert model.target_update_interval == DEFAULTS["target_update_interval"]
    assert model.exploration_final_eps == DEFAULTS["exploration_final_eps"]
    layers = [m.out_features for m in model.q_net.q_net if hasattr(m, "out_features")]
    assert layers == [*DEFAULTS["net_arch"], 6]  # six accelerations
