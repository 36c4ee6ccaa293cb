"""``make demo`` / ``highway-crosswalk demo``: pretrained agents against the rules, in two minutes.

Evaluates, at alpha_ped 0.0 and 0.3, the level-1 rules (setting X), the pretrained setting-1 AV
against the rule pedestrian and the pretrained setting-2 AV and pedestrian, prints a comparison
table, and writes into the output folder: ``comparison.json``, ``comparison.png`` (collision
rate and times to goal side by side) and ``episode.mp4`` (episodes of the setting-2 agents at
alpha_ped 0.3, every step, with the heads-up display).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from highway_crosswalk.agents.pretrained import list_pretrained, pretrained_path
from highway_crosswalk.envs.settings import PAPER_AV_NOISE
from highway_crosswalk.evaluation.evaluator import EvaluationResult, evaluate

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
) -> dict[str, Any]:
    """Run the demo (see the module docstring); returns what it wrote and measured.

    :param out: the output folder, created if needed (default ``demo-output``).
    :param episodes: evaluation episodes per policy pair and noise level (default 2,000).
    :param seed: seed of every evaluation and of the video.
    :param video_episodes: episodes in the video (default 2).
    :param progress: progress bars on stderr.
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
    return {
        "table": table,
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


def plot_comparison(entries: list[DemoEntry], path: Path) -> Path:
    """Bars of collision rate, AV and pedestrian time to goal per policy pair and noise level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = list(dict.fromkeys(e.label for e in entries))
    noises = list(dict.fromkeys(e.ped_noise for e in entries))
    panels = (
        ("collision rate [%]", lambda r: 100 * r.collision_rate),
        ("AV time to goal [s]", lambda r: r.av_duration_mean),
        ("pedestrian time to goal [s]", lambda r: r.ped_duration_mean),
    )
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    width = 0.8 / max(len(labels), 1)
    colours = ("#2ca02c", "#1f77b4", "#d62728")
    for ax, (ylabel, get) in zip(axes, panels, strict=True):
        for i, label in enumerate(labels):
            by_noise = {e.ped_noise: e.result for e in entries if e.label == label}
            values = [
                get(by_noise[n]) if n in by_noise and get(by_noise[n]) is not None else np.nan
                for n in noises
            ]
            ax.bar(
                np.arange(len(noises)) + (i - (len(labels) - 1) / 2) * width,
                values,
                width,
                label=label,
                color=colours[i % len(colours)],
            )
        ax.set_xticks(np.arange(len(noises)), [f"alpha_ped = {n:g}" for n in noises])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, axis="y")
    episodes = entries[0].result.episodes if entries else 0
    fig.suptitle(
        f"Pretrained agents against the rules ({episodes:,} evaluation episodes each, eta = 0.5 m)",
        fontsize=10,
    )
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=len(labels), fontsize=8)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
