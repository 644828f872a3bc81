"""``delta-study report``: the figures and ``report/report.md``, generated from what is in ``results/``.

Every number in the report is computed here, in a claim (``study.report.claims``: each claim of the paper
one function with its rule) or in a figure module from the result files (sweep metrics, the paper-path
data, the bench run, the convergence table); nothing is typed in. This module assembles them: the claims'
table, Table 1, the summaries and the figures' sections.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from study.experiments.cases import N_CHAINS, PipelineChoice
from study.experiments.design import STATED_MODEL, TABLE1_CHOICES
from study.io import VARIANT_PREFIX, atomic_path, read_metrics
from study.paths import REPORT, RESULTS, ReportDir, ResultsDir
from study.pipelines import get_spec, study_packages
from study.provenance import provenance
from study.report.claims import (DEVIATES_REL, HEADING_HYPOTHESIS, StudyData, accuracy_of, chain_plane_test,
                                 claim_accelerations, claim_candidate, claim_figure5, claim_torques, claims,
                                 paths_of)
from study.report.figures import make_all, table_markdown
from study.report.figures.common import fmt as _fmt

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


def verify_inputs(results: Path) -> None:
    """Called before anything is read or drawn: the sweep's tables are the ones its manifest vouches for
    (SHA-256, row and case counts: ``study.experiments.sweep.verify_tables``; an edited value or count was
    reported as if measured), and the sweep holds what the report reads (a sweep without the stated model
    stopped the report half-way, its figures drawn). A StudyError in one line otherwise."""
    import inspect

    from study.experiments.sweep.cache import verify_tables
    from study.errors import StudyError
    from study.pipelines import REFERENCE
    from study.report.figures import fig5_deviation

    sweep = ResultsDir(results).sweep
    verify_tables(sweep)
    metrics = read_metrics(sweep.metrics)
    missing = []
    absent = [VARIANT_PREFIX + key for key in get_spec(STATED_MODEL).variants if VARIANT_PREFIX + key not in metrics.columns]
    if absent or not (metrics.pipeline == STATED_MODEL).any():
        missing.append(f"cases of the stated model '{STATED_MODEL}'" + (f" (columns {', '.join(absent)})" if absent else ""))
    elevation = inspect.signature(fig5_deviation.make).parameters["elevation"].default  # Figure 5's own
    if not ((metrics.pipeline != REFERENCE) & (metrics.path_kind == "line") & (metrics.law == "constant")
            & (metrics.elevation == elevation)).any():
        missing.append(f"constant-speed lines at elevation {elevation:g} deg of a pipeline other than {REFERENCE} "
                       "(Figure 5)")
    if missing:
        raise StudyError(f"the sweep {sweep.root} lacks what the report reads: {'; '.join(missing)} (its pipelines: "
                         f"{', '.join(sorted(set(metrics.pipeline)))}); sweep the study with 'make report'")


def write_report(results: Path = RESULTS, report_dir: Path = REPORT) -> Path:
    results, out = Path(results), ReportDir(Path(report_dir))
    verify_inputs(results)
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
    lines += ["## Provenance", "", "```json", json.dumps(provenance(study_packages()), indent=2),
              "```", "", f"Sweep manifest: `results/sweep/manifest.json` (code fingerprints "
              f"{data.manifest.get('code_fingerprints')}, date {data.manifest['provenance']['date']})."]
    with atomic_path(out.report) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    write_reproducibility(metrics, out.report)
    return out.report


def write_reproducibility(metrics: pd.DataFrame, report: Path) -> Path:
    """``report.reproducibility.json`` beside ``report``: the labels (as the report prints them, and as
    choices ``pipeline:key=value,...``) of the variants whose spec declares every metric chaotic
    (``study.pipelines.spec.CHAOTIC``); ``delta-study stale`` compares their numbers by order of magnitude,
    within the largest ``decades`` they declare."""
    from study.experiments.cases import row_variant, variant_columns
    from study.pipelines.spec import CHAOTIC

    labels, decades = [], 1.0
    v_cols = variant_columns(metrics.columns)
    for _, row in metrics.drop_duplicates(["pipeline", *v_cols]).iterrows():
        spec = get_spec(row["pipeline"])
        variant = spec.resolve(row_variant(row, v_cols))
        tolerances = spec.tolerances(variant)
        if tolerances and all(t.kind == CHAOTIC for t in tolerances.values()):
            changed = {k: v for k, v in variant.items() if v != spec.defaults().get(k)}
            labels += [spec.short_label(variant), f"{spec.name}:" + ",".join(f"{k}={v}" for k, v in sorted(changed.items())),
                       ",".join(f"{k}={v}" for k, v in sorted(changed.items()))]
            decades = max([decades, *(t.decades for t in tolerances.values())])
    target = Path(report).with_name(Path(report).stem + ".reproducibility.json")
    with atomic_path(target) as tmp:
        tmp.write_text(json.dumps({"chaotic_labels": sorted(set(labels), key=len, reverse=True),
                                   "decades": decades,
                                   "why": "numbers of computations their pipeline's spec declares chaotic "
                                          "reproduce only in order of magnitude (delta-study stale)"}, indent=2) + "\n")
    return target


def _answer(d: StudyData) -> list[str]:
    """The study's conclusion in a few sentences, every number from the metrics."""
    lines = []
    stated = d.rows(STATED_MODEL)
    if len(stated):
        lines.append(f"- The simplified model as we read the paper (11 bodies, FLARM holding each forearm's spin) is "
                     f"exact: max |domega| {_fmt(stated.max_abs_omega_error.max())} rad/s against the loop "
                     f"closure over {paths_of(stated)} paths. Any FLARM row that involves the forearm's idle spin is "
                     "absorbed by that spin, so removing the connecting rods is not what breaks it.")
    hypothesis = d.rows(HEADING_HYPOTHESIS)
    if len(hypothesis):
        own, _ = chain_plane_test(hypothesis, d.chain_angles)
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
    exact = accuracy_of(STATED_MODEL).abs_omega
    m = d.metrics[(d.metrics.pipeline == "simplified") & (d.metrics.path_kind == "line")
                  & (d.metrics.law == "constant")]
    for label, group in m.groupby("label", sort=True):
        rows = group[group.status != "failed"]
        n_failed = paths_of(group[group.status == "failed"])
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
                     f"max {_fmt(worst)} over {paths_of(rows)} paths" +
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
