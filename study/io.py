"""Atomic file writes: write to a temporary file beside the target, then rename. An interruption or an
error never leaves a partial or corrupt table behind, and files written together (a table and its
provenance) appear together or not at all.

Only a missing target or an existing regular file is ever replaced: a folder, a device node (``/dev/null``
would be replaced by a regular file under root), a FIFO or a symbolic link at the target is refused
before anything is written, with a one-line StudyError naming it.
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import json
import os
import secrets
import shutil
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pandas as pd

from study.errors import StudyError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _reason(exc: OSError) -> str:
    """The OS's one-line reason (``No space left on device``), without the file names it may carry."""
    return (exc.strerror or str(exc) or type(exc).__name__).replace("\n", " ")


def _kind(mode: int) -> str:
    for test, word in ((stat.S_ISDIR, "a folder"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return word
    return "a special file"


def check_output(target: str | Path) -> Path:
    """Refuse an output path that must not be replaced; return it as a Path.

    Accepted: a path that does not exist yet, or an existing regular file (replaced). Refused with a
    StudyError naming the path: anything else at the target, including a symbolic link (``lstat``, so
    the link itself is judged and never followed or replaced).
    """
    target = Path(target)
    try:
        mode = os.lstat(target).st_mode
    except FileNotFoundError:
        return target
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        raise StudyError(f"cannot write {target}: {_reason(exc) if isinstance(exc, OSError) else exc}") from None
    if not stat.S_ISREG(mode):
        raise StudyError(f"refusing to write {target}: it exists and is {_kind(mode)}, not a regular file")
    return target


def _temporary_beside(target: Path) -> Path:
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise StudyError(f"cannot write {target}: {_reason(exc)}") from None
    os.close(fd)
    return Path(tmp)


@contextmanager
def atomic_paths(*targets: str | Path):
    """Yield one temporary path per target (a tuple, in order); rename them all onto their targets only
    once the body has written every one of them, so the targets appear together or not at all.

    Every target is checked up front (``check_output``) before any temporary is made. An OSError while
    the body writes (a full disk: ENOSPC) or while renaming is a StudyError naming the target; every
    temporary is removed, and when a later rename fails the targets renamed before it are put back as
    they were (their previous content, or no file), so a failure never leaves one file of the set behind.

    The files get the permissions an ordinary ``open`` would give them (mkstemp makes them 0600).
    """
    paths = [check_output(t) for t in targets]
    if len({os.path.abspath(p) for p in paths}) != len(paths):
        raise StudyError(f"the same output is named twice: {', '.join(map(str, paths))}")
    temps: list[Path] = []
    try:
        for target in paths:
            temps.append(_temporary_beside(target))
        try:
            yield tuple(temps)
        except OSError as exc:
            raise StudyError(f"cannot write {_named(exc, paths, temps)}: {_reason(exc)}") from None
        _commit(paths, temps)
    finally:
        for tmp in temps:
            _unlink_quietly(tmp)


def _named(exc: OSError, paths: list[Path], temps: list[Path]) -> str:
    """The target an OSError is about: the one whose temporary it names, else all of them."""
    for target, tmp in zip(paths, temps):
        if exc.filename is not None and os.fspath(exc.filename) == os.fspath(tmp):
            return str(target)
    return " and ".join(map(str, paths))


def _commit(paths: list[Path], temps: list[Path]) -> None:
    """Rename every temporary onto its target; on a failure undo the renames already done."""
    mode = 0o666 & ~_umask()
    done: list[tuple[Path, Path | None]] = []  # (target, hard link to its previous content or None)
    current = paths[0]
    try:
        for target, tmp in zip(paths, temps):
            current = target
            os.chmod(tmp, mode)
        for i, (target, tmp) in enumerate(zip(paths, temps)):
            current = target
            check_output(target)  # a folder or a link made meanwhile is still refused, not replaced
            # Only a target that a later rename could force us to undo needs its old content kept.
            backup = _backup(target) if i < len(paths) - 1 else None
            os.replace(tmp, target)
            done.append((target, backup))
    except BaseException as exc:
        for target, backup in reversed(done):
            _undo(target, backup)
        if isinstance(exc, OSError):
            raise StudyError(f"cannot write {current}: {_reason(exc)}") from None
        raise
    for _, backup in done:
        if backup is not None:
            _unlink_quietly(backup)


def _backup(target: Path) -> Path | None:
    """A hard link to the target's current content (None when there is no file), to undo a rename."""
    if not os.path.lexists(target):
        return None
    # Named like the temporaries (.NAME.*.tmp), so that a clean-up of stale temporaries also finds one
    # left by a killed process.
    backup = target.parent / f".{target.name}.{secrets.token_hex(6)}.old.tmp"
    try:
        os.link(target, backup)  # instant, and never overwrites: a name clash is an error, not a lost file
    except OSError:  # a file system without hard links: a copy does the same job
        shutil.copy2(target, backup)
    return backup


def _undo(target: Path, backup: Path | None) -> None:
    """Put a target back as it was before its rename: its previous content, or no file."""
    try:
        if backup is None:
            _unlink_quietly(target)
        else:
            os.replace(backup, target)
    except OSError:  # nothing more can be done; the error that got us here is the one reported
        pass


def _unlink_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


@contextmanager
def atomic_path(target: str | Path):
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success only.

    One-file form of ``atomic_paths`` (the same checks: only a missing target or a regular file is
    replaced; a write error such as a full disk is a StudyError naming ``target``, leaving no file).
    """
    with atomic_paths(target) as (tmp,):
        yield tmp


@contextmanager
def _errors_name(path: str | Path):
    """Give an OSError raised while writing ``path`` that file name (a failed write, e.g. ENOSPC, carries
    none), so that ``atomic_paths`` can say which of its targets could not be written."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(path)) from None


def dump_csv(frame: pd.DataFrame, path: str | Path, float_format: str | None = None,
             gzip: bool = False, gzip_level: int = 9) -> None:
    """Write ``frame`` straight to ``path`` (no temporary): for use inside ``atomic_paths``."""
    compression = {"method": "gzip", "compresslevel": gzip_level} if gzip else None
    with _errors_name(path):
        frame.to_csv(path, index=False, float_format=float_format, compression=compression)


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex), read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_csv(frame: pd.DataFrame, target: str | Path, float_format: str | None = None,
              gzip_level: int = 9) -> None:
    """CSV (gzip at ``gzip_level`` when ``target`` ends in .gz); floats as shortest round-trip text unless
    ``float_format``."""
    with atomic_path(target) as tmp:
        dump_csv(frame, tmp, float_format=float_format, gzip=str(target).endswith(".gz"), gzip_level=gzip_level)


#: The prefix of a table's per-variant-key columns (``v_solver``: the resolved value of the key ``solver``,
#: empty where the row's pipeline has no such key); ``study.experiments.cases`` builds and reads them.
VARIANT_PREFIX = "v_"


def _csv_header(path: str | Path) -> list[str]:
    """The column names of a CSV file (its first record), read by the csv module: pandas spent ~4 ms on a
    ``nrows=0`` read, as much as on a whole case's metrics, and the sweep reads one per case."""
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", newline="") as f:
        return next(csv.reader(f), [])


#: The columns of a metrics table read as text (and the ``v_*`` ones); every other column is a number.
TEXT_COLUMNS = ("case", "message", "status", "label", "variant", "path", "robot", "path_kind", "law", "start")


def read_metrics(path: str | Path) -> pd.DataFrame:
    """A metrics table (sweep, baseline or cache entry): empty messages stay empty strings, blank
    numbers are NaN (a failed case has no metrics)."""
    text = {c: str for c in _csv_header(path) if c in TEXT_COLUMNS or c.startswith(VARIANT_PREFIX)}
    frame = pd.read_csv(path, keep_default_na=False, na_values=[""], dtype=text)
    for c in text:
        if c not in ("status",):
            frame[c] = frame[c].fillna("")
    return frame


def dump_json(data, path: str | Path) -> None:
    """Write ``data`` as indented JSON straight to ``path``: for use inside ``atomic_paths``."""
    text = json.dumps(data, indent=2, sort_keys=False, default=_jsonable) + "\n"
    with _errors_name(path):
        Path(path).write_text(text)


def write_json(data, target: str | Path) -> None:
    with atomic_path(target) as tmp:
        dump_json(data, tmp)


def _jsonable(obj):
    try:
        import numpy as np
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"


def read_bounded_bytes(path: str | Path, what: str, max_bytes: int) -> bytes:
    """The bytes of an input file (``what``: "robot file", "CSV path file"): a regular file of at most
    ``max_bytes``; a one-line ParameterError naming it otherwise.

    Opened non-blocking, so that a FIFO (which would block ``open`` until a writer appears) is seen and
    refused by ``fstat`` instead of hanging; devices and folders are refused the same way, and at most one
    byte past the limit is ever read (``/dev/zero`` grew without end).
    """
    from study.errors import ParameterError

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise ParameterError(f"{what} not found: {path} (it cannot be read)") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        raise ParameterError(f"{what} {path} cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise ParameterError(f"{what} {path} is not a regular file (it is a {_file_kind(mode)})")
    with os.fdopen(fd, "rb") as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise ParameterError(f"{what} {path} cannot be read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ParameterError(f"{what} {path} is larger than {max_bytes} bytes (the limit)")
    return data


def read_bounded_text(path: str | Path, what: str, max_bytes: int, encoding: str = "utf-8") -> str:
    """The text of an input file, read as ``read_bounded_bytes`` reads it (a regular file of at most
    ``max_bytes``), decoded with ``encoding``; a one-line ParameterError naming it otherwise."""
    from study.errors import ParameterError

    data = read_bounded_bytes(path, what, max_bytes)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{what} {path}: not UTF-8 text (byte {data[exc.start]:#04x} at offset "
                             f"{exc.start})") from None
