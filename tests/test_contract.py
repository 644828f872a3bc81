"""The contract every registered pipeline keeps (after PyBaMM's standard model tests: one set of checks run
over every model of the registry, so that a new pipeline is held to it by registering it).

On a few short paths (a straight line in the paper's direction and the pick-and-place cycle):
- ``status == "ok"`` promises the pipeline's stated accuracy (``PipelineSpec.stated_accuracy``): every bound
  it states holds against the closed-form loop closure, on every chain; on the short line the default
  variant must be ``ok`` (so that the promise is tested, not skipped); any other status comes with a
  one-line message;
- it returns the quantities its spec declares and its accuracy bounds, finite, of shape (n, 3), on the
  trajectory's times, and none its spec does not declare;
- a variant key or value it does not have is refused with a one-line VariantError naming it.
"""

import numpy as np
import pytest

from study.delta.trajectory import PathSpec
from study.errors import VariantError
from study.experiments.compare import compare
from study.pipelines import get_spec, pipeline_names, run_pipeline

#: A line in the paper's direction (21 samples at 1 ms) and the study's pick-and-place cycle (0.5 s, cycloidal
#: law, every 1 ms: the accelerations of a real pick, alpha and tau are exercised). Short enough that every
#: engine runs both in seconds.
PATHS = {"line": PathSpec(duration=0.02), "cycle": PathSpec(kind="cycle", law="cycloidal", plan=45.0, duration=0.5)}
#: Bound of the stated accuracy -> the per-chain metric it bounds.
BOUNDS = {"abs_theta": "max_abs_theta_error", "abs_omega": "max_abs_omega_error",
          "abs_alpha": "max_abs_alpha_error", "abs_tau": "max_abs_tau_error",
          "rel_omega": "rel_max_omega_error", "rel_alpha": "rel_max_alpha_error", "rel_tau": "rel_max_tau_error"}
QUANTITIES = ("theta", "omega", "alpha", "tau")


@pytest.fixture(scope="module")
def comparisons(robot):
    """Each pipeline's default against the reference on each path, run once for the module."""
    cache = {}

    def get(name, path):
        if (name, path) not in cache:
            cache[name, path] = compare(robot, PATHS[path], name, record=False)
        return cache[name, path]
    return get


@pytest.mark.parametrize("path", list(PATHS))
@pytest.mark.parametrize("name", pipeline_names())
def test_ok_means_the_stated_accuracy(comparisons, name, path):
    comparison = comparisons(name, path)
    result = comparison.result
    if path == "line":
        assert result.status == "ok", f"{name} on a short line: {result.status}: {result.message}"
    if result.status != "ok":
        assert result.message and "\n" not in result.message
        return
    accuracy = get_spec(name).stated_accuracy(result.variant)
    assert accuracy is not None, f"{name}'s default states no accuracy"
    stated = {bound: getattr(accuracy, bound) for bound in BOUNDS if getattr(accuracy, bound) is not None}
    assert stated
    for bound, value in stated.items():
        worst = comparison.metrics[BOUNDS[bound]].max()
        assert worst <= value, f"{name} on the {path}: {BOUNDS[bound]} {worst:.3g} > stated {bound} {value:g}"


@pytest.mark.parametrize("path", list(PATHS))
@pytest.mark.parametrize("name", pipeline_names())
def test_returns_the_declared_quantities(comparisons, robot, name, path):
    """theta and omega always; every quantity its stated accuracy bounds; never one its spec does not declare
    (a declared quantity a variant does not compute, e.g. MuJoCo's tau on its kinematic rig, is None)."""
    result = comparisons(name, path).result
    trajectory = PATHS[path].trajectory(robot)
    n = trajectory.n
    spec = get_spec(name)
    assert result.pipeline == name and result.variant == spec.defaults()
    np.testing.assert_array_equal(result.t, trajectory.t)
    accuracy = spec.stated_accuracy(result.variant)
    bounded = {q for q in QUANTITIES if accuracy is not None
               and any(getattr(accuracy, f"{kind}_{q}", None) is not None for kind in ("abs", "rel"))}
    required = {"theta", "omega"} | bounded
    assert required <= set(spec.quantities), f"{name} bounds a quantity its spec does not declare"
    for quantity in QUANTITIES:
        value = getattr(result, quantity)
        if quantity not in spec.quantities:
            assert value is None, f"{name} returns {quantity}, which its spec does not declare"
        elif quantity in required or value is not None:
            assert value is not None and value.shape == (n, 3), f"{name}: {quantity}"
            assert np.all(np.isfinite(value)), f"{name}: non-finite {quantity}"
    assert result.platform.shape == (n, 3) and result.residual.shape == (n,)
    assert np.all(np.isfinite(result.residual))


@pytest.mark.parametrize("name", pipeline_names())
def test_refuses_a_bad_variant_in_one_line(robot, name):
    line = PATHS["line"].trajectory(robot)
    with pytest.raises(VariantError) as info:
        run_pipeline(name, robot, line, {"no_such_key": "x"})
    assert "no_such_key" in str(info.value) and "\n" not in str(info.value)
    for key in get_spec(name).variants:
        with pytest.raises(VariantError) as info:
            run_pipeline(name, robot, line, {key: "no-such-value"})
        assert "no-such-value" in str(info.value) and "\n" not in str(info.value)
