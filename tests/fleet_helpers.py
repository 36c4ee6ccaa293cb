"""What the fleet tests share: small hyperparameters and the reading of run logs."""

from __future__ import annotations

import csv
import math

from highway_crosswalk.common.rundir import LOG_COLUMNS

#: Small, fast hyperparameters for the end-to-end runs (the same for the fleet, ``train()``
#: and the reference loop of tests/reference_loop.py).
TINY = {
    "learning_starts": 40,
    "buffer_size": 400,
    "batch_size": 16,
    "random_episodes": 2,
    "epsilon_decay_end": 4,
    "target_update_interval": 60,
    "net_arch": [32, 32],
}

#: ``train()``'s arguments for a quick test run: the final models (its default,
#: 'validated-average', validates every candidate on 500 episodes), no bar, no TensorBoard.
QUICK = {"select": "final", "progress": False, "tensorboard": False}


def read_log(path: object) -> list[list[str]]:
    """A run's CSV log (an agent's ``<agent>_log.csv``) as rows of strings, header first."""
    with open(path, newline="", encoding="utf-8") as handle:  # type: ignore[call-overload]
        return list(csv.reader(handle))


def assert_logs_match(fleet_log: list[list[str]], train_log: list[list[str]]) -> None:
    """Two logs equal in every column, the mean loss up to float rounding."""
    assert fleet_log[0] == train_log[0] == list(LOG_COLUMNS)
    assert len(fleet_log) == len(train_log)
    loss = LOG_COLUMNS.index("mean_loss")
    for ours, theirs in zip(fleet_log[1:], train_log[1:], strict=True):
        assert ours[:loss] + ours[loss + 1 :] == theirs[:loss] + theirs[loss + 1 :]
        if theirs[loss]:
            assert math.isclose(float(ours[loss]), float(theirs[loss]), rel_tol=1e-5, abs_tol=1e-8)
        else:
            assert ours[loss] == ""


def setting2_fleet(tmp_path, resume: bool = False, **options):
    """A fleet of one small setting-2 run (6 episodes) checkpointing to tmp_path/fleet.ckpt,
    for the tests of what a checkpoint resumes with."""
    from highway_crosswalk.training.fleet import FleetRun, FleetTrainer

    return FleetTrainer([FleetRun("2", 0.1, seed=1, out=tmp_path / "run")], episodes=6,
                        eval_episodes=0, progress=False, checkpoint=tmp_path / "fleet.ckpt",
                        resume=resume, **options, **TINY)  # fmt: skip


def checkpoint_after(trainer, episodes: int) -> None:
    """Step ``trainer`` until its first run has played ``episodes``, then checkpoint it (to
    its ``checkpoint`` path) and close its logs, as an interrupted fleet leaves them."""
    trainer.open_runs()
    while trainer.runs[0].done < episodes:
        trainer.step()
    trainer.save_checkpoint(trainer.checkpoint)
    trainer._close_logs()
