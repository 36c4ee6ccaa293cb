"""Training of one run of the level-2 agents: the paper's settings 1 and 2.

Setting 1: the AV (a :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN`) learns against the
level-1 TTC-rule pedestrian. Setting 2: the AV and the pedestrian learn together as
independent learners: each has its own DQN, replay buffer and epsilon schedule, and each is
updated at every joint step.

:func:`train` is a fleet of one run (:class:`~highway_crosswalk.training.fleet.FleetTrainer`):
there is one training loop in the package, and a run trains exactly as it would in any fleet
of a sweep. Its options are the rows of :mod:`highway_crosswalk.training.options`; the run
directory is :mod:`highway_crosswalk.common.rundir`'s, with TensorBoard event files
(``tensorboard/<agent>/``, where TensorBoard is installed) and, while it trains, its checkpoint
(``checkpoint.pt``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from highway_crosswalk.common.extras import MissingExtra, require
from highway_crosswalk.common.rundir import EpisodeRecord, RunDir
from highway_crosswalk.envs.settings import Setting, get_setting
from highway_crosswalk.training.common import TrainingResult
from highway_crosswalk.training.options import hyperparameters, resolve_options, trainer_options

#: Seconds of training between :func:`train`'s checkpoints, by default.
DEFAULT_CHECKPOINT_SECONDS = 300.0

#: An episode callback: (episodes done, one record per learner) -> False to stop.
EpisodeCallback = Callable[[int, dict[str, EpisodeRecord]], "bool | None"]

#: What :func:`train` prints on stderr when it leaves TensorBoard out because it is missing.
NO_TENSORBOARD_NOTICE = (
    "highway-crosswalk: TensorBoard is not installed: this run writes CSV logs only "
    "(pip install 'highway-crosswalk[tensorboard]' for TensorBoard logs)"
)


def tensorboard_default(tensorboard: bool | None) -> bool:
    """Whether a run writes TensorBoard logs: ``tensorboard`` if given, else (None) whether
    TensorBoard is installed, with :data:`NO_TENSORBOARD_NOTICE` on stderr where it is not."""
    if tensorboard is not None:
        return bool(tensorboard)
    try:
        require("tensorboard", "tensorboard", "TensorBoard logs")
    except MissingExtra:
        print(NO_TENSORBOARD_NOTICE, file=sys.stderr)
        return False
    return True


def train(
    setting: str | int | Setting,
    ped_noise: float,
    *,
    seed: int = 0,
    out: str | os.PathLike[str] = "run",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    checkpoint_every: float = DEFAULT_CHECKPOINT_SECONDS,
    torch_threads: int | None = 1,
    tensorboard: bool | None = None,
    callback: EpisodeCallback | None = None,
    device: str = "cpu",
    preset: str = "default",
    **options: Any,
) -> TrainingResult:
    """Train the level-2 agent(s) of ``setting`` and write the run directory ``out``.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped, the pedestrian's observation noise, in training and evaluation.
    :param seed: seeds the env, the models, the validations and the evaluation
        (:func:`~highway_crosswalk.training.common.run_seeds`).
    :param out: the run directory, created if needed.
    :param resume: continue the run in ``out`` from its checkpoint (networks, Adam states,
        replay buffers, generators, counters, the episode in progress): it plays on exactly
        as it would have without the interruption. The options must be the run's.
    :param overwrite: replace a run in ``out`` (only the files a run writes are removed).
    :param progress: show a tqdm progress bar.
    :param checkpoint_every: seconds of training between checkpoints (default 300); Ctrl-C
        also writes one. The checkpoint is deleted once the run has finished.
    :param torch_threads: ``torch.set_num_threads`` for the run (default 1: small MLPs are not
        faster on more threads, and one thread makes runs reproducible); None leaves it.
    :param tensorboard: write TensorBoard logs to RUN/tensorboard. None (the default): where
        TensorBoard (the ``tensorboard`` extra) is installed, else CSV logs only, with one
        notice on stderr; True needs the extra.
    :param callback: called after every episode with (episodes done, records by agent);
        returning False stops the run there, checkpointed: ``resume=True`` continues it.
    :param device: torch device, 'cpu' (default) or 'cuda'.
    :param preset: a named set of options under ``options``
        (:data:`~highway_crosswalk.training.options.PRESETS`): 'default' or 'paper' (the
        paper's procedure: the final policies, per-decision epsilon-greedy exploration).
    :param options: any option of :data:`~highway_crosswalk.training.options.OPTIONS`: the
        run's ``av_noise``, ``episodes``, ``eval_episodes``, model selection (``select``,
        ``validate_every``, ``validation_episodes``), ``turns``, ``env_options``, the engines,
        ``precision``, ``snapshot_every``, and the learners' hyperparameters (e.g.
        ``gamma=0.95``); each defaults to its row's default.
    :raises ValueError: for a bad option, or a run directory that must not be touched (a
        finished run, an unfinished one without ``resume`` or ``overwrite``, a resume
        without a checkpoint or with other options).
    :raises MissingExtra: with ``tensorboard=True`` where TensorBoard is not installed.
    """
    from highway_crosswalk.training.fleet import FleetRun, FleetTrainer

    setting = setting if isinstance(setting, Setting) else get_setting(setting)
    resolved = resolve_options(options, preset)
    tensorboard = tensorboard_default(tensorboard)
    run = RunDir(out)
    if resume:
        run.prepare(resume=True, overwrite=overwrite)  # (refuses a run without checkpoint)
    rest = trainer_options(resolved)
    episodes = rest.pop("episodes")
    trainer = FleetTrainer(
        [FleetRun(setting.name, ped_noise, rest.pop("av_noise"), seed, out, episodes)],
        episodes=episodes,
        eval_episodes=rest.pop("eval_episodes"),
        device=device,
        progress=progress,
        overwrite=overwrite,
        torch_threads=torch_threads,
        checkpoint=run.checkpoint_path,
        checkpoint_every=checkpoint_every,
        resume=resume,
        tensorboard=tensorboard,
        on_episode=None if callback is None else lambda _, done, records: callback(done, records),
        **rest,
        **hyperparameters(resolved),
    )
    return trainer.train()[0]


__all__ = ["DEFAULT_CHECKPOINT_SECONDS", "TrainingResult", "tensorboard_default", "train"]
