"""Every path the study reads or writes, in one place (showyourwork style).

Output folders are small objects naming their files, so that a folder given on the command line
(``--out``) has the same layout as the default one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
DEFAULT_ROBOT = MODELS / "d3s800.toml"
RESULTS = ROOT / "results"
REPORT = ROOT / "report"
DOCS = ROOT / "docs"


class _Folder:
    """A folder given as str or Path (stored as Path)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))


@dataclass(frozen=True)
class SweepDir(_Folder):
    """A sweep's folder: the aggregate tables, the manifest, the per-case cache and the lock."""

    root: Path

    @property
    def metrics(self) -> Path:
        return self.root / "metrics.csv"

    @property
    def samples(self) -> Path:
        return self.root / "samples.csv.gz"

    @property
    def paper_comparison(self) -> Path:
        return self.root / "paper_comparison.csv"

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    @property
    def cases(self) -> Path:
        return self.root / "cases"

    @property
    def lock(self) -> Path:
        return self.root / ".lock"

    @property
    def aggregates(self) -> tuple[Path, ...]:
        """The tables every sweep writes and its manifest vouches for (checksums), the manifest apart;
        ``samples`` only when asked for (``sweep --samples``), then vouched for in the same way."""
        return (self.metrics, self.paper_comparison)


@dataclass(frozen=True)
class PaperDir(_Folder):
    """``delta-study paper``: the paper's path through every study choice."""

    root: Path

    samples = property(lambda self: self.root / "samples.csv")
    extras = property(lambda self: self.root / "extras.csv")
    status = property(lambda self: self.root / "status.csv")
    cycle_samples = property(lambda self: self.root / "cycle_samples.csv")
    cycle_status = property(lambda self: self.root / "cycle_status.csv")
    cycle_extras = property(lambda self: self.root / "cycle_extras.csv")
    poses = property(lambda self: self.root / "poses.csv")
    sparsity = property(lambda self: self.root / "jacobian_sparsity.csv")
    describe = property(lambda self: self.root / "describe.json")
    manifest = property(lambda self: self.root / "manifest.json")


@dataclass(frozen=True)
class ConvergenceDir(_Folder):
    root: Path

    table = property(lambda self: self.root / "dt_convergence.csv")
    manifest = property(lambda self: self.root / "manifest.json")


@dataclass(frozen=True)
class ForwardDir(_Folder):
    """``delta-study forward``: the forward-dynamics study (study.experiments.forward_study)."""

    root: Path

    cycle_samples = property(lambda self: self.root / "cycle_samples.csv")
    cycle = property(lambda self: self.root / "cycle.csv")
    convergence = property(lambda self: self.root / "convergence.csv")
    energy = property(lambda self: self.root / "energy.csv")
    manifest = property(lambda self: self.root / "manifest.json")


@dataclass(frozen=True)
class MapsDir(_Folder):
    """The folder of one robot's maps: ``results/maps/<robot>/``."""

    root: Path

    workspace = property(lambda self: self.root / "workspace.csv")
    deviation = property(lambda self: self.root / "deviation.csv")
    manifest = property(lambda self: self.root / "manifest.json")


@dataclass(frozen=True)
class DesignDir(_Folder):
    """``delta-study design``: motor sizing, the mass sweep and the closed-loop tracking over the cycle."""

    root: Path

    sizing = property(lambda self: self.root / "sizing.csv")
    sensitivity = property(lambda self: self.root / "sensitivity.csv")
    tracking = property(lambda self: self.root / "tracking.csv")
    manifest = property(lambda self: self.root / "manifest.json")


def maps_dir(results: Path, name: str) -> MapsDir:
    """Where the maps of robot ``name`` (a name from ``models/``) go under the results folder."""
    return MapsDir(Path(results) / "maps" / name)


@dataclass(frozen=True)
class ResultsDir(_Folder):
    """``results/``: what every step writes, and where the report reads it."""

    root: Path = RESULTS

    sweep = property(lambda self: SweepDir(self.root / "sweep"))
    paper = property(lambda self: PaperDir(self.root / "paper"))
    convergence = property(lambda self: ConvergenceDir(self.root / "convergence"))
    forward = property(lambda self: ForwardDir(self.root / "forward"))
    regress = property(lambda self: SweepDir(self.root / "regress"))
    bench = property(lambda self: self.root / "bench.json")
    timing = property(lambda self: self.root / "timing")  # per command: wall and CPU seconds of its last run
    baseline = property(lambda self: SweepDir(self.root / "baseline"))
    maps = property(lambda self: self.root / "maps")
    #: every model's torque and tracking errors over the masses of [inertia] (study.experiments.sizing)
    mass_sensitivity = property(lambda self: self.root / "mass_sensitivity.csv")
    #: the design and control study (study.experiments.design_study)
    design = property(lambda self: DesignDir(self.root / "design"))


@dataclass(frozen=True)
class ReportDir(_Folder):
    root: Path = REPORT

    report = property(lambda self: self.root / "report.md")
    figures = property(lambda self: self.root / "figures")


#: The committed baseline of the CI regression.
BASELINE = ResultsDir().baseline
SWEEP = ResultsDir().sweep
FIGURES = ReportDir().figures
