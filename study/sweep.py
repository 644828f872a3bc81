"""Sweeps: every (pipeline, variant, path) case, its per-chain metrics against the loop closure, cached.

A case is one pipeline with one resolved variant on one straight-line path. Each finished case is cached
under ``DIR/cases/`` by a hash of its inputs (the case, the robot parameters, and a fingerprint of the
package versions and of the code a case runs), so an interrupted sweep resumes where it stopped and a rerun with
the same inputs does no work. A case that fails is recorded (``status``, ``message``) and the sweep goes
on. Tables are written atomically (``study.io``).

Outputs in ``DIR``: ``metrics.csv`` (one row per case and chain), ``samples.csv.gz`` (tidy per-sample
data with the reference beside it), ``paper_comparison.csv`` (simplified against the typical model per
chain: the paper's own comparison) and ``manifest.json`` (provenance).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import multiprocessing
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from study.errors import StudyError, VariantError
from study.io import read_metrics, write_csv, write_json
from study.metrics import METRIC_COLUMNS, chain_metrics, pair_metrics
from study.params import Robot
from study.paths import ROOT
from study.pipelines import REFERENCE, parse_variant_args, resolve_variant, run_pipeline
from study.provenance import package_versions, provenance
from study.result import variant_label
from study.trajectory import PAPER_DT, PAPER_DURATION, PAPER_SPEED, straight_line

CASE_COLUMNS = ("pipeline", "variant", "plan", "elevation", "speed", "duration", "dt")
METRICS_COLUMNS = (*CASE_COLUMNS, "chain", *METRIC_COLUMNS, "us_per_sample", "setup_ms", "status", "message",
                   "case")
SAMPLE_COLUMNS = ("case", "pipeline", "variant", "plan", "elevation", "t", "chain", "theta", "omega",
                  "theta_ref", "omega_ref", "residual", "cond", "rank")


@dataclass(frozen=True)
class PipelineChoice:
    """A pipeline and its variant overrides, e.g. ``simplified:flarm=azimuth,solver=lstsq``."""

    name: str
    overrides: tuple[tuple[str, str], ...] = ()

    @classmethod
    def parse(cls, text: str) -> "PipelineChoice":
        name, _, rest = text.partition(":")
        overrides = parse_variant_args([item for item in rest.split(",") if item]) if rest else {}
        return cls(name.strip(), tuple(sorted(overrides.items())))

    def resolved(self) -> dict[str, str]:
        return resolve_variant(self.name, dict(self.overrides))

    def __str__(self) -> str:
        return self.name + (":" + ",".join(f"{k}={v}" for k, v in self.overrides) if self.overrides else "")


@dataclass(frozen=True)
class Case:
    """One (pipeline, resolved variant, path). Plan and elevation are the case's labels in degrees, as
    given on the command line; speed m/s, duration s, dt s."""

    pipeline: str
    variant: tuple[tuple[str, str], ...]
    plan: float
    elevation: float
    speed: float = PAPER_SPEED
    duration: float = PAPER_DURATION
    dt: float = PAPER_DT

    @property
    def variant_label(self) -> str:
        return variant_label(dict(self.variant))

    def key(self, robot: Robot, fingerprint: str) -> str:
        """Hash of the case, the robot and ``fingerprint`` (``code_fingerprint``: code and packages)."""
        payload = {"case": asdict(self), "robot": robot.to_dict(), "code": fingerprint}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]

    def trajectory(self, robot: Robot):
        return straight_line(robot, plan=math.radians(self.plan), elevation=math.radians(self.elevation),
                             speed=self.speed, duration=self.duration, dt=self.dt)


@dataclass
class CaseOutput:
    metrics: pd.DataFrame
    samples: pd.DataFrame
    options: dict = field(default_factory=dict)  # the pipeline's solver settings (PipelineResult.options)


@dataclass
class SweepResult:
    metrics: pd.DataFrame
    out_dir: Path
    n_cases: int
    n_run: int
    n_cached: int
    n_failed: int
    seconds: float
    failures: list[str] = field(default_factory=list)


def short_label(pipeline: str, variant: str) -> str:
    """``simplified flarm=azimuth solver=lstsq``: the pipeline and only its non-default variant values."""
    from study.pipelines import get_module
    defaults = {key: values[0] for key, values in get_module(pipeline).VARIANTS.items()}
    changed = [item for item in variant.split() if item != "-" and
               defaults.get(item.partition("=")[0]) != item.partition("=")[2]]
    return " ".join([pipeline, *changed])


#: The code a case runs (path, pipelines, metrics): a change here invalidates cached cases. The report,
#: figures and command line are not inputs of a case, so editing them keeps the cache.
CASE_CODE = ("study/params.py", "study/trajectory.py", "study/loop_closure.py", "study/pipelines.py",
             "study/result.py", "study/metrics.py", "study/sweep.py", "study/mbs", "study/engines", "models")


def code_fingerprint() -> str:
    """Hash of the code and model files a case runs (``CASE_CODE``) and of the package versions."""
    h = hashlib.sha256(json.dumps(package_versions(), sort_keys=True).encode())
    for entry in CASE_CODE:
        path = ROOT / entry
        files = sorted(path.rglob("*")) if path.is_dir() else [path]
        for file in files:
            if file.is_file() and file.suffix in {".py", ".toml", ".xml"}:
                h.update(str(file.relative_to(ROOT)).encode())
                h.update(file.read_bytes())
    return h.hexdigest()[:16]


def parse_range(text: str) -> list[float]:
    """``START:STOP:STEP`` in degrees, STOP inclusive when it falls on the grid; or a single number; or a
    comma-separated list."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(math.floor((stop - start) / step + 1e-9))
            return [round(start + k * step, 10) for k in range(n + 1)]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise StudyError(f"angles must be START:STOP:STEP (STEP > 0, STOP >= START) or a list, got {text!r}") from None


def build_cases(choices: list[PipelineChoice], plans: list[float], elevations: list[float],
                speed: float = PAPER_SPEED, duration: float = PAPER_DURATION, dt: float = PAPER_DT) -> list[Case]:
    """Every choice on every (plan, elevation) path; variants are resolved (and so validated) here,
    before any work is done."""
    if not (choices and plans and elevations):
        raise StudyError("no cases: give at least one pipeline, plan angle and elevation")
    cases = []
    for choice in choices:
        variant = tuple(sorted(choice.resolved().items()))
        for elevation in elevations:
            for plan in plans:
                cases.append(Case(choice.name, variant, plan, elevation, speed, duration, dt))
    return list(dict.fromkeys(cases))


def run_case(case: Case, robot: Robot) -> CaseOutput:
    """Run one case and its loop-closure reference; a failure becomes a recorded row, not an exception.

    An unreachable path is a failure of the case (recorded) rather than of the sweep.
    """
    labels = {"pipeline": case.pipeline, "variant": case.variant_label, "plan": case.plan,
              "elevation": case.elevation, "speed": case.speed, "duration": case.duration, "dt": case.dt}
    try:
        trajectory = case.trajectory(robot)
        reference = run_pipeline(REFERENCE, robot, trajectory)
        result = run_pipeline(case.pipeline, robot, trajectory, dict(case.variant))
    except Exception as exc:  # recorded, the sweep goes on
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if not isinstance(exc, StudyError):
            message = f"{type(exc).__name__}: {message}"
        metrics = pd.DataFrame([{**labels, "chain": chain, "status": "failed", "message": message}
                                for chain in (1, 2, 3)])
        return CaseOutput(metrics.reindex(columns=METRICS_COLUMNS[:-1]), pd.DataFrame(columns=SAMPLE_COLUMNS[1:]))
    metrics = chain_metrics(result, reference)
    for key, value in labels.items():
        metrics[key] = value
    metrics["us_per_sample"] = result.us_per_sample
    metrics["setup_ms"] = 1e3 * result.setup_seconds
    metrics["status"] = result.status
    metrics["message"] = result.message
    samples = result.to_frame()
    samples["theta_ref"] = reference.theta.reshape(-1)
    samples["omega_ref"] = reference.omega.reshape(-1)
    samples["plan"] = case.plan
    samples["elevation"] = case.elevation
    return CaseOutput(metrics.reindex(columns=METRICS_COLUMNS[:-1]),
                      samples.reindex(columns=SAMPLE_COLUMNS[1:]), result.options)


class _Progress:
    """Cases done, failures and time left, on one rewritten stderr line; silent when not a terminal."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.start = total, enabled, time.monotonic()

    def update(self, done: int, failed: int) -> None:
        if not self.enabled or self.total == 0:
            return
        elapsed = time.monotonic() - self.start
        left = elapsed / done * (self.total - done) if done else float("nan")
        bar = "#" * int(30 * done / self.total)
        sys.stderr.write(f"\r[{bar:<30s}] {done}/{self.total} cases, {failed} failed, "
                         f"{left:5.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _cache_paths(out_dir: Path, key: str) -> tuple[Path, Path, Path]:
    folder = out_dir / "cases"
    return folder / f"{key}.metrics.csv", folder / f"{key}.samples.csv.gz", folder / f"{key}.options.json"


def _store(out_dir: Path, key: str, output: CaseOutput) -> None:
    metrics_path, samples_path, options_path = _cache_paths(out_dir, key)
    # The metrics last: a case counts as cached only once its metrics file exists.
    write_csv(output.samples.assign(case=key).reindex(columns=SAMPLE_COLUMNS), samples_path)
    write_json(output.options, options_path)
    write_csv(output.metrics.assign(case=key), metrics_path)


def _solver_options(out_dir: Path, metrics: pd.DataFrame) -> dict:
    """The solver settings of each pipeline and variant, as its cases recorded them."""
    out = {}
    for key, label in zip(metrics.case, metrics.label):
        path = _cache_paths(out_dir, key)[2]
        if label not in out and path.exists():
            out[label] = json.loads(path.read_text())
    return out


def sweep(cases: list[Case], robot: Robot, out_dir: str | Path, jobs: int = 1, scheduler: str | None = None,
          progress: bool | None = None, options: dict | None = None) -> SweepResult:
    """Run (or take from the cache) every case, then write the aggregate tables and the manifest.

    Parameters
    ----------
    jobs : int
        Parallel worker processes on this machine (ignored with ``scheduler``).
    scheduler : str, optional
        Address of an existing Dask distributed scheduler (optional extra ``delta-study[dask]``).
    progress : bool, optional
        Show a progress line; default: when stderr is a terminal.
    options : dict
        What the user asked for (written into the manifest).
    """
    if jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {jobs}")
    out_dir = Path(out_dir)
    start = time.monotonic()
    fingerprint = code_fingerprint()
    keys = [case.key(robot, fingerprint) for case in cases]
    todo = [(key, case) for key, case in zip(keys, cases) if not _cache_paths(out_dir, key)[0].exists()]
    bar = _Progress(len(todo), sys.stderr.isatty() if progress is None else progress)
    failed = 0
    done = 0
    for key, output in _execute(todo, robot, jobs, scheduler):
        _store(out_dir, key, output)
        done += 1
        failed += int((output.metrics.status == "failed").any())
        bar.update(done, failed)
    bar.close()

    # A rerun that ran nothing over the same cases keeps the aggregate tables it finds: no work.
    digest = hashlib.sha256(" ".join(dict.fromkeys(keys)).encode()).hexdigest()[:20]
    if not todo and _aggregate_is_current(out_dir, digest):
        metrics = read_metrics(out_dir / "metrics.csv")
        failures = _failures(metrics)
        return SweepResult(metrics, out_dir, len(cases), 0, len(cases), len(failures),
                           time.monotonic() - start, failures)

    metrics = pd.concat([read_metrics(_cache_paths(out_dir, key)[0]) for key in dict.fromkeys(keys)],
                        ignore_index=True)
    labels = {pv: short_label(*pv) for pv in set(zip(metrics.pipeline, metrics.variant))}
    metrics.insert(0, "label", [labels[pv] for pv in zip(metrics.pipeline, metrics.variant)])
    write_csv(metrics, out_dir / "metrics.csv")
    samples = pd.concat([pd.read_csv(_cache_paths(out_dir, key)[1]) for key in dict.fromkeys(keys)],
                        ignore_index=True)
    with_rank = samples.astype({"rank": "Int64"})
    with_rank.insert(1, "label", [labels.get(pv, pv[0]) for pv in zip(samples.pipeline, samples.variant)])
    # 12 significant digits keep the file compact; every error figure is computed before rounding.
    write_csv(with_rank, out_dir / "samples.csv.gz", float_format="%.12g")
    write_csv(paper_comparison(samples), out_dir / "paper_comparison.csv")
    seconds = time.monotonic() - start
    failures = _failures(metrics)
    write_json({"kind": "sweep", "options": options or {},
                "solver_options": _solver_options(out_dir, metrics), "n_cases": len(cases), "n_run": len(todo),
                "n_cached": len(cases) - len(todo), "n_failed_cases": len(failures), "seconds": seconds,
                "cases_digest": digest, "code_fingerprint": fingerprint, "robot": robot.to_dict(), "units": UNITS,
                "provenance": provenance()}, out_dir / "manifest.json")
    return SweepResult(metrics, out_dir, len(cases), len(todo), len(cases) - len(todo), len(failures), seconds,
                       failures)


def _failures(metrics: pd.DataFrame) -> list[str]:
    """One line per failed case."""
    return sorted({f"{r.pipeline} [{r.variant}] plan {r.plan} elev {r.elevation}: {r.message}"
                   for r in metrics[metrics.status == "failed"].itertuples()})


AGGREGATES = ("metrics.csv", "samples.csv.gz", "paper_comparison.csv", "manifest.json")


def _aggregate_is_current(out_dir: Path, digest: str) -> bool:
    """The aggregate tables exist and were built from exactly these cases (the manifest's digest)."""
    if not all((out_dir / name).exists() for name in AGGREGATES):
        return False
    try:
        return json.loads((out_dir / "manifest.json").read_text()).get("cases_digest") == digest
    except (OSError, json.JSONDecodeError):
        return False


UNITS = {"plan": "deg", "elevation": "deg", "speed": "m/s", "duration": "s", "dt": "s", "t": "s",
         "theta": "rad", "omega": "rad/s", "max_abs_theta_error": "rad", "max_abs_omega_error": "rad/s",
         "rms_omega_error": "rad/s", "rel_max_omega_error": "1", "peak_omega": "rad/s",
         "max_platform_error": "m", "max_platform_angle": "rad", "max_residual": "m (position constraints)", "us_per_sample": "us",
         "setup_ms": "ms"}


def paper_comparison(samples: pd.DataFrame) -> pd.DataFrame:
    """Every simplified variant against the typical model (exudyn, rods=true, velocity=projected) on each
    shared path, per chain: the paper's Figures 6-7 comparison, as numbers."""
    rows = []
    columns = ["variant", "plan", "elevation", "chain", "max_abs_theta_difference", "max_abs_omega_difference"]
    if samples.empty:
        return pd.DataFrame(columns=columns)
    # the typical model proper: with rods, velocities projected onto its constraints (the default)
    typical = samples[(samples.pipeline == "exudyn") & samples.variant.str.contains("rods=true")
                      & samples.variant.str.contains("velocity=projected")]
    simplified = samples[samples.pipeline == "simplified"]
    for (variant, plan, elevation), group in simplified.groupby(["variant", "plan", "elevation"]):
        other = typical[(typical.plan == plan) & (typical.elevation == elevation)]
        if other.empty or group.omega.isna().all():
            continue
        pair = pair_metrics(group[["t", "chain", "theta", "omega"]], other[["t", "chain", "theta", "omega"]])
        pair.insert(0, "elevation", elevation)
        pair.insert(0, "plan", plan)
        pair.insert(0, "variant", variant)
        rows.append(pair)
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=columns)


def _execute(todo: list[tuple[str, Case]], robot: Robot, jobs: int, scheduler: str | None):
    """Yield (key, CaseOutput) as cases finish: in this process, in a process pool, or on Dask."""
    if not todo:
        return
    if scheduler:
        yield from _execute_dask(todo, robot, scheduler)
    elif jobs == 1:
        for key, case in todo:
            yield key, run_case(case, robot)
    else:
        context = multiprocessing.get_context("spawn")  # engines are not fork-safe by documentation
        with _single_threaded_blas(), cf.ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            futures = {pool.submit(run_case, case, robot): key for key, case in todo}
            for future in cf.as_completed(futures):
                yield futures[future], future.result()


#: BLAS thread-count variables the spawned workers inherit (OpenBLAS, OpenMP, MKL).
_BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _single_threaded_blas():
    """One BLAS thread per worker process while the pool lives (unless the user set a count).

    The cases solve small (63 x 63) systems: BLAS threads bring nothing there, and N worker processes
    each starting one thread per core oversubscribe the machine. Measured on this 2-core machine, 4
    cases of ``simplified:flarm=azimuth,solver=lstsq`` with --jobs 2: 26.1 s with default threading,
    3.9 s with one thread per worker.
    """
    saved = {name: os.environ.get(name) for name in _BLAS_THREAD_VARIABLES}
    for name in _BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


#: Seconds to wait for a Dask scheduler before giving up with a one-line error.
DASK_CONNECT_TIMEOUT_S = 10.0


def _execute_dask(todo, robot, scheduler):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise StudyError("--scheduler needs the optional extra: pip install 'delta-study[dask]'") from None
    try:
        client = Client(scheduler, timeout=f"{DASK_CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise StudyError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    with client:
        futures = {client.submit(run_case, case, robot, pure=False): key for key, case in todo}
        for future in as_completed(futures):
            yield futures[future], future.result()


# ---- the study's presets --------------------------------------------------------------------------

#: Every pipeline and variant of the study: the reference, the simplified model (default and the
#: diagnostic variants), the typical model in Exudyn with and without rods, and MuJoCo.
STUDY_CHOICES = (
    "loop-closure",
    "simplified",
    "simplified:flarm=azimuth,solver=lstsq",
    "simplified:position=integrate",
    "simplified:orientation=euler313,solver=lstsq",
    "exudyn",
    "exudyn:rods=false",
    "exudyn:velocity=raw",
    "mujoco",
)


@dataclass(frozen=True)
class Preset:
    """A named grid of paths (degrees) for every study choice."""

    name: str
    grids: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]  # (plans, elevations) pairs
    choices: tuple[str, ...] = STUDY_CHOICES
    note: str = ""

    def cases(self) -> list[Case]:
        choices = [PipelineChoice.parse(c) for c in self.choices]
        out: list[Case] = []
        for plans, elevations in self.grids:
            out += build_cases(choices, list(plans), list(elevations))
        return list(dict.fromkeys(out))


PRESETS = {
    "report": Preset("report", (
        (tuple(float(p) for p in range(0, 360, 5)), (45.0,)),
        (tuple(float(p) for p in range(0, 360, 15)), (0.0, 20.0, 45.0, 70.0)),
    ), note="the default study: plan 0..355 every 5 deg at elevation 45, and 0..345 every 15 deg at "
            "elevations 0, 20, 45, 70"),
    "baseline": Preset("baseline", (
        (tuple(float(p) for p in range(0, 360, 30)), (45.0,)),
    ), note="the CI regression: plan 0..330 every 30 deg at elevation 45"),
}


def check_choices(choices: list[PipelineChoice], variant_args: list[str] | None) -> list[PipelineChoice]:
    """Apply ``--variant KEY=VALUE`` to every chosen pipeline that has KEY; error if none has it."""
    extra = parse_variant_args(variant_args)
    if not extra:
        return choices
    from study.pipelines import get_module
    used = set()
    out = []
    for choice in choices:
        keys = get_module(choice.name).VARIANTS
        overrides = dict(choice.overrides)
        for key, value in extra.items():
            if key in keys:
                overrides[key] = value
                used.add(key)
        out.append(PipelineChoice(choice.name, tuple(sorted(overrides.items()))))
    unused = sorted(set(extra) - used)
    if unused:
        raise VariantError(f"no chosen pipeline has variant key {unused[0]!r}")
    return out

