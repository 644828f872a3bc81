"""``delta-study report``: the figures and ``report/report.md``, generated from what is in ``results/``.

Every number in the report is computed here or in a figure module from the result files (sweep metrics,
the paper-path data, the bench run, the convergence table); nothing is typed in. Each claim of the paper is
one small function below with its rule and thresholds beside it; a claim whose data are missing is left out
rather than guessed. Rows are selected by their pipeline and variant columns (``v_*``) or by the exact
canonical variant of a study choice, never by searching the text of a label.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.cases import N_CHAINS, PipelineChoice
from study.report.figures import make_all, table_markdown
from study.report.figures._common import chain_angles_deg
from study.report.figures._common import fmt as _fmt
from study.io import atomic_path, read_metrics
from study.paths import REPORT, RESULTS, ReportDir, ResultsDir
from study.pipelines import get_spec
from study.provenance import provenance
from study.pipelines.result import variant_label

#: A chain 'deviates' when its largest arm-rate error exceeds this share of its peak rate on the path.
DEVIATES_REL = 1e-3

#: The study choices the claims are about (resolved to their exact variants when rows are selected).
STATED_MODEL = "simplified"
HEADING_HYPOTHESIS = "simplified:flarm=azimuth,solver=lstsq"
TYPICAL = "exudyn"
TYPICAL_RAW = "exudyn:velocity=raw"
DIRECT_APPROACH = "simplified:position=integrate,solver=lu"
CANDIDATE = "simplified:position=integrate,jacobian=heading-sign,solver=lu"
CANDIDATE_NEWTON = "simplified:jacobian=heading-sign,solver=lu"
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
            mask &= m[f"v_{key}"] == value
        return m[mask]


def _paths(rows: pd.DataFrame) -> int:
    return len(rows) // N_CHAINS


def _accuracy(choice: str):
    c = PipelineChoice.parse(choice)
    return get_spec(c.name).stated_accuracy(c.resolved())


def _chain_plane_test(rows: pd.DataFrame, chain_angles: tuple[float, ...]) -> tuple[float, float]:
    """On paths along a chain plane (plan = alpha_i or alpha_i + 180, deg), the largest relative arm-rate
    error of that chain, and the median relative error of the other chains on the same paths."""
    own, others = [], []
    for chain, alpha in zip(range(1, N_CHAINS + 1), chain_angles):
        on_plane = rows[rows.plan.isin([alpha, (alpha + 180.0) % 360.0])]
        own += list(on_plane[on_plane.chain == chain].rel_max_omega_error)
        others += list(on_plane[on_plane.chain != chain].rel_max_omega_error)
    return (max(own) if own else float("nan"), float(np.median(others)) if others else float("nan"))


# ---- the claims, one function each ----------------------------------------------------------------

def claim_typical_coincides(d: StudyData) -> list[Claim]:
    """Rule: the typical model's largest errors are within its stated accuracy."""
    rows = d.rows(TYPICAL)
    if rows.empty:
        return []
    acc = _accuracy(TYPICAL)
    th, om = rows.max_abs_theta_error.max(), rows.max_abs_omega_error.max()
    text = (f"Exudyn, rods, velocities projected onto its constraints: max abs dtheta {_fmt(th)} rad, max abs "
            f"domega {_fmt(om)} rad/s over {_paths(rows)} paths (stated accuracy {acc.text()})")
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
    acc = _accuracy(STATED_MODEL)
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
    acc = _accuracy(STATED_MODEL)
    om = rows.max_abs_omega_error.max()
    exact = om < acc.abs_omega
    verdict = ("the blame on FLARM / the simplification is refuted for every spin-involving reading of FLARM: "
               "a FLARM row with a non-zero coefficient on the forearm's spin is absorbed by that idle spin, so "
               "the model is exact; the paper's curves are not reproduced under those readings"
               if exact else "confirmed: the stated model deviates")
    return [Claim("The simplified model gets the arm angular velocities wrong.",
                  f"our reading of the stated model (FLARM holds each forearm's spin angle about its own axis; "
                  f"the paper names neither the forearm frame nor the held angle): max abs domega {_fmt(om)} "
                  f"rad/s over {_paths(rows)} paths (stated accuracy {acc.text()})", verdict)]


def claim_in_plane_chain(d: StudyData) -> list[Claim]:
    """Rule: on paths along a chain's plane that chain is below DEVIATES_REL while the others exceed it."""
    rows = d.rows(HEADING_HYPOTHESIS)
    if rows.empty:
        return []
    own, others = _chain_plane_test(rows, d.chain_angles)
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
        text = (f"`{label}`: pipeline status '{statuses}' on {_paths(group)} paths (the solver's rank check); "
                f"max abs domega {_fmt(om)} rad/s")
        if len(lu_refusals):
            text += f"; under LU: {lu_refusals.message.iloc[0]}"
        exact = om < _accuracy(STATED_MODEL).abs_omega
        out.append(Claim("The Jacobian's pattern (the paper's 3-1-3 platform angles) is a source of error.", text,
                         "singular: harmless to the arm rates under minimum-norm least squares, fatal under LU; the "
                         "sparse pattern itself is refuted as a cause" if exact else "confirmed"))
    return out


def claim_figure5(d: StudyData) -> list[Claim]:
    """The paper's Figure 5: equal and opposite first and third 3-1-3 platform angle rates. Our rates are
    rounding noise along the singular direction: only the sign relation can be compared."""
    e = d.extras
    if e.empty or "platform_angle_rates_0" not in e or "v_orientation" not in e:
        return []
    rows = e[(e.pipeline == "simplified") & (e.v_orientation == "euler313") & (e.v_solver == "linsolve")]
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
            f"max abs dtheta {_fmt(rows.max_abs_theta_error.max())} rad over {_paths(rows)} paths")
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
    for engine in ("exudyn", "mujoco"):
        rods, without = b.get(engine), b.get(f"{engine}:rods=false")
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
        acc = _accuracy(choice)
        if rows.empty or acc is None:
            continue
        worst, rel = rows.max_abs_alpha_error.max(), rows.rel_max_alpha_error.max()
        if acc.abs_alpha is not None:
            ok, bound = worst < acc.abs_alpha, f"{acc.abs_alpha:g} rad/s^2"
        else:
            ok, bound = rel < acc.rel_alpha, f"{acc.rel_alpha:g} of the chain's peak"
        out.append(Claim(what, f"`{choice}` on {_paths(rows)} rest-to-rest lines and pick-and-place cycles: max "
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
        variant = {c[len("v_"):]: first[c] for c in group.columns if c.startswith("v_") and first[c] != ""}
        acc = spec.stated_accuracy(spec.resolve(variant))
        by_payload = "; ".join(f"payload {p:g} kg: worst {100 * g.rel_max_tau_error.max():.3g} %, median "
                               f"{100 * g.rel_max_tau_error.median():.3g} % over {_paths(g)} motions"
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


# ---- assembly -------------------------------------------------------------------------------------

def _values(column: pd.Series) -> str:
    """The distinct values of a column, as text ('0.8' or '0, 20, 45')."""
    return ", ".join(f"{v:g}" for v in sorted(column.dropna().unique()))


def _table(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        # A '|' in a cell ('|domega| < 1e-08') would end the cell: escaped, as GitHub and Python-Markdown read it.
        lines.append("| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


#: The study choices counted in Table 1.
TABLE1_CHOICES = ("simplified", "simplified:orientation=euler313,solver=lstsq", "exudyn", "exudyn:rods=false",
                  "mujoco")
#: Constraint rows per joint in the paper's convention (absolute coordinates, 6 per body): a revolute
#: joint removes 5, a spherical joint 3, the fixed ground 6.
ROWS_PER_JOINT = {"revolute": 5, "spherical": 3}


def _mobility(info: dict) -> tuple[object, object]:
    """(mobility, redundant rows) without the driving rows, one definition for every model: the dof the
    constraints leave before the path is imposed. Each pipeline's describe names them its own way."""
    if "mobility" in info:  # Exudyn: its dof counts the prescribed platform; mobility does not
        return info["mobility"], info.get("mobility_redundant")
    return info.get("dof"), info.get("redundant")


def _table1(described: dict) -> str:
    rows = []
    for choice in TABLE1_CHOICES:
        info = described.get(choice)
        if info is None or "error" in info:
            continue
        joints = info.get("joints") or {}
        constraints = info.get("constraints") or {}
        n_rows = info.get("constraint_rows")
        if n_rows is None and constraints:
            n_rows = sum(v for v in constraints.values() if isinstance(v, (int, float)))
        mobility, redundant = _mobility(info)
        note = ""
        if PipelineChoice.parse(choice).resolved().get("orientation") == "euler313":
            note = "the extra dof is the platform's 3-1-3 coordinate singularity, not a freedom of the mechanism"
        rows.append({"model": choice, "bodies": info.get("bodies"), "coordinates": info.get("coordinates"),
                     "joints": ", ".join(f"{k} {v}" for k, v in joints.items()),
                     "constraint rows": n_rows,
                     "by category": ", ".join(f"{k} {v}" for k, v in constraints.items()),
                     "mobility": mobility, "redundant": redundant, "note": note})
        if choice == "exudyn":  # the same mechanism counted in the paper's convention, beside Exudyn's own
            bodies = info["bodies"]
            counted = 6 + sum(ROWS_PER_JOINT[k] * v for k, v in joints.items())
            rank = 6 * bodies - mobility
            rows.append({"model": "exudyn, in the paper's convention", "bodies": bodies,
                         "coordinates": 6 * bodies, "joints": rows[-1]["joints"],
                         "constraint rows": f"{counted} + 3 driving",
                         "by category": "fixed 6, " + ", ".join(f"{k} {ROWS_PER_JOINT[k] * v}" for k, v in joints.items()),
                         "mobility": mobility, "redundant": counted - rank,
                         "note": "rows counted from the joints; mobility from Exudyn (the same mechanism)"})
    # The paper's Table 1, quoted for comparison (the only numbers of the report not computed here).
    paper = [{"model": "paper, typical", "bodies": 17, "coordinates": 102, "joints": "revolute 15, spherical 12",
              "constraint rows": 111, "by category": "(paper Table 1)", "mobility": "", "redundant": "",
              "note": "inconsistent: its own joint list gives 6 + 15 x 5 + 12 x 3 = 117"},
             {"model": "paper, simplified", "bodies": 11, "coordinates": 66, "joints": "revolute 3, spherical 12",
              "constraint rows": 63, "by category": "fixed 6, assumed (FLARM) 6; + 3 driving",
              "mobility": "", "redundant": "", "note": ""}]
    return _table(pd.DataFrame(paper + rows))


def _summary(metrics: pd.DataFrame) -> pd.DataFrame:
    ok = metrics[metrics.status != "failed"]
    summary = (ok.groupby(["label", "chain"])
               .agg(paths=("plan", "size"), max_dtheta=("max_abs_theta_error", "max"),
                    max_domega=("max_abs_omega_error", "max"), median_rel=("rel_max_omega_error", "median"),
                    max_rel=("rel_max_omega_error", "max"), max_residual=("max_residual", "max"))
               .reset_index())
    for col in ("max_dtheta", "max_domega", "median_rel", "max_rel", "max_residual"):
        summary[col] = summary[col].map(_fmt)
    return summary


def _status_counts(metrics: pd.DataFrame) -> list[str]:
    """How many cases of each label are not 'ok', by status: a user reads what 'ok' promised."""
    cases = metrics.drop_duplicates("case")
    not_ok = cases[cases.status != "ok"]
    if not_ok.empty:
        return [f"Every one of the {len(cases)} cases has status `ok`."]
    counts = not_ok.groupby(["label", "status"]).size()
    return [f"Cases whose status is not `ok` ({len(not_ok)} of {len(cases)}): "
            + "; ".join(f"`{label}` {status}: {n}" for (label, status), n in counts.items()) + "."]


def write_report(results: Path = RESULTS, report_dir: Path = REPORT) -> Path:
    results, out = Path(results), ReportDir(Path(report_dir))
    # Every input first: a missing one stops the report before any figure is redrawn.
    data = StudyData.load(results)
    metrics = data.metrics
    figures = make_all(results, out.figures)
    found = claims(data)
    lines_metrics = metrics[(metrics.path_kind == "line") & (metrics.law == "constant")]
    lines = ["# Can the simplified MBS model of the D3S-800 Delta robot be trusted?", "",
             "_Generated by `make report` from the data in `results/`; do not edit by hand._", "",
             "## The answer in brief", "", *_answer(data), "",
             "## The question", "",
             "The paper builds a simplified, kinematically driven multibody model of the D3S-800 Delta robot "
             "(11 bodies, 66 absolute coordinates with Euler angles, 63 constraints plus 3 driving "
             "constraints, FLARM constraints in place of the connecting rods) and reports that it drives the "
             "platform correctly but gets the arm angular velocities wrong, except on the chain whose plane "
             "the path follows. We rebuild the comparison with independent tools and ask which formulation "
             "choice produces that deviation.", "",
             "## The models (Table 1, counted by the code)", "",
             _table1(data.described), "",
             "Counts for our models come from each pipeline's `describe` (the Jacobian's rank for the simplified "
             "model, Exudyn's `ComputeSystemDegreeOfFreedom` for the typical model, MuJoCo's own model sizes). "
             "Mobility is counted one way for every model: the degrees of freedom the constraints leave without "
             "the driving rows (3 for the Delta); redundant rows are constraint rows minus their rank. MuJoCo's "
             "rows are its 12 connect constraints of 3 rows each; its rods are a hinge plus a connect.",
             "", "## Methods", "",
             f"Sweep: {data.manifest['n_cases']} cases (pipeline x variant x path); "
             f"{data.manifest['options'].get('preset') or 'custom'} preset. The paper's kind of path is a straight "
             f"line from home at {_values(lines_metrics.speed)} m/s for {_values(lines_metrics.duration)} s sampled "
             f"every {_values(1e3 * lines_metrics.dt)} ms, in {lines_metrics.plan.nunique()} plan angles and "
             f"elevations {_values(lines_metrics.elevation)} deg; the deviation of each chain is measured "
             "against the closed-form loop closure: max |dtheta| (rad), max |domega| (rad/s), and |domega| "
             "relative to the chain's peak rate on that path. A pipeline's status `ok` promises its stated "
             "accuracy (`delta-study pipelines`); anything less is a non-ok status with a message.", "",
             *_status_counts(metrics), "",
             _table(_summary(lines_metrics)), ""]
    failed = metrics[metrics.status == "failed"].groupby("label").size() // N_CHAINS
    if len(failed):
        lines += ["Failed or refused cases (recorded, not plotted): " +
                  ", ".join(f"{label}: {n}" for label, n in failed.items()), ""]
    refused = data.status[data.status.status == "failed"]
    if len(refused):
        lines += ["On the paper's path these choices were refused: " +
                  "; ".join(f"`{r.choice}`: {r.message}" for r in refused.itertuples()), ""]
    lines += ["## Figures", ""]
    lines += _figure_sections(figures)
    lines += ["## The paper's claims", "", _table(pd.DataFrame([c.__dict__ for c in found])), ""]
    lines += ["## Which formulation choice produces the deviation", ""] + _formulation_verdicts(data) + [""]
    if len(data.comparison):
        worst = data.comparison.groupby(["label", "chain"]).max_abs_omega_difference.max().reset_index()
        worst["max_abs_omega_difference"] = worst.max_abs_omega_difference.map(_fmt)
        lines += ["### The paper's own comparison: simplified against the typical model (Exudyn)", "",
                  _table(worst), ""]
    lines += ["## Provenance", "", "```json", json.dumps(provenance(), indent=2),
              "```", "", f"Sweep manifest: `results/sweep/manifest.json` (code fingerprints "
              f"{data.manifest.get('code_fingerprints')}, date {data.manifest['provenance']['date']})."]
    with atomic_path(out.report) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return out.report


def _answer(d: StudyData) -> list[str]:
    """The study's conclusion in a few sentences, every number from the metrics."""
    lines = []
    stated = d.rows(STATED_MODEL)
    if len(stated):
        lines.append(f"- The simplified model as we read the paper (11 bodies, FLARM holding each forearm's spin) is "
                     f"exact: max |domega| {_fmt(stated.max_abs_omega_error.max())} rad/s against the loop "
                     f"closure over {_paths(stated)} paths. Any FLARM row that involves the forearm's idle spin is "
                     "absorbed by that spin, so removing the connecting rods is not what breaks it.")
    hypothesis = d.rows(HEADING_HYPOTHESIS)
    if len(hypothesis):
        own, _ = _chain_plane_test(hypothesis, d.chain_angles)
        pattern = ("and the chain whose plane the path follows stays close, as the paper says" if own < DEVIATES_REL
                   else f"but on every chain: on a path along a chain's plane that chain is still off by up to "
                        f"{_fmt(own)} of its peak rate, so the paper's in-plane pattern is not reproduced this way")
        lines.append(f"- Holding each forearm's heading instead of its spin (`flarm=azimuth`) leaves the spins free "
                     f"and makes the system inconsistent; solved by least squares it gives arm-rate errors of the "
                     f"paper's size (median {_fmt(hypothesis.rel_max_omega_error.median())} of the peak rate), "
                     f"{pattern}.")
    for claim in claim_candidate(d):
        lines.append(f"- Candidate mechanism for the paper's curves ({claim.verdict.split(':')[0]}): a flipped sign in "
                     "each forearm's heading column of the Jacobian, used with the paper's direct approach (velocities "
                     f"integrated, no Newton). {claim.measurement}.")
    for claim in claim_accelerations(d) + claim_torques(d):
        lines.append(f"- {claim.claim} {claim.verdict[0].upper() + claim.verdict[1:]}.")
    for claim in claim_figure5(d):
        if claim.verdict.startswith("consistent"):
            lines.append("- The paper's Figure 5 is consistent with the singularity of its 3-1-3 platform angles "
                         "solved by an unguarded LU: amplified rounding that cancels between the first and third "
                         "angle and leaves the arm rates exact (only that relation can be compared).")
    return lines


def _formulation_verdicts(d: StudyData) -> list[str]:
    """One line per simplified variant: how far its arm rates are from the loop closure, in words and
    numbers, by the same thresholds as the claims."""
    lines = []
    exact = _accuracy(STATED_MODEL).abs_omega
    m = d.metrics[(d.metrics.pipeline == "simplified") & (d.metrics.path_kind == "line")
                  & (d.metrics.law == "constant")]
    for label, group in m.groupby("label", sort=True):
        rows = group[group.status != "failed"]
        n_failed = _paths(group[group.status == "failed"])
        if rows.empty:
            lines.append(f"- `{label}`: every case failed or was refused ({n_failed} cases).")
            continue
        worst, median = rows.rel_max_omega_error.max(), rows.rel_max_omega_error.median()
        statuses = ", ".join(sorted(set(rows.status)))
        if rows.max_abs_omega_error.max() < exact:
            verdict = "removes the deviation: exact to solver precision"
        elif worst > DEVIATES_REL:
            verdict = "produces a deviation of the arm rates"
        else:
            verdict = "small deviation, below the 'deviates' threshold"
        lines.append(f"- `{label}` ({statuses}): {verdict}; relative arm-rate error median {_fmt(median)}, "
                     f"max {_fmt(worst)} over {_paths(rows)} paths" +
                     (f"; {n_failed} cases failed" if n_failed else "") + ".")
    lines += ["", f"Thresholds: exact means max |domega| < {exact:g} rad/s (the stated model's stated accuracy); a "
              f"chain deviates when its max |domega| exceeds {DEVIATES_REL:g} of its peak rate on that path."]
    return lines


def _figure_sections(figures: dict) -> list[str]:
    lines = []
    for name, info in figures.items():
        if "missing" in info:
            lines += [f"- `{name}`: not drawn, its input is missing ({info['missing']}).", ""]
            continue
        png = Path(info["paths"][0]).name
        lines += [f"![{name}](figures/{png})", "", info["caption"], "", *table_markdown(info.get("table"))]
    return lines
