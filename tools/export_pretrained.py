"""Copy a finished training run into the package as a pretrained agent, and list them.

    python tools/export_pretrained.py RUN NAME       # export one run
    python tools/export_pretrained.py --table FILE   # write the docs page of the shipped agents

The first copies RUN/av.zip (and RUN/pedestrian.zip), config.json and eval.json into
highway_crosswalk/agents/pretrained_runs/NAME/; only a finished run (status.json says so) is
accepted.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from highway_crosswalk.agents.pretrained import PRETRAINED_DIR, list_pretrained, pretrained_info


def write_table(path: Path) -> None:
    """The docs page of the shipped pretrained agents: how each was trained and evaluated."""
    rows = [
        "| name | setting | α_ped | α_AV | seed | training episodes "
        "| evaluation episodes (η = 0.5 m) | collision rate | timeout rate "
        "| AV time to goal [s] | pedestrian time to goal [s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in list_pretrained():
        info = pretrained_info(name)
        c, e = info["config"], info["eval"]
        rows.append(
            f"| `{name}` | {c['setting']} | {c['ped_noise']:g} | {c['av_noise']:g} | {c['seed']} | "
            f"{c['episodes']:,} | {e['episodes']:,} | {100 * e['collision_rate']:.2f} % | "
            f"{100 * e['timeout_rate']:.2f} % | {e['av_duration_mean']:.2f} | "
            f"{e['ped_duration_mean']:.2f} |"
        )
    text = "\n".join(
        [
            "# Pretrained agents",
            "",
            "<!-- Written by `python tools/export_pretrained.py --table docs/pretrained.md`. -->",
            "",
            (
                "Shipped inside the package (`highway_crosswalk/agents/pretrained_runs/<name>/`: "
                "the models, the run's"
            ),
            (
                "`config.json` and its `eval.json`), made by `highway-crosswalk train` "
                "with the default"
            ),
            (
                "hyperparameters and copied by `python tools/export_pretrained.py RUN NAME`. "
                "Load one with"
            ),
            (
                "`highway_crosswalk.agents.pretrained.load_pretrained(name, agent)`, "
                "or pass `--pretrained NAME` to"
            ),
            (
                "`highway-crosswalk evaluate` and `video`. "
                "The numbers are each run's final evaluation."
            ),
            "",
            *rows,
            "",
        ]
    )
    path.write_text(text, encoding="utf-8")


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
    args = parser.parse_args()
    if args.table is not None:
        write_table(args.table)
        print(args.table)
        return 0
    if args.run is None or args.name is None:
        parser.error("give RUN and NAME, or --table FILE")
    status = args.run / "status.json"
    if not status.is_file() or not json.loads(status.read_text()).get("finished"):
        print(f"{args.run} is not a finished training run", file=sys.stderr)
        return 2
    config = json.loads((args.run / "config.json").read_text())
    target = PRETRAINED_DIR / args.name
    target.mkdir(parents=True, exist_ok=True)
    for agent in config["learners"]:
        shutil.copy2(args.run / f"{agent}.zip", target / f"{agent}.zip")
    for name in ("config.json", "eval.json"):
        shutil.copy2(args.run / name, target / name)
    print(target)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
