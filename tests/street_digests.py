"""Digests of the paper street's trajectories, to compare one version of the env with another.

``python tests/street_digests.py`` prints them (as tests/data/paper_street_digests.json holds
them, made by the version before the street's keys existed); tests/test_street.py checks that
the current env still gives them, bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import sys

import gymnasium as gym
import numpy as np

import highway_crosswalk  # noqa: F401  (registers the ids)

ENV_IDS = ("crosswalk-v0", "crosswalk-pedestrian-v0", "crosswalk-multi-agent-v0")
#: alpha_ped 0.1: both agents' noise draws enter the digests.
CONFIG = {"pedestrian_noise": 0.1}


def _flat(obs) -> np.ndarray:
    parts = obs if isinstance(obs, tuple) else (obs,)
    return np.concatenate([np.asarray(p, dtype=np.float32).reshape(-1) for p in parts])


def reference_digest(env_id: str, seeds=range(20), steps: int = 60) -> str:
    """Observations, rewards and states of the reference env over ``seeds``, random actions."""
    digest = hashlib.sha256()
    env = gym.make(env_id, config=CONFIG)
    actions = np.random.default_rng(7)
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        digest.update(_flat(obs).tobytes())
        for _ in range(steps):
            if env_id == "crosswalk-v0":
                action = int(actions.integers(6))
            elif env_id == "crosswalk-pedestrian-v0":
                action = int(actions.integers(2))
            else:
                action = (int(actions.integers(6)), int(actions.integers(2)))
            obs, reward, terminated, truncated, _ = env.step(action)
            digest.update(_flat(obs).tobytes())
            digest.update(np.float64(reward).tobytes())
            u = env.unwrapped
            state = [u.av.position[0], u.av.speed, u.pedestrian.position[1]]
            digest.update(np.array(state).tobytes())
            if terminated or truncated:
                break
    return digest.hexdigest()


def vector_digest(env_id: str, seed: int = 3, steps: int = 200, num_envs: int = 16) -> str:
    """Observations and rewards of the vector env, random actions."""
    digest = hashlib.sha256()
    env = gym.make_vec(env_id, num_envs=num_envs, config=CONFIG)
    env.reset(seed=seed)
    env.action_space.seed(11)
    for _ in range(steps):
        obs, reward, _, _, _ = env.step(env.action_space.sample())
        flat = np.concatenate(obs, axis=-1) if isinstance(obs, tuple) else obs
        digest.update(np.asarray(flat, dtype=np.float32).tobytes())
        digest.update(np.asarray(reward, dtype=np.float64).tobytes())
    return digest.hexdigest()


def digests() -> dict[str, str]:
    out = {f"reference:{i}": reference_digest(i) for i in ENV_IDS}
    out.update({f"vector:{i}": vector_digest(i) for i in ENV_IDS})
    return out


if __name__ == "__main__":
    json.dump(digests(), sys.stdout, indent=1)
