"""Sweeps: every case (``study.experiments.cases``), its per-chain metrics against the loop closure, cached.

Each finished case is cached under ``DIR/cases/`` by a hash of its inputs (the case, the robot's
parameters, and a fingerprint of the package versions and of the code that case runs: the study's core and
the pipeline's own declared sources), so an interrupted sweep resumes where it stopped and a rerun with the
same inputs does no work. A case that fails is recorded (``status``, ``message``) and the sweep goes on.

What a table promises:

- One sweep at a time per folder: a lock (``DIR/.lock``, ``fcntl.flock``) is held for the whole sweep; a
  second sweep on the same folder refuses in one line.
- A cached case is used only if its checksums verify: each case's files are listed, with their SHA-256 and
  row counts, in ``KEY.done.json``, written last. A corrupt, cut or edited case is recomputed (and said once).
- The aggregate tables are vouched for by the manifest (the digest of the requested case keys, the SHA-256
  and row count of each table); a rerun keeps them only if all of that verifies, and rebuilds them otherwise.
  The manifest is removed before the tables are rewritten and written after them, so a sweep killed half-way
  never leaves a manifest that vouches for another sweep's tables.
- Every input (payloads, robots, a CSV path's file, the case keys) is checked before the folder is made; a
  sweep that fails before it has stored a case (an unreachable scheduler, a full disk, Ctrl-C) removes the
  lock, ``cases/`` and the folder it made. A cached file or a table that is not a regular file (a FIFO, a
  link, a device) is never opened: it is recomputed or rebuilt in place of what was there.
- Stale temporary files of the folder are removed at the start (the lock guarantees they are orphans);
  worker processes die with their parent and ignore Ctrl-C (the parent alone reports it, in one line).

Outputs in ``DIR`` (``study.paths.SweepDir``): ``metrics.csv`` (one row per case and chain),
``samples.csv.gz`` (tidy per-sample data with the reference beside it), ``paper_comparison.csv`` (the study's
declared pairing per chain, ``design.PAPER_COMPARISON``: simplified against the typical model) and
``manifest.json`` (provenance).
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import os
import sys
import time
from collections.abc import Mapping
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from study.experiments.cases import (CASE_KEY, N_CHAINS, PATH_COLUMNS, Case, PipelineChoice, check_path_file,
                                    parse_variants, path_label, row_variant, variant_columns)
from study.errors import StudyError, VariantError
from study.io import atomic_path, read_metrics, sha256_file, write_csv, write_json
from study.experiments.design import PAPER_COMPARISON, PairComparison
from study.experiments.metrics import METRIC_UNITS, pair_metrics
from study.delta.robot import Robot
from study.paths import BASELINE, SweepDir
from study.pipelines import get_spec, study_packages
from study.pipelines.result import variant_label
from study.provenance import provenance
from study.experiments.sweep.cache import (CacheEntry, aggregates_verify, cases_digest, code_fingerprint, folder_lock,
                                          read_samples, remove_irregular, remove_stale_temporaries)
from study.experiments.sweep.execute import RESULT_COLUMNS, SAMPLE_VALUES, Progress, robot_of, run_cases
from study.experiments.regress import SPREAD_FILE
from study.experiments.sweep.store import (DEFAULT_CHECK_FRACTION, CaseStore, StoreDir, check_sample, disagreement,
                                          labels_of, read_store, write_store)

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
    n_recomputed: int = 0
    n_restored: int = 0  # cases taken from the case store
    n_checked: int = 0  # of those, recomputed and compared with it


def _metrics_frame(frames: list[pd.DataFrame]) -> pd.DataFrame:
    """Every case's metrics in one table, the columns in a fixed order (variant columns sorted; a variant
    column no case has a value in, which rows of a store's wider table bring, is not one of this sweep)."""
    metrics = pd.concat(frames, ignore_index=True)
    v_cols = variant_columns(metrics.columns)
    for c in v_cols:
        metrics[c] = metrics[c].fillna("")
    v_cols = [c for c in v_cols if (metrics[c] != "").any()]
    columns = ["label", *CASE_KEY, *v_cols, *PATH_COLUMNS, "chain", *RESULT_COLUMNS, "case"]
    return metrics.reindex(columns=columns)


def _write_samples(entries: list[CacheEntry], metrics: pd.DataFrame, v_cols: list[str], target: Path) -> int:
    """Stream every case's samples into one gzip CSV, case by case (the main process never holds them
    all). Each case's own columns (``case``, ``label``, ``CASE_KEY``, ``v_*``, ``PATH_COLUMNS``) are
    written as one prefix per row, taken from its metrics, before its per-sample values (shortest
    round-trip text). gzip level 1: the file is read back whole, and level 6 cost 1.7 x the time."""
    case_columns = ["case", "label", *CASE_KEY, *v_cols, *PATH_COLUMNS]
    first = metrics.drop_duplicates("case").set_index("case")
    rows = 0
    with atomic_path(target) as tmp, gzip.open(tmp, "wt", compresslevel=1, newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow([*case_columns, *SAMPLE_VALUES])
        for entry in entries:
            samples = read_samples(entry.samples)
            if not len(samples):
                continue
            row = first.loc[entry.key]
            prefix = [entry.key, *("" if pd.isna(row[c]) else row[c] for c in case_columns[1:])]
            body = samples.to_csv(index=False, header=False, lineterminator="\n")
            head = io.StringIO()
            csv.writer(head, lineterminator="").writerow(prefix)
            fh.write("".join(head.getvalue() + "," + line + "\n" for line in body.splitlines()))
            rows += len(samples)
    return rows


def grid_pairs(keyed: Mapping[str, Case], pairing: PairComparison = PAPER_COMPARISON) -> list[tuple[str, str]]:
    """The (subject key, against key) pairs of ``pairing`` on this grid, from the cases alone (before any
    is run): each case of ``pairing.subject`` with the case of ``pairing.against`` on the same robot, path and
    payload. ``paper_comparison`` evaluates exactly these (a pair whose case failed gives no rows)."""
    against = pairing.against
    typical_variant = variant_label(against.resolved())
    where = lambda c: (c.robot, path_label(c.path), c.payload)  # noqa: E731
    typical_of = {where(c): k for k, c in keyed.items()
                  if c.pipeline == against.name and c.variant_label == typical_variant}
    return [(k, typical_of[where(c)]) for k, c in keyed.items()
            if c.pipeline == pairing.subject and where(c) in typical_of]


def paper_comparison(entries: list[CacheEntry], metrics: pd.DataFrame, pairing: PairComparison = PAPER_COMPARISON,
                     stored: Mapping[tuple[str, str], pd.DataFrame] | None = None
                     ) -> tuple[pd.DataFrame, dict[tuple[str, str], pd.DataFrame]]:
    """Every variant of ``pairing.subject`` against ``pairing.against`` on each shared path, per chain (the
    study's declared pairing, ``study.experiments.design.PAPER_COMPARISON``: simplified against the typical
    model, the paper's Figures 6-7 as numbers). Linear in the number of cases: the other choice's samples
    are read once per path. A pair in ``stored`` (the case store's) is taken as stored, not recomputed.
    Returns the table and its rows per evaluated pair (subject key, against key)."""
    columns = ["label", "variant", "robot", "path", "plan", "elevation", "chain", "max_abs_theta_difference",
               "max_abs_omega_difference"]
    stored = stored or {}
    by_key = {e.key: e for e in entries}
    cases = metrics.drop_duplicates("case")
    against = pairing.against
    typical = cases[(cases.pipeline == against.name) & (cases.variant == variant_label(against.resolved()))
                    & (cases.status != "failed")]
    typical_of = {(r.robot, r.path, r.payload): r.case for r in typical.itertuples()}
    rows = {}
    cols = ["t", "chain", "theta", "omega"]
    read = lambda key: read_samples(by_key[key].samples, cols)  # noqa: E731
    loaded: dict[str, pd.DataFrame] = {}
    for r in cases[(cases.pipeline == pairing.subject) & (cases.status != "failed")].itertuples():
        other = typical_of.get((r.robot, r.path, r.payload))
        if other is None:
            continue
        if (r.case, other) in stored:
            rows[(r.case, other)] = stored[(r.case, other)].reindex(columns=columns)
            continue
        if other not in loaded:
            loaded = {other: read(other)}  # cases come path by path: keep one typical table at a time
        pair = pair_metrics(read(r.case), loaded[other])
        for name, value in (("elevation", r.elevation), ("plan", r.plan), ("path", r.path),
                            ("robot", r.robot), ("variant", r.variant), ("label", r.label)):
            pair.insert(0, name, value)
        rows[(r.case, other)] = pair.reindex(columns=columns)
    table = pd.concat(rows.values(), ignore_index=True) if rows else pd.DataFrame(columns=columns)
    return table, rows


def sweep(cases: list[Case], robot: Robot | Mapping[str, Robot], out_dir: str | Path, jobs: int = 1,
          scheduler: str | None = None, progress: bool | None = None, options: dict | None = None,
          store: str | Path | None = None, store_check: float = DEFAULT_CHECK_FRACTION,
          refresh_store: bool = False, samples: bool = False) -> SweepResult:
    """Run (or take from the verified cache) every case, then write the aggregate tables and the manifest.

    Parameters
    ----------
    robot : Robot or mapping of name to Robot
        The robot(s) the cases name (``Case.robot``; a single robot serves cases with its name or none).
    jobs : int
        Parallel worker processes on this machine (capped at the number of cases to run; ignored with
        ``scheduler``).
    scheduler : str, optional
        Address of an existing Dask distributed scheduler (optional extra ``delta-study[dask]``).
    progress : bool, optional
        Show a progress line; default: when stderr is a terminal.
    options : dict
        What the user asked for (written into the manifest).
    store : path, optional
        A case store (``study.experiments.sweep.store``): cases found there by key are taken from it, a
        ``store_check`` share of them (at least one per label) recomputed and compared first; at the end
        the store is rewritten with this sweep's cases (unchanged files stay untouched).
    refresh_store : bool
        Compute every case anew (the local cache still serves) and rewrite the store from them.
    samples : bool
        Also write ``samples.csv.gz`` (every case's per-sample data): every case is then computed here or
        taken from the local cache, none from the store (it keeps no samples).
    """
    if not isinstance(jobs, int) or jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {jobs}")
    if not cases:
        raise StudyError("no cases to run")
    robots = {robot.name: robot} if isinstance(robot, Robot) else dict(robot)
    if isinstance(robot, Robot):
        cases = [c if c.robot else Case(c.pipeline, c.variant, c.path, robot.name, c.payload) for c in cases]
    unknown = sorted({c.robot for c in cases} - set(robots))
    if unknown:
        raise StudyError(f"cases name robot {unknown[0]!r}, which was not given")
    # Every input is checked before the folder is made: a sweep refused here leaves nothing behind.
    for case in dict.fromkeys(Case("", (), c.path, c.robot, c.payload) for c in cases):
        robot_of(case, robots)  # a negative payload, or a payload on a robot without its mass model
        check_path_file(case.path)  # a CSV path: a regular file of bounded size that parses
    fingerprints = {name: code_fingerprint(name) for name in dict.fromkeys(c.pipeline for c in cases)}
    keyed = {case.key(robots[case.robot], fingerprints[case.pipeline]): case for case in cases}
    folder = SweepDir(Path(out_dir))
    start = time.monotonic()
    store_dir = StoreDir(Path(store)) if store is not None else None
    check_sample({}, store_check, "")  # the fraction is checked before anything is made
    with _removed_if_nothing_stored(folder) as stored:
        plan = _Plan(keyed, store_dir, store_check, refresh_store, samples)
        result = _sweep_in(folder, plan, robots, fingerprints, jobs, scheduler, progress, options, start, stored)
    return result


@dataclass
class _Plan:
    """Which cases a sweep computes and which it takes from the case store (``store.py``'s rules): a case
    is taken from the store when the store has its key and, for a pair of the paper comparison, the pair
    too; otherwise it is computed here (or taken from the local cache). ``checked``: store cases that are
    also computed, to be compared with the store's rows before anything is written."""

    keyed: dict[str, Case]
    store_dir: StoreDir | None
    check_fraction: float
    refresh: bool
    samples: bool

    def __post_init__(self) -> None:
        self.pairs = grid_pairs(self.keyed)
        use = self.store_dir is not None and not self.refresh and not self.samples
        self.store = read_store(self.store_dir) if use else CaseStore(StoreDir("."))
        restored = {k for k in self.keyed if k in self.store}
        # A pair's rows depend on its two keys alone: a stored pair is taken as stored; a pair the store
        # lacks is computed here, from both cases' samples, so neither case is taken from the store.
        self.stored_pairs = {p: self.store.pairs[p] for p in self.pairs if p in self.store.pairs}
        for s, a in self.pairs:
            if (s, a) not in self.stored_pairs:
                restored -= {s, a}
        self.restored = restored
        self.checked = set(check_sample(labels_of([k for k in self.keyed if k in restored], self.store),
                                        self.check_fraction, self.store.digest)) if restored else set()

    def compute(self) -> list[str]:
        """Keys computed here (or found in the local cache): every case not taken from the store, and the
        checked ones."""
        return [k for k in self.keyed if k not in self.restored or k in self.checked]


@contextmanager
def _removed_if_nothing_stored(folder: SweepDir):
    """On a failure before any case was stored (an unreachable scheduler, a full disk, Ctrl-C in the first
    cases), remove what this sweep created: the lock file, an empty ``cases/`` and the folder itself when it
    holds nothing else. Yields a one-item list the sweep counts its stored cases in."""
    missing_parents = []
    parent = folder.root.absolute().parent
    while not os.path.lexists(parent) and parent != parent.parent:
        missing_parents.insert(0, parent)
        parent = parent.parent
    created = [*missing_parents, *(p for p in (folder.root, folder.cases, folder.lock) if not os.path.lexists(p))]
    stored = [0]
    try:
        yield stored
    except BaseException:
        if stored[0] == 0:
            for path in reversed(created):  # the lock, then cases/, then the folder and its new parents
                try:
                    path.rmdir() if path.is_dir() and not path.is_symlink() else path.unlink()
                except OSError:  # not empty, or already gone: leave it
                    pass
        raise


def _sweep_in(folder, plan, robots, fingerprints, jobs, scheduler, progress, options, start, stored):
    """The sweep proper, under the folder's lock (``sweep`` has checked its inputs)."""
    keyed = plan.keyed
    with folder_lock(folder):
        remove_stale_temporaries(folder)
        entries = {key: CacheEntry(folder.cases, key) for key in plan.compute()}
        states = {key: e.state() for key, e in entries.items()}
        recomputed = sum(state == "corrupt" for state in states.values())
        if recomputed:
            print(f"warning: {recomputed} cached cases in {folder.cases} failed their checksums; recomputing "
                  "them", file=sys.stderr)
        todo = _path_by_path([(key, keyed[key]) for key, state in states.items() if state != "ok"])
        bar = Progress(len(todo), sys.stderr.isatty() if progress is None else progress)
        failed = done = 0
        # key -> the metrics of a case run here: used as they are, not read back from its cache file (~15 ms
        # a case); the table is the same bytes and frame as one built from the files (test_sweep.py checks it)
        computed = {}

        def local_rows(k):  # a case of this folder: run here, or read from its cache file
            return computed[k] if k in computed else read_metrics(entries[k].metrics)

        with closing(run_cases(todo, robots, jobs, scheduler)) as finished:  # closed: its workers stop
            for key, output in finished:
                CacheEntry(folder.cases, key).store(output)
                computed[key] = output.metrics.assign(case=key)
                stored[0] += 1
                done += 1
                failed += int((output.metrics.status == "failed").any())
                bar.update(done, failed)
        bar.close()
        if plan.checked:
            # the store vouches for its cases only as far as a recomputation agrees with it
            fresh = _metrics_frame([local_rows(k) for k in plan.checked])
            kept = _metrics_frame([plan.store.metrics[k] for k in plan.checked])
            problem = disagreement(fresh, kept, BASELINE.root / SPREAD_FILE)
            if problem:
                raise StudyError(f"the case store {plan.store_dir.root} disagrees with this code on the "
                                 f"{len(plan.checked)} cases recomputed to check it: {problem}; rebuild it "
                                 "with delta-study sweep ... --refresh-store (make store)")

        digest = cases_digest(list(keyed))
        n_rows = N_CHAINS * len(keyed)
        n_run = sum(k not in plan.restored for k, _ in todo)
        store_facts = ({"folder": str(plan.store_dir.root), "digest": plan.store.digest, "n_restored": len(plan.restored),
                        "n_checked": len(plan.checked), "check_fraction": plan.check_fraction,
                        "n_checked_now": sum(k in plan.checked for k, _ in todo)}
                       if plan.restored else None)
        if not plan.samples:
            folder.samples.unlink(missing_ok=True)  # a table of another sweep: nothing vouches for it now
        if not todo and aggregates_verify(folder, digest, n_rows, plan.samples,
                                          store_facts and store_facts["digest"]) and not _store_outdated(plan):
            # A rerun over the same, unchanged cases keeps its verified tables: no work.
            metrics = read_metrics(folder.metrics)
            failures = _failures(metrics)
            return SweepResult(metrics, folder.root, len(keyed), 0, len(keyed), len(failures),
                               time.monotonic() - start, failures, n_restored=len(plan.restored),
                               n_checked=len(plan.checked))

        # No manifest while the tables are rewritten: a kill here leaves tables nothing vouches for. A link,
        # FIFO or device at one of the tables' names is removed (the sweep writes its own file there).
        folder.manifest.unlink(missing_ok=True)
        remove_irregular((*folder.aggregates, folder.samples))
        local = [entries[k] for k in keyed if k not in plan.restored]
        metrics = _metrics_frame([plan.store.metrics[k] if k in plan.restored else local_rows(k) for k in keyed])
        v_cols = variant_columns(metrics.columns)
        write_csv(metrics, folder.metrics)
        tables = {"metrics.csv": {"rows": len(metrics)}}
        if plan.samples:
            tables["samples.csv.gz"] = {"rows": _write_samples(local, metrics, v_cols, folder.samples)}
        comparison, pair_rows = paper_comparison(list(entries.values()), metrics, stored=plan.stored_pairs)
        write_csv(comparison, folder.paper_comparison)
        tables["paper_comparison.csv"] = {"rows": len(comparison)}
        seconds = time.monotonic() - start
        failures = _failures(metrics)
        for path in (*folder.aggregates, *((folder.samples,) if plan.samples else ())):
            tables[path.name]["sha256"] = sha256_file(path)
        solver_options = {k: (plan.store.options.get(k) if k in plan.restored else _options_of(entries[k]))
                          for k in keyed}
        write_json({"kind": "sweep", "options": options or {}, "solver_options": _solver_options(solver_options, metrics),
                    "n_cases": len(keyed), "n_run": n_run, "n_cached": len(keyed) - n_run,
                    "n_recomputed": recomputed, "n_failed_cases": len(failures), "seconds": seconds,
                    "cases_digest": digest, "tables": tables, "code_fingerprints": fingerprints,
                    "store": store_facts,
                    "robots": {name: r.to_dict() for name, r in robots.items()},
                    "robot": next(iter(robots.values())).to_dict(), "units": UNITS,
                    "pipelines": _pipeline_facts(metrics), "provenance": provenance(study_packages())},
                   folder.manifest)
        if plan.store_dir is not None:
            every_pair = {p: pair_rows.get(p, comparison.iloc[:0]) for p in plan.pairs}
            write_store(plan.store_dir, metrics, {k: v for k, v in solver_options.items() if v is not None},
                        every_pair, fingerprints)
    return SweepResult(metrics, folder.root, len(keyed), n_run, len(keyed) - n_run, len(failures),
                       seconds, failures, recomputed, n_restored=len(plan.restored), n_checked=len(plan.checked))


def _path_by_path(todo: list[tuple[str, Case]]) -> list[tuple[str, Case]]:
    """The cases to run grouped path by path (each path in the order it first appears, the cases of one path
    in grid order): a worker then meets one path's cases in a row and runs its reference once
    (``execute._shared_reference``). The tables keep the grid's order whatever order the cases ran in."""
    first: dict = {}
    for _, case in todo:
        first.setdefault((case.robot, repr(case.path), case.payload), len(first))
    return sorted(todo, key=lambda item: first[(item[1].robot, repr(item[1].path), item[1].payload)])


def _store_outdated(plan: _Plan) -> bool:
    """A store was asked for and does not hold exactly this sweep's cases (it is rewritten then)."""
    return plan.store_dir is not None and (plan.refresh or plan.restored != set(plan.keyed))


def _options_of(entry: CacheEntry) -> dict | None:
    return json.loads(entry.options.read_text()) if entry.options.exists() else None


def _pipeline_facts(metrics: pd.DataFrame) -> dict:
    """Per label: the pipeline's stated accuracy (what its 'ok' promises) and its engine packages."""
    out = {}
    v_cols = variant_columns(metrics.columns)
    for _, r in metrics.drop_duplicates("label").iterrows():
        spec = get_spec(r.pipeline)
        variant = row_variant(r, v_cols)
        accuracy = spec.stated_accuracy(spec.resolve(variant))
        out[r.label] = {"pipeline": r.pipeline, "variant": variant, "packages": list(spec.packages),
                        "accuracy": accuracy.text() if accuracy else "none stated (a diagnostic variant)"}
    return out


def _solver_options(by_key: Mapping[str, dict | None], metrics: pd.DataFrame) -> dict:
    """The solver settings of each pipeline and variant, as its first case recorded them."""
    out = {}
    for key, label in zip(metrics.case, metrics.label):
        if label not in out and by_key.get(key) is not None:
            out[label] = by_key[key]
    return out


def _failures(metrics: pd.DataFrame) -> list[str]:
    """One line per failed case."""
    return sorted({f"{r.label} [{r.robot}] {r.path}: {r.message}"
                   for r in metrics[metrics.status == "failed"].itertuples()})


UNITS = {"plan": "deg", "elevation": "deg", "speed": "m/s", "distance": "m", "duration": "s", "dt": "s",
         "t": "s", "payload": "kg", "start": "m", "theta": "rad", "omega": "rad/s", "alpha": "rad/s^2",
         "tau": "N m", **METRIC_UNITS, "us_per_sample": "us", "setup_ms": "ms"}


def grid_cases(names: list[str] | None, variant_args: list[str] | None, plans: str, elevations: str, path_at,
               payloads: str, robots, max_cases: int, one_path: bool = False) -> list[Case]:
    """The cases of a sweep over a grid of directions (``delta-study sweep`` without a preset).

    ``names``: pipeline choices (default ``design.STUDY_CHOICES``), ``variant_args`` applied to each that
    has the key (``check_choices``); ``plans``, ``elevations``, ``payloads``: ranges as text
    (``parse_range``: deg, deg, kg); ``path_at(plan, elevation)`` the ``PathSpec`` of one direction;
    ``one_path``: the path does not depend on the direction (a CSV path), the first direction only.
    """
    from study.experiments.cases import build_cases, check_case_count, parse_range
    from study.experiments.design import STUDY_CHOICES

    choices = check_choices([PipelineChoice.parse(n) for n in names or STUDY_CHOICES], variant_args)
    plan_values = parse_range(plans, "--plan")
    elevation_values = parse_range(elevations, "--elevation")
    payload_values = tuple(parse_range(payloads, "--payload"))
    # counted before any path is made (a product of sizes): 1e4 x 1e4 angles were built first
    directions = {} if one_path else {"plans": len(plan_values), "elevations": len(elevation_values)}
    check_case_count({"pipelines": len(choices), **directions, "robots": len(robots),
                      "payloads": len(payload_values)}, max_cases)
    if one_path:
        paths = [path_at(plan_values[0], elevation_values[0])]
    else:
        paths = [path_at(p, e) for e in elevation_values for p in plan_values]
    return build_cases(choices, list(dict.fromkeys(paths)), tuple(robots), payload_values, max_cases=max_cases)


def check_choices(choices: list[PipelineChoice], variant_args: list[str] | None) -> list[PipelineChoice]:
    """Apply ``--variant KEY=VALUE`` to every chosen pipeline that has KEY; error if none has it."""
    extra = parse_variants(variant_args)
    if not extra:
        return choices
    used = set()
    out = []
    for choice in choices:
        keys = get_spec(choice.name).variants
        overrides = dict(choice.overrides)
        for key, value in extra.items():
            if key in keys:
                if overrides.get(key, value) != value:  # which one was meant cannot be told
                    raise VariantError(f"--variant {key}={value} contradicts --pipeline {choice}")
                overrides[key] = value
                used.add(key)
        out.append(PipelineChoice(choice.name, tuple(sorted(overrides.items()))))
    unused = sorted(set(extra) - used)
    if unused:
        raise VariantError(f"no chosen pipeline has variant key {unused[0]!r}")
    return out

