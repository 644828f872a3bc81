"""The step store: the outputs of the report's computing steps (``paper``, ``convergence``, ``forward``,
``design``, each robot's ``maps``) kept under ``results/store/steps/<step>/`` by a key of their inputs and
code, so that ``make report`` on a clone whose code is unchanged takes them instead of recomputing them.

What a key covers (``step_key``): the step's name and inputs (the robot's parameters, the step's options;
never ``--jobs``, which no table depends on), the versions of every package a result of the study depends
on (``study.pipelines.study_packages``), the Python version (major.minor), and the bytes of every source
file of ``study/`` and ``models/`` (``.py``, ``.toml``, ``.xml``) by its path relative to the project: all
of the study's code but the report's own (``study/report/``: figures and words, downstream of every step;
a test checks that no step imports it). The key is therefore coarse on purpose: any edit to a pipeline,
an experiment, the command line or a robot recomputes every step, and nothing a step reads can be missed
(the sweep's case store, keyed per pipeline, checks a share of its cases instead).

A stored step is one folder: each output file gzip-compressed (``NAME.gz``, no time stamp, so the same
output gives the same bytes) and ``step.json``, written last, with the key, the SHA-256 and size of each
original file, and when, where and at which commit it was computed. Taking a step verifies every file
against ``step.json`` and puts them at the step's output folder together (``study.io.atomic_paths``);
beside them ``taken.json`` says the step came from the store and what its record says, so that the
report can say which of its numbers were computed in this run and which were taken. A step computed in
this run replaces its stored folder (renamed into place: a reader sees the old one or the new one).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import platform
import shutil
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path

from study.errors import StudyError
from study.experiments.sweep.cache import source_files
from study.io import atomic_paths, check_output, dump_json, read_bounded_bytes
from study.paths import ROOT
from study.provenance import package_versions, provenance

#: The steps the store keeps, each with its output folder under the results folder. ``maps`` is one step per
#: robot (``maps/<name>``, a folder each). The command of each takes ``--store`` (``study.cli``) and
#: ``make report`` passes it (a test reads the Makefile); the report says of each where its files came from.
STEPS = {"maps": "maps", "paper": "paper", "convergence": "convergence", "design": "design",
         "forward": "forward"}
#: The study's code a step may run, as folders relative to the project (their ``sweep.cache.SOURCE_SUFFIXES``
#: files); ``NOT_INPUTS`` are left out.
STEP_SOURCES = ("study", "models")
NOT_INPUTS = ("study/report/",)
#: The name of the record each stored step holds and of the note a taken step leaves beside its files.
RECORD, TAKEN = "step.json", "taken.json"
#: Bounds on what is read from the store (the paper step's files are ~18 MB, ~5 MB compressed).
MAX_STEP_BYTES = 128 * 2**20


def step_key(step: str, inputs: dict, root: Path = ROOT) -> str:
    """The key of ``step`` run on ``inputs`` (JSON-serialisable) by the code under ``root``."""
    from study.pipelines import study_packages

    h = hashlib.sha256(json.dumps({"step": step, "inputs": inputs, "packages": package_versions(study_packages()),
                                   "python": ".".join(platform.python_version_tuple()[:2])},
                                  sort_keys=True, default=str).encode())
    sources = ((name, file) for entry in STEP_SOURCES for name, file in source_files(entry, Path(root))
               if not name.startswith(NOT_INPUTS))
    for name, file in sources:
        h.update(name.encode())
        h.update(hashlib.sha256(file.read_bytes()).digest())
    return h.hexdigest()[:20]


@dataclass(frozen=True)
class StepStore:
    """``root``: the folder of stored steps (``results/store/steps``)."""

    root: Path

    def folder(self, step: str) -> Path:
        return Path(self.root) / step

    def record(self, step: str) -> dict | None:
        """The stored step's ``step.json``, or None when there is none (or it is not a JSON object)."""
        path = self.folder(step) / RECORD
        if not path.is_file():
            return None
        try:
            record = json.loads(read_bounded_bytes(path, f"step store record {path}", 2**20))
        except ValueError:
            raise StudyError(f"step store: {path} is not JSON; delete the folder to recompute the step") from None
        return record if isinstance(record, dict) else None

    def take(self, step: str, key: str, out: Path) -> dict | None:
        """Put the stored files of ``step`` at ``out`` when they were stored under ``key`` (else None and
        nothing written). Every file is checked against the record first; a mismatch is an error in one
        line (a store edited or truncated by hand), never a silent recompute."""
        record = self.record(step)
        if record is None or record.get("key") != key:
            return None
        files = record.get("files")
        try:
            valid = isinstance(files, dict) and files and not any("/" in n or n.startswith(".") for n in files) \
                and all(int(f["bytes"]) >= 0 and isinstance(f["sha256"], str) for f in files.values())
        except (KeyError, TypeError, ValueError):
            valid = False
        if not valid:
            raise StudyError(f"step store: {self.folder(step) / RECORD} lists no valid files")
        if sum(int(f["bytes"]) for f in files.values()) > MAX_STEP_BYTES:
            raise StudyError(f"step store: {step} holds more than {MAX_STEP_BYTES >> 20} MiB")
        contents = {}
        for name, meta in files.items():
            packed = self.folder(step) / f"{name}.gz"
            data = _gunzip(read_bounded_bytes(packed, f"step store file {packed}", MAX_STEP_BYTES), int(meta["bytes"]))
            if data is None or len(data) != int(meta["bytes"]) or hashlib.sha256(data).hexdigest() != meta["sha256"]:
                raise StudyError(f"step store: {packed} does not match its record (SHA-256); "
                                 f"run the step with --refresh-store")
            contents[name] = data
        note = {"step": step, "key": key, "taken_from": str(self.folder(step)), "computed": record.get("computed")}
        Path(out).mkdir(parents=True, exist_ok=True)
        names = sorted(contents)
        with atomic_paths(*(Path(out) / n for n in names), Path(out) / TAKEN) as temps:
            for name, tmp in zip(names, temps):
                Path(tmp).write_bytes(contents[name])
            dump_json(note, temps[-1])
        return note

    def keep(self, step: str, key: str, inputs: dict, files: list[Path], computed: dict) -> None:
        """Store ``files`` (the step's outputs) under ``key``, replacing what was stored."""
        target = self.folder(step)
        target.parent.mkdir(parents=True, exist_ok=True)
        check_output(target / RECORD)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
        try:
            meta = {}
            for f in sorted(files, key=lambda p: p.name):
                data = Path(f).read_bytes()
                (tmp / f"{f.name}.gz").write_bytes(gzip.compress(data, compresslevel=6, mtime=0))
                meta[f.name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
            dump_json({"step": step, "key": key, "inputs": inputs, "files": meta, "computed": computed},
                      tmp / RECORD)
            old = target.with_name(f".{target.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            if target.exists():
                os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


@dataclass(frozen=True)
class StepRun:
    """What ``run_step`` did: ``taken`` whether the files came from the store, then ``note`` is the store's note
    (its files' record and where they came from) and ``value`` None; else ``value`` is what ``compute`` returned
    in this run (which may itself be None) and ``note`` None."""

    value: object = None
    note: dict | None = None

    @property
    def taken(self) -> bool:
        return self.note is not None


def run_step(store: StepStore | None, step: str, inputs: dict, out: Path, compute,
             refresh: bool = False) -> StepRun:
    """Take ``step`` from ``store`` when it holds it under this code and ``inputs``; else run it and store
    what it wrote. ``compute(folder)`` writes the step's files into ``folder`` (a fresh temporary folder
    beside ``out`` when there is a store, so that nothing but this run's files is stored; ``out`` itself
    without one) and returns what its caller wants back (a result object, or None). The files reach ``out``
    together."""
    import time

    from study.pipelines import study_packages

    out = Path(out)
    if store is None:
        value = compute(out)
        (out / TAKEN).unlink(missing_ok=True)
        return StepRun(value=value)
    key = step_key(step, inputs)
    if not refresh:
        note = store.take(step, key, out)
        if note is not None:
            return StepRun(note=note)
    wall, cpu = time.monotonic(), time.process_time()
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent) as tmp:
        written = Path(tmp) / out.name
        value = compute(written)
        files = sorted(f for f in written.iterdir() if f.is_file() and not f.name.startswith(".")) \
            if written.is_dir() else []
        if not files:
            raise StudyError(f"step {step} wrote no file")
        store.keep(step, key, inputs, files, {**provenance(study_packages()), "cpu": _cpu_name(),
                                              "wall_s": time.monotonic() - wall,
                                              "cpu_s_parent": time.process_time() - cpu})
        out.mkdir(parents=True, exist_ok=True)
        with atomic_paths(*(out / f.name for f in files)) as temps:
            for f, t in zip(files, temps):
                shutil.copyfile(f, t)
    (out / TAKEN).unlink(missing_ok=True)  # the files are this run's: no note says otherwise
    return StepRun(value=value)


def _gunzip(packed: bytes, size: int) -> bytes | None:
    """The gzip member ``packed`` inflated, or None when it is not one or inflates past ``size`` bytes (at
    most one byte past is ever produced)."""
    inflate = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        data = inflate.decompress(packed, size + 1)
    except zlib.error:
        return None
    return data if len(data) <= size and inflate.eof else None


def step_folders(results: Path, step: str) -> list[Path]:
    """The output folders of ``step`` under the results folder ``results`` that the store may have filled
    (``maps``: every robot's; none for a step the store does not keep)."""
    if step not in STEPS:
        return []
    folder = Path(results) / STEPS[step]
    if step == "maps":
        return sorted(p for p in folder.glob("*") if p.is_dir())
    return [folder]


def computed_date(note: dict) -> str:
    """When the stored step a taken ``note`` names was computed (ISO date and time; ``?`` when unknown)."""
    return str((note.get("computed") or {}).get("date", "?"))


def taken_note(out: Path) -> dict | None:
    """The note a step taken from the store left in its output folder ``out`` (None: computed here)."""
    path = Path(out) / TAKEN
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"
