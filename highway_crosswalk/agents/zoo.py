"""The rl-zoo3 hyperparameter file of ``crosswalk-v0``: SB3's plain DQN with this project's
defaults (:mod:`highway_crosswalk.agents.hyperparams`) as far as it takes them.

``python -m highway_crosswalk.agents.zoo`` prints the file's path, for rl-zoo3's ``-conf``;
``-conf highway_crosswalk.agents.zoo`` also works, as rl-zoo3 reads the ``hyperparams`` of a
module. See docs/tutorials/rl-zoo3.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: The YAML file, shipped in the package.
HYPERPARAMS_FILE = Path(__file__).with_name("rl_zoo3_dqn.yml")

#: :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` arguments that plain DQN lacks, and why.
NOT_IN_PLAIN_DQN: dict[str, str] = {
    "double_q": "SB3's DQN target takes the target network's max, not the online argmax",
    "dueling": "SB3's QNetwork has no value and advantage streams",
    "combined_replay": "SB3's replay buffer samples uniformly, without the newest transition",
    "random_episodes": "SB3's epsilon schedule counts steps, with no fully random episodes",
    "random_action_probabilities": "SB3's random actions are uniform",
    "exploration_zeta": "SB3's random actions last one decision",
    "advantage_learning": "SB3's target is the DQN target",
    "learning_rate_drop": "SB3's learning-rate schedules count steps of progress, not episodes",
}
# The others are the file's keys of the same name, except net_arch (in policy_kwargs),
# epsilon_decay_end (as exploration_fraction) and huber_delta (SB3's smooth_l1_loss is a Huber
# loss with delta 1, the default).


def load_hyperparams() -> dict[str, Any]:
    """The file's contents: hyperparameters by gymnasium id, as rl-zoo3 reads them.

    :raises ModuleNotFoundError: without PyYAML (rl-zoo3 depends on it).
    """
    import yaml

    with HYPERPARAMS_FILE.open(encoding="utf-8") as file:
        return yaml.safe_load(file)


def __getattr__(name: str) -> Any:
    if name == "hyperparams":  # rl-zoo3's ``-conf highway_crosswalk.agents.zoo``
        return load_hyperparams()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    print(HYPERPARAMS_FILE)
