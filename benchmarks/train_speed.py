"""Learner steps per second of the project's DQN against plain stable-baselines3 DQN.

Both learn on the same environment (``crosswalk-v0``, the AV learning against the rule
pedestrian with the training margin, i.e. setting 1) through SB3's own ``learn()`` loop, with
the same MLP layer sizes, the same buffer, batch size, learning rate and one gradient step per
environment step. The only differences are the paper's extensions (double-DQN target, dueling
head, 3-step returns, combined replay, episode-counted epsilon with biased random actions).
A third row times the project's hand-driven trainer loop (``run_episode``, what
``highway-crosswalk train --setting 1`` runs) on the same budget.

Runs alternate (A, B, C, A, B, C, ...) so that a busy shared machine slows all alike; the
median of the repeats is reported. Target: ratio (this DQN / plain SB3) >= 0.8.

Usage: ``.venv/bin/python benchmarks/train_speed.py [--steps 4000] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym
import torch as th
from stable_baselines3 import DQN

import highway_crosswalk  # noqa: F401  (registers crosswalk-v0)
from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.common import make_training_env
from highway_crosswalk.training.sb3 import run_episode

SHARED = {
    "learning_rate": hp.LEARNING_RATE,
    "buffer_size": hp.BUFFER_SIZE,
    "batch_size": hp.BATCH_SIZE,
    "gamma": hp.GAMMA,
    "train_freq": 1,
    "gradient_steps": 1,
    "target_update_interval": hp.TARGET_UPDATE_INTERVAL,
    "max_grad_norm": hp.MAX_GRAD_NORM,
    "device": "cpu",
}


def _env() -> gym.Env:
    return gym.make(
        "crosswalk-v0", config={"collision_margin": get_setting("1").train_collision_margin}
    )


def time_learn(kind: str, steps: int, warmup: int, seed: int) -> float:
    """Learner steps per second of ``learn(steps)`` after ``warmup`` untimed steps.

    :param kind: 'crosswalk' (this project's DQN) or 'sb3' (plain SB3 DQN, same MLP).
    :param steps: timed environment steps (each with one gradient step).
    :param warmup: steps before timing, which also fill the buffer past learning_starts.
    :param seed: model seed.
    """
    env = _env()
    if kind == "crosswalk":
        model = CrosswalkDQN(env=env, seed=seed, learning_starts=warmup // 2, **SHARED)
    else:
        model = DQN(
            "MlpPolicy",
            env,
            seed=seed,
            learning_starts=warmup // 2,
            policy_kwargs={"net_arch": list(hp.NET_ARCH)},
            **SHARED,
        )
    model.learn(warmup)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def time_trainer(steps: int, warmup: int, seed: int) -> float:
    """Learner steps per second of the hand-driven setting-1 trainer loop (``run_episode``)."""
    env = make_training_env(get_setting("1"), ped_noise=0.0, av_noise=0.05)
    model = CrosswalkDQN(
        observation_space=env.observation_space,
        action_space=env.action_space,
        agent="av",
        seed=seed,
        learning_starts=warmup // 2,
        **{k: v for k, v in SHARED.items()},
    )
    episode = 0
    while model.num_timesteps < warmup:
        run_episode(env, {"av": model}, episode, seed=seed if episode == 0 else None)
        episode += 1
    start_steps = model.num_timesteps
    start = time.perf_counter()
    while model.num_timesteps - start_steps < steps:
        run_episode(env, {"av": model}, episode)
        episode += 1
    return (model.num_timesteps - start_steps) / (time.perf_counter() - start)


def main() -> None:
    """Run the benchmark and print a table and one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=4000, help="timed steps per run (default: 4000)"
    )
    parser.add_argument(
        "--warmup", type=int, default=1000, help="untimed steps first (default: 1000)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs per variant (default: 3)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    rates: dict[str, list[float]] = {"sb3": [], "crosswalk": [], "trainer": []}
    for repeat in range(args.repeats):
        rates["sb3"].append(time_learn("sb3", args.steps, args.warmup, seed=repeat))
        rates["crosswalk"].append(time_learn("crosswalk", args.steps, args.warmup, seed=repeat))
        rates["trainer"].append(time_trainer(args.steps, args.warmup, seed=repeat))
    median = {k: statistics.median(v) for k, v in rates.items()}
    labels = {
        "sb3": "plain SB3 DQN, learn()",
        "crosswalk": "CrosswalkDQN, learn()",
        "trainer": "CrosswalkDQN, train loop (setting 1)",
    }
    print(
        f"learner steps/s, {args.steps} timed steps after {args.warmup}, median of {args.repeats}, "
        f"torch threads {args.threads}, MLP {list(hp.NET_ARCH)}"
    )
    for key, label in labels.items():
        runs = ", ".join(f"{r:.0f}" for r in rates[key])
        print(f"  {label:<38} {median[key]:7.0f}   (runs: {runs})")
    ratio = median["crosswalk"] / median["sb3"]
    trainer_ratio = median["trainer"] / median["sb3"]
    print(
        f"  ratio CrosswalkDQN / SB3: {ratio:.2f}  (target >= 0.8); "
        f"train loop / SB3: {trainer_ratio:.2f}"
    )
    print(
        json.dumps(
            {
                "steps_per_second": median,
                "runs": rates,
                "ratio": ratio,
                "trainer_ratio": trainer_ratio,
                "steps": args.steps,
                "threads": args.threads,
            }
        )
    )


if __name__ == "__main__":
    main()
