"""Shared test fixtures and environment set-up."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

# Checkpoints signed with a key of the test session's own, not the user's
os.environ["HIGHWAY_CROSSWALK_KEY"] = str(Path(tempfile.mkdtemp()) / "signing.key")

# Offscreen SDL for the 'human' render mode that gymnasium's check_env opens; never 'dummy',
# under which highway-env draws black frames.
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402

import highway_crosswalk  # noqa: E402,F401  (registers the ids)


@pytest.fixture
def make_env():
    """Factory for unwrapped crosswalk envs, closed after the test."""
    envs = []

    def factory(env_id: str = "crosswalk-v0", **config):
        render_mode = config.pop("render_mode", None)
        env = gym.make(env_id, config=config, render_mode=render_mode)
        envs.append(env)
        return env.unwrapped

    yield factory
    for env in envs:
        env.close()
