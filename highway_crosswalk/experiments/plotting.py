"""The paper's figures from a sweep directory (its summary.csv and sweep.json).

Per setting: the collision rate against alpha_ped (median line, 10-90 % band) and the two
durations (AV and pedestrian, median and band); and the settings' collision rates side by
side (bars, the band as error bars). Each figure is written as PNG and SVG.
"""

from __future__ import annotations

import csv
import json
import os
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display needed, and no GUI backend in workers
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SETTING_COLOURS = {"1": "#1f77b4", "2": "#d62728", "X": "#2ca02c"}
SETTING_LABELS = {
    "1": "setting 1 (level-2 AV, rule pedestrian)",
    "2": "setting 2 (level-2 AV and pedestrian)",
    "X": "setting X (rule AV, rule pedestrian)",
}


#: Bar hatches of the train-option variants in the settings' bar chart (the defaults: none).
_HATCHES = ("", "//", "..", "xx", "\\\\", "++")


def _slug(text: str) -> str:
    """``text`` as a piece of a file name."""
    return "".join(c if c.isalnum() or c in ".-" else "-" for c in text).strip("-")


def read_summary(sweep_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """summary.csv as a list of rows with numbers parsed (empty cells become NaN)."""
    path = Path(sweep_dir) / "summary.csv"
    if not path.is_file():
        raise ValueError(
            f"{str(path)!r} not found: run `highway-crosswalk sweep ... --out {sweep_dir}` first."
        )
    rows = []
    with open(path, newline="", encoding="utf-8") as file:
        for row in csv.DictReader(file):
            # a summary from before the options column: the defaults
            parsed: dict[str, Any] = {
                "setting": row["setting"],
                "options": row.get("options") or "",
            }
            for key, value in row.items():
                if key not in ("setting", "options"):
                    parsed[key] = float(value) if value not in ("", None) else float("nan")
            rows.append(parsed)
    if not rows:
        raise ValueError(f"{str(path)!r} holds no finished run yet.")
    return rows


def caption(sweep_dir: str | os.PathLike[str]) -> str:
    """One line naming what the figures show: seeds, training and evaluation episodes."""
    path = Path(sweep_dir) / "sweep.json"
    runs = json.loads(path.read_text(encoding="utf-8"))["runs"] if path.is_file() else []
    if not runs:
        return ""
    seeds = sorted({r["seed"] for r in runs})
    trained = sorted({r["episodes"] for r in runs if r["setting"] != "X"})
    evals = sorted({r["eval_episodes"] for r in runs})
    av_noise = sorted({r["av_noise"] for r in runs})
    parts = [f"median and 10-90 % band over {len(seeds)} seed{'s' if len(seeds) != 1 else ''}"]
    if trained:
        parts.append(f"{'/'.join(f'{e:,}' for e in trained)} training episodes")
    parts.append(f"{'/'.join(f'{e:,}' for e in evals)} evaluation episodes per run")
    parts.append("alpha_AV = " + "/".join(str(a) for a in av_noise))
    return "; ".join(parts)


def _series(
    rows: Sequence[Mapping[str, Any]],
    setting: str,
    metric: str,
    scale: float = 1.0,
    options: str = "",
):
    chosen = sorted(
        (r for r in rows if r["setting"] == setting and r.get("options", "") == options),
        key=lambda r: r["ped_noise"],
    )
    x = np.array([r["ped_noise"] for r in chosen])
    get = lambda suffix: np.array([r[f"{metric}_{suffix}"] for r in chosen]) * scale  # noqa: E731
    return x, get("median"), get("q10"), get("q90")


def _save(fig: plt.Figure, out: Path, name: str, note: str) -> list[Path]:
    bottom = 0.0
    if note:
        # About 17 characters of 7-pt text per inch of figure width.
        lines = textwrap.wrap(note, width=int(fig.get_figwidth() * 17))
        fig.text(0.01, 0.01, "\n".join(lines), fontsize=7, color="#444444", ha="left", va="bottom")
        bottom = (0.14 * len(lines)) / fig.get_figheight()
    fig.tight_layout(rect=(0, bottom, 1, 1))
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    for path in paths:
        fig.savefig(path, dpi=150)
    plt.close(fig)
    return paths


def plot_sweep(
    sweep_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Write the sweep's figures (PNG and SVG) into ``out`` (default: the sweep directory)
    and return their paths."""
    return plot_summary(
        read_summary(sweep_dir),
        Path(out) if out is not None else Path(sweep_dir),
        caption(sweep_dir),
    )


def plot_summary(rows: Sequence[Mapping[str, Any]], out_dir: Path, note: str = "") -> list[Path]:
    """Write the figures of summary rows (as :func:`read_summary` gives them) into ``out_dir``,
    with ``note`` as the caption line; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    order = {"1": 0, "2": 1, "X": 2}
    # one series per setting and train options (the defaults' options are "")
    series = sorted(
        {(r["setting"], r.get("options", "")) for r in rows},
        key=lambda item: (order[item[0]], item[1]),
    )
    written: list[Path] = []
    for setting, options in series:
        colour = SETTING_COLOURS[setting]
        tag = f"setting-{setting}" + (f"_{_slug(options)}" if options else "")
        label = SETTING_LABELS[setting] + (f" [{options}]" if options else "")
        fig, ax = plt.subplots(figsize=(5, 3.4))
        x, median, low, high = _series(rows, setting, "collision_rate", 100.0, options)
        ax.fill_between(x, low, high, color=colour, alpha=0.25, label="10-90 % band")
        ax.plot(x, median, "o-", color=colour, label="median")
        ax.set(
            xlabel="pedestrian noise alpha_ped",
            ylabel="collision rate [%]",
            title=f"Collision rate, {label}",
        )
        ax.set_ylim(bottom=0)
        ax.title.set_fontsize(9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        written += _save(fig, out_dir, f"collision_rate_{tag}", note)

        fig, ax = plt.subplots(figsize=(5, 3.4))
        for metric, who, style in (
            ("av_duration_mean", "AV", "o-"),
            ("ped_duration_mean", "pedestrian", "s--"),
        ):
            x, median, low, high = _series(rows, setting, metric, 1.0, options)
            ax.fill_between(x, low, high, color=colour, alpha=0.15 if who == "AV" else 0.3)
            ax.plot(x, median, style, color=colour, label=f"{who} time to goal (median)")
        ax.set(
            xlabel="pedestrian noise alpha_ped",
            ylabel="time to goal [s]",
            title=f"Durations, {label}",
        )
        ax.title.set_fontsize(9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        written += _save(fig, out_dir, f"durations_{tag}", note)

    noises = sorted({r["ped_noise"] for r in rows})
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.8 / max(len(series), 1)
    variants = sorted({options for _, options in series})
    for i, (setting, options) in enumerate(series):
        by_noise = {
            r["ped_noise"]: r
            for r in rows
            if r["setting"] == setting and r.get("options", "") == options
        }

        def column(key: str, by_noise: dict = by_noise) -> np.ndarray:
            return np.array([by_noise[n][key] if n in by_noise else np.nan for n in noises]) * 100

        median = column("collision_rate_median")
        low, high = column("collision_rate_q10"), column("collision_rate_q90")
        positions = np.arange(len(noises)) + (i - (len(series) - 1) / 2) * width
        ax.bar(
            positions,
            median,
            width,
            color=SETTING_COLOURS[setting],
            hatch=_HATCHES[variants.index(options) % len(_HATCHES)],
            label=f"setting {setting}" + (f" [{options}]" if options else ""),
            yerr=np.vstack([median - low, high - median]),
            capsize=3,
            error_kw={"elinewidth": 1},
        )
    ax.set_xticks(np.arange(len(noises)), [f"{n:g}" for n in noises])
    ax.set(
        xlabel="pedestrian noise alpha_ped",
        ylabel="collision rate [%]",
        title="Collision rate by setting (median, 10-90 % band as error bars)",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    written += _save(fig, out_dir, "collision_rate_settings", note)
    return written
