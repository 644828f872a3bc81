"""The committed case store: finished cases of a sweep, kept in the repository so that a fresh clone (a
newcomer's ``make report``, CI's report check) need not recompute what the code it has already computed.

A case is stored under its key (``Case.key``: a hash of the case, the robot's parameters and the code
fingerprint of the pipeline it runs, files named relative to the project, so the key is the same in every
clone), with its per-chain metrics rows, its pipeline's solver settings and, for a case of the paper's
comparison (``design.PAPER_COMPARISON``), the comparison rows against its partner on the same path. The
per-sample data are not stored (nothing downstream of the sweep reads them; ``sweep --samples`` computes them).

What the store promises, and how it is held to it:

- A key names its inputs and its code: a case whose pipeline's code, the study's core, a robot or a package
  version changed has another key, is not found here and is computed. The store can vouch only for cases
  whose inputs and code are unchanged.
- What the fingerprint does not cover (a module a pipeline imports but does not declare, a changed
  machine) is caught by recomputing a sample: every sweep that reads the store recomputes ``check_fraction``
  of the cases it takes from it, stratified so that every pipeline and variant (every label) has at least
  one case recomputed, and compares them with the stored rows under the regression's rule (each metric's
  declared tolerance kind: ``study.experiments.regress.compare``). A disagreement fails the sweep in one
  line; the store is then rebuilt deliberately (``sweep --refresh-store``).
- Files: ``metrics.csv`` (one row per case and chain, the sweep's columns), ``pairs.csv`` (the paper
  comparison's rows with the two case keys), ``options.json`` (the solver settings per key) and
  ``manifest.json``, written last, with the SHA-256 and row count of each file and the keys of every
  pair evaluated (a pair with no rows: the partner failed). A store whose files do not verify is not used
  (said once) and is rewritten by the sweep.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from study.errors import StudyError
from study.io import atomic_paths, dump_csv, dump_json, read_metrics, sha256_file
from study.provenance import provenance
from study.experiments.sweep.cache import is_regular_file

#: Share of the cases taken from the store that a sweep recomputes and compares (at least one per label).
#: One in twenty costs ~5 % of the sweep's computation (~80 of the report's 1416 cases, ~20 s on 2 cores);
#: with one per label a changed pipeline is caught whatever fraction is set, and CI's regression recomputes
#: its own 168 cases beside it.
DEFAULT_CHECK_FRACTION = 0.05

#: A store file larger than this is not one (the report's store is ~3 MB).
STORE_MAX_BYTES = 256 * 2**20

#: The two case keys of a pair row.
PAIR_KEYS = ("subject_case", "against_case")


@dataclass(frozen=True)
class StoreDir:
    """The store's folder and its files."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    metrics = property(lambda self: self.root / "metrics.csv")
    pairs = property(lambda self: self.root / "pairs.csv")
    options = property(lambda self: self.root / "options.json")
    manifest = property(lambda self: self.root / "manifest.json")

    @property
    def tables(self) -> tuple[Path, ...]:
        return (self.metrics, self.pairs, self.options)


@dataclass
class CaseStore:
    """A read store: metrics rows and options by case key, comparison rows by (subject, against) pair."""

    folder: StoreDir
    metrics: dict[str, pd.DataFrame] = field(default_factory=dict)
    options: dict[str, dict] = field(default_factory=dict)
    pairs: dict[tuple[str, str], pd.DataFrame] = field(default_factory=dict)
    digest: str = ""

    def __contains__(self, key: str) -> bool:
        return key in self.metrics

    def __len__(self) -> int:
        return len(self.metrics)


def read_store(folder: StoreDir) -> CaseStore:
    """The store at ``folder``; an empty one when there is none, or (said once, on stderr) when its files do
    not verify against its manifest: a store that cannot vouch for itself is not used."""
    if not folder.manifest.exists():
        return CaseStore(folder)
    try:
        return _read_verified(folder)
    except (OSError, ValueError, KeyError, TypeError, pd.errors.ParserError, pd.errors.EmptyDataError,
            StudyError) as exc:
        print(f"warning: the case store {folder.root} is not used: {str(exc).splitlines()[0]}", file=sys.stderr)
        return CaseStore(folder)


def _read_verified(folder: StoreDir) -> CaseStore:
    for path in (folder.manifest, *folder.tables):
        if not is_regular_file(path):
            raise StudyError(f"{path} is missing or not a regular file")
        if path.stat().st_size > STORE_MAX_BYTES:
            raise StudyError(f"{path} is larger than {STORE_MAX_BYTES} bytes")
    manifest = json.loads(folder.manifest.read_text())
    if manifest.get("kind") != "case-store":
        raise StudyError(f"{folder.manifest} is not a case store's manifest")
    files = manifest["files"]
    for path in folder.tables:
        if sha256_file(path) != files[path.name]["sha256"]:
            raise StudyError(f"{path.name} is not the file its manifest vouches for (SHA-256 differs)")
    metrics = read_metrics(folder.metrics)
    pairs = pd.read_csv(folder.pairs, keep_default_na=False, na_values=[""],
                        dtype={c: str for c in ("label", "variant", "robot", "path", *PAIR_KEYS)})
    options = json.loads(folder.options.read_text())
    if len(metrics) != files["metrics.csv"]["rows"] or len(pairs) != files["pairs.csv"]["rows"]:
        raise StudyError("a table's row count is not its manifest's")
    store = CaseStore(folder, digest=manifest["digest"])
    store.metrics = {key: rows.reset_index(drop=True) for key, rows in metrics.groupby("case", sort=False)}
    store.options = options
    grouped = dict(tuple(pairs.groupby(list(PAIR_KEYS), sort=False))) if len(pairs) else {}
    for subject, against in manifest["pairs"]:
        rows = grouped.get((subject, against))
        store.pairs[(subject, against)] = (rows.drop(columns=list(PAIR_KEYS)).reset_index(drop=True)
                                           if rows is not None else pairs.drop(columns=list(PAIR_KEYS)).iloc[:0])
    return store


def write_store(folder: StoreDir, metrics: pd.DataFrame, options: dict[str, dict],
                pairs: dict[tuple[str, str], pd.DataFrame], fingerprints: dict[str, str]) -> bool:
    """Write the store of one sweep (every case of it: ``metrics`` as the sweep's metrics table, with its
    ``case`` column; ``options`` by key; ``pairs`` every evaluated pair's rows). The three tables are written
    together, then the manifest; nothing is rewritten when the content is the store's already (the files
    are text a repository keeps: unchanged cases give unchanged lines). Returns whether it wrote."""
    frames = [rows.assign(subject_case=s, against_case=a) for (s, a), rows in pairs.items() if len(rows)]
    pair_table = (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(PAIR_KEYS)))
    keys = list(dict.fromkeys(metrics["case"]))
    options = {k: options[k] for k in keys if k in options}
    digest = hashlib.sha256(json.dumps({"keys": keys, "pairs": sorted(pairs)}).encode()).hexdigest()[:20]
    folder.root.mkdir(parents=True, exist_ok=True)
    # Compare by content: the same cases, rows and settings leave the committed files as they are.
    texts = {folder.metrics: metrics.to_csv(index=False), folder.pairs: pair_table.to_csv(index=False),
             folder.options: json.dumps(options, indent=1, sort_keys=True) + "\n"}
    if all(is_regular_file(p) and p.read_text() == text for p, text in texts.items()) and \
            _manifest_digest(folder) == digest:
        return False
    with atomic_paths(*texts) as tmps:
        for tmp, text in zip(tmps, texts.values()):
            Path(tmp).write_text(text)
    files = {p.name: {"sha256": sha256_file(p), "rows": n}
             for p, n in ((folder.metrics, len(metrics)), (folder.pairs, len(pair_table)), (folder.options, len(options)))}
    with atomic_paths(folder.manifest) as (tmp,):
        dump_json({"kind": "case-store", "digest": digest, "n_cases": len(keys), "files": files,
                   "pairs": [list(p) for p in pairs], "code_fingerprints": fingerprints,
                   "written_by": provenance([])}, tmp)
    return True


def _manifest_digest(folder: StoreDir) -> str | None:
    try:
        return json.loads(folder.manifest.read_text()).get("digest")
    except (OSError, ValueError, AttributeError):
        return None


def check_sample(keys_by_label: dict[str, list[str]], fraction: float, salt: str) -> list[str]:
    """The keys to recompute: per label, ``ceil(fraction x n)`` of its ``n`` stored keys, at least one, the
    ones whose hash with ``salt`` (the store's digest: another store, another sample) is smallest. Stratified
    by label so that a change in any one pipeline or variant is seen however small the fraction."""
    if not 0.0 <= fraction <= 1.0:
        raise StudyError(f"--store-check must be a fraction between 0 and 1, got {fraction}")
    chosen = []
    for keys in keys_by_label.values():
        n = min(len(keys), max(1, math.ceil(fraction * len(keys)))) if fraction > 0 else 0
        chosen += sorted(keys, key=lambda k: hashlib.sha256((salt + k).encode()).hexdigest())[:n]
    return chosen


def label_spread(rows: pd.DataFrame, baseline_spread: Path | None) -> pd.DataFrame | None:
    """A spread table for ``rows`` (one row per case and chain, ``regress.KEY_COLUMNS``): per pipeline and
    variant, the largest spread the baseline measured for each metric under another BLAS kernel
    (``results/baseline/spread.csv``, ``make baseline``), zero for a pipeline and variant it does not hold.
    The store was computed on one machine and is checked on another: the same allowance for rounding as the
    regression's, taken from the cases of the same computation that the baseline measured (Exudyn's raw
    rates moved by 3e-7 rad/s under OpenBLAS's Prescott kernel on a case outside the baseline, beside a
    declared 2.3e-7 and a measured spread of 1.4e-8 on the baseline's cases of that variant). None without a
    spread file: the declared tolerances alone."""
    from study.experiments.regress import KEY_COLUMNS, read_table

    if baseline_spread is None or not baseline_spread.exists():
        return None
    measured = read_table(baseline_spread, "baseline spread")
    metrics = [c for c in measured.columns if c not in (*KEY_COLUMNS, "label", "case") and
               pd.api.types.is_numeric_dtype(measured[c])]
    worst = measured.groupby(["pipeline", "variant"])[metrics].max()
    out = rows[list(KEY_COLUMNS)].copy()
    joined = out.join(worst, on=["pipeline", "variant"])
    for m in metrics:
        out[m] = joined[m].fillna(0.0).to_numpy()
    return out


def disagreement(fresh: pd.DataFrame, stored: pd.DataFrame, baseline_spread: Path | None = None) -> str | None:
    """None when every recomputed row agrees with its stored row under the regression's rule (each metric's
    declared tolerance kind, plus ``SPREAD_MULTIPLE`` x the spread ``label_spread`` takes from the
    baseline); otherwise one line naming how many and the first."""
    from study.experiments.regress import compare

    comparison = compare(fresh, stored, label_spread(stored, baseline_spread))
    if comparison.ok:
        return None
    if comparison.baseline_problems:
        return comparison.baseline_problems[0]
    if len(comparison.drifted):
        n, r = len(comparison.drifted), comparison.drifted.iloc[0]
        return (f"{n} values differ (first: {r['pipeline']} {r['variant']} {r['path']} chain {r['chain']}: "
                f"{r['metric']} stored {r['baseline']:.6g}, now {r['now']:.6g}, allowed {r['allowed']:.3g})")
    if len(comparison.failed):
        r = comparison.failed.iloc[0]
        return (f"{len(comparison.failed)} rows changed status (first: {r['pipeline']} {r['variant']} {r['path']} "
                f"chain {r['chain']}: stored {r['status_old']}, now {r['status_new']})")
    return f"{len(comparison.missing) + len(comparison.new)} rows do not pair up with the store's"


def labels_of(keys: list[str], store: CaseStore) -> dict[str, list[str]]:
    out: dict[str, list[str]] = defaultdict(list)
    for key in keys:
        out[str(store.metrics[key]["label"].iloc[0])].append(key)
    return dict(out)
