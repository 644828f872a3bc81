"""The report's claims, each one function of the study's data with its rule and thresholds beside it.

Two kinds, kept apart: **the paper's claims** (``PAPER_CLAIMS``: only what the paper says, each row carrying
the sentence it says it in, ``QUOTES``, quoted exactly from the paper's text) and **our own questions**
(``OUR_CLAIMS``: accelerations, torques, the formulation candidate), which the paper does not ask.

A claim function takes the ``StudyData`` (everything the report reads, loaded once from ``results/``) and
returns its ``Claim`` rows: the claim, what was measured, and the verdict its rule gives, one of
``VERDICTS``. A claim whose data are missing returns no row rather than a guess. Rows are selected by their
pipeline and variant columns (``v_*``) or by the exact canonical variant of a study choice
(``study.experiments.design`` names the choices), never by searching the text of a label.

Before any comparison is called a test, ``comparison_kind`` asks what was compared: a quantity the pipeline
takes from the reference (``taken_from_reference``) is **not a test**; a quantity an engine's model
evaluates at states built from the reference or projected onto its constraints (``AT_CONSISTENT_STATES``)
tests that model, **at consistent states**, not the engine's integrator.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.cases import N_CHAINS, PipelineChoice, row_variant, variant_column
from study.experiments.design import (CANDIDATE, CANDIDATE_NEWTON, COST_TOPOLOGIES, DIRECT_APPROACH,
                                      HEADING_HYPOTHESIS, PAPER_LITERAL, STATED_MODEL, TORQUE_CHOICES, TYPICAL,
                                      TYPICAL_RAW)
from study.io import VARIANT_PREFIX, read_metrics
from study.paths import ResultsDir
from study.pipelines import REFERENCE, get_spec
from study.pipelines.result import variant_label
from study.report.figures.common import chain_angles_deg
from study.report.figures.common import fmt as _fmt
from study.report.tables import read_table

# --- verdict classes -----------------------------------------------------------------------------------
CONFIRMED = "confirmed"
REFUTED = "refuted"
NOT_REPRODUCED = "not reproduced"
CANDIDATE_VERDICT = "candidate"
NOT_A_TEST = "not a test"
AT_CONSISTENT = "at consistent states"
#: Every verdict a claim can get, with what it means (the report's Methods print this table).
VERDICTS = {
    CONFIRMED: "the measurement meets the claim's rule",
    REFUTED: "the measurement contradicts the claim",
    NOT_REPRODUCED: "the paper's result did not appear in what we ran (the variant is named)",
    CANDIDATE_VERDICT: "a mechanism that reproduces the paper's result but is not proven to be the paper's",
    NOT_A_TEST: "a quantity the pipeline takes from the reference as input, or a relation that cannot fail",
    AT_CONSISTENT: "an engine's model evaluated at states built from the reference or projected onto its "
                   "constraints: it tests the model, not the engine's integrator",
}

# --- thresholds of the rules -----------------------------------------------------------------------------
#: A chain 'deviates' when its largest arm-rate error exceeds this share of its peak rate on the path.
DEVIATES_REL = 1e-3
#: The candidate reproduces the paper's pattern when, on paths along a chain's plane, that chain is at the
#: drift level of the clean direct approach (within this factor of it) and the other chains are off by more
#: than CANDIDATE_OFF of their peak rate.
CANDIDATE_DRIFT_FACTOR = 2.0
CANDIDATE_OFF = 0.1
CANDIDATE_ELEVATION = 45.0  # deg, the paper's
#: The figure the exact torque pipelines state (1e-6 of the chain's peak |tau|: the stated accuracy of the
#: simplified model, Exudyn and MuJoCo's arm-driven robot); a torque model that states none is held to it
#: when the claim is that it reproduces the reference's torques.
EXACT_REL_TAU = 1e-6
#: Figure 5's relation (first 3-1-3 rate = -third) cannot fail when the middle angle stays at 0 (the two
#: rotations are then about the same axis) and the platform does not rotate: below this (rad), it is 0.
MIDDLE_ANGLE_ZERO = 1e-12
#: The paper's path (plan, elevation; deg).
PAPER_PATH = (45.0, 45.0)

# --- what a comparison tests -----------------------------------------------------------------------------
#: The quantities an engine's model evaluates at consistent states, not along its integrator's solution:
#: Exudyn with velocity=projected reads its accelerations and torques from its own M, f and C_q at the
#: projected state of each sample (study/pipelines/exudyn/README.md, "Accelerations", "Actuator torques");
#: MuJoCo's method=projected evaluates mj_inverse at states assembled from the command (the reference).
AT_CONSISTENT_STATES = (
    ("exudyn", {"velocity": "projected"}, ("alpha", "tau")),
    ("mujoco", {"drive": "arms", "method": "projected"}, ("tau",)),
)


def _matches(variant: dict, pattern: dict) -> bool:
    return all(variant.get(k) == v for k, v in pattern.items())


def taken_from_reference(pipeline: str, variant: dict) -> tuple[str, ...]:
    """The quantities the resolved ``variant`` of ``pipeline`` copies from the reference, as its spec
    declares them (``PipelineSpec.from_reference``: the fact lives with the pipeline)."""
    return get_spec(pipeline).copies_reference(variant)


def comparison_kind(pipeline: str, variant: dict, quantity: str) -> str | None:
    """NOT_A_TEST when ``quantity`` is the reference's own, AT_CONSISTENT when the engine's model is evaluated
    at consistent states, None when the comparison tests the pipeline's own computation."""
    if quantity in taken_from_reference(pipeline, variant):
        return NOT_A_TEST
    if any(name == pipeline and _matches(variant, pattern) and quantity in quantities
           for name, pattern, quantities in AT_CONSISTENT_STATES):
        return AT_CONSISTENT
    return None


# --- the paper's sentences ----------------------------------------------------------------------------
#: Each paper claim's sentence, quoted exactly (a test checks every one is in the paper's text after
#: whitespace is normalised).
QUOTES = {
    "typical_coincides": "Both typical MBS model results obtained from Adams simulation and the loop closure "
                         "method results obtained from a MATLAB subroutine coincided with each other",
    "end_effector": "The same motion behavior of the end effector was obtainable using the simplified MBS model",
    "horizontal": "the end effector preserved a horizontal orientation within all the simulation time",
    "arm_rates_wrong": "the simplified model failed in driving the actuated arms with the same velocities "
                       "obtained by using the other models",
    "flarm_blamed": "One possibility of not having the same desired velocities from the actuated arms is the "
                    "new added FLARM constraints",
    "in_plane": "the driving velocity of that chain obtained by the simplified MBS model will completely agree "
                "with the other two methods",
    "paper_path": "the results of the first chain drive which has an inclination angle of 30◦ are very close to "
                  "the exact real results",
    "sparse_pattern": "this sparse pattern is very sensitive to the slight changes of the matrix values and "
                      "causes errors in the results",
    "figure5": "These 3 consecutive rotations result in a zero rotational transformation of the end effector "
               "in space",
    "linsolve": "solved using MATLAB programing code by using the linear solver “lin-solve”",
    "cost": "The simplified model preserves lower computing costs and faster response than the typical MBS model",
}


def normalise(text: str) -> str:
    """Whitespace runs to one space (the paper's text is broken into lines)."""
    return re.sub(r"\s+", " ", text).strip()


@dataclass
class Claim:
    """One row: the claim, the paper's sentence (its own claims only), what we measured, the verdict (one of
    ``VERDICTS``) and the rule's reason in a few words."""

    claim: str
    measurement: str
    verdict: str
    why: str = ""
    quote: str = ""

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {', '.join(VERDICTS)}")

    @property
    def verdict_text(self) -> str:
        return f"**{self.verdict}**" + (f": {self.why}" if self.why else "")


@dataclass
class StudyData:
    """Everything the report reads, loaded once from ``results/``."""

    metrics: pd.DataFrame
    bench: dict | None
    described: dict
    manifest: dict
    comparison: pd.DataFrame
    status: pd.DataFrame
    extras: pd.DataFrame
    convergence: pd.DataFrame | None
    chain_angles: tuple[float, ...]
    samples: pd.DataFrame | None = None
    cycle_samples: pd.DataFrame | None = None
    cycle_status: pd.DataFrame | None = None
    sparsity: pd.DataFrame | None = None

    @classmethod
    def load(cls, results: Path) -> "StudyData":
        r = ResultsDir(results)

        def table(path):
            """A paper-step table, its variant columns as text ('true' stays 'true', not a boolean)."""
            if not path.exists():
                return None
            head = pd.read_csv(path, nrows=0).columns
            text = {c: str for c in head if c.startswith(VARIANT_PREFIX) or c in ("label", "pipeline", "variant")}
            frame = pd.read_csv(path, keep_default_na=False, na_values=[""], dtype=text)
            for c in text:
                frame[c] = frame[c].fillna("")
            return frame

        return cls(metrics=read_table(r.sweep.metrics, read_metrics),
                   bench=json.loads(r.bench.read_text()) if r.bench.exists() else None,
                   described=json.loads(r.paper.describe.read_text()),
                   manifest=json.loads(r.sweep.manifest.read_text()),
                   comparison=pd.read_csv(r.sweep.paper_comparison, keep_default_na=False, na_values=[""]),
                   status=pd.read_csv(r.paper.status, keep_default_na=False),
                   extras=table(r.paper.extras),
                   convergence=table(r.convergence.table),
                   chain_angles=chain_angles_deg(r.sweep.manifest),
                   samples=table(r.paper.samples), cycle_samples=table(r.paper.cycle_samples),
                   cycle_status=(pd.read_csv(r.paper.cycle_status, keep_default_na=False)
                                 if r.paper.cycle_status.exists() else None),
                   sparsity=table(r.paper.sparsity))

    def rows(self, choice: str, paper_lines: bool = True, kind: str | None = None, law: str | None = None,
             payload: float | None = 0.0) -> pd.DataFrame:
        """The cases of one study choice that did not fail (its exact pipeline and resolved variant); by
        default on the paper's kind of path (constant-speed lines), else of the given kind and law."""
        c = PipelineChoice.parse(choice)
        m = self.metrics
        rows = m[(m.pipeline == c.name) & (m.variant == variant_label(c.resolved())) & (m.status != "failed")]
        if paper_lines:
            kind, law = "line", "constant"
        if kind is not None:
            rows = rows[rows.path_kind == kind]
        if law is not None:
            rows = rows[rows.law == law]
        if payload is not None:
            rows = rows[rows.payload == payload]
        return rows

    def where(self, pipeline: str, **variant: str) -> pd.DataFrame:
        """Non-failed rows of ``pipeline`` whose variant columns have the given values."""
        m = self.metrics
        mask = (m.pipeline == pipeline) & (m.status != "failed")
        for key, value in variant.items():
            mask &= m[variant_column(key)] == value
        return m[mask]


def of_choice(frame: pd.DataFrame | None, choice: str) -> pd.DataFrame:
    """Rows of a paper-step table (samples, extras, cycle samples) of one choice: its pipeline and every
    resolved variant column."""
    if frame is None or frame.empty:
        return pd.DataFrame()
    c = PipelineChoice.parse(choice)
    mask = frame.pipeline == c.name
    for key, value in c.resolved().items():
        column = variant_column(key)
        if column not in frame:
            return frame.iloc[0:0]
        mask &= frame[column].astype(str) == value
    return frame[mask]


def label_of(choice: str) -> str:
    """The one label form of the report: ``pipeline key=value`` (non-default values only)."""
    return PipelineChoice.parse(choice).label


def full_label(choice: str) -> str:
    """``pipeline`` with every resolved key: what exactly ran (``simplified flarm=spin orientation=...``)."""
    c = PipelineChoice.parse(choice)
    return f"{c.name} {variant_label(c.resolved())}"


def paths_of(rows: pd.DataFrame) -> int:
    return len(rows) // N_CHAINS


def accuracy_of(choice: str):
    c = PipelineChoice.parse(choice)
    return get_spec(c.name).stated_accuracy(c.resolved())


def chain_plane_test(rows: pd.DataFrame, chain_angles: tuple[float, ...]) -> tuple[float, float]:
    """On paths along a chain plane (plan = alpha_i or alpha_i + 180, deg), the largest relative arm-rate
    error of that chain, and the largest relative error of the other chains on the same paths (both the
    largest: one definition for both sides)."""
    own, others = [], []
    for chain, alpha in zip(range(1, N_CHAINS + 1), chain_angles):
        on_plane = rows[rows.plan.isin([alpha, (alpha + 180.0) % 360.0])]
        own += list(on_plane[on_plane.chain == chain].rel_max_omega_error)
        others += list(on_plane[on_plane.chain != chain].rel_max_omega_error)
    return (max(own) if own else float("nan"), max(others) if others else float("nan"))


def finite_span(samples: pd.DataFrame) -> dict | None:
    """On one choice's per-sample table (tidy: one row per sample and chain): how many samples there are,
    how many have finite theta and omega on every chain, and the first time one does not (None if never)."""
    if samples.empty:
        return None
    by_t = samples.groupby("t")[["theta", "omega"]].apply(lambda g: bool(np.isfinite(g.to_numpy(float)).all()))
    bad = by_t[~by_t]
    return {"n": int(len(by_t)), "finite": int(by_t.sum()),
            "first_non_finite": float(bad.index.min()) if len(bad) else None}


def _on_paper_path(rows: pd.DataFrame) -> pd.DataFrame:
    return rows[(rows.plan == PAPER_PATH[0]) & (rows.elevation == PAPER_PATH[1])]


# === the paper's claims ===================================================================================

def claim_typical_coincides(d: StudyData) -> list[Claim]:
    """Rule: the typical model's largest errors are within its stated accuracy (Exudyn stands in for Adams)."""
    rows = d.rows(TYPICAL)
    if rows.empty:
        return []
    acc = accuracy_of(TYPICAL)
    th, om = rows.max_abs_theta_error.max(), rows.max_abs_omega_error.max()
    text = (f"`{label_of(TYPICAL)}` (Exudyn, standing in for Adams; rods, velocities projected onto its "
            f"constraints) against the loop closure: max abs dtheta {_fmt(th)} rad, max abs domega {_fmt(om)} "
            f"rad/s over {paths_of(rows)} constant-speed lines (stated {acc.text()})")
    raw = d.rows(TYPICAL_RAW)
    if len(raw):
        text += (f"; `{label_of(TYPICAL_RAW)}` (its integrator's own rates): max abs domega "
                 f"{_fmt(raw.max_abs_omega_error.max())} rad/s over {paths_of(raw)} lines")
    ok = th < acc.abs_theta and om < acc.abs_omega
    return [Claim("The typical model (with connecting rods) and the loop closure coincide.", text,
                  CONFIRMED if ok else REFUTED, "within the stated accuracy" if ok else "beyond the stated accuracy",
                  QUOTES["typical_coincides"])]


def claim_platform_driven(d: StudyData) -> list[Claim]:
    """Position: the driving constraint, met by construction (not a test). Orientation: a test, of the
    stated model (its stated theta accuracy as the bound, in rad)."""
    rows = d.where("simplified")
    if rows.empty:
        return []
    acc = accuracy_of(STATED_MODEL)
    stated = d.rows(STATED_MODEL)
    position = rows.max_platform_error.max()
    tilting = sorted(label for label, g in rows.groupby("label") if g.max_platform_angle.max() >= acc.abs_theta)
    out = [Claim("The simplified model drives the end effector along the path.",
                 f"largest platform position error of every simplified variant {_fmt(position)} m",
                 NOT_A_TEST, "the platform's position is the driving constraint, met by construction",
                 QUOTES["end_effector"])]
    if len(stated):
        angle = stated.max_platform_angle.max()
        text = f"`{label_of(STATED_MODEL)}`: largest platform rotation {_fmt(angle)} rad over {paths_of(stated)} lines"
        if tilting:
            text += "; it tilts under " + ", ".join(f"`{t}`" for t in tilting)
        kept = angle < acc.abs_theta
        out.append(Claim("The end effector keeps its horizontal orientation.", text, CONFIRMED if kept else REFUTED,
                         f"below {acc.abs_theta:g} rad" if kept else f"above {acc.abs_theta:g} rad",
                         QUOTES["horizontal"]))
    return out


def claim_arm_rates_wrong(d: StudyData) -> list[Claim]:
    """Rule: the stated model within its stated accuracy does not reproduce the paper's deviation. Its
    exactness is structural: once the platform is driven, each arm angle is fixed by |b_i - c_i| = Lf."""
    rows = d.rows(STATED_MODEL)
    if rows.empty:
        return []
    acc = accuracy_of(STATED_MODEL)
    om = rows.max_abs_omega_error.max()
    exact = om < acc.abs_omega
    text = (f"`{full_label(STATED_MODEL)}` (our variant, not the paper's choices: see its own combination below): "
            f"max abs domega {_fmt(om)} rad/s over {paths_of(rows)} lines (stated {acc.abs_omega:g} rad/s)")
    return [Claim("The simplified model gets the arm angular velocities wrong.", text,
                  NOT_REPRODUCED if exact else CONFIRMED,
                  "exact, and structurally so: with the platform driven, each arm angle is fixed by "
                  "|b_i - c_i| = Lf, whatever holds the forearms' spins" if exact else "the model deviates",
                  QUOTES["arm_rates_wrong"])]


def claim_flarm_blamed(d: StudyData) -> list[Claim]:
    """Rule: the FLARM reading we run (each forearm's spin held) exact refutes the blame for that reading;
    the other reading run (headings held) is reported beside it."""
    rows = d.rows(STATED_MODEL)
    if rows.empty:
        return []
    exact = rows.max_abs_omega_error.max() < accuracy_of(STATED_MODEL).abs_omega
    text = (f"one reading run as the model: FLARM holds each forearm's spin about its own axis (`{label_of(STATED_MODEL)}`), "
            f"max abs domega {_fmt(rows.max_abs_omega_error.max())} rad/s")
    azimuth = d.rows(HEADING_HYPOTHESIS)
    if len(azimuth):
        text += (f"; a second reading, headings held (`{label_of(HEADING_HYPOTHESIS)}`, inconsistent, least squares): "
                 f"relative arm-rate error median {_fmt(azimuth.rel_max_omega_error.median())}, max "
                 f"{_fmt(azimuth.rel_max_omega_error.max())} over {paths_of(azimuth)} lines")
    return [Claim("The FLARM constraints may cause the arm-rate deviation.", text,
                  REFUTED if exact else CONFIRMED,
                  "for the spin reading, the one we take as the model; other readings were not all run"
                  if exact else "the spin reading deviates", QUOTES["flarm_blamed"])]


def _pattern_verdict(d: StudyData) -> tuple[str, str]:
    """Which of our variants reproduces the in-plane pattern (that chain within DEVIATES_REL, the others
    beyond it): the candidate mechanism first, then the heading reading."""
    for choice in (CANDIDATE, HEADING_HYPOTHESIS):
        rows = d.rows(choice)
        if len(rows):
            own, others = chain_plane_test(rows[rows.elevation == CANDIDATE_ELEVATION], d.chain_angles)
            if own < DEVIATES_REL <= others:
                return CANDIDATE_VERDICT, f"reproduced by `{label_of(choice)}`, not proven to be the paper's"
    return NOT_REPRODUCED, "by none of the variants run"


def claim_in_plane_chain(d: StudyData) -> list[Claim]:
    """Rule: on paths along a chain's plane that chain is below DEVIATES_REL while the others exceed it
    (paths at the paper's elevation), by a variant that deviates at all."""
    parts = []
    for choice in (HEADING_HYPOTHESIS, CANDIDATE):
        rows = d.rows(choice)
        rows = rows[rows.elevation == CANDIDATE_ELEVATION]
        if len(rows):
            own, others = chain_plane_test(rows, d.chain_angles)
            parts.append(f"`{label_of(choice)}`: that chain's largest relative arm-rate error {_fmt(own)}, the "
                         f"other chains' largest {_fmt(others)}")
    if not parts:
        return []
    verdict, why = _pattern_verdict(d)
    return [Claim("On a path along a chain's plane, that chain is driven correctly.",
                  f"paths along a chain plane at elevation {CANDIDATE_ELEVATION:g} deg; " + "; ".join(parts),
                  verdict, why, QUOTES["in_plane"])]


def claim_paper_path_pattern(d: StudyData) -> list[Claim]:
    """The paper's Figures 6-7 on its own path: chain 1 within DEVIATES_REL, chains 2 and 3 beyond it."""
    parts, verdict, why, others_deviate = [], NOT_REPRODUCED, "", False
    for choice in (CANDIDATE, HEADING_HYPOTHESIS):
        at = _on_paper_path(d.rows(choice))
        if at.empty:
            continue
        rel = at.set_index("chain").rel_max_omega_error
        parts.append(f"`{label_of(choice)}`: relative arm-rate error chains 1 / 2 / 3 "
                     + " / ".join(_fmt(rel.get(i)) for i in (1, 2, 3)))
        deviate = DEVIATES_REL < min(rel.get(2, 0.0), rel.get(3, 0.0))
        others_deviate |= deviate
        if verdict == NOT_REPRODUCED and deviate and rel.get(1, 1.0) < DEVIATES_REL:
            verdict, why = CANDIDATE_VERDICT, f"reproduced by `{label_of(choice)}`, not proven to be the paper's"
    if not parts:
        return []
    if verdict == NOT_REPRODUCED:
        why = (f"chains 2 and 3 deviate, but chain 1 too is beyond {DEVIATES_REL:g} of its peak rate"
               if others_deviate else "no variant run deviates on chains 2 and 3")
    return [Claim("On the paper's path chain 1 is close and chains 2 and 3 deviate (paper Figures 6-7).",
                  f"plan {PAPER_PATH[0]:g}, elevation {PAPER_PATH[1]:g} deg; " + "; ".join(parts), verdict, why,
                  QUOTES["paper_path"])]


def claim_sparse_pattern(d: StudyData) -> list[Claim]:
    """Rule: a model with the same sparse pattern solved within its stated accuracy refutes the pattern as a
    cause. The pattern's nonzeros per parameterization from the Jacobian's structure (Figure 4)."""
    rows = d.rows(STATED_MODEL)
    if rows.empty:
        return []
    exact = rows.max_abs_omega_error.max() < accuracy_of(STATED_MODEL).abs_omega
    text = f"`{label_of(STATED_MODEL)}` with a sparse C_q: max abs domega {_fmt(rows.max_abs_omega_error.max())} rad/s"
    s = d.sparsity
    if s is not None and len(s):
        text += "; nonzeros of C_q: " + ", ".join(
            f"{name} {len(g)} of {int(g.n_rows.iloc[0]) * int(g.n_cols.iloc[0])}" for name, g in s.groupby("variant"))
    return [Claim("The Jacobian's sparse pattern is a source of error.", text, REFUTED if exact else CONFIRMED,
                  "the model with this pattern is exact" if exact else "the model with this pattern deviates",
                  QUOTES["sparse_pattern"])]


def claim_figure5(d: StudyData) -> list[Claim]:
    """The paper's Figure 5: equal and opposite first and third 3-1-3 platform angle rates. Rule: where the
    middle angle stays at 0 (MIDDLE_ANGLE_ZERO) and the platform does not rotate, first = -third holds for
    any rates: not a test."""
    e = d.extras
    if e is None or e.empty or "platform_angle_rates_0" not in e or variant_column("orientation") not in e:
        return []
    rows = e[(e.pipeline == "simplified") & (e[variant_column("orientation")] == "euler313")]
    if rows.empty:
        return []
    rates = rows[["platform_angle_rates_0", "platform_angle_rates_1", "platform_angle_rates_2"]].to_numpy(float)
    finite = np.isfinite(rates).all(axis=1)
    if not finite.any():
        return []
    middle = (np.nanmax(np.abs(rows.platform_angles_1.to_numpy(float)[finite]))
              if "platform_angles_1" in rows else float("nan"))
    first = rates[finite, 0]
    cancel = np.max(np.abs(first + rates[finite, 2]))
    text = (f"3-1-3 platform angles, {', '.join(f'`{l}`' for l in sorted(set(rows.label)))}: first-angle rate up to "
            f"{_fmt(np.max(np.abs(first)))} rad/s, first + third at most {_fmt(cancel)} rad/s, middle angle at most "
            f"{_fmt(middle)} rad")
    cannot_fail = middle < MIDDLE_ANGLE_ZERO
    return [Claim("The platform's first and third angle rates are equal and opposite (paper Figure 5).", text,
                  NOT_A_TEST if cannot_fail else (CONFIRMED if cancel < 1e-9 else REFUTED),
                  "with the middle angle at 0 both rotations are about one axis, so a platform that does not rotate "
                  "gives first = -third whatever the rates; their amplitude is rounding along the singular direction"
                  if cannot_fail else "the middle angle moves, so the relation is a test", QUOTES["figure5"])]


def paper_combinations(d: StudyData) -> list[dict]:
    """Every 3-1-3 choice on the paper's path with its solver and position approach: status, the samples with
    finite arm angles and rates, the first non-finite time, and the largest arm-rate error over the finite
    samples. The paper's literal combination is PAPER_LITERAL."""
    out = []
    if d.status is None or d.status.empty:
        return out
    for row in d.status.itertuples():
        c = PipelineChoice.parse(row.choice)
        if c.name != "simplified":
            continue
        v = c.resolved()
        if v.get("orientation") != "euler313":
            continue
        samples = of_choice(d.samples, row.choice)
        span = finite_span(samples) if row.status != "failed" else None
        om, rel = float("nan"), float("nan")
        if len(samples) and np.isfinite(samples.omega).any():
            diff = np.abs(samples.omega - samples.omega_ref)
            om = float(np.nanmax(diff.to_numpy(float)))
            peak = samples.assign(a=np.abs(samples.omega_ref)).groupby("chain").a.max()
            rel = float((diff.groupby(samples.chain).max() / peak).max())
        out.append({"choice": row.choice, "label": c.label, "solver": v.get("solver"), "position": v.get("position"),
                    "literal": PipelineChoice.parse(PAPER_LITERAL) == c, "status": row.status,
                    "message": row.message, "span": span, "max_abs_domega": om, "rel_domega": rel})
    return out


def claim_paper_combination(d: StudyData) -> list[Claim]:
    """The paper's own solution method (PAPER_LITERAL). Rule: non-finite arm rates, or finite and exact,
    do not reproduce the paper's curves; finite and deviating beyond DEVIATES_REL would."""
    literal = [c for c in paper_combinations(d) if c["literal"]]
    if not literal:
        return []
    c = literal[0]
    span = c["span"]
    if span is None:
        text, verdict, why = f"`{c['label']}`: {c['status']} ({c['message']})", NOT_REPRODUCED, "it does not run"
    else:
        text = (f"`{c['label']}` on the paper's path: {100.0 * span['finite'] / span['n']:.1f} % of its {span['n']} "
                "samples finite")
        if span["first_non_finite"] is not None:
            text += f", non-finite from t = {span['first_non_finite']:.3f} s (status `{c['status']}`)"
            verdict, why = NOT_REPRODUCED, "its arm rates turn non-finite at the 3-1-3 singularity"
        else:
            text += (f", max abs domega {_fmt(c['max_abs_domega'])} rad/s ({_fmt(c['rel_domega'])} of the chain's "
                     f"peak rate)")
            deviates = c["rel_domega"] > DEVIATES_REL
            verdict = CONFIRMED if deviates else NOT_REPRODUCED
            why = "finite, and deviating" if deviates else "finite and exact where the paper's deviate"
    return [Claim("The model solved the paper's way (3-1-3 platform angles, linsolve, velocities integrated) "
                  "gives the paper's arm rates.", text, verdict, why, QUOTES["linsolve"])]


def _timing(entry: dict) -> str:
    q = entry.get("quartiles_us")
    spread = f" (IQR {q[0]:.1f}-{q[1]:.1f})" if q else ""
    return f"{entry['us_per_sample']:.1f} us{spread}"


def claim_cost(d: StudyData) -> list[Claim]:
    """The paper's cost claim is about topology, so compare topologies in the same engine: each engine's
    typical model (rods) against the same engine without the rods (whose forearm spins are then free: not
    the paper's FLARM model), medians and interquartile ranges of one bench run's interleaved rounds.
    Cheaper when the whole interquartile ranges are apart, in every engine."""
    b = d.bench
    if not b:
        return []
    parts, ratios, apart_all = [], [], True
    for engine, without_rods in COST_TOPOLOGIES.items():
        rods, without = b.get(engine), b.get(without_rods)
        if not rods or not without:
            continue
        ratio = rods["us_per_sample"] / without["us_per_sample"]
        apart = bool(rods.get("quartiles_us") and without.get("quartiles_us")
                     and rods["quartiles_us"][0] > without["quartiles_us"][1])
        apart_all &= apart
        parts.append(f"{engine}: with rods {_timing(rods)}, without {_timing(without)}, ratio {ratio:.2f}")
        ratios.append(f"{ratio:.2f} x in {engine}" + ("" if apart else " (spreads overlap)"))
    if not parts:
        return []
    mobility = {}
    for without_rods in COST_TOPOLOGIES.values():
        info = d.described.get(without_rods) or {}
        if "mobility" in info or "dof" in info:
            mobility[label_of(without_rods)] = info.get("mobility", info.get("dof"))
    scope = ("models without rods whose forearm spins are free"
             + (" (" + ", ".join(f"`{k}` {v} dof" for k, v in mobility.items()) + ")" if mobility else "")
             + ", not the paper's FLARM model")
    runs = next(iter(v for v in b.values() if isinstance(v, dict) and "repeats" in v), {}).get("repeats")
    return [Claim("The simplified topology (no connecting rods) is cheaper than the typical one.",
                  f"median us per sample over {runs} interleaved rounds of one bench run, kinematics on the paper's "
                  f"path: " + "; ".join(parts) + f"; compares {scope}",
                  CONFIRMED if apart_all else NOT_REPRODUCED,
                  ("the rods cost " + ", ".join(ratios) + f"; for {scope}") if apart_all
                  else "the timing spreads overlap", QUOTES["cost"])]


PAPER_CLAIMS = (claim_typical_coincides, claim_platform_driven, claim_arm_rates_wrong, claim_flarm_blamed,
                claim_in_plane_chain, claim_paper_path_pattern, claim_sparse_pattern, claim_figure5,
                claim_paper_combination, claim_cost)


# === beyond the paper: our own questions ====================================================================

def _choice_of_row(row, columns) -> tuple[str, dict]:
    variant = row_variant(row, columns)
    spec = get_spec(row["pipeline"])
    return row["pipeline"], spec.resolve(variant)


def _tested(pipeline: str, variant: dict, quantity: str, passed: bool, exact_why: str, off_why: str
            ) -> tuple[str, str]:
    """The verdict of one comparison: the kind of comparison first (not a test, at consistent states), then
    the rule's result."""
    kind = comparison_kind(pipeline, variant, quantity)
    if kind == NOT_A_TEST:
        copied = taken_from_reference(pipeline, variant)
        return NOT_A_TEST, (f"its {', '.join(copied)} {'are' if len(copied) > 1 else 'is'} taken from the reference "
                            "as input")
    if kind == AT_CONSISTENT:
        return AT_CONSISTENT, (exact_why if passed else off_why) + "; the engine's model at consistent states, not its integrator"
    return (CONFIRMED, exact_why) if passed else (REFUTED, off_why)


def _rest_to_rest(m: pd.DataFrame) -> pd.DataFrame:
    return m[((m.path_kind == "line") & (m.law == "cycloidal")) | (m.path_kind == "cycle")]


def claim_accelerations(d: StudyData) -> list[Claim]:
    """Accelerations on rest-to-rest motions (cycloidal lines and the pick-and-place cycle, payload 0): each
    pipeline-variant against its stated accuracy, unless it copies alpha (not a test) or reads it at
    consistent states."""
    m = _rest_to_rest(d.metrics)
    m = m[(m.pipeline != REFERENCE) & (m.status != "failed") & m.max_abs_alpha_error.notna() & (m.payload == 0.0)]
    out = []
    for label, rows in m.groupby("label", sort=True):
        pipeline, variant = _choice_of_row(rows.iloc[0], rows.columns)
        acc = get_spec(pipeline).stated_accuracy(variant)
        worst, rel = rows.max_abs_alpha_error.max(), rows.rel_max_alpha_error.max()
        if acc is not None and acc.abs_alpha is not None:
            passed, bound = worst < acc.abs_alpha, f"{acc.abs_alpha:g} rad/s^2"
        elif acc is not None and acc.rel_alpha is not None:
            passed, bound = rel < acc.rel_alpha, f"{acc.rel_alpha:g} of the chain's peak"
        else:
            passed, bound = False, "none stated"
        verdict, why = _tested(pipeline, variant, "alpha", passed, f"within the stated {bound}",
                               f"beyond the stated {bound}")
        out.append(Claim(f"`{label}`'s arm accelerations agree with the closed form.",
                         f"{motions_text(rows)}: max abs dalpha {_fmt(worst)} rad/s^2 "
                         f"({_fmt(rel)} of the chain's peak |alpha|, up to {rows.peak_alpha.max():.3g} rad/s^2)",
                         verdict, why))
    raw = _cycle_errors(d, TYPICAL_RAW, "alpha")
    if raw is not None:
        worst, bound = raw[1], accuracy_of(TYPICAL).abs_alpha
        out.append(Claim(f"`{label_of(TYPICAL_RAW)}`'s arm accelerations (Exudyn's own integrator) agree with the "
                         "closed form.", "pick-and-place cycle, chains 1 / 2 / 3: max abs dalpha "
                         + " / ".join(_fmt(v) for v in raw[0]) + " rad/s^2",
                         CONFIRMED if worst < bound else REFUTED,
                         f"within the typical model's stated {bound:g} rad/s^2" if worst < bound
                         else "the integrator's accelerations, before any projection"))
    return out


def _cycle_errors(d: StudyData, choice: str, quantity: str) -> tuple[list[float], float, list[float]] | None:
    """Per chain on the paper step's cycle: max |q - q_ref| (SI), the largest of them, and the same relative
    to the chain's peak |q_ref| (None without the data)."""
    rows = of_choice(d.cycle_samples, choice)
    if rows.empty or quantity not in rows or rows[quantity].isna().all():
        return None
    absolute, relative = [], []
    for chain in range(1, N_CHAINS + 1):
        r = rows[rows.chain == chain]
        error = np.max(np.abs(r[quantity].to_numpy(float) - r[f"{quantity}_ref"].to_numpy(float)))
        absolute.append(float(error))
        relative.append(float(error / np.max(np.abs(r[f"{quantity}_ref"].to_numpy(float)))))
    return absolute, max(absolute), relative


def motions_text(rows: pd.DataFrame) -> str:
    """What a group of metric rows ran on: '12 cycloidal lines, 12 cycles' (per payload when several)."""
    cases = rows.drop_duplicates("case") if "case" in rows else rows.iloc[::N_CHAINS]
    n_payloads = max(1, cases.payload.nunique()) if "payload" in cases else 1
    kinds = []
    for (kind, law), g in cases.groupby(["path_kind", "law"], sort=True):
        n = len(g) // n_payloads
        name = ("pick-and-place cycle" if kind == "cycle" else f"{'constant-speed' if law == 'constant' else law} {kind}")
        kinds.append(f"{n} {name}" + ("s" if n != 1 else ""))
    return ", ".join(kinds) + (" per payload" if n_payloads > 1 else "")


def common_motions(rows: pd.DataFrame) -> pd.DataFrame:
    """The rows on the motions (path and payload) that every label of ``rows`` ran: one set of motions for
    every model compared (exact models are swept on more paths than the approximations)."""
    fields = rows[["path_kind", "law", "plan", "elevation", "duration", "payload"]].astype(object).fillna("")
    key = pd.Series(["|".join(map(str, t)) for t in fields.itertuples(index=False)], index=rows.index)
    sets = [set(key[rows.label == label]) for label in rows.label.unique()]
    common = set.intersection(*sets) if sets else set()
    return rows[key.isin(common)]


def claim_torques(d: StudyData) -> list[Claim]:
    """Torques: each torque model of TORQUE_CHOICES against the reference (virtual power on the closed form),
    in percent of the chain's peak |tau|, on the same motions for every model, per payload. Rule: within
    the stated rel_tau (EXACT_REL_TAU where none is stated), unless evaluated at consistent states. Then
    the two simulations of the paper step's cycle: MuJoCo's tracking and Exudyn's integrator's own torques."""
    labels = {label_of(c) for c in TORQUE_CHOICES if not c.startswith(REFERENCE)}
    m = d.metrics
    rows = m[m.label.isin(labels) & m.rel_max_tau_error.notna() & (m.status != "failed")]
    out = []
    if len(rows):
        rows = common_motions(rows)
    for label, group in rows.groupby("label", sort=True):
        pipeline, variant = _choice_of_row(group.iloc[0], group.columns)
        acc = get_spec(pipeline).stated_accuracy(variant)
        bound = acc.rel_tau if acc is not None and acc.rel_tau is not None else EXACT_REL_TAU
        worst = group.rel_max_tau_error.max()
        by_payload = "; ".join(f"{p:g} kg: worst {100 * g.rel_max_tau_error.max():.3g} %, median "
                               f"{100 * g.rel_max_tau_error.median():.3g} %" for p, g in group.groupby("payload"))
        verdict, why = _tested(pipeline, variant, "tau", worst < bound, f"within {bound:g} of peak",
                               f"up to {100 * worst:.3g} % of peak")
        out.append(Claim(f"`{label}` reproduces the reference torques.",
                         f"{motions_text(group)}; {by_payload}",
                         verdict, why))
    for choice, what, why_off in (
            ("mujoco:drive=arms", "MuJoCo's tracking simulation of the arm-driven robot", "the simulation's own error"),
            (TYPICAL_RAW, "Exudyn's own integrator (its multipliers, not the consistent-state evaluation)",
             "the integrator's generalized-alpha error, first order in dt")):
        errors = _cycle_errors(d, choice, "tau")
        if errors is None:
            continue
        rel = errors[2]
        spec_acc = accuracy_of(choice)
        bound = spec_acc.rel_tau if spec_acc is not None and spec_acc.rel_tau is not None else EXACT_REL_TAU
        if choice == TYPICAL_RAW:
            bound = accuracy_of(TYPICAL).rel_tau or EXACT_REL_TAU  # held to the typical model's own promise
        worst = max(rel)
        out.append(Claim(f"`{label_of(choice)}` reproduces the reference torques ({what}).",
                         "pick-and-place cycle, chains 1 / 2 / 3: " + " / ".join(f"{100 * v:.2g}" for v in rel)
                         + " % of the chain's peak |tau|",
                         CONFIRMED if worst < bound else REFUTED,
                         f"within {bound:g} of peak" if worst < bound else why_off))
    return out


def claim_candidate(d: StudyData) -> list[Claim]:
    """The candidate root cause: a flipped sign in each forearm's heading column of the Jacobian, under the
    paper's direct approach. Its predictions, each measured: the pattern (in-plane chain at the clean drift
    level, the others off by more than CANDIDATE_OFF of their peak), the joints separating (the position
    residual), Newton diverging (refused on the paper's path)."""
    # at the paper's elevation (45 deg): the pattern the paper describes; steeper paths move every chain less
    typo, clean = d.rows(CANDIDATE), d.rows(DIRECT_APPROACH)
    typo, clean = typo[typo.elevation == CANDIDATE_ELEVATION], clean[clean.elevation == CANDIDATE_ELEVATION]
    if typo.empty or clean.empty:
        return []
    own_t, others_t, own_c = [], [], []
    for chain, alpha in zip(range(1, N_CHAINS + 1), d.chain_angles):
        planes = [alpha, (alpha + 180.0) % 360.0]
        t = typo[typo.plan.isin(planes)]
        c = clean[clean.plan.isin(planes)]
        own_t += list(t[t.chain == chain].max_abs_omega_error)
        own_c += list(c[c.chain == chain].max_abs_omega_error)
        others_t += list(t[t.chain != chain].rel_max_omega_error)
    if not own_t or not own_c:
        return []
    in_plane, drift, off = max(own_t), max(own_c), min(others_t)
    newton = d.status[d.status.choice == CANDIDATE_NEWTON]
    newton_text = (f"; with Newton instead: {newton.status.iloc[0]}" if len(newton) else "")
    text = (f"`{label_of(CANDIDATE)}` on paths along a chain plane at elevation {CANDIDATE_ELEVATION:g} deg: that "
            f"chain max abs domega {_fmt(in_plane)} rad/s (`{label_of(DIRECT_APPROACH)}`: {_fmt(drift)} rad/s), the "
            f"other chains at least {_fmt(off)} of their peak rate; joints separate by up to "
            f"{_fmt(typo.max_residual.max())} m; on the paper's path chains 1 / 2 / 3 off by "
            + " / ".join(_fmt(v) for v in _on_paper_path(typo).sort_values("chain").rel_max_omega_error)
            + " of peak" + newton_text)
    reproduced = in_plane <= CANDIDATE_DRIFT_FACTOR * drift and off > CANDIDATE_OFF
    return [Claim("A sign error in the heading column of the Jacobian, under the direct approach, produces "
                  "deviations like the paper's.", text, CANDIDATE_VERDICT if reproduced else NOT_REPRODUCED,
                  "it reproduces the in-plane pattern with the platform driven exactly; it predicts separating "
                  "joints and a diverging Newton, which the paper does not report" if reproduced
                  else "the in-plane pattern does not appear")]


def claim_singularity(d: StudyData) -> list[Claim]:
    """Rule: the solver's rank check on the 3-1-3 angles (status rank-deficient, one dof more in Table 1)
    confirms that they are singular at the platform's pose; the arm rates under least squares are reported."""
    rows = d.where("simplified", orientation="euler313")
    if rows.empty:
        return []
    out = []
    for label, group in rows.groupby("label"):
        statuses = ", ".join(sorted(set(group.status)))
        singular = "rank-deficient" in set(group.status)
        out.append(Claim("The 3-1-3 platform angles are singular at the platform's pose (middle angle 0).",
                         f"`{label}`: status '{statuses}' on {paths_of(group)} lines (the solver's rank check); max "
                         f"abs domega {_fmt(group.max_abs_omega_error.max())} rad/s",
                         CONFIRMED if singular else REFUTED,
                         "rank-deficient; minimum-norm least squares leaves the arm rates exact" if singular
                         else "full rank on every path"))
    return out


def claim_direct_approach(d: StudyData) -> list[Claim]:
    """The direct approach (explicit integration, no Newton) is a drift of order dt: its log-log slope in
    the convergence table (confirmed when within 0.2 of 1)."""
    rows = d.rows(DIRECT_APPROACH)
    if rows.empty:
        return []
    text = (f"`{label_of(DIRECT_APPROACH)}`: position drift up to {_fmt(rows.max_residual.max())} m, max abs dtheta "
            f"{_fmt(rows.max_abs_theta_error.max())} rad over {paths_of(rows)} lines")
    slope = None
    c = d.convergence
    if c is not None and len(c):
        group = c[(c.choice == DIRECT_APPROACH) & (c.status != "failed")]
        if group.dt.nunique() >= 2:
            worst = group.groupby("dt").max_abs_theta_error.max()
            slope = float(np.polyfit(np.log(worst.index.to_numpy()), np.log(worst.to_numpy()), 1)[0])
            text += f"; log-log slope of the theta error in dt {slope:.2f} on the paper's path"
    if slope is None:  # no convergence table: no order to state
        return []
    first_order = abs(slope - 1.0) < 0.2
    return [Claim("The direct approach's error is a first-order drift in dt.", text,
                  CONFIRMED if first_order else REFUTED, f"slope {slope:.2f}")]


OUR_CLAIMS = {"accelerations": (claim_accelerations,), "torques": (claim_torques,),
              "formulation": (claim_candidate, claim_singularity, claim_direct_approach)}


def paper_claims(data: StudyData) -> list[Claim]:
    return [c for rule in PAPER_CLAIMS for c in rule(data)]


def our_claims(data: StudyData, topic: str) -> list[Claim]:
    return [c for rule in OUR_CLAIMS[topic] for c in rule(data)]


def claims(data: StudyData) -> list[Claim]:
    """Every claim: the paper's, then ours."""
    return paper_claims(data) + [c for topic in OUR_CLAIMS for c in our_claims(data, topic)]
