"""The design and control study (``delta-study design``: study.experiments.design_study) on a small grid: its
tables against direct calls and closed forms, the loop's own accuracy, the report's answer lines and
section quoting the tables, its figures, and bad input in one line with no file."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from study.cli import main
from study.delta.dynamics import reference_torques
from study.delta.kinematics import arm_accelerations, arm_rates, inverse_kinematics
from study.delta.library import load
from study.delta.trajectory import PathSpec
from study.errors import ParameterError, StudyError, VariantError
from study.experiments import control, sizing
from study.experiments.design_study import MASSES_OFF, MASSES_RIGHT, DesignData, DesignOptions, error_ranges
from study.paths import ResultsDir

#: The first 0.1 s of the paper's path (0.8 m/s along a line; the session's small design study, tests/conftest.py):
#: its gentle arm jerk makes the exact loop's hold error tiny (2.4e-8 m measured), so that the loop itself can be
#: tested below a micrometre; a fifth of the cycle's cost.
PATH = PathSpec(duration=0.1)
TRACKED = ("reference", "simplified:rod_mass=ignored", "none")


@pytest.fixture(scope="module")
def small(design_results):
    """results/ holding the design study on one robot, one factor, one payload, three controller models, both
    plants (Pinocchio with the masses off only): the session's ``design_results`` (tests/conftest.py), which
    the figures' small results share (about 12 s, made once)."""
    results, options = design_results
    assert options.tracking_models == TRACKED and options.path == PATH and options.plants[0] == "reference"
    return results, DesignData.load(results), options


def _first_plant(tracking: pd.DataFrame) -> pd.DataFrame:
    """The reference plant's rows of the tracking table, indexed by model and mass case."""
    return tracking[tracking.plant == "reference"].set_index(["model", "masses"])


@pytest.fixture(scope="module")
def robot_d3s():
    return load("d3s800")


def _closed_form_torques(robot, trajectory):
    P, V, A = trajectory.position, trajectory.velocity, trajectory.acceleration
    theta = inverse_kinematics(robot, P)
    omega = arm_rates(robot, P, theta, V)
    alpha = arm_accelerations(robot, P, theta, omega, V, A)
    return reference_torques(robot, P, V, A, theta, omega, alpha).tau, omega


def test_sizing_of_the_reference_is_the_closed_form(small, robot_d3s):
    # The reference row is loop-closure's torques; recomputed here straight from the closed-form kinematics
    # and virtual power: the same arithmetic, so equal to roundoff (1e-12 of the peak)
    _, data, options = small
    tau, omega = _closed_form_torques(robot_d3s, options.path.trajectory(robot_d3s))
    ref = data.sizing[(data.sizing.robot == "d3s800") & (data.sizing.model == "reference")].sort_values("chain")
    k = np.argmax(np.abs(tau), axis=0)
    peak = tau[k, np.arange(3)]
    assert np.allclose(ref.peak_tau, peak, rtol=1e-12, atol=0)
    assert np.allclose(ref.rms_tau, np.sqrt(np.mean(tau**2, axis=0)), rtol=1e-12, atol=0)
    assert np.allclose(ref.peak_speed, np.max(np.abs(omega), axis=0), rtol=1e-12, atol=0)
    # the simplified model with the rods lumped is the same mass model in another formulation (66 absolute
    # coordinates, multipliers): every error within 1e-9 (its stated torque accuracy 1e-6 of peak; ~1e-12 measured)
    lumped = data.sizing[data.sizing.model == "simplified:rod_mass=lumped"]
    assert np.max(np.abs(lumped[["peak_tau_error", "rms_tau_error", "peak_power_error"]].to_numpy())) < 1e-9


def test_sensitivity_rows_are_direct_calls(small, robot_d3s):
    _, data, options = small
    sens = data.sensitivity
    trajectory = options.path.trajectory(robot_d3s)
    # the nominal rows are the sizing table's (the same demands on the same robot, deterministic)
    nominal = sens[sens.varied == "nominal"].reset_index(drop=True)
    columns = ["model", "chain", "peak_tau", "rms_tau", "peak_tau_error", "rms_tau_error"]
    pd.testing.assert_frame_equal(nominal[columns], data.sizing[columns], check_exact=True)
    # the doubled forearms: demands of a robot file with forearm_mass x2, called directly
    doubled = replace(robot_d3s, inertia=replace(robot_d3s.inertia, forearm_mass=2 * robot_d3s.inertia.forearm_mass))
    direct = sizing.demands(doubled, options.path.trajectory(doubled))
    rows = sens[(sens.varied == "forearm_mass") & (sens.factor == 2.0)].reset_index(drop=True)
    assert np.array_equal(rows.peak_tau_error.to_numpy(), direct.peak_tau_error.to_numpy())
    # the payload row carries the rated payload, masses at 1x
    payload = sens[sens.varied == "payload"]
    assert set(payload.payload) == {sizing.RATED_PAYLOAD["d3s800"]} and set(payload.factor) == {1.0}
    # the tracked model's error at the nominal masses is the loop's own result (deterministic: equal)
    tracked = sens[(sens.varied == "nominal") & (sens.model == "lumped-mass:split=half")].max_tracking_error
    result = control.simulate(robot_d3s, trajectory, "lumped-mass:split=half")
    assert set(tracked) == {result.summary()["max_position_error"]}
    # ignoring the rods' mass under-estimates every torque (a mass missing at every point of the path)
    ignored = error_ranges(sens).set_index("model").loc["simplified:rod_mass=ignored"]
    assert ignored.peak_tau_error_max < 0 and ignored.peak_side == "under"


def test_tracking_table(small, robot_d3s):
    _, data, options = small
    t = _first_plant(data.tracking)
    assert (data.tracking.status == "ok").all(), data.tracking.message.tolist()
    exact = t.loc[("reference", MASSES_RIGHT)]
    # exact model, exact plant, masses right: only the zero-order hold's error (2.4e-8 m measured on this
    # path); above 1e-6 m the loop itself would be wrong (a mismatch of model and plant)
    assert exact.max_position_error < 1e-6
    # every mass 20 % heavy in the controller: a force error of ~20 % of the inertial torques, far above the
    # hold's error (measured 1.2e-4 against 2.4e-8 m); bound 10x
    wrong = t.loc[("reference", MASSES_OFF)]
    assert wrong.max_position_error > 10 * exact.max_position_error
    # PD only (no model) is worse than computed torque with any model, masses right or off: measured 0.27 mm
    # against at most 0.027 mm with the masses right, 0.23 against at most 0.12 mm with them off; bound 1.5x
    # (the same to two digits on the whole 0.25 s line)
    for masses in (MASSES_RIGHT, MASSES_OFF):
        pd_only = t.loc[("none", masses)].max_position_error
        models = t.xs(masses, level="masses").drop(index="none").max_position_error
        assert pd_only > 1.5 * models.max()
    # a row is the loop's own run, called directly (deterministic: equal to the last bit)
    off = {key: 0.2 for key in control.MASS_KEYS}
    result = control.simulate(robot_d3s, options.path.trajectory(robot_d3s), "simplified:rod_mass=ignored",
                              model_error=off)
    row = t.loc[("simplified:rod_mass=ignored", MASSES_OFF)]
    assert row.max_position_error == result.summary()["max_position_error"]
    # on a line the pick/place point is the path's end
    assert row.pick_place_error == row.end_error_1 == result.segment_end_errors()[-1]


def test_a_second_plant_agrees(small):
    # Pinocchio's constrained dynamics as the plant, masses off only (the study's own cut): the same
    # controller must track as on the reference plant. Both plants promise their arm angles to 1e-9 rad
    # against tracking errors of ~1e-4 rad, so the two agree to 1e-4 relative at least (1e-10 measured)
    _, data, _ = small
    t = data.tracking[data.tracking.model == "reference"]
    assert t[["plant", "masses"]].values.tolist() == [["reference", MASSES_RIGHT], ["reference", MASSES_OFF],
                                                      ["pinocchio", MASSES_OFF]]
    ref, pin = t.max_position_error.iloc[1], t.max_position_error.iloc[2]
    assert abs(pin / ref - 1.0) < 1e-4 and (t.status == "ok").all()
    # every controller model, not only the exact one: the same agreement with the masses off
    off = data.tracking[data.tracking.masses == MASSES_OFF].pivot(index="model", columns="plant",
                                                                   values="max_position_error")
    assert (abs(off.pinocchio / off.reference - 1.0) < 1e-4).all()


def test_manifest(small):
    results, data, options = small
    m = data.manifest
    from study.pipelines import study_packages
    assert m["kind"] == "design" and {"date", "git_commit", "packages"} <= set(m["provenance"])
    assert set(study_packages()) <= set(m["provenance"]["packages"])
    assert m["choices"]["factors"] == [2.0] and m["choices"]["tracking_models"] == list(TRACKED)
    # the reference plant with the masses right and off, Pinocchio with the masses off only
    assert m["files"]["tracking.csv"]["rows"] == len(data.tracking) == (2 + 1) * len(TRACKED)
    assert set(m["cpu_seconds"]) == {"sizing", "sensitivity", "tracking"}


def test_a_tampered_table_is_refused(small, tmp_path):
    import shutil
    results, _, _ = small
    copy = tmp_path / "results"
    shutil.copytree(results, copy)
    path = ResultsDir(copy).design.tracking
    path.write_text(path.read_text().replace("ok", "ok ", 1))
    with pytest.raises(StudyError, match="SHA-256"):
        DesignData.load(copy)


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)]


def test_answer_lines_quote_the_tables(small):
    from study.report import design_section
    results, data, _ = small
    lines = design_section.answer(results)
    assert len(lines) == 2
    sizing_line, control_line = lines
    # the actuator line: the range of the rods-ignored model over the sweep, from the table itself
    s = data.sensitivity[data.sensitivity.model == "simplified:rod_mass=ignored"]
    lo, hi = 100 * s.peak_tau_error.min(), 100 * s.peak_tau_error.max()
    assert f"peak torque by {lo:+.3g} to {hi:+.3g} %" in sizing_line
    assert "`simplified rod_mass=ignored` misstates" in sizing_line and "not conservative" in sizing_line
    # the control line: the simplified model with masses off, and the exact model, in mm from the table
    # (the first plant's, the reference)
    t = _first_plant(data.tracking)
    for model in ("simplified:rod_mass=ignored", "reference"):
        assert f"{1e3 * t.loc[(model, MASSES_OFF)].max_position_error:.3g} mm" in control_line
    assert f"{1e3 * t.loc[('reference', MASSES_OFF)].pick_place_error:.3g} mm" in control_line
    assert "+20 %" in control_line


def test_section(small):
    from study.report import design_section
    results, _, _ = small
    lines = design_section.section(results, {"fig15_mass_sensitivity": {"paths": []},
                                             "fig16_tracking": {"missing": "no data"}})
    text = "\n".join(lines)
    assert lines[0] == "### Design and control"
    assert "`fig15_mass_sensitivity`" in text and "`fig16_tracking`, not drawn: no data" in text
    assert "assumed by the study" in text and "| robot | model | peak τ (N m)" in text


def test_missing_results(tmp_path):
    from study.report import design_section
    assert design_section.answer(tmp_path) == []
    assert "Not run" in "\n".join(design_section.section(tmp_path, {}))


def test_figures(small, written_report):
    """Figures 15 and 16 as the session's report drew them (tests/conftest.py: its small study holds a copy of
    this design study)."""
    folder, made, _ = written_report
    results, data, _ = small
    drawn = {}
    for name in ("fig15_mass_sensitivity", "fig16_tracking"):
        module, drawn[name] = made[name]
        assert (folder / "figures" / f"{name}.png").stat().st_size > 0
        text = module.caption(drawn[name])
        assert text.startswith("**Figure") and len(text.split()) <= 60
        assert isinstance(drawn[name]["table"], pd.DataFrame) and len(drawn[name]["table"]) > 0
        assert module.table(drawn[name]) == drawn[name]["table"].to_dict("records")
    # Figure 16's table: the reference plant's numbers, in mm
    made = drawn["fig16_tracking"]
    row = made["table"].set_index("model").loc["none (PD only)"]
    t = _first_plant(data.tracking)
    assert math.isclose(row["max, masses right (mm)"], 1e3 * t.loc[("none", MASSES_RIGHT)].max_position_error)


@pytest.mark.parametrize("given, error", [
    ({"tracking_models": ("magic",)}, VariantError), ({"tracking_models": ("simplified:rod_mass=maybe",)}, VariantError),
    ({"sizing_models": ("reference", "magic")}, VariantError), ({"factors": (-0.5,)}, ParameterError),
    ({"factors": (float("nan"),)}, ParameterError), ({"payload_fractions": (0.0,)}, ParameterError),
    ({"plants": ("mujoco-x",)}, VariantError), ({"mass_error": -1.0}, ParameterError),
    ({"robots": ("no_such_robot",)}, StudyError), ({"tracking_models": ("none",)}, ParameterError),
    ({"sensitivity_tracking": {"d3s800": ("none",)}}, ParameterError),
    ({"plant_masses": {"pinocchio": ("heavy",)}}, ParameterError), ({"plants": ("pinocchio", "reference")}, ParameterError),
])
def test_bad_options_one_line(given, error):
    with pytest.raises(error) as info:
        DesignOptions(**given)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("flags", [["--factors=-0.5"], ["--factors", "x"], ["--tracking-model", "magic"],
                                   ["--payload-fractions=-1"], ["--jobs", "0"]])
def test_cli_bad_input_is_one_line_and_no_file(tmp_path, capsys, flags):
    out = tmp_path / "design"
    code = main(["design", "--out", str(out), *flags])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and "\n" not in err, err
    assert not out.exists()
