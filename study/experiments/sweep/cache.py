"""The sweep's cache: one folder of finished cases keyed by their inputs and code, verified by checksums,
under a folder lock (``DIR/.lock``) that one sweep holds at a time; stale temporaries removed at the start;
the aggregate tables vouched for by the manifest (see the package docstring for what a table promises)."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import stat
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from study.errors import StudyError
from study.experiments.cases import N_CHAINS
from study.experiments.sweep.execute import SAMPLE_VALUES
from study.io import atomic_path, read_metrics, sha256_file, write_csv, write_json
from study.paths import ROOT, SweepDir
from study.pipelines import REFERENCE, get_spec
from study.provenance import CORE_PACKAGES, package_versions


#: The study's own code every case runs (the path, the reference, the comparison, the metrics, the case's
#: execution); each pipeline adds its declared ``sources``. The sweep's bookkeeping (this cache, the case
#: store, the aggregate tables), report, figures and command line are not inputs of a case: editing them
#: keeps every cached and stored case.
CORE_SOURCES = ("study/delta/robot.py", "study/delta/trajectory.py", "study/delta/kinematics.py", "study/pipelines/__init__.py",
                "study/pipelines/spec.py", "study/experiments/cases.py", "study/pipelines/result.py", "study/experiments/metrics.py",
                "study/experiments/compare.py", "study/experiments/sweep/execute.py", "study/memo.py")


#: The files of a source folder that count as its code (modules, robot files, MJCF models).
SOURCE_SUFFIXES = (".py", ".toml", ".xml")


def source_files(entry: str, root: Path) -> list[tuple[str, Path]]:
    """The files of one declared source (a file or a folder, relative to ``root`` unless absolute; of a
    folder those ending in ``SOURCE_SUFFIXES``), each with the name it is hashed under: its path relative to
    ``root`` (POSIX separators), so that the same tree gives the same name in every clone; a file outside the
    tree is named relative to its entry. The case keys' sources and the step store's."""
    path = Path(entry) if Path(entry).is_absolute() else root / entry
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    out = []
    for f in files:
        if not (f.is_file() and f.suffix in SOURCE_SUFFIXES):
            continue
        try:
            name = f.relative_to(root).as_posix()
        except ValueError:
            name = (Path(entry).name / f.relative_to(path)).as_posix() if path.is_dir() else Path(entry).name
        out.append((name, f))
    return out


def code_fingerprint(pipeline: str, root: Path = ROOT) -> str:
    """Hash of the code a case of ``pipeline`` runs (``CORE_SOURCES``, the reference's and the pipeline's
    declared sources, each file by its path relative to ``root`` and its bytes) and of the versions of the
    core packages and of the pipeline's engines. The same commit in two clones gives the same fingerprint
    (absolute paths made every clone's cache keys its own)."""
    specs = [get_spec(REFERENCE), get_spec(pipeline)]
    packages = sorted({*CORE_PACKAGES, *(p for s in specs for p in s.packages)})
    h = hashlib.sha256(json.dumps(package_versions(packages), sort_keys=True).encode())
    for entry in dict.fromkeys([*CORE_SOURCES, *(e for s in specs for e in s.sources)]):
        for name, file in source_files(entry, Path(root)):
            h.update(name.encode())
            h.update(file.read_bytes())
    return h.hexdigest()[:16]


def is_regular_file(path: Path) -> bool:
    """``path`` is a regular file itself (``lstat``: a symbolic link, even to a regular file, is not): only
    such a file is read as a cached table. A FIFO blocked the sweep forever, ``/dev/zero`` grew without end."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def remove_irregular(paths) -> int:
    """Remove whatever is at ``paths`` that is not a regular file (a link itself, never its target; a FIFO;
    a device node), so that the sweep can write its own file there; folders are left (the write refuses
    them in one line). Under the folder's lock these names are the sweep's own. Returns how many went."""
    n = 0
    for path in paths:
        try:
            mode = os.lstat(path).st_mode
        except OSError:
            continue
        if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
            try:
                os.unlink(path)
                n += 1
            except OSError:
                pass
    return n


@dataclass(frozen=True)
class CacheEntry:
    folder: Path
    key: str

    metrics = property(lambda self: self.folder / f"{self.key}.metrics.csv")
    samples = property(lambda self: self.folder / f"{self.key}.samples.npy")
    options = property(lambda self: self.folder / f"{self.key}.options.json")
    done = property(lambda self: self.folder / f"{self.key}.done.json")

    @property
    def files(self) -> tuple[Path, ...]:
        return (self.metrics, self.samples, self.options, self.done)

    def store(self, output) -> None:
        """Store a ``CaseOutput``: the data files first, then ``done.json`` with their checksums: a case counts as cached only once
        that file exists and verifies. A link, FIFO or device left at one of its names is removed first."""
        remove_irregular(self.files)
        try:
            write_samples(output.samples, self.samples)
            write_json(output.options, self.options)
            write_csv(output.metrics.assign(case=self.key), self.metrics)
            write_json({"key": self.key, "metrics_rows": len(output.metrics), "samples_rows": len(output.samples),
                        "sha256": {p.name: sha256_file(p) for p in (self.metrics, self.samples, self.options)}},
                       self.done)
        except BaseException:
            # a full disk or Ctrl-C half-way: no file of an unfinished entry is left behind
            for path in self.files:
                path.unlink(missing_ok=True)
            raise

    def state(self) -> str:
        """``missing`` (never finished), ``ok`` (every checksum and row count verifies) or ``corrupt``."""
        if not os.path.lexists(self.done):
            return "missing"
        if not all(is_regular_file(p) for p in self.files):
            return "corrupt"  # never opened: a FIFO would block, a link may lead anywhere
        try:
            done = json.loads(self.done.read_text())
            files = (self.metrics, self.samples, self.options)
            if done.get("key") != self.key or any(sha256_file(p) != done["sha256"][p.name] for p in files):
                return "corrupt"
            if len(read_metrics(self.metrics)) != done["metrics_rows"] or done["metrics_rows"] != N_CHAINS:
                return "corrupt"
        except (OSError, ValueError, KeyError, TypeError, pd.errors.ParserError, pd.errors.EmptyDataError):
            return "corrupt"
        return "ok"



def write_samples(samples: pd.DataFrame, target: Path) -> None:
    """A case's per-sample values (``SAMPLE_VALUES``, every one a number) as one float64 array in NumPy's
    .npy format: exact, and ~1 ms a case where CSV text cost ~40 ms (formatting 10^4 floats)."""
    values = samples.reindex(columns=list(SAMPLE_VALUES)).to_numpy(dtype=np.float64)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.save(fh, values, allow_pickle=False)


def read_samples(path: Path, columns: list[str] | None = None) -> pd.DataFrame:
    """A case's per-sample table as ``write_samples`` stored it (``chain`` and ``rank`` as integers)."""
    with open(path, "rb") as fh:
        values = np.load(fh, allow_pickle=False)
    frame = pd.DataFrame(values.reshape(-1, len(SAMPLE_VALUES)), columns=list(SAMPLE_VALUES))
    frame["chain"] = frame["chain"].astype(np.int64)
    if frame["rank"].notna().all():  # a pipeline without a Jacobian has no rank (NaN)
        frame["rank"] = frame["rank"].astype(np.int64)
    return frame[columns] if columns else frame


@contextmanager
def folder_lock(folder: SweepDir):
    """Hold the folder's lock for the duration; a second sweep on the same folder is refused in one line."""
    try:
        folder.root.mkdir(parents=True, exist_ok=True)
        # Non-blocking and not following a link: a FIFO at the lock's name would block ``open`` for ever.
        fd = os.open(folder.lock, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NONBLOCK | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        raise StudyError(f"cannot use {folder.root} as a sweep folder: {exc.strerror or exc} ({folder.lock})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise StudyError(f"cannot use {folder.root} as a sweep folder: {folder.lock} is not a regular file")
    fh = os.fdopen(fd, "a")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StudyError(f"another sweep is writing to {folder.root}; wait for it to finish or use "
                             "another --out") from None
        yield
    finally:
        fh.close()  # closing the file releases the lock


def remove_stale_temporaries(folder: SweepDir) -> int:
    """Temporary files (``.NAME.*.tmp``) left by a killed sweep; under the lock none is in use."""
    n = 0
    for directory in (folder.root, folder.cases):
        for tmp in directory.glob(".*.tmp") if directory.exists() else ():
            try:
                tmp.unlink()
                n += 1
            except OSError:
                pass
    return n


def cases_digest(keys: list[str]) -> str:
    return hashlib.sha256(" ".join(keys).encode()).hexdigest()[:20]


def aggregates_verify(folder: SweepDir, digest: str, n_rows: int, samples: bool = False,
                      store_digest: str | None = None) -> bool:
    """The aggregate tables exist, were built from exactly these cases (the manifest's digest), with the
    per-sample table if and only if ``samples``, from the case store of ``store_digest`` (None: none), and
    are the files the manifest vouches for (SHA-256), with the expected number of metrics rows."""
    paths = (*folder.aggregates, *((folder.samples,) if samples else ()))
    if not all(is_regular_file(p) for p in (folder.manifest, *paths)):
        return False
    try:
        manifest = json.loads(folder.manifest.read_text())
        tables = manifest.get("tables", {})
        if manifest.get("cases_digest") != digest or tables.get("metrics.csv", {}).get("rows") != n_rows:
            return False
        if ("samples.csv.gz" in tables) != samples or (manifest.get("store") or {}).get("digest") != store_digest:
            return False
        return all(path.exists() and tables.get(path.name, {}).get("sha256") == sha256_file(path)
                   for path in paths)
    except (OSError, ValueError, AttributeError):
        return False




def verify_tables(folder: SweepDir) -> dict:
    """Check a finished sweep's tables against its manifest before anything reads them for a report; return
    the manifest. StudyError, in one line naming the table, when the manifest does not vouch for them:

    - each aggregate table is a regular file whose SHA-256 is the manifest's;
    - ``metrics.csv`` holds ``N_CHAINS`` rows for each of the manifest's ``n_cases`` cases, its case keys
      are the manifest's (their digest), and ``n_run + n_cached = n_cases``;
    - every table's row count is the manifest's.

    An edited value (``max_abs_omega_error=0.5``) changes a checksum; an edited count (``n_cases=999999``)
    disagrees with the table it counts.
    """
    where = folder.manifest
    if not is_regular_file(where):
        raise StudyError(f"no sweep manifest at {where} (a regular file); run the sweep again")
    try:
        manifest = json.loads(where.read_text())
        tables = manifest["tables"]
        n_cases = manifest["n_cases"]
        if not isinstance(tables, dict) or not isinstance(n_cases, int) or isinstance(n_cases, bool):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        raise StudyError(f"the sweep manifest {where} is unreadable or lacks its tables and n_cases") from None
    for path in (*folder.aggregates, *((folder.samples,) if "samples.csv.gz" in tables else ())):
        entry = tables.get(path.name)
        if not isinstance(entry, dict) or "sha256" not in entry:
            raise StudyError(f"the sweep manifest {where} does not vouch for {path.name}")
        if not is_regular_file(path):
            raise StudyError(f"sweep table {path} is missing or not a regular file")
        if sha256_file(path) != entry["sha256"]:
            raise StudyError(f"sweep table {path} is not the one its manifest vouches for (SHA-256 differs): "
                             "it was edited or replaced; run the sweep again")
    try:
        metrics = read_metrics(folder.metrics)
        comparison_rows = len(pd.read_csv(folder.paper_comparison, usecols=[0])) if folder.paper_comparison.stat().st_size else 0
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise StudyError(f"sweep table {folder.metrics} cannot be read: {str(exc).splitlines()[0]}") from None
    keys = list(dict.fromkeys(metrics.get("case", pd.Series(dtype=str))))
    counts = {"metrics.csv": len(metrics), "paper_comparison.csv": comparison_rows}
    for name, rows in counts.items():
        if tables.get(name, {}).get("rows") != rows:
            raise StudyError(f"the sweep manifest {where} says {tables.get(name, {}).get('rows')} rows of {name}, "
                             f"the table has {rows}")
    if len(keys) != n_cases or len(metrics) != N_CHAINS * n_cases:
        raise StudyError(f"the sweep manifest {where} says {n_cases} cases, {folder.metrics} holds {len(keys)} "
                         f"({len(metrics)} rows)")
    if manifest.get("cases_digest") != cases_digest(keys):
        raise StudyError(f"the case keys of {folder.metrics} are not the ones its manifest {where} names")
    counted = [manifest.get(k) for k in ("n_run", "n_cached")]
    if not all(isinstance(c, int) and not isinstance(c, bool) for c in counted) or sum(counted) != n_cases:
        raise StudyError(f"the sweep manifest {where} is inconsistent: n_run + n_cached is not n_cases")
    return manifest
