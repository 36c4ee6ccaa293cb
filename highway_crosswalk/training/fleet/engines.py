"""How a fleet steps its runs' environments: one highway-env env per run, or N runs as arrays.

:class:`ReferenceEngine` (``env_engine="reference"``, the default) steps each run's own
:class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv`, whose generator the run's env seed
starts, as :func:`~highway_crosswalk.training.sb3.train` does. :class:`VectorEngine`
(``env_engine="vector"``) keeps the runs of each setting in one
:class:`~highway_crosswalk.envs.batch_dynamics.CrosswalkBatch` and steps them together; each
run's episode e draws the counter-based numbers of (its env seed, e)
(:mod:`~highway_crosswalk.envs.random_streams`), so a run trains the same whatever fleet it is
in. The two engines give the same trajectories on the same numbers (tests/test_vector_env.py);
their numbers differ.

Both answer the trainer's three questions: the first observations of the episodes starting
(:meth:`start`), one joint step of the live runs (:meth:`step`), and how an ended episode
ended (:meth:`ended`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from highway_crosswalk.envs.batch_dynamics import AV_ROW, PEDESTRIAN_ROW, CrosswalkBatch
from highway_crosswalk.envs.batch_street import make_batch
from highway_crosswalk.envs.random_streams import episode_keys
from highway_crosswalk.envs.rules import make_rule
from highway_crosswalk.training.fleet.opponents import NOISE_STREAM, OpponentPool, drawn_index
from highway_crosswalk.training.fleet.runs import RunState
from highway_crosswalk.training.options import ENGINES

#: The fleet's environment engines (the options table's ``env_engine``).
ENV_ENGINES = ENGINES


@dataclass
class StepOutcome:
    """What one joint step did to a run's episode."""

    terminated: bool
    truncated: bool
    rewards: tuple[float, float]
    """(AV, pedestrian) rewards of the step (0 for an agent that had arrived)."""
    agents_terminated: tuple[bool, bool]
    """Whether each agent (AV, pedestrian) is done: a collision, or its arrival."""
    next_obs: dict[str, np.ndarray]
    """The learners' observations after the step, by agent."""


class ReferenceEngine:
    """Each run steps its own highway-env env (``RunState.env``, checkpointed with the run)."""

    name = "reference"

    def __init__(self) -> None:
        self.batches: dict[str, CrosswalkBatch] = {}  # none: the state lives in each run's env

    def start(self, states: list[RunState]) -> list[dict[str, np.ndarray]]:
        """Reset each run's env for its next episode (the first from the run's env seed) and
        return the learners' first observations."""
        observations = []
        for state in states:
            env = state.env
            env.reset(seed=state.seeds["env"] if state.done == 0 else None)
            observations.append({agent: env.observe_agent(agent) for agent in state.agents})
        return observations

    def step(self, live: list[RunState], joint: list[Any]) -> list[StepOutcome]:
        """Step each run's env with its joint action (an AV action, or an (AV, pedestrian)
        pair in setting 2)."""
        outcomes = []
        for state, action in zip(live, joint, strict=True):
            _, _, terminated, truncated, info = state.env.step(action)
            outcomes.append(
                StepOutcome(
                    bool(terminated),
                    bool(truncated),
                    tuple(float(r) for r in info["agents_rewards"]),  # type: ignore[arg-type]
                    tuple(bool(t) for t in info["agents_terminated"]),  # type: ignore[arg-type]
                    {agent: state.env.observe_agent(agent) for agent in state.agents},
                )
            )
        return outcomes

    def ended(self, state: RunState) -> tuple[bool, bool, bool]:
        """(collision, AV arrived, pedestrian arrived) of the run's episode."""
        env = state.env
        return bool(env.collision), bool(env.av.arrived), bool(env.pedestrian.arrived)


class VectorEngine:
    """The runs of each setting as one :class:`CrosswalkBatch`, one slot per run.

    :param runs: the fleet's runs; each gets its slot (``RunState.engine_slot``) in the
        batch of its setting (``RunState.engine_group``), with its own noise levels. A
        run's ``env`` stays the reference env of its configuration (its spaces and
        config.json) and is not stepped.
    :param opponents: a training population whose members the setting-1 runs' pedestrians
        are drawn from, one per episode (:class:`OpponentPool`); None: the TTC rule.
    :param ped_noise_mix: alpha_ped levels each episode draws its own from (uniformly, on a
        stream of its own: :data:`NOISE_STREAM`); None: each run's own alpha_ped.
    """

    name = "vector"

    def __init__(
        self,
        runs: list[RunState],
        opponents: str | None = None,
        ped_noise_mix: list[float] | None = None,
    ) -> None:
        self.batches: dict[str, CrosswalkBatch] = {}
        self._noise_mix = None if ped_noise_mix is None else np.asarray(ped_noise_mix, float)
        self._rules: dict[str, Any] = {}
        self._timeout_steps: dict[str, int] = {}
        groups: dict[str, list[RunState]] = {}
        for state in runs:
            groups.setdefault(state.setting.name, []).append(state)
        for name, members in groups.items():
            config = members[0].env.config  # the setting's training env (noises set per slot)
            batch = make_batch(len(members), config)  # the paper's street, or a street's
            for slot, state in enumerate(members):
                state.engine_group, state.engine_slot = name, slot
                batch.set_noise(slot, float(state.run.av_noise), float(state.run.ped_noise))
            self.batches[name] = batch
            if config["controlled"] == "av" and opponents is not None:
                self._rules[name] = OpponentPool(opponents, config)
            elif config["controlled"] == "av":  # setting 1: the rule pedestrian
                self._rules[name] = make_rule("pedestrian", config["pedestrian_policy"], config)
            self._timeout_steps[name] = int(round(config["timeout"] * config["policy_frequency"]))

    def _by_group(self, states: list[RunState]) -> dict[str, list[int]]:
        """The positions in ``states`` of each group's runs."""
        groups: dict[str, list[int]] = {}
        for i, state in enumerate(states):
            groups.setdefault(state.engine_group, []).append(i)
        return groups

    def start(self, states: list[RunState]) -> list[dict[str, np.ndarray]]:
        """Start each run's next episode in its slot: episode ``done`` of its env seed."""
        observations: list[dict[str, np.ndarray]] = [{} for _ in states]
        for name, positions in self._by_group(states).items():
            batch = self.batches[name]
            runs = [states[i] for i in positions]
            slots = np.array([s.engine_slot for s in runs])
            seeds = np.array([s.seeds["env"] for s in runs], dtype=np.uint64)
            keys = episode_keys(seeds, np.array([s.done for s in runs]))
            batch.start(slots, keys)
            if self._noise_mix is not None:
                levels = self._noise_mix[drawn_index(keys, NOISE_STREAM, len(self._noise_mix))]
                for slot, state, level in zip(slots.tolist(), runs, levels.tolist(), strict=True):
                    batch.set_noise(slot, float(state.run.av_noise), level)
            batch.observe(slots)
            obs = _observations(batch, slots)
            for j, (i, state) in enumerate(zip(positions, runs, strict=True)):
                observations[i] = {a: obs[a][j] for a in state.agents}
        return observations

    def step(self, live: list[RunState], joint: list[Any]) -> list[StepOutcome]:
        """One decision step of every live run's slot, each group's batch at once."""
        outcomes: list[StepOutcome | None] = [None] * len(live)
        for name, positions in self._by_group(live).items():
            batch = self.batches[name]
            runs = [live[i] for i in positions]
            slots = np.array([s.engine_slot for s in runs])
            mask = np.zeros(batch.num_envs, dtype=bool)
            mask[slots] = True
            av_actions = np.zeros(batch.num_envs, dtype=np.int64)
            ped_actions = np.zeros(batch.num_envs, dtype=np.int64)
            rule = self._rules.get(name)
            if rule is None:  # setting 2: (AV, pedestrian) pairs
                av_actions[slots] = [joint[i][0] for i in positions]
                ped_actions[slots] = [joint[i][1] for i in positions]
            elif isinstance(rule, OpponentPool):
                av_actions[slots] = [joint[i] for i in positions]
                ped_actions[slots] = rule.actions(
                    batch.obs[PEDESTRIAN_ROW, slots], batch.keys[slots], batch.steps[slots]
                )
            else:
                av_actions[slots] = [joint[i] for i in positions]
                ped_actions[slots] = rule.predict(batch.obs[PEDESTRIAN_ROW, slots])[0]
            batch.advance(av_actions, ped_actions, mask)
            batch.observe(slots)
            done = batch.agents_terminated()[slots]
            if rule is None:
                terminated = done[:, AV_ROW] & done[:, PEDESTRIAN_ROW]
            else:
                terminated = done[:, AV_ROW].copy()
            truncated = ~terminated & (batch.steps[slots] >= self._timeout_steps[name])
            rewards = batch.rewards[slots].tolist()
            obs = _observations(batch, slots)
            for j, (i, state) in enumerate(zip(positions, runs, strict=True)):
                outcomes[i] = StepOutcome(
                    bool(terminated[j]),
                    bool(truncated[j]),
                    (rewards[j][0], rewards[j][1]),
                    (bool(done[j, AV_ROW]), bool(done[j, PEDESTRIAN_ROW])),
                    {a: obs[a][j] for a in state.agents},
                )
        return [outcome for outcome in outcomes if outcome is not None]

    def ended(self, state: RunState) -> tuple[bool, bool, bool]:
        """(collision, AV arrived, pedestrian arrived) of the run's episode."""
        batch, slot = self.batches[state.engine_group], state.engine_slot
        return (
            bool(batch.collision[slot]),
            bool(batch.av_arrived[slot]),
            bool(batch.ped_arrived[slot]),
        )


def _observations(batch: CrosswalkBatch, slots: np.ndarray) -> dict[str, np.ndarray]:
    """Both agents' observations of ``slots``, copied: the AV's (the paper's 10 numbers or a
    street's slots) and the (first) pedestrian's."""
    return {"av": batch.av_obs[slots].copy(), "pedestrian": batch.obs[PEDESTRIAN_ROW, slots].copy()}


def joint_actions(live: list[RunState], actions: dict[tuple[int, str], int]) -> list[Any]:
    """Each live run's joint action from its learners' ``actions`` (keyed by the run's
    position in ``live`` and the agent): its AV's, or the (AV, pedestrian) pair of setting 2's
    one multi-agent env; 0 for an agent that has arrived (the env ignores it)."""
    joint: list[Any] = []
    for i, state in enumerate(live):
        if len(state.agents) == 2:
            joint.append((actions.get((i, "av"), 0), actions.get((i, "pedestrian"), 0)))
        else:
            joint.append(actions.get((i, state.agents[0]), 0))
    return joint


def make_engine(
    name: str,
    runs: list[RunState],
    opponents: str | None = None,
    ped_noise_mix: list[float] | None = None,
) -> ReferenceEngine | VectorEngine:
    """The engine called ``name`` (:data:`ENV_ENGINES`) for the fleet's ``runs`` (with the
    setting-1 pedestrians drawn from the population ``opponents``, each episode's alpha_ped
    from ``ped_noise_mix``: the vector engine only)."""
    if opponents is not None and any(state.setting.name != "1" for state in runs):
        raise ValueError(
            f"opponents={opponents!r} is for setting-1 runs (the AV learns, its pedestrian is "
            "drawn per episode); this fleet has runs of another setting."
        )
    if name == "vector":
        return VectorEngine(runs, opponents, ped_noise_mix)
    if ped_noise_mix is not None:
        raise ValueError(
            f"ped_noise_mix={ped_noise_mix!r} needs env_engine='vector' (--env-engine vector)."
        )
    if opponents is not None:
        raise ValueError(
            f"opponents={opponents!r} needs env_engine='vector' (--env-engine vector): the "
            "reference engine's env steps its own rule pedestrian."
        )
    return ReferenceEngine()


__all__ = [
    "ENV_ENGINES",
    "ReferenceEngine",
    "StepOutcome",
    "VectorEngine",
    "joint_actions",
    "make_engine",
]
