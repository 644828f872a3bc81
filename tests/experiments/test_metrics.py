"""Per-chain metrics against hand-made results with known errors."""

import numpy as np
import pytest

from study.experiments.metrics import chain_metrics
from study.pipelines.result import PipelineResult


def make(theta, omega, residual=None, platform=None, extra=None):
    n = len(theta)
    return PipelineResult("x", {}, np.arange(n) * 1e-3, np.asarray(theta, float), np.asarray(omega, float),
                          np.zeros((n, 3)) if platform is None else np.asarray(platform, float),
                          np.zeros(n) if residual is None else np.asarray(residual, float), extra=extra or {})


def test_known_errors_per_chain():
    reference = make(np.zeros((4, 3)), [[1.0, -2.0, 4.0]] * 4)
    omega = np.array([[1.0, -2.0, 4.0]] * 4)
    omega[:, 0] += [0.0, 0.3, -0.4, 0.0]  # chain 1: max 0.4, rms sqrt((0.09 + 0.16) / 4) = 0.25
    theta = np.zeros((4, 3))
    theta[2, 2] = -1e-3
    platform = np.zeros((4, 3))
    platform[1] = [3e-4, 4e-4, 0.0]  # |dP| = 5e-4 m
    frame = chain_metrics(make(theta, omega, residual=[0, 1e-9, 2e-9, 0], platform=platform,
                               extra={"platform_angles": np.array([[0, 0, 0], [0, -0.02, 0.01]] * 2)}), reference)
    assert list(frame.chain) == [1, 2, 3]
    assert frame.max_abs_omega_error.tolist() == pytest.approx([0.4, 0.0, 0.0])
    assert frame.rms_omega_error.tolist() == pytest.approx([0.25, 0.0, 0.0])
    assert frame.rel_max_omega_error.tolist() == pytest.approx([0.4, 0.0, 0.0])
    assert frame.peak_omega.tolist() == [1.0, 2.0, 4.0]
    assert frame.max_abs_theta_error.tolist() == pytest.approx([0.0, 0.0, 1e-3])
    assert frame.max_platform_error.iloc[0] == pytest.approx(5e-4)
    assert frame.max_platform_angle.iloc[0] == pytest.approx(0.02)
    assert frame.max_residual.iloc[0] == pytest.approx(2e-9)


def test_a_sample_not_computed_is_not_zero_error():
    reference = make(np.zeros((3, 3)), np.ones((3, 3)))
    omega = np.ones((3, 3))
    omega[1, 1] = np.nan
    frame = chain_metrics(make(np.zeros((3, 3)), omega, residual=[0.0, np.nan, 0.0]), reference)
    assert np.isnan(frame.max_abs_omega_error.iloc[1]) and frame.max_abs_omega_error.iloc[0] == 0.0
    assert np.isnan(frame.max_residual.iloc[0])
    assert np.isnan(frame.max_platform_angle.iloc[0])  # no orientation reported: unknown, not zero


def test_different_sample_times_are_refused():
    a = make(np.zeros((3, 3)), np.ones((3, 3)))
    b = make(np.zeros((4, 3)), np.ones((4, 3)))
    with pytest.raises(ValueError):
        chain_metrics(a, b)
