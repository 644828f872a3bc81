"""Motion laws, the pick-and-place cycle and CSV paths, checked against independent references:
polynomial algebra, finite differences, integrals, and cubic splines' exactness on cubics."""

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from study.errors import ParameterError
from study.delta.trajectory import (REST_TO_REST_LAWS, PathSpec, from_csv, line, motion_law, peak_acceleration,
                              pick_and_place_cycle)

#: The laws' textbook polynomial coefficients (lowest power first), typed in from the formulas, not the code.
POLYNOMIALS = {"poly345": [0, 0, 0, 10, -15, 6], "poly4567": [0, 0, 0, 0, 35, -84, 70, -20]}


@pytest.mark.parametrize("law", sorted(POLYNOMIALS))
def test_polynomial_laws_match_their_coefficients(law):
    tau = np.linspace(0.0, 1.0, 1001)
    p = Polynomial(POLYNOMIALS[law])
    s, ds, dds = motion_law(law, tau)
    # Horner forms of the same polynomials: roundoff only (values O(1..10), ~20 operations).
    assert np.abs(s - p(tau)).max() < 1e-13
    assert np.abs(ds - p.deriv()(tau)).max() < 1e-12
    assert np.abs(dds - p.deriv(2)(tau)).max() < 1e-11


@pytest.mark.parametrize("law", REST_TO_REST_LAWS)
def test_laws_are_rest_to_rest_and_self_consistent(law):
    s, ds, dds = motion_law(law, np.array([0.0, 1.0]))
    assert s == pytest.approx([0.0, 1.0], abs=1e-15) and ds == pytest.approx([0.0, 0.0], abs=1e-12)
    # Derivatives against central differences of the profile itself, h = 1e-5: truncation h^2/6 times
    # |s'''| or |s''''| (< 1000 for these laws; poly4567's s'''' is 840 at the ends: < 1.7e-8), roundoff
    # 1e-16/h = 1e-11. Points away from the trapezoid's corners, where s'' jumps.
    tau = np.linspace(0.013, 0.987, 75)
    h = 1e-5
    sp, dsp, _ = motion_law(law, tau + h)
    sm, dsm, _ = motion_law(law, tau - h)
    _, ds0, dds0 = motion_law(law, tau)
    assert np.abs((sp - sm) / (2 * h) - ds0).max() < 2e-8
    assert np.abs((dsp - dsm) / (2 * h) - dds0).max() < 2e-8
    # The peak acceleration in closed form against a dense grid: the grid can only miss the peak by
    # |s'''| dtau^2 / 8-ish on a smooth law (dtau = 1e-6: < 1e-9).
    _, _, dense = motion_law(law, np.linspace(0.0, 1.0, 1_000_001))
    assert np.abs(dense).max() == pytest.approx(peak_acceleration(law), abs=1e-8)


def test_trapezoid_shape():
    f = 0.25
    tau = np.linspace(0.0, 1.0, 100_001)
    s, ds, dds = motion_law("trapezoid", tau, accel_fraction=f)
    assert ds.max() == pytest.approx(1.0 / (1.0 - f), rel=1e-12)  # cruise speed covers the rest
    accelerating = np.mean(dds > 0)
    assert accelerating == pytest.approx(f, abs=2e-5)
    with pytest.raises(ParameterError):
        motion_law("trapezoid", tau, accel_fraction=0.6)


@pytest.mark.parametrize("law", REST_TO_REST_LAWS)
def test_rest_to_rest_line_goes_its_distance(robot, law):
    plan, elevation, D, T = math.radians(117), math.radians(20), 0.2, 0.3
    path = line(robot, law, plan=plan, elevation=elevation, distance=D, duration=T, dt=1e-3)
    u = np.array([math.cos(elevation) * math.cos(plan), math.cos(elevation) * math.sin(plan), math.sin(elevation)])
    assert path.n == 301 and path.label["law"] == law
    assert np.allclose(path.position[-1] - robot.home, D * u, atol=1e-15)
    assert np.abs(path.velocity[[0, -1]]).max() < 1e-15
    # Trapezoidal rule of the velocity gives the displacement: error T^3/12 max|a| / n^2 ~ 1e-7 m
    # (the trapezoid law's jumps add O(dt^2 max|a|) = 1e-5 m at most).
    travelled = np.trapezoid(path.velocity, path.t, axis=0)
    assert np.allclose(travelled, D * u, atol=2e-5)
    assert np.allclose(np.trapezoid(path.acceleration, path.t, axis=0), 0.0, atol=1e-2)


def test_cycloidal_peak_speed_is_twice_the_mean(robot):
    path = line(robot, "cycloidal", distance=0.2, duration=0.25, dt=1e-3)
    # s' = 1 - cos(2 pi tau) peaks at 2, at tau = 1/2 (a sample: t = 0.125)
    assert np.linalg.norm(path.velocity, axis=1).max() == pytest.approx(2 * 0.2 / 0.25, rel=1e-12)


@pytest.mark.parametrize("law", REST_TO_REST_LAWS)
def test_pick_and_place_cycle(robot, law):
    plan, h, w, T = math.radians(60), 0.025, 0.305, 0.8
    path = pick_and_place_cycle(robot, law, plan=plan, height=h, width=w, duration=T, dt=1e-4)
    P = path.position - robot.home
    assert np.allclose(P[-1], 0.0, atol=1e-15) and np.abs(path.velocity[-1]).max() < 1e-12
    assert P[:, 2].max() == pytest.approx(h, abs=1e-12) and P[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    along = P[:, 0] * math.cos(plan) + P[:, 1] * math.sin(plan)
    assert along.max() == pytest.approx(w, abs=1e-12)
    assert np.allclose(P[:, 0] * math.sin(plan) - P[:, 1] * math.cos(plan), 0.0, atol=1e-15)
    # Every segment peaks at the same acceleration (the time split): measured on the samples of each
    # segment, each within the sampling's miss of its peak (|jerk| dt / 2 ~ 5e-3 of the peak here) of it.
    seg = np.array(path.label["segment_durations"])
    assert seg.sum() == pytest.approx(T, rel=1e-14)
    edges = np.concatenate([[0.0], np.cumsum(seg)])
    peak = path.label["peak_acceleration"]
    for k in range(6):
        inside = (path.t > edges[k]) & (path.t < edges[k + 1])
        measured = np.linalg.norm(path.acceleration[inside], axis=1).max()
        assert measured == pytest.approx(peak, rel=5e-3)
    # At rest at every corner: speed at the sample nearest each segment end is ~ peak * dt at most.
    corners = np.searchsorted(path.t, edges[1:-1])
    assert np.linalg.norm(path.velocity[corners], axis=1).max() < 2 * peak * 1e-4


def test_cycle_positions_match_its_velocities(robot):
    path = pick_and_place_cycle(robot, "poly345", plan=0.3, duration=1.0, dt=1e-4)
    dt = 1e-4
    # Central differences of the sampled positions: error dt^2/6 max|jerk|; the shortest segment (25 mm in
    # 91 ms) has jerk 60 D / T_k^3 = 2.0e3 m/s^3: 3.3e-6 m/s.
    fd = (path.position[2:] - path.position[:-2]) / (2 * dt)
    assert np.abs(fd - path.velocity[1:-1]).max() < 4e-6
    # Of the velocities: at a corner poly345's jerk jumps by 2 x 60 D / T_k^3 = 4.0e3 m/s^3 (acceleration
    # is continuous, zero), so there the error is up to dt |jump| / 4 = 0.1 m/s^2; inside a segment
    # dt^2/6 max|snap| (360 D / T_k^4 = 1.3e5 m/s^4: 2.2e-4 m/s^2).
    fd2 = (path.velocity[2:] - path.velocity[:-2]) / (2 * dt)
    error = np.linalg.norm(fd2 - path.acceleration[1:-1], axis=1)
    assert error.max() < 0.11
    edges = np.cumsum(path.label["segment_durations"])
    near_corner = np.min(np.abs(path.t[1:-1, None] - edges[None, :]), axis=1) < 1.5 * dt
    assert error[~near_corner].max() < 2.5e-4


@pytest.mark.parametrize("spec, words", [
    (PathSpec(law="cycloidal", distance=-0.1), "distance"),
    (PathSpec(law="cycloidal", distance=0.0), "distance"),
    (PathSpec(law="bang-bang"), "unknown motion law"),
    (PathSpec(kind="spiral"), "unknown path kind"),
    (PathSpec(kind="cycle"), "rest-to-rest"),
    (PathSpec(kind="cycle", law="cycloidal", cycle_width=-0.3), "cycle width"),
    (PathSpec(kind="csv"), "needs a file"),
    (PathSpec(law="trapezoid", accel_fraction=0.0), "accel fraction"),
    (PathSpec(law="cycloidal", start=(0.0, float("nan"), -0.8)), "start"),
    (PathSpec(law="cycloidal", duration=0.5, dt=0.3), "whole number"),
])
def test_bad_paths_are_one_line_errors(robot, spec, words):
    with pytest.raises(ParameterError) as info:
        spec.trajectory(robot)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_path_spec_makes_each_kind(robot, tmp_path):
    spec = PathSpec(law="poly4567", plan=117, elevation=20, distance=0.2, duration=0.3)
    direct = line(robot, "poly4567", plan=math.radians(117), elevation=math.radians(20), distance=0.2, duration=0.3)
    assert np.array_equal(spec.trajectory(robot).position, direct.position)
    cycle = PathSpec(kind="cycle", law="cycloidal", plan=30, duration=1.0).trajectory(robot)
    assert cycle.label["kind"] == "cycle" and cycle.n == 1001
    file = tmp_path / "p.csv"
    file.write_text("t,x,y,z\n" + "".join(f"{k * 0.01},{k * 1e-3},0,-0.8\n" for k in range(11)))
    assert PathSpec(kind="csv", csv=str(file)).trajectory(robot).n == 101


# ---- CSV paths ----

def write_csv(path, t, xyz, header="t,x,y,z"):
    rows = "".join(",".join(repr(float(x)) for x in (a, *p)) + "\n" for a, p in zip(t, xyz))
    path.write_text(header + "\n" + rows, encoding="utf-8")
    return str(path)


def test_csv_spline_reproduces_a_cubic_motion_exactly(tmp_path):
    # A not-a-knot cubic spline is exact on cubic polynomials (the end conditions hold for a single
    # cubic), so positions, velocities and accelerations must match the cubic's to roundoff.
    rng = np.random.default_rng(11)
    c = rng.uniform(-1, 1, size=(4, 3)) * [[0.1], [0.5], [2.0], [5.0]]
    t_file = np.sort(rng.uniform(0.0, 0.3, 17))
    t_file[0], t_file[-1] = 0.0, 0.3
    poly = lambda t: c[0] + np.outer(t, c[1]) + np.outer(t**2, c[2]) + np.outer(t**3, c[3])  # noqa: E731
    path = from_csv(write_csv(tmp_path / "cubic.csv", t_file, poly(t_file)), dt=1e-3)
    assert path.n == 301 and path.label["spline"] == "cubic, not-a-knot"
    t = path.t
    assert np.abs(path.position - poly(t)).max() < 1e-13
    assert np.abs(path.velocity - (c[1] + np.outer(2 * t, c[2]) + np.outer(3 * t**2, c[3]))).max() < 1e-11
    assert np.abs(path.acceleration - (2 * c[2] + np.outer(6 * t, c[3]))).max() < 1e-9


def test_csv_of_a_cycloidal_line_converges(robot, tmp_path):
    exact = line(robot, "cycloidal", distance=0.2, duration=0.3, dt=1e-3)
    errors = []
    for step in (10, 5):  # file samples every 10 and 5 ms
        rows = slice(None, None, step)
        path = from_csv(write_csv(tmp_path / f"c{step}.csv", exact.t[rows], exact.position[rows]), dt=1e-3)
        assert path.n == exact.n
        errors.append(np.abs(path.acceleration - exact.acceleration).max())
    # Interior accuracy O(h^2) in acceleration; the not-a-knot ends dominate and shrink at least like h.
    assert errors[1] < 0.6 * errors[0]
    assert errors[1] < 0.1 * np.abs(exact.acceleration).max()


def test_csv_time_starts_at_its_first_row_and_stops_inside_its_span(tmp_path):
    t_file = 2.0 + np.linspace(0.0, 0.0105, 8)
    xyz = np.column_stack([t_file, 0 * t_file, -0.8 + 0 * t_file])
    path = from_csv(write_csv(tmp_path / "shift.csv", t_file, xyz), dt=1e-3)
    assert path.label["t0"] == 2.0 and path.t[-1] == pytest.approx(0.010) and path.n == 11
    assert np.allclose(path.velocity[:, 0], 1.0)


BAD_CSV = {
    "non-increasing t": ("t,x,y,z\n0,0,0,-0.8\n0.1,0,0,-0.8\n0.1,0,0,-0.8\n0.3,0,0,-0.8\n", "strictly increasing"),
    "NaN": ("t,x,y,z\n0,0,0,-0.8\n0.1,nan,0,-0.8\n0.2,0,0,-0.8\n0.3,0,0,-0.8\n", "NaN"),
    "missing column": ("t,x,y\n0,0,0\n0.1,0,0\n0.2,0,0\n0.3,0,0\n", "lacks column"),
    "three rows": ("t,x,y,z\n0,0,0,-0.8\n0.1,0,0,-0.8\n0.2,0,0,-0.8\n", "fewer than 4"),
    "text value": ("t,x,y,z\n0,0,0,-0.8\n0.1,a,0,-0.8\n0.2,0,0,-0.8\n0.3,0,0,-0.8\n", "not a number"),
    "short row": ("t,x,y,z\n0,0,0,-0.8\n0.1,0,0\n0.2,0,0,-0.8\n0.3,0,0,-0.8\n", "fields"),
    "empty": ("", "empty"),
    # Python's float reads digit groups: 0.0_3 was taken as 0.03
    "digit groups": ("t,x,y,z\n0,0,0,-0.8\n0.1,0.0_3,0,-0.8\n0.2,0,0,-0.8\n0.3,0,0,-0.8\n", "not a number"),
    # the first of two x columns was taken silently
    "column twice": ("t,x,y,z,x\n0,0,0,-0.8,1\n0.1,0,0,-0.8,1\n0.2,0,0,-0.8,1\n0.3,0,0,-0.8,1\n",
                     "column x more than once"),
    # a field over the csv module's limit (131072 characters) was an internal error (exit 3)
    "field too long": ("t,x,y,z\n0,0,0,-0.8\n0.1," + "1" * 131073 + ",0,-0.8\n0.2,0,0,-0.8\n0.3,0,0,-0.8\n",
                       "line 3 is not CSV"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv_is_a_one_line_error_naming_the_file(tmp_path, case):
    text, words = BAD_CSV[case]
    file = tmp_path / "bad.csv"
    file.write_text(text)
    with pytest.raises(ParameterError) as info:
        from_csv(str(file))
    assert words in str(info.value) and str(file) in str(info.value) and "\n" not in str(info.value)


def test_csv_files_that_are_not_readable_text(tmp_path):
    import os
    binary = tmp_path / "latin1.csv"
    binary.write_bytes("t,x,y,z\n0,0,0,-0.8\n".encode() + b"\xff\xfe\n")
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)  # must be refused before it is opened: reading a FIFO blocks forever
    big = tmp_path / "big.csv"
    big.write_text("t,x,y,z\n" + "0,0,0,0\n" * 100)
    for path, words, kw in ((binary, "not UTF-8", {}), (fifo, "not a regular file", {}),
                            (tmp_path, "not a regular file", {}), (tmp_path / "none.csv", "cannot be read", {}),
                            (big, "limit", {"max_bytes": 100})):
        with pytest.raises(ParameterError) as info:
            from_csv(str(path), **kw)
        assert words in str(info.value) and "\n" not in str(info.value)
