"""The crosswalk scenario for N environments at once, as arrays: the ids' ``vector_entry_point``.

``gymnasium.make_vec("crosswalk-v0", num_envs=N)`` (and the pedestrian and multi-agent ids)
returns a :class:`CrosswalkVectorEnv`: the dynamics, observations, noise, rewards, collision
test, rule policies and episode ends of :class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv`
written over arrays of N episodes, so that a step of the whole batch costs a few dozen numpy
operations instead of N highway-env steps in Python. The highway-env env stays the reference
(and the renderer): from the same starting states and the same noise draws both give the same
trajectories, to the last bit (tests/test_vector_env.py).

Its random numbers are counter-based (:mod:`~highway_crosswalk.envs.random_streams`): each
number of an episode is a hash of the environment's seed, the episode's index and the draw's
place in the episode. So environment i of ``reset(seed=s)`` runs exactly as the only
environment of ``reset(seed=s + i)``, whatever the batch size; its numbers differ from the
reference env's (a ``numpy`` generator per env) for the same seed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from highway_crosswalk.envs.actions import (
    AVAction,
    PedestrianAction,
    action_space,
    check_policy_actions,
    check_policy_space,
)
from highway_crosswalk.envs.batch_dynamics import AV_ROW, PEDESTRIAN_ROW
from highway_crosswalk.envs.batch_street import make_batch
from highway_crosswalk.envs.config import (
    CROSSWALK_ACTION,
    CROSSWALK_OBSERVATION,
    check_keys,
    updated_config,
)
from highway_crosswalk.envs.config import default_config as crosswalk_default_config
from highway_crosswalk.envs.observations import Obs, slot_observation
from highway_crosswalk.envs.observations import observation_space as agent_observation_space
from highway_crosswalk.envs.random_streams import (
    EpisodeStream,
    episode_keys,
    seed_to_uint64,
)
from highway_crosswalk.envs.rules import RulePolicy, make_rule


class CrosswalkVectorEnv(VectorEnv):
    """N crosswalk episodes stepped together as arrays (Gymnasium's ``VectorEnv``).

    Spaces, rewards, starting states, episode ends and infos are those of
    :class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv` (its docstring), batched with
    Gymnasium's ``batch_space``: ``crosswalk-v0`` observes ``Box((N, 10))`` and acts in
    ``MultiDiscrete([6] * N)``, the multi-agent id a ``Tuple`` of the two agents' batches.
    Infos are a dict of arrays, each key with its ``_key`` mask (all True: every environment
    reports every key); ``agents_rewards`` and ``agents_terminated`` are (N, 2) arrays, and in
    the multi-agent id ``action`` too.

    A street with several pedestrians or parked cars (``pedestrians``, ``parked_cars``,
    ``occlusion``) runs too (:class:`~highway_crosswalk.envs.batch_street.StreetBatch`): the
    AV observes its slots, ``Box((N, size))``, and the infos hold the street's
    ``pedestrians_arrived`` and ``pedestrians_visible`` ((N, P)) and ``hit_pedestrian`` (N,).

    Only the paper's observation and actions are vectorised: highway-env's observation types,
    ``ContinuousAction``, ``manual_control`` and rendering need the reference env
    (``gymnasium.make``, or ``make_vec(..., vectorization_mode="sync")``).

    :param num_envs: N, the number of environments.
    :param config: configuration overrides, as the reference env's
        (:mod:`highway_crosswalk.envs.config`); ``reset(options={"config": {...}})``
        reconfigures every environment.
    :param render_mode: must be None (the vector env does not draw).
    :param defaults: the registered variant's own defaults (its ``controlled``).
    :param autoreset_mode: Gymnasium's ``AutoresetMode`` (default ``NEXT_STEP``, as Gymnasium's
        own vector envs): ``NEXT_STEP`` resets an ended environment at the next ``step``
        (which ignores its action and returns reward 0), ``SAME_STEP`` at once (the ended
        episode's observation and info in ``info["final_obs"]`` / ``info["final_info"]``),
        ``DISABLED`` never (``reset(options={"reset_mask": ...})`` restarts them).
    """

    metadata: dict[str, Any] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
        "render_fps": 10,
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        defaults: Mapping[str, Any] | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be a positive integer; got {num_envs!r}.")
        if num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer; got {num_envs!r}.")
        if render_mode is not None:
            raise ValueError(
                f"CrosswalkVectorEnv does not render (render_mode={render_mode!r}); for frames "
                "use gymnasium.make(...) or gymnasium.make_vec(..., "
                "vectorization_mode='sync', render_mode=...)."
            )
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"Unknown autoreset_mode {autoreset_mode!r}; allowed: "
                f"{[mode.value for mode in AutoresetMode]}."
            ) from None
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = int(num_envs)
        self.render_mode = None
        merged = {**(defaults or {}), **(config or {})}
        check_keys(merged)
        self.config: dict[str, Any] = crosswalk_default_config()
        self._controlled: str | None = None
        self._spaces_for: tuple[str, str] | None = None
        self._configure(merged)
        n = self.num_envs
        self._seeds = np.zeros(n, dtype=np.uint64)
        self._episodes = np.zeros(n, dtype=np.int64)
        self._seeded = False
        self._needs_reset = np.zeros(n, dtype=bool)
        self._started = False

    # ----------------------------------------------------------------- configuration

    def _configure(self, update: Mapping[str, Any]) -> None:
        """Validate ``update`` over the current configuration and apply it."""
        if not isinstance(update, Mapping):
            raise ValueError(
                "A configuration is a mapping of configuration keys to values (e.g. "
                f"{{'pedestrian_noise': 0.1}}); got {update!r}."
            )
        candidate = updated_config(self.config, update)
        for key, default in (("observation", CROSSWALK_OBSERVATION), ("action", CROSSWALK_ACTION)):
            if candidate[key]["type"] != default:
                raise ValueError(
                    f"CrosswalkVectorEnv vectorises the paper's {key} type {default!r} only; "
                    f"got {candidate[key]['type']!r}. Use gymnasium.make_vec(..., "
                    "vectorization_mode='sync') for highway-env's types."
                )
        if candidate["manual_control"]:
            raise ValueError(
                "Configuration key 'manual_control' needs a window; CrosswalkVectorEnv does "
                "not render (use gymnasium.make(..., render_mode='human'))."
            )
        self.config = candidate
        self._apply_config()

    def _apply_config(self) -> None:
        config = self.config
        self._timeout_steps = int(round(config["timeout"] * config["policy_frequency"]))
        self.batch = make_batch(self.num_envs, config)
        """The episodes' states (:class:`~highway_crosswalk.envs.batch_dynamics.CrosswalkBatch`;
        on a street beyond the paper's, :class:`~highway_crosswalk.envs.batch_street.
        StreetBatch`)."""
        self._reset_rewards = np.zeros((self.num_envs, 2))
        controlled = config["controlled"]
        self._policies = {
            agent: self._resolve_policy(agent, config[f"{agent}_policy"], controlled)
            for agent in ("av", "pedestrian")
        }
        spaces_for = (controlled, repr(config["observation"]))
        if spaces_for != self._spaces_for:
            self._define_spaces(controlled)
            self._spaces_for = spaces_for

    def _resolve_policy(self, agent: str, policy: Any, controlled: str) -> Any:
        """The policy of an agent that ``step`` does not take actions for: a rule matched to
        the configuration, or a model with SB3's ``predict``; None for a controlled agent."""
        if controlled in (agent, "both"):
            return None
        if isinstance(policy, str):
            return make_rule(agent, policy, self.config)
        check_policy_space(agent, policy)
        return policy

    def _define_spaces(self, controlled: str) -> None:
        agent_spaces = {"av": action_space("av"), "pedestrian": action_space("pedestrian")}
        slots = slot_observation(self.config["observation"])
        # the AV observes slots on a street beyond the paper's, a pedestrian the paper's 10
        av_space = agent_observation_space() if slots is None else slots.space()
        if controlled == "both":
            single_obs: spaces.Space = spaces.Tuple((av_space, agent_observation_space()))
            single_action: spaces.Space = spaces.Tuple(
                (agent_spaces["av"], agent_spaces["pedestrian"])
            )
        else:
            single_obs = av_space if controlled == "av" else agent_observation_space()
            single_action = agent_spaces[controlled]
        self.single_observation_space = single_obs
        self.single_action_space = single_action
        self.observation_space = batch_space(single_obs, self.num_envs)
        self.action_space = batch_space(single_action, self.num_envs)
        self._controlled = controlled

    # ----------------------------------------------------------------- episodes

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Start new episodes: in every environment, or in those of ``options["reset_mask"]``.

        :param seed: an int s seeds environment i with s + i (as Gymnasium's vector envs), a
            list one seed per environment (None: go on from its last seed); None goes on
            from the last seeds (fresh entropy at the first reset).
        :param options: ``{"config": {...}}`` reconfigures every environment first (with all
            of them reset); ``{"reset_mask": bool array (N,)}`` resets only those.
        """
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        config = options.pop("config", None)
        if options:
            raise ValueError(
                f"Unknown reset option(s) {sorted(options)}; known: ['config', 'reset_mask']."
            )
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        elif not (
            isinstance(mask, np.ndarray)
            and mask.dtype == np.bool_
            and mask.shape == (self.num_envs,)
        ):
            raise ValueError(
                f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},); "
                f"got {mask!r}."
            )
        if config is not None:
            if not mask.all():
                raise ValueError("options['config'] reconfigures every environment: no reset_mask.")
            self._configure(config)
        if not self._started and not mask.all():
            raise ValueError("The first reset() starts every environment: no reset_mask.")
        slots = np.flatnonzero(mask)
        self._seed_slots(slots, seed)
        self._started = True
        self._start(slots)
        self.batch.observe(slots)
        self._needs_reset[slots] = False
        return self._observations(), self._infos(self._reset_rewards, mask)

    def _seed_slots(self, slots: np.ndarray, seed: int | Sequence[int | None] | None) -> None:
        """The seeds of the episodes about to start: a given seed starts its episode count
        anew, None goes on to the next episode of the environment's seed."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed must be a non-negative integer; got {seed!r}.")
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            if isinstance(seed, bool) or not isinstance(seed, Sequence):
                raise ValueError(
                    f"seed must be None, a non-negative integer or a list of them; got {seed!r}."
                )
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(
                    f"seed as a list needs one entry per environment ({n}); got {len(seeds)}."
                )
            for value in seeds:
                if value is not None and (
                    isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0
                ):
                    raise ValueError(
                        f"Each seed must be None or a non-negative integer; got {value!r}."
                    )
        if not self._seeded:  # unseeded environments take fresh entropy once
            fresh = np.random.SeedSequence().generate_state(n, np.uint64)
            self._seeds[:] = fresh
            self._episodes[:] = -1
            self._seeded = True
        for slot in slots:
            value = seeds[slot]
            if value is None:
                self._episodes[slot] += 1
            else:
                self._seeds[slot] = seed_to_uint64(value)
                self._episodes[slot] = 0

    def _start(self, slots: np.ndarray) -> None:
        """Start the next episode of each environment ``slots`` (its seed, episode index)."""
        self.batch.start(slots, episode_keys(self._seeds[slots], self._episodes[slots]))

    def reference_env(self, slot: int, render_mode: str | None = None) -> Any:
        """The reference env (highway-env's, which renders) at the start of the current
        episode of environment ``slot``: stepped with the same actions, it replays that
        episode exactly (the same starting state, the same noise at every step).

        :param slot: the environment's index in the batch.
        :param render_mode: the reference env's (None, 'rgb_array' or 'human').
        """
        from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv

        if not self._started:
            raise RuntimeError("Call reset() before reference_env().")
        if isinstance(slot, bool) or not isinstance(slot, (int, np.integer)):
            raise ValueError(f"slot must be an integer in [0, {self.num_envs}); got {slot!r}.")
        if not 0 <= slot < self.num_envs:
            raise ValueError(f"slot must be an integer in [0, {self.num_envs}); got {slot!r}.")
        env = CrosswalkEnv(config=self.config, render_mode=render_mode)
        # reset(seed=None) keeps it; a street's draws are laid out by the batch's StreetDraws
        env._np_random = EpisodeStream(self.batch.keys[slot], self.batch.draws)
        env.reset()
        return env

    # ----------------------------------------------------------------- observations

    def _observations(self) -> Any:
        av, ped = self.batch.av_obs.copy(), self.batch.obs[PEDESTRIAN_ROW].copy()
        return {"av": av, "pedestrian": ped, "both": (av, ped)}[self.config["controlled"]]

    # ----------------------------------------------------------------- dynamics

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every environment one decision (0.1 s); see the class docstring for the
        autoreset modes."""
        if not self._started:
            raise RuntimeError("Call reset() before step().")
        av_action, ped_action = self._joint_actions(actions)
        resetting = self._needs_reset.copy()
        if self.autoreset_mode == AutoresetMode.DISABLED and resetting.any():
            raise RuntimeError(
                f"The episodes of environments {np.flatnonzero(resetting).tolist()} are over "
                "(autoreset_mode DISABLED); reset them with reset(options={'reset_mask': ...})."
            )
        self.batch.advance(av_action, ped_action)
        terminated, truncated = self._ends()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and resetting.any():
            # the environments that ended last step start their next episode instead
            slots = np.flatnonzero(resetting)
            self._seed_slots(slots, None)
            self._start(slots)
            self.batch.rewards[slots] = 0.0
            terminated[slots] = truncated[slots] = False
        self.batch.observe(slice(None))
        rewards = self._reward_of(self.batch.rewards)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and (terminated | truncated).any():
            return self._step_same_reset(rewards, terminated, truncated)
        self._needs_reset = terminated | truncated
        return self._observations(), rewards, terminated, truncated, self._infos(self.batch.rewards)

    def _step_same_reset(
        self, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """SAME_STEP: the environments that end now start their next episode at once."""
        ended = terminated | truncated
        final_obs = np.full(self.num_envs, None, dtype=object)
        observations = self._observations()
        for slot in np.flatnonzero(ended):
            final_obs[slot] = (
                tuple(part[slot] for part in observations)
                if isinstance(observations, tuple)
                else observations[slot]
            )
        final_info = self._infos(self.batch.rewards, mask=ended)
        slots = np.flatnonzero(ended)
        self._seed_slots(slots, None)
        self._start(slots)
        self.batch.observe(slots)
        self._needs_reset[:] = False
        infos = self._infos(np.where(ended[:, None], 0.0, self.batch.rewards))
        infos.update({"final_obs": final_obs, "_final_obs": ended, "final_info": final_info})
        infos["_final_info"] = ended
        return self._observations(), rewards, terminated, truncated, infos

    def _joint_actions(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        """(AV actions, pedestrian actions), (N,) each: the controlled agents' from
        ``actions``, the others' from their policies on their current observations."""
        controlled = self.config["controlled"]
        if controlled == "both":
            if not isinstance(actions, (tuple, list)) or len(actions) != 2:
                raise ValueError(
                    "crosswalk-multi-agent takes a pair of action arrays (av, pedestrian), "
                    f"each of shape ({self.num_envs},); got {actions!r}."
                )
            return self._checked(actions[0], "av"), self._checked(actions[1], "pedestrian")
        own = self._checked(actions, controlled)
        other = "pedestrian" if controlled == "av" else "av"
        others = self._policy_actions(other)
        return (own, others) if controlled == "av" else (others, own)

    def _checked(self, actions: Any, agent: str) -> np.ndarray:
        n = len(AVAction) if agent == "av" else len(PedestrianAction)
        array = np.asarray(actions)
        if (
            array.shape != (self.num_envs,)
            or not np.issubdtype(array.dtype, np.integer)
            or (array.size and (array.min() < 0 or array.max() >= n))
        ):
            shown = repr(actions) if array.size <= 8 else f"an array of shape {array.shape}"
            raise ValueError(
                f"Invalid {agent} actions {shown}; expected {self.num_envs} integers in [0, {n})."
            )
        return array.astype(np.int64, copy=False)

    def _policy_actions(self, agent: str) -> np.ndarray:
        policy = self._policies[agent]
        observations = self.batch.av_obs if agent == "av" else self.batch.obs[PEDESTRIAN_ROW]
        if isinstance(policy, RulePolicy):
            return policy.predict(observations)[0]
        actions, _ = policy.predict(observations, deterministic=True)
        return check_policy_actions(agent, policy, actions, self.num_envs)

    # ----------------------------------------------------------------- rewards, ends, infos

    def _ends(self) -> tuple[np.ndarray, np.ndarray]:
        done = self.batch.agents_terminated()
        controlled = self.config["controlled"]
        if controlled == "av":
            terminated = done[:, AV_ROW].copy()
        elif controlled == "pedestrian":
            terminated = done[:, PEDESTRIAN_ROW].copy()
        else:
            terminated = done[:, AV_ROW] & done[:, PEDESTRIAN_ROW]
        truncated = ~terminated & (self.batch.steps >= self._timeout_steps)
        return terminated, truncated

    def _reward_of(self, rewards: np.ndarray) -> np.ndarray:
        controlled = self.config["controlled"]
        if controlled == "av":
            return rewards[:, AV_ROW].copy()
        if controlled == "pedestrian":
            return rewards[:, PEDESTRIAN_ROW].copy()
        return (rewards[:, AV_ROW] + rewards[:, PEDESTRIAN_ROW]) / 2

    def _infos(self, rewards: np.ndarray, mask: np.ndarray | None = None) -> dict[str, Any]:
        """The reference env's info keys, one array each, with Gymnasium's ``_key`` masks."""
        controlled = self.config["controlled"]
        taken = self.batch.taken.copy()
        action = (
            taken
            if controlled == "both"
            else taken[:, AV_ROW if controlled == "av" else PEDESTRIAN_ROW]
        )
        speed = self.batch.av_speed.copy()
        collision = self.batch.collision.copy()
        values = {
            "collision": collision,
            "av_arrived": self.batch.av_arrived.copy(),
            "pedestrian_arrived": self.batch.ped_arrived.copy(),
            "ttc": self.batch.state[:, Obs.TTC].copy(),
            "time": self.batch.steps * self.batch.dt,
            "av_time_to_goal": self.batch.av_ttg.copy(),
            "pedestrian_time_to_goal": self.batch.ped_ttg.copy(),
            "av_speed": speed,
            "av_acceleration": self.batch.av_acceleration.copy(),
            "av_action": taken[:, AV_ROW],
            "pedestrian_action": taken[:, PEDESTRIAN_ROW],
            "agents_rewards": np.array(rewards, dtype=np.float64),
            "agents_terminated": self.batch.agents_terminated(),
            "speed": speed.copy(),
            "crashed": collision.copy(),
            "action": action,
        }
        hit = getattr(self.batch, "hit", None)
        if hit is not None:  # a street beyond the paper's: StreetScene.info's keys
            values["pedestrians_arrived"] = self.batch.arrived.copy()
            values["pedestrians_visible"] = self.batch.visible.copy()
            values["hit_pedestrian"] = hit.copy()
        present = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        infos: dict[str, Any] = {}
        for key, value in values.items():
            infos[key] = value
            infos[f"_{key}"] = present
        return infos
