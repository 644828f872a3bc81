"""The one place a pipeline meets the reference (study.experiments.compare): the metrics it gives are the
deviations from the closed form, the failures it records are one line, and its tables keep their columns."""

import numpy as np
import pytest

from study.delta.kinematics import arm_rates, inverse_kinematics
from study.delta.trajectory import PathSpec, straight_line
from study.errors import UnreachableError, VariantError
from study.experiments.compare import FAILED, RUN_COLUMNS, compare, failure_message, reference_run
from study.experiments.metrics import METRIC_COLUMNS


@pytest.fixture(scope="module")
def short_line(robot):
    return straight_line(robot, duration=0.02)


def test_metrics_are_the_deviation_from_the_closed_form(robot, short_line):
    """max |omega - omega_ref| per chain against the closed-form rates computed here, independently of the
    loop-closure pipeline; equal to roundoff (1e-12 rad/s: both are the same closed form on one path)."""
    comparison = compare(robot, short_line, "simplified")
    assert not comparison.failed and comparison.status == comparison.result.status
    theta_ref = inverse_kinematics(robot, short_line.position)
    omega_ref = arm_rates(robot, short_line.position, theta_ref, short_line.velocity)
    expected = np.max(np.abs(comparison.result.omega - omega_ref), axis=0)
    np.testing.assert_allclose(comparison.metrics.max_abs_omega_error, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(comparison.metrics.peak_omega, np.max(np.abs(omega_ref), axis=0), rtol=1e-12)
    samples = comparison.samples()
    np.testing.assert_allclose(samples.theta_ref.to_numpy(), theta_ref.reshape(-1), rtol=0, atol=1e-12)


def test_a_shared_reference_gives_the_same_metrics(robot, short_line):
    reference = reference_run(robot, short_line)
    shared = compare(robot, short_line, "simplified", {"solver": "lu"}, reference=reference)
    own = compare(robot, short_line, "simplified", {"solver": "lu"})
    np.testing.assert_array_equal(shared.metrics.max_abs_theta_error, own.metrics.max_abs_theta_error)
    assert shared.reference is reference


def test_metric_rows_carry_the_labels_and_the_run(robot, short_line):
    rows = compare(robot, short_line, "loop-closure").metric_rows({"case": "x"})
    assert list(rows.columns) == ["case", "chain", *METRIC_COLUMNS, *RUN_COLUMNS]
    assert list(rows.chain) == [1, 2, 3] and set(rows.case) == {"x"}
    # the reference against itself: every error exactly zero
    assert (rows.max_abs_theta_error == 0).all() and (rows.max_abs_omega_error == 0).all()


def test_an_unreachable_path_is_recorded_in_one_line(robot):
    far = PathSpec(start=(5.0, 0.0, -1.0), duration=0.01)  # 5 m off axis: beyond any arm of the library
    comparison = compare(robot, far, "simplified")
    assert comparison.failed and comparison.status == FAILED
    assert isinstance(comparison.error, UnreachableError)
    assert comparison.message and "\n" not in comparison.message
    rows = comparison.metric_rows({"case": "far"})
    assert len(rows) == 3 and (rows.status == FAILED).all() and rows.max_abs_omega_error.isna().all()
    with pytest.raises(UnreachableError):
        compare(robot, far, "simplified", record=False)


def test_a_bad_variant_is_recorded(robot, short_line):
    comparison = compare(robot, short_line, "simplified", {"solver": "nonsense"})
    assert isinstance(comparison.error, VariantError) and "nonsense" in comparison.message


def test_failure_message_names_an_unexpected_class():
    assert failure_message(VariantError("unknown value\nsecond line")) == "unknown value"
    assert failure_message(ZeroDivisionError("division by zero")) == "ZeroDivisionError: division by zero"
    assert failure_message(RuntimeError()) == "RuntimeError: RuntimeError"
