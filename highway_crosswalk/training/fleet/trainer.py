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
exactly where it was. With ``slots=N`` at most N runs train at a time, a pending run taking
the members of one that has finished (:mod:`~highway_crosswalk.training.fleet.slots`).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from tqdm.auto import tqdm

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.common.checks import (
    check_choice,
    check_int,
    check_positive_int,
    check_positive_number,
)
from highway_crosswalk.common.extras import require
from highway_crosswalk.common.interrupts import deferred_interrupt
from highway_crosswalk.common.locks import exclusive
from highway_crosswalk.common.rundir import EpisodeRecord
from highway_crosswalk.envs.actions import AGENT_INDEX
from highway_crosswalk.envs.settings import (
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
)
from highway_crosswalk.evaluation.evaluator import ENGINES
from highway_crosswalk.training.common import (
    AVERAGING,
    DEFAULT_VALIDATE_EVERY,
    SELECTIONS,
    TrainingResult,
    average_due,
    check_env_options,
    keep_for_average,
    learner_spaces,
    learning_agents,
    validate_and_keep,
)
from highway_crosswalk.training.fleet import checkpoint as fleet_checkpoint
from highway_crosswalk.training.fleet import run_files
from highway_crosswalk.training.fleet import slots as fleet_slots
from highway_crosswalk.training.fleet.checkpoint import CheckpointMismatch
from highway_crosswalk.training.fleet.engines import ENV_ENGINES, joint_actions, make_engine
from highway_crosswalk.training.fleet.finishing import finish_run
from highway_crosswalk.training.fleet.learners import Learners, member_dqn
from highway_crosswalk.training.fleet.networks import PRECISIONS
from highway_crosswalk.training.fleet.numerics import flushed_denormals, resolved_precision
from highway_crosswalk.training.fleet.runs import FleetRun, RunState, checked_hyper
from highway_crosswalk.training.options import OPTIONS

#: Devices the fleet runs on.
DEVICES = ("cpu", "cuda")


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
        :func:`~highway_crosswalk.training.fleet.numerics.flushed_denormals`; SB3 and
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
        written with. The checkpoint is a pickle of the fleet's objects, signed with this
        user's key and loaded only where that key verifies it
        (:mod:`~highway_crosswalk.training.fleet.checkpoint`).
    :param snapshot_every: also save each learner's model every this many episodes of its run,
        as ``RUN/snapshots/ep<episodes>_<agent>.zip`` (default None: no snapshots), to see when
        in training a run learns or degrades.
    :param select: which models a run keeps as ``av.zip`` / ``pedestrian.zip`` and evaluates:
        'final' (default here, the paper's: the models after the last episode; ``train()``,
        ``sweep`` and ``tune`` default to the options table's 'validated-average'), 'best' (the
        models of the best periodic validation, :func:`~highway_crosswalk.training.common.
        validation_score`) or 'average' (each learner's online weights averaged over its
        models after the last 2,000 episodes, every 500:
        :func:`~highway_crosswalk.training.common.averaged_model`); with 'best' and
        'average' the final ones go to ``RUN/final/``.
    :param validate_every: validate each run every this many of its episodes, and after its
        last (default None: never; 500 where ``select="best"``), on ``validation_episodes``
        episodes from the run's validation seed, disjoint from the final evaluation's; each
        validation is a row of ``RUN/validation.csv`` and the best models so far are kept in
        ``RUN/best/``.
    :param validation_episodes: episodes of each validation (default 500).
    :param precision: 'fp32' (default) or 'bf16': the update's matrix products in bfloat16,
        weights, gradients, Adam and the loss in float32
        (:class:`~highway_crosswalk.training.fleet.networks.StackedDQN`); fp32, with a notice,
        on a device without bfloat16 units; bf16 is not bit for bit a run alone.
    :param on_validation: called after each validation as ``on_validation(run, episodes,
        metrics)`` (the run's index in ``runs``, its episodes so far, the validation's
        ``EvaluationResult.to_dict()``), e.g. to report a trial's intermediate value; it may
        call :meth:`stop_run`. Default None.
    :param slots: train at most this many runs at a time (runs, not learners: a setting-2
        run counts once), the first ones of ``runs``; as one ends (trained, saved, evaluated)
        the next pending run takes over its members, started as in a fleet of its own, so it
        trains exactly as it would there (:mod:`~highway_crosswalk.training.fleet.slots`).
        Default None: all runs at once (also where ``slots`` is no fewer than the runs).
    :param turns: setting-2 runs learn in turns of this many episodes after their first
        ``epsilon_decay_end`` (both learn there), one learner frozen (acting and storing, no
        gradient step) while the other learns, the AV's turn last; as
        :func:`~highway_crosswalk.training.sb3.train`'s ``turns``
        (:func:`~highway_crosswalk.training.common.learning_agents`). Default None: both
        learn at every step. A fleet with ``turns`` trains setting-2 runs only.
    :param env_options: further environment keys of every run's training, validations and
        final evaluation, e.g. ``{"pedestrian_stops": "sidewalk"}``; as
        :func:`~highway_crosswalk.training.sb3.train`'s ``env_options``
        (:func:`~highway_crosswalk.training.common.check_env_options`). Default None.
    :param eval_engine: validations' and evaluations' engine, as ``train``'s (default 'reference').
    :param env_engine: what steps the runs' training episodes: 'reference' (default, a
        highway-env env per run, as ``train``) or 'vector' (each setting's runs as one
        batch, episode e of a run drawing the counter-based numbers of its env seed and e;
        :mod:`~highway_crosswalk.training.fleet.engines`).
    :param opponents: setting-1 runs meet a pedestrian drawn per episode from this training
        population (``"train-v1"``; needs ``env_engine="vector"``,
        :mod:`~highway_crosswalk.training.fleet.opponents`). Default None: the TTC rule.
    :param ped_noise_mix: each training episode's alpha_ped drawn from these levels (vector
        engine); validations and evaluations keep each run's own. Default None: its own.
    :param tensorboard: write each run's TensorBoard event files to ``RUN/tensorboard/<agent>/``
        (per episode: return, length, collision, arrival, timeout, epsilon and the mean loss;
        default False; needs the ``tensorboard`` extra).
    :param on_episode: called after every episode of every run as ``on_episode(run,
        episodes, records)`` (the run's index in ``runs``, its episodes so far, one
        :class:`~highway_crosswalk.common.rundir.EpisodeRecord` per learner); returning
        False stops the whole training there: with a ``checkpoint`` it is written, so that
        ``resume=True`` continues, and :meth:`train` returns unfinished results. Default None.
    :param hyperparams: :class:`CrosswalkDQN` arguments for every learner (fleet-wide).
    :raises ValueError: for a bad run, setting, device, slots or hyperparameter, or a run
        directory that already holds a run (without ``overwrite``).
    """

    # the attributes the fleet's helper modules read (declared: they import this one)
    select: str
    validate_every: int | None
    validation_episodes: int
    precision: str
    asked_precision: str
    snapshot_every: int | None
    checkpoint: Path | None
    checkpoint_every: float
    resume: bool
    overwrite: bool
    seconds_before: float
    session_start: float
    torch_threads: int | None
    on_validation: Callable[[int, int, dict[str, Any]], None] | None
    engine: Any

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
        select: str = "final",
        validate_every: int | None = None,
        validation_episodes: int = OPTIONS["validation_episodes"].default,
        precision: str = "fp32",
        on_validation: Callable[[int, int, dict[str, Any]], None] | None = None,
        slots: int | None = None,
        turns: int | None = None,
        env_options: Mapping[str, Any] | None = None,
        eval_engine: str = OPTIONS["eval_engine"].default,
        env_engine: str = OPTIONS["env_engine"].default,
        opponents: str | None = OPTIONS["opponents"].default,
        ped_noise_mix: Sequence[float] | None = OPTIONS["ped_noise_mix"].default,
        tensorboard: bool = False,
        on_episode: Callable[[int, int, dict[str, EpisodeRecord]], bool | None] | None = None,
        **hyperparams: Any,
    ) -> None:
        if not runs:
            raise ValueError("A fleet needs at least one run.")
        self.env_options = check_env_options(env_options)
        self.eval_engine = check_choice("eval_engine", eval_engine, ENGINES)
        self.env_engine = check_choice("env_engine", env_engine, ENV_ENGINES)
        self.opponents = OPTIONS["opponents"].check(opponents)
        self.ped_noise_mix = OPTIONS["ped_noise_mix"].check(ped_noise_mix)
        if tensorboard:
            require("tensorboard", "tensorboard", "TensorBoard logs", "or pass tensorboard=False")
        self.tensorboard = bool(tensorboard)
        self.on_episode = on_episode
        self.paused = False  # on_episode asked to stop: checkpointed, resumable
        self.tensorboard_logs = run_files.TensorBoardLogs()
        self.slots = fleet_slots.checked_slots(slots, len(runs))
        if device not in DEVICES and not str(device).startswith("cuda:"):
            raise ValueError(f"device must be one of {list(DEVICES)}; got {device!r}.")
        if str(device).startswith("cuda") and not th.cuda.is_available():
            raise ValueError(
                f"device {device!r} asked for but torch sees no CUDA device; use 'cpu'."
            )
        episodes = check_positive_int("episodes", episodes)
        eval_episodes = check_int("eval_episodes", eval_episodes, 0)
        self.hyper = checked_hyper(hyperparams)
        self.episodes = episodes
        self.eval_episodes = eval_episodes
        self.device = str(device)
        self.progress = progress
        self.progress_position = int(progress_position)
        self.flush_denormals = bool(flush_denormals)
        checkpoint_every = check_positive_number("checkpoint_every", checkpoint_every)  # [s]
        if resume and checkpoint is None:
            raise ValueError("resume needs a checkpoint path to resume from.")
        if resume and overwrite:
            raise ValueError("resume and overwrite exclude each other: pick one.")
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.checkpoint_every = float(checkpoint_every)
        self.resume = bool(resume)
        self.seconds_before = 0.0  # training time of the sessions before a resumed checkpoint
        self.session_start = time.perf_counter()  # (train() sets it as it starts)
        self.snapshot_every = (
            None if snapshot_every is None else check_positive_int("snapshot_every", snapshot_every)
        )
        self.select = check_choice("select", select, SELECTIONS)
        if validate_every is None and select == "best":
            validate_every = DEFAULT_VALIDATE_EVERY
        self.validate_every = (
            None if validate_every is None else check_positive_int("validate_every", validate_every)
        )
        self.validation_episodes = check_positive_int("validation_episodes", validation_episodes)
        self.on_validation = on_validation
        precision = self.asked_precision = check_choice("precision", precision, PRECISIONS)
        self.precision = resolved_precision(precision, self.device)  # (bf16 needs its units)
        self.overwrite = overwrite
        if torch_threads is not None:
            th.set_num_threads(int(torch_threads))
        self.torch_threads = torch_threads
        self.turns: int | None = None
        self.runs: list[RunState] = run_files.run_states(self, runs, turns, episodes)
        self.fleets: dict[str, Learners] = fleet_slots.build_stacks(
            self.runs, self.slots, self.device, self.precision
        )
        self.engine = make_engine(self.env_engine, self.runs, self.opponents, self.ped_noise_mix)

    def _learner(self, state: RunState, agent: str) -> tuple[Learners, int]:
        """The stack of ``state``'s learner ``agent`` and its index there."""
        return self.fleets[state.stacks[agent]], state.members[agent]

    # ------------------------------------------------------------ run directories

    def open_runs(self) -> None:
        """Create (or, with ``overwrite``, clear) every run directory, write its config.json,
        status.json and CSV log headers; :meth:`train` calls it, :meth:`step` needs it."""
        for state in self.runs:  # every directory checked before any is written
            state.rundir.prepare(resume=False, overwrite=self.overwrite)
        for state in self.runs:
            self.open_run(state)

    def open_run(self, state: RunState) -> None:
        """Write the run's config.json and status.json, and open its CSV logs where it holds
        members (a pending run of a fleet with slots opens them once it takes its place):
        :func:`~highway_crosswalk.training.fleet.run_files.open_run`."""
        run_files.open_run(self, state)

    def _close_logs(self) -> None:
        """Close every run's open CSV logs and TensorBoard writers (the end of a session, or a
        fleet dropped)."""
        for state in self.runs:
            for log in state.logs.values():
                log.close()
            state.logs = {}
        self.tensorboard_logs.close()

    # ------------------------------------------------------------ the loop

    def _start_episodes(self, states: list[RunState]) -> None:
        for state, observations in zip(states, self.engine.start(states), strict=True):
            for agent in state.agents:
                fleet, k = self._learner(state, agent)
                state.obs[agent] = observations[agent]
                state.active[agent] = True
                state.stats[agent] = {"ret": 0.0, "length": 0, "epsilon": fleet.epsilon(k)}
                fleet.losses[k] = []
            state.start_episode = False

    def _end_episode(self, state: RunState, truncated: bool) -> None:
        collision, av_arrived, ped_arrived = self.engine.ended(state)
        records = {}
        for agent in state.agents:
            fleet, k = self._learner(state, agent)
            fleet.episode_num[k] += 1
            losses = fleet.losses[k]
            records[agent] = EpisodeRecord(
                episode=state.done,
                ret=state.stats[agent]["ret"],
                length=int(state.stats[agent]["length"]),
                collision=collision,
                arrived=av_arrived if agent == "av" else ped_arrived,
                timeout=bool(truncated),
                epsilon=state.stats[agent]["epsilon"],
                mean_loss=float(np.mean(losses)) if losses else None,
                timesteps=int(fleet.num_timesteps[k]),
            )
            state.logs[agent].write(records[agent])
        if self.tensorboard:
            self.tensorboard_logs.write(state.rundir.path, records)
        self._after_episode(state)
        if self.on_episode is not None:
            if self.on_episode(self.runs.index(state), state.done, records) is False:
                self.paused = True

    def _after_episode(self, state: RunState) -> None:
        """Count the episode; snapshots, models kept for averaging and validations when due."""
        state.done += 1
        state.start_episode = True
        if self.snapshot_every and state.done % self.snapshot_every == 0 and state.training:
            for agent in state.agents:
                path = state.rundir.snapshot_path(agent, state.done)
                path.parent.mkdir(exist_ok=True)
                self.run_model(state, agent).save(path)
        if self.select in AVERAGING and state.training and average_due(state.done, state.episodes):
            keep_for_average(
                state.rundir, state.done, {a: self.run_model(state, a) for a in state.agents}
            )
        if self.validate_every and (
            state.done % self.validate_every == 0 or state.done == state.episodes
        ):
            self._validate(state)

    def _validate(self, state: RunState) -> None:
        """Validate the run's learners as they are now; keep them in RUN/best/ if they are
        the best so far."""
        run = state.run
        best = (
            None if state.best_score is None else (state.best_score, int(state.best_episode or 0))
        )
        best, metrics = validate_and_keep(
            state.rundir,
            state.setting,
            float(run.ped_noise),
            float(run.av_noise),
            int(run.seed),
            {agent: self.run_model(state, agent) for agent in state.agents},
            self.validation_episodes,
            state.done,
            best,
            self.env_options,
            self.eval_engine,
        )
        if best is not None:
            state.best_score, state.best_episode = best
        if self.on_validation is not None:
            self.on_validation(self.runs.index(state), state.done, metrics)

    def stop_run(self, index: int) -> None:
        """Stop run ``index`` (of ``runs``) where it is: it trains no more episodes (an
        episode in progress is dropped), and :meth:`train` saves its models as they are,
        skips its final evaluation and marks it unfinished. Between joint steps, or from
        ``on_validation``."""
        state = self.runs[index]
        state.stopped = True
        state.start_episode = True

    def step(self) -> int:
        """One joint step of every unfinished run; returns how many episodes ended. With
        ``slots``, the runs that ended are then finished and pending ones take their places
        (:func:`~highway_crosswalk.training.fleet.slots.refill`)."""
        with flushed_denormals(self.flush_denormals):
            ended = self._joint_step()
        fleet_slots.refill(self)  # (unflushed: new members start as in a fleet of their own)
        return ended

    def _joint_step(self) -> int:
        live = [s for s in self.runs if s.training and s.members]
        starting = [s for s in live if s.start_episode]
        if starting:
            self._start_episodes(starting)
        actions: dict[tuple[int, str], int] = {}
        for name, fleet in self.fleets.items():
            agent = fleet.agent
            acting = [
                (i, s)
                for i, s in enumerate(live)
                if s.stacks.get(agent) == name and s.active[agent]
            ]
            if not acting:
                continue
            members = [s.members[agent] for _, s in acting]
            obs = np.stack([s.obs[agent] for _, s in acting]).astype(np.float32)
            chosen = fleet.act(members, obs)
            for (i, _), a in zip(acting, chosen, strict=True):
                actions[(i, agent)] = int(a)
        transitions: dict[str, list[tuple[Any, ...]]] = {name: [] for name in self.fleets}
        # who takes gradient steps in each run's episode (all, unless the run learns in turns)
        learning = [
            learning_agents(
                s.agents, s.done, s.episodes, self.turns, int(s.hyper["epsilon_decay_end"])
            )
            for s in live
        ]
        ended = []
        outcomes = self.engine.step(live, joint_actions(live, actions))
        for i, (state, outcome) in enumerate(zip(live, outcomes, strict=True)):
            terminated, truncated = outcome.terminated, outcome.truncated
            for agent in state.agents:
                if not state.active[agent]:
                    continue
                index = AGENT_INDEX[agent]
                reward = outcome.rewards[index]
                agent_terminal = outcome.agents_terminated[index]
                agent_truncated = truncated and not agent_terminal
                next_obs = outcome.next_obs[agent]
                transitions[state.stacks[agent]].append(
                    (
                        agent in learning[i],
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
                ended.append((state, truncated))
        for name, rows in transitions.items():
            if not rows:
                continue
            # learns, member, obs, next_obs, action, reward, done, timeout
            cols = list(zip(*rows, strict=True))
            self.fleets[name].step(
                [int(m) for m in cols[1]],
                np.stack(cols[2]).astype(np.float32),
                np.stack(cols[3]).astype(np.float32),
                np.asarray(cols[4], dtype=np.int64),
                np.asarray(cols[5], dtype=np.float32),
                np.asarray(cols[6], dtype=np.float32),
                np.asarray(cols[7], dtype=np.float32),
                learns=np.asarray(cols[0], dtype=bool),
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
        with contextlib.ExitStack() as held:  # one process per run directory
            for state in self.runs:
                held.enter_context(exclusive(state.rundir.path, "a fleet"))
            return self._train()

    def _train(self) -> list[TrainingResult]:
        if self.resume and self.checkpoint is not None and self.checkpoint.is_file():
            self.load_checkpoint(self.checkpoint)
        else:
            self.open_runs()
        fleet_slots.refill(self)  # (with slots: runs stopped before any step are finished)
        total = sum(s.episodes for s in self.runs)
        bar = tqdm(
            total=total,
            initial=sum(s.done for s in self.runs),
            disable=not self.progress,
            unit="ep",
            dynamic_ncols=True,
            position=self.progress_position,
            desc=(
                f"train setting {self.runs[0].setting.name}"
                if len(self.runs) == 1
                else f"fleet of {sum(f.net.members for f in self.fleets.values())} learners"
            ),
        )
        start = self.session_start = time.perf_counter()
        with contextlib.ExitStack() as stack:
            # with a checkpoint, an interrupt waits for the joint step to end (a checkpoint of
            # a half-done step could not be resumed exactly)
            interrupted = stack.enter_context(deferred_interrupt()) if self.checkpoint else [False]
            self._train_loop(bar, start, interrupted)
        session = time.perf_counter() - start
        if self.paused:
            return [self._paused_result(s) for s in self.runs]
        until = time.time()  # when the training ended (before the evaluations)
        results = [  # (with slots, each run was finished as it ended)
            fleet_slots.finished_result(s) if s.finished else self._finish(s, session, until)
            for s in self.runs
        ]
        if self.checkpoint is not None:
            self.checkpoint.unlink(missing_ok=True)
        return results

    def _train_loop(self, bar: Any, start: float, interrupted: list[bool]) -> None:
        """Joint steps until every run is done; checkpoints when due and on an interrupt."""
        last_checkpoint = start
        try:
            while any(s.training for s in self.runs) and not self.paused:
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
            if self.paused and self.checkpoint is not None:  # on_episode stopped it: resumable
                self.save_checkpoint(
                    self.checkpoint, self.seconds_before + time.perf_counter() - start
                )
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
        self, stack: str, member: int, spaces: tuple[Any, Any] | None = None
    ) -> CrosswalkDQN:
        """Member ``member`` of the stack ``stack`` (a key of :attr:`fleets`: with one stack
        per agent kind, 'av' or 'pedestrian') as a :class:`CrosswalkDQN`: weights, Adam state,
        counters and generator states copied in; the replay buffer is not.

        :param stack: the stack.
        :param member: the member's index in that stack.
        :param spaces: (observation space, action space); None: its run's env's.
        """
        fleet = self.fleets[stack]
        agent = fleet.agent
        state = next(
            s for s in self.runs if s.stacks.get(agent) == stack and s.members.get(agent) == member
        )
        if spaces is None:
            spaces = learner_spaces(state.env, agent)
        model = member_dqn(agent, fleet.seeds[member], spaces, state.hyper)
        fleet.export_member(member, model)
        return model

    def run_model(self, state: RunState, agent: str) -> CrosswalkDQN:
        """The learner ``agent`` of the run ``state`` as a :class:`CrosswalkDQN`
        (:meth:`member_model`)."""
        return self.member_model(state.stacks[agent], state.members[agent])

    def _paused_result(self, state: RunState) -> TrainingResult:
        """The result of a run whose training ``on_episode`` stopped (resumable)."""
        state.rundir.write_status(state.done, state.episodes, False, trainer="fleet")
        return TrainingResult(state.rundir.path, state.done, {}, None, finished=False)

    def _finish(self, state: RunState, session: float, until: float) -> TrainingResult:
        """Save the run's models, evaluate them and mark it finished
        (:func:`~highway_crosswalk.training.fleet.finishing.finish_run`)."""
        return finish_run(self, state, session, until)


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
