"""The runs of a sweep: one :class:`RunSpec` per (setting, alpha_ped, seed)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from highway_crosswalk.common.checks import (
    check_choice,
    check_noise,
    check_positive_int,
    check_seed,
)
from highway_crosswalk.envs.settings import (
    PAPER_AV_NOISE,
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
    get_setting,
)

#: The trainers of settings 1 and 2: the fleet (:mod:`highway_crosswalk.training.fleet`, many
#: runs batched in one process) and SB3 (:mod:`highway_crosswalk.training.sb3`, one run each).
TRAINERS = ("fleet", "sb3")
#: Train options only the fleet trainer takes.
FLEET_ONLY_OPTIONS = ("snapshot_every", "precision", "env_engine")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    :param setting: '1', '2' or 'X'.
    :param ped_noise: alpha_ped, in training and evaluation (the paper trains at the level it
        evaluates).
    :param av_noise: alpha_AV (default: the paper's, ``PAPER_AV_NOISE``).
    :param seed: the run's seed (training and evaluation seeds derive from it).
    :param episodes: training episodes (settings 1, 2; default: the paper's 8,000).
    :param eval_episodes: evaluation episodes (default: the paper's 10,000).
    :param trainer: which trainer trains settings 1 and 2 (one of :data:`TRAINERS`).
    :param train_options: extra keyword arguments of the trainer (hyperparameters, ...).
    """

    setting: str
    ped_noise: float
    av_noise: float = PAPER_AV_NOISE
    seed: int = 0
    episodes: int = PAPER_TRAIN_EPISODES
    eval_episodes: int = PAPER_EVAL_EPISODES
    trainer: str = "fleet"
    train_options: tuple[tuple[str, Any], ...] = ()

    @property
    def run_id(self) -> str:
        """The run's directory name, e.g. ``setting-1_ped-0.30_av-0.05_seed-3``; runs with
        train options add a digest of them (``..._seed-3_opt-1a2b3c``), so that two runs that
        differ only in their hyperparameters never share a directory."""
        name = (
            f"setting-{self.setting}_ped-{self.ped_noise:.2f}"
            f"_av-{self.av_noise:.2f}_seed-{self.seed}"
        )
        if not self.train_options:
            return name
        digest = hashlib.sha1(json.dumps(self.train_options, default=repr).encode()).hexdigest()
        return f"{name}_opt-{digest[:6]}"

    @property
    def trains(self) -> bool:
        """Whether the run trains learners (settings 1 and 2), rather than only evaluating."""
        return get_setting(self.setting).trains

    @property
    def learners(self) -> int:
        """How many learners the run trains (setting 2: two)."""
        return len(get_setting(self.setting).learners)


def spec_from_dict(spec: Mapping[str, Any]) -> RunSpec:
    """``RunSpec`` from plain data (``asdict`` output, whose train_options pickle as lists)."""
    return RunSpec(
        **{**spec, "train_options": tuple(tuple(item) for item in spec.get("train_options", ()))}
    )


def make_specs(
    settings: Sequence[str],
    ped_noises: Sequence[float],
    seeds: int | Sequence[int],
    av_noise: float = PAPER_AV_NOISE,
    episodes: int = PAPER_TRAIN_EPISODES,
    eval_episodes: int = PAPER_EVAL_EPISODES,
    trainer: str = "fleet",
    train_options: Mapping[str, Any] | None = None,
    setting_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[RunSpec]:
    """The runs of a sweep: every setting x alpha_ped x seed (``seeds``: a count or a list).

    :param train_options: the trainer's options for every run (hyperparameters, ``select``).
    :param setting_options: more of them for the runs of one setting, by setting name (e.g.
        ``{"2": {"turns": 1000}}``: only setting 2 has two learners to alternate).
    :raises ValueError: naming the bad argument (a setting, noise level, seed, count or
        trainer), or a setting of ``setting_options`` that the sweep does not run.
    """
    seed_list = (
        list(range(check_positive_int("seeds", seeds))) if isinstance(seeds, int) else list(seeds)
    )
    if not seed_list:
        raise ValueError("A sweep needs at least one seed.")
    seed_list = [check_seed("seed", seed) for seed in seed_list]
    noises = [check_noise("ped_noise", noise) for noise in ped_noises]
    av_noise = check_noise("av_noise", av_noise)
    episodes = check_positive_int("episodes", episodes)
    eval_episodes = check_positive_int("eval_episodes", eval_episodes)
    names = [get_setting(s).name for s in settings]
    check_choice("trainer", trainer, TRAINERS)
    per_setting = {get_setting(s).name: dict(o) for s, o in (setting_options or {}).items()}
    missing = sorted(set(per_setting) - set(names))
    if missing:
        raise ValueError(
            f"Options were given for setting(s) {missing}, which the sweep does not run "
            f"(settings: {names})."
        )
    options_of = {
        name: tuple(sorted({**(train_options or {}), **per_setting.get(name, {})}.items()))
        for name in names
    }
    every_option = {key for options in options_of.values() for key, _ in options}
    if trainer != "fleet" and every_option & set(FLEET_ONLY_OPTIONS):
        raise ValueError(
            f"The train options {sorted(FLEET_ONLY_OPTIONS)} need the fleet trainer; got "
            f"trainer {trainer!r}."
        )
    return [
        RunSpec(name, noise, av_noise, seed, episodes, eval_episodes, trainer, options_of[name])
        for name in dict.fromkeys(names)
        for noise in dict.fromkeys(noises)
        for seed in seed_list
    ]
