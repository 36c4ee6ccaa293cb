"""Copy a finished training run into the package as a pretrained agent.

    python tools/export_pretrained.py RUN NAME

copies RUN/av.zip (and RUN/pedestrian.zip), config.json and eval.json into
highway_crosswalk/pretrained/NAME/. Only a finished run (status.json says so) is accepted.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from highway_crosswalk.pretrained import PRETRAINED_DIR


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run directory written by `highway-crosswalk train`")
    parser.add_argument("name", help="the pretrained agent's name, e.g. setting-1_ped-0.0")
    args = parser.parse_args()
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
