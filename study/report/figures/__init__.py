"""One module per report figure, named after it. Each module has ``make(results, out) -> dict``, which reads
only what earlier steps wrote under ``results/`` and writes PNG and SVG into ``out`` (``report/figures/``),
returning the figure's paths and the numbers it shows; and ``caption(data) -> str``, its caption from those
numbers. The report assembles them in the order of ``FIGURES``."""

from __future__ import annotations

import importlib
from pathlib import Path

FIGURES = ("fig1_robot", "fig2_arm_rates", "fig3_platform_rates", "fig4_sparsity", "fig5_deviation",
           "fig6_cost", "fig7_convergence", "fig8_elevations", "fig9_workspace", "fig10_cycle_kinematics",
           "fig11_alpha_deviation", "fig12_cycle_torques", "fig13_torque_errors", "fig14_deviation_map",
           "anim_cycle", "fig17_forward_cycle", "fig18_forward_convergence")


def make_all(results: Path, out: Path) -> dict:
    """Every figure whose inputs exist, with its caption; a figure whose inputs are missing is reported
    (``{"missing": why}``), not faked."""
    made = {}
    for name in FIGURES:
        module = importlib.import_module(f"study.report.figures.{name}")
        try:
            data = module.make(Path(results), Path(out))
        except FileNotFoundError as exc:
            made[name] = {"missing": str(exc)}
            continue
        made[name] = {**data, "caption": module.caption(data)}
    return made
