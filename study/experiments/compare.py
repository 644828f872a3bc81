"""The one place a pipeline meets the reference: run both on one path, keep the failure, build the columns.

``compare(robot, path, pipeline, variant)`` runs the loop closure (``REFERENCE``) and the pipeline on the
same trajectory and returns a ``Comparison`` (SciPy result style: named fields, never a tuple): both
results, the per-chain metrics (``study.experiments.metrics.chain_metrics``), the pipeline's status and
message, or the recorded failure. Every module that compares (the sweep's cases, the paper path, the
convergence tables, the deviation maps, ``delta-study table``, ``study.validate``) calls it, so the
failure message, the run columns and the reference columns (``theta_ref`` ...) are built here only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import StudyError
from study.experiments.cases import N_CHAINS
from study.experiments.metrics import METRIC_COLUMNS, chain_metrics
from study.pipelines import REFERENCE, run_pipeline
from study.pipelines.result import PipelineResult

#: The run's own columns of a metrics row, after ``METRIC_COLUMNS``.
RUN_COLUMNS = ("us_per_sample", "setup_ms", "status", "message")
#: The quantities compared sample by sample; ``<name>_ref`` is the reference's beside the pipeline's.
REFERENCE_QUANTITIES = ("theta", "omega", "alpha", "tau")
#: Status of a comparison whose pipeline (or reference, or path) raised instead of returning a result.
FAILED = "failed"


def failure_message(exc: BaseException) -> str:
    """One line for a recorded failure: the first line of a ``StudyError`` (the user's to fix, already
    worded for them), the exception's class before it otherwise (an engine's or a bug's)."""
    text = str(exc)
    message = text.splitlines()[0] if text else type(exc).__name__
    return message if isinstance(exc, StudyError) else f"{type(exc).__name__}: {message}"


@dataclass
class Comparison:
    """One pipeline against the reference on one path.

    Attributes
    ----------
    pipeline : str
        The pipeline's name.
    result, reference : PipelineResult or None
        The pipeline's run and the reference's on the same trajectory; None where it failed.
    metrics : pandas.DataFrame or None
        One row per chain (``chain``, then ``METRIC_COLUMNS``); None where a run failed.
    status, message : str
        The pipeline's own (``result.status``, ``result.message``), or ``"failed"`` and the one-line
        ``failure_message`` of what was raised.
    error : Exception or None
        What was raised, for callers that sort failures by kind (e.g. an ``UnreachableError``).
    """

    pipeline: str
    result: PipelineResult | None
    reference: PipelineResult | None
    metrics: pd.DataFrame | None
    status: str
    message: str
    error: BaseException | None = None

    @property
    def failed(self) -> bool:
        return self.error is not None

    def metric_rows(self, labels: Mapping | None = None) -> pd.DataFrame:
        """Per-chain rows: ``labels`` (the caller's identity columns), ``chain``, ``METRIC_COLUMNS`` and
        ``RUN_COLUMNS``; a failure gives NaN metrics with its status and message."""
        labels = dict(labels or {})
        columns = [*labels, "chain", *METRIC_COLUMNS, *RUN_COLUMNS]
        if self.failed:
            frame = pd.DataFrame([{**labels, "chain": chain, "status": self.status, "message": self.message}
                                  for chain in range(1, N_CHAINS + 1)])
            return frame.reindex(columns=columns)
        extra = {"us_per_sample": self.result.us_per_sample, "setup_ms": 1e3 * self.result.setup_seconds,
                 "status": self.status, "message": self.message, **labels}
        # one concatenation: a column set one at a time cost ~0.3 ms each, ~8 ms a case with the labels
        added = pd.DataFrame({k: [v] * len(self.metrics) for k, v in extra.items()}, index=self.metrics.index)
        frame = pd.concat([self.metrics.drop(columns=[c for c in extra if c in self.metrics]), added], axis=1)
        return frame.reindex(columns=columns)

    def samples(self) -> pd.DataFrame:
        """The pipeline's tidy per-sample table (``PipelineResult.to_frame``) with the reference's
        ``<quantity>_ref`` beside each compared quantity (NaN where the reference has none)."""
        frame = self.result.to_frame()
        for name in REFERENCE_QUANTITIES:
            ref = getattr(self.reference, name)
            frame[f"{name}_ref"] = ref.reshape(-1) if ref is not None else np.nan
        return frame


def reference_run(robot: Robot, trajectory: Trajectory) -> PipelineResult:
    """The reference on one trajectory (to share among several comparisons on it)."""
    return run_pipeline(REFERENCE, robot, trajectory)


def compare(robot: Robot, path, pipeline: str, variant: Mapping[str, str] | None = None, *, options=None,
            reference: PipelineResult | None = None, record: bool = True) -> Comparison:
    """Run ``pipeline`` (with ``variant`` overrides and its ``options`` object) and the reference on one
    path and compare them per chain.

    Parameters
    ----------
    robot : Robot
    path : Trajectory or an object with ``trajectory(robot)`` (a ``PathSpec``, a ``Case``)
        Sampled inside the recorded part: a path that cannot be sampled is a failure of the comparison.
    pipeline : str
        A registered pipeline name.
    variant : mapping, optional
        Variant overrides (the pipeline's defaults fill the rest).
    options : object, optional
        The pipeline's options object; None for its defaults.
    reference : PipelineResult, optional
        The reference already run on this trajectory (``reference_run``), shared by several comparisons;
        None runs it here, first.
    record : bool
        True: any exception becomes a ``"failed"`` comparison (a sweep, a table goes on). False: it
        propagates (the library's ``validate``, a command that must stop).
    """
    try:
        trajectory = path if isinstance(path, Trajectory) else path.trajectory(robot)
        if reference is None:
            reference = reference_run(robot, trajectory)
        result = run_pipeline(pipeline, robot, trajectory, dict(variant or {}), options)
        metrics = chain_metrics(result, reference)
    except Exception as exc:  # recorded: the caller's table goes on
        if not record:
            raise
        return Comparison(pipeline, None, None, None, FAILED, failure_message(exc), exc)
    return Comparison(pipeline, result, reference, metrics, result.status, result.message)
