"""The cross-play scorecard: every AV of a set against every pedestrian of a population.

Each cell is one :func:`~highway_crosswalk.evaluation.evaluator.evaluate` run of setting 2's
two-policy episode (the AV's model or rule, the pedestrian's), at one alpha_ped, with eta =
0.5 m, from the same episode seeds in every cell (common random numbers: the cells of a column
start from the same situations). A cell reports collisions split by the avoidability test
(:mod:`~highway_crosswalk.evaluation.avoidability`), the AV's own timeouts (it neither
collided nor arrived) apart from the pedestrian's, and the mean times to goal.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from highway_crosswalk.common.checks import check_positive_int
from highway_crosswalk.envs.config import default_config
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, get_setting
from highway_crosswalk.evaluation.evaluator import evaluate, evaluation_config
from highway_crosswalk.evaluation.population import (
    DEFAULT_POPULATION,
    POPULATIONS,
    resolve_avs,
    resolve_pedestrians,
)

#: The engine a cross-play runs on by default: the vector env (10,000 episodes in seconds).
CROSSPLAY_ENGINE = "vector"
#: Episodes per cell by default (the issue's 10,000).
CROSSPLAY_EPISODES = 10_000


@dataclass(frozen=True)
class Cell:
    """One AV against one pedestrian at one alpha_ped."""

    av: str
    pedestrian: str
    ped_noise: float
    episodes: int
    collisions: int
    avoidable_collisions: int
    unavoidable_collisions: int
    av_timeouts: int
    """Episodes in which the AV neither collided nor reached its goal."""
    timeouts: int
    """Episodes truncated before both agents arrived (the pedestrian's delays included)."""
    av_time_mean: float | None
    """Mean AV time to goal over the episodes it arrived [s]."""
    ped_time_mean: float | None

    @property
    def collision_rate(self) -> float:
        return self.collisions / self.episodes

    @property
    def avoidable_rate(self) -> float:
        return self.avoidable_collisions / self.episodes

    @property
    def unavoidable_rate(self) -> float:
        return self.unavoidable_collisions / self.episodes

    @property
    def av_timeout_rate(self) -> float:
        return self.av_timeouts / self.episodes

    def to_dict(self) -> dict[str, Any]:
        row = asdict(self)
        for rate in ("collision_rate", "avoidable_rate", "unavoidable_rate", "av_timeout_rate"):
            row[rate] = getattr(self, rate)
        return row


@dataclass
class CrossplayResult:
    """The matrix of a cross-play, with what it was run with."""

    cells: list[Cell]
    population: str
    """The population's version (or 'custom' when pedestrians were given otherwise)."""
    av_noise: float
    seed: int
    engine: str
    collision_margin: float = 0.5
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def avs(self) -> list[str]:
        return list(dict.fromkeys(c.av for c in self.cells))

    @property
    def pedestrians(self) -> list[str]:
        return list(dict.fromkeys(c.pedestrian for c in self.cells))

    @property
    def ped_noises(self) -> list[float]:
        return list(dict.fromkeys(c.ped_noise for c in self.cells))

    def cell(self, av: str, pedestrian: str, ped_noise: float) -> Cell:
        for c in self.cells:
            if (c.av, c.pedestrian, c.ped_noise) == (av, pedestrian, ped_noise):
                return c
        raise KeyError((av, pedestrian, ped_noise))

    def worst_cases(self) -> list[dict[str, Any]]:
        """Per AV and alpha_ped: its worst cell by avoidable collisions and by AV timeouts."""
        rows = []
        for av in self.avs:
            for noise in self.ped_noises:
                cells = [c for c in self.cells if c.av == av and c.ped_noise == noise]
                if not cells:
                    continue
                collide = max(cells, key=lambda c: c.avoidable_rate)
                stall = max(cells, key=lambda c: c.av_timeout_rate)
                rows.append(
                    {
                        "av": av,
                        "ped_noise": noise,
                        "worst_avoidable_rate": collide.avoidable_rate,
                        "worst_avoidable_against": collide.pedestrian,
                        "worst_av_timeout_rate": stall.av_timeout_rate,
                        "worst_av_timeout_against": stall.pedestrian,
                    }
                )
        return rows

    def worst_case_lines(self) -> list[str]:
        """One line per AV and alpha_ped: its worst case."""
        return [
            f"{w['av']} at alpha_ped {w['ped_noise']:g}: avoidable collisions at most "
            f"{100 * w['worst_avoidable_rate']:.2f} % (vs {w['worst_avoidable_against']}), "
            f"AV timeouts at most {100 * w['worst_av_timeout_rate']:.2f} % "
            f"(vs {w['worst_av_timeout_against']})"
            for w in self.worst_cases()
        ]

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "population": self.population,
            "av_noise": self.av_noise,
            "seed": self.seed,
            "engine": self.engine,
            "collision_margin": self.collision_margin,
            **self.meta,
            "cells": [c.to_dict() for c in self.cells],
            "worst_cases": self.worst_cases(),
        }

    def markdown(self) -> str:
        """The scorecard as Markdown: one table per alpha_ped (:func:`markdown_table`), then
        the worst cases."""
        parts = [
            f"Population {self.population}, {self.cells[0].episodes:,} episodes per cell, "
            f"alpha_AV {self.av_noise:g}, eta {self.collision_margin:g} m, seed {self.seed}, "
            f"{self.engine} engine. Each cell: avoidable collisions % / the AV's own timeouts % "
            "(unavoidable collisions % in brackets)."
        ]
        for noise in self.ped_noises:
            parts.append(f"**alpha_ped = {noise:g}**\n\n{markdown_table(self, noise)}")
        parts.append("Worst cases:\n\n" + "\n".join(f"- {w}" for w in self.worst_case_lines()))
        return "\n\n".join(parts) + "\n"

    def save(self, out: str | Path) -> dict[str, Path]:
        """Write ``crossplay.csv``, ``crossplay.json``, ``worst_cases.txt`` and the Markdown
        ``scorecard.md`` into ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "csv": out / "crossplay.csv",
            "json": out / "crossplay.json",
            "worst": out / "worst_cases.txt",
            "markdown": out / "scorecard.md",
        }
        rows = [c.to_dict() for c in self.cells]
        with paths["csv"].open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        paths["json"].write_text(json.dumps(self.to_json_dict(), indent=2) + "\n", "utf-8")
        paths["worst"].write_text("\n".join(self.worst_case_lines()) + "\n", "utf-8")
        paths["markdown"].write_text(self.markdown(), "utf-8")
        return paths

    @classmethod
    def load(cls, path: str | Path) -> CrossplayResult:
        """Read a ``crossplay.json`` (or the directory that holds one)."""
        path = Path(path)
        if path.is_dir():
            path = path / "crossplay.json"
        data = json.loads(path.read_text(encoding="utf-8"))
        fields = Cell.__dataclass_fields__
        cells = [Cell(**{k: v for k, v in row.items() if k in fields}) for row in data["cells"]]
        known = ("population", "av_noise", "seed", "engine", "collision_margin", "cells")
        meta = {k: v for k, v in data.items() if k not in known and k != "worst_cases"}
        return cls(
            cells,
            data["population"],
            data["av_noise"],
            data["seed"],
            data["engine"],
            data.get("collision_margin", 0.5),
            meta,
        )


def _population_label(pedestrians: Sequence[Any]) -> str:
    """The population's name when ``pedestrians`` is one population, else 'custom'."""
    names = [p for p in pedestrians if isinstance(p, str)]
    return names[0] if len(names) == len(pedestrians) == 1 and names[0] in POPULATIONS else "custom"


def crossplay(
    avs: Iterable[Any],
    pedestrians: Sequence[Any] = (DEFAULT_POPULATION,),
    ped_noises: Sequence[float] = (0.1,),
    episodes: int = CROSSPLAY_EPISODES,
    seed: int = 0,
    av_noise: float = PAPER_AV_NOISE,
    engine: str = CROSSPLAY_ENGINE,
    progress: bool = True,
    env_config: Mapping[str, Any] | None = None,
    own_level: bool = False,
    workers: int = 1,
) -> CrossplayResult:
    """Evaluate every AV of ``avs`` against every pedestrian of ``pedestrians`` at each
    alpha_ped of ``ped_noises``.

    :param avs: AVs as :func:`~highway_crosswalk.evaluation.population.resolve_avs` takes
        them: ``"rules"``, pretrained run names, model files, run or sweep directories,
        objects with ``predict``.
    :param pedestrians: population names (default ``v1``), member names, pretrained run
        names, model files, run or sweep directories, objects with ``predict``.
    :param ped_noises: the alpha_ped levels (default 0.1).
    :param episodes: episodes per cell (default 10,000).
    :param seed: the cells' run seed (every cell starts from the same episode seeds; the
        stochastic pedestrians are reseeded with it in every cell).
    :param av_noise: alpha_AV (default the paper's 0.05).
    :param engine: 'vector' (default) or 'reference' (:func:`evaluate`'s ``engine``).
    :param progress: a progress bar over the cells on stderr (default True).
    :param env_config: further environment configuration, as :func:`evaluate` takes it.
    :param own_level: evaluate an AV whose name carries its training level
        (``setting-1_ped-0.3``, ``..._ped-0.30_...``: :func:`trained_level`) at that level only,
        where it is one of ``ped_noises`` (default False: every AV at every level).
    :param workers: processes that play the cells side by side (default 1; the policies are
        sent to them pickled, so they must pickle). The cells do not depend on it.
    """
    workers = check_positive_int("workers", workers)
    config = {**default_config(), **(env_config or {})}  # what the rules are built for
    av_list = resolve_avs(avs, config)
    ped_list = resolve_pedestrians(pedestrians, config)
    noises = [float(n) for n in ped_noises]

    def levels(av_name: str) -> list[float]:
        level = trained_level(av_name) if own_level else None
        return [level] if level is not None and level in noises else noises

    jobs = [
        (av_name, av, ped_name, ped, noise)
        for noise in noises
        for av_name, av in av_list
        if noise in levels(av_name)
        for ped_name, ped in ped_list
    ]
    settings = {"episodes": episodes, "seed": seed, "av_noise": av_noise, "engine": engine,
                "env_config": env_config}  # fmt: skip
    bar = tqdm(total=len(jobs), disable=not progress, file=sys.stderr, desc="cross-play",
               unit="cell")  # fmt: skip
    with bar:
        if workers == 1:
            cells = []
            for job in jobs:
                cells.append(_play_cell(*job, **settings))
                bar.update()
        else:
            cells = _play_in_pool(jobs, settings, workers, bar)
    margin = float(evaluation_config(get_setting("2"), 0.0, av_noise, env_config, "crossplay()")
                   ["collision_margin"])  # fmt: skip
    return CrossplayResult(
        cells, _population_label(pedestrians), float(av_noise), seed, engine, margin
    )


def _play_cell(
    av_name: str,
    av: Any,
    ped_name: str,
    ped: Any,
    noise: float,
    *,
    episodes: int,
    seed: int,
    av_noise: float,
    engine: str,
    env_config: Mapping[str, Any] | None,
) -> Cell:
    """One cell: :func:`evaluate` of setting 2's two policies (a stochastic pedestrian
    reseeded with ``seed`` first, so that a cell does not depend on the ones before it)."""
    if hasattr(ped, "reseed"):
        ped.reseed(seed)
    result = evaluate(
        "2",
        noise,
        av_noise=av_noise,
        episodes=episodes,
        seed=seed,
        av_model=av,
        ped_model=ped,
        progress=False,
        env_config=env_config,
        engine=engine,
    )
    return Cell(
        av=av_name,
        pedestrian=ped_name,
        ped_noise=noise,
        episodes=result.episodes,
        collisions=result.collisions,
        avoidable_collisions=result.avoidable_collisions,
        unavoidable_collisions=result.unavoidable_collisions,
        av_timeouts=result.av_timeouts,
        timeouts=result.timeouts,
        av_time_mean=result.av_duration_mean,
        ped_time_mean=result.ped_duration_mean,
    )


def _play_cells(jobs: list[tuple[Any, ...]], settings: dict[str, Any]) -> list[Cell]:
    """A worker's share: its cells in order."""
    return [_play_cell(*job, **settings) for job in jobs]


def _play_in_pool(
    jobs: list[tuple[Any, ...]], settings: dict[str, Any], workers: int, bar: Any
) -> list[Cell]:
    """The cells of ``jobs`` played by ``workers`` processes, one AV's cells per task (its
    policies pickled once), returned in the order of ``jobs``."""
    groups: dict[str, list[int]] = {}
    for index, job in enumerate(jobs):
        groups.setdefault(job[0], []).append(index)
    cells: list[Cell | None] = [None] * len(jobs)
    context = multiprocessing.get_context("spawn")  # (no fork of a process holding torch)
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {
            pool.submit(_play_cells, [jobs[i] for i in indices], settings): indices
            for indices in groups.values()
        }
        for future in as_completed(futures):
            for index, cell in zip(futures[future], future.result(), strict=True):
                cells[index] = cell
            bar.update(len(futures[future]))
    return [cell for cell in cells if cell is not None]


def trained_level(name: str) -> float | None:
    """The alpha_ped an AV's name says it was trained at (``setting-1_ped-0.3`` or a sweep's
    ``setting-1_ped-0.30_av-0.05_seed-0``: 0.3), or None."""
    match = re.search(r"_ped-([0-9]+(?:\.[0-9]+)?)", name)
    return float(match.group(1)) if match else None


def percent(rate: float) -> str:
    """A rate as the scorecard prints it: two decimals of a percent, '0' for none."""
    return "0" if rate == 0 else f"{100 * rate:.2f}"


def markdown_table(result: CrossplayResult, ped_noise: float) -> str:
    """The matrix at ``ped_noise`` as a Markdown table: avoidable collisions % / AV timeouts %
    (unavoidable collisions % in brackets where there are any)."""
    peds = result.pedestrians
    lines = [
        "| AV \\ pedestrian | " + " | ".join(peds) + " |",
        "| --- |" + " --- |" * len(peds),
    ]
    for av in result.avs:
        entries = []
        for ped in peds:
            try:
                c = result.cell(av, ped, ped_noise)
            except KeyError:
                entries.append("")
                continue
            text = f"{percent(c.avoidable_rate)} / {percent(c.av_timeout_rate)}"
            if c.unavoidable_collisions:
                text += f" ({percent(c.unavoidable_rate)})"
            entries.append(text)
        if any(entries):
            lines.append(f"| {av} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def plot_heatmap(result: CrossplayResult, path: str | Path, metric: str = "avoidable_rate") -> Path:
    """The matrix as a heatmap: one row per AV and alpha_ped it was played at (labelled
    ``AV, α_ped = A``), one column per pedestrian, ``metric`` in percent; each cell annotated
    with two decimals (readable below 1 %), colours on a symlog scale so that 0.05 % and 20 %
    both show. Written as PNG (and SVG beside it)."""
    from highway_crosswalk.common.extras import missing

    try:
        import matplotlib
    except ModuleNotFoundError as error:
        raise missing("plots", "figures") from error
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import SymLogNorm

    peds = result.pedestrians
    rows = list(dict.fromkeys((c.ped_noise, c.av) for c in result.cells))
    rows.sort(key=lambda row: row[0])  # by level, each level's AVs in their given order
    values = np.full((len(rows), len(peds)), np.nan)
    for cell in result.cells:
        values[rows.index((cell.ped_noise, cell.av)), peds.index(cell.pedestrian)] = 100 * getattr(
            cell, metric
        )
    fig, ax = plt.subplots(
        figsize=(3.0 + 0.85 * len(peds), 1.4 + 0.3 * len(rows)), constrained_layout=True
    )
    norm = SymLogNorm(linthresh=0.05, vmin=0.0, vmax=30.0, base=10)
    image = ax.imshow(values, cmap="Reds", norm=norm, aspect="auto")
    for (i, j), v in np.ndenumerate(values):
        if not math.isnan(v):
            ax.text(j, i, "0" if v == 0 else f"{v:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if v > 5 else "black")  # fmt: skip
    for i in range(1, len(rows)):  # a rule between the levels
        if rows[i][0] != rows[i - 1][0]:
            ax.axhline(i - 0.5, color="black", linewidth=0.8)
    ax.set_xticks(range(len(peds)), peds, rotation=35, ha="right", fontsize=8)
    ax.set_yticks(
        range(len(rows)), [f"{av}, $\\alpha_\\mathrm{{ped}}$ = {n:g}" for n, av in rows], fontsize=8
    )
    label = {
        "avoidable_rate": "avoidable collisions [%]",
        "av_timeout_rate": "AV timeouts [%]",
        "collision_rate": "collisions [%]",
    }.get(metric, metric)
    fig.colorbar(image, ax=ax, label=label, shrink=0.8)
    ax.set_title(
        f"Cross-play ({result.population}, {result.cells[0].episodes:,} episodes per cell, "
        f"$\\alpha_\\mathrm{{AV}}$ = {result.av_noise:g}, $\\eta$ = {result.collision_margin:g} m)",
        fontsize=9,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)
    return path


__all__ = [
    "CROSSPLAY_ENGINE",
    "CROSSPLAY_EPISODES",
    "Cell",
    "CrossplayResult",
    "crossplay",
    "markdown_table",
    "percent",
    "plot_heatmap",
    "trained_level",
]
