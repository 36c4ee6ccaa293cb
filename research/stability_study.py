"""Do the runs that fail with the default hyperparameters learn stably with others?

The runs are the seven that fail with the defaults (setting 1 at alpha_ped 0.1, seeds 4, 5, 7;
the setting-2 pairs alpha 0.0 seed 4, 0.1 seed 5, 0.2 seed 3, 0.4 seed 6), each trained with
every variant below. It is one sweep (the fleet trainer, runs of other hyperparameters in the
same fleets), with each learner's model kept every 500 episodes, so that
``research/training_snapshots.py evaluate --out OUT/runs`` shows how steady each variant's policy
is over training, not only where it ends. Running the same command again resumes it (the
sweep's fleet checkpoints).

    python research/stability_study.py --out /work/sweeps/stability [--workers 2] \
        [--run 1:0.4:7 ...]
    python research/training_snapshots.py evaluate --out /work/sweeps/stability/runs --workers 2
    python research/stability_study.py --out /work/sweeps/stability --report [--baseline DIR]

``--report`` writes OUT/stability.csv and prints a markdown table: per run and variant (and
the defaults, from ``--baseline``: the diagnosis's snapshots.csv and final_evaluations.json,
default results/diagnosis), the snapshots from episode 1,500 on that meet the bounds
(<= 0.1 % collisions, <= 1 % timeouts), their median collision and timeout rates, and the
final evaluation's rates (10,000 episodes for the variants, 1,000 for the defaults).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

from highway_crosswalk.experiments.specs import RunSpec
from highway_crosswalk.experiments.sweep import run_sweep

#: (setting, alpha_ped, seed) of the runs that fail with the defaults.
FAILING_RUNS = (("1", 0.1, 4), ("1", 0.1, 5), ("1", 0.1, 7), ("2", 0.0, 4), ("2", 0.1, 5),
                ("2", 0.2, 3), ("2", 0.4, 6))  # fmt: skip
#: The variants, by name: the hyperparameters each changes.
VARIANTS = {
    "horizon": {"gamma": 0.995, "n_steps": 5},  # a longer horizon and return
    "soft-target": {"tau": 0.005, "target_update_interval": 1},  # Polyak target every step
    "slow": {"learning_rate": 1e-4},  # smaller steps
    # the second round, for setting 2 (whose timeouts are agents left standing, see docs):
    "long-horizon": {"gamma": 0.998, "n_steps": 8},  # standing still costs more
    "horizon-slow": {"gamma": 0.995, "n_steps": 5, "learning_rate": 2.5e-4},
    # held random actions (epsilon-z-greedy), alone and with the longer horizon
    "held": {"exploration_zeta": 2.0},
    "held-horizon": {"exploration_zeta": 2.0, "gamma": 0.995, "n_steps": 5},
    # held random actions with the averaged policy (the setting-1 grid's choice, plus held
    # actions: for the AVs it leaves standing in states rarely explored)
    "held-average": {"exploration_zeta": 2.0, "select": "average"},
    # the three levers at once: held random actions, the horizon, the averaged final policy
    "held-horizon-average": {
        "exploration_zeta": 2.0,
        "gamma": 0.995,
        "n_steps": 5,
        "select": "average",
    },
    # advantage learning (a wider action gap), alone and with the longer horizon
    "advantage": {"advantage_learning": 0.9},
    "advantage-horizon": {"advantage_learning": 0.9, "gamma": 0.995, "n_steps": 5},
    # setting 2 only: the learners in turns of 2,000 episodes, the AV's last (6,000-8,000),
    # so that its averaged models all learned against the one final pedestrian; alone and
    # with the three levers
    "turns-average": {"turns": 2000, "select": "average"},
    "turns-held-horizon-average": {
        "turns": 2000,
        "exploration_zeta": 2.0,
        "gamma": 0.995,
        "n_steps": 5,
        "select": "average",
    },
    # held random actions and the average with a higher epsilon floor: the AV left standing
    # far from the line (the held grid's timeouts) tries a held acceleration five times as often
    "held-floor-average": {
        "exploration_zeta": 2.0,
        "exploration_final_eps": 0.05,
        "select": "average",
    },
    # held random actions and the average, with a pedestrian that may stop only on its
    # sidewalk (for the setting-2 collisions of a pedestrian creeping onto the street); an
    # environment key, so its runs train and are evaluated with it
    "held-average-sidewalk": {
        "exploration_zeta": 2.0,
        "select": "average",
        "env_options": {"pedestrian_stops": "sidewalk"},
    },
    # held random actions and the average, with a quarter of the training episodes starting
    # the AV slow and near the crossing (the low-speed negotiations after a mutual stop, where
    # setting-2 pairs collide, and the standing AVs of the timeouts); a training-only key,
    # so the validations and the final evaluation start as the paper
    "held-average-explore": {
        "exploration_zeta": 2.0,
        "select": "average",
        "env_options": {"exploring_starts": 0.25},
    },
    # the same, the exploring AV placed anywhere between the farthest start and its goal (also
    # standing past the line, where the averaged AVs of held-average-explore were left)
    "held-average-explore-uniform": {
        "exploration_zeta": 2.0,
        "select": "average",
        "env_options": {"exploring_starts": 0.25, "exploring_positions": "uniform"},
    },
    # the grids' recipe (held random actions, the 0.05 floor, the validated average: the
    # defaults but the selection) with those uniform exploring starts, for the setting-2 pairs
    # whose AVs that recipe still leaves standing
    "floor-validated-explore-uniform": {
        "exploration_zeta": 2.0,
        "exploration_final_eps": 0.05,
        "select": "validated-average",
        "env_options": {"exploring_starts": 0.25, "exploring_positions": "uniform"},
    },
}
#: The variants trained unless ``--variants`` names others (the first round).
FIRST_ROUND = ("horizon", "soft-target", "slow")
SNAPSHOT_EVERY = 500


def _parse_run(text: str) -> tuple[str, float, int]:
    """SETTING:ALPHA_PED:SEED, e.g. 1:0.4:7."""
    try:
        setting, noise, seed = text.split(":")
        if setting not in ("1", "2"):
            raise ValueError
        return setting, float(noise), int(seed)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected SETTING:ALPHA_PED:SEED with setting 1 or 2, e.g. 1:0.4:7; got {text!r}"
        ) from None


def specs(
    episodes: int,
    eval_episodes: int,
    variants: tuple[str, ...] = FIRST_ROUND,
    settings: tuple[str, ...] = ("1", "2"),
    runs: tuple[tuple[str, float, int], ...] = FAILING_RUNS,
) -> list[RunSpec]:
    """Every failing run of ``settings`` (same seed) with every one of ``variants``; the
    variants' run ids differ by the digest of their options. A variant with ``turns`` trains
    the setting-2 runs only (a setting-1 run has one learner)."""
    return [
        RunSpec(setting, noise, seed=seed, episodes=episodes, eval_episodes=eval_episodes,
                train_options=tuple(sorted({**VARIANTS[name],
                                            "snapshot_every": SNAPSHOT_EVERY}.items())))
        for name in variants
        for setting, noise, seed in runs
        if setting in settings and (setting == "2" or "turns" not in VARIANTS[name])
    ]  # fmt: skip


#: A snapshot "meets the bounds" at or under these rates, from this episode on.
GOOD_COLLISIONS, GOOD_TIMEOUTS, FROM_EPISODE = 0.001, 0.01, 1500


def _variant_of(config: dict, selected: str = "final") -> str:
    """The variant whose changes the run carries: its hyperparameters, its turns and the model
    selection (``selected``, from status.json); the one changing the most, as one variant's
    changes may contain another's."""
    carried = {
        **config["hyperparameters"],
        "select": selected,
        "turns": config.get("turns"),
        "env_options": config.get("env_options") or {},
    }
    matching = [
        name
        for name, changes in VARIANTS.items()
        if all(carried.get(key) == value for key, value in changes.items())
        and ("select" in changes or selected == "final")
        and ("turns" in changes or carried["turns"] is None)
        and ("env_options" in changes or not carried["env_options"])
    ]
    return max(matching, key=lambda name: len(VARIANTS[name]), default="defaults")


def _summary(rows: list[dict], final: dict) -> dict:
    late = [r for r in rows if int(r["episode"]) >= FROM_EPISODE]
    good = [
        r
        for r in late
        if float(r["collision_rate"]) <= GOOD_COLLISIONS
        and float(r["timeout_rate"]) <= GOOD_TIMEOUTS
    ]
    return {
        "good_snapshots": len(good),
        "snapshots": len(late),
        "median_collision": statistics.median(float(r["collision_rate"]) for r in late),
        "median_timeout": statistics.median(float(r["timeout_rate"]) for r in late),
        "final_collision": final["collision_rate"],
        "final_timeout": final["timeout_rate"],
        "final_episodes": final["episodes"],
    }


def report(out: Path, baseline: Path) -> list[dict]:
    """The comparison table (see the module docstring); written to OUT/stability.csv."""
    table = []
    base_rows = list(csv.DictReader((baseline / "snapshots.csv").open(encoding="utf-8")))
    finals = json.loads((baseline / "final_evaluations.json").read_text(encoding="utf-8"))
    for name, final in finals.items():
        rows = [r for r in base_rows if r["run"] == name]
        run = (str(final["setting"]), float(final["ped_noise"]), int(final["seed"]))
        table.append({"run": run, "variant": "defaults",
                      **_summary(rows, final["final_evaluation"])})  # fmt: skip
    study_rows = list(csv.DictReader((out / "runs" / "snapshots.csv").open(encoding="utf-8")))
    for config_path in sorted((out / "runs").glob("*/config.json")):
        config = json.loads(config_path.read_text(encoding="utf-8"))
        evaluation = json.loads((config_path.parent / "eval.json").read_text(encoding="utf-8"))
        rows = [r for r in study_rows if r["run"] == config_path.parent.name]
        run = (str(config["setting"]), float(config["ped_noise"]), int(config["seed"]))
        status = json.loads((config_path.parent / "status.json").read_text(encoding="utf-8"))
        selected = (status.get("selected") or {}).get("select", "final")
        variant = _variant_of(config, selected)
        table.append({"run": run, "variant": variant, **_summary(rows, evaluation)})
    order = ["defaults", *VARIANTS]
    table.sort(key=lambda row: (row["run"], order.index(row["variant"])))
    with (out / "stability.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    print("| run | variant | snapshots meeting the bounds | median collisions | median timeouts "
          "| final collisions | final timeouts |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for row in table:
        setting, noise, seed = row["run"]
        print(
            f"| setting {setting}, α_ped {noise:g}, seed {seed} | {row['variant']} "
            f"| {row['good_snapshots']} of {row['snapshots']} "
            f"| {100 * row['median_collision']:.2f} % | {100 * row['median_timeout']:.2f} % "
            f"| {100 * row['final_collision']:.2f} % | {100 * row['final_timeout']:.2f} % |"
        )
    return table


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=8000)
    parser.add_argument("--eval-episodes", type=int, default=10_000)
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=list(FIRST_ROUND),
        help="the variants to train (default: the first round)",
    )
    parser.add_argument("--settings", nargs="+", choices=["1", "2"], default=["1", "2"])
    parser.add_argument(
        "--run",
        dest="runs",
        action="append",
        type=_parse_run,
        metavar="SETTING:ALPHA_PED:SEED",
        help="a run to train instead of the seven failing ones (repeatable), e.g. 1:0.4:7",
    )
    parser.add_argument("--report", action="store_true", help="compare the variants (above)")
    parser.add_argument("--baseline", type=Path, default=Path("results/diagnosis"))
    args = parser.parse_args()
    if args.report:
        report(Path(args.out), args.baseline)
        return
    outcome = run_sweep(
        specs(
            args.episodes,
            args.eval_episodes,
            tuple(args.variants),
            tuple(args.settings),
            tuple(args.runs) if args.runs else FAILING_RUNS,
        ),
        args.out,
        workers=args.workers,
        extend=True,  # each round adds its variants to the study's directory
    )
    executed, skipped, failed = (
        len(x) for x in (outcome.executed, outcome.skipped, outcome.failed)
    )
    print(f"{executed} executed, {skipped} skipped, {failed} failed")


if __name__ == "__main__":
    main()
