"""The command-line face of the study: ``delta-study run | describe | pipelines | bench | table | sweep | paper
| convergence | forward | report | html | stale | regress | baseline | control | size | design | compile``.

Degrees exist only here (plan and elevation angles); everything handed to the package is SI. Every
error is one line on stderr (``error: ...``) and a non-zero exit; output files are written atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path

from study.errors import StudyError
from study.delta.trajectory import LAWS, PATH_KINDS, PathSpec

EXIT_ERROR = 2
_DEFAULT_PATH = PathSpec()


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, like every other error
        raise StudyError(message)


def _add_path_args(p: argparse.ArgumentParser, sweep: bool = False) -> None:
    """The flags of ``PathSpec`` (defaults from it: the paper's path)."""
    d = _DEFAULT_PATH
    if not sweep:
        p.add_argument("--plan", type=float, default=d.plan, help="plan angle of the path or traverse (deg)")
        p.add_argument("--elevation", type=float, default=d.elevation,
                       help="elevation angle of the path, positive up (deg)")
    p.add_argument("--path", default=d.kind, metavar="line|cycle|csv:FILE",
                   help="a straight line (default), the pick-and-place cycle, or a CSV of t, x, y, z (s, m)")
    p.add_argument("--law", default=None,
                   help=f"motion law: {', '.join(LAWS)} (default: constant on a line, cycloidal on the cycle)")
    p.add_argument("--speed", type=float, default=d.speed, help="platform speed, law constant (m/s)")
    p.add_argument("--distance", type=float, default=d.distance, help="length of a rest-to-rest line (m)")
    p.add_argument("--duration", type=float, default=d.duration, help="duration of the path (s)")
    p.add_argument("--dt", type=float, default=d.dt, help="sample interval (s)")
    p.add_argument("--start", default=None, metavar="X,Y,Z", help="start point P(0) (m; default: home)")
    p.add_argument("--accel-fraction", type=float, default=d.accel_fraction,
                   help="law trapezoid: fraction of the time accelerating")
    p.add_argument("--cycle-height", type=float, default=d.cycle_height, help="pick-and-place cycle: up/down (m)")
    p.add_argument("--cycle-width", type=float, default=d.cycle_width, help="pick-and-place cycle: across (m)")
    p.add_argument("--max-samples", type=int, default=d.max_samples,
                   help="refuse paths with more samples than this (raise it deliberately)")
    if sweep:
        p.add_argument("--robot", action="append", default=None, metavar="NAME|FILE",
                       help="robot(s): a name from models/ (delta-study robots) or a TOML file (default d3s800)")
        p.add_argument("--payload", default="0", help="payloads KG[,KG...] added to the platform's mass (kg)")
    else:
        p.add_argument("--robot", default=None, metavar="NAME|FILE",
                       help="a name from models/ (delta-study robots) or a TOML file (default d3s800)")
        p.add_argument("--payload", type=float, default=0.0, help="payload added to the platform's mass (kg)")


def _robot(args):
    """The robot of ``--robot``, carrying ``--payload`` (kg) when one is given."""
    from study.delta.robot import with_payload
    from study.delta.library import load as load_robot
    robot = load_robot(args.robot)
    payload = getattr(args, "payload", 0.0)
    return with_payload(robot, payload) if isinstance(payload, float) and payload else robot


def _start(text: str | None):
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(abs(v) < 1e3 for v in values):
        raise StudyError(f"--start must be X,Y,Z in m (three finite numbers), got {text!r}")
    return values


def _path_spec(args, plan: float | None = None, elevation: float | None = None) -> PathSpec:
    """The PathSpec the path flags describe (``plan``/``elevation`` override the flags, for sweeps)."""
    kind, _, csv = args.path.partition(":")
    if kind not in PATH_KINDS or (kind == "csv") != bool(csv):
        raise StudyError(f"--path must be line, cycle or csv:FILE, got {args.path!r}")
    if args.law is not None and not args.law.strip():  # an empty --law was read as the default law
        raise StudyError(f"--law must name a motion law ({', '.join(LAWS)}), got {args.law!r}")
    law = args.law if args.law is not None else ("cycloidal" if kind == "cycle" else "constant")
    return PathSpec(kind=kind, law=law, plan=args.plan if plan is None else plan,
                    elevation=args.elevation if elevation is None else elevation, speed=args.speed,
                    distance=args.distance, duration=args.duration, dt=args.dt, start=_start(args.start),
                    accel_fraction=args.accel_fraction, cycle_height=args.cycle_height,
                    cycle_width=args.cycle_width, csv=csv, max_samples=args.max_samples)


def build_parser() -> argparse.ArgumentParser:
    from study.experiments.cases import MAX_CASES
    from study.experiments.design import DEFAULT_ELEVATIONS, DEFAULT_PLANS, PRESETS

    parser = _Parser(prog="delta-study", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run one pipeline on one path and write a tidy CSV")
    run.add_argument("--pipeline", required=True)
    run.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE")
    _add_path_args(run)
    run.add_argument("--out", required=True, help="output CSV (a provenance file FILE.json is written beside)")

    simulate = sub.add_parser("simulate", help="forward dynamics of a pipeline (mode=forward) under given "
                              "torques, from the path's start, at the path's samples; a tidy CSV")
    simulate.add_argument("--pipeline", required=True)
    simulate.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE")
    simulate.add_argument("--torque", required=True, metavar="FILE|reference",
                          help="'reference': the reference torques along the path's law; or a CSV with "
                               "t,tau1,tau2,tau3 (s, N m) or the t,chain,tau columns of a run output")
    simulate.add_argument("--step", type=float, default=None,
                          help="longest integrator step (s; default the pipeline's own)")
    _add_path_args(simulate)
    simulate.add_argument("--out", required=True, help="output CSV (a provenance file FILE.json is written beside)")

    describe = sub.add_parser("describe", help="the model's own counts of bodies, joints, constraints")
    describe.add_argument("--pipeline", required=True)
    describe.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE")
    describe.add_argument("--robot", default=None, metavar="NAME|FILE")
    describe.add_argument("--json", action="store_true", help="print JSON (default: a short text)")

    sub.add_parser("pipelines", help="list the pipelines, their variants, quantities and stated accuracy")
    sub.add_parser("robots", help="the robots of models/: home position and workspace extent")
    comp = sub.add_parser("compile", help="compile the study's numba kernels once (cached beside their modules)")
    comp.add_argument("--jobs", type=int, default=1, help="groups of kernels compiled side by side")

    maps = sub.add_parser("maps", help="workspace, conditioning and deviation maps of robots (results/maps/)")
    maps.add_argument("--robot", action="append", default=None, metavar="NAME", help="robot name(s) from models/")
    maps.add_argument("--out", default=None, help="results folder (default results/)")
    maps.add_argument("--jobs", type=int, default=1)
    maps.add_argument("--no-deviation", action="store_true", help="skip the deviation map (the slow part)")
    _add_store_args(maps)

    bench = sub.add_parser("bench", help="median microseconds per sample of each pipeline, in one run")
    bench.add_argument("--pipeline", action="append", default=None)
    bench.add_argument("--repeats", type=int, default=5, help="interleaved rounds of the per-sample timings")
    bench.add_argument("--rounds", type=int, default=None,
                       help="rounds of the forward, control and growth timings (default: each part's own, 2-3)")
    _add_path_args(bench)
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--out", default=None, help="also write the JSON to this file")
    bench.add_argument("--cold-compile", action=argparse.BooleanOptionalAction, default=True,
                       help="also time the compiled solver's kernels compiled afresh in a subprocess (~50 s)")
    for part, what in (("forward", "forward dynamics per simulated second (~3 CPU s)"),
                       ("control", "the closed loop per simulated second (~5 CPU s)"),
                       ("memory", "bytes per sample against the sample limit (~5 CPU s)"),
                       ("growth", "cost against samples per path and cases per sweep, and the simplified model inside "
                                  "a sweep against its own timer (~35 CPU s)")):
        bench.add_argument(f"--{part}", action=argparse.BooleanOptionalAction, default=None,
                           help=f"{what}; default: on for the whole bench, off with --pipeline")

    table = sub.add_parser("table", help="print a per-chain comparison of pipelines on one path")
    table.add_argument("--pipeline", action="append", default=None)
    _add_path_args(table)

    sweep = sub.add_parser("sweep", help="every pipeline and variant over a grid of paths, with metrics")
    sweep.add_argument("--preset", choices=tuple(PRESETS), default=None,
                       help="a named set of paths and pipelines of the study (no path or pipeline flags with it)")
    sweep.add_argument("--plan", default=DEFAULT_PLANS, help="plan angles START:STOP:STEP or a list (deg)")
    sweep.add_argument("--elevation", default=DEFAULT_ELEVATIONS, help="elevation angles DEG[,DEG...] (deg)")
    sweep.add_argument("--pipeline", action="append", default=None, metavar="NAME[:KEY=VALUE,...]")
    sweep.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                       help="applied to every chosen pipeline that has KEY")
    _add_path_args(sweep, sweep=True)
    sweep.add_argument("--jobs", type=int, default=1)
    sweep.add_argument("--max-cases", type=int, default=MAX_CASES, help="refuse sweeps with more cases")
    sweep.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler")
    sweep.add_argument("--out", default=None, help="output folder (default results/sweep)")
    sweep.add_argument("--store", default=None, metavar="DIR",
                       help="a case store: take the cases it holds (keyed by inputs and code), recompute a share "
                            "of them to check it, and rewrite it with this sweep's cases (make report: results/store)")
    sweep.add_argument("--store-check", type=float, default=None, metavar="FRACTION",
                       help="share of the cases taken from the store that are recomputed and compared "
                            "(at least one per pipeline and variant; default 0.05)")
    sweep.add_argument("--refresh-store", action="store_true",
                       help="compute every case anew (the local cache still serves) and rewrite the store")
    sweep.add_argument("--samples", action="store_true",
                       help="also write samples.csv.gz, every case's per-sample data (no case from the store)")
    paper = sub.add_parser("paper", help="the paper's path through every study choice, with figure data")
    paper.add_argument("--out", default=None, help="default results/paper")
    paper.add_argument("--robot", default=None)
    _add_store_args(paper)

    conv = sub.add_parser("convergence", help="error against dt on the paper's path")
    conv.add_argument("--out", default=None, help="default results/convergence")
    conv.add_argument("--robot", default=None)
    _add_store_args(conv)

    fwd = sub.add_parser("forward", help="forward dynamics of every engine: the open-loop cycle, error against "
                                         "the step, free-swing energy drift (results/forward/)")
    fwd.add_argument("--out", default=None, help="default results/forward")
    fwd.add_argument("--robot", default=None)
    _add_store_args(fwd)

    report = sub.add_parser("report", help="figures and report/report.md from results/")
    report.add_argument("--results", default=None)
    report.add_argument("--out", default=None, help="default report/")
    report.add_argument("--jobs", type=int, default=1, help="worker processes drawing the figures")

    html = sub.add_parser("html", help="report/index.html: the report as one self-contained page")
    html.add_argument("--report", default=None, help="report folder (default report/)")

    stale = sub.add_parser("stale", help="compare every number of a committed report with a regenerated one")
    stale.add_argument("--committed", required=True, help="the committed report.md (a copy of it)")
    stale.add_argument("--now", default=None, help="the regenerated report.md (default report/report.md)")

    regress = sub.add_parser("regress", help="rerun the reduced sweep and compare with the committed baseline")
    regress.add_argument("--baseline", default=None, help="baseline folder (default results/baseline)")
    regress.add_argument("--out", default=None, help="where the rerun goes (default results/regress)")
    regress.add_argument("--jobs", type=int, default=1)
    regress.add_argument("--robot", default=None)

    baseline = sub.add_parser("baseline", help="rewrite the committed baseline deliberately")
    baseline.add_argument("--reason", required=True, help="why the baseline changes (kept in its manifest)")
    baseline.add_argument("--jobs", type=int, default=1)
    baseline.add_argument("--robot", default=None)
    # closed-loop control (study.experiments.control): --law is the control law here, the path's motion
    # law is --motion-law
    control = sub.add_parser("control", help="closed loop: a controller on one model driving the exact plant",
                             conflict_handler="resolve")
    _add_path_args(control)
    control.add_argument("--law", default="computed-torque", help="control law: computed-torque or feedforward")
    control.add_argument("--motion-law", default=None, help="motion law of the path (the --law of other commands)")
    control.add_argument("--plant", default="reference", help="plant: reference (exact forward dynamics) or pinocchio")
    control.add_argument("--model", default="reference", metavar="NAME[:KEY=VALUE]",
                         help="controller model: reference, simplified[:rod_mass=...], lumped-mass[:split=...], gravity, none")
    control.add_argument("--bandwidth", type=float, default=20.0, help="natural frequency of the error dynamics (Hz)")
    control.add_argument("--damping", type=float, default=1.0, help="damping ratio of the error dynamics")
    control.add_argument("--rate", type=float, default=1000.0, help="controller sampling rate (Hz)")
    control.add_argument("--torque-limit", type=float, default=None, help="clip |tau| per arm (N m)")
    control.add_argument("--model-error", action="append", default=[], metavar="KEY=+20%",
                         help="a mass of [inertia] changed in the controller's robot only")
    control.add_argument("--out", default=None, help="output CSV (a provenance file FILE.json beside)")

    # motor sizing (study.experiments.sizing)
    size = sub.add_parser("size", help="motor sizing: each torque model's demands per chain, the fastest cycle")
    _add_path_args(size)
    size.add_argument("--no-fastest", action="store_true", help="skip the fastest-cycle search ([motors])")
    size.add_argument("--out", default=None, help="output CSV of the demands per model and chain")

    # the design and control study (study.experiments.design_study), choices from study.experiments.design
    design = sub.add_parser("design", help="sizing, mass sweep and closed-loop tracking over the cycle (results/design)")
    design.add_argument("--out", default=None, help="output folder (default results/design)")
    design.add_argument("--factors", default=None, metavar="F[,F...]", help="scales of each mass of [inertia]")
    design.add_argument("--payload-fractions", default=None, metavar="F[,F...]",
                        help="payloads as fractions of the rated payload")
    design.add_argument("--tracking-model", action="append", default=None, metavar="NAME[:KEY=VALUE]",
                        help="controller model(s) of the tracking table (default: every one of the study)")
    design.add_argument("--jobs", type=int, default=1, help="worker processes (the tables do not depend on it)")
    _add_store_args(design)
    return parser


def _add_store_args(p: argparse.ArgumentParser) -> None:
    """The step store's flags (study.experiments.step_store) of a computing step of the report."""
    p.add_argument("--store", default=None, metavar="DIR",
                   help="a store (make report: results/store): take the step's files from DIR/steps when they "
                        "were computed by this code on these inputs, else compute them and keep them there")
    p.add_argument("--refresh-store", action="store_true", help="compute the step anew and rewrite its stored copy")


def _step_store(args):
    """The step store of ``--store`` (None without it); ``--refresh-store`` needs one."""
    from study.experiments.step_store import StepStore

    if args.store is None:
        if args.refresh_store:
            raise StudyError("--refresh-store needs --store DIR")
        return None
    return StepStore(Path(args.store) / "steps")


def _taken(step) -> str:
    """The words a command prints after its output folder (``step``: a ``step_store.StepRun``): nothing when
    computed here, else where it was taken from."""
    from study.experiments.step_store import computed_date

    if not step.taken:
        return ""
    return (f" (taken from the step store {step.note['taken_from']}: computed {computed_date(step.note)} "
            "by this code)")


def _floats(flag: str, text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise StudyError(f"{flag} must be numbers separated by commas, got {text!r}") from None


def cmd_design(args) -> int:
    from study.experiments.design_study import DesignOptions, write_design
    from study.paths import DesignDir, ResultsDir

    given = {}
    if args.factors is not None:
        given["factors"] = _floats("--factors", args.factors)
    if args.payload_fractions is not None:
        given["payload_fractions"] = _floats("--payload-fractions", args.payload_fractions)
    if args.tracking_model:
        given["tracking_models"] = tuple(args.tracking_model)
    if args.jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {args.jobs}")
    import pandas as pd

    from study.experiments.step_store import run_step

    folder = DesignDir(args.out) if args.out else ResultsDir().design
    options = DesignOptions(**given)
    step = run_step(_step_store(args), "design", options.choices(), folder.root,
                    lambda out: write_design(out, options, jobs=args.jobs), refresh=args.refresh_store)
    if not step.taken:
        result = step.value
        cpu = result.cpu_seconds
        tracking = result.tracking
        print(f"design: sizing {len(result.sizing)} rows, mass sweep {len(result.sensitivity)}, tracking "
              f"{len(tracking)} -> {folder.root} ({sum(cpu.values()):.1f} s CPU: "
              + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()) + ")")
    else:
        tracking = pd.read_csv(folder.tracking, keep_default_na=False, na_values=[""])
        print(f"design -> {folder.root}{_taken(step)}")
    not_ok = tracking[tracking["status"] != "ok"]
    for row in not_ok.itertuples():
        print(f"warning: design: {row.plant} / {row.model} / masses {row.masses}: {row.status}: {row.message}",
              file=sys.stderr)
    return 0


def cmd_size(args) -> int:
    from study.experiments import sizing
    from study.io import check_output, write_csv

    if args.out is not None:
        if not args.out.endswith(".csv"):
            raise StudyError(f"--out must name a .csv file, got {args.out!r}")
        check_output(args.out)
    robot = _robot(args)
    spec = _path_spec(args)
    frame = sizing.demands(robot, spec.trajectory(robot))
    cycles = None
    if robot.motors is not None and not args.no_fastest:
        cycles = sizing.fastest_cycles(robot, spec)  # a cycle the motors cannot hold: one line, no file
    print(sizing.format_demands(frame))
    if cycles is not None:
        print(f"fastest cycle the motors allow (peak {robot.motors.peak_torque:g} N m, RMS "
              f"{robot.motors.rms_torque:g} N m, {robot.motors.top_speed:g} rad/s):")
        for row in cycles.itertuples():
            print(f"  {row.model:30s} {row.fastest_cycle:9.4f} s  {100 * row.fastest_cycle_error:+6.2f} %")
    if args.out is not None:
        write_csv(frame, args.out)
    return 0


def cmd_control(args) -> int:
    from argparse import Namespace

    from study.experiments import control
    from study.delta.library import load as load_robot
    from study.io import atomic_paths, check_output, dump_csv, dump_json
    from study.pipelines import study_packages
    from study.provenance import provenance

    options = control.ControlOptions(rate=args.rate, bandwidth=args.bandwidth, damping=args.damping,
                                     torque_limit=args.torque_limit)
    model_error = control.parse_model_error(args.model_error)
    control.parse_model(args.model)
    if args.law not in control.LAWS or args.plant not in control.PLANTS:
        bad = ("--law", args.law, control.LAWS) if args.law not in control.LAWS else ("--plant", args.plant, control.PLANTS)
        raise StudyError(f"{bad[0]} {bad[1]!r} unknown; known: {', '.join(bad[2])}")
    targets = []
    if args.out is not None:
        if not args.out.endswith(".csv"):
            raise StudyError(f"--out must name a .csv file, got {args.out!r}")
        targets = [args.out, args.out[:-4] + ".json"]
        for target in targets:
            check_output(target)
    robot = load_robot(args.robot)  # the payload goes to the plant only
    spec = _path_spec(Namespace(**{**vars(args), "law": args.motion_law}))
    result = control.simulate(robot, spec.trajectory(robot), args.model, args.law, options, model_error,
                              args.payload, args.plant)
    print(control.format_summary(result))
    if targets:
        with atomic_paths(*targets) as (csv_tmp, json_tmp):
            dump_csv(result.to_frame(), csv_tmp)
            dump_json({"plant": result.plant, "model": result.model, "law": result.law, "status": result.status,
                       "message": result.message, "summary": result.summary(), "options": result.options,
                       "robot": robot.to_dict(), "provenance": provenance(study_packages())}, json_tmp)
    if result.status != "ok":
        print(f"warning: control: {result.status}: {result.message}", file=sys.stderr)
    return 0


def _trajectory(args, robot):
    return _path_spec(args).trajectory(robot)


def _pipeline_and_variant(args) -> tuple[str, dict[str, str]]:
    """``--pipeline NAME[:KEY=VALUE,...]`` and ``--variant KEY=VALUE`` (as ``sweep`` reads them) as one
    pipeline name and its variant; a key given twice, in either or across both, is refused in one line."""
    from study.experiments.cases import PipelineChoice, parse_variants

    choice = PipelineChoice.parse(args.pipeline)
    extra = parse_variants(args.variant)
    both = sorted(set(extra) & {k for k, _ in choice.overrides})
    if both:
        raise StudyError(f"variant key {both[0]!r} is given twice, in --pipeline {args.pipeline!r} and in --variant")
    return choice.name, {**dict(choice.overrides), **extra}


def _write_run(args, result, robot, out_csv: str, out_json: str, **facts) -> int:
    """A run's samples (CSV) and its metadata (JSON: pipeline, variant, status, path, robot, options,
    timings, provenance, and ``facts``), both files or neither: renamed into place only once both are
    written. A non-ok status is a warning on stderr."""
    from study.experiments.cases import path_fields
    from study.io import atomic_paths, dump_csv, dump_json
    from study.pipelines import study_packages
    from study.provenance import provenance

    meta = {"pipeline": result.pipeline, "variant": result.variant, "status": result.status,
            "message": result.message, **facts,
            "path": {**path_fields(_path_spec(args)), "units": "deg for plan and elevation, else SI"},
            "robot": robot.to_dict(), "options": result.options, "setup_seconds": result.setup_seconds,
            "us_per_sample": result.us_per_sample, "provenance": provenance(study_packages())}
    with atomic_paths(out_csv, out_json) as (csv_tmp, json_tmp):
        dump_csv(result.to_frame(), csv_tmp)
        dump_json(meta, json_tmp)
    if result.status != "ok":
        print(f"warning: {result.pipeline} [{result.variant_label}]: {result.status}: {result.message}",
              file=sys.stderr)
    return 0


def cmd_run(args) -> int:
    from study.io import check_output
    from study.pipelines import run_pipeline

    if not args.out.endswith(".csv"):
        raise StudyError(f"--out must name a .csv file, got {args.out!r}")
    out_csv, out_json = args.out, args.out[:-4] + ".json"
    for target in (out_csv, out_json):  # refuse a folder, device or link before the run, not after it
        check_output(target)
    robot = _robot(args)
    trajectory = _trajectory(args, robot)
    name, variant = _pipeline_and_variant(args)
    result = run_pipeline(name, robot, trajectory, variant)
    return _write_run(args, result, robot, out_csv, out_json)


def _forward_replace(options, **changes):
    """``replace`` on a forward run's settings: the options themselves, or their ``forward`` part (the
    engines whose options serve both modes)."""
    from dataclasses import replace

    nested = getattr(options, "forward", None)
    return replace(options, forward=replace(nested, **changes)) if nested is not None else replace(options, **changes)


def cmd_simulate(args) -> int:
    """``run`` in mode=forward with the torques of ``--torque`` (the reference's or a file's)."""
    from study.delta.forward import read_torque_csv
    from study.experiments.cases import parse_variants
    from study.io import check_output
    from study.pipelines import get_spec, pipeline_names, run_pipeline

    if not args.out.endswith(".csv"):
        raise StudyError(f"--out must name a .csv file, got {args.out!r}")
    out_csv, out_json = args.out, args.out[:-4] + ".json"
    for target in (out_csv, out_json):
        check_output(target)
    spec = get_spec(args.pipeline)
    if "forward" not in spec.variants.get("mode", ()) or spec.forward_options is None:
        with_forward = ", ".join(n for n in pipeline_names() if get_spec(n).forward_options is not None)
        raise StudyError(f"pipeline {args.pipeline!r} has no forward mode (pipelines with one: {with_forward})")
    variant = {**parse_variants(args.variant), "mode": "forward"}  # a key given twice is refused
    options = spec.forward_options()
    if args.step is not None:
        if not (args.step > 0 and math.isfinite(args.step)):
            raise StudyError(f"--step must be a positive number of seconds, got {args.step!r}")
        options = _forward_replace(options, step=args.step)
    if args.torque != "reference":
        options = _forward_replace(options, torque=read_torque_csv(args.torque))
    robot = _robot(args)
    trajectory = _trajectory(args, robot)
    result = run_pipeline(args.pipeline, robot, trajectory, variant, options)
    return _write_run(args, result, robot, out_csv, out_json, torque=args.torque)


def cmd_describe(args) -> int:
    from study.delta.library import load as load_robot
    from study.pipelines import describe_pipeline

    name, variant = _pipeline_and_variant(args)
    info = describe_pipeline(name, load_robot(args.robot), variant)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for key, value in info.items():
            print(f"{key:12s} {value}")
    return 0


def cmd_bench(args) -> int:
    from study.experiments.bench import study_bench
    from study.io import write_json

    robot = _robot(args)
    from study.experiments.bench import PARTS
    chosen = {p: getattr(args, p) for p in PARTS}
    parts = None if all(v is None for v in chosen.values()) else \
        [p for p, v in chosen.items() if v or (v is None and args.pipeline is None)]
    out = study_bench(robot, _trajectory(args, robot), args.pipeline, args.repeats, args.cold_compile, parts,
                      args.max_samples, args.rounds)
    if args.out:
        write_json(out, args.out)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for section, entries in (("kinematics", out), ("torques", out.get("torques", {}))):
            print(f"{section}:")
            for name, entry in entries.items():
                if not isinstance(entry, dict) or "us_per_sample" not in entry:
                    continue
                extra = (f"  ({entry['ratio_to_bare_solve_66']:.2f} x bare solve)"
                         if "ratio_to_bare_solve_66" in entry else "")
                print(f"  {name:28s} {entry['us_per_sample']:10.2f} us/sample{extra}")
        for part, key in (("forward", "choices"), ("control", "cases")):
            entries = {k: v for k, v in out.get(part, {}).get(key, {}).items() if "cpu_s_per_simulated_s" in v}
            if entries:
                print(f"{part}:")
            for name, entry in entries.items():
                print(f"  {name:48s} {entry['cpu_s_per_simulated_s']:8.3f} CPU s per simulated s")
        memory = out.get("memory", {})
        if memory.get("pipelines"):
            print("memory:")
        for name, entry in memory.get("pipelines", {}).items():
            print(f"  {name:28s} {entry['bytes_per_sample']:10.0f} bytes/sample")
        if "verdict" in memory:
            print(f"  {memory['verdict']}")
        growth = out.get("growth", {})
        if growth.get("samples"):
            print("growth:")
        for name, entry in growth.get("samples", {}).get("pipelines", {}).items():
            if entry["slope"] is not None:
                print(f"  {name:28s} exponent {entry['slope']:.2f} over {entry['samples']} samples"
                      + (" (superlinear)" if entry["superlinear"] else ""))
        if growth.get("cases", {}).get("slope") is not None:
            print(f"  {'sweep':28s} exponent {growth['cases']['slope']:.2f} over {growth['cases']['cases']} cases"
                  + (" (superlinear)" if growth["cases"]["superlinear"] else ""))
        for name, entry in growth.get("in_sweep", {}).get("pipelines", {}).items():
            print(f"  {name + ' in a sweep':28s} {entry['in_sweep_us_per_sample']:10.1f} us/sample, "
                  f"{entry['ratio']:.2f} x its own {entry['own_us_per_sample']:.1f} (rounds "
                  + ", ".join(f"{r:.2f}" for r in entry["ratios"]) + ")")
    return 0


def cmd_pipelines(args) -> int:
    from study.pipelines import get_spec, pipeline_names

    for name in pipeline_names():
        spec = get_spec(name)
        variants = "; ".join(f"{k}={'/'.join(v)}" for k, v in spec.variants.items()) or "no variants"
        accuracy = spec.stated_accuracy(spec.defaults())
        print(f"{name:14s} {spec.summary}")
        print(f"{'':14s} variants: {variants}; computes {', '.join(spec.quantities)}; "
              f"default accuracy: {accuracy.text() if accuracy else 'none stated'}")
    return 0


def cmd_robots(args) -> int:
    from study.delta.library import describe_robots

    print(describe_robots().to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    return 0


def cmd_compile(args) -> int:
    from study.experiments.warm import compile_kernels

    seconds = compile_kernels(args.jobs)
    print("compiled kernels: " + ", ".join(f"{group} {s:.1f} s" for group, s in seconds.items()))
    return 0


def cmd_maps(args) -> int:
    from study.experiments.maps import compute_maps
    from study.experiments.workers import worker_pool
    from study.experiments.step_store import run_step
    from study.paths import RESULTS, maps_dir
    from study.delta.library import load, robot_names

    if args.jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {args.jobs}")
    names = args.robot or ["d3s800"]
    for name in names:
        if name not in robot_names():
            raise StudyError(f"--robot {name!r} is not a robot of models/; known: {', '.join(robot_names())}")
    store, results = _step_store(args), Path(args.out or RESULTS)
    with worker_pool(args.jobs) as pool:  # one pool for every robot: its workers start once
        for name in names:
            robot, folder = load(name), maps_dir(results, name).root

            def compute(out, robot=robot, name=name):
                return compute_maps(robot, name, out, deviation=not args.no_deviation, jobs=args.jobs, pool=pool)

            step = run_step(store, f"maps/{name}", {"robot": robot.to_dict(), "name": name,
                                                    "deviation": not args.no_deviation}, folder, compute,
                            refresh=args.refresh_store)
            if step.taken:
                print(f"maps of {name} -> {folder}{_taken(step)}")
                continue
            run = step.value
            print(f"maps of {name} -> {folder} (working height {run.working_height:.4f} m; "
                  + ", ".join(f"{k} {v:.1f} s" for k, v in run.seconds.items()) + ")")
    return 0


def cmd_table(args) -> int:
    """Per-chain max |d theta| and |d omega| of each pipeline against the loop closure, on one path."""
    from study.experiments.cases import path_label
    from study.experiments.compare import compare, reference_run
    from study.pipelines import REFERENCE, get_spec, pipeline_names

    robot = _robot(args)
    spec = _path_spec(args)
    trajectory = spec.trajectory(robot)
    reference = reference_run(robot, trajectory)
    print(f"path: {path_label(spec)} ({trajectory.n} samples); errors against {REFERENCE}")
    print(f"{'pipeline':28s} {'chain':>5s} {'max|dtheta| rad':>16s} {'max|domega| rad/s':>18s} "
          f"{'peak|omega|':>12s} {'us/sample':>10s}  status")
    for name in args.pipeline or pipeline_names():
        comparison = compare(robot, trajectory, name, reference=reference, record=False)
        result = comparison.result
        label = get_spec(name).short_label(result.variant)
        for row in comparison.metrics.itertuples():
            print(f"{label:28s} {row.chain:5d} {row.max_abs_theta_error:16.3e} {row.max_abs_omega_error:18.3e} "
                  f"{row.peak_omega:12.4f} {result.us_per_sample:10.1f}  {result.status}")
    return 0


def _given_path_flags(args) -> list[str]:
    """The path and pipeline flags given with a value other than their default (refused with --preset)."""
    from study.experiments.design import DEFAULT_ELEVATIONS, DEFAULT_PLANS
    d = _DEFAULT_PATH
    defaults = {"pipeline": None, "variant": [], "plan": DEFAULT_PLANS, "elevation": DEFAULT_ELEVATIONS,
                "path": d.kind, "law": None, "speed": d.speed, "max_samples": d.max_samples, "distance": d.distance, "duration": d.duration,
                "dt": d.dt, "start": None, "accel_fraction": d.accel_fraction, "cycle_height": d.cycle_height,
                "cycle_width": d.cycle_width, "payload": "0"}
    return ["--" + k.replace("_", "-") for k, v in defaults.items() if getattr(args, k) != v]


def cmd_sweep(args) -> int:
    from study.delta.library import load_robots
    from study.experiments import design, sweep as sw
    from study.paths import SWEEP

    robots = load_robots(args.robot)
    if args.preset:
        given = _given_path_flags(args)
        if given:
            raise StudyError(f"--preset fixes the paths, pipelines and variants; drop {given[0]} or the preset")
        cases = design.preset_cases(args.preset, robots, max_cases=args.max_cases)
    else:
        cases = sw.grid_cases(args.pipeline, args.variant, args.plan, args.elevation,
                              lambda plan, elevation: _path_spec(args, plan=plan, elevation=elevation),
                              args.payload, robots, args.max_cases, one_path=args.path.startswith("csv"))
    out = args.out or str(SWEEP.root)
    options = dict(vars(args))
    if args.store is None and (args.store_check is not None or args.refresh_store):
        raise StudyError("--store-check and --refresh-store need --store DIR")
    check = sw.DEFAULT_CHECK_FRACTION if args.store_check is None else args.store_check
    result = sw.sweep(cases, robots, out, jobs=args.jobs, scheduler=args.scheduler, options=options,
                      store=args.store, store_check=check, refresh_store=args.refresh_store, samples=args.samples)
    from_store = (f", {result.n_restored} from the store {args.store}, {result.n_checked} of them recomputed and "
                  "agreeing" if result.n_restored else "")
    print(f"sweep: {result.n_cases} cases ({result.n_run} run, {result.n_cached} cached{from_store}, "
          f"{result.n_failed} failed) in {result.seconds:.1f} s -> {result.out_dir}/metrics.csv")
    for line in result.failures[:10]:
        print(f"  failed: {line}")
    return 0


def cmd_regress(args) -> int:
    from study.delta.library import load as load_robot
    from study.experiments import baseline as bl, regress as rg
    from study.paths import BASELINE, SweepDir

    comparison, had_spread = bl.regress(load_robot(args.robot), SweepDir(args.baseline) if args.baseline
                                        else BASELINE, args.out, jobs=args.jobs)
    if not had_spread:
        print(f"note: no {rg.SPREAD_FILE} beside the baseline: the declared tolerances alone (make baseline "
              "measures the spread)")
    print(rg.format_report(comparison))
    return 0 if comparison.ok else 1


def cmd_baseline(args) -> int:
    from study.delta.library import load as load_robot
    from study.experiments import baseline as bl
    from study.paths import BASELINE

    if not args.reason.strip():  # before the robot is read or anything runs
        raise StudyError("--reason must say why the baseline changes")
    rows = bl.rewrite(load_robot(args.robot), args.reason, jobs=args.jobs, robot_arg=args.robot)
    print(f"baseline: {rows} rows -> {BASELINE.metrics}, spread -> {BASELINE.root / bl.rg.SPREAD_FILE} "
          f"({args.reason})")
    return 0


def cmd_paper(args) -> int:
    from study.experiments.paper_path import write_paper_data
    from study.delta.library import load as load_robot
    from study.experiments.step_store import run_step
    from study.paths import ResultsDir

    robot, out = load_robot(args.robot), Path(args.out or ResultsDir().paper.root)
    step = run_step(_step_store(args), "paper", {"robot": robot.to_dict()}, out,
                    lambda folder: write_paper_data(robot, folder), refresh=args.refresh_store)
    print(f"paper path: every study choice -> {out}{_taken(step)}")
    return 0


def cmd_convergence(args) -> int:
    from study.experiments.convergence import write_convergence
    from study.delta.library import load as load_robot
    from study.experiments.step_store import run_step
    from study.paths import ConvergenceDir, ResultsDir

    folder = ConvergenceDir(args.out) if args.out else ResultsDir().convergence
    robot = load_robot(args.robot)
    step = run_step(_step_store(args), "convergence", {"robot": robot.to_dict()}, folder.root,
                    lambda out: write_convergence(robot, out), refresh=args.refresh_store)
    print(f"convergence in dt -> {folder.table}{_taken(step)}")
    return 0


def cmd_forward(args) -> int:
    from study.delta.library import load as load_robot
    from study.experiments.forward_study import write_forward_study
    from study.experiments.step_store import run_step
    from study.paths import ForwardDir, ResultsDir

    folder = ForwardDir(args.out) if args.out else ResultsDir().forward
    robot = load_robot(args.robot)
    step = run_step(_step_store(args), "forward", {"robot": robot.to_dict()}, folder.root,
                    lambda out: write_forward_study(robot, out), refresh=args.refresh_store)
    print(f"forward dynamics -> {folder.root}{_taken(step)}")
    return 0


def cmd_html(args) -> int:
    from study.report.html import write_html
    from study.paths import REPORT

    print(f"html -> {write_html(args.report or REPORT)}")
    return 0


def cmd_stale(args) -> int:
    from study.paths import ReportDir
    from study.report.stale import check_files

    try:
        found = check_files(args.committed, args.now or ReportDir().report)
    except FileNotFoundError as exc:
        raise StudyError(f"no report at {exc.filename}") from None
    if not found:
        print("report: every number of the committed report is current")
        return 0
    print(f"report: {len(found)} stale numbers or lines (regenerate with make report and commit report/):")
    for item in found[:50]:
        print(f"  {item}")
    return 1


def cmd_report(args) -> int:
    from study.paths import REPORT, RESULTS
    from study.report.writer import write_report

    if args.jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {args.jobs}")
    try:
        path = write_report(args.results or RESULTS, args.out or REPORT, jobs=args.jobs)
    except FileNotFoundError as exc:
        raise StudyError(f"report input missing ({exc.filename}); run 'make report' for the whole chain") from None
    print(f"report -> {path}")
    return 0


COMMANDS = {"run": cmd_run, "describe": cmd_describe, "pipelines": cmd_pipelines, "robots": cmd_robots,
            "compile": cmd_compile,
            "simulate": cmd_simulate, "maps": cmd_maps, "bench": cmd_bench,
            "table": cmd_table, "sweep": cmd_sweep, "paper": cmd_paper, "convergence": cmd_convergence,
            "forward": cmd_forward,
            "report": cmd_report, "html": cmd_html, "stale": cmd_stale, "regress": cmd_regress, "baseline": cmd_baseline,
            "control": cmd_control, "size": cmd_size, "design": cmd_design}


EXIT_INTERNAL = 3  # a bug of ours, not the user's input
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention


def _one_line(text: str) -> str:
    """A message folded onto one line (engine messages, e.g. MuJoCo's, span several)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _warnings_note(caught: list) -> str:
    """One line summing up the warnings recorded during a command ('' when there were none).

    numpy reports overflow and invalid values as RuntimeWarnings, two lines each on stderr; a runaway
    input printed ten of them before its error. They are counted and the first is named instead; the
    pipelines' own indicators of accuracy (statuses, messages) are computed under ``np.errstate`` and
    are not affected by this recording.
    """
    if not caught:
        return ""
    first = caught[0]
    where = f"{os.path.basename(first.filename)}:{first.lineno}"
    return (f"{len(caught)} warning{'s' if len(caught) > 1 else ''} while running (first: "
            f"{first.category.__name__}: {_one_line(first.message)} at {where}); set DELTA_STUDY_DEBUG=1 to see each")


def main(argv: list[str] | None = None) -> int:
    """Run one command; every outcome other than success is one line on stderr and a non-zero exit.

    Exit codes: 0 success (1: ``regress`` found drift), 2 (EXIT_ERROR) an input or environment the user
    can fix (a StudyError, a file the OS refuses, too little memory), 3 (EXIT_INTERNAL) an unexpected
    exception, i.e. a bug of ours, 130 interrupted. Warnings raised while the command runs are not
    printed one by one but summed up in one line (``DELTA_STUDY_DEBUG=1`` shows them and any traceback).
    """
    debug = bool(os.environ.get("DELTA_STUDY_DEBUG"))
    from study.blas import one_thread

    # One BLAS thread for the whole command (sweep workers get the same through their environment); a
    # thread count the user set wins (study.blas: why, and what it measured).
    with one_thread(), warnings.catch_warnings(record=not debug) as caught:
        caught = caught if caught is not None else []
        try:
            args = build_parser().parse_args(argv)
            started = _clock()
            code = COMMANDS[args.command](args)
            if code == 0 and os.environ.get(TIMING_ENV):
                _record_timing(Path(os.environ[TIMING_ENV]), args.command, argv, started)
        except StudyError as exc:
            return _fail(f"error: {_one_line(exc)}", caught, EXIT_ERROR)
        except KeyboardInterrupt:
            return _fail("error: interrupted", [], EXIT_INTERRUPTED)
        except BrokenPipeError:  # the reader of stdout went away (``| head``): nothing left to say
            _silence_stdout()
            return EXIT_ERROR
        except MemoryError:
            return _fail("error: out of memory; the run is too large for this machine (fewer samples or "
                         "cases)", caught, EXIT_ERROR)
        except OSError as exc:  # a file or folder the operating system refuses: the user's to fix
            what = f"cannot access {exc.filename}" if exc.filename is not None else "the system refused"
            return _fail(f"error: {what}: {_one_line(exc.strerror or exc)}", caught, EXIT_ERROR)
        except Exception as exc:  # an engine or library failure the code did not anticipate: still one line
            if debug:
                raise
            return _fail(f"error: internal error, a bug in delta-study ({type(exc).__name__}: {_one_line(exc)}); "
                         "set DELTA_STUDY_DEBUG=1 for the traceback", caught, EXIT_INTERNAL)
        note = _warnings_note(caught)
        if note:
            print(f"warning: {note}", file=sys.stderr)
        return code


#: When set (to a folder; ``make report`` sets results/timing), every command that succeeds writes
#: FOLDER/COMMAND.json: its wall and CPU seconds (its own and its reaped worker processes'), so that the
#: report can say what each of its steps cost in this run.
TIMING_ENV = "DELTA_STUDY_TIMING"


def _clock() -> tuple[float, float]:
    import resource
    import time

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.monotonic(), own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _record_timing(folder: Path, command: str, argv: list[str] | None, started: tuple[float, float]) -> None:
    import datetime

    from study.io import write_json

    wall, cpu = (now - then for now, then in zip(_clock(), started))
    folder.mkdir(parents=True, exist_ok=True)
    write_json({"command": command, "argv": list(sys.argv[1:] if argv is None else argv), "wall_s": wall,
                "cpu_s": cpu, "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")},
               folder / f"{command}.json")


def _fail(line: str, caught: list, code: int) -> int:
    """Print the one error line (with the warnings that came before it, if any) and return ``code``."""
    note = _warnings_note(caught)
    print(f"{line} [{note}]" if note else line, file=sys.stderr)
    return code


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that Python's final flush does not fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
