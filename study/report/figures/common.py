"""Shared plotting helpers: saving PNG + SVG, each pipeline-variant's style from its spec (one colour and
marker for the whole report), the reference's line, neutral marks, and one legend outside the data."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen: render to files only
import matplotlib.pyplot as plt  # noqa: E402

from study.io import atomic_path  # noqa: E402
from study.pipelines import REFERENCE, get_spec  # noqa: E402
from study.pipelines.spec import Style  # noqa: E402

#: Pixels per inch of the saved figures, and of the figures on screen: one value, so that a figure measured after
#: it was saved (its legend's and axes' boxes) is the picture in the file, not a layout at another resolution.
DPI = 130
plt.rcParams.update({"figure.dpi": DPI, "savefig.dpi": DPI, "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})


def chain_angles_deg(manifest: Path) -> tuple[float, ...]:
    """The chain angles (deg) of the robot a result was computed for, from its manifest."""
    robot = json.loads(Path(manifest).read_text())["robot"]
    return tuple(round(math.degrees(a), 9) % 360.0 for a in robot["alpha"])

#: Colour of marks that are no series (chain planes, the base of the robot): a neutral grey. Series have
#: colours, marks are neutral (grey or black), so a mark is never read as a pipeline.
DECORATION = "0.6"
#: The reference is drawn black and dashed in every figure, under its short label.
REFERENCE_LINE = dict(color="black", ls="--", lw=1.3)


def variant_from_text(text: str) -> dict[str, str]:
    """``"flarm=spin orientation=hybrid"`` (a table's ``variant`` column) -> dict; ``"-"`` -> {}."""
    text = str(text)
    return {} if text in ("", "-") else dict(item.split("=", 1) for item in text.split())


@dataclass(frozen=True)
class Series:
    """One pipeline-variant as the figures draw it: its spec's short label and style."""

    label: str
    pipeline: str
    variant: dict
    style: Style

    @classmethod
    def of(cls, pipeline: str, variant: dict) -> "Series":
        spec = get_spec(pipeline)
        return cls(spec.short_label(variant), pipeline, dict(variant), spec.style(variant))

    def kw(self, markevery=None, ms: float = 3.5, lw: float = 1.1) -> dict:
        """Keyword arguments of ``ax.plot`` for this series."""
        return dict(color=self.style.colour, marker=self.style.marker or None, markevery=markevery, ms=ms,
                    lw=lw, label=self.label)

    def copies(self, quantity: str) -> bool:
        """The variant takes ``quantity`` from the reference: comparing it is no test, it is not drawn."""
        return quantity in get_spec(self.pipeline).copies_reference(self.variant)


def series_in(frame, reference: bool = False) -> list[Series]:
    """The pipeline-variants of a table (columns ``pipeline`` and ``variant``), in order of appearance,
    without the reference unless ``reference``."""
    out = {}
    for pipeline, variant in zip(frame.pipeline, frame.variant):
        if (pipeline == REFERENCE and not reference) or (pipeline, variant) in out:
            continue
        out[(pipeline, variant)] = Series.of(pipeline, variant_from_text(variant))
    return list(out.values())


def legend_outside(fig, ncol: int = 3, where: str = "lower center", **kw):
    """One legend for the whole figure, outside every axes (the figure needs ``layout="constrained"``):
    every labelled artist of every axes, once, in order of first appearance."""
    handles = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if not handles:
        return None
    return fig.legend(list(handles.values()), list(handles), loc=f"outside {where}", ncol=ncol, fontsize=7,
                      **kw)


def fmt(x) -> str:
    """A number in captions and tables: 3 significant digits, n/a when missing or not finite."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.2e}"


#: The formats every figure is saved in: PNG, what report.md and the HTML page show (SVG, which nothing
#: read, was 20-35 % of the drawing time).
FORMATS = ("png",)


def save(fig, out: Path, name: str) -> list[str]:
    """``fig`` written atomically as ``out/name.<format>`` for each of ``FORMATS``; the paths, PNG first.

    A figure with a layout engine (every figure of the report: ``layout="constrained"``) is saved at its own
    size, the engine having fitted its axes, titles and outside legend into it; a crop to the drawn content
    (``bbox_inches="tight"``) measured every artist's extent once more, about a fifth of the drawing time, for
    a border of a few pixels. A figure without one is cropped, so that nothing it drew outside its canvas is
    lost."""
    out.mkdir(parents=True, exist_ok=True)
    crop = "tight" if fig.get_layout_engine() is None else None
    paths = []
    for suffix in FORMATS:
        path = out / f"{name}.{suffix}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=suffix, bbox_inches=crop)
        paths.append(str(path))
    plt.close(fig)
    return paths
