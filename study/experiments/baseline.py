"""The committed baseline of the CI regression (``results/baseline/``): the reduced sweep (preset
``baseline``) rerun and compared with it (``regress``), or written over it deliberately, with a reason
(``rewrite``)."""

from __future__ import annotations

import json
from pathlib import Path

from study.delta.robot import Robot
from study.errors import StudyError
from study.experiments import regress as rg
from study.experiments.cases import N_CHAINS
from study.experiments.design import preset_cases
from study.experiments.sweep import SweepResult, sweep
from study.io import read_metrics, write_csv, write_json
from study.paths import BASELINE, ResultsDir, SweepDir


def baseline_sweep(robot: Robot, out: str | Path, jobs: int = 1) -> SweepResult:
    """The reduced sweep of the regression (preset ``baseline``), run or taken from its cache."""
    return sweep(preset_cases("baseline", [robot.name]), robot, out, jobs=jobs, options={"preset": "baseline"})


def regress(robot: Robot, baseline: SweepDir = BASELINE, out: str | Path | None = None,
            jobs: int = 1) -> "rg.Comparison":
    """Rerun the reduced sweep into ``out`` (default ``results/regress``) and compare it with ``baseline``."""
    try:
        old = read_metrics(baseline.metrics)
    except FileNotFoundError:
        raise StudyError(f"no baseline at {baseline.metrics}; create one with 'make baseline'") from None
    except (ValueError, KeyError) as exc:
        raise StudyError(f"the baseline {baseline.metrics} is unreadable: {str(exc).splitlines()[0]}") from None
    result = baseline_sweep(robot, out or ResultsDir().regress.root, jobs)
    return rg.compare(read_metrics(SweepDir(result.out_dir).metrics), old)


def rewrite(robot: Robot, reason: str, jobs: int = 1, baseline: SweepDir = BASELINE) -> int:
    """Rerun the reduced sweep and write it over ``baseline`` with ``reason`` in its manifest; refused (one
    line) without a reason or when a case failed. Returns the rows written."""
    if not reason.strip():
        raise StudyError("--reason must say why the baseline changes")
    regress_dir = ResultsDir().regress
    result = baseline_sweep(robot, regress_dir.root, jobs)
    failed = result.metrics[result.metrics.status == "failed"]
    if not failed.empty:
        raise StudyError(f"{len(failed) // N_CHAINS} baseline cases failed; a baseline must not record failures "
                         f"(first: {failed.iloc[0].message})")
    manifest = json.loads(regress_dir.manifest.read_text())
    manifest["reason"] = reason
    columns = [c for c in result.metrics.columns if c != "case"]
    write_csv(result.metrics[columns], baseline.metrics)
    write_json(manifest, baseline.manifest)
    return len(result.metrics)
