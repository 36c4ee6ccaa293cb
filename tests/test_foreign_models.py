"""Zips of other SB3 algorithms (PPO, A2C, DQN, sb3-contrib's) load as a policy with
``trust=True`` / ``--trust-model``, by the algorithm read from the zip's ``data``, and are
refused without it (highway_crosswalk.agents.algorithms)."""

from __future__ import annotations

import base64
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.algorithms import ALGORITHMS, PROJECT, load_trusted, saved_by
from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.agents.safe_load import read_data
from highway_crosswalk.cli import main

AV_ENV = "highway_crosswalk:crosswalk-v0"
PEDESTRIAN_ENV = "highway_crosswalk:crosswalk-pedestrian-v0"
OBS = np.random.default_rng(0).normal(size=(64, 10)).astype(np.float32)
#: Small settings of each algorithm, so that a model is made (and trained) quickly.
SMALL: dict[type[BaseAlgorithm], dict[str, Any]] = {
    PPO: {"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    A2C: {"n_steps": 64},
    DQN: {"learning_starts": 100, "buffer_size": 1000},
}


class SubclassedPolicy(ActorCriticPolicy):
    """A user's own policy class: a name the algorithm table does not know."""


def _saved(tmp_path: Path, cls: type[BaseAlgorithm], env_id: str = AV_ENV, **kwargs: Any) -> Path:
    """An untrained ``cls`` model of ``env_id`` saved in ``tmp_path``."""
    model = cls(kwargs.pop("policy", "MlpPolicy"), gym.make(env_id), seed=0, device="cpu",
                **{**SMALL.get(cls, {}), **kwargs})  # fmt: skip
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / f"{cls.__name__}.zip"
    model.save(path)
    return path


def _global_pickle(module: str, name: str) -> dict[str, str]:
    """A ``data`` entry whose pickle names the global ``module.name`` (never imported here)."""
    pickled = f"c{module}\n{name}\n.".encode()
    return {":type:": "<class 'abc.ABCMeta'>", ":serialized:": base64.b64encode(pickled).decode()}


# ----------------------------------------------------------------- which algorithm saved it


@pytest.mark.parametrize("algorithm", ALGORITHMS, ids=lambda a: a.name)
def test_the_table_tells_each_algorithm_by_its_policy_class_and_markers(algorithm) -> None:
    data = {"policy_class": _global_pickle(algorithm.policy_module, "MlpPolicy")}
    data.update({key: 0.2 for key in algorithm.markers})
    assert saved_by(data) is algorithm


def test_an_unknown_or_unreadable_policy_class_names_no_algorithm() -> None:
    assert saved_by({"policy_class": _global_pickle("pathlib", "Path")}) is None
    assert saved_by({"policy_class": {":serialized:": "not base64!"}}) is None
    assert saved_by({}) is None


def test_real_zips_name_their_algorithm(tmp_path: Path) -> None:
    for cls in (PPO, A2C, DQN):
        algorithm = saved_by(read_data(_saved(tmp_path, cls)))
        assert algorithm is not None and algorithm.name == cls.__name__
    assert saved_by(read_data(pretrained_path("setting-1_ped-0.0") / "av.zip")) is PROJECT


def test_a_refused_or_missing_algorithm_says_why(tmp_path: Path) -> None:
    recurrent = next(a for a in ALGORITHMS if a.name == "RecurrentPPO")
    data = {"policy_class": _global_pickle(recurrent.policy_module, recurrent.policy_base)}
    with pytest.raises(ValueError, match="RecurrentPPO, which does not load: its LSTM state"):
        load_trusted(tmp_path / "unused.zip", data)
    with pytest.raises(ValueError, match=r"policy class pathlib\.Path is of no .* \(CrosswalkDQN"):
        load_trusted(tmp_path / "unused.zip", {"policy_class": _global_pickle("pathlib", "Path")})


# ----------------------------------------------------------------- loading


@pytest.mark.parametrize("cls", [PPO, A2C, DQN], ids=lambda c: c.__name__)
def test_trust_loads_a_zip_with_the_algorithm_that_saved_it(tmp_path: Path, cls) -> None:
    path = _saved(tmp_path, cls)
    model = load_agent(path, agent="av", trust=True)
    assert type(model) is cls
    np.testing.assert_array_equal(
        model.predict(OBS, deterministic=True)[0],
        cls.load(path, device="cpu").predict(OBS, deterministic=True)[0],
    )


def test_trust_loads_sb3_contribs_qrdqn(tmp_path: Path) -> None:
    sb3_contrib = pytest.importorskip("sb3_contrib")
    path = _saved(tmp_path, sb3_contrib.QRDQN, learning_starts=100, buffer_size=1000)
    assert type(load_agent(path, agent="av", trust=True)) is sb3_contrib.QRDQN


def test_a_policy_subclass_loads_by_its_algorithms_data_keys(tmp_path: Path) -> None:
    path = _saved(tmp_path, PPO, policy=SubclassedPolicy)
    assert saved_by(read_data(path)) is None  # the tests' module is in no table
    model = load_agent(path, agent="av", trust=True)
    assert type(model) is PPO and type(model.policy) is SubclassedPolicy

    # read from the keys each algorithm saves, nothing unpickled
    from highway_crosswalk.agents.algorithms import _by_data_keys

    for cls in (PPO, A2C, DQN):
        data = read_data(_saved(tmp_path / cls.__name__, cls))
        assert _by_data_keys(data).name == cls.__name__


def test_without_trust_a_foreign_zip_is_refused_saying_to_pass_trust(tmp_path: Path) -> None:
    for cls in (PPO, A2C, DQN):
        path = _saved(tmp_path, cls)
        with pytest.raises(
            ValueError, match=rf"{cls.__name__}\.zip' was saved by stable-baselines3's "
            rf"{cls.__name__}, not by this project.*pass trust=True \(--trust-model\)"
        ):  # fmt: skip
            load_agent(path, agent="av")


def test_the_command_line_refuses_it_without_trust_model(tmp_path: Path, capsys) -> None:
    path = _saved(tmp_path, PPO)
    args = ["evaluate", "--setting", "1", "--ped-noise", "0.1", "--av-model", str(path)]
    assert main([*args, "--episodes", "2"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1
    assert "stable-baselines3's PPO" in error and "--trust-model" in error


def test_the_agents_spaces_are_still_checked(tmp_path: Path) -> None:
    pedestrian = _saved(tmp_path / "ped", PPO, PEDESTRIAN_ENV)
    with pytest.raises(ValueError, match=r"model of the pedestrian \(2 actions\).*6 actions"):
        load_agent(pedestrian, agent="av", trust=True)
    assert load_agent(pedestrian, agent="pedestrian", trust=True).action_space.n == 2
    with pytest.raises(ValueError, match=r"model of the av \(6 actions\).*2 actions"):
        load_agent(_saved(tmp_path / "av", A2C), agent="pedestrian", trust=True)
    with pytest.raises(ValueError, match=r"observing Box.*\(4,\).*another environment"):
        load_agent(
            _saved(tmp_path / "cartpole", PPO, "CartPole-v1"), agent="pedestrian", trust=True
        )
    with pytest.raises(ValueError, match=r"acting in Box.*not in discrete actions"):
        load_agent(_saved(tmp_path / "pendulum", PPO, "Pendulum-v1"), agent="av", trust=True)


def test_a_damaged_zip_says_what_failed(tmp_path: Path) -> None:
    path = _saved(tmp_path, PPO)
    damaged = tmp_path / "damaged.zip"

    with zipfile.ZipFile(path) as source, zipfile.ZipFile(damaged, "w") as target:
        for name in source.namelist():
            if name != "policy.pth":
                target.writestr(name, source.read(name))
    with pytest.raises(ValueError, match=r"damaged\.zip' did not load \(PPO\.load failed"):
        load_agent(damaged, agent="av", trust=True)


# ----------------------------------------------------------------- trained, from the command line


@pytest.mark.slow
@pytest.mark.parametrize("cls", [PPO, A2C], ids=lambda c: c.__name__)
def test_a_trained_foreign_model_evaluates_with_trust_model(tmp_path: Path, capsys, cls) -> None:
    model = cls("MlpPolicy", gym.make(AV_ENV), seed=0, device="cpu", **SMALL[cls])
    model.learn(total_timesteps=2000)
    path = tmp_path / f"{cls.__name__}.zip"
    model.save(path)
    args = ["evaluate", "--setting", "1", "--ped-noise", "0.1", "--av-model", str(path)]
    assert main([*args, "--trust-model", "--episodes", "20", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "setting 1  alpha_ped=0.1" in out
    assert "episodes           20" in out and "collision_rate" in out
