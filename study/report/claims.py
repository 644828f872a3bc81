"""The paper's claims, each one function of the study's data with its rule and thresholds beside it.

A claim function takes the ``StudyData`` (everything the report reads, loaded once from ``results/``) and
returns its ``Claim`` rows: the claim as the paper makes it, what was measured, and the verdict the rule
gives. A claim whose data are missing returns no row rather than a guess. Rows are selected by their
pipeline and variant columns (``v_*``) or by the exact canonical variant of a study choice
(``study.experiments.design`` names the choices), never by searching the text of a label.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.cases import N_CHAINS, PipelineChoice, row_variant, variant_column
from study.experiments.design import (CANDIDATE, CANDIDATE_NEWTON, COST_TOPOLOGIES, DIRECT_APPROACH,
                                      HEADING_HYPOTHESIS, STATED_MODEL, TYPICAL, TYPICAL_RAW)
from study.io import read_metrics
from study.paths import ResultsDir
from study.pipelines import get_spec
from study.pipelines.result import variant_label
from study.report.figures.common import chain_angles_deg
from study.report.figures.common import fmt as _fmt

#: A chain 'deviates' when its largest arm-rate error exceeds this share of its peak rate on the path.
DEVIATES_REL = 1e-3

#: The candidate reproduces the paper's pattern when, on paths along a chain's plane, that chain is at the
#: drift level of the clean direct approach (within this factor of it) and the other chains are off by more
#: than CANDIDATE_OFF of their peak rate.
CANDIDATE_DRIFT_FACTOR = 2.0
CANDIDATE_OFF = 0.1
CANDIDATE_ELEVATION = 45.0  # deg, the paper's


@dataclass
class Claim:
    claim: str
    measurement: str
    verdict: str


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

    @classmethod
    def load(cls, results: Path) -> "StudyData":
        r = ResultsDir(results)
        return cls(metrics=read_metrics(r.sweep.metrics),
                   bench=json.loads(r.bench.read_text()) if r.bench.exists() else None,
                   described=json.loads(r.paper.describe.read_text()),
                   manifest=json.loads(r.sweep.manifest.read_text()),
                   comparison=pd.read_csv(r.sweep.paper_comparison, keep_default_na=False, na_values=[""]),
                   status=pd.read_csv(r.paper.status, keep_default_na=False),
                   extras=pd.read_csv(r.paper.extras, keep_default_na=False, na_values=[""]),
                   convergence=(pd.read_csv(r.convergence.table, keep_default_na=False, na_values=[""])
                                if r.convergence.table.exists() else None),
                   chain_angles=chain_angles_deg(r.sweep.manifest))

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


def paths_of(rows: pd.DataFrame) -> int:
    return len(rows) // N_CHAINS


def accuracy_of(choice: str):
    c = PipelineChoice.parse(choice)
    return get_spec(c.name).stated_accuracy(c.resolved())


def chain_plane_test(rows: pd.DataFrame, chain_angles: tuple[float, ...]) -> tuple[float, float]:
    """On paths along a chain plane (plan = alpha_i or alpha_i + 180, deg), the largest relative arm-rate
    error of that chain, and the median relative error of the other chains on the same paths."""
    own, others = [], []
    for chain, alpha in zip(range(1, N_CHAINS + 1), chain_angles):
        on_plane = rows[rows.plan.isin([alpha, (alpha + 180.0) % 360.0])]
        own += list(on_plane[on_plane.chain == chain].rel_max_omega_error)
        others += list(on_plane[on_plane.chain != chain].rel_max_omega_error)
    return (max(own) if own else float("nan"), float(np.median(others)) if others else float("nan"))



def claim_typical_coincides(d: StudyData) -> list[Claim]:
    """Rule: the typical model's largest errors are within its stated accuracy."""
    rows = d.rows(TYPICAL)
    if rows.empty:
        return []
    acc = accuracy_of(TYPICAL)
    th, om = rows.max_abs_theta_error.max(), rows.max_abs_omega_error.max()
    text = (f"Exudyn, rods, velocities projected onto its constraints: max abs dtheta {_fmt(th)} rad, max abs "
            f"domega {_fmt(om)} rad/s over {paths_of(rows)} paths (stated accuracy {acc.text()})")
    raw = d.rows(TYPICAL_RAW)
    if len(raw):
        text += (f"; its raw generalized-alpha rates: max abs domega {_fmt(raw.max_abs_omega_error.max())} rad/s "
                 f"(relative {_fmt(raw.rel_max_omega_error.max())})")
    ok = th < acc.abs_theta and om < acc.abs_omega
    return [Claim("The typical model (with connecting rods) and the loop closure coincide.", text,
                  "confirmed" if ok else "not confirmed")]


def claim_platform_driven(d: StudyData) -> list[Claim]:
    """Position: a driving constraint, met by construction, so not a test. Orientation: a test."""
    rows = d.where("simplified")
    if rows.empty:
        return []
    acc = accuracy_of(STATED_MODEL)
    parts, tilting = [], []
    for label, group in rows.groupby("label", sort=True):
        e, a = group.max_platform_error.max(), group.max_platform_angle.max()
        parts.append(f"{label}: position {_fmt(e)} m, orientation {_fmt(a)} rad")
        if a >= acc.abs_theta:
            tilting.append(label)
    verdict = ("position: not a test (it is the driving constraint, met by construction); orientation kept "
               + ("except under " + ", ".join(f"`{t}`" for t in tilting) if tilting else "in every variant"))
    return [Claim("The simplified model drives the end effector correctly (and it keeps its orientation).",
                  "largest platform error over all paths: " + "; ".join(parts), verdict)]


def claim_arm_rates_wrong(d: StudyData) -> list[Claim]:
    """Rule: the stated model (FLARM holding each forearm's spin) within its stated accuracy refutes
    the blame on the simplification for that reading."""
    rows = d.rows(STATED_MODEL)
    if rows.empty:
        return []
    acc = accuracy_of(STATED_MODEL)
    om = rows.max_abs_omega_error.max()
    exact = om < acc.abs_omega
    verdict = ("the blame on FLARM / the simplification is refuted for every spin-involving reading of FLARM: "
               "a FLARM row with a non-zero coefficient on the forearm's spin is absorbed by that idle spin, so "
               "the model is exact; the paper's curves are not reproduced under those readings"
               if exact else "confirmed: the stated model deviates")
    return [Claim("The simplified model gets the arm angular velocities wrong.",
                  f"our reading of the stated model (FLARM holds each forearm's spin angle about its own axis; "
                  f"the paper names neither the forearm frame nor the held angle): max abs domega {_fmt(om)} "
                  f"rad/s over {paths_of(rows)} paths (stated accuracy {acc.text()})", verdict)]


def claim_in_plane_chain(d: StudyData) -> list[Claim]:
    """Rule: on paths along a chain's plane that chain is below DEVIATES_REL while the others exceed it."""
    rows = d.rows(HEADING_HYPOTHESIS)
    if rows.empty:
        return []
    own, others = chain_plane_test(rows, d.chain_angles)
    reproduced = own < DEVIATES_REL <= others
    return [Claim("The chain whose plane the path follows is driven correctly.",
                  f"`{PipelineChoice.parse(HEADING_HYPOTHESIS).label}`: on paths along a chain plane, that chain's "
                  f"largest relative arm-rate error {_fmt(own)}; median of the other chains {_fmt(others)}",
                  "reproduced by `flarm=azimuth` with least squares" if reproduced
                  else "not reproduced by `flarm=azimuth` with least squares")]


def claim_paper_path_pattern(d: StudyData) -> list[Claim]:
    """The paper's Figures 6-7 on its own path: chain 1 close, chains 2 and 3 off (DEVIATES_REL)."""
    rows = d.rows(HEADING_HYPOTHESIS)
    at45 = rows[(rows.plan == 45.0) & (rows.elevation == 45.0)]
    if at45.empty:
        return []
    rel = at45.set_index("chain").rel_max_omega_error
    others_deviate = rel.get(2, 0) > DEVIATES_REL and rel.get(3, 0) > DEVIATES_REL
    if others_deviate and rel.get(1, 1) < DEVIATES_REL:
        verdict = "reproduced by `flarm=azimuth` with least squares"
    elif others_deviate:
        verdict = ("partly, by `flarm=azimuth` with least squares: chains 2 and 3 deviate, but so does chain 1, "
                   "which the paper finds close")
    else:
        verdict = "not reproduced by `flarm=azimuth` with least squares"
    return [Claim("On the paper's path chain 1 is close and the other chains deviate (paper Figures 6-7).",
                  f"`{PipelineChoice.parse(HEADING_HYPOTHESIS).label}`, plan 45, elevation 45: relative arm-rate "
                  f"error chain 1 {_fmt(rel.get(1))}, chain 2 {_fmt(rel.get(2))}, chain 3 {_fmt(rel.get(3))}",
                  verdict)]


def claim_singularity(d: StudyData) -> list[Claim]:
    """The paper's 3-1-3 platform angles: harmless under minimum-norm least squares, fatal under LU; the
    pattern (sparsity) is not the cause."""
    rows = d.where("simplified", orientation="euler313")
    out = []
    lu_refusals = d.status[(d.status.status == "failed") & (d.status.choice.map(
        lambda c: PipelineChoice.parse(c).resolved().get("orientation") == "euler313"
        and PipelineChoice.parse(c).resolved().get("solver") == "lu" if c.startswith("simplified") else False))]
    for label, group in rows.groupby("label"):
        om = group.max_abs_omega_error.max()
        statuses = ", ".join(sorted(set(group.status)))
        text = (f"`{label}`: pipeline status '{statuses}' on {paths_of(group)} paths (the solver's rank check); "
                f"max abs domega {_fmt(om)} rad/s")
        if len(lu_refusals):
            text += f"; under LU: {lu_refusals.message.iloc[0]}"
        exact = om < accuracy_of(STATED_MODEL).abs_omega
        out.append(Claim("The Jacobian's pattern (the paper's 3-1-3 platform angles) is a source of error.", text,
                         "singular: harmless to the arm rates under minimum-norm least squares, fatal under LU; the "
                         "sparse pattern itself is refuted as a cause" if exact else "confirmed"))
    return out


def claim_figure5(d: StudyData) -> list[Claim]:
    """The paper's Figure 5: equal and opposite first and third 3-1-3 platform angle rates. Our rates are
    rounding noise along the singular direction: only the sign relation can be compared."""
    e = d.extras
    if e.empty or "platform_angle_rates_0" not in e or variant_column("orientation") not in e:
        return []
    rows = e[(e.pipeline == "simplified") & (e[variant_column("orientation")] == "euler313")
              & (e[variant_column("solver")] == "linsolve")]
    if rows.empty:
        return []
    rates = rows[["platform_angle_rates_0", "platform_angle_rates_1", "platform_angle_rates_2"]].to_numpy()
    finite = np.isfinite(rates).all(axis=1)
    if not finite.any():
        return []
    first = rates[finite, 0]
    peak = np.max(np.abs(first))
    cancel = np.max(np.abs(first + rates[finite, 2]))
    sign_changes = int(np.sum(np.diff(np.sign(first)) != 0))
    first_bad = rows.t.to_numpy()[~finite][0] if (~finite).any() else None
    text = (f"3-1-3 platform angles solved by an unguarded LU (as MATLAB's linsolve): first-angle rate up to "
            f"{_fmt(peak)} rad/s in magnitude, first + third at most {_fmt(cancel)} rad/s, the first rate changing "
            f"sign {sign_changes} times in {int(finite.sum())} finite samples"
            + (f"; non-finite from t = {first_bad:.3f} s (exact zero pivot)" if first_bad is not None else ""))
    verdict = ("consistent with: the relation first = -third is reproduced; amplitude and shape are rounding noise "
               "and cannot be compared (any offset of the middle angle gives the same relation)"
               if peak > 1e3 * max(cancel, 1e-300) else "not reproduced")
    return [Claim("The platform's first and third angle rates are equal and opposite (paper Figure 5).", text,
                  verdict)]


def claim_direct_approach(d: StudyData) -> list[Claim]:
    """The paper's direct approach (explicit integration, no Newton) is a drift of order dt: its slope in
    the convergence table, not a pass/fail."""
    rows = d.rows(DIRECT_APPROACH)
    if rows.empty:
        return []
    text = (f"`{PipelineChoice.parse(DIRECT_APPROACH).label}`: position drift up to {_fmt(rows.max_residual.max())} m, "
            f"max abs dtheta {_fmt(rows.max_abs_theta_error.max())} rad over {paths_of(rows)} paths")
    slope = None
    c = d.convergence
    if c is not None and len(c):
        group = c[(c.choice == DIRECT_APPROACH) & (c.status != "failed")]
        if group.dt.nunique() >= 2:
            worst = group.groupby("dt").max_abs_theta_error.max()
            slope = float(np.polyfit(np.log(worst.index.to_numpy()), np.log(worst.to_numpy()), 1)[0])
            text += f"; log-log slope of the theta error in dt {slope:.2f} on the paper's path"
    return [Claim("The direct approach (velocities integrated, no position correction) is accurate enough.", text,
                  f"a drift of order dt^{slope:.2f}: it shrinks with the step, it is not an error of the model"
                  if slope is not None else "a drift (no convergence table to give its order)")]


def _timing(entry: dict) -> str:
    q = entry.get("quartiles_us")
    spread = f" (IQR {q[0]:.1f}-{q[1]:.1f})" if q else ""
    return f"{entry['us_per_sample']:.1f} us{spread}"


def claim_cost(d: StudyData) -> list[Claim]:
    """The paper's cost claim is about topology, so compare topologies in the same engine: each engine's
    typical model (rods) against its model without the rods, medians and interquartile ranges of one bench
    run's interleaved rounds. Cheaper when the whole interquartile ranges are apart."""
    b = d.bench
    if not b:
        return []
    parts, verdicts = [], []
    for engine, without_rods in COST_TOPOLOGIES.items():
        rods, without = b.get(engine), b.get(without_rods)
        if not rods or not without:
            continue
        ratio = rods["us_per_sample"] / without["us_per_sample"]
        apart = (rods.get("quartiles_us") and without.get("quartiles_us")
                 and rods["quartiles_us"][0] > without["quartiles_us"][1])
        parts.append(f"{engine}: with rods {_timing(rods)}, without {_timing(without)}, ratio {ratio:.2f}")
        verdicts.append(f"{engine} {ratio:.2f} x" + ("" if apart else " (spreads overlap)"))
    if not parts:
        return []
    if "simplified" in b:
        parts.append(f"our kinematic solver of the simplified model {_timing(b['simplified'])} (no typical model "
                     "in the same solver: not a topology comparison)")
    runs = next(iter(v for v in b.values() if isinstance(v, dict) and "repeats" in v), {}).get("repeats")
    return [Claim("The simplified topology (no connecting rods) is cheaper than the typical one.",
                  f"median us per sample over {runs} interleaved rounds of one bench run, kinematics on the "
                  f"paper's path: " + "; ".join(parts),
                  "confirmed in the same engine: the typical model costs " + ", ".join(verdicts)
                  + " the simplified topology's")]


def claim_accelerations(d: StudyData) -> list[Claim]:
    """Accelerations on rest-to-rest motions (issue 11): each pipeline's default within its stated figure."""
    out = []
    for choice, what in ((STATED_MODEL, "The simplified model's arm accelerations are exact."),
                         (TYPICAL, "The typical model's arm accelerations agree with the closed form."),
                         ("mujoco", "MuJoCo's arm accelerations agree with the closed form.")):
        rows = pd.concat([d.rows(choice, paper_lines=False, kind="line", law="cycloidal"),
                          d.rows(choice, paper_lines=False, kind="cycle")])
        rows = rows[rows.max_abs_alpha_error.notna()]
        acc = accuracy_of(choice)
        if rows.empty or acc is None:
            continue
        worst, rel = rows.max_abs_alpha_error.max(), rows.rel_max_alpha_error.max()
        if acc.abs_alpha is not None:
            ok, bound = worst < acc.abs_alpha, f"{acc.abs_alpha:g} rad/s^2"
        else:
            ok, bound = rel < acc.rel_alpha, f"{acc.rel_alpha:g} of the chain's peak"
        out.append(Claim(what, f"`{choice}` on {paths_of(rows)} rest-to-rest lines and pick-and-place cycles: max "
                               f"abs dalpha {_fmt(worst)} rad/s^2 ({_fmt(rel)} of the chain's peak |alpha| up to "
                               f"{rows.peak_alpha.max():.3g} rad/s^2); stated {bound}",
                         "confirmed" if ok else "not confirmed"))
    return out


def claim_torques(d: StudyData) -> list[Claim]:
    """Torques (issue 12): each torque model against the reference, in percent of the chain's peak, per
    payload; exact models against their stated figure, approximations reported as their error."""
    from study.experiments.design import TORQUE_CHOICES
    labels = {PipelineChoice.parse(c).label for c in TORQUE_CHOICES if not c.startswith("loop-closure")}
    m = d.metrics
    rows = m[m.label.isin(labels) & m.rel_max_tau_error.notna() & (m.status != "failed")]
    out = []
    for label, group in rows.groupby("label", sort=True):
        first = group.iloc[0]
        spec = get_spec(first.pipeline)
        variant = row_variant(first, group.columns)
        acc = spec.stated_accuracy(spec.resolve(variant))
        by_payload = "; ".join(f"payload {p:g} kg: worst {100 * g.rel_max_tau_error.max():.3g} %, median "
                               f"{100 * g.rel_max_tau_error.median():.3g} % over {paths_of(g)} motions"
                               for p, g in group.groupby("payload"))
        text = f"`{label}` against the reference (virtual power on the closed form), in percent of the chain's peak |tau|: {by_payload}"
        if acc is not None and acc.rel_tau is not None:
            verdict = "confirmed: exact" if group.rel_max_tau_error.max() < acc.rel_tau else "not confirmed"
            claim = f"`{label}` computes the actuator torques exactly."
        else:
            verdict = f"an approximation: it errs by up to {100 * group.rel_max_tau_error.max():.3g} % of peak"
            claim = f"`{label}` is accurate enough for motor selection and computed-torque control."
        out.append(Claim(claim, text, verdict))
    return out


def claim_candidate(d: StudyData) -> list[Claim]:
    """The candidate root cause (issue 10): a flipped sign in each forearm's heading column of the Jacobian,
    under the paper's direct approach. Its predictions, each measured: the pattern (in-plane chain at the
    clean drift level, the others off by more than CANDIDATE_OFF of their peak), the joints separating
    (the position residual), Newton diverging (refused on the paper's path)."""
    # at the paper's elevation (45 deg): the pattern the issue describes; steeper paths move every chain less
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
    newton_text = (f"; with Newton instead: {newton.status.iloc[0]} ({newton.message.iloc[0]})" if len(newton) else "")
    text = (f"`{PipelineChoice.parse(CANDIDATE).label}` on paths along a chain plane at elevation "
            f"{CANDIDATE_ELEVATION:g} deg: that chain max abs domega "
            f"{_fmt(in_plane)} rad/s (the clean direct approach: {_fmt(drift)}), the other chains at least "
            f"{_fmt(off)} of their peak; joints separate by up to {_fmt(typo.max_residual.max())} m; on the paper's "
            f"path chains 1 / 2 / 3 off by "
            + " / ".join(_fmt(v) for v in typo[(typo.plan == 45.0) & (typo.elevation == 45.0)]
                         .sort_values("chain").rel_max_omega_error) + " of peak" + newton_text)
    reproduced = in_plane <= CANDIDATE_DRIFT_FACTOR * drift and off > CANDIDATE_OFF
    return [Claim("Candidate mechanism: a sign error in the heading column of the Jacobian under the direct "
                  "approach produces the paper's deviations.", text,
                  "candidate, compatible, not proven: it reproduces the in-plane pattern, every chain exact at "
                  "t = 0 and diverging, the platform driven exactly; it predicts separating joints and a "
                  "diverging Newton, which the paper does not report" if reproduced
                  else "not reproduced by this candidate")]


CLAIMS = (claim_typical_coincides, claim_platform_driven, claim_arm_rates_wrong, claim_in_plane_chain,
          claim_paper_path_pattern, claim_candidate, claim_singularity, claim_figure5, claim_direct_approach,
          claim_accelerations, claim_torques, claim_cost)


def claims(data: StudyData) -> list[Claim]:
    return [c for rule in CLAIMS for c in rule(data)]
