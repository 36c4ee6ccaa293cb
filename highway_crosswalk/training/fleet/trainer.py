"""Fleet training: K independent level-2 learners in lock-step in one process.

A *fleet* trains many runs of :func:`highway_crosswalk.training.sb3.train` at once. Each run
(a :class:`FleetRun`: setting, noise levels, seed, run directory) keeps its own environment;
every joint step all unfinished runs step together, and all learners of one agent kind are
evaluated and updated as one batched computation: the AV fleet holds every run's AV, the
pedestrian fleet every setting-2 pedestrian (:mod:`~highway_crosswalk.training.fleet.learners`,
their networks :class:`~highway_crosswalk.training.fleet.networks.StackedDQN`, their buffers
:class:`~highway_crosswalk.training.fleet.buffer.FleetReplayBuffer`). In setting 2 the AV of a
run is a member of the AV fleet and its pedestrian a member of the pedestrian fleet; both step
the run's one multi-agent environment.

Nothing is shared between members. A member's arithmetic is that of the hand-driven
:func:`~highway_crosswalk.training.sb3.run_episode` loop with a
:class:`~highway_crosswalk.agents.dqn.CrosswalkDQN`: same initial weights, same generators and
draws, same order of operations per step (store, count, target update, gradient step); only
the float rounding of batched matrix products differs (about 1e-7).

Each run is saved through :class:`~highway_crosswalk.common.rundir.RunDir` in the layout of
:func:`~highway_crosswalk.training.sb3.train` (``config.json`` with ``"trainer": "fleet"``,
``<agent>_log.csv``, ``av.zip`` / ``pedestrian.zip`` as ordinary ``CrosswalkDQN`` zips,
``status.json``, ``eval.json``), so evaluate, analyse, plot and video read it unchanged. A
fleet writes no TensorBoard logs. It keeps one checkpoint file for the whole fleet where asked
(``checkpoint=``, rewritten every ``checkpoint_every`` seconds;
:mod:`~highway_crosswalk.training.fleet.checkpoint`), and ``resume=True`` continues from it
exactly where it was.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from tqdm.auto import tqdm

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.common.checks import check_int, check_positive_int
from highway_crosswalk.common.interrupts import deferred_interrupt
from highway_crosswalk.common.rundir import EpisodeLog, EpisodeRecord, RunDir
from highway_crosswalk.envs.actions import AGENT_INDEX
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import (
    PAPER_AV_NOISE,
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
    Setting,
    get_setting,
)
from highway_crosswalk.training.common import (
    TrainingResult,
    check_run_arguments,
    final_evaluation,
    learner_spaces,
    make_training_env,
    run_config,
    run_seeds,
)
from highway_crosswalk.training.fleet import checkpoint as fleet_checkpoint
from highway_crosswalk.training.fleet.checkpoint import CheckpointMismatch
from highway_crosswalk.training.fleet.learners import Learners, build_learners, member_dqn
from highway_crosswalk.training.fleet.networks import flushed_denormals

#: Devices the fleet runs on.
DEVICES = ("cpu", "cuda")
#: Hyperparameters the fleet needs at these values (they shape the batched computation).
_FIXED_ONE = {"train_freq": 1, "gradient_steps": 1}


@dataclass(frozen=True)
class FleetRun:
    """One run of a fleet: what :func:`~highway_crosswalk.training.sb3.train` would get as
    arguments.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped (training and evaluation).
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param seed: the run's seed, used as ``train`` uses it
        (:func:`~highway_crosswalk.training.common.run_seeds`: env, AV model seed, pedestrian
        seed + 10,000, evaluation seed + 1,000,000).
    :param out: the run directory.
    :param episodes: training episodes of this run (None: the fleet's ``episodes``).
    """

    setting: str
    ped_noise: float
    av_noise: float = PAPER_AV_NOISE
    seed: int = 0
    out: str | os.PathLike[str] = "run"
    episodes: int | None = None


@dataclass
class _RunState:
    """One run inside a fleet: its environment, its members, and its episode in progress."""

    run: FleetRun
    setting: Setting
    env: CrosswalkEnv
    agents: tuple[str, ...]
    members: dict[str, int]
    episodes: int
    rundir: RunDir
    done: int = 0
    obs: dict[str, np.ndarray] = field(default_factory=dict)
    active: dict[str, bool] = field(default_factory=dict)
    stats: dict[str, dict[str, float]] = field(default_factory=dict)
    logs: dict[str, EpisodeLog] = field(default_factory=dict)
    start_episode: bool = True

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (fleet checkpoints) without the open log files."""
        return {**self.__dict__, "logs": {}}

    @property
    def seeds(self) -> dict[str, int]:
        """The run's seeds by use (:func:`~highway_crosswalk.training.common.run_seeds`)."""
        return run_seeds(int(self.run.seed))


def _checked_run(i: int, spec: FleetRun | Mapping[str, Any]) -> FleetRun:
    """Run ``i`` of a fleet as a :class:`FleetRun`, its noises, seed and episodes checked."""
    run = spec if isinstance(spec, FleetRun) else FleetRun(**dict(spec))
    try:
        check_run_arguments(run.ped_noise, run.av_noise, run.seed)
        if run.episodes is not None:
            check_positive_int("episodes", run.episodes)
    except ValueError as error:
        raise ValueError(f"FleetRun {i}: {error}") from None
    return run


class FleetTrainer:
    """Train the learners of many runs in lock-step (see the module docstring).

    :param runs: the runs (:class:`FleetRun` or mappings of its fields); settings 1 and 2 only.
    :param episodes: episodes per run where a run does not set its own (default 8,000).
    :param eval_episodes: episodes of each run's final evaluation with eta = 0.5 m (default
        10,000, as :func:`~highway_crosswalk.training.sb3.train`; 0 skips it and writes no
        eval.json).
    :param device: torch device, 'cpu' (default) or 'cuda'.
    :param progress: show one tqdm bar over the whole fleet (default True).
    :param progress_position: the bar's line (tqdm ``position``; default 0), for fleets trained
        side by side.
    :param overwrite: replace runs already in the run directories (only a run's own files).
    :param torch_threads: ``torch.set_num_threads`` (default 1); None leaves it.
    :param flush_denormals: flush subnormal floats to zero during each joint step (default
        True, the fleet's own choice: see
        :func:`~highway_crosswalk.training.fleet.networks.flushed_denormals`; SB3 and
        ``train()`` do not). It changes no result above 1.2e-38; False leaves the CPU as it is.
    :param checkpoint: a file to keep the whole fleet's state in (default None: none). While
        :meth:`train` runs it is rewritten every ``checkpoint_every`` seconds (networks, Adam
        states, replay buffers, generators, counters and each run's environment mid-episode);
        it is deleted once the fleet has finished.
    :param checkpoint_every: seconds of training between checkpoints (default 600). An
        interrupt (Ctrl-C, SIGINT) also writes one before :meth:`train` stops.
    :param resume: continue from ``checkpoint`` if that file exists (else start afresh). The
        resumed fleet plays on exactly as the interrupted one would have (same logs, same
        weights); the runs, episodes and hyperparameters must be those the checkpoint was
        written with. The checkpoint is a pickle of the fleet's objects: resume it with the
        same version of this package, and load only your own.
    :param snapshot_every: also save each learner's model every this many episodes of its run,
        as ``RUN/snapshots/ep<episodes>_<agent>.zip`` (default None: no snapshots), to see when
        in training a run learns or degrades.
    :param hyperparams: :class:`CrosswalkDQN` arguments for every learner (fleet-wide).
    :raises ValueError: for a bad run, setting, device or hyperparameter, or a run directory
        that already holds a run (without ``overwrite``).
    """

    def __init__(
        self,
        runs: Sequence[FleetRun | Mapping[str, Any]],
        episodes: int = PAPER_TRAIN_EPISODES,
        eval_episodes: int = PAPER_EVAL_EPISODES,
        device: str = "cpu",
        progress: bool = True,
        overwrite: bool = False,
        torch_threads: int | None = 1,
        progress_position: int = 0,
        flush_denormals: bool = True,
        checkpoint: str | os.PathLike[str] | None = None,
        checkpoint_every: float = 600.0,
        resume: bool = False,
        snapshot_every: int | None = None,
        **hyperparams: Any,
    ) -> None:
        if not runs:
            raise ValueError("A fleet needs at least one run.")
        if device not in DEVICES and not str(device).startswith("cuda:"):
            raise ValueError(f"device must be one of {list(DEVICES)}; got {device!r}.")
        if str(device).startswith("cuda") and not th.cuda.is_available():
            raise ValueError(
                f"device {device!r} asked for but torch sees no CUDA device; use 'cpu'."
            )
        episodes = check_positive_int("episodes", episodes)
        eval_episodes = check_int("eval_episodes", eval_episodes, 0)
        hyper = resolve_hyperparams(hyperparams)
        for key, wanted in _FIXED_ONE.items():
            if hyper[key] != wanted:
                raise ValueError(
                    f"The fleet takes one gradient step per env step: {key} must be "
                    f"{wanted}; got {hyper[key]!r}."
                )
        rate = hyper["learning_rate"]
        if isinstance(rate, bool) or not isinstance(rate, (int, float)):
            raise ValueError(f"The fleet needs a constant learning_rate (a number); got {rate!r}.")
        self.hyper = hyper
        self.episodes = episodes
        self.eval_episodes = eval_episodes
        self.device = str(device)
        self.progress = progress
        self.progress_position = int(progress_position)
        self.flush_denormals = bool(flush_denormals)
        if (
            isinstance(checkpoint_every, bool)
            or not isinstance(checkpoint_every, (int, float))
            or not (checkpoint_every > 0)
        ):
            raise ValueError(
                f"checkpoint_every must be a number of seconds > 0; got {checkpoint_every!r}."
            )
        if resume and checkpoint is None:
            raise ValueError("resume needs a checkpoint path to resume from.")
        if resume and overwrite:
            raise ValueError("resume and overwrite exclude each other: pick one.")
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.checkpoint_every = float(checkpoint_every)
        self.resume = bool(resume)
        self.seconds_before = 0.0  # training time of the sessions before a resumed checkpoint
        self.snapshot_every = (
            None if snapshot_every is None else check_positive_int("snapshot_every", snapshot_every)
        )
        self.overwrite = overwrite
        if torch_threads is not None:
            th.set_num_threads(int(torch_threads))
        self.torch_threads = torch_threads
        self.runs: list[_RunState] = []
        seeds: dict[str, list[int]] = {"av": [], "pedestrian": []}
        spaces: dict[str, list[tuple[Any, Any]]] = {"av": [], "pedestrian": []}
        seen_dirs: set[Path] = set()
        for i, spec in enumerate(runs):
            run = _checked_run(i, spec)
            setting = get_setting(str(run.setting))
            if not setting.learners:
                raise ValueError(
                    f"FleetRun {i}: setting {setting.name} has no learner; the fleet "
                    "trains settings 1 and 2."
                )
            rundir = RunDir(run.out)
            resolved = rundir.path.resolve()
            if resolved in seen_dirs:
                raise ValueError(f"Two fleet runs write to the same directory {str(run.out)!r}.")
            seen_dirs.add(resolved)
            env = make_training_env(setting, float(run.ped_noise), float(run.av_noise))
            state = _RunState(
                run=run,
                setting=setting,
                env=env,
                agents=tuple(setting.learners),
                members={},
                episodes=run.episodes or episodes,
                rundir=rundir,
            )
            for agent in state.agents:
                state.members[agent] = len(seeds[agent])
                seeds[agent].append(state.seeds[agent])
                spaces[agent].append(learner_spaces(env, agent))
            self.runs.append(state)
        self.fleets: dict[str, Learners] = {}
        for agent in seeds:
            if seeds[agent]:
                self.fleets[agent] = build_learners(
                    agent, seeds[agent], spaces[agent], hyper, self.device
                )

    # ------------------------------------------------------------ run directories

    def open_runs(self) -> None:
        """Create (or, with ``overwrite``, clear) every run directory, write its config.json,
        status.json and CSV log headers; :meth:`train` calls it, :meth:`step` needs it."""
        for state in self.runs:  # every directory checked before any is written
            state.rundir.prepare(resume=False, overwrite=self.overwrite)
        members = {agent: fleet.net.members for agent, fleet in self.fleets.items()}
        for state in self.runs:
            run = state.run
            state.rundir.write_config(
                run_config(
                    state.setting,
                    state.env,
                    float(run.ped_noise),
                    float(run.av_noise),
                    int(run.seed),
                    state.episodes,
                    self.hyper,
                    self.eval_episodes,
                    self.torch_threads,
                    "fleet",
                    checkpoint_every=None,
                    fleet={"runs": len(self.runs), "device": self.device, "members": members},
                )
            )
            state.rundir.write_status(0, state.episodes, False, trainer="fleet")
            state.logs = state.rundir.open_episode_logs(state.agents)

    def _close_logs(self) -> None:
        """Close every run's open CSV logs (the end of a session, or a fleet dropped)."""
        for state in self.runs:
            for log in state.logs.values():
                log.close()
            state.logs = {}

    # ------------------------------------------------------------ the loop

    def _start_episode(self, state: _RunState) -> None:
        env = state.env
        env.reset(seed=state.seeds["env"] if state.done == 0 else None)
        for agent in state.agents:
            fleet, k = self.fleets[agent], state.members[agent]
            state.obs[agent] = env.observe_agent(agent)
            state.active[agent] = True
            state.stats[agent] = {
                "ret": 0.0,
                "length": 0,
                "epsilon": fleet.schedule(int(fleet.episode_num[k])),
            }
            fleet.losses[k] = []
        state.start_episode = False

    def _end_episode(self, state: _RunState, truncated: bool) -> None:
        env = state.env
        for agent in state.agents:
            fleet, k = self.fleets[agent], state.members[agent]
            fleet.episode_num[k] += 1
            losses = fleet.losses[k]
            state.logs[agent].write(
                EpisodeRecord(
                    episode=state.done,
                    ret=state.stats[agent]["ret"],
                    length=int(state.stats[agent]["length"]),
                    collision=bool(env.collision),
                    arrived=bool(env.av.arrived if agent == "av" else env.pedestrian.arrived),
                    timeout=bool(truncated),
                    epsilon=state.stats[agent]["epsilon"],
                    mean_loss=float(np.mean(losses)) if losses else None,
                    timesteps=int(fleet.num_timesteps[k]),
                )
            )
        state.done += 1
        state.start_episode = True
        if (
            self.snapshot_every
            and state.done % self.snapshot_every == 0
            and state.done < state.episodes
        ):
            for agent in state.agents:
                path = state.rundir.snapshot_path(agent, state.done)
                path.parent.mkdir(exist_ok=True)
                self.member_model(agent, state.members[agent]).save(path)

    def step(self) -> int:
        """One joint step of every unfinished run; returns how many episodes ended."""
        with flushed_denormals(self.flush_denormals):
            return self._joint_step()

    def _joint_step(self) -> int:
        live = [s for s in self.runs if s.done < s.episodes]
        for state in live:
            if state.start_episode:
                self._start_episode(state)
        actions: dict[tuple[int, str], int] = {}
        for agent, fleet in self.fleets.items():
            acting = [(i, s) for i, s in enumerate(live) if agent in s.agents and s.active[agent]]
            if not acting:
                continue
            members = [s.members[agent] for _, s in acting]
            obs = np.stack([s.obs[agent] for _, s in acting]).astype(np.float32)
            chosen = fleet.act(members, obs)
            for (i, _), a in zip(acting, chosen, strict=True):
                actions[(i, agent)] = int(a)
        transitions: dict[str, list[tuple[Any, ...]]] = {agent: [] for agent in self.fleets}
        ended = []
        for i, state in enumerate(live):
            both = state.env.config["controlled"] == "both"
            if both:
                joint: Any = (actions.get((i, "av"), 0), actions.get((i, "pedestrian"), 0))
            else:
                joint = actions.get((i, state.agents[0]), 0)
            _, _, terminated, truncated, info = state.env.step(joint)
            for agent in state.agents:
                if not state.active[agent]:
                    continue
                index = AGENT_INDEX[agent]
                reward = float(info["agents_rewards"][index])
                agent_terminal = bool(info["agents_terminated"][index])
                agent_truncated = bool(truncated) and not agent_terminal
                next_obs = state.env.observe_agent(agent)
                transitions[agent].append(
                    (
                        state.members[agent],
                        state.obs[agent],
                        next_obs,
                        actions[(i, agent)],
                        reward,
                        agent_terminal or agent_truncated,
                        agent_truncated,
                    )
                )
                state.stats[agent]["ret"] += reward
                state.stats[agent]["length"] += 1
                state.obs[agent] = next_obs
                if agent_terminal:
                    state.active[agent] = False
            if terminated or truncated:
                ended.append((state, bool(truncated)))
        for agent, rows in transitions.items():
            if not rows:
                continue
            cols = list(
                zip(*rows, strict=True)
            )  # member, obs, next_obs, action, reward, done, timeout
            self.fleets[agent].step(
                [int(m) for m in cols[0]],
                np.stack(cols[1]).astype(np.float32),
                np.stack(cols[2]).astype(np.float32),
                np.asarray(cols[3], dtype=np.int64),
                np.asarray(cols[4], dtype=np.float32),
                np.asarray(cols[5], dtype=np.float32),
                np.asarray(cols[6], dtype=np.float32),
            )
        for state, truncated in ended:
            self._end_episode(state, truncated)
        return len(ended)

    def train(self) -> list[TrainingResult]:
        """Train every run to its episodes, save its models and evaluation; one result per run.

        With ``resume`` and an existing ``checkpoint``, continues from it; with a
        ``checkpoint``, saves one every ``checkpoint_every`` seconds.

        :raises CheckpointMismatch: if the checkpoint to resume is another fleet's.
        """
        if self.resume and self.checkpoint is not None and self.checkpoint.is_file():
            self.load_checkpoint(self.checkpoint)
        else:
            self.open_runs()
        total = sum(s.episodes for s in self.runs)
        bar = tqdm(
            total=total,
            initial=sum(s.done for s in self.runs),
            disable=not self.progress,
            unit="ep",
            dynamic_ncols=True,
            position=self.progress_position,
            desc=f"fleet of {sum(f.net.members for f in self.fleets.values())} learners",
        )
        start = time.perf_counter()
        with contextlib.ExitStack() as stack:
            # with a checkpoint, an interrupt waits for the joint step to end (a checkpoint of
            # a half-done step could not be resumed exactly)
            interrupted = stack.enter_context(deferred_interrupt()) if self.checkpoint else [False]
            self._train_loop(bar, start, interrupted)
        session = time.perf_counter() - start
        until = time.time()  # when the training ended (before the evaluations)
        results = [self._finish(state, session, until) for state in self.runs]
        if self.checkpoint is not None:
            self.checkpoint.unlink(missing_ok=True)
        return results

    def _train_loop(self, bar: Any, start: float, interrupted: list[bool]) -> None:
        """Joint steps until every run is done; checkpoints when due and on an interrupt."""
        last_checkpoint = start
        try:
            while any(s.done < s.episodes for s in self.runs):
                ended = self.step()
                if ended:
                    bar.update(ended)
                    bar.set_postfix(slowest=min(s.done for s in self.runs), refresh=False)
                due = time.perf_counter() - last_checkpoint >= self.checkpoint_every
                if self.checkpoint is not None and (due or interrupted[0]):
                    self.save_checkpoint(
                        self.checkpoint, self.seconds_before + time.perf_counter() - start
                    )
                    last_checkpoint = time.perf_counter()
                if interrupted[0]:  # Ctrl-C, now between two joint steps: checkpointed, stop
                    raise KeyboardInterrupt
        finally:
            bar.close()
            self._close_logs()

    # ------------------------------------------------------------ checkpoints

    def save_checkpoint(self, path: str | os.PathLike[str], seconds: float = 0.0) -> None:
        """Write the whole fleet's state to ``path``
        (:func:`~highway_crosswalk.training.fleet.checkpoint.save_checkpoint`).

        :param path: the checkpoint file.
        :param seconds: training time so far (all sessions).
        """
        fleet_checkpoint.save_checkpoint(self, path, seconds)

    def load_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Continue from the checkpoint at ``path``
        (:func:`~highway_crosswalk.training.fleet.checkpoint.load_checkpoint`).

        :param path: the checkpoint file.
        :raises CheckpointMismatch: if it was written for another fleet or by another version.
        """
        fleet_checkpoint.load_checkpoint(self, path)

    # ------------------------------------------------------------ finishing

    def member_model(
        self, agent: str, member: int, spaces: tuple[Any, Any] | None = None
    ) -> CrosswalkDQN:
        """Member ``member`` of the ``agent`` fleet as a :class:`CrosswalkDQN` (weights, Adam
        state, counters and generator states copied in; the replay buffer is not).

        :param agent: 'av' or 'pedestrian'.
        :param member: the member's index in that fleet.
        :param spaces: (observation space, action space); None: its run's env's.
        """
        fleet = self.fleets[agent]
        if spaces is None:
            state = next(s for s in self.runs if s.members.get(agent) == member)
            spaces = learner_spaces(state.env, agent)
        model = member_dqn(agent, fleet.seeds[member], spaces, self.hyper)
        fleet.export_member(member, model)
        return model

    def _finish(self, state: _RunState, session: float, until: float) -> TrainingResult:
        """Save the run's models, evaluate them and mark it finished."""
        rundir, run = state.rundir, state.run
        paths = {}
        for agent in state.agents:
            model = self.member_model(agent, state.members[agent])
            paths[agent] = rundir.model_path(agent)
            model.save(paths[agent])
        evaluation = None
        if self.eval_episodes > 0:
            evaluation = final_evaluation(
                state.setting,
                float(run.ped_noise),
                float(run.av_noise),
                int(run.seed),
                paths,
                self.eval_episodes,
                progress=False,
            )
            rundir.write_eval(evaluation)
        rundir.write_status(
            state.done,
            state.episodes,
            True,
            trainer="fleet",
            timesteps={
                a: int(self.fleets[a].num_timesteps[state.members[a]]) for a in state.agents
            },
            last_session_seconds=round(session, 3),
            # the whole fleet's training time, over all its sessions, and when it ended
            train_seconds=round(self.seconds_before + session, 3),
            trained_until=round(until, 1),
        )
        return TrainingResult(rundir.path, state.done, paths, evaluation, finished=True)


def train_fleet(
    runs: Sequence[FleetRun | Mapping[str, Any]], **options: Any
) -> list[TrainingResult]:
    """Train ``runs`` as one fleet and write each run directory: ``FleetTrainer(runs,
    **options).train()``.

    :param runs: the runs (:class:`FleetRun` or mappings of its fields).
    :param options: :class:`FleetTrainer`'s keyword arguments (episodes, evaluation, device,
        checkpoints, snapshots) and the learners' hyperparameters.
    :returns: one :class:`~highway_crosswalk.training.common.TrainingResult` per run, in order.
    """
    return FleetTrainer(runs, **options).train()


__all__ = ["DEVICES", "CheckpointMismatch", "FleetRun", "FleetTrainer", "train_fleet"]
