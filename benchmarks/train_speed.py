"""Learner steps per second of the project's DQN against plain stable-baselines3 DQN.

Both learn on the same environment (``crosswalk-v0``, the AV learning against the rule
pedestrian with the training margin, i.e. setting 1) through SB3's own ``learn()`` loop, with
the same MLP layer sizes, the same buffer, batch size, learning rate and one gradient step per
environment step. The only differences are the paper's extensions (double-DQN target, dueling
head, 3-step returns, combined replay, episode-counted epsilon with biased random actions).
A third row times the project's trainer on the same budget: a fleet of one setting-1 run
(:class:`~highway_crosswalk.training.fleet.FleetTrainer`, what ``highway-crosswalk train
--setting 1`` runs), with the same hyperparameters.

Runs alternate (A, B, C, A, B, C, ...) so that a busy shared machine slows all alike; the
median of the repeats is reported. Target: ratio (this DQN / plain SB3) >= 0.8.

Usage: ``.venv/bin/python benchmarks/train_speed.py [--steps 4000] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import gymnasium as gym
import torch as th
from stable_baselines3 import DQN

import highway_crosswalk  # noqa: F401  (registers crosswalk-v0)
from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.fleet import FleetRun, FleetTrainer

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
    """Learner steps per second of the trainer: a fleet of one setting-1 run (``train()``),
    after ``warmup`` untimed learner steps."""
    fleet_hyper = {k: v for k, v in SHARED.items() if k not in ("train_freq", "gradient_steps")}
    fleet_hyper.pop("device")
    with tempfile.TemporaryDirectory() as tmp:
        trainer = FleetTrainer(
            [FleetRun("1", 0.0, seed=seed, out=f"{tmp}/run")],
            episodes=10**9,
            eval_episodes=0,
            progress=False,
            learning_starts=warmup // 2,
            net_arch=list(hp.NET_ARCH),
            **fleet_hyper,
        )
        trainer.open_runs()
        av = trainer.fleets["av"]
        while int(av.num_timesteps[0]) < warmup:
            trainer.step()
        first = int(av.num_timesteps[0])
        start = time.perf_counter()
        while int(av.num_timesteps[0]) - first < steps:
            trainer.step()
        rate = (int(av.num_timesteps[0]) - first) / (time.perf_counter() - start)
        trainer._close_logs()
    return rate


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
        "trainer": "train(): a fleet of one (setting 1)",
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
        f"train() / SB3: {trainer_ratio:.2f}"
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
