"""The street's results: the rules, AVs trained on a street, and paper AVs dropped into it.

    python research/street_results.py --scene urban-v1 --runs runs/street-v1/runs \
        --pretrained setting-1_ped-0.1 robust_ped-0.1 --ped-noise 0.1 --episodes 8000 \
        --workers 2 --out results/street

Every AV drives ``--episodes`` episodes of the named street (all its pedestrians follow the
TTC rule, alpha_ped ``--ped-noise``, alpha_AV 0.05, eta 0.5 m, ``--engine``, seed 0: the
same starts and layouts for every AV). The AVs: the cautious rule (setting X's AV on a
street), each run directory of the folders ``--runs`` (a setting-1 AV trained on the street;
its final ``av.zip``, on the street keys its run trained with, its observation included, e.g.
``goal_distance``; the run's folder is named in its row), and each pretrained AV of
``--pretrained`` (a paper AV of the 10-number observation, seeing the nearest pedestrian:
``rules.on_street``). Writes OUT/street.csv, OUT/street.json (one record per AV, with the
evaluation's every metric) and OUT/README.md (the table and this command), and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shlex
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tqdm import tqdm

from highway_crosswalk import evaluate
from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.envs.street import street_scene

COLUMNS = (
    ("AV", "name"),
    ("collisions %", "collision_rate"),
    ("avoidable %", "avoidable_rate"),
    ("unavoidable %", "unavoidable_rate"),
    ("AV timeouts %", "av_timeout_rate"),
    ("AV time to goal s", "av_duration_mean"),
)


def jobs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """One job per AV: its name, setting and model (None: the setting's rule)."""
    out = [{"name": "cautious rule", "setting": "X", "model": None}]
    for folder in args.runs:
        for run in sorted(Path(folder).iterdir()):
            if (run / "av.zip").exists():
                seed = re.search(r"seed-(\d+)", run.name)
                label = f"seed {seed.group(1)}" if seed else run.name
                name = f"street AV ({Path(folder).resolve().parent.name}) {label}"
                options = json.loads((run / "config.json").read_text())["env_options"]
                out.append({"name": name, "setting": "1", "model": run, "env": options})
    for name in args.pretrained:
        out.append({"name": f"{name} (paper AV)", "setting": "1", "model": pretrained_path(name)})
    return out


def run_job(job: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    model = None if job["model"] is None else str(Path(job["model"]) / "av.zip")
    result = evaluate(
        job["setting"],
        ped_noise=args.ped_noise,
        episodes=args.episodes,
        seed=args.seed,
        av_model=model,
        env_config=job.get("env", street_scene(args.scene)),
        progress=False,
        engine=args.engine,
    )
    metrics = result.to_dict()
    n = metrics["episodes"]
    metrics.update(
        name=job["name"],
        model=None if model is None else model,
        scene=args.scene,
        avoidable_rate=metrics["avoidable_collisions"] / n,
        unavoidable_rate=metrics["unavoidable_collisions"] / n,
        av_timeout_rate=metrics["av_timeouts"] / n,
    )
    return metrics


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| " + " | ".join(head for head, _ in COLUMNS) + " |"]
    lines.append("| " + " | ".join("---" for _ in COLUMNS) + " |")
    for row in rows:
        cells = [row["name"]]
        for _, key in COLUMNS[1:-1]:
            cells.append(f"{100 * row[key]:.2f}")
        cells.append(f"{row['av_duration_mean']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="urban-v1", help="named street (%(default)s)")
    parser.add_argument("--runs", nargs="*", default=[], help="folders of training run directories")
    parser.add_argument("--pretrained", nargs="*", default=[], help="pretrained AV names")
    parser.add_argument("--ped-noise", type=float, default=0.1, help="alpha_ped (%(default)s)")
    parser.add_argument("--episodes", type=int, default=8000, help="per AV (%(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (%(default)s)")
    parser.add_argument("--workers", type=int, default=1, help="processes (%(default)s)")
    parser.add_argument(
        "--engine", default="reference", choices=["reference", "vector"], help="(%(default)s)"
    )
    parser.add_argument("--out", required=True, help="results folder")
    args = parser.parse_args(argv)
    todo = jobs(args)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(run_job, job, args) for job in todo]
        rows = [f.result() for f in tqdm(futures, desc="AVs", unit="AV")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "street.json").write_text(json.dumps(rows, indent=1, default=str) + "\n")
    with open(out / "street.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=sorted({k for r in rows for k in r}))
        writer.writeheader()
        writer.writerows(rows)
    text = table(rows)
    command = "python research/street_results.py " + shlex.join(argv or sys.argv[1:])
    (out / "README.md").write_text(
        f"# The {args.scene} street, alpha_ped {args.ped_noise}\n\n"
        f"{args.episodes} episodes per AV, alpha_AV 0.05, eta 0.5 m, {args.engine} engine, seed "
        f"{args.seed}; all pedestrians follow the TTC rule.\n\n{text}\n\nMade with:\n\n"
        f"```bash\n{command}\n```\n"
    )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
