"""Figures quoted in prose, read from the results' JSON, and the check that no other figure is.

    python tools/figures.py            # rewrite every figure from its JSON
    python tools/figures.py --check    # exit 1, naming each stale figure and each unsourced one

A figure is a number in running text written between two HTML comments (invisible once the
Markdown is rendered)::

    reached <!-- fig core_curve/A.json: d.curve[-1].mean_return :: .3f -->0.894<!-- /fig -->

``core_curve/A.json`` is a file under ``benchmarks/results/``, loaded as ``d``; the expression
after the colon is Python over ``d``, whose dicts read by attribute as well as by key, with the
helpers :data:`HELPERS` (``pick`` the one record whose fields match, ``load`` another results
file, ``mean``, ``median``, ...); the part after ``::`` is a format spec (``.3f``, ``,``, ``.0%``;
not ``|``, which would split a Markdown table's cell).
A whole table or paragraph is a generated block instead (``tools/generated.py``).

:func:`unsourced` is the other half: it lists the measurement-like numbers (times, rates,
ratios, percentages, and in a results README's verdict every decimal) written outside
blocks, figures, code and links, so that a figure typed by hand fails the tests
(``tests/test_generated_docs.py``) instead of drifting.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

FIGURE = re.compile(
    r"<!-- fig (?P<file>[^:\s]+): (?P<expr>.+?) :: (?P<spec>[^>]*?) -->(?P<value>.*?)<!-- /fig -->",
    re.S,
)
BLOCK = re.compile(r"<!-- ([\w-]+):start -->.*?<!-- \1:end -->", re.S)
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")
LINK_TARGET = re.compile(r"\]\([^)]*\)|https?://\S+")
COMMENT = re.compile(r"<!--.*?-->", re.S)
# What a measurement looks like in prose: a time, a rate, a ratio, a share, a size measured.
# (a ratio's x is written against its number, so a shape such as 4 x 256 is not one).
MEASURED = re.compile(
    r"(?<![\w.])\d[\d,]*(?:\.\d+)?"
    r"(?:\s?(?:s|ms|µs|min|h|%|env steps/s|steps/s|GB|GiB|MB|MiB)(?![\w/])|[x×](?![\w\d]))"
)
DECIMAL = re.compile(r"(?<![\w.])-?\d+\.\d+(?![\w.])")
# Constants the package or a test fixes (not results), in the phrases the docs write them in:
# the phrase is passed over, the same number elsewhere is not.
FIXED = {
    "more than 10 % of the last 100": "train.py: the share of skipped updates that warns",
    "plus 1 MiB": "limits.MAX_SLACK",
    "at 1x": "a stored zip member's expansion",
    "reaches 1000x": "what a zip bomb reaches",
    "a 1 GB-declared": "tests/test_hostile_files.py: the zip bomb's declared size",
    "within 500 MB": "tests/test_hostile_files.py: the bomb test's peak-RSS bound",
    "grow by 500 MB": "tests/test_fuzz_files.py: the same bound for the size-changing mutations",
    "past 120 s": "tests/test_fuzz_files.py: what counts as a hang",
    "about 1.2 GB installed": "PyTorch's installed size, as pip reports it",
    "target <= 5 %": "the soak study's growth target",
}


class _Record(dict):  # type: ignore[type-arg]
    """A JSON object whose keys read as attributes too (``d.records`` for ``d["records"]``)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"no field {name!r} (fields: {', '.join(self)})") from None


def load(rel: str) -> Any:
    """``benchmarks/results/<rel>``, with its objects readable by attribute."""
    text = (RESULTS / rel).read_text(encoding="utf-8")
    return json.loads(text, object_hook=_Record)


def records(pattern: str, **fields: Any) -> list[Any]:
    """The ``records`` of every results file matching ``pattern`` (a glob under
    ``benchmarks/results/``, such as ``long_memory/sized_*.json``) whose ``fields`` match."""
    found = [r for path in sorted(RESULTS.glob(pattern))
             for r in load(str(path.relative_to(RESULTS)))["records"]]  # fmt: skip
    return where(found, **fields)


def pick(records: Iterable[Any], **fields: Any) -> Any:
    """The one record whose ``fields`` all match; an error when none or several do."""
    found = [r for r in records if all(r.get(k) == v for k, v in fields.items())]
    if len(found) != 1:
        raise LookupError(f"{len(found)} records match {fields}, not 1")
    return found[0]


def slope(points: Iterable[Any], x: str = "env_steps", y: str = "mean_return") -> float:
    """The least-squares slope of ``y`` against ``x`` over ``points`` (a learning curve)."""
    points = list(points)
    return statistics.linear_regression([p[x] for p in points], [p[y] for p in points]).slope


def where(records: Iterable[Any], **fields: Any) -> list[Any]:
    """Every record whose ``fields`` all match."""
    return [r for r in records if all(r.get(k) == v for k, v in fields.items())]


HELPERS: dict[str, Callable[..., Any]] = {
    "load": load, "records": records, "pick": pick, "where": where, "slope": slope,
    "mean": statistics.fmean, "median": statistics.median, "pstdev": statistics.pstdev,
    "min": min, "max": max, "len": len, "sum": sum, "abs": abs, "round": round,
    "sorted": sorted, "zip": zip,
}  # fmt: skip


def evaluate(file: str, expr: str, spec: str) -> str:
    """The figure's text: ``expr`` over ``d`` = ``benchmarks/results/<file>``, formatted."""
    namespace = {"__builtins__": {}, **HELPERS, "d": load(file)}
    value = eval(expr, namespace)  # noqa: S307 - the repository's own docs, not input
    return format(value, spec)


def refresh(text: str) -> str:
    """``text`` with every figure's value rewritten from its JSON."""

    def one(m: re.Match[str]) -> str:
        value = evaluate(m["file"], m["expr"], m["spec"])
        return m.group(0)[: m.start("value") - m.start()] + value + "<!-- /fig -->"

    return FIGURE.sub(one, text)


def documents() -> list[Path]:
    """The files whose prose is checked: README.md, docs/, and the results READMEs."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
            *sorted(RESULTS.glob("*/README.md"))]  # fmt: skip


def stale(paths: Iterable[Path] | None = None) -> list[str]:
    """``"file: expr"`` for each figure whose written value differs from its JSON's."""
    out = []
    for path in paths or documents():
        for m in FIGURE.finditer(path.read_text(encoding="utf-8")):
            if evaluate(m["file"], m["expr"], m["spec"]) != m["value"]:
                out.append(f"{path.relative_to(ROOT)}: {m['expr']} (written {m['value']!r})")
    return out


def _prose(text: str) -> str:
    """``text`` without what may hold numbers: blocks, figures, code, links and comments."""
    for pattern in (BLOCK, FENCE, FIGURE, COMMENT, CODE_SPAN, LINK_TARGET):
        text = pattern.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    return text


def unsourced(path: Path) -> list[str]:
    """``"file:line: figure"`` for each measurement-like number typed by hand in ``path``'s
    prose. In a results README only its verdict counts (its tables are the study's own output),
    and there every decimal does."""
    text = _prose(path.read_text(encoding="utf-8"))
    study = path.parent.parent == RESULTS
    out = []
    in_verdict = False
    for number, line in enumerate(text.splitlines(), 1):
        in_verdict = line.startswith("**Verdict") or (in_verdict and line.strip() != "")
        if study and not in_verdict:
            continue
        for phrase in FIXED:
            line = line.replace(phrase, " " * len(phrase))
        hits = [m.group(0) for m in MEASURED.finditer(line)]
        if study:
            hits += [m.group(0) for m in DECIMAL.finditer(line) if m.group(0) not in hits]
        out += [f"{path.relative_to(ROOT)}:{number}: {hit}" for hit in hits]
    return out


def write(paths: Iterable[Path] | None = None) -> list[str]:
    """Rewrite the figures of ``paths`` (default: every document); the files that changed."""
    changed = []
    for path in paths or documents():
        text = path.read_text(encoding="utf-8")
        new = refresh(text)
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed.append(str(path.relative_to(ROOT)))
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report, exit 1 on any")
    parser.add_argument("files", nargs="*", type=Path, help="default: every document")
    args = parser.parse_args(argv)
    paths = [p.resolve() for p in args.files] or documents()
    if not args.check:
        for rel in write(paths):
            print(f"rewrote {rel}")
    problems = [f"stale: {s}" for s in stale(paths)]
    problems += [f"typed by hand: {u}" for p in paths for u in unsourced(p)]
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
