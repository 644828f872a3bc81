"""``delta-study report``: the figures and ``report/report.md``, generated from what is in ``results/``.

Every number in the report is computed here, in a claim (``study.report.claims``: each claim one function
with its rule), in a figure module from the result files (sweep metrics, the paper-path data, the bench run,
the convergence table), or in the two sections other modules write (``forward_section``, ``design_section``);
nothing is typed in. This module assembles them, in the order a reader needs them:

1. the answer in brief (the design and forward-dynamics answers first, then a few plain bullets);
2. the paper's claims (only what the paper says, each with its sentence), and its own combination run;
3. beyond the paper (our questions: accelerations, torques, forward dynamics, design and control, the
   formulation candidate);
4. methods (the sweep, the verdict classes, the statuses), models (Table 1, the masses and where each comes
   from), figures, provenance.

Pipeline-variants are named one way everywhere: ``pipeline key=value`` (the spec's short label).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pandas as pd

from study.delta.library import resolve
from study.experiments.cases import N_CHAINS, PipelineChoice
from study.experiments.design import STATED_MODEL, TABLE1_CHOICES, TYPICAL, TYPICAL_RAW
from study.experiments.step_store import computed_date, step_folders, taken_note
from study.io import VARIANT_PREFIX, atomic_path, read_metrics
from study.paths import REPORT, RESULTS, ReportDir, ResultsDir
from study.pipelines import get_spec, study_packages
from study.provenance import provenance
from study.report import design_section, forward_section
from study.report.claims import (CANDIDATE, DEVIATES_REL, VERDICTS, Claim, StudyData,
                                 accuracy_of, claim_arm_rates_wrong, claim_candidate, claim_cost,
                                 common_motions, full_label, label_of,
                                 our_claims, paper_claims, paper_combinations, paths_of)
from study.report.figures import make_all, table_markdown
from study.report.figures.common import fmt as _fmt
from study.report.tables import read_table

#: The robots whose masses the report lists (the study's robot and the one with published masses, drawn
#: beside it in Figure 9), as names of models/.
MASS_ROBOTS = ("d3s800", "rl5_1450")
#: The torque models whose error the answer states as a range over the payloads (approximations).
APPROXIMATIONS = ("simplified:rod_mass=ignored", "lumped-mass", "lumped-mass:split=two-thirds")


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
        rows.append({"model": label_of(choice), "bodies": info.get("bodies"), "coordinates": info.get("coordinates"),
                     "joints": ", ".join(f"{k} {v}" for k, v in joints.items()),
                     "constraint rows": n_rows,
                     "by category": ", ".join(f"{k} {v}" for k, v in constraints.items()),
                     "mobility": mobility, "redundant": redundant, "note": note})
        if choice == TYPICAL:  # the same mechanism counted in the paper's convention, beside Exudyn's own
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
    metrics = read_table(sweep.metrics, read_metrics)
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




def _claims_table(found: list[Claim], quotes: bool) -> str:
    """The claims as one table: claim, the paper's sentence (the paper's claims only), our measurement, the
    verdict with the rule's reason."""
    rows = []
    for c in found:
        row = {"claim": c.claim}
        if quotes:
            row["the paper says"] = f"\u201c{c.quote}\u201d"
        row.update({"our measurement": c.measurement, "verdict": c.verdict_text})
        rows.append(row)
    return _table(pd.DataFrame(rows))


def _combinations_lines(d: StudyData) -> list[str]:
    """The 3-1-3 choices run on the paper's path, the paper's literal one marked: what happens to each, and
    the sentence that says which one the verdicts of LU mean."""
    combos = paper_combinations(d)
    if not combos:
        return []
    rows = []
    for c in combos:
        span = c["span"]
        rows.append({"variant": f"`{c['label']}`" + (" (the paper's)" if c["literal"] else ""),
                     "solver": c["solver"], "positions": "integrated (direct approach)" if c["position"] == "integrate"
                     else "Newton", "status": c["status"],
                     "finite samples": _share(span, finite=True) if span else "none",
                     "non-finite from t (s)": (f"{span['first_non_finite']:.3f}" if span and
                                               span["first_non_finite"] is not None else "never" if span else "n/a"),
                     "max abs domega, finite samples (rad/s)": _fmt(c["max_abs_domega"])})
    lines = ["### The paper's own combination", "",
             "The paper solves its 3-1-3 platform angles with MATLAB's linsolve and integrates the velocities "
             "(its direct approach). We ran that combination on the paper's path beside the same angles with "
             "Newton's position correction and with least squares:", "", _table(pd.DataFrame(rows)), ""]
    literal = next((c for c in combos if c["literal"]), None)
    newton = next((c for c in combos if c["solver"] == "linsolve" and c["position"] != "integrate"), None)
    if literal and literal["span"] and newton and newton["span"]:
        def fate(c):
            s = c["span"]
            return (f"non-finite from t = {s['first_non_finite']:.3f} s ({_share(s)})"
                    if s["first_non_finite"] is not None else f"finite throughout (max abs domega "
                    f"{_fmt(c['max_abs_domega'])} rad/s)")
        broken = [c["span"]["first_non_finite"] is not None for c in (newton, literal)]
        meaning = ("fatal with integrated positions, harmless with Newton's" if broken == [False, True]
                   else "fatal with Newton's positions, harmless with integrated ones" if broken == [True, False]
                   else "fatal with either position approach" if all(broken) else "harmless with either")
        lines += [f"Which combination fails: under linsolve, `{newton['label']}` (Newton) is {fate(newton)}, and the "
                  f"paper's `{literal['label']}` is {fate(literal)}: the unguarded LU is {meaning} here. Where the "
                  "first exact zero pivot falls depends on rounding, so the time can differ from machine to machine "
                  "(this path is not swept).", ""]
    return lines


def _masses(robots=MASS_ROBOTS) -> list[str]:
    """The mass model of each robot as the robot files state it: value, unit and the file's note on where it
    comes from (``models/*.toml``, section ``[inertia]``)."""
    docs = {}
    for name in robots:
        try:
            doc = tomllib.loads(resolve(name).read_text())
        except Exception:  # a robot missing from models/: no column for it
            continue
        if "inertia" in doc:
            docs[doc["robot"]["name"]] = doc["inertia"]
    if not docs:
        return []
    keys = list(dict.fromkeys(k for inertia in docs.values() for k, v in inertia.items() if isinstance(v, dict)))
    rows = []
    for key in keys:
        row = {"quantity": key}
        for robot, inertia in docs.items():
            entry = inertia.get(key)
            row[robot] = f"{entry['value']:g} {entry['unit']}" if isinstance(entry, dict) else ""
            row[f"{robot}: where it comes from"] = entry.get("note", "") if isinstance(entry, dict) else ""
        rows.append(row)
    lines = ["### Masses", ""]
    for robot, inertia in docs.items():
        notes = [v.get("note", "") for v in inertia.values() if isinstance(v, dict)]
        assumed = all("assumed" in note for note in notes)
        lines.append(f"- {robot}: " + ("every value is assumed by the study (each note in its robot file says so); "
                                      "the torque numbers of this report hold for these masses" if assumed
                                      else f"{inertia.get('source', 'no source stated')}") + ".")
    return lines + ["", _table(pd.DataFrame(rows)), ""]


def torque_ranges(d: StudyData, choices=APPROXIMATIONS) -> dict[str, dict[float, float]]:
    """Per approximation (label): its worst torque error (share of the chain's peak) per payload, on the
    motions every torque model ran."""
    from study.experiments.design import TORQUE_CHOICES
    labels = {label_of(c) for c in TORQUE_CHOICES if not c.startswith("loop-closure")}
    m = d.metrics
    rows = m[m.label.isin(labels) & m.rel_max_tau_error.notna() & (m.status != "failed")]
    if rows.empty:
        return {}
    rows = common_motions(rows)
    out = {}
    for choice in choices:
        group = rows[rows.label == label_of(choice)]
        if len(group):
            out[label_of(choice)] = {float(p): float(g.rel_max_tau_error.max()) for p, g in group.groupby("payload")}
    return out


def _percent_range(by_payload: dict[float, float]) -> str:
    parts = [f"{100 * v:.3g} % at {p:g} kg" for p, v in sorted(by_payload.items())]
    return " and ".join(parts)


def _answer(d: StudyData, results: Path) -> list[str]:
    """The answer in brief: at most six plain bullets, every number from the claims' data."""
    lines = []
    for claim in claim_arm_rates_wrong(d):
        lines.append(f"- **The simplified model, as we read it, does not deviate.** Run as "
                     f"`{full_label(STATED_MODEL)}` (our choices, not the paper's), it matches the loop closure to "
                     f"{_fmt(d.rows(STATED_MODEL).max_abs_omega_error.max())} rad/s over {paths_of(d.rows(STATED_MODEL))} "
                     "lines, and must: once the platform is driven, each arm angle is fixed by |b_i - c_i| = Lf.")
    literal = next((c for c in paper_combinations(d) if c["literal"]), None)
    if literal and literal["span"] and literal["span"]["first_non_finite"] is not None:
        s = literal["span"]
        lines.append(f"- **The paper's own combination does not run.** `{literal['label']}` (its 3-1-3 angles, linsolve, "
                     f"velocities integrated) turns non-finite at t = {s['first_non_finite']:.3f} s on the paper's path "
                     f"({_share(s)}): its 3-1-3 angles are singular at the platform's pose.")
    for claim in claim_candidate(d):
        if claim.verdict == "candidate":
            at = d.rows(CANDIDATE)
            at = at[(at.plan == 45.0) & (at.elevation == 45.0)].sort_values("chain")
            lines.append(f"- **A candidate for the paper's curves**, not proven: a flipped sign in the Jacobian's "
                         f"forearm-heading column under the direct approach (`{label_of(CANDIDATE)}`) keeps the in-plane "
                         f"chain right and puts the others off; on the paper's path chains 1 / 2 / 3 are off by "
                         + " / ".join(f"{100 * v:.2g} %" for v in at.rel_max_omega_error) + " of their peak rate.")
    ranges = torque_ranges(d)
    torque_claims = our_claims(d, "torques")
    named = lambda claims: ", ".join(f"`{c.claim.split('`')[1]}`" for c in claims)  # noqa: E731
    exact = [c for c in torque_claims if c.verdict == "confirmed"]
    consistent = [c for c in torque_claims if c.verdict == "at consistent states"]
    if ranges:
        lines.append("- **Torques.** " + (f"{named(exact)} reproduce{'s' if len(exact) == 1 else ''} the reference torques"
                                          + (f" ({named(consistent)} too, at consistent states)" if consistent else "")
                                          + "; " if exact else "")
                     + "; ".join(f"`{label}` errs by up to {_percent_range(r)}" for label, r in ranges.items())
                     + " (share of the chain's peak torque). The D3S-800's masses are assumed by the study (Models); "
                     "the design section carries these errors over a mass sweep.")
    raw = [c for c in our_claims(d, "torques") if c.claim.startswith(f"`{label_of(TYPICAL_RAW)}`")]
    consistent = [c for c in our_claims(d, "torques") + our_claims(d, "accelerations") if c.verdict == "at consistent states"]
    copied = sorted({c.claim.split("`")[1] for c in our_claims(d, "accelerations") if c.verdict == "not a test"})
    if consistent or copied:
        text = "- **What the exact rows test.** "
        if consistent:
            text += ("Exudyn's exact torques and accelerations are its model evaluated at consistent states, not its "
                     "integrator" + (f": on the pick-and-place cycle the integrator's own torques are off by "
                                        f"{raw[0].measurement.split(': ')[-1]}"
                                     if raw else "") + ". ")
        if copied:
            text += ", ".join(f"`{c}`" for c in copied) + " take their arm kinematics from the reference: not a test."
        lines.append(text.rstrip())
    for claim in claim_cost(d):
        lines.append(f"- **Cost.** {claim.claim} {claim.verdict_text[0].upper() + claim.verdict_text[1:]}.")
    return lines[:6]


def _verdict_table() -> str:
    return _table(pd.DataFrame([{"verdict": v, "means": m} for v, m in VERDICTS.items()]))


def write_report(results: Path = RESULTS, report_dir: Path = REPORT, jobs: int = 1) -> Path:
    """``report/report.md`` and its figures from ``results/``; ``jobs`` worker processes draw the figures
    (``figures.make_all``: the same files and numbers for any ``jobs``)."""
    results, out = Path(results), ReportDir(Path(report_dir))
    verify_inputs(results)
    # Every input first: a missing one stops the report before any figure is redrawn.
    data = StudyData.load(results)
    metrics = data.metrics
    figures = make_all(results, out.figures, jobs)
    lines_metrics = metrics[(metrics.path_kind == "line") & (metrics.law == "constant")]
    lines = ["# Can the simplified MBS model of the D3S-800 Delta robot be trusted?", "",
             "_Generated by `make report` from the data in `results/`; do not edit by hand._", "",
             "## The answer in brief", ""]
    top = [*design_section.answer(results), *forward_section.answer(results)]
    lines += [*top, ""] if top else []
    lines += [*_answer(data, results), ""]
    lines += ["## The paper's claims", "",
              "Only what the paper says, each with the sentence it says it in, beside our measurement. The paper "
              "gives no masses: it makes no claim about accelerations, torques, actuators or control (those are ours, "
              "in Beyond the paper). The verdicts are defined under Methods.", "",
              _claims_table(paper_claims(data), quotes=True), ""]
    lines += _combinations_lines(data)
    lines += ["## Beyond the paper", "",
              "Our own questions, which the paper does not ask: can the models give arm accelerations and actuator "
              "torques, can they be run forward, can they size a motor and drive a controller, and what could "
              "produce the paper's curves.", ""]
    for heading, topic, intro in (
            ("### Accelerations", "accelerations", "Rest-to-rest motions (cycloidal lines and the pick-and-place "
             "cycle, no payload), each model against the closed form."),
            ("### Torques", "torques", "Each torque model against the reference (virtual power on the closed form), "
             "on the same motions for every model, with and without a payload.")):
        found = our_claims(data, topic)
        if found:
            lines += [heading, "", intro, "", _claims_table(found, quotes=False), ""]
    ranges = torque_ranges(data)
    if ranges:
        lines += ["The torque errors depend on the masses: " + "; ".join(
            f"`{label}` {_percent_range(r)}" for label, r in ranges.items()) + ". The D3S-800's masses are assumed "
            "(Models), so these numbers hold for the assumed masses; the design section gives them over a mass sweep.", ""]
    lines += forward_section.section(results, figures)
    lines += design_section.section(results, figures)
    found = our_claims(data, "formulation")
    lines += ["### The formulation candidate", ""]
    if found:
        lines += [_claims_table(found, quotes=False), ""]
    lines += ["Every simplified variant on the paper's kind of path (constant-speed lines):", "",
              *_formulation_verdicts(data), ""]
    if len(data.comparison):
        worst = data.comparison.groupby(["label", "chain"]).max_abs_omega_difference.max().reset_index()
        worst["max_abs_omega_difference"] = worst.max_abs_omega_difference.map(_fmt)
        lines += ["Simplified against the typical model (Exudyn), the paper's own comparison, max |domega| (rad/s) "
                  "per chain:", "", _table(worst.rename(columns={"max_abs_omega_difference": "max abs domega (rad/s)"})), ""]
    lines += ["## Methods", "",
              "The question: the paper builds a simplified, kinematically driven multibody model of the D3S-800 "
              "(11 bodies, 66 absolute coordinates with Euler angles, 63 constraints plus 3 driving constraints, "
              "FLARM constraints in place of the connecting rods) and reports that it drives the platform correctly "
              "but gets the arm rates wrong. We rebuild the comparison with independent tools, ask which formulation "
              "choice produces that deviation, and ask what the models can do beyond it.", "",
              f"Sweep: {data.manifest['n_cases']} cases (pipeline x variant x path); "
              f"{data.manifest['options'].get('preset') or 'custom'} preset. The paper's kind of path is a straight "
              f"line from home at {_values(lines_metrics.speed)} m/s for {_values(lines_metrics.duration)} s sampled "
              f"every {_values(1e3 * lines_metrics.dt)} ms, in {lines_metrics.plan.nunique()} plan angles and "
              f"elevations {_values(lines_metrics.elevation)} deg. Each chain is measured against the closed-form "
              "loop closure: max |dtheta| (rad), max |domega| (rad/s), and max |domega| relative to the chain's "
              "peak rate on that path (dimensionless). A pipeline's status `ok` promises its stated accuracy "
              "(`delta-study pipelines`); anything less is a non-ok status with a message.", "",
              "Every verdict is one of these, decided by a rule in code next to its claim (`study/report/claims.py`):",
              "", _verdict_table(), "",
              f"A chain deviates when its max |domega| exceeds {DEVIATES_REL:g} of its peak rate on that path.", "",
              *_status_counts(metrics), "",
              _table(_summary(lines_metrics)), ""]
    failed = metrics[metrics.status == "failed"].groupby("label").size() // N_CHAINS
    if len(failed):
        lines += ["Failed or refused cases (recorded, not plotted): " +
                  ", ".join(f"`{label}`: {n}" for label, n in failed.items()), ""]
    refused = data.status[data.status.status == "failed"]
    if len(refused):
        lines += ["On the paper's path these choices were refused: " +
                  "; ".join(f"`{label_of(r.choice)}`: {r.message}" for r in refused.itertuples()), ""]
    lines += ["## Models", "", "### The models (Table 1, counted by the code)", "", _table1(data.described), "",
              "Counts for our models come from each pipeline's `describe` (the Jacobian's rank for the simplified "
              "model, Exudyn's `ComputeSystemDegreeOfFreedom` for the typical model, MuJoCo's own model sizes). "
              "Mobility is counted one way for every model: the degrees of freedom the constraints leave without "
              "the driving rows (3 for the Delta); redundant rows are constraint rows minus their rank. MuJoCo's "
              "rows are its 12 connect constraints of 3 rows each; its rods are a hinge plus a connect.", ""]
    lines += _masses()
    lines += ["## Figures", ""]
    # the forward section shows its own figures where it speaks of them; every other figure is listed here
    lines += _figure_sections({k: v for k, v in figures.items() if k not in forward_section.FIGURE_NAMES})
    lines += ["## Provenance", "", "```json", json.dumps(provenance(study_packages()), indent=2),
              "```", "", f"Sweep manifest: `results/sweep/manifest.json` (code fingerprints "
              f"{data.manifest.get('code_fingerprints')}, date {data.manifest['provenance']['date']}).", "",
              _store_line(data.manifest), *_timing_lines(results)]
    with atomic_path(out.report) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    write_reproducibility(metrics, out.report)
    return out.report


def _store_line(manifest: dict) -> str:
    """Where the sweep's cases came from: computed by the sweep that wrote the tables, or taken from the committed case store (keyed
    by inputs and code) with the share recomputed to check it."""
    store = manifest.get("store")
    n, run = manifest["n_cases"], manifest["n_run"]
    if not store:
        return f"Cases: {n}, {run} computed in the sweep that wrote these tables, {n - run} from the local cache."
    now = store.get("n_checked_now", store["n_checked"])
    return (f"Cases: {n}; {store['n_restored']} taken from the committed case store `{store['folder']}` (keyed by "
            f"their inputs and code), {store['n_checked']} of them recomputed by this code ({now} in the sweep that "
            "wrote these tables, the rest earlier, in the local cache) and agreeing with it within each metric's declared tolerance; "
            f"{run} computed in that sweep.")


#: The steps of ``make report`` before the report itself, in the order they run.
REPORT_STEPS = ("sweep", "maps", "paper", "convergence", "bench", "design", "forward")


def _source(results: Path, step: str) -> str:
    """Where a step's files came from: this run, or the step store (with when they were computed)."""
    if step == "sweep":
        return "case by case: the line above"
    if step == "bench":
        return "measured in this run"
    taken = [(folder.name, taken_note(folder)) for folder in step_folders(results, step)]
    taken = [(name, note) for name, note in taken if note is not None]
    if not taken:
        return "computed in this run"
    dates = sorted({computed_date(note)[:10] for _, note in taken})
    what = f" ({', '.join(name for name, _ in taken)})" if step == "maps" else ""
    return f"taken from the step store{what}: computed {', '.join(dates)} by this code"


def _timing_lines(results: Path) -> list[str]:
    """What each step of this report cost (``results/timing``, written when ``make report`` ran them): wall
    and CPU seconds, the workers' CPU included, and where its files came from. A step run outside
    ``make report`` has no line."""
    rows = []
    for step in REPORT_STEPS:
        path = ResultsDir(results).timing / f"{step}.json"
        try:
            t = json.loads(path.read_text())
            rows.append({"step": step, "wall (s)": f"{float(t['wall_s']):.1f}", "CPU (s)": f"{float(t['cpu_s']):.1f}",
                         "finished (UTC)": str(t.get("finished", "")), "its files": _source(results, step)})
        except (OSError, ValueError, KeyError, TypeError):
            continue
    if not rows:
        return []
    return ["", "Time to answer, this run (`results/timing/`: steps two at a time where `make report` runs them so; "
            "the report and HTML steps come after this table; a step whose files are taken from the step store "
            "`results/store/steps` (keyed by its inputs and by all of the study's code but the report's) "
            "costs their verification only):", "", _table(pd.DataFrame(rows))]


def _share(span: dict, finite: bool = False) -> str:
    """The non-finite (or ``finite``) share of a run's samples, in percent: where the first exact zero pivot
    falls depends on rounding, so the count is a number of a chaotic computation, compared by order of
    magnitude (delta-study stale compares integers exactly)."""
    count = span["finite"] if finite else span["n"] - span["finite"]
    return f"{100.0 * count / span['n']:.1f} % of its {span['n']} samples"


def write_reproducibility(metrics: pd.DataFrame, report: Path) -> Path:
    """``report.reproducibility.json`` beside ``report``: the labels (as the report prints them, and as
    choices ``pipeline:key=value,...``) of the variants whose spec declares every metric chaotic
    (``study.pipelines.spec.CHAOTIC``); ``delta-study stale`` compares their numbers by order of magnitude,
    within the largest ``decades`` they declare."""
    from study.experiments.cases import row_variant, variant_columns
    from study.pipelines.spec import CHAOTIC

    from study.experiments.design import PAPER_PATH_CHOICES

    labels, decades = [], 1.0
    v_cols = variant_columns(metrics.columns)
    # the sweep's variants and those run on the paper's path only (its table and Figure 3)
    choices = [(row["pipeline"], row_variant(row, v_cols))
               for _, row in metrics.drop_duplicates(["pipeline", *v_cols]).iterrows()]
    choices += [(c.name, dict(c.overrides)) for c in map(PipelineChoice.parse, PAPER_PATH_CHOICES)]
    for name, given in choices:
        spec = get_spec(name)
        variant = spec.resolve(given)
        tolerances = spec.tolerances(variant)
        if tolerances and all(t.kind == CHAOTIC for t in tolerances.values()):
            changed = {k: v for k, v in variant.items() if v != spec.defaults().get(k)}
            labels += [spec.short_label(variant), f"{spec.name}:" + ",".join(f"{k}={v}" for k, v in sorted(changed.items())),
                       ",".join(f"{k}={v}" for k, v in sorted(changed.items()))]
            decades = max([decades, *(t.decades for t in tolerances.values())])
    target = Path(report).with_name(Path(report).stem + ".reproducibility.json")
    with atomic_path(target) as tmp:
        tmp.write_text(json.dumps({"chaotic_labels": sorted(set(labels), key=lambda s: (-len(s), s)),
                                   "decades": decades,
                                   "why": "numbers of computations their pipeline's spec declares chaotic "
                                          "reproduce only in order of magnitude (delta-study stale)"}, indent=2) + "\n")
    return target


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
        lines += [f"![{name}](figures/{png})", "", info["caption"], "", *table_markdown(info.get("table")),
                  *info.get("paragraph", [])]
    return lines
