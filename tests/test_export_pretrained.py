"""tools/export_pretrained.py: the median-seed rule that picks the shipped agents."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import export_pretrained  # noqa: E402


def _row(seed: int, collisions: float, timeouts: float, noise: float = 0.1) -> dict:
    return {"run_id": f"run-{noise}-{seed}", "setting": "1", "ped_noise": str(noise),
            "seed": str(seed), "collision_rate": str(collisions), "timeout_rate": str(timeouts),
            "status": "ok", "options": "select=average"}  # fmt: skip


def test_median_run_is_the_lower_median_ties_by_timeouts_then_time_then_seed() -> None:
    rows = [_row(s, c, t) for s, c, t in
            [(0, 0.0, 0.0), (1, 0.002, 0.0), (2, 0.0, 0.01), (3, 0.1, 0.0),
             (4, 0.0005, 0.0), (5, 0.0005, 0.0), (6, 0.3, 0.2), (7, 0.0, 0.0)]]  # fmt: skip
    # sorted: 0, 7 (0 / 0), 2 (0 / 1 %), then 4 and 5 (0.05 %), ...: the 4th is seed 4
    assert export_pretrained.median_run(rows)["seed"] == "4"
    assert export_pretrained.median_run(rows[:1])["seed"] == "0"
    # equal rates: the AV's time to goal decides (the 2nd of 3 by time, not by seed)
    timed = [{**_row(s, 0.0, 0.0), "av_duration_mean": str(t)} for s, t in [(0, 4.3), (1, 5.5),
                                                                          (2, 4.6)]]  # fmt: skip
    assert export_pretrained.median_run(timed)["seed"] == "2"


def test_export_sweep_copies_each_levels_median_run(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(export_pretrained, "PRETRAINED_DIR", tmp_path / "shipped")
    sweep = tmp_path / "sweep"
    rows = [_row(s, 0.001 * s, 0.0, noise) for noise in (0.0, 0.5) for s in range(3)]
    rows.append({**_row(9, 0.0, 0.0), "status": "failed"})  # not a candidate
    for row in rows:
        run = sweep / "runs" / row["run_id"]
        run.mkdir(parents=True)
        (run / "status.json").write_text(json.dumps({"finished": True}))
        (run / "config.json").write_text(json.dumps({"learners": ["av"]}))
        (run / "eval.json").write_text("{}")
        (run / "av.zip").write_bytes(row["run_id"].encode())
    with open(sweep / "results.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    targets = export_pretrained.export_sweep(sweep, "1")
    assert [t.name for t in targets] == ["setting-1_ped-0.0", "setting-1_ped-0.5"]
    assert (targets[1] / "av.zip").read_bytes() == b"run-0.5-1"  # the middle of three
    selection = json.loads((targets[1] / "selection.json").read_text())
    assert selection["run_id"] == "run-0.5-1" and sorted(selection["seeds"]) == ["0", "1", "2"]
    with pytest.raises(SystemExit, match="no finished setting-2 run"):
        export_pretrained.export_sweep(sweep, "2")
    # ranked by a cross-play instead: seed 2 has the fewest avoidable collisions at 0.5
    worst = {f"run-{n}-{s}": (0.01 * ((s + 1) % 3), 0.0) for n in (0.0, 0.5) for s in range(3)}
    (tmp_path / "cp").mkdir()
    (tmp_path / "cp" / "crossplay.json").write_text(json.dumps({"worst_cases": [
        {"av": av, "worst_avoidable_rate": a, "worst_av_timeout_rate": t}
        for av, (a, t) in worst.items()
    ]}))  # fmt: skip
    robust = export_pretrained.export_sweep(sweep, "1", tmp_path / "cp", "robust")
    assert [t.name for t in robust] == ["robust_ped-0.0", "robust_ped-0.5"]
    # seeds 2, 0, 1 by their worst cases: the lower median is seed 0
    assert (robust[1] / "av.zip").read_bytes() == b"run-0.5-0"
    assert "cross-play cp" in json.loads((robust[1] / "selection.json").read_text())["rule"]
