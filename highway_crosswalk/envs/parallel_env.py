"""The crosswalk scenario as a PettingZoo ``ParallelEnv`` (agents ``"av"`` and ``"pedestrian"``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from highway_crosswalk.envs.actions import AGENTS, AVAction, PedestrianAction
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.observations import observation_space
from highway_crosswalk.envs.street import PedestrianSettings


class CrosswalkParallelEnv(ParallelEnv):
    """Both road users act at every step, over the same :class:`CrosswalkEnv`.

    Observations, rewards, terminations, truncations and infos are dicts keyed by agent. An
    agent that reached its goal is terminated and leaves ``agents`` while the other goes on; a
    collision terminates both; the 15 s timeout truncates those still active. Each agent's
    ``infos`` entry is the environment's info dict of that step.

    On a street with several pedestrians (the ``pedestrians`` key) every pedestrian that leads
    its group is an agent: ``"pedestrian"`` (the first, the env's own) and ``"pedestrian_i"``
    for the others (i its index; a group's other members follow it). Each observes its 10
    numbers, pays the step penalty until it arrives and the collision penalty when it is the
    one hit; any collision ends the episode for all. One not yet at its curb (its
    ``start_delay``) is an agent whose actions are ignored (it waits).

    :param config: configuration keys of :mod:`highway_crosswalk.envs.config`; ``controlled`` is
        always ``"both"`` here.
    :param render_mode: None, 'rgb_array' or 'human', as for the gymnasium env.
    """

    metadata = {
        "name": "crosswalk_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self, config: Mapping[str, Any] | None = None, render_mode: str | None = None
    ) -> None:
        config = dict(config or {})
        if config.setdefault("controlled", "both") != "both":
            raise ValueError(
                f"Configuration key 'controlled' must be 'both' in the PettingZoo env; got "
                f"{config['controlled']!r}."
            )
        self.env = CrosswalkEnv(config=config, render_mode=render_mode)
        self.render_mode = render_mode
        self.agents: list[str] = []
        peds = PedestrianSettings.from_config(self.env.config["pedestrians"])
        #: The other pedestrians that lead their group, by agent name: their index.
        self._others = {
            f"pedestrian_{i}": i for i in range(peds.group_size, peds.count, peds.group_size)
        }
        self.possible_agents = [*AGENTS, *self._others]
        # PettingZoo requires the same space object on every call. The AV's is the env's: the
        # paper's 10 numbers, or its slots on a street with several pedestrians.
        av_space, _ = self.env.observation_space
        self._observation_spaces = {"av": av_space, "pedestrian": observation_space()}
        self._action_spaces: dict[str, spaces.Discrete] = {"av": spaces.Discrete(len(AVAction))}
        for agent in self.possible_agents[1:]:
            self._observation_spaces.setdefault(agent, observation_space())
            self._action_spaces[agent] = spaces.Discrete(len(PedestrianAction))

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        observations, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return (
            {**dict(zip(AGENTS, observations, strict=True)), **self._other_observations()},
            {agent: dict(info) for agent in self.agents},
        )

    def _other_observations(self) -> dict[str, np.ndarray]:
        scene = self.env.scene
        return {agent: scene.views[i].copy() for agent, i in self._others.items()}

    def step(
        self, actions: Mapping[str, int]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        if not self.agents:
            raise RuntimeError("All agents are done; call reset() before step().")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"Missing action(s) for active agent(s) {missing}.")
        # An agent that already arrived sends no action; the env ignores its slot.
        joint = tuple(actions.get(agent, 0) for agent in AGENTS)
        if self._others:
            self.env.scene.external = {
                i: int(actions[agent]) for agent, i in self._others.items() if agent in actions
            }
        on_the_way = {
            agent: not self.env.pedestrians[i].arrived for agent, i in self._others.items()
        }
        observations, _, _, truncated, info = self.env.step(joint)
        agents_rewards = dict(zip(AGENTS, info["agents_rewards"], strict=True))
        agents_done = dict(zip(AGENTS, info["agents_terminated"], strict=True))
        config, scene = self.env.config, self.env.scene
        # any collision (the AV's, or a car's with a pedestrian) ends the episode for all
        ended = bool(info["collision"]) or bool(info.get("traffic_collision", False))
        for agent, i in self._others.items():
            hit = (info["collision"] and scene.hit == i) or (
                info.get("traffic_collision", False) and info.get("traffic_hit_pedestrian") == i
            )
            agents_rewards[agent] = on_the_way[agent] * (
                -config["pedestrian_step_penalty"] - config["pedestrian_collision_penalty"] * hit
            )
            agents_done[agent] = ended or self.env.pedestrians[i].arrived
        everyone = {**dict(zip(AGENTS, observations, strict=True)), **self._other_observations()}
        active = self.agents
        result = (
            {agent: everyone[agent] for agent in active},
            {agent: float(agents_rewards[agent]) for agent in active},
            {agent: bool(agents_done[agent]) for agent in active},
            {agent: bool(truncated and not agents_done[agent]) for agent in active},
            {agent: dict(info) for agent in active},
        )
        self.agents = [agent for agent in active if not (result[2][agent] or result[3][agent])]
        return result

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def state(self) -> np.ndarray:
        """The noise-free, unscaled state vector.

        See :class:`~highway_crosswalk.envs.observations.Obs` for its components.
        """
        return self.env.true_state()
