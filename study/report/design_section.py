"""The report's design and control answer (actuator selection, computed-torque control, the mass sweep) and
its subsection of "Beyond the paper" (a placeholder until the design section is written: both functions
return no lines)."""

from __future__ import annotations

from pathlib import Path


def answer(results: Path) -> list[str]:
    """Markdown lines for the top of "The answer in brief" (none yet)."""
    return []


def section(results: Path, figures: dict) -> list[str]:
    """Markdown lines of the design and control subsection, starting with a ``### `` heading (none yet)."""
    return []
