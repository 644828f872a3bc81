"""One module per report figure, named after it. Each module has ``make(results, out) -> dict``, which reads
only what earlier steps wrote under ``results/`` and writes PNG and SVG into ``out`` (``report/figures/``),
returning the figure's paths and the numbers it shows; ``caption(data) -> str``, what to see in one to three
sentences; and ``table(data) -> list[dict]``, the numbers per pipeline-variant (one dict a row, column name
with its unit -> value), which the report renders under the figure (``table_markdown``). The report
assembles them in the order of ``FIGURES`` (the growth of the bench, Figure 19, beside Figure 6's bench table).
A module's data may carry ``paragraph``, lines the report puts under the figure's table."""

from __future__ import annotations

import importlib
from pathlib import Path

FIGURES = ("fig1_robot", "fig2_arm_rates", "fig3_platform_rates", "fig4_sparsity", "fig5_deviation",
           "fig6_cost", "fig19_growth", "fig7_convergence", "fig8_elevations", "fig9_workspace", "fig10_cycle_kinematics",
           "fig11_alpha_deviation", "fig12_cycle_torques", "fig13_torque_errors", "fig14_deviation_map",
           "anim_cycle",
           # the design and control study (results/design: delta-study design)
           "fig15_mass_sensitivity", "fig16_tracking",
           # the forward-dynamics study (results/forward: delta-study forward)
           "fig17_forward_cycle", "fig18_forward_convergence")


#: The figures that take longest to draw (CPU seconds measured on the report's results on this 2-core
#: machine: anim_cycle 4.0, fig9_workspace 3.0, fig2_arm_rates 2.4 of 24.6 for all), handed to the workers
#: first; an order only, the figures and the report do not depend on it.
DRAW_FIRST = ("anim_cycle", "fig9_workspace", "fig2_arm_rates")


def _make_one(name: str, results: Path, out: Path) -> dict:
    """One figure (``make_all``'s unit of work, run in this process or in a worker)."""
    module = importlib.import_module(f"study.report.figures.{name}")
    try:
        data = module.make(Path(results), Path(out))
    except FileNotFoundError as exc:
        return {"missing": str(exc)}
    return {**data, "caption": module.caption(data), "table": module.table(data)}


def make_all(results: Path, out: Path, jobs: int = 1) -> dict:
    """Every figure whose inputs exist, with its caption; a figure whose inputs are missing is reported
    (``{"missing": why}``), not faked.

    ``jobs`` > 1 draws the figures in that many worker processes (``study.experiments.workers``; each
    figure is independent: it reads ``results/`` and writes its own files; drawing is most of the report's
    time). The result, and every file written, is the same as with ``jobs`` = 1, in the order of
    ``FIGURES``.
    """
    from study.experiments.workers import check_jobs, run_ordered
    if check_jobs(jobs) == 1:
        return {name: _make_one(name, results, out) for name in FIGURES}
    # the longest first (list scheduling: the last figure to start is then a short one), then FIGURES order
    order = [*(n for n in DRAW_FIRST if n in FIGURES), *(n for n in FIGURES if n not in DRAW_FIRST)]
    made = dict(zip(order, run_ordered([(_make_one, (name, Path(results), Path(out))) for name in order], jobs)))
    return {name: made[name] for name in FIGURES}


def _cell(value) -> str:
    if isinstance(value, bool) or value is None:
        return "n/a" if value is None else str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        from study.report.figures.common import fmt
        return fmt(value)
    return str(value).replace("|", "\\|")


def table_markdown(rows) -> list[str]:
    """A figure's table (a list of dicts, or a DataFrame) as Markdown lines and a blank line after it; no
    lines for no rows. Columns are the union of the rows' keys in order of first appearance; floats in
    three significant digits."""
    if hasattr(rows, "to_dict"):  # a DataFrame
        rows = rows.to_dict("records")
    rows = list(rows or [])
    if not rows:
        return []
    columns = list(dict.fromkeys(key for row in rows for key in row))
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return [*lines, ""]
