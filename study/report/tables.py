"""The result tables the report reads, each read once per process: several figures, the claims and the
input check read the same files (the sweep's ``metrics.csv`` seven times, the paper step's samples three or
four times). ``read_table`` keeps what it read, keyed by the file (path, size, modification time) and the
reading options, and hands out a copy (a caller may change its frame). The report's figure workers are
forked after the input check and the claims' data are read: they inherit what is kept."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

_KEPT: dict = {}


def read_table(path: str | Path, reader=None, **options) -> pd.DataFrame:
    """``reader(path)`` (e.g. ``study.io.read_metrics``) or ``pd.read_csv(path, **options)``, read once per
    content of the file; a copy each call. FileNotFoundError as the reader raises it."""
    stat = os.stat(path)  # FileNotFoundError for a missing file, as pd.read_csv
    key = (str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns,
           None if reader is None else f"{reader.__module__}.{reader.__qualname__}", repr(sorted(options.items())))
    if key not in _KEPT:
        _KEPT[key] = reader(path) if reader is not None else pd.read_csv(path, **options)
    return _KEPT[key].copy()
