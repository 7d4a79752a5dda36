"""Tests of the trajectory references and the differential-flatness map of the plain NumPy reference
(python/quadrs/reference/trajectory.py and flatness.py) against closed forms, the quadratic program
they solve, finite differences and the reference's own nonlinear RK4. Like tests/test_reference.py
they do not import quadrs: the reference package is loaded straight from its path, so they pass
without the Rust extension."""

import importlib.util
import math
import pathlib
import sys
import types

import numpy as np
import pytest

_REF_DIR = pathlib.Path(__file__).parents[1] / "python" / "quadrs" / "reference"
_spec = importlib.util.spec_from_file_location(
    "quadrs_reference_trajectory", _REF_DIR / "__init__.py", submodule_search_locations=[str(_REF_DIR)]
)
ref = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = ref  # the package's relative imports find their parent here
_spec.loader.exec_module(ref)
tr = ref.trajectory

G = 9.81
F450 = types.SimpleNamespace(mass=0.468, arm=0.225, inertia=(4.856e-3, 4.856e-3, 8.801e-3),
                             yaw_coeff=1.140e-7 / 2.980e-6, g=G, max_rotor_force=None, layout="plus")
DRAG = (0.25, 0.15, 0.1)  # N s/m: 0.53, 0.32, 0.21 1/s mass-normalised on the f450 (kx != ky on purpose)
#: The figure-eight of the tracking tests: 5 s per eight, 0.85 m amplitudes, peak tilt 0.507 rad.
EIGHT = dict(amplitude=(0.85, 0.85, 0.0), period=5.0, center=(0.0, 0.0, -2.0))

WAYPOINTS = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, -1.0, 0.5], [3.0, 1.0, -2.0, 1.5],
                      [4.0, -1.0, -1.5, 0.2], [2.0, 0.5, 0.0, -0.4], [-1.0, 0.0, -0.5, 0.0]])


def with_drag(p, drag):
    return types.SimpleNamespace(**vars(p), drag=drag)


def tilt(rotation):
    """Angle between the body z axis and the world's (rad)."""
    return np.arccos(np.clip(rotation[..., 2, 2], -1.0, 1.0))


def seg_derivative(c, T, s, j):
    """d^j/dt^j of sum_k c[k] s^k (s = (t - t_i) / T) at s, by numpy.polynomial (not the module's)."""
    poly = np.polynomial.Polynomial(c)
    return poly.deriv(j)(s) / T ** j if j else poly(s)


def fd(f, t, h):
    """First derivative of f at t by the 4th-order central difference."""
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


# ---- minimum snap ----------------------------------------------------------------------------

@pytest.mark.parametrize("times", [None, [0.0, 1.0, 2.5, 3.0, 5.0, 5.7]])
def test_minimum_snap_passes_every_waypoint(times):
    m = tr.MinimumSnap(WAYPOINTS, times=times)
    o = m.evaluate(m.times)
    assert np.max(np.abs(o.pos - WAYPOINTS[:, :3])) <= 1e-12
    assert np.max(np.abs(o.yaw - WAYPOINTS[:, 3])) <= 1e-12
    # and from the left side of each joint (the end of the previous segment, s = 1)
    left = m.coefficients.sum(axis=1)
    assert np.max(np.abs(left - WAYPOINTS[1:])) <= 1e-12


def test_minimum_snap_many_random_waypoints_pass():
    rng = np.random.default_rng(1)
    for M in (2, 3, 7, 20):
        w = rng.uniform(-5, 5, (M, 3))
        m = tr.MinimumSnap(w, speed=2.0)
        assert np.max(np.abs(m.evaluate(m.times).pos - w)) <= 1e-12, M


@pytest.mark.parametrize("times", [None, [0.0, 0.3, 2.5, 3.0, 6.0, 6.2]])
def test_minimum_snap_joints_continuous_up_to_sixth_derivative(times):
    m = tr.MinimumSnap(WAYPOINTS, times=times)
    worst = 0.0
    for i in range(1, m.durations.size):
        for j in range(7):
            for a in range(4):
                left = seg_derivative(m.coefficients[i - 1, :, a], m.durations[i - 1], 1.0, j)
                right = seg_derivative(m.coefficients[i, :, a], m.durations[i], 0.0, j)
                scale = max(abs(left), abs(right), 1e-300)
                scale = max(scale, max(abs(seg_derivative(m.coefficients[k, :, a], m.durations[k], s, j))
                                       for k in (i - 1, i) for s in (0.0, 0.5, 1.0)))
                err = abs(left - right) / scale
                # the check: position and its first four derivatives to 1e-9 relative
                assert err <= 1e-9, (i, j, a, err)
                worst = max(worst, err)
    assert worst < 1e-11  # measured about 1e-14


def test_minimum_snap_rest_at_both_ends_and_hold_beyond():
    m = tr.MinimumSnap(WAYPOINTS)
    o = m.evaluate([m.t_start, m.t_end])
    for d in (o.vel, o.acc, o.jerk):
        assert np.max(np.abs(d)) <= 1e-12
    assert np.max(np.abs(o.yaw_rate)) <= 1e-12 and np.max(np.abs(o.yaw_acc)) <= 1e-12
    assert np.max(np.abs(o.snap)) > 1e-3  # the snap is free at the ends
    out = m.evaluate([-1.0, m.t_end + 0.1, 1e6])
    np.testing.assert_array_equal(out.pos[0], WAYPOINTS[0, :3])
    np.testing.assert_allclose(out.pos[1:], np.broadcast_to(WAYPOINTS[-1, :3], (2, 3)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.yaw, [WAYPOINTS[0, 3]] + [WAYPOINTS[-1, 3]] * 2, rtol=0, atol=1e-15)
    for d in (out.vel, out.acc, out.jerk, out.snap, out.yaw_rate, out.yaw_acc):
        np.testing.assert_array_equal(d, 0.0)


def test_minimum_snap_two_waypoints_is_the_rest_to_rest_polynomial():
    p0, p1 = np.array([1.0, -2.0, 0.5, 0.3]), np.array([4.0, 2.0, -3.0, -1.0])
    t0, T = 2.0, 3.0
    m = tr.MinimumSnap([p0, p1], times=[t0, t0 + T])
    s = np.linspace(0.0, 1.0, 41)
    o = m.evaluate(t0 + T * s)
    d = p1 - p0
    poly = [35 * s ** 4 - 84 * s ** 5 + 70 * s ** 6 - 20 * s ** 7,
            (140 * s ** 3 - 420 * s ** 4 + 420 * s ** 5 - 140 * s ** 6) / T,
            (420 * s ** 2 - 1680 * s ** 3 + 2100 * s ** 4 - 840 * s ** 5) / T ** 2,
            (840 * s - 5040 * s ** 2 + 8400 * s ** 3 - 4200 * s ** 4) / T ** 3,
            (840 - 10080 * s + 25200 * s ** 2 - 16800 * s ** 3) / T ** 4]
    got = [o.pos - p0[:3], o.vel, o.acc, o.jerk, o.snap]
    for j in range(5):
        np.testing.assert_allclose(got[j], np.outer(poly[j], d[:3]), rtol=0, atol=1e-12 * max(1, np.abs(poly[j]).max()
                                                                                              * np.abs(d).max()))
    np.testing.assert_allclose(o.yaw - p0[3], poly[0] * d[3], rtol=0, atol=1e-13)
    np.testing.assert_allclose(o.yaw_rate, poly[1] * d[3], rtol=0, atol=1e-13)
    np.testing.assert_allclose(o.yaw_acc, poly[2] * d[3], rtol=0, atol=1e-13)


def snap_cost_hessian(T):
    """H with c^T H c = int_0^T (d^4 p / dt^4)^2 dt for p = sum_k c_k (t / T)^k, k = 0..7."""
    H = np.zeros((8, 8))
    for k in range(4, 8):
        for l in range(4, 8):
            fk = math.factorial(k) / math.factorial(k - 4)
            fl = math.factorial(l) / math.factorial(l - 4)
            H[k, l] = fk * fl / (k + l - 7) / T ** 7
    return H


def test_minimum_snap_solves_the_quadratic_program():
    # The QP solved from scratch by its KKT system: minimise the total squared snap of degree-7
    # segments subject to the waypoints, rest at both ends and continuity up to the jerk only; its
    # optimum is C^6 and equals the module's spline (independent of the module's square system).
    w = WAYPOINTS[:, :3]
    m = tr.MinimumSnap(w, times=[0.0, 1.0, 2.5, 3.0, 5.0, 5.7])
    n, T = m.durations.size, m.durations
    H = np.zeros((8 * n, 8 * n))
    for i in range(n):
        H[8 * i:8 * i + 8, 8 * i:8 * i + 8] = snap_cost_hessian(T[i])

    def row(i, s, j):
        r = np.zeros(8 * n)
        for k in range(j, 8):
            r[8 * i + k] = math.factorial(k) / math.factorial(k - j) * s ** (k - j) / T[i] ** j
        return r

    rows, rhs = [], []
    for i in range(n):
        rows += [row(i, 0.0, 0), row(i, 1.0, 0)]
        rhs += [w[i], w[i + 1]]
    for j in (1, 2, 3):
        rows += [row(0, 0.0, j), row(n - 1, 1.0, j)]
        rhs += [np.zeros(3)] * 2
    for i in range(1, n):
        for j in (1, 2, 3):
            rows.append(row(i - 1, 1.0, j) - row(i, 0.0, j))
            rhs.append(np.zeros(3))
    A, b = np.array(rows), np.array(rhs)
    K = np.block([[2 * H, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    sol = np.linalg.solve(K, np.concatenate([np.zeros((8 * n, 3)), b]))
    c_qp = sol[:8 * n].reshape(n, 8, 3)
    c = m.coefficients[:, :, :3]
    assert np.max(np.abs(c_qp - c)) <= 1e-8 * np.max(np.abs(c))
    # and a feasible perturbation (in the null space of the constraints) only raises the cost
    rng = np.random.default_rng(3)
    _, sv, Vt = np.linalg.svd(A)
    null = Vt[np.sum(sv > 1e-10 * sv[0]):].T
    cost = lambda x: float(x @ H @ x)  # noqa: E731
    base = cost(c[:, :, 0].reshape(-1))
    for _ in range(5):
        dx = null @ rng.normal(size=null.shape[1])
        assert cost(c[:, :, 0].reshape(-1) + 1e-3 * dx) > base


def test_minimum_snap_time_allocation_rule():
    w = np.array([[0.0, 0.0, 0.0, 0.0], [3.0, 4.0, 0.0, 0.0], [3.0, 4.0, 0.0, 2.0], [3.0, 4.0, -1.0, 2.0]])
    m = tr.MinimumSnap(w, speed=2.5, yaw_speed=0.5)
    np.testing.assert_allclose(m.durations, [5.0 / 2.5, 2.0 / 0.5, 1.0 / 2.5], rtol=1e-15)
    np.testing.assert_allclose(m.times, [0.0, 2.0, 6.0, 6.4], rtol=1e-15)
    m3 = tr.MinimumSnap(w[:, :3][[0, 1, 3]])  # without yaw: 0 throughout, length / 1 m/s
    np.testing.assert_allclose(m3.durations, [5.0, 1.0], rtol=1e-15)
    np.testing.assert_array_equal(m3.evaluate(np.linspace(0, 6, 7)).yaw, 0.0)


def test_minimum_snap_lone_segment_peaks_at_35_16_of_the_average_speed():
    m = tr.MinimumSnap([[0.0, 0.0, 0.0], [0.0, 0.0, -4.0]], speed=2.0)
    assert m.t_end == 2.0
    v = np.linalg.norm(m.evaluate(np.linspace(0, 2, 2001)).vel, axis=-1)
    assert abs(v.max() - 35 / 16 * 2.0) <= 1e-12


# ---- analytic shapes, series, hover: derivatives against finite differences --------------------

def check_derivatives(traj, t, h, rtol):
    """Each derivative against the 4th-order central difference of the one below it."""
    o = traj.evaluate(t)
    chain = [("pos", "vel"), ("vel", "acc"), ("acc", "jerk"), ("jerk", "snap"), ("yaw", "yaw_rate"),
             ("yaw_rate", "yaw_acc")]
    for low, high in chain:
        num = fd(lambda s, low=low: getattr(traj.evaluate(s), low), t, h)
        exact = getattr(o, high)
        scale = max(np.max(np.abs(exact)), 1.0)  # an absolute floor for derivatives that are 0
        assert np.max(np.abs(num - exact)) <= rtol * scale, (low, high, np.max(np.abs(num - exact)), scale)


@pytest.mark.parametrize("traj", [
    tr.Circle(1.5, 4.0, center=(1.0, -2.0, -3.0), phase=0.7, yaw=0.4),
    tr.Lissajous(**EIGHT),
    tr.Lissajous((1.0, 2.0, 0.5), 6.0, ratio=(3.0, 2.0, 1.0), phase=(0.1, 0.2, 0.3), yaw=-1.0),
], ids=["circle", "eight", "lissajous"])
def test_analytic_shapes_derivatives_match_finite_differences(traj):
    check_derivatives(traj, np.linspace(0.1, 3.9, 40), 1e-3, 1e-9)


def test_circle_and_eight_closed_forms():
    c = tr.Circle(2.0, 8.0, center=(1.0, 1.0, -1.0))
    o = c.evaluate([0.0, 2.0])
    np.testing.assert_allclose(o.pos, [[3.0, 1.0, -1.0], [1.0, 3.0, -1.0]], rtol=0, atol=1e-15)
    w = 2 * np.pi / 8.0
    np.testing.assert_allclose(np.linalg.norm(c.evaluate(np.linspace(0, 8, 9)).acc, axis=-1), 2.0 * w ** 2,
                               rtol=1e-15)
    e = tr.Lissajous(**EIGHT)
    o = e.evaluate(np.array([0.0, 1.25, 2.5]))
    np.testing.assert_allclose(o.pos, [[0, 0, -2.0], [0.85, 0, -2.0], [0, 0, -2.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(o.vel[0], [0.85 * 2 * np.pi / 5, 0.85 * 4 * np.pi / 5, 0.0], rtol=1e-15)


def test_minimum_snap_and_series_derivatives_match_finite_differences():
    m = tr.MinimumSnap(WAYPOINTS, times=[0.0, 1.0, 2.5, 3.0, 5.0, 5.7])
    inner = np.concatenate([np.linspace(0.05, 0.95, 5), np.linspace(1.05, 2.45, 5), np.linspace(3.1, 4.9, 5)])
    check_derivatives(m, inner, 1e-3, 1e-7)
    t = np.linspace(0.0, 2.0, 21)
    rng = np.random.default_rng(7)
    s = tr.Series(t, rng.normal(size=(21, 3)), yaw=rng.normal(size=21))
    mid = (t[1:] + t[:-1]) / 2  # away from the knots (the snap is only piecewise linear)
    check_derivatives(s, mid[1:-1], 1e-4, 1e-6)


def test_series_interpolates_natural_ends_and_c4():
    t = np.sort(np.random.default_rng(2).uniform(0, 3, 15))
    pos = np.stack([np.sin(t), np.cos(2 * t), t ** 2], -1)
    s = tr.Series(t, pos, yaw=np.sin(t))
    o = s.evaluate(t)
    assert np.max(np.abs(o.pos - pos)) <= 1e-12
    assert np.max(np.abs(o.yaw - np.sin(t))) <= 1e-12
    ends = s.evaluate(t[[0, -1]])
    assert np.max(np.abs(ends.jerk)) <= 1e-9 * np.max(np.abs(s.evaluate(t).jerk))
    assert np.max(np.abs(ends.snap)) <= 1e-9 * np.max(np.abs(s.evaluate(t).snap))
    eps = 1e-9  # the snap is continuous at the interior knots (a C^4 quintic)
    jump = s.evaluate(t[1:-1] + eps).snap - s.evaluate(t[1:-1] - eps).snap
    assert np.max(np.abs(jump)) <= 1e-5 * np.max(np.abs(o.snap))
    # accuracy for smooth data away from the ends (stated in the docstring): O(h^(6-j))
    tt = np.linspace(0, 3, 61)
    s2 = tr.Series(tt, np.stack([np.sin(tt)] * 3, -1))
    mid = np.linspace(1.0, 2.0, 11)
    assert np.max(np.abs(s2.evaluate(mid).vel[:, 0] - np.cos(mid))) < 1e-6
    out = s.evaluate([t[0] - 1.0, t[-1] + 1.0])
    np.testing.assert_allclose(out.pos, pos[[0, -1]], rtol=0, atol=1e-14)  # the spline's end values
    np.testing.assert_array_equal(out.vel, 0.0)


def test_hover_and_shapes_of_evaluate():
    h = tr.Hover((1.0, 2.0, -3.0), yaw=0.5)
    o = h.evaluate(np.zeros((2, 5)))
    assert o.pos.shape == (2, 5, 3) and o.yaw.shape == (2, 5)
    np.testing.assert_array_equal(o.pos[1, 3], [1.0, 2.0, -3.0])
    np.testing.assert_array_equal(o.yaw, 0.5)
    for d in (o.vel, o.acc, o.jerk, o.snap, o.yaw_rate, o.yaw_acc):
        np.testing.assert_array_equal(d, 0.0)
    for traj in (h, tr.Circle(1.0, 2.0), tr.MinimumSnap(WAYPOINTS)):
        one = traj.evaluate(0.3)
        assert one.pos.shape == (3,) and one.yaw.shape == ()
        np.testing.assert_array_equal(one.pos, traj.evaluate([0.3]).pos[0])
    c = tr.Circle(1.0, 2.0, duration=3.0)
    after = c.evaluate([3.0, 4.0])
    np.testing.assert_array_equal(after.pos[1], after.pos[0])
    np.testing.assert_array_equal(after.vel[1], 0.0)
    assert np.linalg.norm(after.vel[0]) > 1.0  # the circle does not end at rest: the velocity jumps


# ---- the flatness map ------------------------------------------------------------------------

def test_flatness_hover_and_constant_acceleration_closed_forms():
    fs = ref.flat_to_state([1.0, 2.0, -3.0], np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.7, 0.0, 0.0,
                           F450)
    np.testing.assert_allclose(fs.state, [1, 2, -3, 0, 0, 0, 0, 0, 0.7, 0, 0, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(fs.wrench, [F450.mass * G, 0, 0, 0], rtol=1e-15, atol=1e-15)
    # constant forward acceleration ax at yaw 0: pitch -atan(ax / g) (nose down), T = m sqrt(g^2 + ax^2)
    ax = 3.0
    fs = ref.flat_to_state(np.zeros(3), [1.0, 0, 0], [ax, 0, 0], np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, F450)
    np.testing.assert_allclose(fs.state[6:9], [0.0, -math.atan2(ax, G), 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(fs.wrench, [F450.mass * math.hypot(G, ax), 0, 0, 0], rtol=1e-15, atol=1e-15)
    # rightward (east) acceleration: roll right, phi = atan(ay / g)
    fs = ref.flat_to_state(np.zeros(3), np.zeros(3), [0, ax, 0], np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, F450)
    np.testing.assert_allclose(fs.state[6:9], [math.atan2(ax, G), 0.0, 0.0], rtol=0, atol=1e-15)
    # pure yaw rate at hover: r = psi', the torque is I_z psi''
    fs = ref.flat_to_state(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.2, 0.8, 0.3, F450)
    np.testing.assert_allclose(fs.state[9:], [0, 0, 0.8], rtol=0, atol=1e-15)
    np.testing.assert_allclose(fs.wrench[1:], [0, 0, F450.inertia[2] * 0.3], rtol=1e-14, atol=1e-18)


def flat_case(n=400):
    """A 3-D Lissajous with a varying yaw from a minimum-snap signal: every term of the map active."""
    t = np.linspace(0.0, 4.0, n)
    o = tr.Lissajous((1.0, 1.2, 0.4), 4.0, ratio=(1.0, 2.0, 3.0), phase=(0.0, 0.3, 0.1)).evaluate(t)
    yaw = tr.MinimumSnap([[0, 0, 0, 0.0], [0, 0, 0, 1.2], [0, 0, 0, -0.8]], times=[0.0, 2.0, 4.0]).evaluate(t)
    return t, o._replace(yaw=yaw.yaw, yaw_rate=yaw.yaw_rate, yaw_acc=yaw.yaw_acc)


@pytest.mark.parametrize("drag", [None, DRAG])
def test_flatness_satisfies_the_reference_dynamics(drag):
    # the reference's own derivative at the map's state and wrench gives back the flat outputs'
    # acceleration and the map's angular acceleration (with drag: the effects path of the derivative)
    _, o = flat_case()
    fs = ref.flat_to_state(*o, F450, drag=drag)
    p = F450 if drag is None else with_drag(F450, drag)
    xd = ref.nl_derivative_wrench(p, fs.state, fs.wrench)
    np.testing.assert_allclose(xd[:, 0:3], o.vel, rtol=0, atol=1e-15)
    assert np.max(np.abs(xd[:, 3:6] - o.acc)) <= 1e-12 * np.max(np.abs(o.acc))
    assert np.max(np.abs(xd[:, 9:12] - fs.angular_acceleration)) <= 1e-12 * np.max(np.abs(fs.angular_acceleration))
    # the rotation is R = Rz Ry Rx of the returned Euler angles, and psi is the given yaw
    assert np.max(np.abs(ref.rotation_matrix(*fs.state[:, 6:9].T) - fs.rotation)) <= 1e-14
    np.testing.assert_array_equal(fs.state[:, 8], o.yaw)


@pytest.mark.parametrize("drag", [None, DRAG])
def test_flatness_rates_match_finite_differences(drag):
    # Euler-angle rates W(phi, theta) w and the angular acceleration against 4th-order central
    # differences in time of the map's own angles and rates (h = 1e-4 s: truncation about 2e-10,
    # rounding about 1e-12)
    t, _ = flat_case()
    t = t[5:-5]
    lis = tr.Lissajous((1.0, 1.2, 0.4), 4.0, ratio=(1.0, 2.0, 3.0), phase=(0.0, 0.3, 0.1))
    ysig = tr.MinimumSnap([[0, 0, 0, 0.0], [0, 0, 0, 1.2], [0, 0, 0, -0.8]], times=[0.0, 2.0, 4.0])
    inner = (np.abs(t - 2.0) > 0.01)  # the yaw's snap jumps nowhere, but keep off the joint anyway
    t = t[inner]

    def state(s):
        o, y = lis.evaluate(s), ysig.evaluate(s)
        return ref.flat_to_state(*o._replace(yaw=y.yaw, yaw_rate=y.yaw_rate, yaw_acc=y.yaw_acc), F450,
                                 drag=drag).state

    x = state(t)
    h = 1e-4
    dx = fd(state, t, h)
    xd = ref.nl_derivative_wrench(F450, x, np.tile([F450.mass * G, 0, 0, 0], (t.size, 1)))  # Euler kinematics
    assert np.max(np.abs(dx[:, 6:9] - xd[:, 6:9])) <= 1e-8 * np.max(np.abs(xd[:, 6:9]))
    o, y = lis.evaluate(t), ysig.evaluate(t)
    fs = ref.flat_to_state(*o._replace(yaw=y.yaw, yaw_rate=y.yaw_rate, yaw_acc=y.yaw_acc), F450, drag=drag)
    assert np.max(np.abs(dx[:, 9:12] - fs.angular_acceleration)) <= 1e-8 * np.max(np.abs(fs.angular_acceleration))
    np.testing.assert_allclose(dx[:, 0:3], o.vel, rtol=0, atol=1e-9)


def test_flatness_drag_zero_is_no_drag_and_scalar_shapes():
    _, o = flat_case(50)
    a = ref.flat_to_state(*o, F450)
    b = ref.flat_to_state(*o, F450, drag=(0.0, 0.0, 0.0))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = ref.flat_to_state(*o, F450, drag=DRAG)
    assert np.max(np.abs(c.state[:, 6:8] - a.state[:, 6:8])) > 1e-2  # drag changes the attitude
    one = ref.flat_to_state(*(f[7] for f in o), {"mass": F450.mass, "inertia": F450.inertia, "g": G}, drag=DRAG)
    assert one.state.shape == (12,) and one.wrench.shape == (4,) and one.rotation.shape == (3, 3)
    np.testing.assert_allclose(one.state, c.state[7], rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(one.wrench, c.wrench[7], rtol=1e-15, atol=1e-16)


# ---- the flatness map inverted: the feed-forward alone flies the figure-eight -----------------

def fly(traj, dt, duration, p, drag=None, hold="mean"):
    """Fly the feed-forward of ``traj`` open loop with the reference's nl_rk4 (wrench inputs), the
    wrench of step k held over the step: at the step start (``"start"``), at its middle (``"mid"``)
    or the step mean of the wrench by Simpson's rule (``"mean"``). Returns the max position error."""
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    W0 = ref.flat_to_state(*traj.evaluate(t), p, drag=drag).wrench
    Wh = ref.flat_to_state(*traj.evaluate(t[:-1] + dt / 2), p, drag=drag).wrench
    W = {"start": W0[:-1], "mid": Wh, "mean": (W0[:-1] + 4 * Wh + W0[1:]) / 6}[hold]
    x0 = ref.flat_to_state(*traj.evaluate(0.0), p, drag=drag).state
    x = ref.nl_rk4(p if drag is None else with_drag(p, drag), W, x0, dt, inputs="wrench")
    return np.max(np.linalg.norm(x[:, :3] - traj.evaluate(t).pos, axis=-1))


def fly_batch(traj, dt, duration, p, drag=None, holds=("start", "mid", "mean")):
    """Like :func:`fly` for several holds at once (one batched nl_rk4 call)."""
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    W0 = ref.flat_to_state(*traj.evaluate(t), p, drag=drag).wrench
    Wh = ref.flat_to_state(*traj.evaluate(t[:-1] + dt / 2), p, drag=drag).wrench
    table = {"start": W0[:-1], "mid": Wh, "mean": (W0[:-1] + 4 * Wh + W0[1:]) / 6}
    W = np.stack([table[h] for h in holds])
    x0 = ref.flat_to_state(*traj.evaluate(0.0), p, drag=drag).state
    x = ref.nl_rk4(p if drag is None else with_drag(p, drag), W, x0, dt, inputs="wrench")
    err = np.linalg.norm(x[:, :, :3] - traj.evaluate(t).pos, axis=-1).max(axis=1)
    return dict(zip(holds, err))


def test_figure_eight_peaks_at_half_a_radian_of_tilt():
    e = tr.Lissajous(**EIGHT)
    peak = tilt(ref.flat_to_state(*e.evaluate(np.linspace(0, 5, 5001)), F450).rotation).max()
    assert 0.45 <= peak <= 0.55, peak  # 0.507


@pytest.mark.parametrize("drag", [None, DRAG], ids=["rigid", "drag"])
def test_feed_forward_alone_tracks_the_figure_eight_within_1e4_m(drag):
    # 5 s, RK4 at dt = 1 ms. Held per step, the step-start wrench is first order (~0.09 m at 1 ms,
    # it cannot reach 1e-4 m), the midpoint and the step mean second order; the step mean reaches
    # ~1e-5 m. Convergence orders measured between dt = 2 ms and 1 ms (2.00 and 4.00).
    e = tr.Lissajous(**EIGHT)
    fine = fly_batch(e, 1e-3, 5.0, F450, drag)
    coarse = fly_batch(e, 2e-3, 5.0, F450, drag)
    assert fine["mean"] <= 1e-4, fine  # measured 1.3e-5 m (rigid), 1.1e-5 m (drag)
    assert fine["start"] > 1e-2  # the step-start hold cannot meet 1e-4 m at 1 ms
    assert 1.8 <= coarse["start"] / fine["start"] <= 2.2, (coarse, fine)  # O(dt)
    assert 3.6 <= coarse["mean"] / fine["mean"] <= 4.4, (coarse, fine)  # O(dt^2)
    assert 3.6 <= coarse["mid"] / fine["mid"] <= 4.4, (coarse, fine)  # O(dt^2)


def test_feed_forward_with_stage_time_wrench_is_fourth_order():
    # the wrench evaluated at the RK4 stage times (0, dt/2, dt/2, dt; the timed RK4 of the motor
    # model): O(dt^4), ~4e-11 m at 1 ms on the figure-eight (here 2 s at 4 and 2 ms to keep it short)
    e = tr.Lissajous(**EIGHT)
    errs = []
    for dt in (4e-3, 2e-3):
        n = int(round(2.0 / dt))
        t = np.arange(n + 1) * dt
        W0 = ref.flat_to_state(*e.evaluate(t), F450).wrench
        Wh = ref.flat_to_state(*e.evaluate(t[:-1] + dt / 2), F450).wrench
        x = ref.flat_to_state(*e.evaluate(0.0), F450).state
        f = lambda s, w: ref.nl_derivative_wrench(F450, s, w)  # noqa: E731
        for k in range(n):
            x = ref.effects._rk4_step_timed(f, x, dt, W0[k], Wh[k], W0[k + 1])
        errs.append(np.linalg.norm(x[:3] - e.evaluate(t[-1]).pos))
    assert errs[1] <= 1e-8, errs
    assert errs[0] / errs[1] >= 10.0, errs  # fourth order: ~16


def test_feed_forward_without_the_drag_terms_misses_on_a_drag_vehicle():
    # the drag terms matter: the rigid-body feed-forward flown on the vehicle with drag is far off
    e = tr.Lissajous(**EIGHT)
    n = 2000
    dt = 1e-3
    t = np.arange(n + 1) * dt
    W = ref.flat_to_state(*e.evaluate(t[:-1] + dt / 2), F450).wrench
    x0 = ref.flat_to_state(*e.evaluate(0.0), F450).state
    x = ref.nl_rk4(with_drag(F450, DRAG), W, x0, dt, inputs="wrench")
    assert np.max(np.linalg.norm(x[:, :3] - e.evaluate(t).pos, axis=-1)) > 0.05


def test_feed_forward_tracks_a_minimum_snap_mission_with_yaw():
    # 6 s, peak tilt 0.42 rad, yaw rate up to 1.25 rad/s; step-mean hold at 1 ms: measured 4.5e-5 m
    m = tr.MinimumSnap([[0, 0, -1, 0.0], [2, 1, -2, 1.0], [3, -1, -1.5, -0.5], [0, 0, -1, 0.0]], times=[0, 2, 4, 6])
    assert fly(m, 1e-3, m.t_end, F450, hold="mean") <= 1e-4


# ---- bad inputs: clear errors naming the argument ---------------------------------------------

@pytest.mark.parametrize("kwargs, exc, name", [
    (dict(waypoints=[[0.0, 0.0, 0.0]]), ValueError, "waypoints"),
    (dict(waypoints=np.zeros((0, 3))), ValueError, "waypoints"),
    (dict(waypoints=np.zeros((3, 2))), ValueError, "waypoints"),
    (dict(waypoints=np.zeros(3)), ValueError, "waypoints"),
    (dict(waypoints=[[0, 0, 0], [1, np.nan, 0]]), ValueError, "waypoints"),
    (dict(waypoints=[[0, 0, 0], [1, np.inf, 0]]), ValueError, "waypoints"),
    (dict(waypoints=[[0, 0, 0], [0, 0, 0]]), ValueError, "waypoints"),
    (dict(waypoints="abc"), TypeError, "waypoints"),
    (dict(waypoints=[[0, 0, 0], [1, 0]]), TypeError, "waypoints"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], times=[0.0, 0.0]), ValueError, "times"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], times=[0.0, 2.0, 1.0]), ValueError, "times"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0, 2.0]), ValueError, "times"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], times=[0.0, np.nan]), ValueError, "times"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], times=["a", "b"]), TypeError, "times"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=0.0), ValueError, "speed"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], yaw_speed=-1.0), ValueError, "yaw_speed"),
])
def test_minimum_snap_bad_inputs(kwargs, exc, name):
    with pytest.raises(exc, match=rf"^{name}:"):
        tr.MinimumSnap(**kwargs)


@pytest.mark.parametrize("make, exc, name", [
    (lambda: tr.Circle(0.0, 1.0), ValueError, "radius"),
    (lambda: tr.Circle(1.0, -1.0), ValueError, "period"),
    (lambda: tr.Circle(1.0, np.nan), ValueError, "period"),
    (lambda: tr.Circle(1.0, 1.0, center=(0, 0)), ValueError, "center"),
    (lambda: tr.Circle(1.0, 1.0, duration=0.0), ValueError, "duration"),
    (lambda: tr.Lissajous((1, 1), 1.0), ValueError, "amplitude"),
    (lambda: tr.Lissajous((1, 1, 0), 1.0, ratio=(1, -2, 0)), ValueError, "ratio"),
    (lambda: tr.Lissajous((1, 1, 0), "5"), TypeError, "period"),
    (lambda: tr.Hover((0, 0, np.nan)), ValueError, "point"),
    (lambda: tr.Hover((0, 0, 0), yaw=[1, 2]), ValueError, "yaw"),
    (lambda: tr.Series([0.0], [[0, 0, 0]]), ValueError, "t"),
    (lambda: tr.Series([0.0, 1.0, 1.0], np.zeros((3, 3))), ValueError, "t"),
    (lambda: tr.Series([0.0, 1.0], np.zeros((3, 3))), ValueError, "positions"),
    (lambda: tr.Series([0.0, 1.0], [[0, 0, 0], [np.nan, 0, 0]]), ValueError, "positions"),
    (lambda: tr.Series([0.0, 1.0], np.zeros((2, 3)), yaw=[0.0]), ValueError, "yaw"),
    (lambda: tr.Circle(1.0, 1.0).evaluate([0.0, np.nan]), ValueError, "t"),
    (lambda: tr.MinimumSnap(WAYPOINTS).evaluate("now"), TypeError, "t"),
])
def test_reference_bad_inputs(make, exc, name):
    with pytest.raises(exc, match=rf"^{name}:"):
        make()


def test_flatness_bad_inputs():
    z3, z = np.zeros((4, 3)), np.zeros(4)
    good = dict(pos=z3, vel=z3, acc=z3, jerk=z3, snap=z3, yaw=z, yaw_rate=z, yaw_acc=z, params=F450)
    ref.flat_to_state(**good)
    cases = [
        (dict(vel=np.zeros((5, 3))), ValueError, "vel"),
        (dict(pos=np.zeros((4, 2))), ValueError, "pos"),
        (dict(snap=np.zeros((4, 3, 1))), ValueError, "snap"),
        (dict(yaw=np.zeros(5)), ValueError, "yaw"),
        (dict(yaw_acc=0.0), ValueError, "yaw_acc"),
        (dict(jerk=np.full((4, 3), np.nan)), ValueError, "jerk"),
        (dict(yaw_rate=["a"] * 4), TypeError, "yaw_rate"),
        (dict(drag=(0.1, 0.2)), ValueError, "drag"),
        (dict(acc=np.tile([0.0, 0.0, G], (4, 1))), ValueError, "acc"),  # free fall
    ]
    for change, exc, name in cases:
        with pytest.raises(exc, match=rf"^{name}:"):
            ref.flat_to_state(**{**good, **change})


@pytest.mark.slow
def test_trajectory_modules_load_by_path_without_quadrs():
    import subprocess
    code = (
        "import importlib.util, sys\n"
        f"d = {str(_REF_DIR)!r}\n"
        "s = importlib.util.spec_from_file_location('qref', d + '/__init__.py', submodule_search_locations=[d])\n"
        "m = importlib.util.module_from_spec(s); sys.modules[s.name] = m; s.loader.exec_module(m)\n"
        "assert all(getattr(m, n) is getattr(m.trajectory, n) for n in m.trajectory.__all__)\n"
        "assert all(getattr(m, n) is getattr(m.flatness, n) for n in m.flatness.__all__)\n"
        "m.flat_to_state(*m.MinimumSnap([[0, 0, 0], [1, 1, 1]]).evaluate([0.5]), {'mass': 1, 'inertia': (1, 1, 1),"
        " 'g': 9.81})\n"
        "print(sorted(k for k in sys.modules if k == 'quadrs' or k.startswith('quadrs.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
