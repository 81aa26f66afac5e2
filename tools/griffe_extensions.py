"""Griffe extensions for mkdocstrings (mkdocs.yml lists them).

:class:`PackageDirs`: pyproject.toml installs ``envs/`` as ``r2i_agent.envs`` and ``wrappers/``
as ``r2i_agent.wrappers`` (``[tool.setuptools] package-dir``). Griffe reads ``r2i_agent`` from
its folder and so does not see them; this loads both folders from source when ``r2i_agent`` is
loaded and attaches them under their installed names.

:class:`SphinxRoles`: the docstrings cite code with Sphinx roles (``:mod:`x```, ``:func:`y```),
which Markdown would print as written; this turns each into the code span ``x``, and the
``::`` that opens a reST literal block into ``:`` (Markdown shows the indented block as code).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import griffe

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = {"envs": ROOT / "envs", "wrappers": ROOT / "wrappers"}


class PackageDirs(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if pkg.name != "r2i_agent":
            return
        for name, folder in PACKAGE_DIRS.items():
            if name in pkg.members:
                continue
            sub = griffe.GriffeLoader(
                extensions=loader.extensions,
                docstring_parser=loader.docstring_parser,
                docstring_options=loader.docstring_options,
                lines_collection=loader.lines_collection,
            ).load(folder)
            pkg.set_member(name, sub)


ROLE = re.compile(r":(?:mod|func|class|meth|attr|data|obj|exc):`~?([^`]+)`")
LITERAL = re.compile(r"(?<=\w)::$", re.M)


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            text = ROLE.sub(r"`\1`", obj.docstring.value)
            obj.docstring.value = LITERAL.sub(":", text)
