"""The paper's three settings: who learns, which rules the others follow, which margins apply.

This is the one place that maps a setting name to agents; training, evaluation, sweeps and
videos all ask it.
"""

from __future__ import annotations

from dataclasses import dataclass

TRAIN_COLLISION_MARGIN = 1.5  # [m] eta_train: the grown footprint while level-2 agents learn
EVAL_COLLISION_MARGIN = 0.5  # [m] eta: the footprint margin in evaluation (and the env default)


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
    "1": Setting("1", ("av",), None, "ttc_rule",
                 "level-2 AV (DQN) against the level-1 TTC-rule pedestrian"),
    "2": Setting("2", ("av", "pedestrian"), None, None,
                 "level-2 AV and level-2 pedestrian, independent DQN learners trained together"),
    "X": Setting("X", (), "best_response", "ttc_rule",
                 "level-1 best-response AV against the level-1 TTC-rule pedestrian"),
}


def get_setting(name: str | int) -> Setting:
    """The setting called ``name`` ('1', '2', 'X'; case-insensitive, ints accepted)."""
    key = str(name).upper()
    if key not in SETTINGS:
        raise ValueError(f"Unknown setting {name!r}; allowed: {list(SETTINGS)}.")
    return SETTINGS[key]
