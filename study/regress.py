"""The CI regression of the deviation metrics against the committed baseline.

``delta-study regress`` reruns the reduced sweep (preset ``baseline``) and compares every metric of every
case and chain with ``results/baseline/metrics.csv``: a value drifts when
``|new - old| > atol + rtol |old|``. The tolerances are per pipeline (and variant) and per metric:

- The loop closure agrees with itself exactly; its tolerances (1e-12) only absorb roundoff.
- The simplified model in its exact formulations agrees with the closed form to its Newton tolerance
  (baseline: ~1e-11 rad, 2e-11 rad/s). Its tolerances sit a decade below the accuracy issue 3 demands
  (1e-9 rad, 1e-8 rad/s): a real loss of accuracy fails, while a different iteration path on another
  machine or BLAS build (changes of the order of the Newton tolerance) does not.
- The simplified model's diagnostic variants deviate on purpose; their deviations are deterministic
  outputs of a linear-algebra pipeline, so they must reproduce to a relative 1e-6 (SVD-based least
  squares on a rank-deficient system is stable to that, not to machine precision).
- Exudyn, with and without rods, converges its Newton iterations to a tolerance, not to roundoff: its
  errors (~1e-11 rad) may move with the iteration path, so atol is a decade below the issue 4 thresholds
  (1e-8 rad, 1e-6 rad/s). Its raw integrator rates (``velocity=raw``) carry an O(dt^2) error of order
  1e-6 rad/s that is deterministic: relative 1e-3.
- MuJoCo is a soft-constraint time stepper: errors move with the engine's contact/constraint solver
  details, so 5 % relative plus a small absolute floor.
- ``us_per_sample`` and ``setup_ms`` are never compared (timing is a benchmark's business).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

KEY_COLUMNS = ("pipeline", "variant", "plan", "elevation", "speed", "duration", "dt", "chain")
COMPARED = ("max_abs_theta_error", "max_abs_omega_error", "rms_omega_error", "rel_max_omega_error",
            "max_platform_error", "max_platform_angle", "max_residual")


@dataclass(frozen=True)
class Tolerance:
    atol: float
    rtol: float


def _exact(theta: float, omega: float, residual: float) -> dict[str, Tolerance]:
    return {"max_abs_theta_error": Tolerance(theta, 0.0), "max_abs_omega_error": Tolerance(omega, 0.0),
            "rms_omega_error": Tolerance(omega, 0.0), "rel_max_omega_error": Tolerance(omega, 0.0),
            "max_platform_error": Tolerance(theta, 0.0), "max_platform_angle": Tolerance(theta, 0.0),
            "max_residual": Tolerance(residual, 0.0)}


def _relative(rtol: float, atol: float) -> dict[str, Tolerance]:
    return {metric: Tolerance(atol, rtol) for metric in COMPARED}


def tolerances(pipeline: str, variant: str) -> dict[str, Tolerance]:
    """Per-metric tolerance of one pipeline and variant (see the module docstring for the reasons)."""
    if pipeline == "loop-closure":
        return _exact(1e-12, 1e-11, 1e-12)
    if pipeline == "simplified":
        exact = all(part in variant for part in ("flarm=spin", "position=newton")) and \
            "orientation=euler313" not in variant
        return _exact(1e-10, 1e-9, 1e-10) if exact else _relative(1e-6, 1e-10)
    if pipeline == "exudyn":
        # raw generalized-alpha rates carry an O(dt^2) error (~1e-6 rad/s): deterministic, so relative
        return _exact(1e-9, 1e-7, 1e-9) if "velocity=projected" in variant else _relative(1e-3, 1e-10)
    if pipeline == "mujoco":
        return _relative(5e-2, 1e-7)
    return _relative(1e-6, 1e-10)


@dataclass
class Comparison:
    """Outcome of comparing a rerun with the baseline."""

    drifted: pd.DataFrame  # one row per (case, chain, metric) that moved beyond its tolerance
    missing: pd.DataFrame  # baseline rows with no rerun row
    failed: pd.DataFrame  # rerun rows whose status is 'failed' or differs from the baseline's
    n_compared: int

    @property
    def ok(self) -> bool:
        return self.drifted.empty and self.missing.empty and self.failed.empty


def compare(new: pd.DataFrame, old: pd.DataFrame) -> Comparison:
    """Compare rerun metrics ``new`` with baseline ``old`` (both metrics.csv tables)."""
    keys = list(KEY_COLUMNS)
    merged = old.merge(new, on=keys, how="left", suffixes=("_old", "_new"), indicator=True)
    missing = merged[merged["_merge"] == "left_only"][keys]
    present = merged[merged["_merge"] == "both"]
    failed = present[(present["status_new"] == "failed") | (present["status_new"] != present["status_old"])]
    failed = failed[keys + ["status_old", "status_new", "message_new"]]
    rows = []
    for row in present.itertuples(index=False):
        row = row._asdict()
        tol = tolerances(row["pipeline"], row["variant"])
        for metric in COMPARED:
            a, b = row[f"{metric}_old"], row[f"{metric}_new"]
            if np.isnan(a) and np.isnan(b):
                continue
            t = tol[metric]
            if np.isnan(a) != np.isnan(b) or abs(b - a) > t.atol + t.rtol * abs(a):
                rows.append({**{k: row[k] for k in keys}, "metric": metric, "baseline": a, "now": b,
                             "allowed": t.atol + t.rtol * abs(a) if np.isfinite(a) else np.nan})
    drifted = pd.DataFrame(rows, columns=[*keys, "metric", "baseline", "now", "allowed"])
    return Comparison(drifted, missing, failed, len(present))


def format_report(comparison: Comparison) -> str:
    lines = [f"regression: {comparison.n_compared} case-chain rows compared; "
             f"{len(comparison.drifted)} metric values drifted, {len(comparison.missing)} rows missing, "
             f"{len(comparison.failed)} failed or changed status"]
    if not comparison.drifted.empty:
        lines.append(comparison.drifted.to_string(index=False, float_format=lambda x: f"{x:.3e}"))
    if not comparison.missing.empty:
        lines.append("missing:\n" + comparison.missing.to_string(index=False))
    if not comparison.failed.empty:
        lines.append("failed / status changed:\n" + comparison.failed.to_string(index=False))
    return "\n".join(lines)
