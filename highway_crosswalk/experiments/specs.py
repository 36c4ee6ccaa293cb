"""The runs of a sweep: one :class:`RunSpec` per (setting, alpha_ped, seed)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from highway_crosswalk.common.checks import check_noise, check_positive_int, check_seed
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.options import (
    OPTIONS,
    changed_options,
    hyperparameters,
    resolve_options,
    run_id,
    trainer_options,
)

#: What trains settings 1 and 2 (recorded in result.json and results.csv): the fleet.
TRAINER = "fleet"
#: The model selection of a run recorded before ``select`` was an option of its own: the
#: default then, the final models.
RECORDED_SELECT = "final"


def _default(name: str) -> Any:
    """A :class:`RunSpec` field's default: the options table's (a fresh copy of a list or
    dict for each spec)."""
    default = OPTIONS[name].default
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: json.loads(json.dumps(default)))
    return default


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its setting, alpha_ped and seed, and one field per option of the
    options table (:data:`~highway_crosswalk.training.options.OPTIONS`: the run's noise and
    length, model selection, engines and the learners' hyperparameters), each defaulting to
    the table's default. Build one with :func:`make_spec`, which checks every option.

    :param setting: '1', '2' or 'X'.
    :param ped_noise: alpha_ped, in training and evaluation (the paper trains at the level it
        evaluates).
    :param seed: the run's seed (training and evaluation seeds derive from it).
    """

    setting: str
    ped_noise: float
    seed: int = 0
    av_noise: float = _default("av_noise")
    episodes: int = _default("episodes")
    eval_episodes: int = _default("eval_episodes")
    select: str = _default("select")
    validate_every: int | None = _default("validate_every")
    validation_episodes: int = _default("validation_episodes")
    turns: int | None = _default("turns")
    env_options: dict[str, Any] = _default("env_options")
    env_engine: str = _default("env_engine")
    opponents: str | None = _default("opponents")
    ped_noise_mix: list[float] | None = _default("ped_noise_mix")
    eval_engine: str = _default("eval_engine")
    precision: str = _default("precision")
    snapshot_every: int | None = _default("snapshot_every")
    learning_rate: float = _default("learning_rate")
    learning_rate_drop: list[float] | None = _default("learning_rate_drop")
    buffer_size: int = _default("buffer_size")
    learning_starts: int = _default("learning_starts")
    batch_size: int = _default("batch_size")
    tau: float = _default("tau")
    gamma: float = _default("gamma")
    target_update_interval: int = _default("target_update_interval")
    max_grad_norm: float = _default("max_grad_norm")
    n_steps: int = _default("n_steps")
    double_q: bool = _default("double_q")
    dueling: bool = _default("dueling")
    combined_replay: bool = _default("combined_replay")
    huber_delta: float | None = _default("huber_delta")
    net_arch: list[int] = _default("net_arch")
    random_episodes: int = _default("random_episodes")
    epsilon_decay_end: int = _default("epsilon_decay_end")
    exploration_final_eps: float = _default("exploration_final_eps")
    exploration_zeta: float | None = _default("exploration_zeta")
    advantage_learning: float = _default("advantage_learning")
    random_action_probabilities: list[float] | None = _default("random_action_probabilities")

    @property
    def options(self) -> dict[str, Any]:
        """Every option of the run, by name."""
        return {name: getattr(self, name) for name in OPTIONS}

    @property
    def train_options(self) -> dict[str, Any]:
        """The options that make this run another than the defaults' (those that differ from
        their defaults and name the run: :func:`~highway_crosswalk.training.options.
        changed_options`), as result.json and results.csv record them."""
        return changed_options(self.options)

    @property
    def hyperparameters(self) -> dict[str, Any]:
        """The learners' hyperparameters (CrosswalkDQN arguments)."""
        return hyperparameters(self.options)

    @property
    def trainer_options(self) -> dict[str, Any]:
        """The options that are not hyperparameters."""
        return trainer_options(self.options)

    @property
    def run_id(self) -> str:
        """The run's directory name (:func:`~highway_crosswalk.training.options.run_id`),
        e.g. ``setting-1_ped-0.30_av-0.05_seed-3``; runs with options other than the defaults
        add a digest of them (``..._seed-3_opt-1a2b3c``)."""
        return run_id(self.setting, self.ped_noise, self.av_noise, self.seed, self.options)

    @property
    def trains(self) -> bool:
        """Whether the run trains learners (settings 1 and 2), rather than only evaluating."""
        return get_setting(self.setting).trains

    @property
    def learners(self) -> int:
        """How many learners the run trains (setting 2: two)."""
        return len(get_setting(self.setting).learners)

    def to_dict(self) -> dict[str, Any]:
        """The spec as plain data (sweep.json, a worker's job), with its ``run_id``."""
        return {**asdict(self), "run_id": self.run_id}


def make_spec(
    setting: str, ped_noise: float, seed: int, options: Mapping[str, Any] | None = None
) -> RunSpec:
    """A checked :class:`RunSpec`: the setting, noise and seed checked, the options resolved
    (:func:`~highway_crosswalk.training.options.resolve_options`).

    :raises ValueError: naming the bad argument or option.
    """
    return RunSpec(
        get_setting(setting).name,
        check_noise("ped_noise", ped_noise),
        check_seed("seed", seed),
        **resolve_options(options),
    )


def spec_from_dict(spec: Mapping[str, Any]) -> RunSpec:
    """A :class:`RunSpec` from plain data: :meth:`RunSpec.to_dict`'s, or a record written
    before every option was a field (its ``train_options`` pairs, the options then given; the
    others at today's defaults, but ``select`` at the one of then, :data:`RECORDED_SELECT`)."""
    data = {key: value for key, value in spec.items() if key in {f.name for f in fields(RunSpec)}}
    if "train_options" in spec and "select" not in spec:  # a record of the earlier layout
        data = {"select": RECORDED_SELECT, **data, **dict(spec["train_options"] or {})}
    identity = {key: data.pop(key) for key in ("setting", "ped_noise", "seed") if key in data}
    return RunSpec(**identity, **resolve_options(data))


def make_specs(
    settings: Sequence[str],
    ped_noises: Sequence[float],
    seeds: int | Sequence[int],
    options: Mapping[str, Any] | None = None,
    setting_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[RunSpec]:
    """The runs of a sweep: every setting x alpha_ped x seed (``seeds``: a count or a list).

    :param options: the runs' options (any of the options table; the rest at their defaults).
    :param setting_options: more of them for the runs of one setting, by setting name (e.g.
        ``{"2": {"turns": 1000}}``: only setting 2 has two learners to alternate).
    :raises ValueError: naming the bad argument (a setting, noise level, seed, count or
        option), or a setting of ``setting_options`` that the sweep does not run.
    """
    seed_list = (
        list(range(check_positive_int("seeds", seeds))) if isinstance(seeds, int) else list(seeds)
    )
    if not seed_list:
        raise ValueError("A sweep needs at least one seed.")
    seed_list = [check_seed("seed", seed) for seed in seed_list]
    noises = [check_noise("ped_noise", noise) for noise in ped_noises]
    names = [get_setting(s).name for s in settings]
    per_setting = {get_setting(s).name: dict(o) for s, o in (setting_options or {}).items()}
    missing = sorted(set(per_setting) - set(names))
    if missing:
        raise ValueError(
            f"Options were given for setting(s) {missing}, which the sweep does not run "
            f"(settings: {names})."
        )
    options_of = {
        name: resolve_options({**(options or {}), **per_setting.get(name, {})}) for name in names
    }
    check_positive_int("eval_episodes", options_of[names[0]]["eval_episodes"])
    return [
        RunSpec(name, noise, seed, **options_of[name])
        for name in dict.fromkeys(names)
        for noise in dict.fromkeys(noises)
        for seed in seed_list
    ]


__all__ = ["RECORDED_SELECT", "TRAINER", "RunSpec", "make_spec", "make_specs", "spec_from_dict"]
