"""Put the tables of sweeps run in parts (other sessions, other machines) together.

    python tools/merge_sweeps.py --out results/setting-2 PART [PART ...]

Each PART is a sweep directory, or the tables of one (sweep.json, results.csv, selection/) as
kept in ``results/``; OUT may be one of them, so that a new part is added to tables merged
before. OUT gets results.csv, summary.csv, sweep.json (every part's runs and training
intervals; ``parts``: each part's command and wall time) and selection/, as one sweep of all
the runs would have written them (:mod:`highway_crosswalk.experiments.merging`). A run in two
parts is refused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from highway_crosswalk.experiments.merging import describe, merge_sweeps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("parts", type=Path, nargs="+", metavar="PART", help="the sweeps")
    parser.add_argument("--out", type=Path, required=True, help="the directory to write")
    args = parser.parse_args()
    try:
        out = merge_sweeps(args.parts, args.out)
    except ValueError as error:
        parser.error(str(error))
    print(describe(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
