"""One process per run or sweep directory: a second is refused, naming the holder."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from highway_crosswalk.cli import main
from highway_crosswalk.common.locks import OWNER_NAME, DirectoryInUse, exclusive
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep
from highway_crosswalk.training.fleet import FleetRun, train_fleet


def test_a_held_run_directory_refuses_train_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = tmp_path / "run"
    with exclusive(run, "another train"):
        code = main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "1",
                     "--out", str(run), "--episodes", "2", "--eval-episodes", "1"])  # fmt: skip
        owner = json.loads((run / OWNER_NAME).read_text())
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in use by another train" in err[0] and str(owner["pid"]) in err[0]
    assert not (run / "status.json").exists()  # nothing of the run was written
    assert not (run / OWNER_NAME).exists()  # released on leaving


def test_a_held_run_directory_refuses_a_fleet_and_a_sweep(tmp_path: Path) -> None:
    with exclusive(tmp_path / "a", "a test"), pytest.raises(DirectoryInUse, match="a test"):
        train_fleet([FleetRun("1", 0.0, out=tmp_path / "a")], episodes=2, progress=False)
    specs = make_specs(["X"], [0.0], 1, {"eval_episodes": 2})
    with exclusive(tmp_path / "sweep", "a test"), pytest.raises(DirectoryInUse, match="sweep"):
        run_sweep(specs, tmp_path / "sweep", workers=1, progress=False)
    assert run_sweep(specs, tmp_path / "sweep", workers=1, progress=False).executed


def test_the_lock_of_a_killed_process_is_taken_over(tmp_path: Path) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\n"
         "from highway_crosswalk.common.locks import exclusive\n"
         f"with exclusive({str(tmp_path)!r}, 'a doomed process'):\n"
         "    print('held', flush=True); time.sleep(60)\n"],
        stdout=subprocess.PIPE,
    )  # fmt: skip
    assert holder.stdout is not None and holder.stdout.readline().strip() == b"held"
    with pytest.raises(DirectoryInUse, match="a doomed process"), exclusive(tmp_path, "me"):
        pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    time.sleep(0.1)
    with exclusive(tmp_path, "me"):  # the OS released the killed process's lock
        assert json.loads((tmp_path / OWNER_NAME).read_text())["what"] == "me"
