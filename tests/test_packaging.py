"""The wheel: its license, metadata and package data."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_carries_its_license_and_metadata(tmp_path: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps", "-q",
         "-w", str(tmp_path), str(ROOT)],
        check=True,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("highway_crosswalk-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    license_file = next(n for n in names if n.endswith("licenses/LICENSE"))
    assert "MIT License" in zipfile.ZipFile(wheel).read(license_file).decode()
    metadata = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA")))
    lines = metadata.decode().splitlines()
    assert "License-Expression: MIT" in lines
    assert "Requires-Python: >=3.10" in lines
    assert any(
        line.startswith("Classifier: Programming Language :: Python :: 3.11") for line in lines
    )
    assert "highway_crosswalk/py.typed" in names
    assert any(n.startswith("highway_crosswalk/agents/pretrained_runs/") and n.endswith(".zip")
               for n in names)  # fmt: skip
