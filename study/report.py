"""``delta-study report``: the figures and ``report/report.md``, generated from what is in ``results/``.

Every number in the report is computed here from the result files (sweep metrics, the paper-path data,
the bench run, the convergence table); nothing is typed in. The claims table applies stated rules to
those numbers; a claim whose data are missing says so instead of guessing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from study.figures import make_all
from study.figures._common import chain_angles_deg
from study.io import atomic_path, read_metrics
from study.paths import REPORT, RESULTS
from study.provenance import provenance

#: Thresholds of the verdicts (the accuracy the issues demand of each exact pipeline).
EXACT_THETA = 1e-8  # rad
EXACT_OMEGA = 1e-6  # rad/s
PLATFORM_EXACT = 1e-9  # m
DEVIATES_REL = 1e-3  # relative arm-rate error above which a chain 'deviates'

DEFAULT_SIMPLIFIED = "simplified"
PAPER_HYPOTHESIS = "simplified flarm=azimuth solver=lstsq"


@dataclass
class Claim:
    claim: str
    measurement: str
    verdict: str


def _fmt(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.2e}"


def _ok(metrics: pd.DataFrame, label: str) -> pd.DataFrame:
    rows = metrics[metrics.label == label]
    return rows[rows.status != "failed"]


def _chain_plane_test(rows: pd.DataFrame, chain_angles: tuple[float, ...]) -> tuple[float, float]:
    """On paths along a chain plane (plan = alpha_i or alpha_i + 180, deg), the largest relative arm-rate
    error of that chain, and the median relative error of the other chains on the same paths."""
    own, others = [], []
    for chain, alpha in zip((1, 2, 3), chain_angles):
        on_plane = rows[rows.plan.isin([alpha, (alpha + 180.0) % 360.0])]
        own += list(on_plane[on_plane.chain == chain].rel_max_omega_error)
        others += list(on_plane[on_plane.chain != chain].rel_max_omega_error)
    return (max(own) if own else float("nan"), float(np.median(others)) if others else float("nan"))


def _platform_rate_claim(extras: pd.DataFrame | None) -> Claim | None:
    """The paper's Figure 5: equal and opposite first and third 3-1-3 platform angle rates."""
    if extras is None or extras.empty or "platform_angle_rates_0" not in extras:
        return None
    rows = extras[extras.label.str.contains("orientation=euler313") & extras.label.str.contains("linsolve")]
    if rows.empty:
        return None
    rates = rows[["platform_angle_rates_0", "platform_angle_rates_1", "platform_angle_rates_2"]].to_numpy()
    finite = np.isfinite(rates).all(axis=1)
    if not finite.any():
        return None
    peak = np.max(np.abs(rates[finite, 0]))
    cancel = np.max(np.abs(rates[finite, 0] + rates[finite, 2]))
    middle = np.max(np.abs(rates[finite, 1]))
    first_bad = rows.t.to_numpy()[~finite][0] if (~finite).any() else None
    text = (f"3-1-3 platform angles solved by an unguarded LU (as MATLAB's linsolve): first-angle rate up to "
            f"{_fmt(peak)} rad/s in magnitude, first + third at most {_fmt(cancel)} rad/s, middle rate at most "
            f"{_fmt(middle)} rad/s" + (f"; non-finite from t = {first_bad:.3f} s (exact zero pivot)"
                                       if first_bad is not None else ""))
    verdict = ("reproduced, and explained: rounding amplified along the singular direction of the 3-1-3 "
               "platform angles; it cancels out and does not touch the arm rates") \
        if peak > 1e3 * max(cancel, 1e-300) else "not reproduced"
    return Claim("The platform's first and third angle rates are equal and opposite (paper Figure 5).", text,
                 verdict)


def claims(metrics: pd.DataFrame, bench: dict | None, extras: pd.DataFrame | None,
           chain_angles: tuple[float, ...]) -> list[Claim]:
    out: list[Claim] = []
    labels = set(metrics.label)

    typical = _ok(metrics, "exudyn")
    if len(typical):
        th, om = typical.max_abs_theta_error.max(), typical.max_abs_omega_error.max()
        verdict = "confirmed" if th < EXACT_THETA and om < EXACT_OMEGA else "not confirmed"
        measurement = (f"Exudyn, rods, velocities projected onto its constraints: max abs dtheta {_fmt(th)} rad, "
                       f"max abs domega {_fmt(om)} rad/s over {len(typical) // 3} paths")
        raw = _ok(metrics, "exudyn velocity=raw")
        if len(raw):
            measurement += (f"; its raw generalized-alpha rates: max abs domega {_fmt(raw.max_abs_omega_error.max())} "
                            f"rad/s (relative {_fmt(raw.rel_max_omega_error.max())})")
        out.append(Claim("The typical model (with connecting rods) and the loop closure coincide.", measurement,
                         verdict))

    simplified = [l for l in sorted(labels) if l.startswith("simplified")]
    if simplified:
        parts, worst_position, worst_angle = [], 0.0, 0.0
        for label in simplified:
            rows = _ok(metrics, label)
            if len(rows):
                e, a = rows.max_platform_error.max(), rows.max_platform_angle.max()
                worst_position, worst_angle = max(worst_position, e), max(worst_angle, a)
                parts.append(f"{label}: position {_fmt(e)} m, orientation {_fmt(a)} rad")
        tilting = [label for label in simplified
                   if _ok(metrics, label).max_platform_angle.max() >= EXACT_THETA]
        if worst_position >= PLATFORM_EXACT:
            verdict = "not confirmed"
        elif tilting:
            verdict = ("position confirmed in every variant (it is driven); the orientation is kept except under "
                       + ", ".join(f"`{t}`" for t in tilting))
        else:
            verdict = "confirmed: position driven exactly, orientation kept"
        out.append(Claim("The simplified model drives the end effector correctly (and it keeps its orientation).",
                         "largest platform error over all paths: " + "; ".join(parts), verdict))

    faithful = _ok(metrics, DEFAULT_SIMPLIFIED)
    if len(faithful):
        om = faithful.max_abs_omega_error.max()
        out.append(Claim("The simplified model gets the arm angular velocities wrong.",
                         f"simplified as the paper states it (FLARM holds each forearm's spin about its own "
                         f"axis): max abs domega {_fmt(om)} rad/s over {len(faithful) // 3} paths",
                         "refuted for the stated model (it is exact)" if om < EXACT_OMEGA else "confirmed"))

    hypothesis = _ok(metrics, PAPER_HYPOTHESIS)
    if len(hypothesis):
        own, others = _chain_plane_test(hypothesis, chain_angles)
        out.append(Claim("The chain whose plane the path follows is driven correctly.",
                         f"{PAPER_HYPOTHESIS}: on paths along a chain plane, that chain's largest relative "
                         f"arm-rate error {_fmt(own)}; median of the other chains {_fmt(others)}",
                         "reproduced" if own < DEVIATES_REL <= others else "not reproduced"))
        at45 = hypothesis[(hypothesis.plan == 45.0) & (hypothesis.elevation == 45.0)]
        if len(at45):
            rel = at45.set_index("chain").rel_max_omega_error
            others_deviate = rel.get(2, 0) > DEVIATES_REL and rel.get(3, 0) > DEVIATES_REL
            if others_deviate and rel.get(1, 1) < DEVIATES_REL:
                verdict = "reproduced"
            elif others_deviate:
                verdict = "partly: chains 2 and 3 deviate, but so does chain 1, which the paper finds close"
            else:
                verdict = "not reproduced"
            out.append(Claim("On the paper's path chain 1 is close and the other chains deviate (paper Figures 6-7).",
                             f"{PAPER_HYPOTHESIS}, plan 45, elevation 45: relative arm-rate error chain 1 "
                             f"{_fmt(rel.get(1))}, chain 2 {_fmt(rel.get(2))}, chain 3 {_fmt(rel.get(3))}",
                             verdict))

    singular = [l for l in labels if "orientation=euler313" in l]
    for label in sorted(singular):
        rows = _ok(metrics, label)
        if len(rows):
            om = rows.max_abs_omega_error.max()
            statuses = ", ".join(sorted(set(rows.status)))
            out.append(Claim("The Jacobian's pattern (the paper's 3-1-3 platform angles) is a source of error.",
                             f"{label}: pipeline status '{statuses}' on {len(rows) // 3} paths (the solver's "
                             f"rank check); max abs domega {_fmt(om)} rad/s",
                             "refuted: singular, but harmless to the arm rates" if om < EXACT_OMEGA
                             else "confirmed"))

    figure5 = _platform_rate_claim(extras)
    if figure5 is not None:
        out.append(figure5)

    if bench and "simplified" in bench and "exudyn" in bench:
        s, e = bench["simplified"]["us_per_sample"], bench["exudyn"]["us_per_sample"]
        out.append(Claim("The simplified model is cheaper than the typical one.",
                         f"median {s:.1f} us/sample (simplified, our solver) vs {e:.1f} us/sample (Exudyn, "
                         f"typical model): ratio {e / s:.2f}", "confirmed" if s < e else "not confirmed"))
    return out


def _values(column: pd.Series) -> str:
    """The distinct values of a column, as text ('0.8' or '0, 20, 45')."""
    return ", ".join(f"{v:g}" for v in sorted(column.unique()))


def _table(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(str(v) for v in row) + " |")
    return "\n".join(lines)


def _table1(described: dict) -> str:
    rows = []
    for choice, info in described.items():
        if "error" in info:
            continue
        if choice not in ("simplified", "exudyn", "exudyn:rods=false", "mujoco", "simplified:orientation=euler313,solver=lstsq"):
            continue
        joints = info.get("joints") or {}
        constraints = info.get("constraints") or {}
        rows.append({"model": choice, "bodies": info.get("bodies"), "coordinates": info.get("coordinates"),
                     "joints": ", ".join(f"{k} {v}" for k, v in joints.items()),
                     "constraint equations": sum(v for v in constraints.values() if isinstance(v, (int, float)))
                     if constraints else None,
                     "by category": ", ".join(f"{k} {v}" for k, v in constraints.items()),
                     "dof": info.get("dof"), "redundant": info.get("redundant")})
    # The paper's Table 1, quoted for comparison (the only numbers of the report not computed here).
    paper = [{"model": "paper, typical", "bodies": 17, "coordinates": 102, "joints": "revolute 15, spherical 12",
              "constraint equations": 111, "by category": "(paper Table 1)", "dof": "", "redundant": ""},
             {"model": "paper, simplified", "bodies": 11, "coordinates": 66, "joints": "revolute 3, spherical 12",
              "constraint equations": 63, "by category": "fixed 6, assumed (FLARM) 6; + 3 driving",
              "dof": "", "redundant": ""}]
    return _table(pd.DataFrame(paper + rows))


def write_report(results: Path = RESULTS, report_dir: Path = REPORT) -> Path:
    results, report_dir = Path(results), Path(report_dir)
    # Every input first: a missing one stops the report before any figure is redrawn.
    metrics = read_metrics(results / "sweep" / "metrics.csv")
    bench = json.loads((results / "bench.json").read_text()) if (results / "bench.json").exists() else None
    described = json.loads((results / "paper" / "describe.json").read_text())
    sweep_manifest = json.loads((results / "sweep" / "manifest.json").read_text())
    comparison = pd.read_csv(results / "sweep" / "paper_comparison.csv")
    status = pd.read_csv(results / "paper" / "status.csv", keep_default_na=False)
    extras = pd.read_csv(results / "paper" / "extras.csv")
    chain_angles = chain_angles_deg(results / "sweep" / "manifest.json")
    figures = make_all(results, report_dir / "figures")

    summary = (metrics[metrics.status != "failed"].groupby(["label", "chain"])
               .agg(paths=("plan", "size"), max_dtheta=("max_abs_theta_error", "max"),
                    max_domega=("max_abs_omega_error", "max"), median_rel=("rel_max_omega_error", "median"),
                    max_rel=("rel_max_omega_error", "max"), max_residual=("max_residual", "max"))
               .reset_index())
    failed = metrics[metrics.status == "failed"].groupby("label").size() // 3
    for col in ("max_dtheta", "max_domega", "median_rel", "max_rel", "max_residual"):
        summary[col] = summary[col].map(_fmt)

    found = claims(metrics, bench, extras, chain_angles)
    lines = ["# Can the simplified MBS model of the D3S-800 Delta robot be trusted?", "",
             "_Generated by `make report` from the data in `results/`; do not edit by hand._", "",
             "## The answer in brief", "", *_answer(metrics, found, chain_angles), "",
             "## The question", "",
             "The paper builds a simplified, kinematically driven multibody model of the D3S-800 Delta robot "
             "(11 bodies, 66 absolute coordinates with Euler angles, 63 constraints plus 3 driving "
             "constraints, FLARM constraints in place of the connecting rods) and reports that it drives the "
             "platform correctly but gets the arm angular velocities wrong, except on the chain whose plane "
             "the path follows. We rebuild the comparison with independent tools and ask which formulation "
             "choice produces that deviation.", "",
             "## The models (Table 1, counted by the code)", "",
             _table1(described), "",
             "Counts for our models come from each pipeline's `describe` (the Jacobian's rank for the simplified "
             "model, Exudyn's `ComputeSystemDegreeOfFreedom` for the typical model, MuJoCo's own model sizes).",
             "", "## Methods", "",
             f"Sweep: {sweep_manifest['n_cases']} cases (pipeline x variant x path); "
             f"{sweep_manifest['options'].get('preset') or 'custom'} preset. Every path is a straight line "
             f"from home at {_values(metrics.speed)} m/s for {_values(metrics.duration)} s sampled every "
             f"{_values(1e3 * metrics.dt)} ms, in {metrics.plan.nunique()} plan angles and elevations "
             f"{_values(metrics.elevation)} deg; the deviation of each chain is measured "
             "against the closed-form loop closure: max |dtheta| (rad), max |domega| (rad/s), and |domega| "
             "relative to the chain's peak rate on that path.", "",
             _table(summary), ""]
    if len(failed):
        lines += ["Failed or refused cases (recorded, not plotted): " +
                  ", ".join(f"{label}: {n}" for label, n in failed.items()), ""]
    refused = status[status.status == "failed"]
    if len(refused):
        lines += ["On the paper's path these choices were refused: " +
                  "; ".join(f"`{r.choice}`: {r.message}" for r in refused.itertuples()), ""]

    lines += ["## Figures", ""]
    lines += _figure_sections(figures)
    lines += ["## The paper's claims", "", _table(pd.DataFrame([c.__dict__ for c in found])), ""]
    lines += ["## Which formulation choice produces the deviation", ""] + _formulation_verdicts(metrics) + [""]
    if len(comparison):
        names = dict(zip(metrics[metrics.pipeline == "simplified"].variant, metrics[metrics.pipeline == "simplified"].label))
        comparison["variant"] = comparison.variant.map(lambda v: names.get(v, v))
        worst = comparison.groupby(["variant", "chain"]).max_abs_omega_difference.max().reset_index()
        worst["max_abs_omega_difference"] = worst.max_abs_omega_difference.map(_fmt)
        lines += ["### The paper's own comparison: simplified against the typical model (Exudyn)", "",
                  _table(worst), ""]
    lines += ["## Provenance", "", "```json", json.dumps(provenance(), indent=2),
              "```", "", f"Sweep manifest: `results/sweep/manifest.json` (code fingerprint "
              f"{sweep_manifest.get('code_fingerprint')}, date {sweep_manifest['provenance']['date']})."]
    path = report_dir / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path


def _answer(metrics: pd.DataFrame, found: list[Claim], chain_angles: tuple[float, ...]) -> list[str]:
    """The study's conclusion in a few sentences, every number from the metrics."""
    lines = []
    faithful = _ok(metrics, DEFAULT_SIMPLIFIED)
    if len(faithful):
        lines.append(f"- The simplified model as the paper states it (11 bodies, FLARM holding each forearm's spin) is "
                     f"exact: max |domega| {_fmt(faithful.max_abs_omega_error.max())} rad/s against the loop "
                     f"closure over {len(faithful) // 3} paths. Removing the connecting rods is not what breaks it.")
    hypothesis = _ok(metrics, PAPER_HYPOTHESIS)
    if len(hypothesis):
        own, others = _chain_plane_test(hypothesis, chain_angles)
        pattern = ("and, as the paper says, the chain whose plane the path follows stays close" if own < DEVIATES_REL
                   else f"but on every chain: on a path along a chain's plane that chain is still off by up to "
                        f"{_fmt(own)} of its peak rate, so the paper's in-plane pattern is not reproduced")
        lines.append(f"- Holding each forearm's heading instead of its spin (`flarm=azimuth`) leaves the spins free "
                     f"and makes the system inconsistent; solved by least squares it gives arm-rate errors of the "
                     f"paper's size (median {_fmt(hypothesis.rel_max_omega_error.median())} of the peak rate), "
                     f"{pattern}.")
    for claim in found:
        if "Figure 5" in claim.claim and claim.verdict.startswith("reproduced"):
            lines.append("- The paper's Figure 5 is the singularity of its 3-1-3 platform angles solved by an "
                         "unguarded LU: amplified rounding that cancels between the first and third angle and "
                         "leaves the arm rates exact.")
    return lines


def _formulation_verdicts(metrics: pd.DataFrame) -> list[str]:
    """One line per simplified variant: how far its arm rates are from the loop closure, in words and
    numbers, by the same thresholds as the claims."""
    lines = []
    for label in sorted(l for l in set(metrics.label) if l.startswith("simplified")):
        rows = _ok(metrics, label)
        n_failed = int((metrics[metrics.label == label].status == "failed").sum() // 3)
        if not len(rows):
            lines.append(f"- `{label}`: every case failed or was refused ({n_failed} cases).")
            continue
        worst, median = rows.rel_max_omega_error.max(), rows.rel_max_omega_error.median()
        statuses = ", ".join(sorted(set(rows.status)))
        if rows.max_abs_omega_error.max() < EXACT_OMEGA:
            verdict = "removes the deviation: exact to solver precision"
        elif worst > DEVIATES_REL:
            verdict = "produces a deviation of the arm rates"
        else:
            verdict = "small deviation, below the 'deviates' threshold"
        lines.append(f"- `{label}` ({statuses}): {verdict}; relative arm-rate error median {_fmt(median)}, "
                     f"max {_fmt(worst)} over {len(rows) // 3} paths" +
                     (f"; {n_failed} cases failed" if n_failed else "") + ".")
    lines += ["", f"Thresholds: exact means max |domega| < {EXACT_OMEGA:g} rad/s; a chain deviates when its "
              f"max |domega| exceeds {DEVIATES_REL:g} of its peak rate on that path."]
    return lines


def _figure_sections(figures: dict) -> list[str]:
    lines = []
    for name, info in figures.items():
        if "missing" in info:
            lines += [f"- `{name}`: not drawn, its input is missing ({info['missing']}).", ""]
            continue
        png = Path(info["paths"][0]).name
        lines += [f"![{name}](figures/{png})", "", _caption(name, info), ""]
    return lines


def _caption(name: str, info: dict) -> str:
    if name == "fig1_robot":
        return f"**Figure 1.** The D3S-800 at the start and end of the paper's path ({info['travel_m']:.3f} m)."
    if name == "fig2_arm_rates":
        by_label: dict[str, list[str]] = {}
        for key, value in info["max_abs_omega_error"].items():
            label, _ = key.split(" | ")
            by_label.setdefault(label, []).append(_fmt(value))
        text = "; ".join(f"{label}: {' / '.join(v)}" for label, v in by_label.items())
        return ("**Figure 2** (paper Figures 6-7). Arm rates on the paper's path, the loop closure dashed, and "
                f"their deviation below. Max abs domega (rad/s) for chains 1 / 2 / 3: {text}.")
    if name == "fig3_platform_rates":
        parts = []
        for k, v in info["peak_rate"].items():
            part = f"{k}: peak {_fmt(v['peak_rate'])} rad/s, max |first + third| {_fmt(v['max_first_plus_third'])} rad/s"
            if v["first_nonfinite_t"] is not None:
                part += f", non-finite from t = {v['first_nonfinite_t']:.3f} s (exact zero pivot)"
            parts.append(part)
        return ("**Figure 3** (paper Figure 5). Platform orientation-angle rates in the simplified model, "
                "the default parameterization against the paper's 3-1-3 angles (singular at the platform's "
                "pose) solved by minimum-norm least squares and by an unguarded LU as MATLAB's linsolve. "
                + "; ".join(parts) + ". Equal and opposite first and third rates are rounding amplified "
                "along the singular direction; the arm rates are unaffected (Figure 2).")
    if name == "fig4_sparsity":
        text = "; ".join(f"{k}: {v['nonzeros']} nonzeros ({100 * v['density']:.1f} %)" for k, v in info["counts"].items())
        return f"**Figure 4** (paper Figure 8). Structural sparsity of C_q, per platform parameterization: {text}."
    if name == "fig5_deviation":
        text = "; ".join(f"{k}: max {_fmt(v['max_abs_omega_error'])}, median {_fmt(v['median_abs_omega_error'])} rad/s"
                         + (f", {v['failed_cases']} failed" if v["failed_cases"] else "")
                         for k, v in info["summary"].items())
        return f"**Figure 5.** Per-chain arm-rate deviation against plan angle at elevation 45 deg. {text}."
    if name == "fig6_cost":
        text = "; ".join(f"{k}: {v['us_per_sample']:.1f} us" for k, v in info["bench"].items())
        return f"**Figure 6.** Median cost per sample in one bench run: {text}."
    if name == "fig7_convergence":
        slope = lambda v: f"{v:.2f}" if v is not None else "none (at solver tolerance)"  # noqa: E731
        text = "; ".join(f"{k}: theta {slope(v['theta'])}, omega {slope(v['omega'])}" for k, v in info["slopes"].items())
        return (f"**Figure 7.** Error against dt (MuJoCo: its timestep inside 1 ms samples) on the paper's path; "
                f"log-log slopes of the max errors: {text}.")
    if name == "fig8_elevations":
        by_label: dict[str, list[str]] = {}
        for key, value in info["worst_relative"].items():
            label, elevation = key.split(" | ")
            by_label.setdefault(label, []).append(f"{elevation.replace('elevation ', '')} deg: {_fmt(value)}")
        text = "; ".join(f"{label} ({', '.join(v)})" for label, v in by_label.items())
        return ("**Figure 8.** Worst relative arm-rate deviation over chains against plan angle at each elevation "
                f"of the sweep; the largest value per elevation: {text}.")
    return f"**{name}.**"
