"""Every path the study reads or writes, in one place (showyourwork style)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
DEFAULT_ROBOT = MODELS / "d3s800.toml"
RESULTS = ROOT / "results"
SWEEP = RESULTS / "sweep"
BASELINE = RESULTS / "baseline"
REPORT = ROOT / "report"
FIGURES = REPORT / "figures"
