"""The report's design and control answer: two lines for the top of "The answer in brief" (actuator selection,
computed-torque control) and the subsection "Design and control" of "Beyond the paper", every number from
``results/design`` (``delta-study design``: ``study.experiments.design_study``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from study.experiments.design import STATED_MODEL
from study.experiments.design_study import (EXACT_REL, MASSES_OFF, MASSES_RIGHT, DesignData, display,
                                            error_ranges, side)
from study.experiments.step_store import computed_date, taken_note
from study.paths import ResultsDir

#: The figures of the section, by module name.
FIGURE_NAMES = ("fig15_mass_sensitivity", "fig16_tracking")
#: What a side of the signed torque errors means for a motor chosen with the model.
SIDE_WORDS = {"exact": "exact", "over": "conservative", "under": "not conservative",
              "both": "not always conservative (the sign changes with the masses and the chains)"}


def _load(results: Path) -> DesignData | None:
    try:
        return DesignData.load(results)
    except FileNotFoundError:
        return None


def _pct(lo: float, hi: float) -> str:
    if side(lo, hi) == "exact":
        return f"0 (within {100 * EXACT_REL:g} %)"
    return f"{100 * lo:+.3g} to {100 * hi:+.3g} %"


def _mm(x: float) -> str:
    return f"{1e3 * x:.3g} mm"


def _verdict(sides: list[str]) -> str:
    """One word for a model from the sides of its peak and RMS errors on every robot."""
    if all(s == "exact" for s in sides):
        return SIDE_WORDS["exact"]
    if "under" in sides:
        return SIDE_WORDS["under"]
    if "both" in sides:
        return SIDE_WORDS["both"]
    return SIDE_WORDS["over"]


def _sweep_words(d: DesignData) -> str:
    c = d.manifest["choices"]
    factors = sorted({1.0, *c["factors"]})
    payloads = sorted({0.0, *c["payload_fractions"]})
    return (f"each mass of [inertia] at {', '.join(f'{f:g}x' for f in factors)} and the payload at "
            f"{', '.join(f'{p:g}' for p in payloads)} of the rated one, on {', '.join(c['robots'])}")


def answer(results: Path) -> list[str]:
    """Two markdown lines for the top of "The answer in brief" (none when ``results/design`` is missing)."""
    d = _load(results)
    if d is None:
        return []
    c = d.manifest["choices"]
    duration = c["path"]["duration"]
    ranges = error_ranges(d.sensitivity)
    parts = []
    for model, group in ranges.groupby("model", sort=False):
        exact = [r.robot for r in group.itertuples() if r.peak_side == r.rms_side == "exact"]
        wrong = [r for r in group.itertuples() if r.robot not in exact]
        verdict = _verdict([*group["peak_side"], *group["rms_side"]])
        if not wrong:
            parts.append(f"`{display(model)}` states the peak and RMS torques to within {100 * EXACT_REL:g} % on {', '.join(exact)}: {verdict}")
            continue
        text = "; ".join(f"the peak torque by {_pct(r.peak_tau_error_min, r.peak_tau_error_max)}, RMS by "
                         f"{_pct(r.rms_tau_error_min, r.rms_tau_error_max)} on {r.robot}" for r in wrong)
        if exact:
            text += f" (exact on {', '.join(exact)})"
        parts.append(f"`{display(model)}` misstates {text}: {verdict}")
    sizing_line = (f"- **Actuator selection:** over the {duration:g} s pick-and-place cycle and the mass sweep "
                   f"({_sweep_words(d)}), " + "; ".join(parts) + ". Signed errors against the exact model (virtual "
                   "power on the closed form); they hold for rigid links and frictionless joints, within the "
                   f"swept masses around the nominal ones ({_assumed_words(_masses_frame(d))}).")

    t = d.tracking
    first = c["plants"][0]
    ref = t[t["plant"] == first].set_index(["model", "masses"])
    exact_off = ref.loc[("reference", MASSES_OFF)]
    exact_right = ref.loc[("reference", MASSES_RIGHT)]
    loop = c["loop"]
    models = [m for m in dict.fromkeys(t["model"]) if m != "reference"]
    stated = [m for m in models if m.split(":")[0] == STATED_MODEL]
    lead = stated[0] if stated else (models[0] if models else "reference")
    rest = [m for m in models if m != lead]
    lead_off = ref.loc[(lead, MASSES_OFF)]
    others = "; ".join(f"`{display(m)}` {_mm(ref.loc[(m, MASSES_OFF), 'max_position_error'])} "
                       f"({_mm(ref.loc[(m, MASSES_OFF), 'pick_place_error'])})" for m in rest)
    plants = _plant_agreement(t, first)
    closer = [m for m, under in _closer_than_exact(d) if under]
    if closer:
        others += (f" ({', '.join(f'`{display(m)}`' for m in closer)} below the exact model only because its "
                   "under-estimated torques offset part of the error of the masses)")
    control_line = (f"- **Control:** computed-torque control with `{display(lead)}` tracks the {duration:g} s cycle of the "
                    f"{c['tracking_robot']} to {_mm(lead_off.max_position_error)} max, "
                    f"{_mm(lead_off.pick_place_error)} at the pick and place points, against "
                    f"{_mm(exact_off.max_position_error)} ({_mm(exact_off.pick_place_error)}) with the exact model, "
                    f"with every mass of [inertia] off by {100 * c['mass_error']:+g} % in the controller; "
                    f"max (pick and place) with the other models: {others or 'none run'}. With the masses right the exact "
                    f"model tracks to {_mm(exact_right.max_position_error)} ({_mm(exact_right.pick_place_error)}), the "
                    f"zero-order hold's own error at {loop['rate']:g} Hz. It holds at {loop['bandwidth']:g} Hz "
                    f"bandwidth and damping {loop['damping']:g}, with the arm angles and rates measured exactly, "
                    f"no torque limit, rigid links{plants}.")
    return [sizing_line, control_line]


def _plant_agreement(t: pd.DataFrame, first: str) -> str:
    """', on both plants (...)' when another plant ran: the largest relative difference of max |P - P_d|."""
    ref = t[t["plant"] == first].set_index(["model", "masses"])["max_position_error"]
    others = t[t["plant"] != first]
    if others.empty:
        return f" (on the {first} plant)"
    diff = max(abs(r.max_position_error / ref.loc[(r.model, r.masses)] - 1.0) for r in others.itertuples())
    names = " and ".join(dict.fromkeys(t["plant"]))
    return f", on the {names} plants alike (max errors within {diff:.1e} of each other)"


def _table(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def _chains(values) -> str:
    return " / ".join(f"{v:.4g}" for v in values)


def _sizing_frame(sizing: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (robot, model), g in sizing.groupby(["robot", "model"], sort=False):
        g = g.sort_values("chain")
        rows.append({"robot": robot, "model": display(model), "peak τ (N m)": _chains(g.peak_tau),
                     "peak error (%)": _chains(100 * g.peak_tau_error), "RMS τ (N m)": _chains(g.rms_tau),
                     "RMS error (%)": _chains(100 * g.rms_tau_error),
                     "peak speed (rad/s)": _chains(g.peak_speed), "peak power (W)": _chains(g.peak_power),
                     "power error (%)": _chains(100 * g.peak_power_error)})
    return pd.DataFrame(rows)


def _ranges_frame(d: DesignData) -> pd.DataFrame:
    ranges = error_ranges(d.sensitivity)
    return pd.DataFrame({
        "robot": ranges["robot"], "model": [display(m) for m in ranges["model"]],
        "peak error": [_pct(a, b) for a, b in zip(ranges.peak_tau_error_min, ranges.peak_tau_error_max)],
        "RMS error": [_pct(a, b) for a, b in zip(ranges.rms_tau_error_min, ranges.rms_tau_error_max)],
        "for a motor": [_verdict([p, r]) for p, r in zip(ranges.peak_side, ranges.rms_side)],
        "tracking max, masses right": [f"{_mm(a)} to {_mm(b)}" if np.isfinite(a) else "not run"
                                       for a, b in zip(ranges.max_tracking_error_min, ranges.max_tracking_error_max)]})


def _tracking_frame(d: DesignData) -> pd.DataFrame:
    t = d.tracking
    first = d.manifest["choices"]["plants"][0]
    ref = t[t["plant"] == first]
    other = t[t["plant"] != first].set_index(["model", "masses"])
    rows = []
    for r in ref.itertuples():
        row = {"model": display(r.model), "controller's masses": "right" if r.masses == MASSES_RIGHT else
               f"{100 * r.mass_error:+g} %", "max": _mm(r.max_position_error), "RMS": _mm(r.rms_position_error),
               "pick and place": _mm(r.pick_place_error), "max arm angle (mrad)": f"{1e3 * r.max_angle_error:.3g}",
               "peak τ (N m)": f"{r.peak_tau:.4g}"}
        o = other.loc[[(r.model, r.masses)]] if (r.model, r.masses) in other.index else other.iloc[:0]
        if len(other):
            row["other plants: max rel. difference"] = (
                f"{float(np.max(np.abs(o.max_position_error / r.max_position_error - 1))):.1e}" if len(o) else "not run")
        row["status"] = ", ".join(sorted({r.status, *o.status}))
        rows.append(row)
    return pd.DataFrame(rows)


def _closer_than_exact(d: DesignData) -> list[tuple[str, bool]]:
    """(model, under) for each model that tracks closer than the exact model with the masses off; under:
    its sizing torques are under-estimated on every chain of the tracking robot (its own error then offsets
    part of the controller's heavier masses)."""
    c = d.manifest["choices"]
    t = d.tracking[d.tracking["plant"] == c["plants"][0]].set_index(["model", "masses"])
    if ("reference", MASSES_OFF) not in t.index:
        return []
    exact = t.loc[("reference", MASSES_OFF), "max_position_error"]
    sized = d.sizing[d.sizing["robot"] == c["tracking_robot"]].groupby("model")["peak_tau_error"].max()
    return [(model, bool(model in sized.index and sized[model] < 0)) for (model, masses), row in t.iterrows()
            if masses == MASSES_OFF and model != "reference" and row.max_position_error < exact]


def _cancellation_lines(d: DesignData) -> list[str]:
    """A model that tracks closer than the exact model with the masses off, said for what it is."""
    c = d.manifest["choices"]
    t = d.tracking[d.tracking["plant"] == c["plants"][0]].set_index(["model", "masses"])
    exact = t.loc[("reference", MASSES_OFF), "max_position_error"] if ("reference", MASSES_OFF) in t.index else None
    lines = []
    for model, under in _closer_than_exact(d):
        why = (" Its torques are under-estimated (the sizing table), which offsets part of the controller's "
               f"{100 * c['mass_error']:+g} %: two errors cancelling, not an accuracy of the model." if under else "")
        lines += [f"With the masses off, `{display(model)}` tracks closer than the exact model "
                  f"({_mm(t.loc[(model, MASSES_OFF), 'max_position_error'])} against {_mm(exact)}).{why}", ""]
    return lines


def _masses_frame(d: DesignData) -> pd.DataFrame:
    from study.experiments.control import MASS_KEYS
    rows = []
    for name, robot in d.manifest["robots"].items():
        inertia = robot["inertia"]
        source = str(inertia.get("source", ""))
        rows.append({"robot": name, **{k: f"{inertia[k]:g}" for k in MASS_KEYS},
                     "rated payload (kg)": f"{d.manifest['rated_payload'].get(name, float('nan')):g}",
                     "masses": "assumed by the study" if "assumed" in source.lower() else "from its data set"})
    return pd.DataFrame(rows)


def _figure_words(figures: dict, name: str) -> str:
    """A figure by its name, or why it is not drawn."""
    info = figures.get(name)
    if info is None:
        return f"`{name}`, not drawn"
    if "missing" in info:
        return f"`{name}`, not drawn: {info['missing']}"
    return f"`{name}`"


def _assumed_words(masses: pd.DataFrame) -> str:
    return "; ".join(f"{r.robot}: {r.masses}" for r in masses.itertuples())


def section(results: Path, figures: dict) -> list[str]:
    """Markdown lines of the subsection "Design and control" (a ``### `` heading first)."""
    d = _load(results)
    head = ["### Design and control", ""]
    if d is None:
        return [*head, "Not run: `results/design/` is missing (`delta-study design`).", ""]
    c = d.manifest["choices"]
    loop = c["loop"]
    cpu = d.manifest["cpu_seconds"]
    tracked = {robot: models for robot, models in c["sensitivity_tracking"].items() if models}
    ran = (f"`delta-study design` ran the {c['path']['duration']:g} s pick-and-place cycle "
           f"({c['path']['law']}, plan {c['path']['plan']:g} deg) through every torque model "
           f"({', '.join(f'`{display(m)}`' for m in c['sizing_models'])}) on {', '.join(c['robots'])}; the mass sweep "
           f"({_sweep_words(d)}, one mass at a time); and computed-torque control of the cycle on "
           f"{c['tracking_robot']} at {loop['bandwidth']:g} Hz bandwidth, damping {loop['damping']:g}, "
           f"{loop['rate']:g} Hz with a zero-order hold, each controller model "
           f"({', '.join(f'`{display(m)}`' for m in c['tracking_models'])}) on the {' and '.join(c['plants'])} plants, "
           f"its masses right and with every mass of [inertia] {100 * c['mass_error']:+g} % in the controller"
           + "".join(f" ({plant}: masses {' and '.join(cases)} only)" for plant, cases in c.get("plant_masses", {}).items()
                     if plant in c["plants"] and len(cases) < 2) + ". "
           f"Tracking over the mass sweep (controller on the plant's own masses): "
           + (", ".join(f"{', '.join(f'`{display(m)}`' for m in ms)} on {robot}" for robot, ms in tracked.items()) or "none")
           + ", cut to keep the step within a minute of CPU.")
    # its own line: a time, which the stale check leaves out (study.report.stale.TIMING)
    taken = taken_note(ResultsDir(Path(results)).design.root)
    when = (f" when it was computed ({computed_date(taken)[:10]}; this report took its tables "
            "from the step store)" if taken else "")
    cost = (f"The step took {sum(cpu.values()):.0f} CPU seconds (" + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
            + f"){when}.")
    masses = _masses_frame(d)
    lines = [*head, ran, "", cost, "",
             "Motor sizing over the cycle, per chain (1 / 2 / 3): signed peak torque, RMS torque, peak arm speed, "
             "peak power, and each model's signed error against the reference (positive: over-estimated, a motor "
             "chosen with it is conservative).", "", _table(_sizing_frame(d.sizing)), "",
             f"The torque errors over the mass sweep and the chains (figure {_figure_words(figures, FIGURE_NAMES[0])}):",
             "",
             _table(_ranges_frame(d)), "",
             f"Tracking of the cycle on {c['tracking_robot']}, |P - P_d| on the {c['plants'][0]} plant (the other "
             f"plants' max errors relative to it; figure {_figure_words(figures, FIGURE_NAMES[1])}):", "",
             _table(_tracking_frame(d)), "", *_cancellation_lines(d),
             f"The nominal masses (kg; arm_inertia kg m^2), as the robot files give them ({_assumed_words(masses)}; "
             "models/README.md traces each): the conclusions above are ranges over the sweep around them, not "
             "statements for one guess.", "", _table(masses), ""]
    not_ok = d.tracking[d.tracking["status"] != "ok"]
    if len(not_ok):
        lines += ["Runs whose status is not `ok`: " + "; ".join(
            f"{r.plant} / `{display(r.model)}` / masses {r.masses}: {r.status} ({r.message})" for r in not_ok.itertuples()), ""]
    return lines
