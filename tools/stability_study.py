"""Do the runs that fail with the default hyperparameters learn stably with others?

The runs are the seven that fail with the defaults (setting 1 at alpha_ped 0.1, seeds 4, 5, 7;
the setting-2 pairs alpha 0.0 seed 4, 0.1 seed 5, 0.2 seed 3, 0.4 seed 6), each trained with
every variant below. It is one sweep (the fleet trainer, runs of other hyperparameters in the
same fleets), with each learner's model kept every 500 episodes, so that
``tools/training_snapshots.py evaluate --out OUT/runs`` shows how steady each variant's policy
is over training, not only where it ends. Running the same command again resumes it (the
sweep's fleet checkpoints).

    python tools/stability_study.py --out /work/sweeps/stability [--workers 2]
"""

from __future__ import annotations

import argparse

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
}
SNAPSHOT_EVERY = 500


def specs(episodes: int, eval_episodes: int) -> list[RunSpec]:
    """Every failing run (same seed) with every variant; the variants' run ids differ by the
    digest of their options."""
    return [
        RunSpec(setting, noise, seed=seed, episodes=episodes, eval_episodes=eval_episodes,
                train_options=tuple(sorted({**hyper, "snapshot_every": SNAPSHOT_EVERY}.items())))
        for hyper in VARIANTS.values()
        for setting, noise, seed in FAILING_RUNS
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=8000)
    parser.add_argument("--eval-episodes", type=int, default=10_000)
    args = parser.parse_args()
    outcome = run_sweep(specs(args.episodes, args.eval_episodes), args.out, workers=args.workers)
    executed, skipped, failed = (
        len(x) for x in (outcome.executed, outcome.skipped, outcome.failed)
    )
    print(f"{executed} executed, {skipped} skipped, {failed} failed")


if __name__ == "__main__":
    main()
