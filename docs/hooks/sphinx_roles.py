"""MkDocs hook: the docstrings' Sphinx roles as cross-references.

mkdocstrings' Sphinx docstring parser reads ``:param:`` fields but leaves inline roles such as
``:class:`~highway_crosswalk.agents.dqn.CrosswalkDQN``` as text. This hook turns each rendered
role into an autorefs reference (a link where the object is documented, else plain code; with
``~`` the last name only, as Sphinx shows it), so that no page shows a raw role.
"""

from __future__ import annotations

import re
from typing import Any

#: A rendered role: ``:class:`` followed by the code element Markdown made of its target.
ROLE = re.compile(
    r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const|ref):<code>([^<]+)</code>"
)


def _reference(match: re.Match[str]) -> str:
    target = match.group(1).strip()
    short = target.startswith("~")
    identifier = target.lstrip("~").lstrip(".").removesuffix("()")
    shown = identifier.rsplit(".", 1)[-1] if short else target.lstrip("~")
    return f'<autoref identifier="{identifier}" optional><code>{shown}</code></autoref>'


def on_page_content(html: str, **kwargs: Any) -> str:
    """Replace the page's rendered roles (MkDocs calls it for every page)."""
    return ROLE.sub(_reference, html)
