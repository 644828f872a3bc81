"""``run_design`` plans its work so that nothing runs twice and runs it in worker processes: its tables
must be the tables each function computes alone (``sizing_table``, ``sensitivity_table``,
``tracking_table``), exactly, for any ``jobs``; and the closed loop's reference plant, which integrates each
hold with the reference forward dynamics' own RK4 without the rest of ``forward.forward``, must give
``forward.forward``'s states."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from study.delta import forward as fwd
from study.delta.library import load
from study.delta.trajectory import PathSpec
from study.experiments import control
from study.experiments.design_study import (DesignOptions, run_design, sensitivity_table, sizing_table,
                                            tracking_table)

#: A 50 ms piece of the paper's line (50 controller ticks): every table, every kind of task (a sweep robot
#: with a tracked model, a tracking run shared with the sweep, tracking runs of their own), in seconds.
OPTIONS = DesignOptions(robots=("d3s800",), factors=(2.0,), payload_fractions=(1.0,),
                        sensitivity_tracking={"d3s800": ("lumped-mass:split=half",)},
                        tracking_models=("reference", "lumped-mass:split=half", "none"), plants=("reference",),
                        path=PathSpec(duration=0.05))


@pytest.fixture(scope="module")
def planned():
    return run_design(OPTIONS, jobs=1)


def test_planned_tables_are_the_tables_computed_alone(planned):
    # the same calls on the same inputs: equal to the last bit, no tolerance
    pd.testing.assert_frame_equal(planned.sizing, sizing_table(OPTIONS), check_exact=True)
    pd.testing.assert_frame_equal(planned.sensitivity, sensitivity_table(OPTIONS), check_exact=True)
    pd.testing.assert_frame_equal(planned.tracking, tracking_table(OPTIONS), check_exact=True)
    assert set(planned.cpu_seconds) == {"sizing", "sensitivity", "tracking"}


def test_tables_do_not_depend_on_jobs(planned):
    two = run_design(OPTIONS, jobs=2)
    for name in ("sizing", "sensitivity", "tracking"):
        pd.testing.assert_frame_equal(getattr(planned, name), getattr(two, name), check_exact=True)


def test_reference_plant_holds_are_forward_runs():
    robot = load("d3s800")
    theta0, omega0 = np.array([0.4, 0.5, 0.6]), np.array([1.0, -2.0, 0.5])
    plant = control._ReferencePlant(robot, control.ControlOptions(), theta0, omega0, None, None)
    tau, t_eval = np.array([3.0, -1.0, 2.0]), np.array([0.0, 0.0004, 0.001])
    theta, omega, P, error = plant.advance(tau, t_eval)
    run = fwd.forward(robot, lambda t: np.broadcast_to(tau, (len(t), 3)), (0.0, 0.001), theta0, omega0,
                      fwd.ForwardOptions(step=control.ControlOptions().plant_step), t_eval=t_eval)
    # the same RK4 on the same nodes and torques: the states and the step-halving estimate to the last bit
    assert np.array_equal(theta, run.theta) and np.array_equal(omega, run.omega)
    assert error == float(np.max(run.error_theta[-1]))
    # P from the compiled per-state kernel, forward's from the vectorised formula: the same closed form
    # evaluated in another order, so a few ulps of a coordinate of ~1 m (4 ulps = 4.4e-16 m)
    assert np.max(np.abs(P - run.P)) <= 4.4e-16
    # a state forward refuses (every arm at 2.5 rad: past the aligned arm-forearm pose) is refused alike
    from study.errors import UnreachableError
    with pytest.raises(UnreachableError) as forward_says:
        fwd.forward(robot, lambda t: np.zeros((len(t), 3)), (0.0, 0.001), np.full(3, 2.5), np.zeros(3), t_eval=t_eval)
    with pytest.raises(UnreachableError) as plant_says:
        control._ReferencePlant(robot, control.ControlOptions(), np.full(3, 2.5), np.zeros(3), None,
                                None).advance(np.zeros(3), t_eval)
    assert str(plant_says.value) == str(forward_says.value)
