"""Two independent learners through the PettingZoo API (``highway_crosswalk.parallel_env``).

Each road user runs its own tabular Q-learning on a coarse discretisation of its own noisy
observation and learns from its own reward only: independent learners, as in the paper's
setting 2 (which uses DQN; see ``highway-crosswalk train --setting 2``). An agent that reached
its goal leaves ``env.agents``; its last transition is terminal. The 15 s timeout is a
truncation: the target still bootstraps from the next state.

A toy: the coarse table learns far less than DQN does (with the defaults, seed 0, the
exploring collision rate falls from about 0.40 to 0.27 and the greedy one ends near 0.25).

    python examples/pettingzoo_two_learners.py --episodes 2000     # about a minute on one core
    python examples/pettingzoo_two_learners.py --episodes 20       # a smoke run
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

import highway_crosswalk
from highway_crosswalk import Obs

#: Bin edges of the discretised observation (physical units).
TTC_EDGES = np.array([-4.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0])  # [s]
SPEED_EDGES = np.array([2.0, 5.0, 8.0, 11.0, 14.0])  # AV speed [m/s]
DX_EDGES = np.array([-4.0, 0.0, 10.0, 25.0])  # pedestrian ahead of the AV's centre [m]


def features(obs: np.ndarray, scale: np.ndarray, agent: str) -> tuple[int, ...]:
    """A small discrete state of one agent's (scaled) observation."""
    physical = obs * scale
    ttc = int(np.digitize(physical[Obs.TTC], TTC_EDGES))
    walking = int(physical[Obs.PEDESTRIAN_SPEED] != 0.0)
    if agent == "av":
        speed = int(np.digitize(physical[Obs.AV_SPEED], SPEED_EDGES))
        dx = int(np.digitize(physical[Obs.DX], DX_EDGES))
        on_street = int(
            physical[Obs.PDTC] > 0.5 and physical[Obs.PDTC] < physical[Obs.STREET_WIDTH] + 0.5
        )
        return ttc, speed, dx, walking, on_street
    return ttc, walking


class QLearner:
    """Tabular Q-learning with an epsilon-greedy behaviour policy.

    :param n_actions: size of the agent's Discrete action space.
    :param rng: the learner's own random generator (seeded by the caller).
    :param alpha: learning rate; :param gamma: discount; :param epsilon: exploration rate.
    """

    def __init__(
        self,
        n_actions: int,
        rng: np.random.Generator,
        alpha: float = 0.1,
        gamma: float = 0.99,
        epsilon: float = 0.1,
    ) -> None:
        self.q: defaultdict[tuple, np.ndarray] = defaultdict(lambda: np.zeros(n_actions))
        self.n_actions, self.rng = n_actions, rng
        self.alpha, self.gamma, self.epsilon = alpha, gamma, epsilon

    def act(self, state: tuple, greedy: bool = False) -> int:
        if not greedy and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        values = self.q[state]
        return int(self.rng.choice(np.flatnonzero(values == values.max())))

    def update(
        self, state: tuple, action: int, reward: float, next_state: tuple, terminal: bool
    ) -> None:
        target = reward if terminal else reward + self.gamma * self.q[next_state].max()
        self.q[state][action] += self.alpha * (target - self.q[state][action])


def run_episode(env, learners, scale, seed: int, learn: bool) -> dict:
    observations, _ = env.reset(seed=seed)
    states = {a: features(observations[a], scale, a) for a in env.agents}
    infos: dict = {}
    while env.agents:
        actions = {a: learners[a].act(states[a], greedy=not learn) for a in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        for agent in actions:
            next_state = features(observations[agent], scale, agent)
            if learn:
                learners[agent].update(
                    states[agent],
                    actions[agent],
                    rewards[agent],
                    next_state,
                    terminal=terminations[agent],
                )
            states[agent] = next_state
    info = next(iter(infos.values()))
    return {"collision": info["collision"], "time": info["time"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=int, default=2000, help="training episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=200,
        help="greedy evaluation episodes (default: %(default)s)",
    )
    parser.add_argument(
        "--ped-noise", type=float, default=0.0, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args()

    # Training margin eta = 1.5 m, as the project's level-2 agents train.
    env = highway_crosswalk.parallel_env(pedestrian_noise=args.ped_noise, collision_margin=1.5)
    scale = np.asarray(env.env.config["observation_scale"])
    learners = {
        agent: QLearner(env.action_space(agent).n, np.random.default_rng([args.seed, i]))
        for i, agent in enumerate(env.possible_agents)
    }
    block = max(1, args.episodes // 5)
    collisions = 0
    for episode in range(args.episodes):
        collisions += run_episode(
            env, learners, scale, seed=args.seed * 1_000_003 + episode, learn=True
        )["collision"]
        if (episode + 1) % block == 0 or episode + 1 == args.episodes:
            done_in_block = (episode % block) + 1
            print(
                f"episodes {episode + 1 - done_in_block}-{episode}: collision rate "
                f"{collisions / done_in_block:.3f} (eta = 1.5 m, exploring)"
            )
            collisions = 0
    env.close()

    # Greedy evaluation with the evaluation margin eta = 0.5 m, on episodes not trained on.
    env = highway_crosswalk.parallel_env(pedestrian_noise=args.ped_noise, collision_margin=0.5)
    results = [
        run_episode(env, learners, scale, seed=10**9 + i, learn=False)
        for i in range(args.eval_episodes)
    ]
    env.close()
    rate = np.mean([r["collision"] for r in results])
    print(
        f"two independent learners: greedy collision rate {rate:.3f} over {len(results)} "
        f"episodes (eta = 0.5 m); Q-table states: av {len(learners['av'].q)}, "
        f"pedestrian {len(learners['pedestrian'].q)}"
    )


if __name__ == "__main__":
    main()
