"""Per-chain deviation metrics of a pipeline result against the loop-closure reference.

All errors are pointwise over the samples of one case: ``d theta = theta - theta_ref`` (rad),
``d omega = omega - omega_ref`` (rad/s), and likewise for the accelerations alpha (rad/s^2) and the actuator
torques tau (N m) where both the pipeline and the reference compute them (NaN otherwise).
``rel_max_*_error`` divides the largest error by the chain's peak |reference| on that path, so that chains and
paths of different speed compare.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from study.pipelines.result import PipelineResult
from study.pipelines.spec import COMMON_METRICS, QUANTITY_METRICS

#: The compared metrics of each quantity (``study.pipelines.spec.QUANTITY_METRICS``) with the reference's peak after
#: the rates, accelerations and torques, then the metrics every pipeline has, and the path's condition.
METRIC_COLUMNS = (*QUANTITY_METRICS["theta"], *QUANTITY_METRICS["omega"], "peak_omega",
                  *QUANTITY_METRICS["alpha"], "peak_alpha", *QUANTITY_METRICS["tau"], "peak_tau",
                  *COMMON_METRICS, "max_path_cond")

#: Units of the per-chain metrics (written into every manifest).
METRIC_UNITS = {"max_abs_theta_error": "rad", "max_abs_omega_error": "rad/s", "rms_omega_error": "rad/s",
                "rel_max_omega_error": "1", "peak_omega": "rad/s", "max_abs_alpha_error": "rad/s^2",
                "rel_max_alpha_error": "1", "peak_alpha": "rad/s^2", "max_abs_tau_error": "N m",
                "rel_max_tau_error": "1", "peak_tau": "N m", "max_platform_error": "m",
                "max_platform_angle": "rad", "max_residual": "m (position constraints)",
                "max_path_cond": "1 (2-norm condition of L dtheta/dP along the path)"}


#: Sample times of a result and its reference must agree to this (s). Both are t_k = k dt computed the same
#: way from one trajectory; 1e-12 s admits rounding of k dt and nothing a different sampling could give.
TIME_MATCH_ATOL = 1e-12


def _error_columns(name: str, value, reference) -> dict:
    """max |d|, max |d| / peak |reference| and the peak per chain of one optional (n, 3) quantity."""
    if value is None or reference is None:
        nan = np.full(3, np.nan)
        return {f"max_abs_{name}_error": nan, f"rel_max_{name}_error": nan, f"peak_{name}": nan}
    error = np.max(np.abs(np.asarray(value) - np.asarray(reference)), axis=0)
    peak = np.max(np.abs(reference), axis=0)
    return {f"max_abs_{name}_error": error, f"rel_max_{name}_error": error / peak, f"peak_{name}": peak}


def chain_metrics(result: PipelineResult, reference: PipelineResult) -> pd.DataFrame:
    """One row per chain (1..3) with the columns ``METRIC_COLUMNS``.

    Parameters
    ----------
    result, reference : PipelineResult
        On the same trajectory (same sample times).
    """
    if result.n != reference.n or not np.allclose(result.t, reference.t, rtol=0, atol=TIME_MATCH_ATOL):
        raise ValueError("result and reference are not sampled at the same times")
    # np.max (not nanmax): a sample the pipeline did not compute (NaN) must not read as 'no error'.
    d_theta = np.abs(result.theta - reference.theta)
    d_omega = np.abs(result.omega - reference.omega)
    peak = np.max(np.abs(reference.omega), axis=0)
    platform_error = np.max(np.linalg.norm(result.platform - reference.platform, axis=1))
    # The platform should keep its orientation (paper section 9). Pipelines that report the platform's
    # orientation coordinates (all zero at home) give its largest |angle|; NaN where none is reported.
    angles = result.extra.get("platform_angles")
    platform_angle = float(np.max(np.abs(angles))) if angles is not None else np.nan
    residual = float(np.max(result.residual))  # NaN if any sample was not computed, as for theta/omega
    with np.errstate(invalid="ignore", divide="ignore"):
        frame = pd.DataFrame({
            "chain": np.arange(1, 4),
            "max_abs_theta_error": np.max(d_theta, axis=0),
            "max_abs_omega_error": np.max(d_omega, axis=0),
            "rms_omega_error": np.sqrt(np.mean(d_omega**2, axis=0)),
            "rel_max_omega_error": np.max(d_omega, axis=0) / peak,
            "peak_omega": peak,
            **_error_columns("alpha", result.alpha, reference.alpha),
            **_error_columns("tau", result.tau, reference.tau),
            "max_platform_error": platform_error,
            "max_platform_angle": platform_angle,
            "max_residual": residual,
            "max_path_cond": float(np.max(cond)) if (cond := result.extra.get("path_cond")) is not None else np.nan,
        })
    return frame.reindex(columns=["chain", *METRIC_COLUMNS])


def pair_metrics(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """Per-chain max |omega_a - omega_b| and |theta_a - theta_b| of two tidy sample tables of one path
    (columns t, chain, theta, omega): the paper's own comparison, simplified against the typical model."""
    merged = a.merge(b, on=["t", "chain"], suffixes=("_a", "_b"))
    merged["d_theta"] = (merged.theta_a - merged.theta_b).abs()
    merged["d_omega"] = (merged.omega_a - merged.omega_b).abs()
    return merged.groupby("chain").agg(max_abs_theta_difference=("d_theta", "max"),
                                       max_abs_omega_difference=("d_omega", "max")).reset_index()
