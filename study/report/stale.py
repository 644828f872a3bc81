"""Is the committed report what the code produces? Every number of the committed ``report/report.md``
against the regenerated one, line by line.

Two reports are compared as text with their numbers taken out: each line's *skeleton* (the line with every
number replaced by a placeholder) must match, and each number must agree within the tolerance of its kind:

- ``ROUNDOFF``: numbers below ``ROUNDOFF_BELOW`` in magnitude are solver or roundoff noise (errors of an
  exact pipeline, 1e-11 rad/s and less): they move with the BLAS build and the iteration path, so they only
  need to stay below the bound together (both under it);
- every other number is printed to three significant digits (``fmt``) or fewer: it must agree to
  ``RELATIVE`` (half a unit of the third digit plus the rounding of a value that crossed a digit boundary);
- integers (counts of cases, paths, samples) must agree exactly.

Excluded, because they are not results of the study: the provenance section (dates, commits, package
versions, code fingerprints) and every line that quotes a time (bench timings, us per sample, seconds).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

#: Numbers as the report prints them: integers, decimals, scientific notation, with a sign.
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")
ROUNDOFF_BELOW = 1e-8
RELATIVE = 1e-2
#: Lines that quote a time or a machine fact are not compared.
TIMING = re.compile(r"(us/sample|\bus\b|µs|seconds|\bs left\b|ratio|bench|x bare|cost)", re.IGNORECASE)
EXCLUDED_SECTIONS = ("## Provenance",)


@dataclass(frozen=True)
class Stale:
    line: int
    committed: str
    regenerated: str
    why: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.why}: committed {self.committed!r}, now {self.regenerated!r}"


def _lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the comparable part of a report."""
    out, skipping = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("## "):
            skipping = line.strip() in EXCLUDED_SECTIONS
        if skipping or TIMING.search(line):
            continue
        out.append((number, line))
    return out


def _agree(a: str, b: str) -> bool:
    if re.fullmatch(r"[-+]?\d+", a) and re.fullmatch(r"[-+]?\d+", b):
        return int(a) == int(b)
    x, y = float(a), float(b)
    if not (math.isfinite(x) and math.isfinite(y)):
        return a == b
    if abs(x) < ROUNDOFF_BELOW and abs(y) < ROUNDOFF_BELOW:
        return True
    return abs(x - y) <= RELATIVE * max(abs(x), abs(y))


def compare_reports(committed: str, regenerated: str) -> list[Stale]:
    """Every stale number (or line) of ``committed`` against ``regenerated``; empty when current."""
    old, new = _lines(committed), _lines(regenerated)
    stale = []
    if len(old) != len(new):
        stale.append(Stale(0, f"{len(old)} lines", f"{len(new)} lines", "the reports differ in length"))
    for (number, a), (_, b) in zip(old, new):
        if NUMBER.sub("#", a) != NUMBER.sub("#", b):
            stale.append(Stale(number, a[:120], b[:120], "the text differs"))
            continue
        for x, y in zip(NUMBER.findall(a), NUMBER.findall(b)):
            if not _agree(x, y):
                stale.append(Stale(number, x, y, "a number differs"))
    return stale


def check_files(committed: Path, regenerated: Path) -> list[Stale]:
    return compare_reports(Path(committed).read_text(), Path(regenerated).read_text())
