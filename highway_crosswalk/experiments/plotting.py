"""The paper's figures from a sweep directory (its summary.csv and sweep.json).

Per setting: the collision and timeout rates against α_ped (two panels; median over seeds as a
line, the 10-90 % band over seeds shaded) and the AV's and pedestrian's times to goal (one colour
per agent); and the settings' collision and timeout rates side by side (bars, the band as error
bars). Rates that span decades are drawn on a symlog axis, linear near 0 so that exact zeros
still show; a zero bar is labelled "0". Each figure carries its own caption and is written as
PNG and SVG. :func:`wilson_interval`, :func:`set_rate_scale` and :func:`label_zero_bars` also
serve the demo's figure.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from highway_crosswalk.common.colours import OKABE_ITO
from highway_crosswalk.common.extras import missing

try:
    import matplotlib
except ModuleNotFoundError as error:
    raise missing("plots", "figures") from error

matplotlib.use("Agg")  # files only: no display needed, and no GUI backend in workers
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.legend import Legend  # noqa: E402
from matplotlib.text import Annotation  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter, SymmetricalLogLocator  # noqa: E402

from highway_crosswalk.envs.settings import EVAL_COLLISION_MARGIN  # noqa: E402
from highway_crosswalk.experiments.option_words import (  # noqa: E402
    SELECTION_WORDS,  # noqa: F401  (re-exported: the figures' words were defined here first)
    options_words,
    split_options,  # noqa: F401  (re-exported)
)

#: One colour per setting (Okabe-Ito: blue, orange, bluish green; told apart with every
#: common colour-vision deficiency, unlike red and green).
SETTING_COLOURS = {
    "1": OKABE_ITO["blue"],
    "2": OKABE_ITO["orange"],
    "X": OKABE_ITO["bluish green"],
}
SETTING_LABELS = {
    "1": "setting 1 (level-2 AV, rule pedestrian)",
    "2": "setting 2 (level-2 AV and pedestrian)",
    "X": "setting X (rule AV, rule pedestrian)",
}
#: One colour per agent in the duration figures (Okabe-Ito blue and orange).
AGENT_COLOURS = {"AV": OKABE_ITO["blue"], "pedestrian": OKABE_ITO["orange"]}

#: The paper's symbols in matplotlib mathtext.
ALPHA_PED = r"$\alpha_\mathrm{ped}$"
ALPHA_AV = r"$\alpha_\mathrm{AV}$"
ETA = r"$\eta$"

#: What the across-seed figures show, for their captions.
BAND = "Line: median over seeds; shaded band: 10 % to 90 % quantiles over seeds (the paper's band)"

#: Bar hatches of the train-option variants in the settings' bar chart (the defaults: none).
_HATCHES = ("", "//", "..", "xx", "\\\\", "++")
_ORDER = {"1": 0, "2": 1, "X": 2}


def _slug(text: str) -> str:
    """``text`` as a piece of a file name."""
    return "".join(c if c.isalnum() or c in ".-" else "-" for c in text).strip("-")


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a rate: ``successes`` of ``trials`` (e.g. collisions of
    evaluation episodes) at ``confidence``; a pair of fractions in [0, 1], as
    ``scipy.stats.binomtest(successes, trials).proportion_ci(method="wilson")`` gives it.

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or ``trials``
    successes: 0 of 2,000 gives (0, 0.0019); its ends there are exactly 0 and 1.

    :raises ValueError: for ``trials`` < 1, ``successes`` outside [0, ``trials``], or a
        ``confidence`` outside [0, 1].
    """
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}.")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must lie in [0, {trials}], got {successes}.")
    from scipy.stats import binomtest  # here: importing scipy.stats takes a while

    interval = binomtest(int(successes), int(trials)).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    return float(interval.low), float(interval.high)


def set_rate_scale(
    ax: Axes, values: Any, pad_below: bool = False, extent: Any = None
) -> float | None:
    """Scale the y axis of ``ax`` for rates in percent.

    Where the positive ``values`` span a decade or more, a symlog axis: linear from 0 to the
    decade below the smallest positive value, logarithmic above, so that exact zeros still show;
    otherwise a linear axis from 0.

    :param values: the rates the axis shows (and across-seed band limits, rates of runs too);
        they choose the scale. NaN is ignored.
    :param pad_below: leave a little room under 0 (for markers on a line at 0).
    :param extent: further values the axis has to reach without choosing its scale (e.g. the
        upper ends of confidence intervals).
    :returns: the symlog's linear threshold in percent, or None for a linear axis.
    """
    finite = np.asarray(values, dtype=float).ravel()
    positive = finite[np.isfinite(finite) & (finite > 0)]
    reach = np.concatenate([positive, np.asarray([] if extent is None else extent, float).ravel()])
    reach = reach[np.isfinite(reach) & (reach > 0)]
    top = float(reach.max()) if reach.size else 1.0
    linthresh = None
    if positive.size and float(positive.max()) / float(positive.min()) >= 10:
        linthresh = 10.0 ** math.floor(math.log10(float(positive.min())))
        ax.set_yscale("symlog", linthresh=linthresh, linscale=0.5)
        upper = min(top * 2, max(top * 1.1, 100.0))
        decades = range(round(math.log10(linthresh)), math.ceil(math.log10(upper)) + 1)
        ax.yaxis.set_major_locator(FixedLocator([0.0, *(10.0**k for k in decades)]))
        ax.yaxis.set_minor_locator(
            SymmetricalLogLocator(
                linthresh=linthresh, base=10, subs=[float(k) for k in range(2, 10)]
            )
        )
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        lower = -0.3 * linthresh if pad_below else 0.0
    else:
        upper = top * 1.15
        lower = -0.04 * upper if pad_below else 0.0
    ax.set_ylim(lower, upper)
    return linthresh


def label_zero_bars(
    ax: Axes, positions: Any, values: Any, whiskers: Any = None, fontsize: float = 7
) -> list[Annotation]:
    """Write "0" at the foot of each bar of ``values`` that is exactly zero (a zero bar has no
    height to see); returns the labels.

    :param positions: the bars' x positions.
    :param whiskers: the bars' error-bar tops, if any: a zero bar with a whisker above it gets its
        label beside the whisker rather than on it.
    """
    tops = np.zeros(len(values)) if whiskers is None else np.asarray(whiskers, dtype=float)
    labels = []
    for x, value, top in zip(positions, values, tops, strict=True):
        if value == 0:
            beside = bool(np.isfinite(top) and top > 0)
            labels.append(
                ax.annotate(
                    "0",
                    (x, 0),
                    xytext=(2.5 if beside else 0, 1.5),
                    textcoords="offset points",
                    ha="left" if beside else "center",
                    va="bottom",
                    fontsize=fontsize,
                    color="#333333",
                )
            )
    return labels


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


def caption(sweep_dir: str | os.PathLike[str], for_figure: bool = False) -> str:
    """One line naming what the figures show: seeds, training and evaluation episodes.

    :param for_figure: the line as a figure's caption gives it: the band left to the figure's own
        caption, the symbols in mathtext and the evaluation margin η added.
    """
    path = Path(sweep_dir) / "sweep.json"
    runs = json.loads(path.read_text(encoding="utf-8"))["runs"] if path.is_file() else []
    if not runs:
        return ""
    seeds = sorted({r["seed"] for r in runs})
    trained = sorted({r["episodes"] for r in runs if r["setting"] != "X"})
    evals = sorted({r["eval_episodes"] for r in runs})
    av_noise = sorted({r["av_noise"] for r in runs})
    plural = "s" if len(seeds) != 1 else ""
    if for_figure:
        parts = [f"{len(seeds)} seed{plural}"]
    else:
        parts = [f"median and 10-90 % band over {len(seeds)} seed{plural}"]
    if trained:
        parts.append(f"{'/'.join(f'{e:,}' for e in trained)} training episodes")
    parts.append(f"{'/'.join(f'{e:,}' for e in evals)} evaluation episodes per run")
    alpha_av = "/".join(str(a) for a in av_noise)
    if for_figure:
        # no-break spaces: a symbol stays on the line of its value
        parts.append(
            f"{ALPHA_AV}\u00a0=\u00a0{alpha_av}, {ETA}\u00a0=\u00a0{EVAL_COLLISION_MARGIN:g}\u00a0m"
        )
    else:
        parts.append(f"alpha_AV = {alpha_av}")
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
    nan = float("nan")
    get = lambda suffix: np.array([r.get(f"{metric}_{suffix}", nan) for r in chosen]) * scale  # noqa: E731
    return x, get("median"), get("q10"), get("q90")


def _sentences(*parts: str) -> str:
    """``parts`` (empty ones left out) as sentences of one caption."""
    return " ".join(p[0].upper() + p[1:].rstrip(".") + "." for p in parts if p)


def scale_note(thresholds: Mapping[str, float | None]) -> str:
    """The caption's sentence on the symlog axes: ``thresholds`` (as :func:`set_rate_scale`
    returns them) by panel name; "" where every axis is linear."""
    used = {name: t for name, t in thresholds.items() if t}
    if not used:
        return ""
    if len(set(used.values())) == 1:
        where = "" if len(used) == len(thresholds) else f" ({' and '.join(used)})"
        return f"Symlog axis{where}: linear below {next(iter(used.values())):g} %, so that 0 shows"
    below = " and ".join(f"{t:g} % ({name})" for name, t in used.items())
    return f"Symlog axes: linear below {below}, so that 0 shows"


def _wrap(text: str, width: int) -> str:
    """``text`` wrapped to lines of ``width`` characters, a mathtext symbol counted as two."""
    symbols: dict[str, str] = {}

    def hide(match: re.Match[str]) -> str:
        key = chr(0xE000 + len(symbols)) * 2  # private-use characters: not in any caption
        symbols[key] = match.group(0)
        return key

    wrapped = "\n".join(textwrap.wrap(re.sub(r"\$[^$]*\$", hide, text), width=width))
    for key, symbol in symbols.items():
        wrapped = wrapped.replace(key, symbol)
    return wrapped


def layout(
    fig: Figure, caption_text: str = "", legend: Legend | None = None, title: str = ""
) -> None:
    """Lay ``fig`` out: ``title`` at the top, the figure ``legend`` under it, ``caption_text``
    under the axes (wrapped to the figure's width), the axes in what is left."""
    height = fig.bbox.height
    top = 0.99
    if title:
        # wrapped as the caption is (fewer characters per inch at the larger font)
        shown = _wrap(title, int(fig.get_figwidth() * 12))
        text = fig.text(0.5, top, shown, fontsize=10, ha="center", va="top")
        top -= text.get_window_extent().height / height + 0.01
    if legend is not None:
        legend.set_loc("upper center")
        legend.set_bbox_to_anchor((0.5, top), transform=fig.transFigure)
        top -= legend.get_window_extent().height / height
    bottom = 0.0
    if caption_text:
        text = fig.text(
            0.01,
            0.01,
            _wrap(caption_text, int(fig.get_figwidth() * 16)),
            fontsize=7.5,
            color="#333333",
            ha="left",
            va="bottom",
        )
        bottom = text.get_window_extent().height / height + 0.02
    fig.tight_layout(rect=(0, bottom, 1, top))


def _save(fig: Figure, out: Path, name: str) -> list[Path]:
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    # no date and fixed element ids in the SVG: the same numbers give the same file
    with matplotlib.rc_context({"svg.hashsalt": "highway-crosswalk"}):
        for path in paths:
            svg = path.suffix == ".svg"
            fig.savefig(path, dpi=150, metadata={"Date": None} if svg else None)
    plt.close(fig)
    return paths


def _all_zero_note(ax: Axes, values: np.ndarray, what: str) -> None:
    """Say so in the panel where every value is 0 (or none was measured)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0 or not finite.any():
        text = f"no {what} in any run" if finite.size else f"{what}: not measured"
        ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=8)


def collision_figure(
    rows: Sequence[Mapping[str, Any]], setting: str, options: str = "", note: str = ""
) -> Figure:
    """The collision rate and, beside it, the timeout rate of one setting against α_ped:
    median over seeds and the 10-90 % band.

    :param rows: summary rows (as :func:`read_summary` gives them).
    :param options: the train options of the series ("" for the defaults).
    :param note: what was run (e.g. :func:`caption` with ``for_figure``), added to the caption.
    """
    colour = SETTING_COLOURS[setting]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharex=True)
    handles = []
    scales = {}
    for ax, metric, what in (
        (axes[0], "collision_rate", "collisions"),
        (axes[1], "timeout_rate", "timeouts"),
    ):
        x, median, low, high = _series(rows, setting, metric, 100.0, options)
        band = ax.fill_between(x, low, high, color=colour, alpha=0.25, linewidth=0)
        (line,) = ax.plot(x, median, "o-", color=colour)
        handles = [band, line]
        shown = np.concatenate([median, low, high])
        scales[metric.replace("_", " ")] = set_rate_scale(ax, shown, pad_below=True)
        _all_zero_note(ax, shown, what)
        ax.set(xlabel=f"pedestrian noise {ALPHA_PED}", ylabel=f"{metric.split('_')[0]} rate [%]")
        ax.grid(alpha=0.3)
        ax.grid(alpha=0.12, which="minor", axis="y")
    label = SETTING_LABELS[setting] + (f", {options_words(options)}" if options else "")
    legend = fig.legend(
        handles, ["10-90 % band over seeds", "median over seeds"], ncol=2, fontsize=8, frameon=False
    )
    layout(
        fig,
        _sentences(
            BAND,
            "each seed's rate is its share of the evaluation episodes",
            note,
            scale_note(scales),
        ),
        legend,
        f"Collision and timeout rates, {label}",
    )
    return fig


def durations_figure(
    rows: Sequence[Mapping[str, Any]], setting: str, options: str = "", note: str = ""
) -> Figure:
    """The AV's and the pedestrian's times to goal of one setting against α_ped, one colour per
    agent: median over seeds and the 10-90 % band.

    :param rows: summary rows (as :func:`read_summary` gives them).
    :param options: the train options of the series ("" for the defaults).
    :param note: what was run (e.g. :func:`caption` with ``for_figure``), added to the caption.
    """
    fig, ax = plt.subplots(figsize=(6, 3.8))
    handles: list[Any] = []  # (band, line) pairs: one legend entry each
    names = []
    for metric, who, style in (
        ("av_duration_mean", "AV", "o-"),
        ("ped_duration_mean", "pedestrian", "s--"),
    ):
        colour = AGENT_COLOURS[who]
        x, median, low, high = _series(rows, setting, metric, 1.0, options)
        band = ax.fill_between(x, low, high, color=colour, alpha=0.22, linewidth=0)
        (line,) = ax.plot(x, median, style, color=colour)
        handles.append((band, line))
        names.append(f"{who} (median, 10-90 % band)")
    ax.set(xlabel=f"pedestrian noise {ALPHA_PED}", ylabel="time to goal [s]")
    label = SETTING_LABELS[setting] + (f", {options_words(options)}" if options else "")
    ax.grid(alpha=0.3)
    legend = fig.legend(handles, names, ncol=2, fontsize=8, frameon=False)
    layout(
        fig,
        _sentences(
            BAND,
            "each seed's value is the mean time to goal over the evaluation episodes in which "
            "that agent arrived",
            note,
        ),
        legend,
        f"Times to goal, {label}",
    )
    return fig


def settings_figure(
    rows: Sequence[Mapping[str, Any]], notes: Mapping[str, str] | None = None
) -> Figure:
    """The settings' collision rates (top) and timeout rates (bottom) side by side per α_ped:
    bars of the median over seeds, the 10-90 % band as error bars.

    :param rows: summary rows (as :func:`read_summary` gives them).
    :param notes: what was run per setting (e.g. :func:`caption` with ``for_figure``); settings
        with the same note share it in the caption.
    """
    series = sorted(
        {(r["setting"], r.get("options", "")) for r in rows},
        key=lambda item: (_ORDER[item[0]], item[1]),
    )
    noises = sorted({r["ped_noise"] for r in rows})
    variants = sorted({options for _, options in series})
    width = 0.8 / max(len(series), 1)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.2), sharex=True)
    scales = {}
    for ax, metric in zip(axes, ("collision_rate", "timeout_rate"), strict=True):
        drawn = []
        for i, (setting, options) in enumerate(series):
            by_noise = {
                r["ped_noise"]: r
                for r in rows
                if r["setting"] == setting and r.get("options", "") == options
            }

            def column(key: str, by_noise: dict = by_noise) -> np.ndarray:
                picked = [by_noise[n].get(key, np.nan) if n in by_noise else np.nan for n in noises]
                return np.array(picked) * 100

            median = column(f"{metric}_median")
            low, high = column(f"{metric}_q10"), column(f"{metric}_q90")
            positions = np.arange(len(noises)) + (i - (len(series) - 1) / 2) * width
            drawn.append((positions, median, low, high))
            ax.bar(
                positions,
                median,
                width,
                color=SETTING_COLOURS[setting],
                hatch=_HATCHES[variants.index(options) % len(_HATCHES)],
                label=f"setting {setting}" + (f", {options_words(options)}" if options else ""),
                yerr=np.vstack([median - low, high - median]),
                capsize=2.5,
                error_kw={"elinewidth": 0.9, "ecolor": "#222222"},
            )
        shown = np.concatenate([np.concatenate(d[1:]) for d in drawn])
        scales[metric.replace("_", " ")] = set_rate_scale(ax, shown)
        for positions, median, _low, high in drawn:
            label_zero_bars(ax, positions, median, high)
        name = metric.split("_")[0]
        ax.set_ylabel(f"{name} rate [%]")
        ax.grid(alpha=0.3, axis="y")
        ax.grid(alpha=0.12, axis="y", which="minor")
    axes[-1].set_xticks(np.arange(len(noises)), [f"{n:g}" for n in noises])
    axes[-1].set_xlabel(f"pedestrian noise {ALPHA_PED}")
    handles, names = axes[0].get_legend_handles_labels()
    # as many columns as fit the figure's width (about 14 characters per inch at this size)
    widest = max(len(name) for name in names) + 6  # the patch and the gap
    columns = max(1, min(len(names), 4, int(fig.get_figwidth() * 14) // widest))
    legend = fig.legend(handles, names, ncol=columns, fontsize=8, frameon=False)
    by_note: dict[str, list[str]] = {}
    for setting in dict.fromkeys(s for s, _ in series):
        text = (notes or {}).get(setting, "")
        if text:
            by_note.setdefault(text, []).append(setting)
    runs = "; ".join(
        f"setting{'s' if len(s) > 1 else ''} {' and '.join(s)}: {text}"
        for text, s in by_note.items()
    )
    layout(
        fig,
        _sentences(
            "Bars: median over seeds; error bars: 10 % to 90 % quantiles over seeds (the paper's "
            'band); "0": a median of exactly 0',
            runs,
            scale_note(scales),
        ),
        legend,
        "Collision and timeout rates by setting",
    )
    return fig


def plot_sweep(
    sweep_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Write the sweep's figures (PNG and SVG) into ``out`` (default: the sweep directory)
    and return their paths."""
    rows = read_summary(sweep_dir)
    note = caption(sweep_dir, for_figure=True)
    return plot_summary(
        rows,
        Path(out) if out is not None else Path(sweep_dir),
        notes={r["setting"]: note for r in rows},
    )


def plot_summary(
    rows: Sequence[Mapping[str, Any]],
    out_dir: Path,
    note: str = "",
    notes: Mapping[str, str] | None = None,
) -> list[Path]:
    """Write the figures of summary rows (as :func:`read_summary` gives them) into ``out_dir``;
    returns the paths.

    :param note: what was run, added to each figure's caption (for the settings without one in
        ``notes``).
    :param notes: what was run per setting ('1', '2', 'X'), added to the captions of that
        setting's figures (e.g. :func:`caption` of its sweep with ``for_figure``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    per_setting = {s: (notes or {}).get(s, note) for s in {r["setting"] for r in rows}}
    # one series per setting and train options (the defaults' options are "")
    series = sorted(
        {(r["setting"], r.get("options", "")) for r in rows},
        key=lambda item: (_ORDER[item[0]], item[1]),
    )
    written: list[Path] = []
    for setting, options in series:
        tag = f"setting-{setting}" + (f"_{_slug(options)}" if options else "")
        fig = collision_figure(rows, setting, options, per_setting[setting])
        written += _save(fig, out_dir, f"collision_rate_{tag}")
        fig = durations_figure(rows, setting, options, per_setting[setting])
        written += _save(fig, out_dir, f"durations_{tag}")
    written += _save(settings_figure(rows, per_setting), out_dir, "collision_rate_settings")
    return written
