"""Atomic file writes: write to a temporary file beside the target, then rename. An interruption or an
error never leaves a partial or corrupt table behind."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pandas as pd


@contextmanager
def atomic_path(target: str | Path):
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success only."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_csv(frame: pd.DataFrame, target: str | Path, float_format: str | None = None) -> None:
    """CSV (gzip when ``target`` ends in .gz); floats as shortest round-trip text unless ``float_format``."""
    compression = "gzip" if str(target).endswith(".gz") else None
    with atomic_path(target) as tmp:
        frame.to_csv(tmp, index=False, float_format=float_format, compression=compression)


def write_json(data, target: str | Path) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_jsonable) + "\n")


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
