"""Shared plotting helpers: saving PNG + SVG, and a stable colour per pipeline label."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen: render to files only
import matplotlib.pyplot as plt  # noqa: E402

plt.rcParams.update({"figure.dpi": 110, "savefig.dpi": 130, "font.size": 9, "axes.grid": True,
                     "grid.alpha": 0.3, "svg.hashsalt": "delta-study"})

CHAIN_ANGLES_DEG = (30.0, 150.0, 270.0)
_PALETTE = {"loop-closure": "black", "simplified": "tab:blue", "exudyn": "tab:red", "mujoco": "tab:green"}
_VARIANT_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def colour(label: str, labels: list[str]) -> str:
    if label in _PALETTE:
        return _PALETTE[label]
    others = [l for l in labels if l not in _PALETTE]
    return _VARIANT_COLOURS[others.index(label) % len(_VARIANT_COLOURS)] if label in others else "grey"


def save(fig, out: Path, name: str) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix in ("png", "svg"):
        path = out / f"{name}.{suffix}"
        fig.savefig(path, bbox_inches="tight", metadata={"Date": None} if suffix == "svg" else None)
        paths.append(str(path))
    plt.close(fig)
    return paths
