"""The committed baseline of the CI regression (``results/baseline/``): the reduced sweep (preset
``baseline``) rerun and compared with it (``regress``), or written over it deliberately, with a reason
(``rewrite``), together with the spread of its values under rounding-level perturbations
(``regress.PERTURBATIONS``: another OpenBLAS kernel), measured by rerunning the preset in a separate
process under each."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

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


def regress_folder() -> Path:
    """``results/regress``, or ``results/regress-<kernel>`` under ``OPENBLAS_CORETYPE``: the case cache does
    not know the BLAS kernel, so a rerun under another one must not take this one's cases."""
    default = ResultsDir().regress.root
    kernel = re.sub(r"[^A-Za-z0-9_]+", "_", os.environ.get("OPENBLAS_CORETYPE", "").strip())
    return default.with_name(f"{default.name}-{kernel.lower()}") if kernel else default


def regress(robot: Robot, baseline: SweepDir = BASELINE, out: str | Path | None = None,
            jobs: int = 1) -> tuple["rg.Comparison", bool]:
    """Rerun the reduced sweep into ``out`` (default ``regress_folder()``) and compare it with ``baseline``
    and its measured spread. Returns the comparison and whether a spread file was there (without one,
    the declared tolerances alone)."""
    if not os.path.lexists(baseline.metrics):
        raise StudyError(f"no baseline at {baseline.metrics}; create one with 'make baseline'")
    old = rg.read_table(baseline.metrics, "baseline")
    spread_path = baseline.root / rg.SPREAD_FILE
    spread = rg.read_table(spread_path, "baseline spread") if os.path.lexists(spread_path) else None
    result = baseline_sweep(robot, out or regress_folder(), jobs)
    return rg.compare(read_metrics(SweepDir(result.out_dir).metrics), old, spread), spread is not None


def _perturbed_sweep(robot_arg: str | None, environment: dict[str, str], out: str, jobs: int) -> pd.DataFrame:
    """The baseline preset rerun in a separate process under ``environment`` (OpenBLAS reads
    OPENBLAS_CORETYPE when it loads), into the fresh folder ``out``; its metrics table."""
    command = [sys.executable, "-m", "study", "sweep", "--preset", "baseline", "--out", out,
               "--jobs", str(jobs)] + (["--robot", robot_arg] if robot_arg else [])
    done = subprocess.run(command, env={**os.environ, **environment}, capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise StudyError(f"the baseline rerun under {environment} failed: {last}")
    return read_metrics(SweepDir(out).metrics)


def rewrite(robot: Robot, reason: str, jobs: int = 1, baseline: SweepDir = BASELINE,
            robot_arg: str | None = None) -> int:
    """Rerun the reduced sweep afresh and write it over ``baseline`` with ``reason`` in its manifest, and
    beside it the spread measured by rerunning it under each of ``regress.PERTURBATIONS`` (``robot_arg``:
    the ``--robot`` the reruns are given). Refused (one line) without a reason, when a case failed, or when
    a rerun does not even compute the same values. Returns the rows written."""
    if not reason.strip():
        raise StudyError("--reason must say why the baseline changes")
    work = tempfile.mkdtemp(prefix="delta-study-baseline-")
    try:
        # the reference is computed afresh (a cached rerun may come from another kernel), then the preset
        # again under each perturbation, each in its own process and folder
        result = baseline_sweep(robot, os.path.join(work, "reference"), jobs)
        reference = read_metrics(SweepDir(result.out_dir).metrics)
        failed = reference[reference.status == "failed"]
        if not failed.empty:
            raise StudyError(f"{len(failed) // N_CHAINS} baseline cases failed; a baseline must not record "
                             f"failures (first: {failed.iloc[0].message})")
        perturbed = []
        for k, environment in enumerate(rg.PERTURBATIONS):
            print(f"baseline: rerun under {' '.join(f'{a}={b}' for a, b in environment.items())}", flush=True)
            perturbed.append(_perturbed_sweep(robot_arg, environment, os.path.join(work, f"perturbed-{k}"), jobs))
        try:
            spread = rg.measure_spread(reference, perturbed)
        except ValueError as exc:
            raise StudyError(f"the baseline does not reproduce: {exc}") from None
        manifest = json.loads(SweepDir(result.out_dir).manifest.read_text())
    finally:
        shutil.rmtree(work, ignore_errors=True)
    manifest["reason"] = reason
    manifest["spread"] = {
        "file": rg.SPREAD_FILE,
        "perturbations": [dict(e) for e in rg.PERTURBATIONS],
        "measure": "per case, chain and compared metric, the largest |perturbed - baseline| over the "
                   "perturbations (the preset rerun in a separate process under each environment); in decades "
                   "(|log10 ratio|) for metrics their spec declares chaotic",
        "rule": f"drift when |new - old| > atol + rtol |old| + {rg.SPREAD_MULTIPLE:g} x spread (chaotic: "
                f"|log10 new/old| > decades + {rg.SPREAD_MULTIPLE:g} x spread)",
        "largest": {m: float(spread[m].max()) for m in spread.columns if m not in rg.KEY_COLUMNS
                    and spread[m].notna().any()},
    }
    columns = [c for c in reference.columns if c != "case"]
    write_csv(reference[columns], baseline.metrics)
    write_csv(spread, baseline.root / rg.SPREAD_FILE)
    write_json(manifest, baseline.manifest)
    return len(reference)
