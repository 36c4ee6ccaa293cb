"""``make demo`` / ``highway-crosswalk demo``: pretrained agents against the rules, in two minutes.

Evaluates, at alpha_ped 0.0 and 0.3, the level-1 rules (setting X), the pretrained setting-1 AV
against the rule pedestrian and the pretrained setting-2 AV and pedestrian, prints a comparison
table, and writes into the output folder: ``comparison.json``, ``comparison.png`` (collision
and timeout rates with their 95 % Wilson intervals, and the times to goal) and ``episode.mp4``
(episodes of the setting-2 agents at alpha_ped 0.3, every step, with the heads-up display).
It then plays every shipped AV (the rules, the paper's pretrained AVs and the robust ones), each
at the alpha_ped it was trained at, against the cross-play population ``v1`` and writes the
matrix to ``crossplay/`` with one worst-case line per AV
(:mod:`~highway_crosswalk.evaluation.crossplay`; the committed scorecard under
``results/crossplay/`` has 10,000 episodes per cell).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from highway_crosswalk.agents.pretrained import list_pretrained, pretrained_path
from highway_crosswalk.envs.settings import PAPER_AV_NOISE
from highway_crosswalk.evaluation.evaluator import EvaluationResult, evaluate
from highway_crosswalk.experiments.plotting import (
    ALPHA_AV,
    ALPHA_PED,
    ETA,
    SETTING_COLOURS,
    label_zero_bars,
    layout,
    scale_note,
    set_rate_scale,
    wilson_interval,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The noise levels the demo compares.
DEMO_PED_NOISES = (0.0, 0.3)


@dataclass(frozen=True)
class DemoEntry:
    """One evaluated policy pair at one noise level."""

    label: str
    setting: str
    ped_noise: float
    pretrained: str | None
    result: EvaluationResult


def _pairs(ped_noise: float) -> list[tuple[str, str, str | None]]:
    """(label, setting, pretrained name) of the policy pairs compared at ``ped_noise``."""
    return [
        ("rules (setting X)", "X", None),
        ("pretrained AV vs rule pedestrian (setting 1)", "1", f"setting-1_ped-{ped_noise:.1f}"),
        (
            "pretrained AV vs pretrained pedestrian (setting 2)",
            "2",
            f"setting-2_ped-{ped_noise:.1f}",
        ),
    ]


def run_demo(
    out: str | os.PathLike[str] = "demo-output",
    episodes: int = 2000,
    seed: int = 0,
    video_episodes: int = 2,
    progress: bool = True,
    crossplay_episodes: int = 500,
) -> dict[str, Any]:
    """Run the demo (see the module docstring); returns what it wrote and measured.

    :param out: the output folder, created if needed (default ``demo-output``).
    :param episodes: evaluation episodes per policy pair and noise level (default 2,000).
    :param seed: seed of every evaluation and of the video.
    :param video_episodes: episodes in the video (default 2).
    :param progress: progress bars on stderr.
    :param crossplay_episodes: episodes per cell of the shipped AVs' cross-play (default 500;
        0 skips it).
    """
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    available = set(list_pretrained())
    entries: list[DemoEntry] = []
    skipped: list[str] = []
    for ped_noise in DEMO_PED_NOISES:
        for label, setting, name in _pairs(ped_noise):
            models: dict[str, Any] = {}
            if name is not None:
                if name not in available:
                    skipped.append(name)
                    continue
                run = pretrained_path(name)
                models["av_model"] = run / "av.zip"
                if setting == "2":
                    models["ped_model"] = run / "pedestrian.zip"
            result = evaluate(
                setting,
                ped_noise=ped_noise,
                av_noise=PAPER_AV_NOISE,
                episodes=episodes,
                seed=seed,
                progress=progress,
                **models,
            )
            entries.append(DemoEntry(label, setting, ped_noise, name, result))

    table = format_comparison(entries)
    (out_dir / "comparison.json").write_text(
        json.dumps(
            [{"label": e.label, "pretrained": e.pretrained, **e.result.to_dict()} for e in entries],
            indent=2,
            allow_nan=False,
        ),
        encoding="utf-8",
    )
    figure = plot_comparison(entries, out_dir / "comparison.png")

    video_name = "setting-2_ped-0.3"
    if video_name in available:
        from highway_crosswalk.evaluation.video import record_video

        run = pretrained_path(video_name)
        video = record_video(
            out_dir / "episode.mp4",
            setting="2",
            av_model=run / "av.zip",
            ped_model=run / "pedestrian.zip",
            ped_noise=0.3,
            episodes=video_episodes,
            seed=seed,
            progress=progress,
        )
        video_path: Path | None = video.path
    else:
        video_path = None
    worst: list[str] = []
    if crossplay_episodes:
        from highway_crosswalk.envs.settings import PAPER_PED_NOISES
        from highway_crosswalk.evaluation.crossplay import crossplay

        matrix = crossplay(
            ["shipped"],
            ped_noises=PAPER_PED_NOISES,
            episodes=crossplay_episodes,
            seed=seed,
            progress=progress,
            own_level=True,
        )
        matrix.save(out_dir / "crossplay")
        worst = matrix.worst_case_lines()
    return {
        "table": table,
        "crossplay": worst,
        "entries": entries,
        "figure": figure,
        "video": video_path,
        "json": out_dir / "comparison.json",
        "skipped": skipped,
    }


def format_comparison(entries: list[DemoEntry]) -> str:
    """The comparison as an aligned text table."""
    header = (
        "policies",
        "alpha_ped",
        "episodes",
        "collision rate",
        "timeout rate",
        "AV time [s]",
        "ped time [s]",
    )
    rows = [header]
    for e in entries:
        r = e.result
        rows.append(
            (
                e.label,
                f"{e.ped_noise:g}",
                str(r.episodes),
                f"{100 * r.collision_rate:.2f} %",
                f"{100 * r.timeout_rate:.2f} %",
                "n/a" if r.av_duration_mean is None else f"{r.av_duration_mean:.2f}",
                "n/a" if r.ped_duration_mean is None else f"{r.ped_duration_mean:.2f}",
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = [
        "  ".join(
            v.ljust(w) if i == 0 else v.rjust(w)
            for i, (v, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _mean_interval(durations: np.ndarray) -> tuple[float, float, float]:
    """Mean of the finite ``durations`` and its 95 % normal interval (NaN where undefined)."""
    arrived = durations[np.isfinite(durations)]
    if arrived.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(arrived.mean())
    if arrived.size < 2:
        return mean, math.nan, math.nan
    half = 1.96 * float(arrived.std(ddof=1)) / math.sqrt(arrived.size)
    return mean, mean - half, mean + half


def comparison_figure(entries: list[DemoEntry]) -> Figure:
    """The comparison as a figure: per policy pair and noise level, bars of the collision and
    timeout rates with their 95 % Wilson intervals, and of the AV's and pedestrian's mean times to
    goal with their 95 % intervals."""
    import matplotlib.pyplot as plt  # after plotting's import: the Agg backend

    labels = list(dict.fromkeys(e.label for e in entries))
    setting_of = {e.label: e.setting for e in entries}
    noises = list(dict.fromkeys(e.ped_noise for e in entries))

    def rate(count: str) -> Callable[[EvaluationResult], tuple[float, float, float]]:
        def get(r: EvaluationResult) -> tuple[float, float, float]:
            low, high = wilson_interval(getattr(r, count), r.episodes)
            return 100 * getattr(r, count) / r.episodes, 100 * low, 100 * high

        return get

    panels: tuple[tuple[str, Callable[[EvaluationResult], tuple[float, float, float]]], ...] = (
        ("collision rate [%]", rate("collisions")),
        ("timeout rate [%]", rate("timeouts")),
        ("AV time to goal [s]", lambda r: _mean_interval(r.av_durations)),
        ("pedestrian time to goal [s]", lambda r: _mean_interval(r.ped_durations)),
    )
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4), sharex=True)
    width = 0.8 / max(len(labels), 1)
    thresholds: dict[str, float | None] = {}
    for ax, (ylabel, get) in zip(axes.ravel(), panels, strict=True):
        drawn = []
        for i, label in enumerate(labels):
            by_noise = {e.ped_noise: e.result for e in entries if e.label == label}
            values = np.array(
                [get(by_noise[n]) if n in by_noise else (np.nan,) * 3 for n in noises], dtype=float
            ).reshape(len(noises), 3)
            value, low, high = values.T
            positions = np.arange(len(noises)) + (i - (len(labels) - 1) / 2) * width
            ax.bar(
                positions,
                value,
                width,
                label=label,
                color=SETTING_COLOURS.get(setting_of[label], "#7f7f7f"),
                yerr=np.vstack([value - low, high - value]),
                capsize=2.5,
                error_kw={"elinewidth": 0.9, "ecolor": "#222222"},
            )
            drawn.append((positions, value, low, high))
        if ylabel.endswith("[%]"):
            rates = np.concatenate([d[1] for d in drawn])
            uppers = np.concatenate([d[3] for d in drawn])
            thresholds[ylabel.split(" [")[0]] = set_rate_scale(ax, rates, extent=uppers)
            for positions, value, _low, high in drawn:
                label_zero_bars(ax, positions, value, high)
        else:
            for positions, value, _low, _high in drawn:
                for x in positions[~np.isfinite(value)]:  # the agent never arrived
                    ax.annotate(
                        "n/a",
                        (x, 0),
                        xytext=(0, 1.5),
                        textcoords="offset points",
                        ha="center",
                        va="bottom",
                        fontsize=7,
                    )
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[-1]:
        ax.set_xticks(np.arange(len(noises)), [f"{ALPHA_PED} = {n:g}" for n in noises])
    episodes = sorted({e.result.episodes for e in entries})
    margins = sorted({e.result.collision_margin for e in entries})
    handles, names = axes[0, 0].get_legend_handles_labels()
    legend = fig.legend(handles, names, ncol=len(labels), fontsize=8, frameon=False)
    scales = scale_note(thresholds)
    layout(
        fig,
        f"Each bar: one evaluation of {'/'.join(f'{n:,}' for n in episodes)} episodes, "
        f"{ALPHA_AV}\u00a0=\u00a0{PAPER_AV_NOISE:g}, "
        f"{ETA}\u00a0=\u00a0{'/'.join(f'{m:g}' for m in margins)}\u00a0m. Rates: share of "
        'the episodes, error bars 95 % Wilson intervals; "0": none in any episode. Times to '
        "goal: mean over the episodes in which that agent arrived, error bars its 95 % interval "
        "(1.96 standard errors)." + (f" {scales}." if scales else ""),
        legend,
        "Pretrained agents against the rules",
    )
    return fig


def plot_comparison(entries: list[DemoEntry], path: Path) -> Path:
    """Write :func:`comparison_figure` of ``entries`` to ``path`` (PNG); returns ``path``."""
    import matplotlib.pyplot as plt

    fig = comparison_figure(entries)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
