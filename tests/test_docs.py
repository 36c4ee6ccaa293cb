"""The docs site: `mkdocs build --strict` succeeds (no broken link, no missing nav page, no
docstring mkdocstrings cannot read), the overview's animated episode is a small real GIF, and
every `highway-crosswalk ...` command in the docs parses with the real CLI."""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import pytest

from highway_crosswalk.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
GIF = DOCS / "assets" / "episode.gif"

#: The docs toolchain (the `dev` extra): mkdocs, mkdocs-material, mkdocstrings[python].
_MISSING = [
    name
    for name in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers")
    if importlib.util.find_spec(name) is None
]


def _nav_files(config_text: str) -> list[str]:
    """The Markdown files the nav of mkdocs.yml names."""
    return re.findall(
        r":\s*([\w./-]+\.md)\s*$", config_text.split("\nnav:", 1)[1].split("\n\n")[0], re.M
    )


def test_nav_pages_exist() -> None:
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    pages = _nav_files(config)
    assert "index.md" in pages and "api.md" in pages and len(pages) >= 13
    missing = [page for page in pages if not (DOCS / page).is_file()]
    assert not missing, f"nav pages without a file in docs/: {missing}"


@pytest.mark.skipif(
    bool(_MISSING),
    reason=f"the docs toolchain is not installed (missing: {_MISSING}); pip install -e '.[dev]'",
)
def test_mkdocs_build_strict(tmp_path) -> None:
    site = tmp_path / "site"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    assert "WARNING" not in proc.stderr, proc.stderr
    index = (site / "index.html").read_text(encoding="utf-8")
    assert "assets/episode.gif" in index
    assert (site / "assets" / "episode.gif").is_file()
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    # generated from the docstrings, not written by hand
    for name in ("record_video", "CrosswalkEnv", "evaluate", "AVBestResponse", "CrosswalkDQN"):
        assert name in api, f"{name} missing from the API reference"
    # the docstrings' Sphinx roles are links (docs/hooks/sphinx_roles.py), never raw text
    role = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const):<code>")
    for page in site.rglob("*.html"):
        assert not role.search(page.read_text(encoding="utf-8")), f"a raw role in {page}"
    assert api.count("autorefs-internal") > 50
    for page in (
        "train-setting-1",
        "train-setting-2",
        "record-a-video",
        "sweep",
        "pettingzoo",
        "custom-pedestrian",
    ):
        assert (site / "tutorials" / page / "index.html").is_file()


def test_overview_gif_is_a_small_animated_episode() -> None:
    assert GIF.stat().st_size < 1.5e6
    frames = iio.imread(GIF, index=None)
    assert frames.ndim == 4 and frames.shape[0] > 50  # several seconds of 0.1 s steps
    assert frames.shape[1:3] == (200, 600)
    assert frames[0].std() > 20 and frames[-1].std() > 20  # not blank
    assert "assets/episode.gif" in (DOCS / "index.md").read_text(encoding="utf-8")


def _documented_commands() -> list[tuple[str, list[str]]]:
    """Every ``highway-crosswalk ...`` line of a bash block in docs/ (continuations joined)."""
    commands = []
    for page in sorted(DOCS.rglob("*.md")):
        text = page.read_text(encoding="utf-8")
        for block in re.findall(r"```bash\n(.*?)```", text, re.S):
            joined = re.sub(r"\\\n\s*", " ", block)
            for line in joined.splitlines():
                line = line.split(" #", 1)[0].strip()
                if line.startswith("highway-crosswalk "):
                    commands.append((f"{page.relative_to(DOCS)}: {line}", shlex.split(line)[1:]))
    return commands


def test_documented_commands_parse_with_the_real_cli() -> None:
    commands = _documented_commands()
    assert len(commands) >= 15
    parser = build_parser()
    for where, argv in commands:
        try:
            parser.parse_args(argv)
        except SystemExit as exit_:  # argparse's error: an unknown flag, a bad choice
            pytest.fail(f"{where}: does not parse (exit {exit_.code})")
