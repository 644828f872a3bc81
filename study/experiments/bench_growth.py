"""The parts of ``delta-study bench`` beyond the per-sample price of inverse kinematics and dynamics: forward
dynamics and closed-loop control per simulated second, memory per sample against the sample limit, and how
the cost grows with the samples of a path and with the cases of a sweep. Each part is one function that
returns one JSON section of the bench (``study_bench`` puts them under ``forward``, ``control``, ``memory``
and ``growth``); every part is measured in the same run, BLAS on one thread (as the rest of the bench).

- ``forward_cost``: CPU seconds per simulated second of every forward choice of the study
  (``design.FORWARD_CHOICES`` with ``mode=forward``) at its default step, estimate off, by the forward
  study's own runner (``forward_study.cost``: two run lengths of the pick-and-place cycle differenced, so
  the set-up cancels); Exudyn, ~12 CPU s per simulated second, on a shorter stretch.
- ``control_cost``: CPU seconds per simulated second of the closed loop (``control.simulate``, computed
  torque) of each controller model on the reference plant and of the reference model on Pinocchio's plant,
  two lengths of the cycle differenced the same way.
- ``memory``: the tracemalloc peak of building a path and running each inverse pipeline on it, at two path
  lengths: the slope is the bytes per sample, the intercept the fixed part; the sample limit times the
  worst slope (plus its fixed part) is compared with ``MEMORY_BUDGET``.
- ``sample_growth`` and ``case_growth``: the CPU time of one run on a short line sampled ever finer, and of
  ``sweep`` over 10, 30 and 100 cases; the fitted exponent of the part that grows (least-squares slope of
  log time against log size, the time of a run of two samples or a sweep of two cases taken off) and
  ``superlinear`` when it exceeds ``SUPERLINEAR``.
- ``in_sweep_cost``: a pipeline's CPU per sample inside a sweep (its marginal cost beside the loop closure on
  the same paths) against its own timed per-sample figure, the bench's (``growth["in_sweep"]``).
"""

from __future__ import annotations

import gc
import math
import statistics
import tempfile
import time
import tracemalloc

import numpy as np

from study.blas import one_thread
from study.delta.robot import Robot
from study.errors import StudyError
from study.delta.trajectory import MAX_SAMPLES, PathSpec
from study.experiments.cases import PipelineChoice
from study.experiments.design import CYCLE_PATH

#: Forward dynamics: rounds of each choice and the two stretches of the cycle differenced (s). Exudyn
#: (~12 CPU s per simulated second at its default step) runs a stretch a third as long, as many rounds: the
#: whole forward part costs ~3 CPU s.
FORWARD_ROUNDS = 3
FORWARD_SECONDS = (0.025, 0.075)
FORWARD_SHORT = {"exudyn": (0.01, 0.03)}
#: Closed loop: rounds and stretches of the cycle (s), each a whole number of 1 ms controller periods. The
#: simplified controller model (one LU of its dependent Jacobian per state) is the dear one, 4-15 CPU s per
#: simulated second (a quiet and a loaded run of this machine); the whole control part costs ~5-8 CPU s.
CONTROL_ROUNDS = 3
CONTROL_SECONDS = (0.025, 0.075)
#: Memory: the first 0.2 s of the paper's line sampled every 1 ms and 0.25 ms (201 and 801 samples); the dear
#: pipelines (~1-3 ms per sample, 2.5 x that under tracemalloc) its first 0.05 s (51 and 201 samples). Both
#: below the simplified model's 2048-sample blocks, whose temporaries grow with the samples up to a block:
#: its slope here (~16 kB per sample) bounds the slope beyond the blocks from above (12.3 kB per sample,
#: 8001 against 20001 samples, measured once: ~15 CPU s, too dear for every bench); MuJoCo's likewise (~12 kB
#: per sample here, 0.86 kB between 2001 and 5001 samples). A slope of two short paths is an upper bound
#: wherever a pipeline works in blocks; a fixed transient larger than the per-sample part would hide it.
MEMORY_SECONDS = 0.2
MEMORY_DTS = (1e-3, 2.5e-4)
MEMORY_SHORT = {"exudyn": (0.05, (1e-3, 2.5e-4)), "pinocchio": (0.05, (1e-3, 2.5e-4))}
#: The memory a path may take (bytes): a quarter of a 16 GB machine, so that a sweep's two workers and the
#: rest of the machine fit beside it.
MEMORY_BUDGET = 4e9
#: Growth with the samples: the first 0.05 s of the paper's line at these sample intervals (s), rounds of
#: each; the first two always (51 and 501 samples: Exudyn's ~5 CPU s), a finer one only when its predicted CPU
#: (the previous interval's per sample times its samples times the rounds) is at most ``GROWTH_RUN_BUDGET_S``
#: (Exudyn, Pinocchio and MuJoCo stop at 1e-4 s, the simplified model at 1e-5 s; the closed forms, ~10-20 us
#: per sample, reach 1e-6 s: 50001 samples, where their cost is well clear of the fixed part).
GROWTH_SECONDS = 0.05
GROWTH_DTS = (1e-3, 1e-4, 1e-5, 1e-6)
GROWTH_ROUNDS = 3
GROWTH_RUN_BUDGET_S = 5.0
#: Growth with the cases: sweeps of these many cases of the loop closure (on the first 0.05 s of lines at
#: elevation 45 deg in as many plan angles), the least CPU of ``CASE_ROUNDS`` rounds each. The cheapest
#: pipeline, so that what grows is the sweep's own machinery (keys, cache, tables), the part every pipeline
#: shares; a pipeline's own cost per case is the growth with samples above (with the simplified model beside
#: it, the part cost ~14 CPU s of the bench's ~50). The noise of a CPU time is interruptions and cache
#: pollution, which only add: with one round the 10-case sweep once cost 0.88 s and the 30-case 1.29, an
#: exponent of 0.74 for ~0.98.
CASE_COUNTS = (10, 30, 100)
CASE_ROUNDS = 2
CASE_PIPELINES = ("loop-closure",)
#: A pipeline inside a sweep against its own timed loop: the sweep of ``IN_SWEEP_PIPELINES`` beside the
#: loop closure on ``IN_SWEEP_PATHS`` lines (elevation 45 deg, the default 0.25 s at 1 ms: 251 samples, in as
#: many plan angles) less the loop closure's alone on the same paths, ``IN_SWEEP_ROUNDS`` rounds (each ~1 CPU
#: s for the simplified model).
IN_SWEEP_PIPELINES = ("simplified",)
IN_SWEEP_PATHS = 20
IN_SWEEP_ROUNDS = 5
#: A fitted exponent above this is flagged superlinear: 15 % above linear, beyond the scatter of the slope
#: of timings of one shared machine (the exponents of linear loops measured here lie within 0.85-1.05).
SUPERLINEAR = 1.15


def loglog_slope(sizes, times) -> float | None:
    """Least-squares slope of log(time) against log(size) over the positive finite pairs (None with fewer
    than two distinct sizes)."""
    sizes, times = np.asarray(sizes, dtype=float), np.asarray(times, dtype=float)
    keep = np.isfinite(sizes) & np.isfinite(times) & (sizes > 0) & (times > 0)
    if len(set(sizes[keep])) < 2:
        return None
    return float(np.polyfit(np.log(sizes[keep]), np.log(times[keep]), 1)[0])


def _spread(values: list[float]) -> dict:
    q1, q3 = np.percentile(values, [25, 75])
    return {"median": statistics.median(values), "quartiles": [float(q1), float(q3)],
            "runs": [float(v) for v in values]}


# ---------------------------------------------------------------------------------------------------------
# Forward dynamics and the closed loop, per simulated second
# ---------------------------------------------------------------------------------------------------------
def forward_cost(robot: Robot, names: list[str] | None = None, rounds: int | None = None) -> dict:
    """CPU seconds per simulated second of every forward choice (those of pipelines in ``names``; all when
    None), by ``forward_study.cost``, median of ``rounds`` (None: ``FORWARD_ROUNDS``)."""
    rounds = rounds or FORWARD_ROUNDS
    from study.experiments.forward_study import cost, forward_choices

    choices = [c for c in forward_choices() if names is None or c.name in names]
    entries = {}
    for choice in choices:
        seconds = FORWARD_SHORT.get(choice.name, FORWARD_SECONDS)
        row = cost(robot, [choice], repeats=rounds, seconds=seconds).to_dict("records")
        if not row or not math.isfinite(row[0]["cpu_s_per_simulated_s"]):
            entries[str(choice)] = {"status": "failed", "message": "no run of the stretch finished"}
            continue
        row = row[0]
        entries[str(choice)] = {"cpu_s_per_simulated_s": row["cpu_s_per_simulated_s"],
                                "quartiles_s": [row["iqr_low"], row["iqr_high"]],
                                "iqr_s": row["iqr_high"] - row["iqr_low"], "rounds": int(row["repeats"]),
                                "step_s": row["step"], "stretches_s": list(seconds),
                                "simulated_s": row["simulated_s"]}  # not its setup_cpu_s: a difference, at times < 0
    return {"unit": "CPU s per simulated s", "path": "the pick-and-place cycle (design.CYCLE_PATH) from rest",
            "note": f"forward_study.cost: each engine at its default step, estimate off, runs of the first "
                    f"{FORWARD_SECONDS[0]} and {FORWARD_SECONDS[1]} s of the cycle differenced (set-up cancels; "
                    f"Exudyn {FORWARD_SHORT['exudyn'][0]} and {FORWARD_SHORT['exudyn'][1]} s, a third of the "
                    f"stretch: ~12 CPU s per simulated second), median and quartiles of {rounds} rounds, "
                    f"CPU time (time.process_time)", "choices": entries}


CONTROL_CASES = (*((("reference", m) for m in ("reference", "simplified", "lumped-mass", "gravity", "none"))),
                 ("pinocchio", "reference"))


def control_cost(robot: Robot, cases=CONTROL_CASES, rounds: int | None = None) -> dict:
    """CPU seconds per simulated second of the closed loop (computed torque, default ``ControlOptions``) of
    each (plant, controller model) of ``cases``: the first ``CONTROL_SECONDS`` of the cycle, the two run
    lengths differenced, median of ``rounds`` (None: ``CONTROL_ROUNDS``); an untimed run first (caches and
    compiles)."""
    rounds = rounds or CONTROL_ROUNDS
    from study.experiments.control import model_label, parse_model, simulate

    full = CYCLE_PATH.trajectory(robot)
    dt = float(full.t[1] - full.t[0])
    short, long = (full.head(int(round(s / dt)) + 1) for s in CONTROL_SECONDS)
    span = float(long.t[-1] - short.t[-1])
    entries = {}
    for plant, model in cases:
        key = f"plant={plant} model={model_label(*parse_model(model))}"
        start = time.process_time()
        first = simulate(robot, short, model, plant=plant)
        first_cpu = time.process_time() - start
        per_second, statuses = [], {first.status}
        for _ in range(rounds):
            cpu = []
            for trajectory in (short, long):
                start = time.process_time()
                statuses.add(simulate(robot, trajectory, model, plant=plant).status)
                cpu.append(time.process_time() - start)
            per_second.append((cpu[1] - cpu[0]) / span)
        spread = _spread(per_second)
        entries[key] = {"cpu_s_per_simulated_s": spread["median"], "quartiles_s": spread["quartiles"],
                        "iqr_s": spread["quartiles"][1] - spread["quartiles"][0], "runs_s": spread["runs"],
                        "rounds": rounds, "simulated_s": span, "first_run_cpu_s": first_cpu,
                        "statuses": sorted(statuses)}
    return {"unit": "CPU s per simulated s", "path": "the pick-and-place cycle (design.CYCLE_PATH) from rest",
            "note": f"control.simulate, computed torque at the default options (1 kHz, 20 Hz bandwidth, plant RK4 "
                    f"with its step-halving estimate), runs of the first {CONTROL_SECONDS[0]} and "
                    f"{CONTROL_SECONDS[1]} s of the cycle differenced (set-up cancels), median and quartiles of "
                    f"{rounds} rounds, CPU time (time.process_time)", "cases": entries}


# ---------------------------------------------------------------------------------------------------------
# Memory per sample
# ---------------------------------------------------------------------------------------------------------
def _result_bytes(result) -> int:
    """Bytes of the result's per-sample arrays (its fields and ``extra``)."""
    total = 0
    for name in ("t", "theta", "omega", "platform", "residual", "cond", "rank", "alpha", "tau"):
        value = getattr(result, name)
        total += 0 if value is None else np.asarray(value).nbytes
    return total + sum(v.nbytes for v in result.extra.values() if isinstance(v, np.ndarray))


def _peak(name: str, robot: Robot, spec: PathSpec) -> tuple[int, int, int]:
    """(samples, tracemalloc peak bytes, result bytes) of building ``spec``'s path and running ``name``."""
    from study.pipelines import forget_conditioning, run_pipeline

    forget_conditioning()  # the run's reachability check counted, as on a path of its own
    # The collector off while traced: a collection falling inside one run and not the other moved a peak by
    # ~2 kB, 3.6 B per sample of the slope between two lengths (tracemalloc counts only the blocks allocated
    # after it starts, so earlier garbage need not be collected first: 0.2 s a collection in a test process)
    collecting = gc.isenabled()
    gc.disable()
    tracemalloc.start()
    try:
        trajectory = spec.trajectory(robot)
        result = run_pipeline(name, robot, trajectory)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        if collecting:
            gc.enable()
    return trajectory.n, peak, _result_bytes(result)


def memory(robot: Robot, names: list[str], max_samples: int = MAX_SAMPLES, budget: float = MEMORY_BUDGET) -> dict:
    """Bytes per sample of each inverse pipeline of ``names`` (default variants), from the tracemalloc peak
    at two path lengths, and the worst against ``budget`` at the sample limit ``max_samples``."""
    from study.pipelines import run_pipeline

    entries = {}
    for name in names:
        seconds, dts = MEMORY_SHORT.get(name, (MEMORY_SECONDS, MEMORY_DTS))
        specs = [PathSpec(duration=seconds, dt=dt) for dt in dts]
        run_pipeline(name, robot, PathSpec(duration=0.01).trajectory(robot))  # untimed: imports, caches, compiles
        (n0, p0, r0), (n1, p1, r1) = (_peak(name, robot, spec) for spec in specs)
        slope = (p1 - p0) / (n1 - n0)
        fixed = p0 - slope * n0
        entries[name] = {"samples": [n0, n1], "peak_bytes": [p0, p1], "bytes_per_sample": slope,
                         "fixed_bytes": fixed, "result_bytes_per_sample": r1 / n1,
                         "bytes_at_limit": fixed + slope * max_samples,
                         "samples_within_budget": int((budget - fixed) // slope) if slope > 0 else None}
    worst = max(entries, key=lambda k: entries[k]["bytes_at_limit"]) if entries else None
    out = {"unit": "bytes", "method": "tracemalloc peak of building the path and running the pipeline (default "
           "variant, mass model on), at two path lengths: bytes_per_sample is the slope, fixed_bytes the "
           "intercept. The peak, not the result's arrays (result_bytes_per_sample, given beside): the limit "
           "must hold for the temporaries too. tracemalloc sees every allocation of Python and numpy (numpy "
           "reports its buffers to it), not the engines' own C/C++ heaps (MuJoCo's mjData, Exudyn's system "
           "and its sensors' stored samples, about as large as the numpy copy the pipeline reads them into). Both "
           "lengths lie below the blocks a pipeline works in (the simplified model's 2048 samples), whose "
           "temporaries then grow with the samples: there the slope bounds the per-sample bytes of long paths "
           "from above (a conservative check of the limit)",
           "paths": f"the paper's line ({MEMORY_SECONDS} s) at dt {', '.join(f'{d:g}' for d in MEMORY_DTS)} s; "
                    + ", ".join(f"{k} its first {v[0]} s at dt {', '.join(f'{d:g}' for d in v[1])} s"
                                for k, v in MEMORY_SHORT.items()),
           "budget_bytes": budget, "max_samples": max_samples,
           "limit_set_in": "study.delta.trajectory.MAX_SAMPLES (200000; --max-samples, PathSpec.max_samples), "
                           "checked by trajectory.sample_times before any path is built",
           "pipelines": entries}
    if worst is not None:
        at_limit = entries[worst]["bytes_at_limit"]
        out.update(worst=worst, worst_bytes_per_sample=entries[worst]["bytes_per_sample"],
                   worst_bytes_at_limit=at_limit, within_budget=bool(at_limit <= budget))
        out["verdict"] = (f"the sample limit {max_samples} times the worst pipeline's bytes ({worst}: "
                          f"{entries[worst]['bytes_per_sample']:.0f} B per sample) is {at_limit / 1e9:.2f} GB, "
                          + ("within" if at_limit <= budget else "beyond") + f" the budget of {budget / 1e9:g} GB")
    return out


# ---------------------------------------------------------------------------------------------------------
# Growth
# ---------------------------------------------------------------------------------------------------------
def _timed_run(name: str, robot: Robot, trajectory):
    """(solve_seconds, setup_seconds, CPU seconds of the whole call) of one run, its reachability check
    included (a path run once)."""
    from study.pipelines import forget_conditioning, run_pipeline

    forget_conditioning()
    start = time.process_time()
    result = run_pipeline(name, robot, trajectory)
    return result.solve_seconds, result.setup_seconds, time.process_time() - start


def sample_growth(robot: Robot, names: list[str], seconds: float = GROWTH_SECONDS, dts=GROWTH_DTS,
                  rounds: int = GROWTH_ROUNDS) -> dict:
    """Per inverse pipeline of ``names`` (default variant): the CPU time of one run (``call_cpu_s``: set-up,
    reachability check and the per-sample loop) on the first ``GROWTH_SECONDS`` of the paper's line at each
    affordable interval of ``GROWTH_DTS``, median over ``GROWTH_ROUNDS``, and the fitted exponent ``slope``
    of the part that grows with the samples: call_cpu_s less ``fixed_cpu_s``, the same call on a path of two
    samples (the set-up, which would flatten the exponent at the small sizes). CPU, not wall: on a shared
    machine a niced process's wall time swelled 20-fold, its CPU time did not.

    The first round runs the intervals coarse to fine and decides which are affordable (``GROWTH_RUN_BUDGET_S``
    on its prediction); the other rounds run every chosen size once each, in turn, so that a slow phase of the
    machine falls on all sizes alike. ``solve_s`` beside: the pipeline's own wall time of its loop.
    ``seconds``, ``dts``, ``rounds``: the line's length, the intervals and the rounds (s, s, count)."""
    from study.pipelines import run_pipeline

    entries = {}
    fixed_path = PathSpec(duration=1e-3, dt=1e-3).trajectory(robot)  # two samples
    for name in names:
        run_pipeline(name, robot, PathSpec(duration=0.01).trajectory(robot))  # untimed: caches, compiles
        chosen, runs, skipped = [], [], []
        for dt in dts:
            trajectory = PathSpec(duration=seconds, dt=dt).trajectory(robot)
            if len(runs) >= 2:  # 1e-3 and 1e-4 s always (an exponent needs two sizes); finer where affordable
                # (the sizes are chosen for the default rounds, so that fewer rounds time the same sizes)
                predicted = runs[-1][2] / chosen[-1].n * trajectory.n * max(rounds, GROWTH_ROUNDS)
                if predicted > GROWTH_RUN_BUDGET_S:
                    skipped.append({"dt_s": dt, "samples": trajectory.n, "predicted_cpu_s": predicted})
                    continue
            chosen.append(trajectory)
            runs.append(_timed_run(name, robot, trajectory))
        timings = [[_timed_run(name, robot, fixed_path), *runs]]
        timings += [[_timed_run(name, robot, t) for t in (fixed_path, *chosen)] for _ in range(rounds - 1)]
        solve, setup, cpu = ([statistics.median(r[k][j] for r in timings) for k in range(1 + len(chosen))]
                             for j in range(3))
        samples = [t.n for t in chosen]
        growing = [c - cpu[0] for c in cpu[1:]]
        # The fit keeps the sizes whose growing part is at least the fixed part taken off: below it the
        # difference is within the scatter of the two timings (the closed forms' 51 samples: ~1 ms less ~3 ms
        # of set-up and reachability check); all positive ones when fewer than two are left.
        fitted = [g >= cpu[0] for g in growing]
        if sum(fitted) < 2:
            fitted = [g > 0 for g in growing]
        slope = loglog_slope([n for n, f in zip(samples, fitted) if f], [g for g, f in zip(growing, fitted) if f])
        entries[name] = {"dt_s": [float(t.t[1] - t.t[0]) for t in chosen], "samples": samples,
                         "call_cpu_s": cpu[1:], "fixed_cpu_s": cpu[0], "growing_cpu_s": growing, "fitted": fitted,
                         "us_per_sample": [1e6 * g / n for g, n in zip(growing, samples)],
                         "solve_s": solve[1:], "setup_s": setup[1:], "slope": slope,
                         "superlinear": bool(slope is not None and slope > SUPERLINEAR), "skipped": skipped}
    return {"unit": "CPU s per path (solve_s, setup_s: wall, the pipeline's own)",
            "path": f"the first {seconds:g} s of the paper's line; fixed_cpu_s on its first "
                    f"{float(fixed_path.t[-1]):g} s ({fixed_path.n} samples)", "rounds": rounds,
            "superlinear_above": SUPERLINEAR,
            "note": f"median of {rounds} interleaved rounds per size; growing_cpu_s = call_cpu_s - fixed_cpu_s, "
                    f"us_per_sample = growing_cpu_s / samples; slope: least-squares exponent of growing_cpu_s against "
                    f"samples (log-log) over the sizes marked fitted (growing_cpu_s at least fixed_cpu_s, else every positive one); an interval is skipped when its "
                    f"predicted CPU exceeds {GROWTH_RUN_BUDGET_S:g} s", "pipelines": entries}


def _timed_sweep(robot: Robot, choices: list[PipelineChoice], paths: list[PathSpec]):
    """(cases, CPU s, wall s, the SweepResult) of ``sweep`` over ``choices`` on ``paths``: jobs 1, a fresh
    temporary folder, and nothing remembered from earlier sweeps of this process (the executor's shared
    references, the path checks), so that every case is computed as in a sweep of its own."""
    from study.experiments.cases import build_cases
    from study.experiments.sweep import execute, sweep
    from study.pipelines import forget_conditioning

    todo = build_cases(choices, paths)
    execute.forget_references()
    forget_conditioning()
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as folder:
        cpu, wall = time.process_time(), time.perf_counter()
        result = sweep(todo, robot, folder, jobs=1, progress=False)
        return len(todo), time.process_time() - cpu, time.perf_counter() - wall, result


def case_growth(robot: Robot, counts=CASE_COUNTS, pipelines=CASE_PIPELINES, rounds: int | None = None) -> dict:
    """CPU and wall seconds of ``sweep`` (``_timed_sweep``: nothing cached) over each count of cases of
    ``pipelines``, and the fitted exponents of both against the cases."""
    choices = [PipelineChoice.parse(p) for p in pipelines]

    def timed(n):
        per = max(1, n // len(choices))
        cases, cpu, wall, result = _timed_sweep(robot, choices, [
            PathSpec(plan=360.0 * k / per, elevation=45.0, duration=GROWTH_SECONDS) for k in range(per)])
        return cases, cpu, wall, result.n_failed

    timed(len(choices))  # untimed: imports and the sweep's own first-use costs
    sizes = (len(choices), *counts)  # the first: the fixed part, a sweep of one case per pipeline
    rounds = rounds or CASE_ROUNDS
    runs = [[timed(n) for n in sizes] for _ in range(rounds)]
    n_all = [runs[0][k][0] for k in range(len(sizes))]
    cpu_all, wall_all = ([min(r[k][j] for r in runs) for k in range(len(sizes))] for j in (1, 2))
    failed = [max(r[k][3] for r in runs) for k in range(1, len(sizes))]
    fixed = (n_all[0], cpu_all[0])
    n_cases, cpu, wall = n_all[1:], cpu_all[1:], wall_all[1:]
    growing = [c - fixed[1] for c in cpu]
    slope = loglog_slope(n_cases, growing)
    return {"unit": "CPU s per sweep (wall_s: wall)", "pipelines": list(pipelines), "cases": n_cases, "cpu_s": cpu,
            "fixed_cpu_s": fixed[1], "fixed_cases": fixed[0], "growing_cpu_s": growing, "wall_s": wall,
            "failed": failed, "slope": slope, "superlinear": bool(slope is not None and slope > SUPERLINEAR),
            "superlinear_above": SUPERLINEAR,
            "note": f"study.experiments.sweep.sweep, jobs 1, a fresh temporary folder per sweep (nothing cached or "
                    f"remembered), "
                    f"half the cases each pipeline on the first {GROWTH_SECONDS} s of lines at elevation 45 deg, "
                    f"the least of {rounds} rounds per count (CPU and wall apart); growing_cpu_s = cpu_s - fixed_cpu_s (a sweep of {fixed[0]} cases); "
                    f"slope: least-squares exponent of growing_cpu_s against cases (log-log)"}


def in_sweep_cost(robot: Robot, pipelines=IN_SWEEP_PIPELINES, paths: int = IN_SWEEP_PATHS,
                  rounds: int | None = None) -> dict:
    """What a case of each pipeline of ``pipelines`` (default variant) costs inside a sweep, per sample,
    against the pipeline's own per-sample figure (the bench's: its timed loop, ``solve_seconds`` / samples).

    Per round, two sweeps (``_timed_sweep``: nothing cached or remembered) on the same ``paths`` lines: the
    loop closure alone, and the pipeline beside it, as in the report's grid (the reference run once per path,
    shared). The difference of their CPU seconds over
    the pipeline's samples is its marginal cost in the sweep: its whole run (model set-up, accuracy
    indicator, status) and its share of the sweep's machinery (metrics, samples table, case files, keys).
    ``own_us_per_sample`` is the median of the pipeline's own timer over the same cases (their
    ``us_per_sample`` metric); ``ratio`` the median marginal over it, with the ratios of every round."""
    from study.pipelines import REFERENCE

    rounds = rounds or IN_SWEEP_ROUNDS
    samples = PathSpec(elevation=45.0).trajectory(robot).n  # every line of the measure has as many

    def cpu(choices, k0):
        _, seconds, _, result = _timed_sweep(robot, [PipelineChoice.parse(c) for c in choices], [
            PathSpec(plan=(360.0 * k / paths + k0) % 360.0, elevation=45.0) for k in range(paths)])
        return seconds, result.metrics

    entries = {}
    for name in pipelines:
        cpu([REFERENCE, name], 0.5)  # untimed: imports, compiles, first-use costs
        marginal, own = [], []
        for r in range(rounds):
            shift = 7.0 * r  # other paths each round (the same two sweeps within it)
            alone, _ = cpu([REFERENCE], shift)
            beside, metrics = cpu([REFERENCE, name], shift)
            cases = metrics[(metrics.pipeline == name) & (metrics.chain == 1)]
            if (cases.status == "failed").any():
                raise StudyError(f"bench: a {name} case failed in the in-sweep measure: {cases.message.iloc[0]}")
            marginal.append(1e6 * (beside - alone) / (len(cases) * samples))
            own.append(float(cases.us_per_sample.median()))
        spread = _spread(marginal)
        ratios = [m / o for m, o in zip(marginal, own)]
        entries[name] = {"in_sweep_us_per_sample": spread["median"], "quartiles_us": spread["quartiles"],
                         "runs_us": spread["runs"], "own_us_per_sample": statistics.median(own),
                         "ratio": spread["median"] / statistics.median(own), "ratios": ratios,
                         "cases": paths, "samples": samples, "rounds": rounds}
    return {"unit": "CPU us per sample", "pipelines": entries,
            "note": f"each round: sweeps (jobs 1, nothing cached) of the loop closure alone and of the pipeline "
                    f"beside it on the same {paths} lines (elevation 45 deg, 0.25 s at 1 ms), the difference of "
                    f"their CPU over the pipeline's samples; against the median of the pipeline's own timer "
                    f"(us_per_sample, the bench's figure) over the same cases; median and quartiles of {rounds} "
                    f"rounds, other plan angles each round"}


def growth(robot: Robot, names: list[str], rounds: int | None = None) -> dict:
    return {"samples": sample_growth(robot, names, rounds=rounds or GROWTH_ROUNDS),
            "cases": case_growth(robot, rounds=rounds),
            "in_sweep": in_sweep_cost(robot, [n for n in IN_SWEEP_PIPELINES if n in names], rounds=rounds)}


def bench_parts(robot: Robot, inverse: list[str], forward_names: list[str] | None, parts, max_samples: int,
                rounds: int | None = None) -> dict:
    """The sections of ``parts`` (``forward``, ``control``, ``memory``, ``growth``) for the inverse pipelines
    ``inverse`` and the forward choices of ``forward_names`` (None: all), each with the CPU seconds it took.
    ``rounds``: the timing rounds of every part (None: each part's own, ``FORWARD_ROUNDS`` ...)."""
    out = {}
    with one_thread(respect_user=False):
        for part in parts:
            start = time.process_time()
            if part in ("forward", "control") and robot.inertia is None:
                out[part] = {"status": "skipped", "message": "the robot has no mass model"}
                continue
            if part == "forward":
                out[part] = forward_cost(robot, forward_names, rounds)
            elif part == "control":
                out[part] = control_cost(robot, rounds=rounds)
            elif part == "memory":
                out[part] = memory(robot, inverse, max_samples)
            elif part == "growth":
                out[part] = growth(robot, inverse, rounds)
            out[part]["bench_cpu_s"] = time.process_time() - start
    return out
