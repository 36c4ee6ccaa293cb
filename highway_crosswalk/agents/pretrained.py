"""Pretrained agents shipped inside the package.

Each pretrained agent is a run directory made by the project's own ``highway-crosswalk train``
and copied, models and all, into ``highway_crosswalk/agents/pretrained_runs/<name>/`` by
``python tools/export_pretrained.py RUN NAME``: ``av.zip`` (and ``pedestrian.zip`` in setting 2),
the run's ``config.json`` (setting, noise levels, seed, episodes, hyperparameters, versions) and
its ``eval.json`` (the final evaluation, eta = 0.5 m). Names follow
``setting-<S>_ped-<alpha_ped>``, e.g. ``setting-2_ped-0.3``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: Where the pretrained run directories lie.
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained_runs"


def list_pretrained() -> list[str]:
    """Names of the shipped pretrained agents, sorted."""
    if not PRETRAINED_DIR.is_dir():
        return []
    return sorted(p.name for p in PRETRAINED_DIR.iterdir() if (p / "config.json").is_file())


def pretrained_path(name: str) -> Path:
    """The run directory of the pretrained agent ``name``; ``ValueError`` lists the names."""
    path = PRETRAINED_DIR / name
    if "/" in name or "\\" in name or not (path / "config.json").is_file():
        raise ValueError(f"Unknown pretrained agent {name!r}; available: {list_pretrained()}.")
    return path


def pretrained_info(name: str) -> dict[str, Any]:
    """The pretrained run's config.json and eval.json, as ``{"config": ..., "eval": ...}``."""
    path = pretrained_path(name)
    evaluation = path / "eval.json"
    return {
        "config": json.loads((path / "config.json").read_text(encoding="utf-8")),
        "eval": json.loads(evaluation.read_text(encoding="utf-8"))
        if evaluation.is_file()
        else None,
    }


def load_pretrained(name: str, agent: str = "av"):  # noqa: ANN201 - returns a CrosswalkDQN (torch imported lazily)
    """Load the ``agent`` ('av' or 'pedestrian') model of the pretrained run ``name``.

    :param name: one of :func:`list_pretrained`, e.g. ``"setting-1_ped-0.0"``.
    :param agent: which model: 'av' (every pretrained run) or 'pedestrian' (setting 2 only).
    :returns: a :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` with SB3's ``predict``.
    """
    from highway_crosswalk.agents import load_agent

    model = pretrained_path(name) / f"{agent}.zip"
    if not model.is_file():
        raise ValueError(
            f"The pretrained run {name!r} has no {agent} model (setting 1 trains the AV only)."
        )
    return load_agent(model, agent=agent)
