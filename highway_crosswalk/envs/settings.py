"""The paper's three settings: who learns, which rules the others follow, which margins apply;
and the paper's experiment grid.

This is the one place that maps a setting name to agents, and that holds the paper's noise
levels, episode counts and seeds; training, evaluation, sweeps and videos all ask it.
"""

from __future__ import annotations

from dataclasses import dataclass

from highway_crosswalk.envs.actions import AGENTS
from highway_crosswalk.envs.config import BEST_RESPONSE, CONFIG_BY_NAME, TTC_RULE

TRAIN_COLLISION_MARGIN = 1.5  # [m] eta_train: the grown footprint while level-2 agents learn
#: [m] eta: the footprint margin in evaluation (the env's default ``collision_margin``).
EVAL_COLLISION_MARGIN: float = CONFIG_BY_NAME["collision_margin"].default
#: alpha_AV of every run of the paper (the env's default ``av_noise``).
PAPER_AV_NOISE: float = CONFIG_BY_NAME["av_noise"].default
#: The paper's alpha_ped grid, trained and evaluated at each level.
PAPER_PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
#: Seeds per (setting, alpha_ped) in the paper's figures.
PAPER_SEEDS = 8
#: Training episodes of a level-2 run in the paper.
PAPER_TRAIN_EPISODES = 8_000
#: Evaluation episodes of a run in the paper.
PAPER_EVAL_EPISODES = 10_000


@dataclass(frozen=True)
class Setting:
    """One of the paper's experimental settings."""

    name: str
    """'1', '2' or 'X'."""
    learners: tuple[str, ...]
    """Agents that are level-2 (DQN learners) in this setting."""
    av_rule: str | None
    """The AV's level-1 rule when it does not learn, else None."""
    pedestrian_rule: str | None
    """The pedestrian's level-1 rule when it does not learn, else None."""
    description: str
    train_collision_margin: float = TRAIN_COLLISION_MARGIN
    eval_collision_margin: float = EVAL_COLLISION_MARGIN

    @property
    def trains(self) -> bool:
        """Whether any agent learns (settings 1 and 2; setting X is evaluated only)."""
        return bool(self.learners)

    def rule(self, agent: str) -> str | None:
        """The rule ``agent`` ('av' or 'pedestrian') follows, or None if it learns."""
        return self.av_rule if agent == "av" else self.pedestrian_rule


SETTINGS: dict[str, Setting] = {
    "1": Setting(
        "1", ("av",), None, TTC_RULE, "level-2 AV (DQN) against the level-1 TTC-rule pedestrian"
    ),
    "2": Setting(
        "2",
        AGENTS,
        None,
        None,
        "level-2 AV and level-2 pedestrian, independent DQN learners trained together",
    ),
    "X": Setting(
        "X",
        (),
        BEST_RESPONSE,
        TTC_RULE,
        "level-1 best-response AV against the level-1 TTC-rule pedestrian",
    ),
}


def get_setting(name: str | int) -> Setting:
    """The setting called ``name`` ('1', '2', 'X'; case-insensitive, ints accepted)."""
    key = str(name).upper()
    if key not in SETTINGS:
        raise ValueError(f"Unknown setting {name!r}; allowed: {list(SETTINGS)}.")
    return SETTINGS[key]
