"""Is the committed report what the code produces? Every number of the committed ``report/report.md``
against the regenerated one, line by line.

Two reports are compared as text with their numbers taken out: each line's *skeleton* (the line with every
number replaced by a placeholder) must match, and each number must agree within the tolerance of its kind:

- ``ROUNDOFF``: numbers below ``ROUNDOFF_BELOW`` in magnitude are solver or roundoff noise (errors of an
  exact pipeline, 1e-11 rad/s and less): they move with the BLAS build and the iteration path, so they only
  need to stay below the bound together (both under it);
- every other number is printed to three significant digits (``fmt``) or fewer: it must agree to
  ``RELATIVE`` (half a unit of the third digit plus the rounding of a value that crossed a digit boundary),
  or to one unit of its last printed digit when it is printed with fewer digits (``2.5e+02``, ``4.3``: a
  rounding-level change that crosses a rounding boundary moves that digit by one);
- numbers that come from a computation its pipeline's spec declares chaotic (the report writer lists
  those pipelines' labels in ``report.reproducibility.json`` beside ``report.md``; in a line, the numbers
  after such a label up to the next ``;``, or the whole table row the label heads) reproduce only in order
  of magnitude: they agree when ``|log10 |x| - log10 |y|| <= decades`` (the sidecar's);
- integers (counts of cases, paths, samples) must agree exactly.

Excluded, because they are not results of the study: the provenance section (dates, commits, package
versions, code fingerprints), every line that quotes a time (bench timings, us per sample, seconds) and
every row of a table whose header quotes one.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

#: Numbers as the report prints them: integers, decimals, scientific notation, with a sign.
#: A number may end a sentence ("at most 8.00e+01."): a full stop after it, not followed by a digit.
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d+|\d+\.(?!\s|$)|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w]|\.\w)")
ROUNDOFF_BELOW = 1e-8
RELATIVE = 1e-2
#: Lines that quote a time or a machine fact are not compared.
TIMING = re.compile(r"(us/sample|\bus\b|µs|seconds|\bs left\b|ratio|bench|x bare|cost|per simulated)",
                    re.IGNORECASE)
EXCLUDED_SECTIONS = ("## Provenance",)
#: The report writer's sidecar, beside report.md (``study.report.writer.write_reproducibility``).
SIDECAR_SUFFIX = ".reproducibility.json"


@dataclass(frozen=True)
class Stale:
    line: int
    committed: str
    regenerated: str
    why: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.why}: committed {self.committed!r}, now {self.regenerated!r}"


def _lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the comparable part of a report: a line that quotes a time is left out, and
    so is every row of a table whose header quotes one (a bench table's rows hold only numbers)."""
    out, skipping, timing_table, previous = [], False, False, ""
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("## "):
            skipping = line.strip() in EXCLUDED_SECTIONS
        if line.startswith("|"):
            if not previous.startswith("|"):  # a table's header row
                timing_table = bool(TIMING.search(line))
        else:
            timing_table = False
        previous = line
        if skipping or timing_table or TIMING.search(line):
            continue
        out.append((number, line))
    return out


def _last_digit(text: str) -> float:
    """One unit of the last printed digit of a decimal number's text (``2.5e+02`` -> 10, ``0.41`` -> 0.01)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _agree(a: str, b: str, chaotic: float | None = None) -> bool:
    """Do two printed numbers agree? ``chaotic``: the decades a chaotic number may move (None: not one)."""
    if re.fullmatch(r"[-+]?\d+", a) and re.fullmatch(r"[-+]?\d+", b):
        return int(a) == int(b)
    x, y = float(a), float(b)
    if not (math.isfinite(x) and math.isfinite(y)):
        return a == b
    if abs(x) < ROUNDOFF_BELOW and abs(y) < ROUNDOFF_BELOW:
        return True
    if chaotic is not None:
        floor = ROUNDOFF_BELOW
        return abs(math.log10(max(abs(x), floor)) - math.log10(max(abs(y), floor))) <= chaotic
    # (1 + 1e-9): the decimal unit itself, not its binary rounding (4.4 - 4.3 > 0.1 in floats)
    return abs(x - y) <= max(RELATIVE * max(abs(x), abs(y)), (1 + 1e-9) * max(_last_digit(a), _last_digit(b)))


def _chaotic_spans(line: str, labels: tuple[str, ...]) -> list[tuple[int, int]]:
    """Where the numbers of chaotic computations are in ``line``: after each label up to the next ``;``
    (or the end of the line), or the whole row of a table the label heads."""
    spans = []
    for label in labels:
        if line.startswith(f"| {label} |") or line.startswith(f"| `{label}` |"):
            return [(0, len(line))]
        for match in re.finditer(re.escape(label) + r"(?![\w=,])", line):
            end = line.find(";", match.end())
            spans.append((match.end(), len(line) if end < 0 else end))
    return spans


def compare_reports(committed: str, regenerated: str, chaotic_labels: tuple[str, ...] = (),
                    decades: float = 1.0) -> list[Stale]:
    """Every stale number (or line) of ``committed`` against ``regenerated``; empty when current.
    ``chaotic_labels``: the labels whose numbers reproduce in order of magnitude only (``decades``)."""
    old, new = _lines(committed), _lines(regenerated)
    stale = []
    if len(old) != len(new):
        stale.append(Stale(0, f"{len(old)} lines", f"{len(new)} lines", "the reports differ in length"))
    for (number, a), (_, b) in zip(old, new):
        if NUMBER.sub("#", a) != NUMBER.sub("#", b):
            stale.append(Stale(number, a[:120], b[:120], "the text differs"))
            continue
        spans = _chaotic_spans(b, chaotic_labels)
        for x, match in zip(NUMBER.findall(a), NUMBER.finditer(b)):
            chaotic = decades if any(lo <= match.start() < hi for lo, hi in spans) else None
            if not _agree(x, match.group(), chaotic):
                stale.append(Stale(number, x, match.group(),
                                   "a chaotic number differs in order of magnitude" if chaotic is not None
                                   else "a number differs"))
    return stale


def read_sidecar(report: Path) -> dict:
    """The writer's declaration beside ``report`` ({} when there is none: every number by value)."""
    path = Path(report).with_name(Path(report).stem + SIDECAR_SUFFIX)
    if not path.exists():
        return {}
    from study.io import read_bounded_text

    return json.loads(read_bounded_text(path, "report sidecar", 1 << 20))


def check_files(committed: Path, regenerated: Path) -> list[Stale]:
    """The committed report against the regenerated one, under the regenerated report's sidecar (the
    declaration of the code that wrote it)."""
    sidecar = read_sidecar(regenerated)
    return compare_reports(Path(committed).read_text(), Path(regenerated).read_text(),
                           tuple(sidecar.get("chaotic_labels", ())), float(sidecar.get("decades", 1.0)))
