"""MkDocs hook: show the Sphinx roles some docstrings use (``:class:`~a.B```) as plain code (``B``)."""

from __future__ import annotations

import re

# mkdocstrings renders :class:`~optas.models.RobotModel` as ':class:<code>~optas.models.RobotModel</code>'.
_ROLE = re.compile(r":(?:class|meth|func|mod|attr|data|exc|obj):<code>(~?)([^<]+)</code>")


def _plain(match: "re.Match[str]") -> str:
    short, target = match.group(1), match.group(2)
    return f"<code>{target.rsplit('.', 1)[-1] if short else target}</code>"


def on_page_content(html: str, **kwargs) -> str:
    return _ROLE.sub(_plain, html)
