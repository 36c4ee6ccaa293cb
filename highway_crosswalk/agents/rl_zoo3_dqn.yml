# rl-zoo3 hyperparameters of SB3's DQN on crosswalk-v0 (the AV learns against the TTC-rule
# pedestrian: setting 1): the project's defaults (highway_crosswalk/agents/hyperparams.py) as far
# as plain DQN takes them; tests/test_rl_zoo3.py checks that they match. See
# docs/tutorials/rl-zoo3.md. Train with
#   python -m rl_zoo3.train --algo dqn --env crosswalk-v0 --gym-packages highway_crosswalk \
#     -conf "$(python -m highway_crosswalk.agents.zoo)"
crosswalk-v0:
  # about the paper's 8,000 training episodes of about 60 steps (0.1 s each)
  n_timesteps: !!float 5e5
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[128, 128])"
  learning_rate: !!float 5e-4
  buffer_size: 50000
  learning_starts: 1000
  batch_size: 64
  tau: 1.0
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 1000
  max_grad_norm: 10.0
  n_steps: 3
  # epsilon falls linearly from 1 to its floor over the first 10 % of the steps: the paper's
  # decay ends at episode 800 of 8,000 (counted in steps here, and without the random episodes)
  exploration_fraction: 0.1
  exploration_final_eps: 0.05
