"""Loading a model zip never unpickles: project zips are rebuilt, anything else is refused,
``trust=True`` / ``--trust-model`` load the SB3 way (highway_crosswalk.agents.safe_load)."""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import subprocess
import sys
import zipfile
from collections import deque
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.pretrained import list_pretrained, pretrained_path
from highway_crosswalk.agents.static_pickle import Ref, UnsafePickleError, rebuild, scan
from highway_crosswalk.cli import main

PRETRAINED_MODELS = [
    (name, agent)
    for name in list_pretrained()
    for agent in ("av", "pedestrian")
    if (pretrained_path(name) / f"{agent}.zip").is_file()
]
PROJECT_ZIP = pretrained_path("setting-1_ped-0.0") / "av.zip"
OBS = np.random.default_rng(0).normal(size=(256, 10)).astype(np.float32)


class Payload:
    """Unpickling it writes ``marker``: what a crafted zip could do instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return exec, (f"open({str(self.marker)!r}, 'w').write('payload ran')",)


def _rewrite(source: Path, target: Path, edit_data: Any = None, files: dict | None = None) -> Path:
    """A copy of the zip ``source`` with its data JSON edited and members replaced."""
    with zipfile.ZipFile(source) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    if edit_data is not None:
        data = json.loads(members["data"])
        edit_data(data)
        members["data"] = json.dumps(data, indent=4).encode()
    members.update(files or {})
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    return target


def _pickled(obj: object) -> dict[str, str]:
    return {
        ":type:": str(type(obj)),
        ":serialized:": base64.b64encode(cloudpickle.dumps(obj)).decode(),
    }


def _crafted(tmp_path: Path, key: str = "payload") -> tuple[Path, Path]:
    """A real project zip plus a pickled ``key`` that writes a marker file when unpickled."""
    marker = tmp_path / "marker.txt"

    def add(data: dict) -> None:
        data[key] = _pickled(Payload(marker))

    return _rewrite(PROJECT_ZIP, tmp_path / "crafted.zip", add), marker


def _forbidden(*args: object, **kwargs: object) -> None:
    raise AssertionError("something was unpickled")


def _load_safely(monkeypatch: pytest.MonkeyPatch, path: Path, agent: str) -> CrosswalkDQN:
    """``load_agent(path, agent)``, failing if anything calls (cloud)pickle's loads."""
    with monkeypatch.context() as patch:
        for module in (cloudpickle, pickle):
            patch.setattr(module, "loads", _forbidden)
        return load_agent(path, agent=agent)


def _assert_same_model(safe: CrosswalkDQN, trusted: CrosswalkDQN) -> None:
    """The safely loaded model is the one SB3's unpickling gives."""
    obs = th.as_tensor(OBS)
    with th.no_grad():
        assert th.equal(safe.q_net(obs), trusted.q_net(obs))
        assert th.equal(safe.q_net_target(obs), trusted.q_net_target(obs))
    assert type(safe.policy) is type(trusted.policy)
    assert type(safe.replay_buffer) is type(trusted.replay_buffer)
    assert safe.observation_space == trusted.observation_space
    assert safe.action_space == trusted.action_space
    for a, b in [
        (safe.exploration_rng, trusted.exploration_rng),
        (safe.action_space.np_random, trusted.action_space.np_random),
    ]:
        assert a.bit_generator.state == b.bit_generator.state
        assert a.bit_generator.seed_seq.state == b.bit_generator.seed_seq.state
    assert safe.train_freq == trusted.train_freq
    assert safe.epsilon_schedule == trusted.epsilon_schedule
    np.testing.assert_array_equal(safe.random_action_p, trusted.random_action_p)
    assert [safe.lr_schedule(p) for p in (1.0, 0.3)] == [trusted.lr_schedule(p) for p in (1.0, 0.3)]
    assert safe.exploration_schedule(0.05) == trusted.exploration_schedule(0.05)
    for name in ("agent", "seed", "num_timesteps", "_episode_num", "_n_updates", "gamma"):
        assert getattr(safe, name) == getattr(trusted, name), name
    assert set(safe.__dict__) == set(trusted.__dict__)
    # The same greedy and exploring actions from here on.
    np.testing.assert_array_equal(
        safe.predict(OBS, deterministic=True)[0], trusted.predict(OBS, deterministic=True)[0]
    )
    np.testing.assert_array_equal(safe.predict(OBS)[0], trusted.predict(OBS)[0])


# ----------------------------------------------------------------- refused without running


def test_a_crafted_zip_is_refused_without_running_its_payload(tmp_path: Path) -> None:
    crafted, marker = _crafted(tmp_path)
    with pytest.raises(ValueError) as error:
        load_agent(crafted, agent="av")
    message = str(error.value)
    assert "crafted.zip" in message and "'payload' (pickled)" in message
    assert "trust=True" in message
    assert "\n" not in message
    assert not marker.exists()


def test_crosswalk_dqn_load_itself_refuses_it_from_a_path_or_an_open_file(tmp_path: Path) -> None:
    crafted, marker = _crafted(tmp_path)
    with pytest.raises(ValueError, match=r"crafted\.zip.*'payload' \(pickled\).*trust=True"):
        CrosswalkDQN.load(crafted.with_suffix(""))  # SB3's missing '.zip' suffix resolved too
    with open(crafted, "rb") as file, pytest.raises(ValueError, match=r"crafted\.zip.*'payload'"):
        CrosswalkDQN.load(file)
    with pytest.raises(ValueError, match=r"<model file>.*'payload'"):
        CrosswalkDQN.load(io.BytesIO(crafted.read_bytes()))
    assert not marker.exists()


def test_an_open_project_zip_loads_safely(monkeypatch: pytest.MonkeyPatch) -> None:
    file = io.BytesIO(PROJECT_ZIP.read_bytes())  # the safe reading rewinds it for SB3's
    with monkeypatch.context() as patch:
        for module in (cloudpickle, pickle):
            patch.setattr(module, "loads", _forbidden)
        safe = CrosswalkDQN.load(file, device="cpu")
    _assert_same_model(safe, CrosswalkDQN.load(PROJECT_ZIP, device="cpu", trust=True))


def test_a_replay_buffer_loads_only_when_trusted(tmp_path: Path) -> None:
    model = CrosswalkDQN.load(PROJECT_ZIP, device="cpu")
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)
    with pytest.raises(ValueError, match=r"buffer\.pkl.*pickle.*trust=True"):
        model.load_replay_buffer(path)
    model.load_replay_buffer(path, trust=True)
    assert model.replay_buffer is not None


def test_the_command_line_refuses_it_in_one_line(tmp_path: Path) -> None:
    crafted, marker = _crafted(tmp_path)
    env = {**os.environ, "SDL_VIDEODRIVER": os.environ.get("SDL_VIDEODRIVER", "offscreen")}
    proc = subprocess.run(
        [sys.executable, "-m", "highway_crosswalk.cli", "evaluate", "--setting", "1"]
        + ["--ped-noise", "0", "--episodes", "1", "--av-model", str(crafted)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "crafted.zip" in lines[0] and "'payload'" in lines[0] and "--trust-model" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not marker.exists()


def test_an_environment_to_make_is_refused(tmp_path: Path) -> None:
    def add(data: dict) -> None:
        data["env"] = "some_module:CrosswalkEnv-v0"  # gym.make would import some_module

    path = _rewrite(PROJECT_ZIP, tmp_path / "env.zip", add)
    with pytest.raises(ValueError, match=r"env\.zip.*'env' \(an environment"):
        load_agent(path, agent="av")


@pytest.mark.parametrize("key", ["train_freq", "exploration_rng", "policy_class"])
def test_a_payload_under_a_known_key_is_refused_too(tmp_path: Path, key: str) -> None:
    crafted, marker = _crafted(tmp_path, key)
    with pytest.raises(ValueError, match=rf"crafted\.zip.*pickled '{key}'.*builtins\.exec"):
        load_agent(crafted, agent="av")
    assert not marker.exists()


def test_a_policy_class_from_elsewhere_is_refused(tmp_path: Path) -> None:
    def swap(data: dict) -> None:
        data["policy_class"] = _pickled(Path)  # a class by reference, but not ours

    crafted = _rewrite(PROJECT_ZIP, tmp_path / "other.zip", swap)
    with pytest.raises(ValueError, match=r"other\.zip.*'policy_class'.*pathlib.*DuelingDQNPolicy"):
        load_agent(crafted, agent="av")


def test_weights_are_read_without_unpickling_objects(tmp_path: Path) -> None:
    marker = tmp_path / "marker.txt"
    buffer = tmp_path / "policy.pth"
    th.save({"q_net.weight": Payload(marker)}, buffer)
    weights = {"policy.pth": buffer.read_bytes()}
    crafted = _rewrite(PROJECT_ZIP, tmp_path / "weights.zip", files=weights)
    with pytest.raises(ValueError, match=r"weights\.zip.*could not be loaded"):
        load_agent(crafted, agent="av")
    assert not marker.exists()


# ----------------------------------------------------------------- trust


def test_trust_loads_it_the_sb3_way(tmp_path: Path) -> None:
    crafted, marker = _crafted(tmp_path)
    model = load_agent(crafted, agent="av", trust=True)
    assert marker.exists()  # exactly why trust is for files you made
    assert model.payload is None  # what exec returned
    with th.no_grad():
        q_values = model.q_net(th.as_tensor(OBS))
        assert th.equal(q_values, load_agent(PROJECT_ZIP, agent="av").q_net(th.as_tensor(OBS)))


def test_the_command_line_loads_it_with_trust_model(tmp_path: Path, capsys) -> None:
    crafted, marker = _crafted(tmp_path)
    args = ["evaluate", "--setting", "1", "--ped-noise", "0", "--episodes", "2", "--json"]
    assert main([*args, "--av-model", str(crafted)]) == 2
    assert not marker.exists()
    assert main([*args, "--av-model", str(crafted), "--trust-model"]) == 0
    assert marker.exists()
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 2


# ----------------------------------------------------------------- project zips load the same


@pytest.mark.parametrize(("name", "agent"), PRETRAINED_MODELS)
def test_pretrained_agents_load_safely_and_identically(name: str, agent: str, monkeypatch) -> None:
    path = pretrained_path(name) / f"{agent}.zip"
    trusted = load_agent(path, agent=agent, trust=True)
    _assert_same_model(_load_safely(monkeypatch, path, agent), trusted)


def test_a_freshly_trained_model_loads_safely_and_identically(tmp_path: Path, monkeypatch) -> None:
    env = gym.make("crosswalk-v0", config={"collision_margin": 1.5})
    model = CrosswalkDQN(
        env=env, seed=0, learning_starts=50, random_episodes=2, epsilon_decay_end=5
    )
    model.learn(120)  # SB3's own loop: the zip also holds its last step and episode buffers
    path = tmp_path / "av.zip"
    model.save(path)
    trusted = load_agent(path, agent="av", trust=True)
    safe = _load_safely(monkeypatch, path, "av")
    _assert_same_model(safe, trusted)
    np.testing.assert_array_equal(safe._last_obs, trusted._last_obs)
    np.testing.assert_array_equal(safe._last_episode_starts, trusted._last_episode_starts)
    assert list(safe.ep_info_buffer) == list(trusted.ep_info_buffer)
    assert safe.ep_info_buffer.maxlen == trusted.ep_info_buffer.maxlen
    assert list(safe.ep_success_buffer) == list(trusted.ep_success_buffer)


def test_an_unseeded_model_keeps_its_generator(tmp_path: Path, monkeypatch) -> None:
    space = spaces.Box(-np.inf, np.inf, (10,), np.float32)
    model = CrosswalkDQN(observation_space=space, action_space=spaces.Discrete(2))
    path = tmp_path / "pedestrian.zip"
    model.save(path)
    safe = _load_safely(monkeypatch, path, "pedestrian")
    assert safe.exploration_rng.bit_generator.state == model.exploration_rng.bit_generator.state
    assert safe.exploration_rng.random() == model.exploration_rng.random()


# ----------------------------------------------------------------- spaces must be the project's


@pytest.mark.parametrize(
    ("observation_space", "n_actions", "refused"),
    [
        (spaces.Box(-np.inf, np.inf, (11,), np.float32), 6, r"'observation_space'.*_shape"),
        (spaces.Box(-1.0, 1.0, (10,), np.float32), 6, r"'observation_space'.*low"),
        (spaces.Box(-np.inf, np.inf, (10,), np.float64), 6, r"'observation_space'.*dtype"),
        (spaces.Box(-np.inf, np.inf, (10,), np.float32), 3, r"'action_space'.*n is '3'"),
    ],
)
def test_a_zip_whose_stored_space_does_not_match_is_refused(
    tmp_path: Path, observation_space: spaces.Box, n_actions: int, refused: str
) -> None:
    model = CrosswalkDQN(
        observation_space=observation_space,
        action_space=spaces.Discrete(n_actions),
        random_action_probabilities=[1 / n_actions] * n_actions,
        agent="av",
        seed=0,
    )
    path = tmp_path / "other_env.zip"
    model.save(path)
    with pytest.raises(ValueError, match=rf"other_env\.zip.*{refused}.*another environment"):
        load_agent(path, agent="av")
    with pytest.raises(ValueError, match=rf"other_env\.zip.*{refused}"):
        CrosswalkDQN.load(path)  # the safe loading is the default of load() too
    trusted = CrosswalkDQN.load(path, trust=True)  # a valid SB3 zip
    assert trusted.observation_space == observation_space


def test_an_edited_space_description_is_refused(tmp_path: Path) -> None:
    def edit(data: dict) -> None:
        data["observation_space"]["_shape"] = [11]

    path = _rewrite(PROJECT_ZIP, tmp_path / "edited.zip", edit)
    with pytest.raises(ValueError, match=r"edited\.zip.*'observation_space'.*_shape is \[11\]"):
        load_agent(path, agent="av")


def test_a_shape_edited_to_a_street_slot_size_is_still_refused(tmp_path: Path) -> None:
    # 12 numbers is the AV's slots of one pedestrian: the shape matches a project space,
    # the rest of the description (its bounds) does not
    def edit(data: dict) -> None:
        data["observation_space"]["_shape"] = [12]

    path = _rewrite(PROJECT_ZIP, tmp_path / "edited.zip", edit)
    with pytest.raises(ValueError, match=r"edited\.zip.*'observation_space'.*its low is"):
        load_agent(path, agent="av")


# ----------------------------------------------------------------- the static pickle reader


@pytest.mark.parametrize(
    "value",
    [
        np.arange(6, dtype=np.float32).reshape(2, 3),
        np.asfortranarray(np.arange(6, dtype=">i8").reshape(2, 3)),
        np.array([True, False]),
        np.int64(7),
        deque([{"r": 1.0, "l": 3}], maxlen=5),
        {"a": [1, 2.5, "x", b"y", None, (True,)]},
    ],
    ids=["float32", "fortran-big-endian", "bool", "scalar", "deque", "plain"],
)
def test_static_reading_rebuilds_plain_data(value: object) -> None:
    rebuilt = rebuild(scan(cloudpickle.dumps(value)))
    assert type(rebuilt) is type(value)
    if isinstance(value, np.ndarray):
        assert rebuilt.dtype == value.dtype and rebuilt.flags.writeable
        np.testing.assert_array_equal(rebuilt, value)
    else:
        assert rebuilt == value


@pytest.mark.parametrize("bit_generator", ["PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"])
def test_static_reading_rebuilds_numpy_generators(bit_generator: str) -> None:
    generator = np.random.Generator(getattr(np.random, bit_generator)(np.random.SeedSequence(3)))
    generator.random(5)
    rebuilt = rebuild(scan(cloudpickle.dumps(generator)))
    assert rebuilt.bit_generator.seed_seq.state == generator.bit_generator.seed_seq.state
    np.testing.assert_array_equal(rebuilt.random(4), generator.random(4))


@pytest.mark.parametrize(
    ("value", "refused"),
    [
        (Payload(Path("never")), "builtins.exec"),
        (np.array([object()], dtype=object), "numpy"),
        (zipfile.ZipInfo("x"), "zipfile"),
    ],
    ids=["exec", "object-array", "other-class"],
)
def test_static_reading_refuses_every_other_call(value: object, refused: str) -> None:
    with pytest.raises(UnsafePickleError, match=refused):
        rebuild(scan(cloudpickle.dumps(value)))


def test_static_reading_keeps_calls_builds_and_shared_objects() -> None:
    # A list memoised once and fetched again, then a call with a BUILD state and APPENDS items.
    shared = scan(b"]\x94h\x00\x86.")
    assert shared == ([], []) and shared[0] is shared[1]
    call = scan(b"cbuiltins\nint\n)R}b(K\x01K\x02e.")
    assert call.func == Ref("builtins", "int") and call.args == ()
    assert call.state == {} and call.items == [1, 2]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b".", "malformed pickle (STOP)"),
        (b"(N.", "malformed pickle (STOP)"),
        (b"0N.", "malformed pickle (empty stack)"),
        (b"t.", "malformed pickle (no MARK)"),
        (b"h\x05.", "malformed pickle (unknown memo)"),
        (b"N]a.", "malformed pickle (APPEND to a non-list)"),
        (b"}(K\x01d.", "malformed pickle (odd dict items)"),
        (b"NK\x01K\x02s.", "malformed pickle (SETITEM on a non-dict)"),
        (b"NK\x01R.", "malformed pickle (REDUCE without a tuple)"),
        (b"K\x01K\x02\x93.", "malformed pickle (STACK_GLOBAL)"),
        (b"NNb.", "malformed pickle (BUILD)"),
        (b"\x8f.", "the pickle opcode EMPTY_SET"),
        (b"}(cbuiltins\nint\n)RK\x01u.", "a dict key of type Call"),
        (b"N", "malformed pickle (pickle exhausted before seeing STOP)"),
    ],
)
def test_static_reading_names_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(UnsafePickleError) as raised:
        scan(data)
    assert str(raised.value) == message
