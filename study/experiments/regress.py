"""The CI regression of the deviation metrics against the committed baseline.

``delta-study regress`` reruns the reduced sweep (preset ``baseline``) and compares every compared metric of
every case and chain with ``results/baseline/metrics.csv``. The rule is portable by construction: each
metric may move by what its computation can reproduce, declared in its pipeline's spec
(``PipelineSpec.tolerances``, one ``study.pipelines.spec.Tolerance`` per metric, with the reasons beside them) and
measured when the baseline was written:

- ``VALUE`` and ``SOLVER`` metrics drift when ``|new - old| > atol + rtol |old| + SPREAD_MULTIPLE x
  spread``. ``spread`` is ``results/baseline/spread.csv``: per case, chain and metric, the largest
  ``|value - baseline|`` of the same preset rerun under rounding-level perturbations (``PERTURBATIONS``:
  another OpenBLAS kernel, ``OPENBLAS_CORETYPE=Prescott``), measured by ``make baseline``. A ``SOLVER``
  metric sits at a solver's stopping tolerance (Exudyn's raw rates): its ``atol`` is that tolerance moved
  to the metric's units, derived in the spec from the pipeline's own Options, per case; two runs may
  differ by twice it (``SOLVER_RUNS``: each stopped within it of the same root).
- ``CHAOTIC`` metrics (a diverging diagnostic, declared so per variant in its spec) are compared by status
  and order of magnitude only: ``|log10 |new| - log10 |old|| <= decades + SPREAD_MULTIPLE x spread``, the
  spread then measured in decades.

``us_per_sample`` and ``setup_ms`` are never compared (timing is a benchmark's business). A real change
of code still fails: the spread of a deterministic exact pipeline is zero or roundoff, far below a change
of its numerics.

The baseline itself is checked first: a regular file of bounded size, every compared metric present as a
column and numeric, every case of the preset present with each chain exactly once, and every compared
value that the pipeline computes finite. Rows that are new since the baseline fail the regression as well
as missing ones: the baseline is rewritten deliberately (``make baseline REASON=...``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from study.experiments.cases import CASE_KEY, N_CHAINS, row_variant, variant_columns
from study.errors import ParameterError
from study.pipelines import get_spec
from study.pipelines.spec import CHAOTIC, QUANTITY_METRICS, SOLVER, Tolerance, compared_metrics

#: A row of metrics.csv is identified by its case and chain.
KEY_COLUMNS = (*CASE_KEY, "chain")

#: The allowed drift is the declared tolerance plus this multiple of the spread measured under the
#: perturbations: another CPU is another set of kernels, whose roundoff moves an iteration path like the
#: measured kernel does; a decade above the measured spread covers it without hiding a change of code.
SPREAD_MULTIPLE = 10.0

#: A SOLVER metric is compared between two runs that each stopped somewhere within the solver's tolerance
#: of the same root: they may differ by twice the tolerance (Exudyn's raw rates moved 2.95e-7 rad/s under
#: OpenBLAS's Prescott kernel on one case of the report's grid, beside a one-run bound of 2.3e-7).
SOLVER_RUNS = 2.0

#: The rounding-level perturbations ``make baseline`` reruns the preset under (environment variables of
#: a separate process: OpenBLAS picks its kernels when it loads).
PERTURBATIONS = ({"OPENBLAS_CORETYPE": "Prescott"},)

#: The measured spread, next to the baseline's metrics.csv.
SPREAD_FILE = "spread.csv"

#: A baseline table larger than this is not one (the committed one is ~0.3 MB).
TABLE_MAX_BYTES = 64 * 2**20


@dataclass
class Comparison:
    """Outcome of comparing a rerun with the baseline."""

    drifted: pd.DataFrame  # one row per (case, chain, metric) that moved beyond its tolerance
    missing: pd.DataFrame  # baseline rows with no rerun row
    new: pd.DataFrame  # rerun rows the baseline does not have
    failed: pd.DataFrame  # rerun rows whose status is 'failed' or differs from the baseline's
    n_compared: int
    baseline_problems: list[str]

    @property
    def ok(self) -> bool:
        return (self.drifted.empty and self.missing.empty and self.new.empty and self.failed.empty
                and not self.baseline_problems and self.n_compared > 0)


def check_baseline(old: pd.DataFrame, expected: pd.DataFrame | None = None) -> list[str]:
    """What is wrong with a baseline table: missing columns, cases of ``expected`` (a rerun's metrics)
    absent, a chain not present exactly once, a compared value that is not finite."""
    problems = []
    needed = set(KEY_COLUMNS) | {"label", "status"}
    if not needed <= set(old.columns):
        return [f"the baseline lacks columns {sorted(needed - set(old.columns))}"]
    if old.empty:
        return ["the baseline has no rows"]
    needed_metrics = {m for name in old["pipeline"].unique() for m in compared_metrics(get_spec(name).quantities)}
    absent = sorted(needed_metrics - set(old.columns))
    if absent:
        return [f"the baseline lacks the compared metric columns {absent}"]
    counts = old.groupby(list(CASE_KEY), dropna=False).chain.agg(list)
    for key, chains in counts.items():
        if sorted(chains) != list(range(1, N_CHAINS + 1)):
            problems.append(f"case {key}: chains {sorted(chains)}, expected each of 1..{N_CHAINS} once")
    if expected is not None:
        have = set(map(tuple, old[list(CASE_KEY)].astype(str).to_numpy()))
        want = set(map(tuple, expected[list(CASE_KEY)].astype(str).to_numpy()))
        for key in sorted(want - have)[:5]:
            problems.append(f"the baseline lacks case {key}")
    for _, row in old.iterrows():
        spec = get_spec(row["pipeline"])
        for metric in compared_metrics(spec.quantities):
            value = row.get(metric, np.nan)
            if metric in old.columns and (np.isinf(value) or (np.isnan(value) and not _may_be_nan(metric, row))):
                problems.append(f"{row['label']} {row['path']} chain {row['chain']}: {metric} = {value} is not finite")
    return problems[:20]


#: Quantities every pipeline computes on every case; the others (alpha, tau) may be absent for a variant or
#: a robot without a mass model (NaN in both tables: not computed, skipped), never infinite.
ALWAYS_COMPUTED = ("theta", "omega")


#: Every metric some pipeline compares.
_ALL_COMPARED = compared_metrics(tuple(QUANTITY_METRICS))

#: The metrics that must be finite in every case that did not fail.
ALWAYS_FINITE = frozenset({m for q in ALWAYS_COMPUTED for m in QUANTITY_METRICS[q]}
                          | {"max_residual", "max_platform_error"})


def _may_be_nan(metric: str, row: pd.Series) -> bool:
    """NaN is a value only for a failed case, the platform angle a pipeline does not report, or a quantity
    the case does not compute (an infinite value is never one: it would make the tolerance infinite)."""
    return row["status"] == "failed" or metric not in ALWAYS_FINITE


def read_table(path, what: str) -> pd.DataFrame:
    """A metrics-like table (``what``: "baseline", "baseline spread") read from ``path``: a regular file
    of at most ``TABLE_MAX_BYTES`` (a FIFO or a device is refused, not waited on or read without end),
    every metric column numeric; a one-line ParameterError naming the file and the cell otherwise."""
    from study.io import read_bounded_text, read_metrics

    read_bounded_text(path, what, TABLE_MAX_BYTES)  # refuses what is not a bounded regular UTF-8 file
    try:
        table = read_metrics(path)
    except (ValueError, KeyError, pd.errors.ParserError) as exc:
        raise ParameterError(f"the {what} {path} is unreadable: {str(exc).splitlines()[0]}") from None
    for metric in (c for c in table.columns if c in _ALL_COMPARED):
        values = pd.to_numeric(table[metric], errors="coerce")
        bad = values.isna() & table[metric].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise ParameterError(f"the {what} {path}: {metric} = {str(table[metric].iloc[row])[:40]!r} on data row "
                                 f"{row + 1} is not a number")
        table[metric] = values.astype(float)
    return table


def tolerances_of(row: pd.Series, v_cols: list[str], suffix: str = "") -> dict[str, Tolerance]:
    spec = get_spec(row["pipeline"])
    return dict(spec.tolerances(spec.resolve(row_variant(row, v_cols, suffix))))


def _decades(a: float, b: float, floor: float) -> float:
    """|log10 |b| - log10 |a||, values at or below ``floor`` taken as ``floor``."""
    return abs(np.log10(max(abs(b), floor)) - np.log10(max(abs(a), floor)))


def measure_spread(reference: pd.DataFrame, perturbed: list[pd.DataFrame]) -> pd.DataFrame:
    """Per case, chain and compared metric, how far the perturbed reruns moved from ``reference``: the
    largest ``|value - reference|``, in decades for a CHAOTIC metric. A value computed in one run and not
    in another is a ValueError (the computation does not even reproduce what it returns)."""
    keys = list(KEY_COLUMNS)
    v_cols = variant_columns(reference.columns)
    ref = reference.copy()
    ref[keys] = ref[keys].astype(str)
    out = ref[keys].copy()
    metrics = [m for m in _ALL_COMPARED if m in ref.columns]
    for m in metrics:
        out[m] = 0.0
    for other in perturbed:
        o = other.copy()
        o[keys] = o[keys].astype(str)
        o = o.set_index(keys)
        for i, row in ref.iterrows():
            key = tuple(row[k] for k in keys)
            if key not in o.index:
                raise ValueError(f"the perturbed rerun lacks {row['label']} {row['path']} chain {row['chain']}")
            twin = o.loc[key]
            tolerance = tolerances_of(row, v_cols)
            for m in metrics:
                if m not in tolerance:
                    out.loc[i, m] = np.nan
                    continue
                a, b = float(row[m]), float(twin[m])
                if np.isnan(a) and np.isnan(b):
                    out.loc[i, m] = np.nan
                    continue
                if np.isnan(a) != np.isnan(b):
                    raise ValueError(f"{row['label']} {row['path']} chain {row['chain']}: {m} is {a} in one run, "
                                     f"{b} in another")
                moved = (_decades(a, b, tolerance[m].atol) if tolerance[m].kind == CHAOTIC else abs(b - a))
                out.loc[i, m] = max(out.loc[i, m], moved)
    return out


def compare(new: pd.DataFrame, old: pd.DataFrame, spread: pd.DataFrame | None = None) -> Comparison:
    """Compare rerun metrics ``new`` with baseline ``old`` (both metrics.csv tables); ``spread`` is the
    baseline's measured spread (``measure_spread``; None: none measured, the declared tolerances alone)."""
    keys = list(KEY_COLUMNS)
    problems = check_baseline(old, new)
    new_k, old_k = new.copy(), old.copy()
    for frame in (new_k, old_k):  # keys compared as text: floats of the same label print the same
        frame[keys] = frame[keys].astype(str)
    merged = old_k.merge(new_k, on=keys, how="outer", suffixes=("_old", "_new"), indicator=True)
    missing = merged[merged["_merge"] == "left_only"][keys]
    added = merged[merged["_merge"] == "right_only"][keys]
    present = merged[merged["_merge"] == "both"]
    failed = present[(present["status_new"] == "failed") | (present["status_new"] != present["status_old"])]
    failed = failed[keys + ["status_old", "status_new", "message_new"]]
    spreads = None
    if spread is not None:
        spreads = spread.copy()
        spreads[keys] = spreads[keys].astype(str)
        spreads = spreads.set_index(keys)
    v_cols = [c + "_new" for c in variant_columns(new.columns)]
    rows = []
    for _, row in present.iterrows():
        spec = get_spec(row["pipeline"])
        tolerance = tolerances_of(row, v_cols, "_new")
        key = tuple(row[k] for k in keys)
        if spreads is not None and key not in spreads.index:
            problems.append(f"the baseline spread lacks {row['label_old']} {row['path']} chain {row['chain']}")
        case = {c[:-len("_old")]: row[c] for c in row.index if c.endswith("_old")}  # the baseline's values
        case.update({k: row[k] for k in keys})
        for metric in compared_metrics(spec.quantities):
            if f"{metric}_old" not in row or f"{metric}_new" not in row:
                continue  # a column absent from the baseline is a baseline problem (check_baseline)
            a, b = float(row[f"{metric}_old"]), float(row[f"{metric}_new"])
            if np.isnan(a) and np.isnan(b):
                continue
            measured = 0.0
            if spreads is not None and key in spreads.index and metric in spreads.columns:
                measured = float(spreads.loc[key, metric])
                measured = 0.0 if np.isnan(measured) else measured
            t = tolerance[metric]
            if t.kind == CHAOTIC:
                allowed = t.decades + SPREAD_MULTIPLE * measured
                moved = _decades(a, b, t.atol) if np.isfinite(a) and np.isfinite(b) else np.inf
            else:
                allowed = (SOLVER_RUNS * t.allowed(a, case) if t.kind == SOLVER else t.allowed(a, case))
                allowed = allowed + SPREAD_MULTIPLE * measured if np.isfinite(a) else np.nan
                moved = abs(b - a)
            if np.isnan(a) != np.isnan(b) or not moved <= allowed:
                rows.append({**{k: row[k] for k in keys}, "metric": metric, "kind": t.kind, "baseline": a,
                             "now": b, "allowed": allowed})
    drifted = pd.DataFrame(rows, columns=[*keys, "metric", "kind", "baseline", "now", "allowed"])
    return Comparison(drifted, missing, added, failed, len(present), problems[:20])


def format_report(comparison: Comparison) -> str:
    lines = [f"regression: {comparison.n_compared} case-chain rows compared; "
             f"{len(comparison.drifted)} metric values drifted, {len(comparison.missing)} rows missing, "
             f"{len(comparison.new)} rows new, {len(comparison.failed)} failed or changed status"
             + (f", {len(comparison.baseline_problems)} problems with the baseline" if comparison.baseline_problems
                else "")]
    if comparison.n_compared == 0:
        lines.append("nothing was compared: the baseline and the rerun share no row")
    for problem in comparison.baseline_problems:
        lines.append(f"baseline: {problem}")
    if not comparison.drifted.empty:
        lines.append(comparison.drifted.drop(columns=["robot", "pipeline", "variant", "payload"])
                     .to_string(index=False, float_format=lambda x: f"{x:.3e}"))
    if not comparison.missing.empty:
        lines.append("missing:\n" + comparison.missing.to_string(index=False))
    if not comparison.new.empty:
        lines.append("new since the baseline (rewrite it with make baseline REASON=...):\n"
                     + comparison.new.to_string(index=False))
    if not comparison.failed.empty:
        lines.append("failed / status changed:\n" + comparison.failed.to_string(index=False))
    return "\n".join(lines)
