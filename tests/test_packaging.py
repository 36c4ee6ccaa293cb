"""The wheel: its license, metadata (the core dependencies and the extras) and package data."""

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
    assert "highway_crosswalk/agents/rl_zoo3_dqn.yml" in names  # rl-zoo3's -conf file
    extras = {line.split(": ", 1)[1] for line in lines if line.startswith("Provides-Extra: ")}
    assert {"marl", "plots", "tensorboard", "tune", "ray", "zoo", "video", "all", "dev"} <= extras
    needs = {line.split()[1]: line for line in lines if line.startswith("Requires-Dist: ")}
    assert 'extra == "zoo"' in needs["requests>=2.28;"]  # rl-zoo3's enjoy imports it
    assert 'extra == "video"' in needs["moviepy>=1.0;"]  # Gymnasium's RecordVideo
    assert "Description-Content-Type: text/markdown" in lines
    core = [line for line in lines if line.startswith("Requires-Dist: ") and "extra ==" not in line]
    for optional in ("pettingzoo", "tensorboard", "optuna", "ray", "rl-zoo3", "matplotlib"):
        assert not any(line.split()[1].startswith(optional) for line in core), optional
    assert any(n.startswith("highway_crosswalk/agents/pretrained_runs/") and n.endswith(".zip")
               for n in names)  # fmt: skip


def test_the_readme_links_resolve_on_a_package_index() -> None:
    """The README is the package's long description: a link into the source tree
    (``docs/x.md``) would not resolve there, so each link is absolute, and each docs path it
    names exists."""
    import re

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)\s]+)\)", readme)
    assert targets  # the highway-env link at least
    relative = [t for t in targets if not t.startswith(("https://", "http://", "#"))]
    assert not relative, relative
    for path in re.findall(r"`(docs/[\w./-]+)`", readme):
        assert (ROOT / path).exists(), path
