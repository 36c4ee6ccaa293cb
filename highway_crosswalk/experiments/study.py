"""A ``tune`` study: what its trials train on (:class:`TuneConfig`, stored with the study), its
Optuna storage, its pruner, and queries of its trials (for ``tune`` and ``tune report``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from highway_crosswalk.common.extras import missing

try:
    import optuna
    from optuna.trial import TrialState
except ModuleNotFoundError as error:
    raise missing("tune", "the hyperparameter search (highway-crosswalk tune)") from error

from highway_crosswalk.common.checks import (
    check_choice,
    check_noise,
    check_positive_int,
    check_seed,
)
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, get_setting
from highway_crosswalk.experiments import tune_defaults as defaults
from highway_crosswalk.experiments.search_space import DEFAULT_SPACE, parse_space, space_json
from highway_crosswalk.experiments.tune_defaults import PRUNER_STARTUP_TRIALS, PRUNERS
from highway_crosswalk.training.options import OPTIONS

#: Trial states that count towards ``trials`` (a failed trial does not).
_COUNTED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING)


@dataclass(frozen=True)
class TuneConfig:
    """What every trial of a study trains on, stored with the study.

    :param settings: the trained settings ('1', '2'; default both).
    :param ped_noises: alpha_ped levels of each trial (default 0.1 and 0.3).
    :param seeds: seeds of each (setting, alpha_ped) (default 0 and 1).
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param episodes: training episodes of each run (default 3,000).
    :param eval_episodes: final evaluation episodes of each run (default 1,000).
    :param validate_every: episodes between validations, the pruner's intermediate values
        (default 500).
    :param validation_episodes: episodes of each validation (default 200).
    :param select: which models a run keeps and is scored on (the options table's
        ``select``: default 'validated-average'; 'final' is the paper's).
    :param precision: the fleets' update products, 'fp32' (default) or 'bf16'
        (:class:`~highway_crosswalk.training.fleet.FleetTrainer`'s ``precision``).
    :param eval_engine: the validations' and final evaluations' engine, 'reference' (default)
        or 'vector' (:class:`~highway_crosswalk.training.fleet.FleetTrainer`'s).
    :param env_engine: what steps the training episodes, 'reference' (default) or 'vector'
        (:class:`~highway_crosswalk.training.fleet.FleetTrainer`'s).
    :param space: the search space in its JSON form
        (:func:`~highway_crosswalk.experiments.search_space.parse_space`; default
        :data:`~highway_crosswalk.experiments.search_space.DEFAULT_SPACE`).
    :raises ValueError: naming the bad field.
    """

    settings: tuple[str, ...] = defaults.SETTINGS
    ped_noises: tuple[float, ...] = defaults.PED_NOISES
    seeds: tuple[int, ...] = tuple(range(defaults.SEEDS))
    av_noise: float = PAPER_AV_NOISE
    episodes: int = defaults.EPISODES
    eval_episodes: int = defaults.EVAL_EPISODES
    validate_every: int = defaults.VALIDATE_EVERY
    validation_episodes: int = defaults.VALIDATION_EPISODES
    select: str = OPTIONS["select"].default
    precision: str = OPTIONS["precision"].default
    eval_engine: str = OPTIONS["eval_engine"].default
    env_engine: str = OPTIONS["env_engine"].default
    space: Mapping[str, Any] = field(default_factory=lambda: space_json(DEFAULT_SPACE, {}))

    def __post_init__(self) -> None:
        settings = tuple(dict.fromkeys(get_setting(str(s)).name for s in self.settings))
        for name in settings:
            if not get_setting(name).trains:
                raise ValueError(f"tune trains settings 1 and 2; got setting {name!r}.")
        if not settings or not self.ped_noises or not self.seeds:
            raise ValueError("tune needs at least one setting, alpha_ped level and seed.")
        set_ = object.__setattr__  # frozen: normalise once, here
        set_(self, "settings", settings)
        noises = (check_noise("ped_noise", n) for n in self.ped_noises)
        set_(self, "ped_noises", tuple(dict.fromkeys(noises)))
        set_(self, "seeds", tuple(dict.fromkeys(check_seed("seed", s) for s in self.seeds)))
        set_(self, "av_noise", check_noise("av_noise", self.av_noise))
        for name in ("episodes", "eval_episodes", "validate_every", "validation_episodes"):
            set_(self, name, check_positive_int(name, getattr(self, name)))
        for name in ("select", "precision", "eval_engine", "env_engine"):
            OPTIONS[name].check(getattr(self, name))  # (the options table's checks)
        parse_space(self.space)

    def distributions(self) -> tuple[dict[str, optuna.distributions.BaseDistribution], dict]:
        """(searched distributions, fixed hyperparameters) of :attr:`space`."""
        return parse_space(self.space)

    def to_json(self) -> dict[str, Any]:
        """The config as stored with the study."""
        data = asdict(self)
        return {
            **data,
            "settings": list(self.settings),
            "ped_noises": list(self.ped_noises),
            "seeds": list(self.seeds),
            "space": dict(self.space),
        }

    def cells(self) -> list[tuple[str, float, int]]:
        """Every (setting, alpha_ped, seed) a trial trains."""
        return [(s, n, seed) for s in self.settings for n in self.ped_noises for seed in self.seeds]


# ----------------------------------------------------------------- the study


def default_storage(out: str | Path) -> str:
    """The study's storage when none is given: ``sqlite:///OUT/tune.db``."""
    return f"sqlite:///{Path(out).resolve() / 'tune.db'}"


def _storage(url: str) -> optuna.storages.BaseStorage:
    """An Optuna storage for ``url``; SQLite waits up to a minute for another process's write."""
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///") :]).parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}})
    return optuna.storages.RDBStorage(url) if "://" in url else optuna.storages.get_storage(url)


def make_pruner(pruner: str, config: TuneConfig) -> optuna.pruners.BasePruner:
    """The study's pruner: Optuna's median pruner, from the validations after a third of the
    training, once :data:`PRUNER_STARTUP_TRIALS` trials have finished; or none."""
    check_choice("pruner", pruner, PRUNERS)
    if pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(
        n_startup_trials=PRUNER_STARTUP_TRIALS, n_warmup_steps=config.episodes // 3
    )


def open_study(
    study_name: str, storage: str, config: TuneConfig, pruner: str = "median"
) -> optuna.Study:
    """Create the study, or load it where it exists; its stored config must be ``config``.

    :raises ValueError: if the study exists with another config (naming the fields).
    """
    study = optuna.create_study(
        study_name=study_name,
        storage=_storage(storage),
        direction="minimize",
        load_if_exists=True,
        pruner=make_pruner(pruner, config),
    )
    wanted = config.to_json()
    stored = study.user_attrs.get("tune_config")
    if stored is not None:  # a field added since the study was created: its default then
        added = {f.name: f.default for f in fields(TuneConfig) if f.default is not MISSING}
        stored = {**added, **stored}
    if stored is None:
        study.set_user_attr("tune_config", wanted)
    elif stored != wanted:
        differ = sorted(key for key in wanted if stored.get(key) != wanted[key])
        raise ValueError(
            f"Study {study_name!r} in {storage} was created with another config "
            f"({', '.join(differ)} differ: stored {[stored.get(k) for k in differ]}); "
            "use its settings or another --study name."
        )
    return study


def load_study(study_name: str, storage: str) -> optuna.Study:
    """An existing study (for ``tune report``).

    :raises ValueError: if the storage holds no study of that name (naming those it holds).
    """
    store = _storage(storage)
    names = [s.study_name for s in optuna.get_all_study_summaries(store)]
    if study_name not in names:
        raise ValueError(f"No study {study_name!r} in {storage}; it holds {sorted(names)}.")
    return optuna.load_study(study_name=study_name, storage=store)


def config_from_json(data: Mapping[str, Any]) -> TuneConfig:
    """A :class:`TuneConfig` from :meth:`TuneConfig.to_json`."""
    lists = ("settings", "ped_noises", "seeds")
    return TuneConfig(**{**data, **{key: tuple(data[key]) for key in lists}})


def study_config(study: optuna.Study) -> TuneConfig:
    """The :class:`TuneConfig` a study was created with."""
    return config_from_json(study.user_attrs["tune_config"])


def counted_trials(study: optuna.Study) -> int:
    """Trials that count towards ``trials``: finished, pruned or running (not failed)."""
    return len(study.get_trials(deepcopy=False, states=_COUNTED))


def finished_trials(study: optuna.Study) -> int:
    """Trials finished or pruned."""
    states = (TrialState.COMPLETE, TrialState.PRUNED)
    return len(study.get_trials(deepcopy=False, states=states))


def trial_dir(out: Path, number: int) -> Path:
    """Where trial ``number`` keeps its runs."""
    return out / "trials" / f"trial-{number:04d}"


def best_trial(study: optuna.Study) -> dict[str, Any] | None:
    """The best finished trial's number, value, params and score parts, or None."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not done:
        return None
    best = min(done, key=lambda t: float(t.value))  # type: ignore[arg-type]
    return {
        "number": best.number,
        "value": best.value,
        "params": dict(best.params),
        **{k: v for k, v in best.user_attrs.items() if k not in ("out", "batch")},
    }


__all__ = [
    "PRUNERS",
    "TuneConfig",
    "best_trial",
    "config_from_json",
    "counted_trials",
    "default_storage",
    "finished_trials",
    "load_study",
    "make_pruner",
    "open_study",
    "study_config",
    "trial_dir",
]
