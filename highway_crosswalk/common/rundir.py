"""Run directories: what a training run (or a sweep's run) says about itself.

A training run (``highway-crosswalk train --out RUN``, or a pretrained agent) holds
``config.json`` with its setting, noise levels and seed, and the models ``av.zip`` /
``pedestrian.zip`` of its learners; a setting-X run of a sweep holds ``result.json`` instead.
Evaluation, videos and the analysis read runs through :func:`read_run`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from highway_crosswalk.envs.settings import Setting, get_setting


@dataclass(frozen=True)
class RunInfo:
    """A run's setting, noise levels, seed and model files."""

    path: Path
    setting: Setting
    ped_noise: float
    av_noise: float
    seed: int
    av_model: Path | None
    """RUN/av.zip when the AV learns in the run's setting, else None (it follows its rule)."""
    ped_model: Path | None
    """RUN/pedestrian.zip in setting 2, else None."""


def read_run(run_dir: str | os.PathLike[str]) -> RunInfo:
    """Read ``run_dir``: a training run (config.json) or a sweep run (result.json).

    :raises ValueError: naming the directory and what is missing (the directory, its
        config.json / result.json, a key, or the model of a learner: a model is written when
        the training finishes).
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ValueError(f"Run directory {str(path)!r} does not exist.")
    source = path / "config.json"
    if not source.is_file():
        source = path / "result.json"
    if not source.is_file():
        raise ValueError(f"{str(path)!r} is not a run directory: it has no config.json or result.json.")
    data = json.loads(source.read_text(encoding="utf-8"))
    try:
        setting = get_setting(data["setting"])
        ped_noise, av_noise, seed = float(data["ped_noise"]), float(data["av_noise"]), int(data["seed"])
    except KeyError as error:
        raise ValueError(f"{str(source)!r} lacks the key {error.args[0]!r}.") from None
    models: dict[str, Path | None] = {"av": None, "pedestrian": None}
    for agent in setting.learners:
        model = path / f"{agent}.zip"
        if not model.is_file():
            raise ValueError(
                f"{str(path)!r} is a setting-{setting.name} run without {model.name} "
                "(a model is written when the training finishes)."
            )
        models[agent] = model
    return RunInfo(path, setting, ped_noise, av_noise, seed, models["av"], models["pedestrian"])
