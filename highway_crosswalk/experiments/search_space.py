"""What ``highway-crosswalk tune`` searches and how it scores a trial.

The *search space* maps :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument names to
Optuna distributions (:data:`DEFAULT_SPACE`), or, in a space file, to fixed values. Only the
project's own hyperparameters are searched by default: those the paper states (buffer size,
double/dueling/combined replay, the Huber delta, the clip norm, the random episodes and the
epsilon decay) keep the paper's values unless a space file frees them.

A trial's *score* (:func:`score`) is smaller-is-better and counts the worst seed, not the mean:
for each (setting, alpha_ped) cell the worst seed's failure rate (collisions plus timeouts, in
percent) is taken, and these are averaged over the cells; then the same for the AV's time to
goal, with a weight small enough that one failed episode in 1,000 outweighs 10 s; then the
trial's compute cost per learner step as a tie-break.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from highway_crosswalk.common.extras import missing

try:
    from optuna.distributions import (
        BaseDistribution,
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )
except ModuleNotFoundError as error:
    raise missing("tune", "the hyperparameter search (highway-crosswalk tune)") from error

from highway_crosswalk.agents.hyperparams import DEFAULTS, NET_ARCH, check_hyperparams
from highway_crosswalk.envs.actions import ACTIONS_BY_AGENT
from highway_crosswalk.envs.observations import OBSERVATION_SIZE

#: The searched hyperparameters and their ranges, by default. ``net_arch`` choices are written
#: as ``"128x128"`` (Optuna's choices are scalars); :func:`hyperparams_of` turns them back.
DEFAULT_SPACE: dict[str, BaseDistribution] = {
    "learning_rate": FloatDistribution(5e-5, 2e-3, log=True),
    "gamma": FloatDistribution(0.97, 0.998),
    "n_steps": IntDistribution(1, 8),
    "target_update_interval": IntDistribution(100, 5000, log=True),
    "learning_starts": IntDistribution(500, 10_000, log=True),
    "exploration_final_eps": FloatDistribution(0.001, 0.05, log=True),
    "batch_size": CategoricalDistribution([32, 64, 128]),
    "net_arch": CategoricalDistribution(["64x64", "128x128", "256x256"]),
}

#: Weight of the AV's time to goal [s] in the score, against failures [% of episodes].
TIME_WEIGHT = 0.01
#: Weight of the relative compute cost per learner step (1 for the default network and batch).
COST_WEIGHT = 1e-3
#: The AV's time to goal [s] counted for a run whose AV never arrived: the episode timeout.
NO_ARRIVAL_TIME = 15.0


def _arch_name(arch: Sequence[int]) -> str:
    return "x".join(str(int(size)) for size in arch)


def _parse_arch(value: Any) -> list[int]:
    """``"128x128"`` or ``[128, 128]`` as a list of layer sizes."""
    parts = value.split("x") if isinstance(value, str) else list(value)
    try:
        sizes = [int(part) for part in parts]
    except (TypeError, ValueError):
        sizes = []
    if not sizes or any(size < 1 for size in sizes):
        raise ValueError(f"net_arch must be layer sizes like '128x128'; got {value!r}.")
    return sizes


def hyperparams_of(params: Mapping[str, Any]) -> dict[str, Any]:
    """A trial's parameters (and a space's fixed values) as ``CrosswalkDQN`` arguments.

    :param params: by argument name; ``net_arch`` as ``"128x128"`` or a list.
    :raises ValueError: naming an unknown hyperparameter and the allowed ones.
    """
    unknown = sorted(set(params) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"Unknown hyperparameter(s) {unknown}; allowed: {sorted(DEFAULTS)}.")
    out = dict(params)
    if "net_arch" in out:
        out["net_arch"] = _parse_arch(out["net_arch"])
    return out


# ----------------------------------------------------------------- space files


def _distribution(name: str, entry: Mapping[str, Any]) -> BaseDistribution:
    """One searched entry of a space file as an Optuna distribution."""
    allowed = {"low", "high", "log", "step", "type", "choices"}
    extra = sorted(set(entry) - allowed)
    if extra:
        raise ValueError(
            f"Search space entry {name!r}: unknown key(s) {extra}; allowed: {sorted(allowed)}."
        )
    if "choices" in entry:
        choices = entry["choices"]
        if not isinstance(choices, list) or not choices:
            raise ValueError(f"Search space entry {name!r}: 'choices' must be a non-empty list.")
        if name == "net_arch":
            choices = [c if isinstance(c, str) else _arch_name(_parse_arch(c)) for c in choices]
            for choice in choices:
                _parse_arch(choice)
        return CategoricalDistribution(choices)
    if "low" not in entry or "high" not in entry:
        raise ValueError(f"Search space entry {name!r} needs 'low' and 'high', or 'choices'.")
    low, high = entry["low"], entry["high"]
    kind = entry.get("type")
    if kind is None:
        kind = (
            "int"
            if all(isinstance(v, int) and not isinstance(v, bool) for v in (low, high))
            else "float"
        )
    if kind not in ("int", "float"):
        raise ValueError(
            f"Search space entry {name!r}: type must be 'int' or 'float'; got {kind!r}."
        )
    try:
        if kind == "int":
            return IntDistribution(
                int(low),
                int(high),
                log=bool(entry.get("log", False)),
                step=int(entry.get("step", 1)),
            )
        return FloatDistribution(
            float(low), float(high), log=bool(entry.get("log", False)), step=entry.get("step")
        )
    except ValueError as error:  # Optuna's own check: low > high, log with low <= 0, ...
        raise ValueError(f"Search space entry {name!r}: {error}") from None


def parse_space(data: Mapping[str, Any]) -> tuple[dict[str, BaseDistribution], dict[str, Any]]:
    """A search space in its JSON form: ``{name: {"low", "high"[, "log", "step", "type"]}}``
    or ``{name: {"choices": [...]}}`` for a searched hyperparameter, ``{name: value}`` for a
    fixed one. Returns (distributions, fixed values).

    :raises ValueError: naming an unknown hyperparameter or a bad entry.
    """
    if not isinstance(data, Mapping):
        raise ValueError("A search space is a JSON object: {hyperparameter: range or value}.")
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"Unknown hyperparameter(s) {unknown}; allowed: {sorted(DEFAULTS)}.")
    space: dict[str, BaseDistribution] = {}
    fixed: dict[str, Any] = {}
    for name, entry in data.items():
        if isinstance(entry, Mapping):
            space[name] = _distribution(name, entry)
        else:
            fixed[name] = entry
    check_hyperparams(hyperparams_of(fixed))
    for name, dist in space.items():  # every value a range can give must be a valid one
        ends = (
            list(dist.choices)
            if isinstance(dist, CategoricalDistribution)
            else [dist.low, dist.high]  # type: ignore[attr-defined]
        )
        for value in ends:
            try:
                check_hyperparams(hyperparams_of({name: value}))
            except ValueError as error:
                raise ValueError(f"Search space entry {name!r}: {error}") from None
    if not space:
        raise ValueError("The search space searches nothing: give at least one range.")
    return space, fixed


def load_space(path: str | os.PathLike[str]) -> tuple[dict[str, BaseDistribution], dict[str, Any]]:
    """:func:`parse_space` of a JSON file.

    :raises ValueError: for a file that is not JSON or a bad space (naming the file).
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as error:
        raise ValueError(f"Cannot read the search space {str(path)!r}: {error.strerror}.") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"The search space {str(path)!r} is not JSON: {error}.") from None
    try:
        return parse_space(data)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def space_json(space: Mapping[str, BaseDistribution], fixed: Mapping[str, Any]) -> dict[str, Any]:
    """A space in the JSON form :func:`parse_space` reads (``tune --print-space``)."""
    out: dict[str, Any] = {}
    for name, dist in space.items():
        if isinstance(dist, CategoricalDistribution):
            out[name] = {"choices": list(dist.choices)}
        elif isinstance(dist, IntDistribution):
            out[name] = {"low": dist.low, "high": dist.high, "log": dist.log, "type": "int"}
            if dist.step != 1:
                out[name]["step"] = dist.step
        elif isinstance(dist, FloatDistribution):
            out[name] = {"low": dist.low, "high": dist.high, "log": dist.log, "type": "float"}
            if dist.step is not None:
                out[name]["step"] = dist.step
        else:  # pragma: no cover - parse_space makes only these
            raise TypeError(f"unsupported distribution {dist!r}")
    out.update({name: value for name, value in fixed.items()})
    return out


# ----------------------------------------------------------------- the score


def relative_cost(hyperparams: Mapping[str, Any]) -> float:
    """A learner step's arithmetic relative to the defaults': batch size times the network's
    multiply-adds (a fixed proxy, so that the score does not depend on the machine)."""

    def macs(arch: Sequence[int]) -> int:
        sizes = [OBSERVATION_SIZE, *arch, ACTIONS_BY_AGENT["av"]]
        return sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True))

    arch = _parse_arch(hyperparams.get("net_arch", NET_ARCH))
    batch = int(hyperparams.get("batch_size", DEFAULTS["batch_size"]))  # type: ignore[call-overload]
    default = int(DEFAULTS["batch_size"]) * macs(NET_ARCH)  # type: ignore[call-overload]
    return batch * macs(arch) / default


def score(
    results: Sequence[tuple[str, float, Mapping[str, Any]]], cost: float = 1.0
) -> dict[str, float]:
    """A trial's score from its runs' evaluations (smaller is better; see the module docstring).

    :param results: (setting, alpha_ped, ``EvaluationResult.to_dict()``) of each run.
    :param cost: the trial's :func:`relative_cost`.
    :returns: ``value`` (what the study minimises) and its parts, each averaged over the
        cells of their worst seed: ``failure`` and ``collision`` / ``timeout`` [% of
        episodes], ``time_to_goal`` [s]; and ``cost``.
    """
    if not results:
        raise ValueError("A trial's score needs at least one run.")
    cells: dict[tuple[str, float], list[Mapping[str, Any]]] = {}
    for setting, ped_noise, metrics in results:
        cells.setdefault((str(setting), float(ped_noise)), []).append(metrics)

    def worst(key: str) -> float:
        def value(metrics: Mapping[str, Any]) -> float:
            if key == "failure":
                return 100 * (float(metrics["collision_rate"]) + float(metrics["timeout_rate"]))
            if key == "time_to_goal":
                time = metrics.get("av_duration_mean")
                return NO_ARRIVAL_TIME if time is None or math.isnan(time) else float(time)
            return 100 * float(metrics[f"{key}_rate"])

        return sum(max(value(m) for m in runs) for runs in cells.values()) / len(cells)

    parts = {key: worst(key) for key in ("failure", "collision", "timeout", "time_to_goal")}
    value = parts["failure"] + TIME_WEIGHT * parts["time_to_goal"] + COST_WEIGHT * cost
    return {"value": value, **parts, "cost": float(cost)}


__all__ = [
    "COST_WEIGHT",
    "DEFAULT_SPACE",
    "TIME_WEIGHT",
    "hyperparams_of",
    "load_space",
    "parse_space",
    "relative_cost",
    "score",
    "space_json",
]
