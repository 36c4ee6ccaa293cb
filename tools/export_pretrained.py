"""Copy a finished training run into the package as a pretrained agent, and list them.

    python tools/export_pretrained.py RUN NAME       # export one run
    python tools/export_pretrained.py --from-sweep SWEEP --setting 1   # one per noise level
    python tools/export_pretrained.py --from-sweep SWEEP --setting 1 \
        --crossplay CROSSPLAY --prefix robust        # ranked by their cross-play worst cases
    python tools/export_pretrained.py --table FILE   # write the docs page of the shipped agents

The first copies RUN/av.zip (and RUN/pedestrian.zip), config.json and eval.json into
highway_crosswalk/agents/pretrained_runs/NAME/; only a finished run (status.json says so) is
accepted. The second exports, for each noise level of the sweep's runs of that setting, the
run of the median seed (:func:`median_run`: the lower median of the collision rates, ties
broken by the timeout rate, the AV's time to goal, then the seed), as ``setting-S_ped-A``,
and records the choice in its ``selection.json``. With ``--crossplay`` (a cross-play of the
sweep's runs, each at its own level) the seeds are ranked by their cross-play worst cases
instead (the worst avoidable-collision rate, then the worst AV-timeout rate, then the seed)
and exported as ``PREFIX_ped-A``.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

from highway_crosswalk.agents.pretrained import PRETRAINED_DIR, list_pretrained, pretrained_info


def _how_chosen(name: str) -> str:
    """How the shipped run was chosen (its selection.json), for the table."""
    path = PRETRAINED_DIR / name / "selection.json"
    if not path.is_file():
        return "exported by hand"
    selection = json.loads(path.read_text(encoding="utf-8"))
    return f"median of {len(selection['seeds'])} seeds"


def _trained_with(name: str, config: dict) -> str:
    """What the run trained with beyond the defaults of its time: the sweep's options where it
    came from one (selection.json), else its hyperparameters that differ from today's."""
    path = PRETRAINED_DIR / name / "selection.json"
    if path.is_file():
        options = json.loads(path.read_text(encoding="utf-8"))["options"]
        return options.replace(",", ", ") if options else "the defaults of its sweep"
    from highway_crosswalk.agents.hyperparams import ADDED_SINCE, DEFAULTS

    # a config written before a hyperparameter existed trained with its old behaviour
    hyper = {**ADDED_SINCE, **config.get("hyperparameters", {})}
    default = json.loads(json.dumps(DEFAULTS, default=repr))  # as config.json holds them
    changed = [f"{k}={v}" for k, v in sorted(hyper.items()) if k in default and v != default[k]]
    return ", ".join(changed) or "today's defaults"


def write_table(path: Path) -> None:
    """The docs page of the shipped pretrained agents: how each was trained, chosen and
    evaluated."""
    rows = [
        "| name | setting | α_ped | seed | chosen | trained with | training episodes "
        "| collision rate | timeout rate | AV time to goal [s] | pedestrian time to goal [s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in list_pretrained():
        info = pretrained_info(name)
        c, e = info["config"], info["eval"]
        rows.append(
            f"| `{name}` | {c['setting']} | {c['ped_noise']:g} | {c['seed']} | "
            f"{_how_chosen(name)} | {_trained_with(name, c)} | {c['episodes']:,} | "
            f"{100 * e['collision_rate']:.2f} % | {100 * e['timeout_rate']:.2f} % | "
            f"{e['av_duration_mean']:.2f} | {e['ped_duration_mean']:.2f} |"
        )
    text = "\n".join(
        [
            "# Pretrained agents",
            "",
            "<!-- Written by `python tools/export_pretrained.py --table docs/pretrained.md`. -->",
            "",
            "Shipped inside the package (`highway_crosswalk/agents/pretrained_runs/<name>/`: the",
            "models, the run's `config.json` and `eval.json`, and `selection.json`: how it was",
            "chosen). Each comes from a grid sweep (`highway-crosswalk sweep`, 8 seeds per",
            "noise level, α_AV = 0.05); the package's maintainers ship, for each noise level,",
            "the run of the *median* seed (sorted by",
            "collision rate, timeout rate, AV time to goal, seed; the 4th of 8), so that a",
            "pretrained agent is a typical run of its grid, not the luckiest. Load one with",
            "`highway_crosswalk.agents.pretrained.load_pretrained(name, agent)`, or pass",
            "`--pretrained NAME` to `highway-crosswalk evaluate`, `video` and `play`. The numbers",
            "are each run's final evaluation: 10,000 episodes, η = 0.5 m, the run's evaluation",
            'seed; "trained with" is the sweep\'s options (model selection, hyperparameters).',
            "The `robust_ped-A` agents are setting-1 AVs trained against a population of",
            "pedestrians (`--opponents train-v1`, 4 seeds per level), the median seed by its",
            "cross-play worst cases ([robustness](robustness.md)); their numbers here are",
            "against the TTC rule, their scorecard is on the robustness page.",
            "",
            *rows,
            "",
        ]
    )
    path.write_text(text, encoding="utf-8")


def median_run(rows: list[dict]) -> dict:
    """The run of the median seed among ``rows`` (results.csv rows of one setting and noise
    level): sorted by collision rate, then timeout rate, then the AV's time to goal (then the
    seed), the lower median (the 4th of 8), so that a pretrained agent is a typical run, not
    the luckiest."""

    def rank(row: dict) -> tuple[float, float, float, int]:
        duration = float(row.get("av_duration_mean") or "inf")
        return float(row["collision_rate"]), float(row["timeout_rate"]), duration, int(row["seed"])

    ranked = sorted(rows, key=rank)
    return ranked[(len(ranked) - 1) // 2]


def export_run(run: Path, name: str, selection: dict | None = None) -> Path:
    """Copy the finished run ``run`` into the package as the pretrained agent ``name``."""
    status = run / "status.json"
    if not status.is_file() or not json.loads(status.read_text()).get("finished"):
        raise SystemExit(f"{run} is not a finished training run")
    config = json.loads((run / "config.json").read_text())
    target = PRETRAINED_DIR / name
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for agent in config["learners"]:
        shutil.copy2(run / f"{agent}.zip", target / f"{agent}.zip")
    for file in ("config.json", "eval.json"):
        shutil.copy2(run / file, target / file)
    if selection is not None:
        (target / "selection.json").write_text(json.dumps(selection, indent=2) + "\n")
    return target


def crossplay_rank(crossplay: Path) -> dict[str, tuple[float, float]]:
    """Each AV of the cross-play ``crossplay``: (worst avoidable-collision rate, worst AV
    timeout rate) over its cells."""
    data = json.loads((crossplay / "crossplay.json").read_text(encoding="utf-8"))
    return {w["av"]: (w["worst_avoidable_rate"], w["worst_av_timeout_rate"])
            for w in data["worst_cases"]}  # fmt: skip


def export_sweep(
    sweep: Path, setting: str, crossplay: Path | None = None, prefix: str | None = None
) -> list[Path]:
    """Export the median seed's run of each noise level of ``setting`` in ``sweep`` (ranked by
    the cross-play ``crossplay`` where given), named ``PREFIX_ped-A`` (default prefix
    ``setting-S``)."""
    ranks = None if crossplay is None else crossplay_rank(crossplay)
    with open(sweep / "results.csv", newline="", encoding="utf-8") as handle:
        rows = [
            r for r in csv.DictReader(handle) if r["setting"] == setting and r["status"] == "ok"
        ]
    if not rows:
        raise SystemExit(f"{sweep / 'results.csv'} has no finished setting-{setting} run")
    levels: dict[float, list[dict]] = {}
    for row in rows:
        levels.setdefault(float(row["ped_noise"]), []).append(row)
    targets = []
    for noise, level in sorted(levels.items()):
        if ranks is None:
            chosen = median_run(level)
            rule = "the median seed: sorted by collision rate, timeout rate, AV time to goal, seed"
        else:
            ranked = sorted(level, key=lambda r: (*ranks[r["run_id"]], int(r["seed"])))
            chosen = ranked[(len(ranked) - 1) // 2]
            rule = (
                f"the median seed of the cross-play {crossplay.name}: sorted by the worst "
                "avoidable-collision rate, the worst AV-timeout rate, seed"
            )
        selection = {
            "rule": rule + "; the lower median",
            "sweep": sweep.name,
            "run_id": chosen["run_id"],
            "options": chosen["options"],
            "seeds": {
                r["seed"]: {"collision_rate": float(r["collision_rate"]),
                            "timeout_rate": float(r["timeout_rate"])}
                for r in sorted(level, key=lambda r: int(r["seed"]))
            },
        }  # fmt: skip
        name = f"{prefix or f'setting-{setting}'}_ped-{noise:.1f}"
        targets.append(export_run(sweep / "runs" / chosen["run_id"], name, selection))
    return targets


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "run", type=Path, nargs="?", help="a run directory written by `highway-crosswalk train`"
    )
    parser.add_argument(
        "name", nargs="?", help="the pretrained agent's name, e.g. setting-1_ped-0.0"
    )
    parser.add_argument(
        "--table", type=Path, metavar="FILE", help="write the docs page of the shipped agents"
    )
    parser.add_argument(
        "--from-sweep",
        type=Path,
        metavar="SWEEP",
        help="export the median seed's run of each noise level of --setting in SWEEP",
    )
    parser.add_argument("--setting", choices=["1", "2"], help="with --from-sweep")
    parser.add_argument(
        "--crossplay", type=Path, help="with --from-sweep: rank seeds by this cross-play"
    )
    parser.add_argument("--prefix", help="with --from-sweep: names PREFIX_ped-A")
    args = parser.parse_args()
    if args.table is not None:
        write_table(args.table)
        print(args.table)
        return 0
    if args.from_sweep is not None:
        if args.setting is None:
            parser.error("--from-sweep needs --setting")
        for target in export_sweep(args.from_sweep, args.setting, args.crossplay, args.prefix):
            print(target)
        return 0
    if args.run is None or args.name is None:
        parser.error("give RUN and NAME, --from-sweep SWEEP --setting S, or --table FILE")
    print(export_run(args.run, args.name))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
