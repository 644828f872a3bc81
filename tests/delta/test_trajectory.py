"""Trajectories and the workspace check."""

import math

import numpy as np
import pytest

from study.errors import ParameterError, UnreachableError
from study.delta.kinematics import check_reachable
from study.delta.trajectory import straight_line


def test_paper_path_samples_and_length(robot, paper_path):
    assert paper_path.n == 251
    assert paper_path.t[-1] == pytest.approx(0.25)
    assert np.linalg.norm(paper_path.position[-1] - paper_path.position[0]) == pytest.approx(0.20)
    assert np.allclose(paper_path.position[0], robot.home)
    # plan 45, elevation 45, upward: equal x and y rates, z rate = |v| sin 45
    v = paper_path.velocity[0]
    assert v == pytest.approx([0.4, 0.4, 0.8 * math.sqrt(0.5)])
    assert np.allclose(np.diff(paper_path.position, axis=0) / 1e-3, v)


def test_samples_include_both_ends():
    from study.delta.trajectory import sample_times
    t = sample_times(0.09, 0.03)  # 0.09 / 0.03 = 3 steps (2.9999999999999996 in floating point)
    assert np.allclose(t, [0, 0.03, 0.06, 0.09])


@pytest.mark.parametrize("kw", [{"dt": 0}, {"duration": -1}, {"speed": -0.1}, {"plan": float("nan")},
                                {"dt": 1.0, "duration": 0.1}])
def test_nonsense_path_parameters(robot, kw):
    with pytest.raises(ParameterError):
        straight_line(robot, **kw)


def test_unreachable_path_names_first_time_and_point(robot):
    path = straight_line(robot, elevation=math.radians(-80), duration=2.0)
    with pytest.raises(UnreachableError) as info:
        check_reachable(robot, path)
    message = str(info.value)
    assert "t = " in message and "P = (" in message and "chain" in message
    # the reported time is the first unreachable sample: the sample before it is reachable
    t_bad = float(message.split("t = ")[1].split(" s")[0])
    check_reachable(robot, straight_line(robot, elevation=math.radians(-80), duration=t_bad - 1e-3))


# ---- bounded, whole-step sampling ----

@pytest.mark.parametrize("duration, dt, words", [
    (0.5, 0.3, "whole number"),           # today's silent sampling past the duration
    (0.25, 1e-9, "limit"),                # 2.5e8 samples
    (0.25, 1e-300, "limit"),
    (1e308, 1e-3, "overflows"),
    (float("inf"), 1e-3, "positive"),
    (0.25, float("nan"), "positive"),
    (True, 1e-3, "positive"),             # a bool is not a duration
])
def test_sample_times_refuses_in_one_line(duration, dt, words):
    from study.delta.trajectory import sample_times
    with pytest.raises(ParameterError) as info:
        sample_times(duration, dt)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_sample_limit_is_stated_and_can_be_raised():
    from study.delta.trajectory import MAX_SAMPLES, sample_times
    n = MAX_SAMPLES + 10
    with pytest.raises(ParameterError):
        sample_times((n - 1) * 1e-3, 1e-3)
    assert len(sample_times((n - 1) * 1e-3, 1e-3, max_samples=n)) == n


def test_huge_speed_is_one_error_without_warnings(robot):
    # --speed 1e308 printed 10 RuntimeWarnings before its error; now one UnreachableError, no warning.
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for speed in (1e308, 1e200, 1e30):
            with pytest.raises(UnreachableError) as info:
                check_reachable(robot, straight_line(robot, speed=speed))
            assert "\n" not in str(info.value)


def test_overflowing_positions_are_refused(robot):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ParameterError, match="non-finite"):
            straight_line(robot, speed=1e308, duration=10.0, dt=0.01, start=(1e308, 0.0, 0.0))


def test_default_path_spec_is_the_paper_path_bit_for_bit(robot, paper_path):
    from study.delta.trajectory import PathSpec
    path = PathSpec().trajectory(robot)
    for name in ("t", "position", "velocity", "acceleration"):
        assert np.array_equal(getattr(path, name), getattr(paper_path, name))
