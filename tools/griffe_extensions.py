"""Griffe extensions for mkdocstrings (mkdocs.yml lists them).

:class:`SphinxRoles`: the docstrings cite code with Sphinx roles (``:mod:`x```, ``:func:`y```),
which Markdown would print as written; this turns each into the code span ``x``, and the
``::`` that opens a reST literal block into ``:`` (Markdown shows the indented block as code).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:mod|func|class|meth|attr|data|obj|exc):`~?([^`]+)`")
LITERAL = re.compile(r"(?<=\w)::$", re.M)


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            text = ROLE.sub(r"`\1`", obj.docstring.value)
            obj.docstring.value = LITERAL.sub(":", text)
