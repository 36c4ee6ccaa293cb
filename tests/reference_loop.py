"""The reference training loop the fleet is tested against: SB3's own pieces, driven by hand.

This is the loop the package trained with before ``train()`` became a fleet of one
(:mod:`highway_crosswalk.training.single`); the tests check that a fleet of one (and of many)
plays the very episodes it plays, step for step. Per joint step every learner that has not
yet reached its goal acts epsilon-greedily (``CrosswalkDQN.predict``), stores its transition
in its SB3 replay buffer (``replay_buffer.add``), advances its counters (``num_timesteps``,
``_on_step``: target update, epsilon) and takes one gradient step
(``CrosswalkDQN.train(gradient_steps=1)``) once past ``learning_starts``. A learner that has
arrived (or the episode's collision) ends its own trajectory with a terminal transition and
adds nothing more, while the other goes on. The 15 s timeout ends every active trajectory as a
*truncation*: ``done=True`` with ``info["TimeLimit.truncated"]=True``, which SB3's buffer
stores as a time-out, so the target bootstraps instead of treating the state as terminal.

It writes the run directory's logs, models, validations and evaluation as the fleet does,
but keeps no checkpoint and writes no TensorBoard logs.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
import torch as th

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.common.rundir import EpisodeRecord, RunDir
from highway_crosswalk.envs.actions import AGENT_INDEX
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, get_setting
from highway_crosswalk.training.common import (
    AVERAGING,
    TrainingResult,
    average_due,
    check_env_options,
    check_turns,
    final_evaluation,
    keep_for_average,
    keep_validated_average,
    learner_spaces,
    learning_agents,
    make_training_env,
    run_config,
    run_seeds,
    save_selected,
    validate_and_keep,
)
from highway_crosswalk.training.options import DEFAULT_VALIDATE_EVERY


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
    setting: str,
    ped_noise: float,
    av_noise: float = PAPER_AV_NOISE,
    seed: int = 0,
    episodes: int = 8,
    out: str | os.PathLike[str] = "run",
    eval_episodes: int = 0,
    select: str = "final",
    validate_every: int | None = None,
    validation_episodes: int = 500,
    turns: int | None = None,
    env_options: Mapping[str, Any] | None = None,
    eval_engine: str = "reference",
    overwrite: bool = False,
    progress: bool = False,
    tensorboard: bool = False,
    **hyperparams: Any,
) -> TrainingResult:
    """Train one run with :func:`run_episode` and write its run directory as the fleet does
    (``progress`` and ``tensorboard`` are taken and ignored, for calls shared with
    ``train()``)."""
    setting_ = get_setting(setting)
    hyper = resolve_hyperparams(hyperparams)
    env_options = check_env_options(env_options)
    turns = check_turns(turns, setting_)
    if validate_every is None and select == "best":
        validate_every = DEFAULT_VALIDATE_EVERY
    env = make_training_env(setting_, ped_noise, av_noise, env_options)
    agents = tuple(setting_.learners)
    run = RunDir(out)
    run.prepare(resume=False, overwrite=overwrite)
    th.set_num_threads(1)
    seeds = run_seeds(seed)
    models = {}
    for agent in agents:
        obs_space, act_space = learner_spaces(env, agent)
        models[agent] = CrosswalkDQN(
            observation_space=obs_space, action_space=act_space, agent=agent,
            seed=seeds[agent], **hyper,
        )  # fmt: skip
    run.write_config(
        run_config(setting_, env, ped_noise, av_noise, seed, episodes, hyper, eval_episodes,
                   1, "reference", turns=turns, env_options=env_options)
    )  # fmt: skip
    logs = run.open_episode_logs(agents)
    best = None
    for done in range(episodes):
        learning = learning_agents(agents, done, episodes, turns, int(hyper["epsilon_decay_end"]))
        records = run_episode(
            env, models, done, seed=seeds["env"] if done == 0 else None, learning=learning
        )
        for agent, record in records.items():
            logs[agent].write(record)
        finished = done + 1
        if validate_every and (finished % validate_every == 0 or finished == episodes):
            best, _ = validate_and_keep(
                run, setting_, ped_noise, av_noise, seed, models, validation_episodes,
                finished, best, env_options, eval_engine,
            )  # fmt: skip
        if select in AVERAGING and average_due(finished, episodes):
            keep_for_average(run, finished, models)
    for log in logs.values():
        log.close()
    best_episode = None if best is None else best[1]
    paths = {
        agent: save_selected(run, agent, model, select, best_episode, episodes)
        for agent, model in models.items()
    }
    if select == "validated-average":
        keep_validated_average(
            run, setting_, ped_noise, av_noise, seed, episodes, validation_episodes,
            env_options, eval_engine,
        )  # fmt: skip
    evaluation = None
    if eval_episodes > 0:
        evaluation = final_evaluation(
            setting_, ped_noise, av_noise, seed, paths, eval_episodes, False, env_options,
            eval_engine,
        )  # fmt: skip
        run.write_eval(evaluation)
    run.write_status(episodes, episodes, finished=True, trainer="reference")
    return TrainingResult(run.path, episodes, paths, evaluation, finished=True)


__all__ = ["run_episode", "train"]
