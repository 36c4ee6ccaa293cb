"""Plain stable-baselines3 DQN on ``crosswalk-v0`` (the AV learns against the rule pedestrian).

This is SB3's stock DQN, not the project's level-2 agent (``highway-crosswalk train``, with the
paper's double/dueling/n-step/combined-replay extensions): it shows that the environment is an
ordinary gymnasium env. It trains with the training margin eta = 1.5 m, as setting 1 does, then
evaluates the greedy policy with :func:`highway_crosswalk.evaluation.evaluator.evaluate`
(eta = 0.5 m).

Measured with the defaults (seed 0, 50,000 steps, about 140 s on one core): collision rate
0.002 but timeout rate 0.79: most episodes end at the 15 s timeout. Stock DQN explores with
uniform random actions, half of which brake, and learns a timid AV; the project's agent biases
its random actions toward accelerating (see docs/agents.md) for this reason.

    python examples/sb3_dqn_crosswalk.py                     # 50,000 steps: about 2.5 minutes
    python examples/sb3_dqn_crosswalk.py --timesteps 200 --eval-episodes 20   # a smoke run
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import torch
from stable_baselines3 import DQN

import highway_crosswalk  # noqa: F401  (registers crosswalk-v0)
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.evaluation.evaluator import evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--timesteps", type=int, default=50_000, help="training steps (default: %(default)s)"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=1000, help="evaluation episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--ped-noise", type=float, default=0.0, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args()

    torch.set_num_threads(1)  # a small MLP is fastest on one thread
    setting = get_setting("1")
    env = gym.make(
        "crosswalk-v0",
        config={
            "pedestrian_noise": args.ped_noise,
            "collision_margin": setting.train_collision_margin,
        },
    )
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=5e-4,
        buffer_size=50_000,
        learning_starts=min(1000, args.timesteps // 2),
        batch_size=64,
        gamma=0.99,
        train_freq=1,
        target_update_interval=500,
        exploration_fraction=0.3,
        policy_kwargs={"net_arch": [64, 64]},
        seed=args.seed,
        verbose=0,
    )
    model.learn(total_timesteps=args.timesteps)
    env.close()

    result = evaluate(
        "1",
        ped_noise=args.ped_noise,
        episodes=args.eval_episodes,
        seed=args.seed,
        av_model=model,
        progress=False,
    )
    print(
        f"SB3 DQN after {args.timesteps} steps, "
        f"{result.episodes} evaluation episodes (eta = 0.5 m):"
    )
    print(
        f"collision_rate {result.collision_rate:.4f}  timeout_rate {result.timeout_rate:.4f}  "
        f"av_duration_mean {result.av_duration_mean}"
    )


if __name__ == "__main__":
    main()
