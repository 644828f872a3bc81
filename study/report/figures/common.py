"""Shared plotting helpers: saving PNG + SVG, and a stable colour per pipeline label."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen: render to files only
import matplotlib.pyplot as plt  # noqa: E402

from study.io import atomic_path  # noqa: E402

plt.rcParams.update({"figure.dpi": 110, "savefig.dpi": 130, "font.size": 9, "axes.grid": True,
                     "grid.alpha": 0.3, "svg.hashsalt": "delta-study"})

def chain_angles_deg(manifest: Path) -> tuple[float, ...]:
    """The chain angles (deg) of the robot a result was computed for, from its manifest."""
    robot = json.loads(Path(manifest).read_text())["robot"]
    return tuple(round(math.degrees(a), 9) % 360.0 for a in robot["alpha"])

_VARIANT_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def colour(label: str, labels: list[str]) -> str:
    """A pipeline's default variant (its label is its name) in the colour its spec declares; the other
    variants in a fixed cycle by their order in ``labels``."""
    from study.pipelines import get_spec, pipeline_names
    defaults = set(pipeline_names())
    if label in defaults:
        return get_spec(label).colour
    others = [l for l in labels if l not in defaults]
    return _VARIANT_COLOURS[others.index(label) % len(_VARIANT_COLOURS)] if label in others else "grey"


def fmt(x) -> str:
    """A number in captions and tables: 3 significant digits, n/a when missing or not finite."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.2e}"


def save(fig, out: Path, name: str) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix in ("png", "svg"):
        path = out / f"{name}.{suffix}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=suffix, bbox_inches="tight",
                        metadata={"Date": None} if suffix == "svg" else None)
        paths.append(str(path))
    plt.close(fig)
    return paths
