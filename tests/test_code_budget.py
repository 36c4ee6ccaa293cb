"""The package's function-length budget: no function over ``MAX_FUNCTION_LINES`` lines.

A function's length runs from its ``def`` line to its last line, docstring included; nested
functions and methods count on their own as well. The complexity budget is ruff's C901
(``[tool.ruff.lint.mccabe]`` in pyproject.toml); ``make lint`` runs both.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "highway_crosswalk"
#: Longest function, in lines from ``def`` to its last line.
MAX_FUNCTION_LINES = 100


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[int, str, int]]:
    """``(line, name, length)`` of each function in ``source`` longer than ``limit`` lines."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            assert node.end_lineno is not None
            length = node.end_lineno - node.lineno + 1
            if length > limit:
                found.append((node.lineno, node.name, length))
    return sorted(found)


def test_long_functions_measures_from_def_to_last_line() -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(98))
    source = (
        "@decorator\n"
        f'def fits():\n    """Doc."""\n{body}'
        f'def too_long():\n    """Doc."""\n{body}    return x0\n'
        "class C:\n    async def method(self):\n" + "        pass\n" * 100
    )
    assert long_functions(source) == [(102, "too_long", 101), (204, "method", 101)]


def test_no_function_over_budget() -> None:
    offenders = [
        f"{path.relative_to(ROOT)}:{line} {name} {length}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line, name, length in long_functions(path.read_text(encoding="utf-8"))
    ]
    assert not offenders, (
        f"functions over {MAX_FUNCTION_LINES} lines (file:line name length); split them:\n"
        + "\n".join(offenders)
    )
