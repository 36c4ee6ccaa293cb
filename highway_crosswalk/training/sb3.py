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

A run directory RUN holds::

    config.json             full resolved configuration: setting, noises, seeds, env config,
                            hyperparameters of each learner, package versions
    av.zip, pedestrian.zip  the final models (SB3 zips; pedestrian.zip in setting 2 only)
    av_log.csv, ...         one row per episode per learner (see LOG_COLUMNS)
    tensorboard/<agent>/    TensorBoard event files (per-episode scalars and SB3's train/loss)
    checkpoints/            the latest checkpoint: models, replay buffers, counters, env RNG
    status.json             episodes done and whether the run finished
    eval.json               the final evaluation (eta = 0.5 m), the schema of `evaluate --json`
"""

from __future__ import annotations

import csv
import inspect
import json
import math
import os
import platform
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure
from tqdm.auto import tqdm

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import Setting, get_setting

#: Columns of each learner's per-episode CSV log.
LOG_COLUMNS = (
    "episode",  # index of the episode, from 0
    "return",  # the learner's undiscounted return over its own steps
    "length",  # the learner's own steps (transitions it stored) in this episode
    "collision",  # 1 if the episode ended in a collision
    "arrived",  # 1 if the learner reached its goal
    "timeout",  # 1 if the episode was truncated at the timeout
    "epsilon",  # the learner's epsilon during this episode
    "mean_loss",  # mean Huber loss of its gradient steps in this episode (empty if none)
    "timesteps",  # the learner's total transitions so far
)
AGENT_INDEX = {"av": 0, "pedestrian": 1}
#: Default number of episodes (the paper's 8,000).
DEFAULT_EPISODES = 8_000
#: Episodes between checkpoints, by default.
DEFAULT_CHECKPOINT_EVERY = 250
#: Evaluation episodes at the end of a run (the paper's 10,000); 0 skips the evaluation.
DEFAULT_EVAL_EPISODES = 10_000
#: Offset added to the training seed for the final evaluation, so it sees fresh episodes.
EVAL_SEED_OFFSET = 1_000_000
#: Offset between the AV's and the pedestrian's model seeds.
PEDESTRIAN_SEED_OFFSET = 10_000
#: Files and folders a run writes (and the only ones ``overwrite=True`` removes).
RUN_ENTRIES = (
    "config.json", "status.json", "eval.json", "av.zip", "pedestrian.zip", "av_log.csv",
    "pedestrian_log.csv", "tensorboard", "checkpoints", "checkpoints.tmp",
)


@dataclass
class EpisodeRecord:
    """One learner's statistics of one episode: a row of its CSV log (see :data:`LOG_COLUMNS`)."""

    episode: int
    ret: float
    length: int
    collision: bool
    arrived: bool
    timeout: bool
    epsilon: float
    mean_loss: float | None
    timesteps: int

    def row(self) -> list[Any]:
        """The CSV row (booleans as 0/1, a missing loss as an empty cell)."""
        return [
            self.episode, repr(float(self.ret)), self.length, int(self.collision), int(self.arrived),
            int(self.timeout), repr(float(self.epsilon)),
            "" if self.mean_loss is None else repr(float(self.mean_loss)), self.timesteps,
        ]


@dataclass
class TrainingResult:
    """What :func:`train` produced."""

    run_dir: Path
    episodes: int
    """Episodes trained in total (including those before a resume)."""
    models: dict[str, Path]
    """The final model zip of each learner."""
    evaluation: dict[str, Any] | None
    """The final evaluation (``EvaluationResult.to_dict()``), or None if skipped or stopped."""
    finished: bool
    """False when a callback stopped the run early (it can be resumed)."""


# ----------------------------------------------------------------- hyperparameters


def dqn_defaults() -> dict[str, Any]:
    """The default hyperparameters of :class:`CrosswalkDQN` (JSON-friendly), by argument name."""
    skip = {"self", "policy", "env", "observation_space", "action_space", "seed", "device",
            "_init_setup_model", "kwargs", "agent"}
    out = {}
    for name, parameter in inspect.signature(CrosswalkDQN.__init__).parameters.items():
        if name in skip or parameter.kind is inspect.Parameter.VAR_KEYWORD:
            continue
        default = parameter.default
        out[name] = list(default) if isinstance(default, tuple) else default
    return out


def resolve_hyperparams(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults of :func:`dqn_defaults` updated by ``hyperparams``; unknown names raise ValueError.

    :param hyperparams: overrides, by :class:`CrosswalkDQN` argument name (e.g. ``gamma``).
    """
    defaults = dqn_defaults()
    unknown = sorted(set(hyperparams) - set(defaults))
    if unknown:
        raise ValueError(f"Unknown hyperparameter(s) {unknown}; allowed: {sorted(defaults)}.")
    resolved = {**defaults, **hyperparams}
    for key, value in resolved.items():
        if isinstance(value, tuple):
            resolved[key] = list(value)
    return resolved


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("highway-crosswalk", "stable-baselines3", "torch", "gymnasium", "highway-env",
                    "numpy"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "not installed"
    return out


def _json_safe(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


# ----------------------------------------------------------------- the run directory


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _read_status(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "status.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _prepare_run_dir(run_dir: Path, resume: bool, overwrite: bool) -> bool:
    """Check what RUN holds against ``resume`` / ``overwrite``; returns whether to resume."""
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: pick one.")
    status = _read_status(run_dir)
    has_run = status is not None or (run_dir / "config.json").exists()
    if not has_run:
        if resume:
            raise ValueError(f"Cannot resume: {str(run_dir)!r} holds no training run (no status.json).")
        return False
    if overwrite:
        for name in RUN_ENTRIES:
            path = run_dir / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
        return False
    finished = bool(status and status.get("finished"))
    if resume:
        if not (run_dir / "checkpoints" / "state.json").is_file():
            raise ValueError(f"Cannot resume {str(run_dir)!r}: it has no checkpoint yet; "
                             "start it again with overwrite (--overwrite).")
        return True
    if finished:
        raise ValueError(f"{str(run_dir)!r} holds a finished training run; refusing to overwrite "
                         "it (pass overwrite / --overwrite to replace it).")
    raise ValueError(f"{str(run_dir)!r} holds an unfinished training run; pass resume (--resume) "
                     "to continue it or overwrite (--overwrite) to start over.")


_RESUME_KEYS = ("setting", "ped_noise", "av_noise", "seed", "hyperparameters", "env_config")


# ----------------------------------------------------------------- checkpoints


def _save_checkpoint(run_dir: Path, models: Mapping[str, CrosswalkDQN], state: dict[str, Any]) -> None:
    """Write models, replay buffers and ``state`` to RUN/checkpoints, replacing the old one
    only once the new one is complete."""
    tmp = run_dir / "checkpoints.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for agent, model in models.items():
        model.save(tmp / f"{agent}_model.zip")
        model.save_replay_buffer(tmp / f"{agent}_replay_buffer.pkl")
    _write_json(tmp / "state.json", state)
    final = run_dir / "checkpoints"
    old = run_dir / "checkpoints.old"
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def _load_checkpoint(run_dir: Path, agents: tuple[str, ...]) -> tuple[dict[str, CrosswalkDQN], dict[str, Any]]:
    folder = run_dir / "checkpoints"
    state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
    models = {}
    for agent in agents:
        model = CrosswalkDQN.load(folder / f"{agent}_model.zip", device="cpu")
        model.load_replay_buffer(folder / f"{agent}_replay_buffer.pkl")
        models[agent] = model
    return models, state


def _truncate_log(path: Path, episodes: int) -> None:
    """Keep the header and the rows of the first ``episodes`` episodes of a CSV log."""
    if not path.exists():
        return
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    with path.open("w", newline="", encoding="utf-8") as handle:
        csv.writer(handle).writerows(rows[: episodes + 1])


# ----------------------------------------------------------------- the loop


def make_training_env(setting: Setting, ped_noise: float, av_noise: float) -> CrosswalkEnv:
    """The env a setting trains on: margin eta_train, the learners controlled, rules for the rest.

    :param setting: setting 1 (AV learns, ``controlled="av"``, rule pedestrian) or 2 (both).
    :param ped_noise: alpha_ped.
    :param av_noise: alpha_AV.
    """
    config: dict[str, Any] = {
        "av_noise": av_noise,
        "pedestrian_noise": ped_noise,
        "collision_margin": setting.train_collision_margin,
    }
    if setting.learners == ("av",):
        config.update(controlled="av", pedestrian_policy=setting.pedestrian_rule)
    elif set(setting.learners) == {"av", "pedestrian"}:
        config["controlled"] = "both"
    else:
        raise ValueError(f"Setting {setting.name} has no level-2 learner to train; "
                         "training supports settings 1 and 2.")
    return CrosswalkEnv(config=config)


def run_episode(
    env: CrosswalkEnv, models: Mapping[str, CrosswalkDQN], episode: int, seed: int | None = None
) -> dict[str, EpisodeRecord]:
    """Play one training episode with every learner of ``models`` acting, storing and learning.

    :param env: the training env (``controlled`` "av" for one learner, "both" for two).
    :param models: the learners by agent name ('av', 'pedestrian').
    :param episode: the episode's index (for the records).
    :param seed: seed for ``env.reset`` (only the first episode of a run passes one).
    :returns: one record per learner.
    """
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
            if model.num_timesteps > model.learning_starts:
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
    av_noise: float = 0.05,
    seed: int = 0,
    episodes: int = DEFAULT_EPISODES,
    out: str | os.PathLike[str] = "run",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY,
    eval_episodes: int = DEFAULT_EVAL_EPISODES,
    torch_threads: int | None = 1,
    tensorboard: bool = True,
    callback: Callable[[int, dict[str, EpisodeRecord]], bool | None] | None = None,
    **hyperparams: Any,
) -> TrainingResult:
    """Train the level-2 agent(s) of ``setting`` and write the run directory ``out``.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped, the pedestrian's observation noise, in training and evaluation.
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param seed: seeds the env (first reset), the models (the AV: ``seed``, the pedestrian:
        ``seed + PEDESTRIAN_SEED_OFFSET``) and the evaluation (``seed + EVAL_SEED_OFFSET``).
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
    :param tensorboard: write TensorBoard logs to RUN/tensorboard (default True).
    :param callback: called after every episode with (episodes done, records by agent);
        returning False stops the run there without a final checkpoint, like an interruption.
    :param hyperparams: :class:`CrosswalkDQN` arguments for every learner (e.g. ``gamma=0.95``);
        see :func:`dqn_defaults`.
    :raises ValueError: for a bad argument or a run directory that must not be touched.
    """
    setting = setting if isinstance(setting, Setting) else get_setting(setting)
    for name, value in (("ped_noise", ped_noise), ("av_noise", av_noise)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite number >= 0; got {value!r}.")
    for name, value, low in (("seed", seed, 0), ("episodes", episodes, 1),
                             ("checkpoint_every", checkpoint_every, 1), ("eval_episodes", eval_episodes, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}; got {value!r}.")
    hyper = resolve_hyperparams(hyperparams)
    env = make_training_env(setting, float(ped_noise), float(av_noise))
    agents = tuple(setting.learners)
    run_dir = Path(out)
    run_dir.mkdir(parents=True, exist_ok=True)
    resuming = _prepare_run_dir(run_dir, resume, overwrite)
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))

    seeds = {"env": seed, "av": seed, "pedestrian": seed + PEDESTRIAN_SEED_OFFSET,
             "evaluation": seed + EVAL_SEED_OFFSET}
    config = {
        "setting": setting.name,
        "description": setting.description,
        "ped_noise": float(ped_noise),
        "av_noise": float(av_noise),
        "seed": seed,
        "seeds": {k: v for k, v in seeds.items() if k in ("env", "evaluation", *agents)},
        "episodes": episodes,
        "learners": list(agents),
        "hyperparameters": _json_safe(hyper),
        "env_config": _json_safe({k: v for k, v in env.config.items()}),
        "checkpoint_every": checkpoint_every,
        "eval_episodes": eval_episodes,
        "eval_collision_margin": setting.eval_collision_margin,
        "torch_threads": torch_threads,
        "versions": _versions(),
        "command": sys.argv,
    }
    if resuming:
        previous = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
        changed = [k for k in _RESUME_KEYS if previous.get(k) != config[k]]
        if changed:
            raise ValueError(
                f"Cannot resume {str(run_dir)!r} with a different configuration: {changed} differ "
                "from its config.json. Resume with the same arguments, or pass overwrite."
            )
        models, state = _load_checkpoint(run_dir, agents)
        done = int(state["episodes_done"])
        status = _read_status(run_dir) or {}
        if status.get("finished") and done >= episodes:
            raise ValueError(f"{str(run_dir)!r} already finished its {done} episodes; pass a larger "
                             "episodes (--episodes) to extend it.")
        env.reset(seed=seeds["env"])  # creates the generator; its state comes from the checkpoint
        env.np_random.bit_generator.state = state["env_rng"]
        recent = deque(state["recent_collisions"], maxlen=100)
        for agent in agents:
            _truncate_log(run_dir / f"{agent}_log.csv", done)
    else:
        models = {
            agent: CrosswalkDQN(
                observation_space=env.observation_space[AGENT_INDEX[agent]]  # type: ignore[index]
                if len(agents) > 1
                else env.observation_space,
                action_space=env.action_space[AGENT_INDEX[agent]]  # type: ignore[index]
                if len(agents) > 1
                else env.action_space,
                agent=agent,
                seed=seeds[agent],
                **hyper,
            )
            for agent in agents
        }
        done = 0
        recent = deque(maxlen=100)
        for agent in agents:
            with (run_dir / f"{agent}_log.csv").open("w", newline="", encoding="utf-8") as handle:
                csv.writer(handle).writerow(LOG_COLUMNS)
    _write_json(run_dir / "config.json", config)
    _write_json(run_dir / "status.json", {"episodes_done": done, "episodes": episodes, "finished": False})

    loggers = {}
    for agent, model in models.items():
        formats = ["tensorboard"] if tensorboard else []
        logger = configure(str(run_dir / "tensorboard" / agent) if tensorboard else None, formats)
        model.set_logger(logger)
        loggers[agent] = logger

    def checkpoint(episodes_done: int) -> None:
        _save_checkpoint(run_dir, models, {
            "episodes_done": episodes_done,
            "env_rng": env.np_random.bit_generator.state,
            "recent_collisions": list(recent),
            "timesteps": {a: m.num_timesteps for a, m in models.items()},
            "epsilon": {a: m.current_epsilon() for a, m in models.items()},
        })
        _write_json(run_dir / "status.json", {"episodes_done": episodes_done, "episodes": episodes,
                                              "finished": False})

    handles = {a: (run_dir / f"{a}_log.csv").open("a", newline="", encoding="utf-8") for a in agents}
    writers = {a: csv.writer(h) for a, h in handles.items()}
    bar = tqdm(total=episodes, initial=done, disable=not progress, unit="ep",
               desc=f"train setting {setting.name}", dynamic_ncols=True)
    stopped = False
    start = time.perf_counter()
    try:
        while done < episodes:
            records = run_episode(env, models, done, seed=seeds["env"] if done == 0 else None)
            done += 1
            recent.append(int(records[agents[0]].collision))
            for agent, record in records.items():
                writers[agent].writerow(record.row())
                logger = loggers[agent]
                for key in ("ret", "length", "collision", "arrived", "timeout", "epsilon"):
                    logger.record(f"episode/{key if key != 'ret' else 'return'}", float(getattr(record, key)))
                logger.dump(step=record.timesteps)
            bar.update(1)
            bar.set_postfix(collisions100=f"{np.mean(recent):.2f}",
                            eps=f"{records[agents[0]].epsilon:.3f}", refresh=False)
            if done % checkpoint_every == 0 or done == episodes:
                for handle in handles.values():
                    handle.flush()
                checkpoint(done)
            if callback is not None and callback(done, records) is False:
                stopped = done < episodes
                break
    finally:
        bar.close()
        for handle in handles.values():
            handle.close()
        for logger in loggers.values():
            logger.close()
    elapsed = time.perf_counter() - start
    if stopped:
        return TrainingResult(run_dir, done, {}, None, finished=False)

    paths = {}
    for agent, model in models.items():
        paths[agent] = run_dir / f"{agent}.zip"
        model.save(paths[agent])
    evaluation = None
    if eval_episodes > 0:
        from highway_crosswalk.evaluation.evaluator import evaluate

        result = evaluate(
            setting.name,
            ped_noise=float(ped_noise),
            av_noise=float(av_noise),
            episodes=eval_episodes,
            seed=seeds["evaluation"],
            av_model=str(paths["av"]),
            ped_model=str(paths["pedestrian"]) if "pedestrian" in paths else None,
            progress=progress,
        )
        evaluation = result.to_dict()
        _write_json(run_dir / "eval.json", evaluation)
    _write_json(run_dir / "status.json", {
        "episodes_done": done, "episodes": episodes, "finished": True,
        "timesteps": {a: m.num_timesteps for a, m in models.items()},
        "last_session_seconds": round(elapsed, 1),
    })
    return TrainingResult(run_dir, done, paths, evaluation, finished=True)


__all__ = ["LOG_COLUMNS", "EpisodeRecord", "TrainingResult", "dqn_defaults", "make_training_env",
           "resolve_hyperparams", "run_episode", "train"]
