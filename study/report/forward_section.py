"""The report's forward-dynamics answer and its subsection of "Beyond the paper" (a placeholder until the
forward-dynamics section is written: both functions return no lines)."""

from __future__ import annotations

from pathlib import Path


def answer(results: Path) -> list[str]:
    """Markdown lines for the top of "The answer in brief" (none yet)."""
    return []


def section(results: Path, figures: dict) -> list[str]:
    """Markdown lines of the forward-dynamics subsection, starting with a ``### `` heading (none yet)."""
    return []
