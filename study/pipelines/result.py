"""The one result object every pipeline returns (SciPy ``OptimizeResult`` style: named fields, never a
bare tuple), and its tidy-table form."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

#: Columns of the per-sample tidy table, in order (one row per sample and chain).
TIDY_COLUMNS = ("pipeline", "variant", "t", "chain", "theta", "omega", "alpha", "tau", "residual", "cond",
                "rank", "px", "py", "pz")


def variant_label(variant: dict[str, str]) -> str:
    """Canonical text of a resolved variant, keys sorted: ``"flarm=spin orientation=hybrid"``; ``"-"``
    for a pipeline without variant keys."""
    return " ".join(f"{k}={variant[k]}" for k in sorted(variant)) or "-"


@dataclass
class PipelineResult:
    """What a pipeline computed along one trajectory.

    Attributes
    ----------
    pipeline : str
    variant : dict
        Resolved variant (every key of the pipeline, defaults filled in).
    t : ndarray, shape (n,)
        Sample times (s).
    theta, omega : ndarray, shape (n, 3)
        Arm angles (rad, positive down) and rates (rad/s) of chains 1..3; NaN where not computed.
    alpha : ndarray, shape (n, 3), or None
        Arm angular accelerations d omega / dt (rad/s^2); None where the pipeline does not compute them.
    tau : ndarray, shape (n, 3), or None
        Actuator torque on arm i about its axis e_t (N m), positive in the sense that increases theta_i;
        None where the pipeline does not compute torques.
    platform : ndarray, shape (n, 3)
        Platform centre as realised by the pipeline (m).
    residual : ndarray, shape (n,)
        Largest constraint violation after the solve at each sample (m for position constraints).
    cond, rank : ndarray, shape (n,), or None
        Condition number and numerical rank of the solver's dependent Jacobian (None where the pipeline
        has none).
    status : str
        ``"ok"`` or a short word for what went wrong (``"singular"``, ``"inconsistent"``, ...).
    message : str
        One line for the user: empty when nothing is worth saying.
    setup_seconds, solve_seconds : float
        Wall time to build the model, and to run all samples (per-sample cost = solve_seconds / n).
    options : dict
        Solver tolerances and settings used (no hidden constants).
    extra : dict of ndarray
        Pipeline-specific per-sample series, first axis n (e.g. platform orientation-angle rates).
    """

    pipeline: str
    variant: dict
    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    platform: np.ndarray
    residual: np.ndarray
    cond: np.ndarray | None = None
    rank: np.ndarray | None = None
    alpha: np.ndarray | None = None
    tau: np.ndarray | None = None
    status: str = "ok"
    message: str = ""
    setup_seconds: float = 0.0
    solve_seconds: float = 0.0
    options: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def us_per_sample(self) -> float:
        return 1e6 * self.solve_seconds / max(self.n, 1)

    @property
    def variant_label(self) -> str:
        return variant_label(self.variant)

    def to_frame(self) -> pd.DataFrame:
        """Tidy table: one row per sample and chain, columns ``TIDY_COLUMNS`` (SI units)."""
        n = self.n
        chain = np.tile(np.arange(1, 4), n)
        rep = lambda a: np.repeat(np.asarray(a, dtype=float), 3)  # noqa: E731 (per-sample -> per row)
        empty = np.full(3 * n, np.nan)
        frame = pd.DataFrame({
            "pipeline": self.pipeline,
            "variant": self.variant_label,
            "t": rep(self.t),
            "chain": chain,
            "theta": self.theta.reshape(-1),
            "omega": self.omega.reshape(-1),
            "alpha": self.alpha.reshape(-1) if self.alpha is not None else empty,
            "tau": self.tau.reshape(-1) if self.tau is not None else empty,
            "residual": rep(self.residual),
            "cond": rep(self.cond) if self.cond is not None else empty,
            "rank": rep(self.rank) if self.rank is not None else empty,
            "px": rep(self.platform[:, 0]),
            "py": rep(self.platform[:, 1]),
            "pz": rep(self.platform[:, 2]),
        })
        frame["rank"] = frame["rank"].astype("Int64")
        return frame
