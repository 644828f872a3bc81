"""The sweep's cache: one folder of finished cases keyed by their inputs and code, verified by checksums,
under a folder lock (``DIR/.lock``) that one sweep holds at a time; stale temporaries removed at the start;
the aggregate tables vouched for by the manifest (see the package docstring for what a table promises)."""

from __future__ import annotations

import fcntl
import hashlib
import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from study.errors import StudyError
from study.experiments.cases import N_CHAINS
from study.io import read_metrics, sha256_file, write_csv, write_json
from study.paths import ROOT, SweepDir
from study.pipelines import REFERENCE, get_spec
from study.provenance import CORE_PACKAGES, package_versions


#: The study's own code every case runs (the path, the reference, the comparison, the metrics, this
#: module); each pipeline adds its declared ``sources``. Report, figures and command line are not inputs of a case.
CORE_SOURCES = ("study/delta/robot.py", "study/delta/trajectory.py", "study/delta/kinematics.py", "study/pipelines/__init__.py",
                "study/pipelines/spec.py", "study/experiments/cases.py", "study/pipelines/result.py", "study/experiments/metrics.py",
                "study/experiments/compare.py", "study/experiments/sweep")


def _source_files(entry: str) -> list[Path]:
    path = Path(entry) if Path(entry).is_absolute() else ROOT / entry
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    return [f for f in files if f.is_file() and f.suffix in {".py", ".toml", ".xml"}]


def code_fingerprint(pipeline: str) -> str:
    """Hash of the code a case of ``pipeline`` runs (``CORE_SOURCES``, the reference's and the pipeline's
    declared sources) and of the versions of the core packages and of the pipeline's engines."""
    specs = [get_spec(REFERENCE), get_spec(pipeline)]
    packages = sorted({*CORE_PACKAGES, *(p for s in specs for p in s.packages)})
    h = hashlib.sha256(json.dumps(package_versions(packages), sort_keys=True).encode())
    for entry in dict.fromkeys([*CORE_SOURCES, *(e for s in specs for e in s.sources)]):
        for file in _source_files(entry):
            h.update(str(file).encode())
            h.update(file.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class CacheEntry:
    folder: Path
    key: str

    metrics = property(lambda self: self.folder / f"{self.key}.metrics.csv")
    samples = property(lambda self: self.folder / f"{self.key}.samples.csv.gz")
    options = property(lambda self: self.folder / f"{self.key}.options.json")
    done = property(lambda self: self.folder / f"{self.key}.done.json")

    def store(self, output) -> None:
        """Store a ``CaseOutput``: the data files first, then ``done.json`` with their checksums: a case counts as cached only once
        that file exists and verifies."""
        write_csv(output.samples, self.samples, gzip_level=1)
        write_json(output.options, self.options)
        write_csv(output.metrics.assign(case=self.key), self.metrics)
        write_json({"key": self.key, "metrics_rows": len(output.metrics), "samples_rows": len(output.samples),
                    "sha256": {p.name: sha256_file(p) for p in (self.metrics, self.samples, self.options)}},
                   self.done)

    def state(self) -> str:
        """``missing`` (never finished), ``ok`` (every checksum and row count verifies) or ``corrupt``."""
        if not self.done.exists():
            return "missing"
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



@contextmanager
def folder_lock(folder: SweepDir):
    """Hold the folder's lock for the duration; a second sweep on the same folder is refused in one line."""
    try:
        folder.root.mkdir(parents=True, exist_ok=True)
        fh = open(folder.lock, "a")
    except OSError as exc:
        raise StudyError(f"cannot use {folder.root} as a sweep folder: {exc.strerror or exc}") from None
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


def aggregates_verify(folder: SweepDir, digest: str, n_rows: int) -> bool:
    """The aggregate tables exist, were built from exactly these cases (the manifest's digest) and are
    the files the manifest vouches for (SHA-256), with the expected number of metrics rows."""
    try:
        manifest = json.loads(folder.manifest.read_text())
        tables = manifest.get("tables", {})
        if manifest.get("cases_digest") != digest or tables.get("metrics.csv", {}).get("rows") != n_rows:
            return False
        return all(path.exists() and tables.get(path.name, {}).get("sha256") == sha256_file(path)
                   for path in folder.aggregates)
    except (OSError, ValueError, AttributeError):
        return False


