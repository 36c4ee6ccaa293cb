"""Behaviour analysis of one run: an episode over time, and when pedestrians dare to cross.

``highway-crosswalk analyse RUN`` reads a training run (RUN/config.json, av.zip,
pedestrian.zip) or a sweep run of setting X (RUN/result.json) and writes into RUN/analysis/:

- ``episode.png``/``.svg``: one evaluation episode over time: the AV's speed, its acceleration
  action, the TTC, and the pedestrian's action;
- ``ttc_at_walk.png``/``.svg``: over many evaluation episodes, the distribution of the true TTC at
  the moment the pedestrian starts to walk, by starting side (on an axis fitted to the data, the
  env's TTC clip marked where crossings reach it);
- ``analysis.json``: those numbers, and the share of crossings started while the AV still
  approaches at a TTC below 3 s, 0 ≤ TTC < 3 s (the "crosswalk chicken" index: a gap the
  level-1 rule would refuse), by side and overall. Crossings started once the AV's centre has
  passed the line (TTC < 0) are not counted as chicken.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from highway_crosswalk.common.extras import missing

try:
    import matplotlib
except ModuleNotFoundError as error:
    raise missing("plots", "the analysis figures") from error

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from highway_crosswalk.common.colours import OKABE_ITO  # noqa: E402
from highway_crosswalk.common.rundir import RunInfo, read_run  # noqa: E402
from highway_crosswalk.envs.actions import AGENTS, AV_ACCELERATIONS, PedestrianAction  # noqa: E402
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv  # noqa: E402
from highway_crosswalk.evaluation.evaluator import (  # noqa: E402
    episode_seed,
    evaluate,
    evaluation_config,
    resolve_policies,
)

#: The pedestrian rule's threshold: crossings started below it are "chicken" crossings [s].
CHICKEN_TTC = 3.0
#: The env's default TTC clip [s] (``ttc_max``): a TTC at walk of ±TTC_MAX is the clip's.
TTC_MAX = float(CrosswalkEnv.default_config()["ttc_max"])
#: The figures' colours (Okabe-Ito): a curve of the episode figure, a side of the histogram.
PALETTE = {
    "speed": OKABE_ITO["blue"],
    "action": OKABE_ITO["vermillion"],
    "ttc": OKABE_ITO["bluish green"],
    "pedestrian": OKABE_ITO["reddish purple"],
    "left": OKABE_ITO["blue"],
    "right": OKABE_ITO["orange"],
}
#: The paper's symbols in matplotlib mathtext (as the sweep's figures write them).
ALPHA_PED = r"$\alpha_\mathrm{ped}$"
ALPHA_AV = r"$\alpha_\mathrm{AV}$"


def trace_episode(run: RunInfo, seed: int) -> dict[str, np.ndarray | str | bool]:
    """One evaluation episode of ``run`` (eta = 0.5 m), step by step: time [s], AV speed
    [m/s], AV acceleration action [m/s^2], true TTC [s], pedestrian action (0 wait, 1 walk)."""
    env = CrosswalkEnv(
        config=evaluation_config(
            run.setting, run.ped_noise, run.av_noise, run.evaluation_options, "trace_episode()"
        )
    )
    av_policy, ped_policy = resolve_policies(run.setting, run.av_model, run.ped_model, env.config)
    policies = {"av": av_policy, "pedestrian": ped_policy}
    env.reset(seed=seed)
    rows = [(0.0, env.av.speed, np.nan, env.true_state()[0], np.nan)]
    done = False
    while not done:
        actions = [
            int(
                np.asarray(
                    policies[a].predict(env.observe_agent(a), deterministic=True)[0]
                ).reshape(-1)[0]
            )
            for a in AGENTS
        ]
        av_active, ped_active = not env.av.arrived, not env.pedestrian.arrived
        _, _, terminated, truncated, info = env.step(tuple(actions))
        # An arrived AV is parked and reports standstill: leave it out of the curves.
        rows.append(
            (
                env.time,
                env.av.speed if not env.av.arrived else np.nan,
                AV_ACCELERATIONS[actions[0]] if av_active else np.nan,
                info["ttc"] if not env.av.arrived else np.nan,
                actions[1] if ped_active else np.nan,
            )
        )
        done = terminated or truncated
    columns = np.array(rows, dtype=float).T
    return {
        "time": columns[0],
        "av_speed": columns[1],
        "av_acceleration": columns[2],
        "ttc": columns[3],
        "pedestrian_action": columns[4],
        "side": env.side,
        "collision": bool(env.collision),
    }


def chicken_statistics(walk_ttc: np.ndarray, sides: np.ndarray) -> dict[str, Any]:
    """Share of crossings started in front of the approaching AV at 0 <= TTC < 3 s, overall and
    by side, over the episodes in which the pedestrian started to walk (``walk_ttc`` NaN: it
    never did)."""
    started = ~np.isnan(walk_ttc)
    result: dict[str, Any] = {}
    for name, mask in (
        ("all", np.ones_like(started)),
        ("left", sides == "left"),
        ("right", sides == "right"),
    ):
        chosen = walk_ttc[started & mask]
        result[name] = {
            "crossings": int(chosen.size),
            "chicken_index": float(np.mean((chosen >= 0.0) & (chosen < CHICKEN_TTC)))
            if chosen.size
            else None,
            "ttc_at_walk_median": float(np.median(chosen)) if chosen.size else None,
        }
    return result


def _signed(value: float) -> str:
    """An acceleration as a tick label: ``−9.8``, ``0``, ``+1`` (a true minus sign)."""
    return "0" if value == 0 else f"{value:+g}".replace("-", "\N{MINUS SIGN}")


def episode_figure(trace: dict[str, Any], title: str) -> Figure:
    """The figure of one traced episode (:func:`trace_episode`): the AV's speed, its action
    (one row per acceleration, evenly spaced so that 0 and +1 m/s² do not collide), the TTC
    and the pedestrian's action, over time."""
    fig, axes = plt.subplots(4, 1, figsize=(6.5, 6.5), sharex=True)
    t = trace["time"]
    axes[0].plot(t, trace["av_speed"] * 3.6, color=PALETTE["speed"])
    axes[0].axhline(50, color="grey", ls=":", lw=1, label="speed limit")
    axes[0].set_ylabel("AV speed\n[km/h]")
    axes[0].legend(fontsize=7, loc="lower left")
    acceleration = np.asarray(trace["av_acceleration"], dtype=float)
    level = np.full_like(acceleration, np.nan)
    chosen = np.isfinite(acceleration)
    level[chosen] = np.searchsorted(AV_ACCELERATIONS, acceleration[chosen])
    axes[1].step(t, level, where="pre", color=PALETTE["action"])
    axes[1].set_yticks(range(len(AV_ACCELERATIONS)), [_signed(a) for a in AV_ACCELERATIONS])
    axes[1].set_ylim(-0.5, len(AV_ACCELERATIONS) - 0.5)
    axes[1].set_ylabel("AV action\n[m/s²]")
    axes[1].tick_params(axis="y", labelsize=7)
    axes[2].plot(t, trace["ttc"], color=PALETTE["ttc"])
    axes[2].axhline(CHICKEN_TTC, color="grey", ls=":", lw=1, label=f"{CHICKEN_TTC:g} s")
    axes[2].axhline(0, color="black", lw=0.5)
    axes[2].set_ylabel("TTC [s]")
    axes[2].legend(fontsize=7, loc="upper right")
    axes[3].step(t, trace["pedestrian_action"], where="pre", color=PALETTE["pedestrian"])
    axes[3].set_yticks([PedestrianAction.WAIT, PedestrianAction.WALK], ["wait", "walk"])
    axes[3].set_ylabel("pedestrian")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def _save(fig: Any, stem: Path) -> list[Path]:
    """Write ``fig`` as STEM.png and STEM.svg, and close it."""
    fig.tight_layout()
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for path in paths:
        fig.savefig(path, dpi=150)
    plt.close(fig)
    return paths


def ttc_bins(walk_ttc: np.ndarray) -> np.ndarray:
    """Histogram bin edges fitted to the TTCs at walk (NaN ignored), reaching 0 and the
    3 s threshold as well: 0.25 s wide (0.5 s where they span over 12 s), on multiples of
    the width, the largest value inside the last bin."""
    finite = walk_ttc[np.isfinite(walk_ttc)]
    low = min(0.0, float(finite.min())) if finite.size else 0.0
    high = max(CHICKEN_TTC, float(finite.max())) if finite.size else CHICKEN_TTC
    width = 0.25 if high - low <= 12 else 0.5
    first = np.floor(low / width) * width
    count = int(np.floor((high - first) / width)) + 1
    return first + width * np.arange(count + 1)


def walk_ttc_figure(
    walk_ttc: np.ndarray,
    sides: np.ndarray,
    stats: dict[str, Any],
    title: str,
    ttc_max: float = TTC_MAX,
) -> Figure:
    """The distribution of the true TTC when the pedestrian starts to walk, by starting side:
    outlined, translucent histograms (Okabe-Ito blue and orange, so that overlaps read) on an
    axis fitted to the data, the 0 ≤ TTC < 3 s gap shaded, and the clip at ±``ttc_max``
    marked where crossings reach it (a TTC there is the clip's, not the true one)."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    finite = walk_ttc[np.isfinite(walk_ttc)]
    edges = ttc_bins(walk_ttc)
    width = float(edges[1] - edges[0])
    ax.axvspan(
        0.0,
        CHICKEN_TTC,
        color="0.9",
        zorder=0,
        label=rf"$0 \leq \mathrm{{TTC}} < {CHICKEN_TTC:g}$ s",
    )
    for side in ("left", "right"):
        chosen = walk_ttc[(sides == side) & np.isfinite(walk_ttc)]
        index = stats[side]["chicken_index"]
        label = f"started {side}: n = {chosen.size}" + (
            rf", {100 * index:.1f} % at $0 \leq \mathrm{{TTC}} < {CHICKEN_TTC:g}$ s"
            if index is not None
            else ""
        )
        colour = PALETTE[side]
        ax.hist(
            chosen,
            bins=list(edges),
            histtype="stepfilled",
            facecolor=to_rgba(colour, 0.3),
            edgecolor=colour,
            linewidth=1.6,
            label=label,
        )
    for clip in (-ttc_max, ttc_max):
        if finite.size and bool(np.any(np.isclose(finite, clip))):
            ax.axvline(clip, color="black", ls="--", lw=1)
            ax.annotate(
                f"clipped at {clip:+g} s",
                (clip, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(-3 if clip > 0 else 3, -3),
                textcoords="offset points",
                ha="right" if clip > 0 else "left",
                va="top",
                rotation=90,
                fontsize=7,
            )
    if not finite.size:
        ax.text(0.5, 0.5, "no pedestrian started to walk", transform=ax.transAxes, ha="center")
    ax.set_xlim(edges[0] - width, edges[-1] + width)
    ax.set(xlabel="true TTC when the pedestrian starts to walk [s]", ylabel="episodes", title=title)
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def analyse_run(
    run_dir: str | os.PathLike[str],
    episodes: int = 1000,
    seed: int | None = None,
    out: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the analysis of ``run_dir`` (see the module docstring) and return analysis.json.

    :param run_dir: a training run or a setting-X sweep run.
    :param episodes: evaluation episodes for the TTC-at-walk statistics (default 1,000).
    :param seed: evaluation seed (default: the run's seed + 2,000,000, away from the seeds of
        training and of the run's own evaluation); the traced episode is its episode 0.
    :param out: output directory (default RUN/analysis).
    :param progress: a progress bar over the evaluation episodes.
    """
    run = read_run(run_dir)
    seed = run.seed + 2_000_000 if seed is None else seed
    out_dir = Path(out) if out is not None else run.path / "analysis"
    out_dir.mkdir(parents=True, exist_ok=True)
    title = (
        f"setting {run.setting.name}, {ALPHA_PED} = {run.ped_noise:g}, "
        f"{ALPHA_AV} = {run.av_noise:g}, run seed {run.seed}"
    )
    trace = trace_episode(run, episode_seed(seed, 0))
    files = _save(
        episode_figure(trace, f"{title}: one evaluation episode (started {trace['side']})"),
        out_dir / "episode",
    )
    result = evaluate(
        run.setting,
        ped_noise=run.ped_noise,
        av_noise=run.av_noise,
        episodes=episodes,
        seed=seed,
        av_model=run.av_model,
        ped_model=run.ped_model,
        progress=progress,
        env_config=run.evaluation_options,
    )
    stats = chicken_statistics(result.walk_ttc, result.sides)
    ttc_max = float({**CrosswalkEnv.default_config(), **run.evaluation_options}["ttc_max"])
    figure = walk_ttc_figure(
        result.walk_ttc, result.sides, stats, f"{title}: {episodes:,} episodes", ttc_max
    )
    files += _save(figure, out_dir / "ttc_at_walk")
    summary = {
        "run": str(run.path),
        "setting": run.setting.name,
        "ped_noise": run.ped_noise,
        "av_noise": run.av_noise,
        "episodes": episodes,
        "seed": seed,
        "chicken_ttc": CHICKEN_TTC,
        "crossings": stats,
        "evaluation": result.to_dict(),
        "files": [str(f) for f in files],
    }
    (out_dir / "analysis.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary
