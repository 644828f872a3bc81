"""The CI regression of the deviation metrics against the committed baseline.

``delta-study regress`` reruns the reduced sweep (preset ``baseline``) and compares every compared metric of
every case and chain with ``results/baseline/metrics.csv``: a value drifts when
``|new - old| > atol + rtol |old|``. The tolerances are each pipeline's own, declared in its spec
(``PipelineSpec.tolerances``, with the reasons beside them); ``us_per_sample`` and ``setup_ms`` are never
compared (timing is a benchmark's business).

The baseline itself is checked first: every case of the preset present with each chain exactly once, and
every compared value that the pipeline computes finite. Rows that are new since the baseline fail the
regression as well as missing ones: the baseline is rewritten deliberately (``make baseline REASON=...``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from study.experiments.cases import CASE_KEY, N_CHAINS, row_variant, variant_columns
from study.pipelines import get_spec
from study.pipelines.spec import QUANTITY_METRICS, compared_metrics

#: A row of metrics.csv is identified by its case and chain.
KEY_COLUMNS = (*CASE_KEY, "chain")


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


#: The metrics that must be finite in every case that did not fail.
ALWAYS_FINITE = frozenset({m for q in ALWAYS_COMPUTED for m in QUANTITY_METRICS[q]}
                          | {"max_residual", "max_platform_error"})


def _may_be_nan(metric: str, row: pd.Series) -> bool:
    """NaN is a value only for a failed case, the platform angle a pipeline does not report, or a quantity
    the case does not compute (an infinite value is never one: it would make the tolerance infinite)."""
    return row["status"] == "failed" or metric not in ALWAYS_FINITE


def compare(new: pd.DataFrame, old: pd.DataFrame) -> Comparison:
    """Compare rerun metrics ``new`` with baseline ``old`` (both metrics.csv tables)."""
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
    v_cols = [c + "_new" for c in variant_columns(new.columns)]
    rows = []
    for _, row in present.iterrows():
        spec = get_spec(row["pipeline"])
        variant = row_variant(row, v_cols, suffix="_new")
        tolerance = spec.tolerances(spec.resolve(variant))
        for metric in compared_metrics(spec.quantities):
            if f"{metric}_old" not in row or f"{metric}_new" not in row:
                continue
            a, b = float(row[f"{metric}_old"]), float(row[f"{metric}_new"])
            if np.isnan(a) and np.isnan(b):
                continue
            allowed = tolerance[metric].allowed(a) if np.isfinite(a) else np.nan
            if np.isnan(a) != np.isnan(b) or not abs(b - a) <= allowed:
                rows.append({**{k: row[k] for k in keys}, "metric": metric, "baseline": a, "now": b,
                             "allowed": allowed})
    drifted = pd.DataFrame(rows, columns=[*keys, "metric", "baseline", "now", "allowed"])
    return Comparison(drifted, missing, added, failed, len(present), problems)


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
