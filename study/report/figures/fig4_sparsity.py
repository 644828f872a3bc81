"""Figure 4 (the paper's Figure 8): the sparsity pattern of the simplified model's Jacobian C_q."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.report.figures.common import plt, save
from study.paths import ResultsDir


def make(results: Path, out: Path) -> dict:
    nz = pd.read_csv(ResultsDir(results).paper.sparsity)
    variants = list(dict.fromkeys(nz.variant))
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 4.4), squeeze=False,
                             layout="constrained")
    counts = {}
    for ax, variant in zip(axes[0], variants):
        rows = nz[nz.variant == variant]
        n_rows, n_cols = int(rows.n_rows.iloc[0]), int(rows.n_cols.iloc[0])
        pattern = np.zeros((n_rows, n_cols), dtype=bool)
        pattern[rows.row, rows.col] = True
        ax.spy(pattern, markersize=2.0, color="0.15")  # a neutral mark: the pattern is no series
        ax.set_title(f"orientation={variant}: {pattern.sum()} nonzeros of {n_rows} x {n_cols}", fontsize=8)
        counts[variant] = {"nonzeros": int(pattern.sum()), "shape": [n_rows, n_cols],
                           "density": float(pattern.mean())}
    fig.suptitle("Structural sparsity of the simplified model's Jacobian C_q", fontsize=10)
    return {"paths": save(fig, out, "fig4_sparsity"), "counts": counts}


def caption(data: dict) -> str:
    same = len({(v["nonzeros"], tuple(v["shape"])) for v in data["counts"].values()}) == 1
    return ("**Figure 4** (paper Figure 8). Every entry of C_q the assembly writes, per platform "
            "parameterization: " + ("the same shape and number of nonzeros for each."
                                    if same else "their counts differ (table)."))


def table(data: dict) -> list[dict]:
    return [{"orientation": k, "nonzeros": v["nonzeros"], "shape": f"{v['shape'][0]} x {v['shape'][1]}",
             "density (%)": f"{100 * v['density']:.1f}"} for k, v in data["counts"].items()]
