"""The paper's DQN as stable-baselines3 components: subclasses of SB3's DQN, policy and buffer.

SB3 2.9.2 already has Huber loss, gradient clipping (``max_grad_norm``), n-step returns
(:class:`~stable_baselines3.common.buffers.NStepReplayBuffer`) and the update frequency. This
module adds what it lacks, each switchable by one constructor argument of :class:`CrosswalkDQN`
whose default is the paper's:

=====================  ==========================  ===================================
extension              argument                    where
=====================  ==========================  ===================================
double-DQN target      ``double_q=True``           :meth:`CrosswalkDQN.td_target`
dueling head           ``dueling=True``            :class:`DuelingQNetwork`
n-step returns         ``n_steps=3``               SB3's ``NStepReplayBuffer``
combined replay        ``combined_replay=True``    :class:`CombinedNStepReplayBuffer`
Huber loss (delta 1)   ``huber_delta=1.0``         :meth:`CrosswalkDQN.loss`
gradient clipping 10   ``max_grad_norm=10``        SB3
update every step      ``train_freq=1``,           SB3
                       ``gradient_steps=1``
50,000 transitions     ``buffer_size=50_000``      SB3
episode-counted eps    ``random_episodes=250``,    :class:`~.exploration.EpisodeEpsilonSchedule`
                       ``epsilon_decay_end=800``
biased random actions  ``random_action_probabilities``  :meth:`CrosswalkDQN.random_actions`
held random actions    ``exploration_zeta=2``      :class:`~.exploration.HeldRandomAction`
advantage learning     ``advantage_learning=0``    :meth:`CrosswalkDQN.td_target`
=====================  ==========================  ===================================

All randomness of exploration (the epsilon coin flip, the random actions) and of replay
sampling comes from generators owned by the model and its buffer, seeded from ``seed``, never
from the global ``np.random`` (which every SB3 constructor reseeds).

A saved model is an ordinary SB3 zip: ``CrosswalkDQN.load(path)`` restores it without
``custom_objects`` (the policy is registered in :attr:`CrosswalkDQN.policy_aliases`), and
without unpickling anything the file holds unless told ``trust=True``
(:mod:`~highway_crosswalk.agents.safe_load`); a replay buffer, a pickle, loads only so told.
"""

from __future__ import annotations

import io
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs, ReplayBufferSamples, Schedule
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.agents import targets
from highway_crosswalk.agents.exploration import (
    RANDOM_ACTION_PROBABILITIES,
    EpisodeEpsilonSchedule,
    HeldRandomAction,
    check_probabilities,
)
from highway_crosswalk.envs.actions import ACTIONS_BY_AGENT

#: The agent a model acts for, by the size of its action space.
AGENT_BY_ACTIONS = {n: agent for agent, n in ACTIONS_BY_AGENT.items()}


class DuelingQNetwork(QNetwork):
    """SB3's Q-network with an optional dueling head: Q = V + A - mean(A).

    With ``dueling=True`` the MLP ``net_arch`` is a shared trunk, followed by a value head
    (one output) and an advantage head (one output per action). With ``dueling=False`` it is
    SB3's plain :class:`~stable_baselines3.dqn.policies.QNetwork`.

    :param observation_space: observation space (from the policy).
    :param action_space: a ``Discrete`` action space (from the policy).
    :param features_extractor: SB3 features extractor (from the policy).
    :param features_dim: its output size (from the policy).
    :param net_arch: hidden layer sizes (from the policy; SB3's default [64, 64]).
    :param activation_fn: activation after each hidden layer (default ReLU).
    :param normalize_images: SB3's switch, unused for vector observations.
    :param dueling: use the dueling head (default True, the paper's).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        dueling: bool = True,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor,
            features_dim,
            net_arch,
            activation_fn,
            normalize_images,
        )
        self.dueling = bool(dueling)
        if self.dueling:
            del self.q_net
            trunk = create_mlp(self.features_dim, -1, self.net_arch, self.activation_fn)
            self.trunk = nn.Sequential(*trunk)
            last = self.net_arch[-1] if self.net_arch else self.features_dim
            self.value_head = nn.Linear(last, 1)
            self.advantage_head = nn.Linear(last, int(self.action_space.n))

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """Q-values, shape (batch, n_actions)."""
        features = self.extract_features(obs, self.features_extractor)
        if not self.dueling:
            return self.q_net(features)
        hidden = self.trunk(features)
        return self.combine(self.value_head(hidden), self.advantage_head(hidden))

    @staticmethod
    def combine(value: th.Tensor, advantage: th.Tensor) -> th.Tensor:
        """The dueling aggregation Q = V + A - mean_a(A) (Wang et al. 2016, eq. 9).

        :param value: V, shape (batch, 1).
        :param advantage: A, shape (batch, n_actions).
        """
        return value + advantage - advantage.mean(dim=1, keepdim=True)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["dueling"] = self.dueling
        return data


class DuelingDQNPolicy(DQNPolicy):
    """SB3's DQN policy building :class:`DuelingQNetwork` s (online and target).

    Takes SB3's ``DQNPolicy`` arguments (``net_arch``, ``activation_fn``, ...) plus
    ``dueling`` (default True): whether both Q-networks use the dueling head.
    """

    def __init__(self, *args: Any, dueling: bool = True, **kwargs: Any) -> None:
        self.dueling = bool(dueling)  # read by make_q_net() during the parent's _build()
        super().__init__(*args, **kwargs)

    def make_q_net(self) -> DuelingQNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return DuelingQNetwork(**net_args, dueling=self.dueling).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["dueling"] = self.dueling
        return data


class CombinedNStepReplayBuffer(NStepReplayBuffer):
    """SB3's n-step replay buffer with combined experience replay (Zhang & Sutton 2017).

    With ``combined=True`` every sampled batch holds the newest transition (the last one
    added), the other ``batch_size - 1`` are drawn uniformly. Indices are drawn from the
    buffer's own generator ``rng``, seeded by ``seed``. ``n_steps=1`` gives 1-step returns.
    Time-outs (``info["TimeLimit.truncated"]``) bootstrap, as in SB3.

    :param n_steps: n of the n-step return (from :class:`CrosswalkDQN`).
    :param gamma: discount for the n-step return (from :class:`CrosswalkDQN`).
    :param combined: put the newest transition in every batch (default True, the paper's).
    :param seed: seed of the sampling generator (from :class:`CrosswalkDQN`; None: fresh entropy).
    """

    def __init__(
        self,
        *args: Any,
        n_steps: int = 3,
        gamma: float = 0.99,
        combined: bool = True,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, n_steps=n_steps, gamma=gamma, **kwargs)
        if self.n_envs != 1:
            raise ValueError(
                f"CombinedNStepReplayBuffer supports n_envs=1 only; got {self.n_envs}."
            )
        self.combined = bool(combined)
        self.rng = np.random.default_rng(None if seed is None else [int(seed), 1])

    @property
    def newest_index(self) -> int:
        """Index of the last transition added."""
        return (self.pos - 1) % self.buffer_size

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """A batch of ``batch_size`` n-step transitions (the newest one last when combined).

        As in SB3, the slot at ``pos`` (about to be overwritten) is never sampled.
        """
        if self.size() == 0:
            raise ValueError("Cannot sample from an empty replay buffer.")
        n_random = batch_size - 1 if self.combined else batch_size
        if self.full:
            batch_inds = (
                self.rng.integers(1, self.buffer_size, size=n_random) + self.pos
            ) % self.buffer_size
        else:
            batch_inds = self.rng.integers(0, self.pos, size=n_random)
        if self.combined:
            batch_inds = np.append(batch_inds, self.newest_index)
        return self._get_samples(batch_inds, env=env)


class CrosswalkDQN(DQN):
    """The paper's level-2 agent: SB3's DQN with the double-DQN target, a dueling head, n-step
    returns, combined replay, an episode-counted epsilon and biased random actions.

    Every argument of SB3's :class:`~stable_baselines3.DQN` is accepted (same meaning); the
    defaults (from :mod:`highway_crosswalk.agents.hyperparams`) are the paper's where it gives
    them (marked *paper*) and the project's otherwise (see docs/agents.md).

    :param policy: the policy, default ``"MlpPolicy"`` (here :class:`DuelingDQNPolicy`).
    :param env: the environment, or None with ``observation_space`` and ``action_space`` for a
        model driven by hand (the two-learner trainer).
    :param learning_rate: Adam step size (project: 5e-4).
    :param learning_rate_drop: (episode, factor): from the episode with that index on, the step
        size is ``learning_rate`` times factor, a step decay counted in episodes as epsilon is
        (:func:`~highway_crosswalk.agents.hyperparams.dropped_learning_rate`); None (project
        default) keeps it constant.
    :param buffer_size: replay capacity in transitions (*paper*: 50,000).
    :param learning_starts: transitions collected before the first update (project: 1,000).
    :param batch_size: minibatch size (project: 64).
    :param tau: target soft-update coefficient (1: hard copy, project).
    :param gamma: discount (project: 0.99).
    :param train_freq: env steps between updates (*paper*: 1).
    :param gradient_steps: updates per update round (*paper*: 1).
    :param target_update_interval: env steps between target copies (project: 1,000).
    :param max_grad_norm: gradient-norm clip (*paper*: 10).
    :param n_steps: n of the n-step return (project: 3; 1 disables it).
    :param double_q: double-DQN target (*paper*: True; False: SB3's max over the target net).
    :param dueling: dueling head (*paper*: True).
    :param combined_replay: newest transition in every batch (*paper*: True).
    :param huber_delta: delta of the Huber loss (*paper*: 1.0); None uses the squared error.
    :param net_arch: hidden layer sizes of the MLP (project: (128, 128)); overridden by
        ``policy_kwargs["net_arch"]``.
    :param random_episodes: episodes acting fully at random (*paper*: 250).
    :param epsilon_decay_end: episode where epsilon reaches its floor (*paper*: 800).
    :param exploration_final_eps: the epsilon floor (project: 0.05, docs/agents.md "Why runs
        fail": 0.01 left setting-2 pairs colliding where 0.05 did not).
    :param random_action_probabilities: distribution of random actions, one probability per
        action; None takes the agent's (see :mod:`highway_crosswalk.agents.exploration`).
    :param exploration_zeta: hold each random action for n ~ Zeta(exploration_zeta) decisions
        (epsilon-z-greedy, :class:`~highway_crosswalk.agents.exploration.HeldRandomAction`;
        a number > 1; project default 2, as in its paper: docs/agents.md "Why runs fail");
        None draws every decision afresh, the paper's epsilon-greedy. It holds in
        :meth:`predict`; SB3's warm-up actions of ``learn()`` stay one decision each.
    :param advantage_learning: alpha of advantage learning (Bellemare, Ostrovski, Guez, Thomas
        and Munos, "Increasing the Action Gap", AAAI 2016), in [0, 1): the TD target subtracts
        alpha * (max_b Q_target(s, b) - Q_target(s, a)), which keeps the greedy policy of the
        fixed point and widens the gap to every other action by a factor 1 / (1 - alpha), so
        that actions a step's cost apart are not swamped by the network's error. 0 (project
        default) is the paper's target.
    :param agent: 'av' or 'pedestrian', saved with the model; None infers it from the action
        space size (6: AV, 2: pedestrian).
    :param observation_space: observation space when ``env`` is None.
    :param action_space: action space when ``env`` is None.
    :param seed: seeds SB3 (global numpy/torch, reseeded by every constructor) and the
        model's own exploration and replay generators.
    :param device: torch device (default "cpu": small MLPs are faster there).
    :param kwargs: other SB3 DQN arguments (``tensorboard_log``, ``policy_kwargs``, ``verbose``...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **DQN.policy_aliases,
        "MlpPolicy": DuelingDQNPolicy,
        "DuelingMlpPolicy": DuelingDQNPolicy,
    }
    policy: DuelingDQNPolicy

    def __init__(
        self,
        policy: str | type[DQNPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = hp.LEARNING_RATE,
        learning_rate_drop: Sequence[float] | None = hp.LEARNING_RATE_DROP,
        buffer_size: int = hp.BUFFER_SIZE,
        learning_starts: int = hp.LEARNING_STARTS,
        batch_size: int = hp.BATCH_SIZE,
        tau: float = hp.TAU,
        gamma: float = hp.GAMMA,
        train_freq: int | tuple[int, str] = hp.TRAIN_FREQ,
        gradient_steps: int = hp.GRADIENT_STEPS,
        target_update_interval: int = hp.TARGET_UPDATE_INTERVAL,
        max_grad_norm: float = hp.MAX_GRAD_NORM,
        n_steps: int = hp.N_STEPS,
        double_q: bool = hp.DOUBLE_Q,
        dueling: bool = hp.DUELING,
        combined_replay: bool = hp.COMBINED_REPLAY,
        huber_delta: float | None = hp.HUBER_DELTA,
        net_arch: Sequence[int] = hp.NET_ARCH,
        random_episodes: int = hp.RANDOM_EPISODES,
        epsilon_decay_end: int = hp.EPSILON_DECAY_END,
        exploration_final_eps: float = hp.EXPLORATION_FINAL_EPS,
        random_action_probabilities: Sequence[float] | None = None,
        exploration_zeta: float | None = hp.EXPLORATION_ZETA,
        advantage_learning: float = hp.ADVANTAGE_LEARNING,
        agent: str | None = None,
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        seed: int | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        arguments = locals()  # every hyperparameter, checked by its meaning
        hp.check_hyperparams({name: arguments[name] for name in hp.DEFAULTS})
        if agent is not None and agent not in AGENT_BY_ACTIONS.values():
            raise ValueError(f"agent must be 'av', 'pedestrian' or None; got {agent!r}.")
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        policy_kwargs.setdefault("net_arch", list(net_arch))
        self._set_dueling(policy, policy_kwargs, dueling, _init_setup_model)
        replay_buffer_kwargs = {
            "n_steps": int(n_steps),
            "gamma": float(gamma),
            "combined": bool(combined_replay),
            "seed": seed,
            **(kwargs.pop("replay_buffer_kwargs", None) or {}),
        }
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=kwargs.pop("replay_buffer_class", CombinedNStepReplayBuffer),
            replay_buffer_kwargs=replay_buffer_kwargs,
            n_steps=int(n_steps),
            target_update_interval=target_update_interval,
            exploration_initial_eps=1.0,
            exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm,
            policy_kwargs=policy_kwargs,
            seed=seed,
            device=device,
            _init_setup_model=False,
            **kwargs,
        )
        if env is None and observation_space is not None and action_space is not None:
            self.observation_space = observation_space
            self.action_space = action_space
            self.n_envs = 1
        self.double_q = bool(double_q)
        self.learning_rate_drop = hp.plain(learning_rate_drop)  # (episode, factor) or None
        self.huber_delta = None if huber_delta is None else float(huber_delta)
        self.epsilon_schedule = EpisodeEpsilonSchedule(
            int(random_episodes), int(epsilon_decay_end), float(exploration_final_eps)
        )
        self.agent = agent
        self.exploration_zeta = None if exploration_zeta is None else float(exploration_zeta)
        self.advantage_learning = float(advantage_learning)
        # the random action each observation row holds (exploration state, not saved)
        self._held_actions: list[HeldRandomAction] = []
        self._random_action_probabilities = (
            None if random_action_probabilities is None else tuple(random_action_probabilities)
        )
        self.recent_losses: list[float] = []
        if _init_setup_model:
            if self.observation_space is None or self.action_space is None:
                raise ValueError(
                    "CrosswalkDQN needs an env, or both observation_space and action_space."
                )
            self._setup_model()

    # ------------------------------------------------------------------ setup

    def _set_dueling(
        self, policy: Any, policy_kwargs: dict[str, Any], dueling: bool, checked: bool
    ) -> None:
        """Put ``dueling`` into ``policy_kwargs`` for a dueling policy class; refuse
        ``dueling=True`` with another class (where ``checked``: not while SB3's ``load``
        rebuilds a model)."""
        policy_class = (
            self.policy_aliases.get(policy, policy) if isinstance(policy, str) else policy
        )
        if isinstance(policy_class, type) and issubclass(policy_class, DuelingDQNPolicy):
            policy_kwargs.setdefault("dueling", bool(dueling))
        elif dueling and checked:
            raise ValueError(
                f"dueling=True needs a DuelingDQNPolicy; got policy {policy!r}. "
                "Pass dueling=False to use another policy class."
            )

    def _setup_model(self) -> None:
        with warnings.catch_warnings():
            # The n-step return is configured through replay_buffer_kwargs, as SB3 asks.
            warnings.filterwarnings(
                "ignore", message=r".*is ignored because a custom `replay_buffer_class`"
            )
            super()._setup_model()
        n_actions = int(self.action_space.n)  # type: ignore[attr-defined]
        if self.agent is None:
            self.agent = AGENT_BY_ACTIONS.get(n_actions)
        if self._random_action_probabilities is None and self.agent is not None:
            self._random_action_probabilities = RANDOM_ACTION_PROBABILITIES[self.agent]
        self.random_action_p = check_probabilities(self._random_action_probabilities, n_actions)
        if getattr(self, "_logger", None) is None:
            # A silent logger for a model driven by hand; learn() and set_logger() replace it.
            self._logger = Logger(folder=None, output_formats=[])
        # Restored by load() (set in __dict__ before _setup_model runs): keep its state.
        if getattr(self, "exploration_rng", None) is None:
            self.exploration_rng = np.random.default_rng(
                None if self.seed is None else [int(self.seed), 0]
            )

    # ------------------------------------------------------------------ exploration

    def current_epsilon(self) -> float:
        """epsilon for the current episode (``_episode_num`` finished episodes so far)."""
        return self.epsilon_schedule(self._episode_num)

    def random_actions(self, n: int) -> np.ndarray:
        """``n`` random actions drawn from ``random_action_p`` with the model's own generator."""
        return self.exploration_rng.choice(
            len(self.random_action_p), size=n, p=self.random_action_p
        )

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``; unless ``deterministic``, epsilon-greedy with this episode's
        epsilon, one coin flip per observation, random actions from ``random_action_p``.

        :param observation: one observation or a batch.
        :param state: passed through (no recurrent state).
        :param episode_start: unused (SB3's signature).
        :param deterministic: greedy actions only (default False, SB3's).
        """
        if deterministic:
            return self.policy.predict(observation, state, episode_start, True)
        epsilon = self.current_epsilon()
        vectorized = self.policy.is_vectorized_observation(observation)
        n = np.asarray(observation).shape[0] if vectorized else 1
        if self.exploration_zeta is not None:
            return self._predict_held(observation, state, episode_start, epsilon, n, vectorized)
        explore = self.exploration_rng.random(n) < epsilon
        if explore.all():
            actions = self.random_actions(n)
        else:
            actions, state = self.policy.predict(observation, state, episode_start, True)
            actions = np.array(actions).reshape(n)
            if explore.any():
                actions[explore] = self.random_actions(int(explore.sum()))
        return (actions if vectorized else np.array(actions[0])), state

    def _predict_held(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None,
        episode_start: np.ndarray | None,
        epsilon: float,
        n: int,
        vectorized: bool,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """:meth:`predict` with held random actions: row by row, the draws of
        :meth:`HeldRandomAction.decide`; the greedy actions of the rows that need one."""
        zeta = self.exploration_zeta
        assert zeta is not None  # predict() comes here only with held random actions
        if len(getattr(self, "_held_actions", [])) != n:  # a loaded model has none yet
            self._held_actions = [HeldRandomAction(zeta) for _ in range(n)]
        decided = [
            held.decide(
                self.exploration_rng, epsilon, self._episode_num, lambda: self.random_actions(1)[0]
            )
            for held in self._held_actions
        ]
        actions = np.zeros(n, dtype=np.int64)
        if any(action is None for action in decided):
            greedy, state = self.policy.predict(observation, state, episode_start, True)
            actions[:] = np.array(greedy).reshape(n)
        for row, action in enumerate(decided):
            if action is not None:
                actions[row] = action
        return (actions if vectorized else np.array(actions[0])), state

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        # SB3's warm-up draws uniform actions from the global generator: use ours instead.
        if self.num_timesteps < learning_starts:
            action = self.random_actions(n_envs)
        else:
            action, _ = self.predict(self._last_obs, deterministic=False)  # type: ignore[arg-type]
        return action, action

    def _on_step(self) -> None:
        super()._on_step()  # target-network update every target_update_interval steps
        self.exploration_rate = self.current_epsilon()
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    # ------------------------------------------------------------------ learning

    def td_target(
        self,
        rewards: th.Tensor,
        dones: th.Tensor,
        discounts: th.Tensor | float,
        next_observations: th.Tensor,
        observations: th.Tensor | None = None,
        actions: th.Tensor | None = None,
    ) -> th.Tensor:
        """The (n-step) TD target, shape (batch, 1).

        Double DQN: y = r + (1 - done) * discount * Q_target(s', argmax_a Q_online(s', a));
        without it: y = r + (1 - done) * discount * max_a Q_target(s', a). With
        ``advantage_learning`` alpha > 0, y - alpha * (max_b Q_target(s, b) - Q_target(s, a)).

        :param rewards: (n-step discounted) rewards, shape (batch, 1).
        :param dones: 1 for a terminal end of the n steps (not a time-out), shape (batch, 1).
        :param discounts: gamma ** (steps bootstrapped over), shape (batch, 1), or a float.
        :param next_observations: the observation to bootstrap from.
        :param observations: the observations the actions were taken in (needed with
            ``advantage_learning``).
        :param actions: the actions taken, shape (batch, 1) (needed with
            ``advantage_learning``).
        """
        alpha = getattr(self, "advantage_learning", 0.0)  # (models saved before it: 0)
        if alpha and (observations is None or actions is None):
            raise ValueError("advantage_learning needs the observations and actions.")
        with th.no_grad():
            return targets.td_target(
                rewards,
                dones,
                discounts,
                self.q_net_target(next_observations),
                next_q_online=self.q_net(next_observations) if self.double_q else None,
                q_target_here=self.q_net_target(observations) if alpha else None,
                actions=actions,
                alpha=alpha,
            )

    def loss(self, current_q: th.Tensor, target_q: th.Tensor) -> th.Tensor:
        """Huber loss with ``huber_delta`` (squared error when None), averaged over the batch
        (:func:`~highway_crosswalk.agents.targets.elementwise_loss`)."""
        return targets.elementwise_loss(current_q, target_q, self.huber_delta).mean()

    def _update_learning_rate(
        self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer
    ) -> None:
        """SB3's step size (its ``lr_schedule``), dropped by ``learning_rate_drop`` once the
        model has finished so many episodes (the fleet's rule: ``hp.dropped_learning_rate``)."""
        drop = getattr(self, "learning_rate_drop", None)  # (models saved before it: None)
        rate = self.lr_schedule(self._current_progress_remaining)
        rate = hp.dropped_learning_rate(rate, drop, self._episode_num)
        self.logger.record("train/learning_rate", rate)
        for optimizer in optimizers if isinstance(optimizers, list) else [optimizers]:
            for group in optimizer.param_groups:
                group["lr"] = rate

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's DQN update with :meth:`td_target` and :meth:`loss`; losses go to
        ``recent_losses`` (drained by the trainer for its per-episode log) and SB3's logger."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            target_q = self.td_target(
                replay_data.rewards,
                replay_data.dones,
                discounts,
                replay_data.next_observations,
                replay_data.observations,
                replay_data.actions,
            )
            current_q = th.gather(
                self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long()
            )
            loss = self.loss(current_q, target_q)
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.recent_losses.extend(losses)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "recent_losses", "_held_actions"]

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: str | Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        *,
        trust: bool = False,
        **kwargs: Any,
    ) -> CrosswalkDQN:
        """SB3's ``load``, unpickling nothing unless ``trust``: the project rebuilds every
        pickled entry (:func:`~highway_crosswalk.agents.safe_load.with_rebuilt_entries`) and
        refuses a zip holding others (a ``ValueError`` naming them).

        :param trust: unpickle the zip's entries the SB3 way (default False). Unsafe: a crafted
            zip runs its own code; only for files you made or trust.
        """
        if not trust:
            from highway_crosswalk.agents.safe_load import with_rebuilt_entries

            custom_objects = with_rebuilt_entries(path, custom_objects)
        return super().load(
            path, env, device, custom_objects, print_system_info, force_reset, **kwargs
        )

    def load_replay_buffer(
        self,
        path: str | Path | io.BufferedIOBase,
        truncate_last_traj: bool = True,
        *,
        trust: bool = False,
    ) -> None:
        """SB3's ``load_replay_buffer``, only with ``trust=True`` (else a ``ValueError``): a
        buffer is a pickle, which can run code (the trainers load only signed checkpoints')."""
        if not trust:
            shown = str(path) if isinstance(path, (str, os.PathLike)) else "file"
            raise ValueError(
                f"The replay buffer {shown!r} is a pickle, which can run code when loaded; "
                "pass trust=True only for one you saved yourself."
            )
        super().load_replay_buffer(path, truncate_last_traj)
