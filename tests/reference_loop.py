"""Training of the level-2 agents: the paper's settings 1 and 2.

Setting 1: the AV (a :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN`) learns against the
level-1 TTC-rule pedestrian, on the env with ``controlled="av"``. Setting 2: the AV and the
pedestrian learn together as independent learners on the env with ``controlled="both"``: each
has its own DQN, replay buffer and epsilon schedule, and each is updated at every joint step.

Both settings run the same hand-driven loop (SB3's ``collect_rollouts`` serves one model on one
env): per joint step every learner that has not yet reached its goal acts epsilon-greedily,
stores its transition in its buffer (``replay_buffer.add``), advances its counters
(``num_timesteps``, ``_on_step``: target update, epsilon) and takes one gradient step
(``train(gradient_steps=1)``) once past ``learning_starts``. A learner that has arrived (or the
episode's collision) ends its own trajectory with a terminal transition and adds nothing more,
while the other goes on. The 15 s timeout ends every active trajectory as a *truncation*:
``done=True`` with ``info["TimeLimit.truncated"]=True``, which SB3's buffer stores as a
time-out, so the target bootstraps instead of treating the state as terminal.

The run directory is :mod:`highway_crosswalk.common.rundir`'s; this trainer adds TensorBoard
event files (``tensorboard/<agent>/``: per-episode scalars and SB3's train/loss) and its
checkpoint (``checkpoints/``: models, replay buffers, counters, the env's generator).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import time
from collections import deque
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure
from tqdm.auto import tqdm

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.common.checks import check_choice, check_int, check_positive_int
from highway_crosswalk.common.extras import require
from highway_crosswalk.common.files import json_safe, json_text, write_atomic
from highway_crosswalk.common.interrupts import deferred_interrupt
from highway_crosswalk.common.locks import exclusive
from highway_crosswalk.common.rundir import EpisodeRecord, RunDir
from highway_crosswalk.common.signing import MANIFEST, UntrustedFile, sign_folder, verified_folder
from highway_crosswalk.envs.actions import AGENT_INDEX
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import (
    PAPER_AV_NOISE,
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
    Setting,
    get_setting,
)
from highway_crosswalk.evaluation.evaluator import ENGINES
from highway_crosswalk.training.common import (
    AVERAGING,
    DEFAULT_CHECKPOINT_EVERY,
    DEFAULT_VALIDATE_EVERY,
    DEFAULT_VALIDATION_EPISODES,
    SELECTIONS,
    TrainingResult,
    average_due,
    check_env_options,
    check_run_arguments,
    check_turns,
    final_evaluation,
    keep_for_average,
    keep_validated_average,
    learner_spaces,
    learning_agents,
    make_training_env,
    resumable_config,
    run_config,
    run_seeds,
    save_selected,
    validate_and_keep,
)

#: config.json keys a resumed run must share with the run it continues.
_RESUME_KEYS = (
    "setting",
    "ped_noise",
    "av_noise",
    "seed",
    "hyperparameters",
    "env_config",
    "turns",
    "env_options",
    "eval_engine",
)


# ----------------------------------------------------------------- checkpoints


def _best_to_json(best: tuple[list[float], int]) -> list[Any]:
    """The best validation (score, episode) as JSON: a score's infinite time to goal (no AV
    arrived) as null."""
    score, episode = best
    return [[None if math.isinf(x) else float(x) for x in score], int(episode)]


def _best_from_json(best: list[Any]) -> tuple[list[float], int]:
    """:func:`_best_to_json` read back."""
    score, episode = best
    return [math.inf if x is None else float(x) for x in score], int(episode)


def _save_checkpoint(
    run: RunDir, models: Mapping[str, CrosswalkDQN], state: dict[str, Any]
) -> None:
    """Write models, replay buffers and ``state`` as the run's checkpoint."""

    def write(folder: Path) -> None:
        for agent, model in models.items():
            model.save(folder / _model_file(agent))
            model.save_replay_buffer(folder / _buffer_file(agent))
        # the zips and pickles unpickle on resume: signed, so that only this user's load;
        # state.json last, as it marks the checkpoint complete (RunDir.has_checkpoint)
        names = [_model_file(a) for a in models] + [_buffer_file(a) for a in models]
        state_json = json_text(state).encode("utf-8")
        sign_folder(folder, names, pending={"state.json": state_json})
        write_atomic(folder / "state.json", state_json.decode("utf-8"))

    run.replace_checkpoint(write)


def _model_file(agent: str) -> str:
    return f"{agent}_model.zip"


def _buffer_file(agent: str) -> str:
    return f"{agent}_replay_buffer.pkl"


def sign_checkpoint(run_dir: str | os.PathLike[str]) -> bool:
    """Sign, with this user's key, the checkpoint of an SB3 run written before checkpoints
    were signed (True), so that ``--resume`` takes it; a signed one is left as it is (False).
    Only for runs you trained yourself: signing vouches for the code its pickles may run.

    :param run_dir: the run directory (its ``checkpoints/`` is signed).
    """
    folder = RunDir(run_dir).checkpoint_dir
    if (folder / MANIFEST).exists():
        return False
    names = [p.name for p in folder.iterdir() if p.is_file()]
    sign_folder(folder, names)
    return True


def _load_checkpoint(
    run: RunDir, agents: tuple[str, ...]
) -> tuple[dict[str, CrosswalkDQN], dict[str, Any]]:
    source = repr(str(run.checkpoint_dir))
    try:  # nothing is unpickled unless this user's key signed the checkpoint
        files = verified_folder(run.checkpoint_dir, source)
    except UntrustedFile as error:
        raise ValueError(
            f"{error} A checkpoint of your own written before checkpoints were signed "
            "resumes once signed: highway_crosswalk.training.sb3.sign_checkpoint(RUN)."
        ) from None
    missing = [
        name
        for name in ("state.json", *(f(a) for a in agents for f in (_model_file, _buffer_file)))
        if name not in files
    ]
    if missing:
        raise ValueError(f"The checkpoint {source} lacks {missing}; it cannot be resumed.")
    state = json.loads(files["state.json"].decode("utf-8"))
    models = {}
    for agent in agents:
        # signed by this user's key: trusted, as what this user's own trainer wrote
        model = CrosswalkDQN.load(io.BytesIO(files[_model_file(agent)]), device="cpu", trust=True)
        model.load_replay_buffer(io.BytesIO(files[_buffer_file(agent)]), trust=True)
        models[agent] = model
    return models, state


# ----------------------------------------------------------------- the loop


def run_episode(
    env: CrosswalkEnv,
    models: Mapping[str, CrosswalkDQN],
    episode: int,
    seed: int | None = None,
    learning: Collection[str] | None = None,
) -> dict[str, EpisodeRecord]:
    """Play one training episode with every learner of ``models`` acting, storing and learning.

    :param env: the training env (``controlled`` "av" for one learner, "both" for two).
    :param models: the learners by agent name ('av', 'pedestrian').
    :param episode: the episode's index (for the records).
    :param seed: seed for ``env.reset`` (only the first episode of a run passes one).
    :param learning: the learners that take gradient steps (default None: all); the others
        act and store their transitions only
        (:func:`~highway_crosswalk.training.common.learning_agents`).
    :returns: one record per learner.
    """
    learning = tuple(models) if learning is None else tuple(learning)
    env.reset(seed=seed)
    agents = tuple(models)
    obs = {a: env.observe_agent(a) for a in agents}
    active = dict.fromkeys(agents, True)
    stats = {a: {"ret": 0.0, "length": 0, "epsilon": models[a].current_epsilon()} for a in agents}
    for model in models.values():
        model.recent_losses.clear()
    both = env.config["controlled"] == "both"
    truncated = False
    while True:
        actions = {
            a: int(models[a].predict(obs[a], deterministic=False)[0]) if active[a] else 0
            for a in agents
        }
        joint = (actions.get("av", 0), actions.get("pedestrian", 0)) if both else actions[agents[0]]
        _, _, terminated, truncated, info = env.step(joint)
        for a in agents:
            if not active[a]:
                continue
            index = AGENT_INDEX[a]
            reward = float(info["agents_rewards"][index])
            agent_terminal = bool(info["agents_terminated"][index])
            agent_truncated = truncated and not agent_terminal
            next_obs = env.observe_agent(a)
            model = models[a]
            model.replay_buffer.add(  # type: ignore[union-attr]
                obs[a][None],
                next_obs[None],
                np.array([actions[a]]),
                np.array([reward], dtype=np.float32),
                np.array([agent_terminal or agent_truncated]),
                [{"TimeLimit.truncated": agent_truncated}],
            )
            model.num_timesteps += 1
            model._on_step()
            if a in learning and model.num_timesteps > model.learning_starts:
                model.train(gradient_steps=model.gradient_steps, batch_size=model.batch_size)
            stats[a]["ret"] += reward
            stats[a]["length"] += 1
            obs[a] = next_obs
            if agent_terminal:
                active[a] = False
        if terminated or truncated:
            break
    records = {}
    for a in agents:
        model = models[a]
        model._episode_num += 1
        losses = model.recent_losses
        records[a] = EpisodeRecord(
            episode=episode,
            ret=stats[a]["ret"],
            length=int(stats[a]["length"]),
            collision=bool(env.collision),
            arrived=bool(env.av.arrived if a == "av" else env.pedestrian.arrived),
            timeout=bool(truncated),
            epsilon=stats[a]["epsilon"],
            mean_loss=float(np.mean(losses)) if losses else None,
            timesteps=model.num_timesteps,
        )
    return records


def train(
    setting: str | int | Setting,
    ped_noise: float,
    av_noise: float = PAPER_AV_NOISE,
    seed: int = 0,
    episodes: int = PAPER_TRAIN_EPISODES,
    out: str | os.PathLike[str] = "run",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY,
    eval_episodes: int = PAPER_EVAL_EPISODES,
    torch_threads: int | None = 1,
    tensorboard: bool = True,
    callback: Callable[[int, dict[str, EpisodeRecord]], bool | None] | None = None,
    select: str = "final",
    validate_every: int | None = None,
    validation_episodes: int = DEFAULT_VALIDATION_EPISODES,
    turns: int | None = None,
    env_options: Mapping[str, Any] | None = None,
    eval_engine: str = "reference",
    **hyperparams: Any,
) -> TrainingResult:
    """Train the level-2 agent(s) of ``setting`` and write the run directory ``out``.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped, the pedestrian's observation noise, in training and evaluation.
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param seed: seeds the env (first reset), the models and the evaluation
        (:func:`~highway_crosswalk.training.common.run_seeds`).
    :param episodes: training episodes in total (default 8,000, the paper's). On resume it may
        be raised to extend a run.
    :param out: the run directory, created if needed.
    :param resume: continue the run in ``out`` from its last checkpoint (models, replay
        buffers, epsilon and episode counters, env generator); the CSV logs are cut back to it.
    :param overwrite: replace a run in ``out`` (only the files a run writes are removed).
    :param progress: show a tqdm progress bar (episodes, collision rate of the last 100, epsilon).
    :param checkpoint_every: episodes between checkpoints (default 250); one is also written
        at the end.
    :param eval_episodes: episodes of the final evaluation with eta = 0.5 m (default 10,000;
        0 skips it and writes no eval.json).
    :param torch_threads: ``torch.set_num_threads`` for the run (default 1: small MLPs are not
        faster on more threads, and one thread makes runs reproducible); None leaves it.
    :param tensorboard: write TensorBoard logs to RUN/tensorboard (default True; needs the
        ``tensorboard`` extra).
    :param callback: called after every episode with (episodes done, records by agent);
        returning False stops the run there without a final checkpoint, like an interruption.
    :param select: which models the run keeps and evaluates: 'final' (default, the paper's),
        'best' (the best periodic validation's) or 'average' (the weight average of the
        models after the last 2,000 episodes, every 500) or 'validated-average' (that average,
        unless one of the averaged models fails in clearly fewer of ``validation_episodes``
        validation episodes: :func:`~highway_crosswalk.training.common.validated_choice`;
        RUN/selection.json says which); with 'best' and the averages the final ones go to
        RUN/final/; as the fleet's
        :class:`~highway_crosswalk.training.fleet.trainer.FleetTrainer`.
    :param validate_every: episodes between validations (default None: none; 500 where
        ``select="best"``); each is a row of RUN/validation.csv.
    :param validation_episodes: episodes of each validation (default 500), from the run's
        validation seed.
    :param turns: setting 2 only: after the first ``epsilon_decay_end`` episodes (both
        learn), the two learners learn in turns of this many episodes, the other frozen (it
        acts and stores, but takes no gradient step), the AV's turn last
        (:func:`~highway_crosswalk.training.common.learning_agents`). Default None: both
        learn at every step, the paper's independent learners.
    :param env_options: further environment keys of the training, its validations and its
        final evaluation, e.g. ``{"pedestrian_stops": "sidewalk"}``
        (:func:`~highway_crosswalk.training.common.check_env_options`). Default None: the
        environment as configured by default.
    :param eval_engine: what steps the validations' and the final evaluation's episodes
        (:func:`~highway_crosswalk.evaluation.evaluator.evaluate`'s ``engine``): 'reference'
        (default) or 'vector' (several times faster, other random numbers).
    :param hyperparams: :class:`CrosswalkDQN` arguments for every learner (e.g. ``gamma=0.95``);
        see :data:`highway_crosswalk.agents.hyperparams.DEFAULTS`.
    :raises ValueError: for a bad argument or a run directory that must not be touched.
    :raises MissingExtra: with ``tensorboard=True`` where TensorBoard is not installed.
    """
    if tensorboard:
        require("tensorboard", "tensorboard", "TensorBoard logs", "or pass tensorboard=False")
    setting = setting if isinstance(setting, Setting) else get_setting(setting)
    ped_noise, av_noise, seed = check_run_arguments(ped_noise, av_noise, seed)
    episodes = check_positive_int("episodes", episodes)
    checkpoint_every = check_positive_int("checkpoint_every", checkpoint_every)
    eval_episodes = check_int("eval_episodes", eval_episodes, 0)
    check_choice("select", select, SELECTIONS)
    if validate_every is None and select == "best":
        validate_every = DEFAULT_VALIDATE_EVERY
    if validate_every is not None:
        validate_every = check_positive_int("validate_every", validate_every)
    validation_episodes = check_positive_int("validation_episodes", validation_episodes)
    turns = check_turns(turns, setting)
    hyper = resolve_hyperparams(hyperparams)
    env_options = check_env_options(env_options)
    check_choice("eval_engine", eval_engine, ENGINES)
    env = make_training_env(setting, ped_noise, av_noise, env_options)
    agents = tuple(setting.learners)
    run = RunDir(out)
    with exclusive(run.path, "train"):  # one process per run directory
        resuming = run.prepare(resume, overwrite)
        if torch_threads is not None:
            th.set_num_threads(int(torch_threads))

        seeds = run_seeds(seed)
        config = run_config(
            setting,
            env,
            ped_noise,
            av_noise,
            seed,
            episodes,
            hyper,
            eval_episodes,
            torch_threads,
            "sb3",
            checkpoint_every=checkpoint_every,
            turns=turns,
            env_options=json_safe(env_options),
            eval_engine=eval_engine,
        )
        if resuming:
            previous = resumable_config(run.read_config() or {})
            changed = [k for k in _RESUME_KEYS if previous.get(k) != config[k]]
            if changed:
                raise ValueError(
                    f"Cannot resume {str(run.path)!r} with a different configuration: "
                    f"{changed} differ from its config.json. Resume with the same arguments, "
                    "or pass overwrite."
                )
            models, state = _load_checkpoint(run, agents)
            done = int(state["episodes_done"])
            status = run.read_status() or {}
            if status.get("finished") and done >= episodes:
                raise ValueError(
                    f"{str(run.path)!r} already finished its {done} episodes; pass a larger "
                    "episodes (--episodes) to extend it."
                )
            env.reset(
                seed=seeds["env"]
            )  # creates the generator; its state comes from the checkpoint
            env.np_random.bit_generator.state = state["env_rng"]
            recent = deque(state["recent_collisions"], maxlen=100)
            best = None if state.get("best") is None else _best_from_json(state["best"])
        else:
            models = {}
            for agent in agents:
                obs_space, act_space = learner_spaces(env, agent)
                models[agent] = CrosswalkDQN(
                    observation_space=obs_space,
                    action_space=act_space,
                    agent=agent,
                    seed=seeds[agent],
                    **hyper,
                )
            done = 0
            recent = deque(maxlen=100)
            best = None
        logs = run.open_episode_logs(agents, keep=done if resuming else None)
        run.write_config(config)
        run.write_status(done, episodes, finished=False, trainer="sb3")

        loggers = {}
        for agent, model in models.items():
            formats = ["tensorboard"] if tensorboard else []
            logger = configure(
                str(run.path / "tensorboard" / agent) if tensorboard else None, formats
            )
            model.set_logger(logger)
            loggers[agent] = logger

        def checkpoint(episodes_done: int) -> None:
            _save_checkpoint(
                run,
                models,
                {
                    "episodes_done": episodes_done,
                    "env_rng": env.np_random.bit_generator.state,
                    "recent_collisions": list(recent),
                    "best": None if best is None else _best_to_json(best),
                    "timesteps": {a: m.num_timesteps for a, m in models.items()},
                    "epsilon": {a: m.current_epsilon() for a, m in models.items()},
                },
            )
            run.write_status(episodes_done, episodes, finished=False, trainer="sb3")

        bar = tqdm(
            total=episodes,
            initial=done,
            disable=not progress,
            unit="ep",
            desc=f"train setting {setting.name}",
            dynamic_ncols=True,
        )
        stopped = False
        start = time.perf_counter()
        # Ctrl-C waits for the episode to end, which is then checkpointed: the resumed run
        # continues from there rather than from the last periodic checkpoint
        stack = contextlib.ExitStack()
        interrupted = stack.enter_context(deferred_interrupt())
        try:
            while done < episodes:
                learning = learning_agents(
                    agents, done, episodes, turns, int(hyper["epsilon_decay_end"])
                )
                records = run_episode(
                    env, models, done, seed=seeds["env"] if done == 0 else None, learning=learning
                )
                done += 1
                recent.append(int(records[agents[0]].collision))
                for agent, record in records.items():
                    logs[agent].write(record)
                    logger = loggers[agent]
                    for key in ("ret", "length", "collision", "arrived", "timeout", "epsilon"):
                        logger.record(
                            f"episode/{key if key != 'ret' else 'return'}",
                            float(getattr(record, key)),
                        )
                    logger.dump(step=record.timesteps)
                bar.update(1)
                bar.set_postfix(
                    collisions100=f"{np.mean(recent):.2f}",
                    eps=f"{records[agents[0]].epsilon:.3f}",
                    refresh=False,
                )
                if validate_every and (done % validate_every == 0 or done == episodes):
                    best, _ = validate_and_keep(
                        run,
                        setting,
                        ped_noise,
                        av_noise,
                        seed,
                        models,
                        validation_episodes,
                        done,
                        best,
                        env_options,
                        eval_engine,
                    )
                if select in AVERAGING and average_due(done, episodes):
                    keep_for_average(run, done, models)
                if done % checkpoint_every == 0 or done == episodes or interrupted[0]:
                    for log in logs.values():
                        log.flush()
                    checkpoint(done)
                if interrupted[0]:
                    raise KeyboardInterrupt
                if callback is not None and callback(done, records) is False:
                    stopped = done < episodes
                    break
        finally:
            stack.close()
            bar.close()
            for log in logs.values():
                log.close()
            for logger in loggers.values():
                logger.close()
        elapsed = time.perf_counter() - start
        if stopped:
            return TrainingResult(run.path, done, {}, None, finished=False)

        best_episode = None if best is None else best[1]
        paths = {
            agent: save_selected(run, agent, model, select, best_episode, episodes)
            for agent, model in models.items()
        }
        if select == "validated-average":
            keep_validated_average(
                run,
                setting,
                ped_noise,
                av_noise,
                seed,
                episodes,
                validation_episodes,
                env_options,
                eval_engine,
            )
        evaluation = None
        if eval_episodes > 0:
            evaluation = final_evaluation(
                setting,
                ped_noise,
                av_noise,
                seed,
                paths,
                eval_episodes,
                progress,
                env_options,
                eval_engine,
            )
            run.write_eval(evaluation)
        run.write_status(
            done,
            episodes,
            finished=True,
            trainer="sb3",
            selected={"select": select, "episode": best_episode if select == "best" else done},
            timesteps={a: m.num_timesteps for a, m in models.items()},
            last_session_seconds=round(elapsed, 3),
        )
        return TrainingResult(run.path, done, paths, evaluation, finished=True)


__all__ = ["TrainingResult", "run_episode", "sign_checkpoint", "train"]
