"""One module per report figure, named after it. Each ``make(results, out)`` reads only what earlier
steps wrote under ``results/`` and writes PNG and SVG into ``out`` (``report/figures/``), returning a
``Figure`` record (paths and the numbers its caption quotes)."""

from __future__ import annotations

import importlib
from pathlib import Path

FIGURES = ("fig1_robot", "fig2_arm_rates", "fig3_platform_rates", "fig4_sparsity", "fig5_deviation",
           "fig6_cost", "fig7_convergence", "fig8_elevations")


def make_all(results: Path, out: Path) -> dict:
    """Every figure whose inputs exist; a figure whose inputs are missing is reported, not faked."""
    made = {}
    for name in FIGURES:
        module = importlib.import_module(f"study.figures.{name}")
        try:
            made[name] = module.make(Path(results), Path(out))
        except FileNotFoundError as exc:
            made[name] = {"missing": str(exc)}
    return made
