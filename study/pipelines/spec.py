"""What a pipeline declares about itself: one ``PipelineSpec`` per pipeline, exported by the pipeline's own
module as ``SPEC``.

Everything the rest of the study needs to know about a pipeline is here, so that adding a pipeline is one
declaration: its variant keys and values (the default first), the engine packages its results depend on
(provenance and cache keys), the source files its results depend on (cache fingerprint), the quantities it
computes, its stated accuracy (what ``status == "ok"`` promises), its regression tolerances per metric, and
its display: label, and a style (colour and marker) for the default and for every other variant the study
draws. This module imports nothing from the registry (``study.pipelines``), so a pipeline module can import
it without a cycle.
"""

from __future__ import annotations

import math

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from study.errors import VariantError

#: Per-sample quantities a pipeline may compute, with their units (SI).
QUANTITIES = {"theta": "rad", "omega": "rad/s", "alpha": "rad/s^2", "tau": "N m"}

#: The variant ``mode``, one word for every pipeline that offers it (the default first): ``inverse`` is
#: driven by the path's motion and returns theta, omega, alpha (and tau); ``forward`` is driven by the
#: reference torques along the path and returns theta, omega, alpha (and the platform): tau is its input,
#: never one of its results (``mode_quantities``).
MODES = ("inverse", "forward")


def mode_quantities(inverse: tuple[str, ...]) -> Callable[[Mapping[str, str]], tuple[str, ...]]:
    """``variant_quantities`` of a pipeline with the ``mode`` variant: ``inverse`` as given, ``forward``
    without tau."""
    return lambda variant: tuple(q for q in inverse if q != "tau" or variant.get("mode") != "forward")

#: The metrics of each quantity, compared by the regression (peaks are the reference's, not compared).
QUANTITY_METRICS = {
    "theta": ("max_abs_theta_error",),
    "omega": ("max_abs_omega_error", "rms_omega_error", "rel_max_omega_error"),
    "alpha": ("max_abs_alpha_error", "rel_max_alpha_error"),
    "tau": ("max_abs_tau_error", "rel_max_tau_error"),
}
#: Metrics every pipeline has, whatever it computes.
COMMON_METRICS = ("max_platform_error", "max_platform_angle", "max_residual")


#: Every metric a tolerance may be declared for.
ALL_METRICS = tuple(m for ms in QUANTITY_METRICS.values() for m in ms) + COMMON_METRICS


def compared_metrics(quantities: tuple[str, ...]) -> tuple[str, ...]:
    """The regression-compared metrics of a pipeline computing ``quantities``."""
    return tuple(m for q in quantities for m in QUANTITY_METRICS[q]) + COMMON_METRICS


#: How a metric reproduces, which decides how the regression compares it (``Tolerance.kind``).
VALUE = "value"  # deterministic to roundoff: |new - old| within atol + rtol |old| (+ the measured spread)
SOLVER = "solver"  # it sits at a solver's stopping tolerance: atol is that tolerance, moved to the metric's
#                    units from the pipeline's own Options (``Tolerance.of_case``), + the measured spread
CHAOTIC = "chaotic"  # a diverging or chaotic computation: only its status and order of magnitude reproduce
KINDS = (VALUE, SOLVER, CHAOTIC)


@dataclass(frozen=True)
class Tolerance:
    """A value drifts when ``|new - old| > atol + rtol |old|`` (plus the regression's multiple of the
    spread measured when the baseline was written, ``study.experiments.regress``).

    ``kind`` is ``VALUE``, ``SOLVER`` or ``CHAOTIC``. A ``SOLVER`` tolerance may give its absolute part per
    case: ``of_case(row)`` (the metrics row: its ``dt``, peaks) replaces ``atol``. A ``CHAOTIC`` metric is
    compared by order of magnitude: ``|log10 |new| - log10 |old|| <= decades`` (values both at or below
    ``atol`` count as equal), never by value."""

    atol: float
    rtol: float = 0.0
    kind: str = VALUE
    of_case: Callable[[Mapping], float] | None = field(default=None, compare=False)
    decades: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown tolerance kind {self.kind!r}; known: {', '.join(KINDS)}")

    def allowed(self, old: float, case: Mapping | None = None) -> float:
        """The allowed |new - old| (declared part only) of a metric whose baseline value is ``old``."""
        atol = self.atol
        if self.of_case is not None and case is not None:
            per_case = float(self.of_case(case))
            atol = per_case if math.isfinite(per_case) else atol  # a case without the peaks it scales by
        return atol + self.rtol * abs(old)


def absolute(theta: float, omega: float, alpha: float = 0.0, tau: float = 0.0,
             residual: float | None = None) -> dict[str, Tolerance]:
    """Absolute tolerances for an exact pipeline: theta (rad), omega (rad/s), alpha (rad/s^2), tau (N m);
    relative metrics get the rate's tolerance (they are of order error / peak, peaks of order 1);
    platform position and angle the angle's, the residual ``residual`` (default: the angle's)."""
    residual = theta if residual is None else residual
    per = {"theta": theta, "omega": omega, "alpha": alpha or omega, "tau": tau or omega}
    out = {m: Tolerance(per[q]) for q, metrics in QUANTITY_METRICS.items() for m in metrics}
    out.update(max_platform_error=Tolerance(theta), max_platform_angle=Tolerance(theta),
               max_residual=Tolerance(residual))
    return out


def relative(rtol: float, atol: float) -> dict[str, Tolerance]:
    """The same relative tolerance (with an absolute floor) for every metric."""
    return {m: Tolerance(atol, rtol) for m in ALL_METRICS}


def chaotic(floor: float, decades: float = 1.0) -> dict[str, Tolerance]:
    """Every metric of a chaotic computation: compared by order of magnitude (``decades``) only, values
    at or below ``floor`` counting as equal."""
    return {m: Tolerance(floor, kind=CHAOTIC, decades=decades) for m in ALL_METRICS}


@dataclass(frozen=True)
class Accuracy:
    """What ``status == "ok"`` promises, against the loop closure, per quantity: an absolute bound
    (``abs_*``, SI units) or a bound relative to the chain's peak on the path (``rel_*``); None where the
    pipeline states none. The report's verdicts and the tests use these numbers."""

    abs_theta: float | None = None
    abs_omega: float | None = None
    abs_alpha: float | None = None
    abs_tau: float | None = None
    rel_omega: float | None = None
    rel_alpha: float | None = None
    rel_tau: float | None = None
    #: A promise that grows with the path's conditioning, per quantity: (quantity, k, p) states
    #: |dq| <= k eps cond^p (theta, rad) or k eps cond^p x the chain's peak |q| (omega, alpha, tau), eps the
    #: float64 machine epsilon and cond the path's largest cond(dtheta/dP); the bound that holds is the
    #: larger of this and the fixed abs_/rel_ one (``bound``).
    cond_scaled: tuple[tuple[str, float, float], ...] = ()

    def bound(self, quantity: str, cond: float = 1.0, peak=None):
        """The promise for ``quantity`` on a path of condition ``cond``, with the chains' peaks ``peak``
        ((3,) or scalar; needed for relative bounds): a scalar or (3,) array, or None if nothing is stated."""
        eps = float(np.finfo(float).eps)
        candidates = []
        if getattr(self, "abs_" + quantity, None) is not None:
            candidates.append(np.asarray(getattr(self, "abs_" + quantity), dtype=float))
        relative = getattr(self, "rel_" + quantity, None) if quantity != "theta" else None
        if relative is not None and peak is not None:
            candidates.append(relative * np.asarray(peak, dtype=float))
        for name, k, power in self.cond_scaled:
            if name != quantity:
                continue
            scaled = k * eps * float(cond) ** power
            if quantity == "theta":
                candidates.append(np.asarray(scaled))
            elif peak is not None:
                candidates.append(scaled * np.asarray(peak, dtype=float))
        if not candidates:
            return None
        return np.maximum.reduce(np.broadcast_arrays(*candidates))

    def text(self) -> str:
        units = {"theta": "rad", "omega": "rad/s", "alpha": "rad/s^2", "tau": "N m"}
        parts = [f"|d{q}| < {getattr(self, 'abs_' + q):g} {units[q]}" for q in units
                 if getattr(self, "abs_" + q, None) is not None]
        parts += [f"|d{q}| < {getattr(self, 'rel_' + q):g} of peak" for q in ("omega", "alpha", "tau")
                  if getattr(self, "rel_" + q) is not None]
        parts += [f"|d{q}| < {k:g} eps cond^{p:g}" + ("" if q == "theta" else " of peak") + " if larger"
                  for q, k, p in self.cond_scaled]
        return ", ".join(parts) or "none stated"


@dataclass(frozen=True)
class Style:
    """How one pipeline-variant is drawn in every figure of the report: a matplotlib colour and marker."""

    colour: str
    marker: str


#: The style of a variant that declares none: grey crosses (the figure tests fail on two of them in one
#: figure, so an undeclared variant cannot pass unnoticed).
UNDECLARED = Style("grey", "x")


def overrides_key(changed: Mapping[str, str]) -> str:
    """``flarm=azimuth,solver=lstsq``: a variant's non-default values as in a choice, keys sorted; the key
    of ``PipelineSpec.styles``."""
    return ",".join(f"{k}={changed[k]}" for k in sorted(changed))


@dataclass(frozen=True)
class PipelineSpec:
    """Everything the study knows about one pipeline.

    Attributes
    ----------
    name : str
        Registry name (``--pipeline NAME``).
    run : callable
        ``run(robot, trajectory, variant, options=None) -> PipelineResult``; ``variant`` arrives resolved
        (every key, validated), ``options`` is the pipeline's own options object or None for its defaults.
    describe : callable or None
        ``describe(robot, variant) -> dict``: the model's own counts (Table 1).
    variants : mapping of str to tuple of str
        Each variant key and its allowed values, the default first.
    label, colour : str
        Display name and matplotlib colour of the default variant.
    marker : str
        Matplotlib marker of the default variant ("" for none).
    styles : mapping of str to Style
        The style of every other variant the study draws, keyed by its non-default values as in a choice
        (``overrides_key``: ``"flarm=azimuth,solver=lstsq"``). Colours are distinct over the whole study
        (a test checks every registered pipeline), so no figure can show two series in one colour.
    summary : str
        One line: what the pipeline is.
    quantities : tuple of str
        Which of ``QUANTITIES`` it computes in some variant (every consumer that iterates the metrics
        takes this union: a quantity a variant does not compute is NaN there, and skipped).
    variant_quantities : callable, optional
        ``variant_quantities(resolved_variant) -> tuple`` of the quantities that variant computes (a subset
        of ``quantities``; e.g. ``mode_quantities``); None: every variant computes ``quantities``. Read it
        through ``quantities_for``.
    packages : tuple of str
        Distribution names of the engines its results depend on (provenance, cache keys).
    sources : tuple of str
        Files or folders (relative to the project root, or absolute) its results depend on: a change in
        any of them invalidates its cached cases.
    accuracy : Accuracy or callable
        The stated accuracy, or a function of the resolved variant returning one (None: the variant is a
        diagnostic that states none).
    tolerances : callable
        ``tolerances(variant) -> {metric: Tolerance}`` for every compared metric of its quantities.
    reference : bool
        The closed-form reference (never flagged by the path-conditioning rule).
    check : callable, optional
        ``check(resolved_variant)`` raises a one-line VariantError for a combination of values the
        pipeline does not define.
    needs_inertia : bool
        It refuses a robot without a mass model (a torque-only pipeline).
    forward_options : callable or None
        For a pipeline with ``mode=forward``: makes the options object its forward runs take (``delta-study
        simulate`` and the forward study change its step or torque source: the object itself or its
        ``forward`` part); None without a forward mode.
    from_reference : tuple of str or callable
        The quantities (of ``quantities``) a variant does not compute but takes from the closed form or
        the command it is driven by, or a function of the resolved variant returning them: comparing them
        with the reference is no test, so the figures do not draw them (``copies_reference``).
    """

    name: str
    run: Callable
    variants: Mapping[str, tuple[str, ...]]
    tolerances: Callable[[Mapping[str, str]], Mapping[str, Tolerance]]
    describe: Callable | None = None
    label: str = ""
    colour: str = "grey"
    marker: str = "o"
    styles: Mapping[str, Style] = field(default_factory=dict)
    summary: str = ""
    quantities: tuple[str, ...] = ("theta", "omega")
    variant_quantities: Callable[[Mapping[str, str]], tuple[str, ...]] | None = None
    packages: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()
    accuracy: Accuracy | Callable[[Mapping[str, str]], Accuracy | None] | None = None
    reference: bool = field(default=False)
    check: Callable[[Mapping[str, str]], None] | None = None
    needs_inertia: bool = False
    from_reference: tuple[str, ...] | Callable[[Mapping[str, str]], tuple[str, ...]] = ()
    forward_options: Callable[[], object] | None = None

    def __post_init__(self) -> None:
        unknown = set(self.quantities) - set(QUANTITIES)
        if unknown:
            raise ValueError(f"pipeline {self.name!r}: unknown quantities {sorted(unknown)}")
        missing = set(compared_metrics(self.quantities)) - set(self.tolerances(self.defaults()))
        if missing:  # a forgotten tolerance must not fall back on a default silently
            raise ValueError(f"pipeline {self.name!r}: no regression tolerance for {sorted(missing)}")
        for key in self.styles:  # a style for a variant that cannot exist, or under a non-canonical key
            changed = dict(item.split("=", 1) for item in key.split(",") if "=" in item) if key else {}
            try:
                valid = bool(changed) and self._changed(self.resolve(changed)) == changed
            except VariantError:
                valid = False
            if not valid or overrides_key(changed) != key:
                raise ValueError(f"pipeline {self.name!r}: style key {key!r} is not a variant's non-default "
                                 "values with keys sorted (e.g. 'flarm=azimuth,solver=lstsq')")

    def quantities_for(self, variant: Mapping[str, str]) -> tuple[str, ...]:
        """The quantities the resolved ``variant`` computes (its results; an input such as the torques of
        a forward run is not one)."""
        if self.variant_quantities is None:
            return self.quantities
        return tuple(q for q in self.quantities if q in self.variant_quantities(variant))

    def defaults(self) -> dict[str, str]:
        return {key: values[0] for key, values in self.variants.items()}

    def resolve(self, overrides: Mapping[str, str] | None = None) -> dict[str, str]:
        """Defaults updated with ``overrides``; unknown keys or values are a VariantError."""
        overrides = dict(overrides or {})
        for key, value in overrides.items():
            if key not in self.variants:
                known = ", ".join(self.variants) or "none"
                raise VariantError(f"pipeline {self.name!r} has no variant key {key!r}; known keys: {known}")
            if value not in self.variants[key]:
                raise VariantError(f"pipeline {self.name!r}: variant {key}={value!r} unknown; allowed: "
                                   f"{', '.join(self.variants[key])}")
        resolved = {key: overrides.get(key, values[0]) for key, values in self.variants.items()}
        if self.check is not None:
            self.check(resolved)
        return resolved

    def copies_reference(self, variant: Mapping[str, str]) -> tuple[str, ...]:
        """The quantities the resolved ``variant`` takes from the reference instead of computing them."""
        return tuple(self.from_reference(variant) if callable(self.from_reference) else self.from_reference)

    def stated_accuracy(self, variant: Mapping[str, str]) -> Accuracy | None:
        return self.accuracy(variant) if callable(self.accuracy) else self.accuracy

    def _changed(self, variant: Mapping[str, str]) -> dict[str, str]:
        defaults = self.defaults()
        return {k: variant[k] for k in sorted(variant) if variant[k] != defaults.get(k)}

    def short_label(self, variant: Mapping[str, str]) -> str:
        """``simplified flarm=azimuth solver=lstsq``: the pipeline and its non-default values only."""
        return " ".join([self.name, *(f"{k}={v}" for k, v in self._changed(variant).items())])

    def style(self, variant: Mapping[str, str] | None = None) -> Style:
        """How the variant (resolved, or its non-default values) is drawn: the default's colour and marker,
        another variant's declared style, ``UNDECLARED`` for a variant without one."""
        changed = self._changed(variant or {})
        if not changed:
            return Style(self.colour, self.marker)
        return self.styles.get(overrides_key(changed), UNDECLARED)

    def declares_style(self, variant: Mapping[str, str] | None = None) -> bool:
        changed = self._changed(variant or {})
        return not changed or overrides_key(changed) in self.styles
