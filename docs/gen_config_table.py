"""Rewrite the configuration table of docs/environment.md from highway_crosswalk.envs.config.

python docs/gen_config_table.py          # rewrite in place
python docs/gen_config_table.py --check  # exit 1 if the docs are out of date
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

from highway_crosswalk.envs.config import CONFIG_KEYS

DOC = pathlib.Path(__file__).with_name("environment.md")
BEGIN, END = "<!-- config-table:begin -->", "<!-- config-table:end -->"
#: A value no check accepts: asked, a check says what it allows.
_NOTHING = object()


def config_table_markdown() -> str:
    """The configuration keys as a Markdown table (key, default, unit, meaning), for the docs."""

    def show(value: Any) -> str:
        return f"`{value!r}`".replace("|", "\\|")

    rows = ["| key | default | unit | allowed | meaning |", "| --- | --- | --- | --- | --- |"]
    for key in CONFIG_KEYS:
        allowed = (key.check(_NOTHING) or "").replace("|", "/")  # what the check asks for
        rows.append(
            f"| `{key.name}` | {show(key.default)} | {key.unit} | {allowed} "
            f"| {key.doc.replace('|', '/')} |"
        )
    return "\n".join(rows)


def rendered(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{config_table_markdown()}\n{END}{tail}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the table is out of date")
    args = parser.parse_args()
    text = DOC.read_text()
    new = rendered(text)
    if args.check:
        if new != text:
            print(f"{DOC} is out of date: run python docs/gen_config_table.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
