"""Tests of the plain NumPy reference (python/quadrs/reference.py) against CONVENTIONS.md,
scipy and physics. They do not import quadrs: the reference is loaded straight from its path,
so they pass without the Rust extension."""

import importlib.util
import pathlib
import types

import numpy as np
import pytest
import scipy.linalg as sl
import scipy.signal as ss
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

_spec = importlib.util.spec_from_file_location(
    "quadrs_reference", pathlib.Path(__file__).parents[1] / "python" / "quadrs" / "reference.py"
)
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

G = 9.81


def make_params(mass, arm, inertia, yaw_coeff, g=G, max_rotor_force=None, layout="plus"):
    return types.SimpleNamespace(mass=mass, arm=arm, inertia=tuple(inertia), yaw_coeff=yaw_coeff,
                                 g=g, max_rotor_force=max_rotor_force, layout=layout)


def f450(layout="plus", **kw):
    return make_params(0.468, 0.225, (4.856e-3, 4.856e-3, 8.801e-3), 1.140e-7 / 2.980e-6,
                       layout=layout, **kw)


def crazyflie(layout="plus", **kw):
    kw.setdefault("max_rotor_force", 0.1125)
    return make_params(0.027, 0.046, (16.571710e-6, 16.655602e-6, 29.261652e-6), 0.005964552,
                       layout=layout, **kw)


PRESETS = {"f450": f450, "crazyflie": crazyflie}
ALL = [(name, layout) for name in PRESETS for layout in ("plus", "x")]

SETTINGS = settings(max_examples=20, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

params_strategy = st.builds(
    make_params,
    mass=st.floats(0.01, 5.0),
    arm=st.floats(0.02, 0.5),
    # principal moments of a rigid body: |Ix - Iy| <= Iz <= Ix + Iy
    inertia=st.tuples(st.floats(1e-5, 1e-1), st.floats(1e-5, 1e-1), st.floats(0.05, 1.0)).map(
        lambda t: (t[0], t[1], abs(t[0] - t[1]) + t[2] * (t[0] + t[1] - abs(t[0] - t[1])))),
    yaw_coeff=st.floats(1e-3, 0.1),
    g=st.floats(1.0, 20.0),
    layout=st.sampled_from(["plus", "x"]),
)


def close(a, b, rtol=1e-12):
    """Relative agreement: |a - b| <= rtol * max(|b|) elementwise."""
    a = np.asarray(a)
    b = np.asarray(b)
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


# LQR input weights giving moderate gains: the Crazyflie's torques are tiny, so its torque
# inputs need heavier weights for the rotor forces to stay inside [0, 0.1125] N.
R_DEFAULT = {"f450": np.eye(4), "crazyflie": np.diag([10.0, 1e4, 1e4, 1e4])}


def lqr_gain(p, Q=None, R=None):
    A, B, _, _ = ref.model_6dof(p)
    Q = np.eye(12) if Q is None else Q
    if R is None:
        R = R_DEFAULT["crazyflie"] if p.mass < 0.1 else R_DEFAULT["f450"]
    S = sl.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ S)


def dlqr_gain(p, dt, Q=None, R=None):
    Ad, Bd, _, _ = ref.discretize(*ref.model_6dof(p), dt)
    Q = np.eye(12) if Q is None else Q
    R = np.eye(4) if R is None else R
    S = sl.solve_discrete_are(Ad, Bd, Q, R)
    return np.linalg.solve(R + Bd.T @ S @ Bd, Bd.T @ S @ Ad)


# ---------------------------------------------------------------------------------- models


def expected_mixer(p):
    d, c = p.arm, p.yaw_coeff
    if p.layout == "plus":
        return np.array([[1, 1, 1, 1], [0, d, 0, -d], [d, 0, -d, 0], [-c, c, -c, c]], dtype=float)
    a = d / np.sqrt(2)
    return np.array([[1, 1, 1, 1], [-a, a, a, -a], [a, a, -a, -a], [-c, c, -c, c]], dtype=float)


def expected_6dof(p):
    m, (ix, iy, iz), g = p.mass, p.inertia, p.g
    A = np.zeros((12, 12))
    A[0, 3] = A[1, 4] = A[2, 5] = 1
    A[3, 7] = -g
    A[4, 6] = g
    A[6, 9] = A[7, 10] = A[8, 11] = 1
    B = np.zeros((12, 4))
    B[5, 0] = -1 / m
    B[9, 1] = 1 / ix
    B[10, 2] = 1 / iy
    B[11, 3] = 1 / iz
    C = np.zeros((6, 12))
    for r, c in enumerate([0, 1, 2, 6, 7, 8]):
        C[r, c] = 1
    return A, B, C, np.zeros((6, 4))


@pytest.mark.parametrize("name,layout", ALL)
def test_mixer_and_hover(name, layout):
    p = PRESETS[name](layout)
    np.testing.assert_array_equal(ref.mixer(p), expected_mixer(p))
    assert ref.hover_force(p) == p.mass * p.g / 4


@pytest.mark.parametrize("name", PRESETS)
def test_plus_mixer_literal_conventions(name):
    p = PRESETS[name]()
    d, c = p.arm, p.yaw_coeff
    M = ref.mixer(p)
    F = np.array([0.3, 0.7, 1.1, 1.9])
    T, tx, ty, tz = M @ F
    assert T == pytest.approx(F.sum(), rel=1e-15)
    assert tx == pytest.approx(d * (F[1] - F[3]), rel=1e-14)
    assert ty == pytest.approx(d * (F[0] - F[2]), rel=1e-14)
    assert tz == pytest.approx(c * (-F[0] + F[1] - F[2] + F[3]), rel=1e-14)


@SETTINGS
@given(p=params_strategy, F=st.lists(st.floats(0.0, 10.0), min_size=4, max_size=4))
def test_x_layout_torques(p, F):
    p.layout = "x"
    F = np.array(F)
    a = p.arm / np.sqrt(2)
    T, tx, ty, tz = ref.mixer(p) @ F
    scale = max(1e-300, a * np.abs(F).sum())
    assert abs(T - F.sum()) <= 1e-14 * max(1.0, F.sum())
    assert abs(tx - a * (-F[0] + F[1] + F[2] - F[3])) <= 1e-14 * scale
    assert abs(ty - a * (F[0] + F[1] - F[2] - F[3])) <= 1e-14 * scale
    assert abs(tz - p.yaw_coeff * (-F[0] + F[1] - F[2] + F[3])) <= 1e-14 * max(
        1e-300, p.yaw_coeff * np.abs(F).sum())
    # the x layout is the plus layout turned 45 degrees right: rotor 1 at (a, a), 2 at (a, -a)...
    pos = np.array([[a, a], [a, -a], [-a, -a], [-a, a]])  # (x forward, y right)
    # thrust along -z at (x, y, 0): tau = r x f, f = (0, 0, -F) -> tau_x = -y F, tau_y = x F
    # torques can cancel to ~0: compare on the scale of the forces' moments, not of the result
    np.testing.assert_allclose([-(pos[:, 1] * F).sum(), (pos[:, 0] * F).sum()], [tx, ty], rtol=0, atol=1e-13 * scale)


@pytest.mark.parametrize("name,layout", ALL)
def test_model_6dof_entries(name, layout):
    p = PRESETS[name](layout)
    for got, want in zip(ref.model_6dof(p), expected_6dof(p)):
        np.testing.assert_array_equal(got, want)
    A, Br, C, D = ref.model_6dof(p, inputs="rotor")
    Ae, Be, Ce, De = expected_6dof(p)
    np.testing.assert_array_equal(A, Ae)
    np.testing.assert_array_equal(C, Ce)
    np.testing.assert_array_equal(D, De)
    close(Br, Be @ expected_mixer(p), rtol=1e-15)
    if layout == "plus":  # entry by entry
        m, (ix, iy, iz), d, c = p.mass, p.inertia, p.arm, p.yaw_coeff
        want = np.zeros((12, 4))
        want[5] = -1 / m
        want[9] = np.array([0, d, 0, -d]) / ix
        want[10] = np.array([d, 0, -d, 0]) / iy
        want[11] = np.array([-c, c, -c, c]) / iz
        close(Br, want, rtol=1e-15)


@pytest.mark.parametrize("name,layout", ALL)
def test_model_3dof_entries(name, layout):
    p = PRESETS[name](layout)
    A, B, C, D = ref.model_3dof(p)
    Ae = np.zeros((6, 6))
    Ae[0, 3] = Ae[1, 4] = Ae[2, 5] = 1
    np.testing.assert_array_equal(A, Ae)
    np.testing.assert_array_equal(C, np.hstack([np.eye(3), np.zeros((3, 3))]))
    np.testing.assert_array_equal(D, np.zeros((3, 4)))
    np.testing.assert_array_equal(B[:3], 0)
    (ix, iy, iz), d, c = p.inertia, p.arm, p.yaw_coeff
    if layout == "plus":
        np.testing.assert_array_equal(B[3], (d / ix) * np.array([0, 1, 0, -1]))
        np.testing.assert_array_equal(B[4], (d / iy) * np.array([1, 0, -1, 0]))
        np.testing.assert_array_equal(B[5], (c / iz) * np.array([-1, 1, -1, 1]))
    close(B[3:], expected_mixer(p)[1:] / np.array(p.inertia)[:, None], rtol=1e-15)


@SETTINGS
@given(p=params_strategy)
def test_models_random_params(p):
    for got, want in zip(ref.model_6dof(p), expected_6dof(p)):
        np.testing.assert_array_equal(got, want)
    _, Br, _, _ = ref.model_6dof(p, "rotor")
    close(Br, expected_6dof(p)[1] @ expected_mixer(p), rtol=1e-15)
    _, B3, _, _ = ref.model_3dof(p)
    # 3DOF rotor B = the attitude rows of the 6DOF rotor B
    close(B3[3:], Br[9:], rtol=1e-14)


def test_bad_names():
    with pytest.raises(ValueError):
        ref.mixer(f450(layout="h"))
    with pytest.raises(ValueError):
        ref.model_6dof(f450(), inputs="forces")
    with pytest.raises(ValueError):
        ref.discretize(*ref.model_6dof(f450()), 0.01, method="foh")


# ------------------------------------------------------------------------ discretization


def random_system(seed, n=5, m=2, p=3):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n)),
            rng.normal(size=(p, m)))


def systems():
    out = []
    for name, layout in ALL:
        p = PRESETS[name](layout)
        out.append(ref.model_6dof(p))
        out.append(ref.model_6dof(p, "rotor"))
        out.append(ref.model_3dof(p))
    out += [random_system(s) for s in range(3)]
    return out


@pytest.mark.parametrize("method,scipy_method", [("zoh", "zoh"), ("tustin", "bilinear"),
                                                 ("euler", "euler")])
@pytest.mark.parametrize("dt", [1e-3, 2e-2])
def test_discretize_vs_scipy(method, scipy_method, dt):
    for sys_ in systems():
        got = ref.discretize(*sys_, dt, method=method)
        want = ss.cont2discrete(sys_, dt, method=scipy_method)[:4]
        for g_, w_ in zip(got, want):
            close(g_, w_, rtol=1e-12)


def test_euler_definition():
    A, B, C, D = ref.model_6dof(f450())
    Ad, Bd, Cd, Dd = ref.discretize(A, B, C, D, 0.01, "euler")
    np.testing.assert_array_equal(Ad, np.eye(12) + 0.01 * A)
    np.testing.assert_array_equal(Bd, 0.01 * B)
    np.testing.assert_array_equal(Cd, C)
    np.testing.assert_array_equal(Dd, D)


def test_dsim_and_outputs_vs_dlsim():
    rng = np.random.default_rng(1)
    for A, B, C, D in systems():
        Ad, Bd, Cd, Dd = ref.discretize(A, B, C, D, 0.01)
        T = 50
        u = rng.normal(size=(T, B.shape[1]))
        x0 = rng.normal(size=A.shape[0])
        x = ref.dsim(Ad, Bd, u, x0)
        assert x.shape == (T + 1, A.shape[0])
        _, y_sp, x_sp = ss.dlsim((Ad, Bd, Cd, Dd, 0.01), u, x0=x0)
        close(x[:T], x_sp, rtol=1e-12)
        y = ref.outputs(Cd, Dd, x, u)
        assert y.shape == (T, C.shape[0])
        close(y, y_sp, rtol=1e-12)
        # one more step than dlsim returns
        close(x[T], Ad @ x[T - 1] + Bd @ u[T - 1], rtol=1e-14)


def test_batch_equals_loop_of_single_runs():
    rng = np.random.default_rng(2)
    Ad, Bd, C, D = ref.discretize(*ref.model_6dof(f450()), 1e-3)
    N, T = 5, 40
    X0 = rng.normal(size=(N, 12))
    U_shared = rng.normal(size=(T, 4))
    U_runs = rng.normal(size=(N, T, 4))
    Xs = ref.dsim_batch(Ad, Bd, U_shared, X0)
    Xr = ref.dsim_batch(Ad, Bd, U_runs, X0)
    assert Xs.shape == Xr.shape == (N, T + 1, 12)
    for i in range(N):
        close(Xs[i], ref.dsim(Ad, Bd, U_shared, X0[i]), rtol=1e-13)
        close(Xr[i], ref.dsim(Ad, Bd, U_runs[i], X0[i]), rtol=1e-13)
    close(ref.propagate_batch(Ad, Bd, U_runs, X0), Xr[:, -1], rtol=1e-14)
    # constant input with steps
    Xc = ref.dsim_batch(Ad, Bd, U_shared[0], X0, steps=T)
    close(Xc, ref.dsim_batch(Ad, Bd, np.tile(U_shared[0], (T, 1)), X0), rtol=1e-15)
    y = ref.outputs(C, D, Xr, U_runs)
    assert y.shape == (N, T, 6)
    close(y[2], ref.outputs(C, D, Xr[2], U_runs[2]), rtol=1e-15)
    # closed-loop autonomous propagation
    K = dlqr_gain(f450(), 1e-3)
    Acl = Ad - Bd @ K
    close(ref.propagate_batch_closed(Acl, X0, T),
          ref.dsim_batch(Acl, np.zeros((12, 4)), np.zeros((T, 4)), X0)[:, -1], rtol=1e-13)


# ------------------------------------------------------------------------------------ RK4


def test_rk4_equals_its_transition_matrices():
    rng = np.random.default_rng(3)
    A, B, _, _ = random_system(4)
    u = rng.normal(size=(30, 2))
    x0 = rng.normal(size=5)
    Phi, Gam = ref.rk4_transition(A, B, 0.01)
    close(ref.rk4(A, B, u, x0, 0.01), ref.dsim(Phi, Gam, u, x0), rtol=1e-12)
    # batch over runs equals single runs
    X0 = rng.normal(size=(3, 5))
    U = rng.normal(size=(3, 30, 2))
    xb = ref.rk4(A, B, U, X0, 0.01)
    assert xb.shape == (3, 31, 5)
    for i in range(3):
        close(xb[i], ref.rk4(A, B, U[i], X0[i], 0.01), rtol=1e-13)


def test_rk4_order_four_vs_exact_zoh():
    p = f450()
    A, B, _, _ = ref.model_6dof(p)
    K = lqr_gain(p)
    Acl = A - B @ K  # not nilpotent, so RK4 is not exact
    x0 = np.array([1.0, -0.5, 0.3] + [0.0] * 3 + [0.1, -0.1, 0.2] + [0.0] * 3)
    u_const = np.array([0.2, 1e-3, -1e-3, 5e-4])
    rho = np.max(np.abs(np.linalg.eigvals(Acl)))
    dts = [1.6 / rho / 2**i for i in range(4)]  # h |lambda| from 1.6 down to 0.2
    t_end = 64 * dts[0]
    errors = []
    for dt in dts:
        T = int(round(t_end / dt))
        u = np.tile(u_const, (T, 1))
        x_rk = ref.rk4(Acl, B, u, x0, dt)
        Ad, Bd, _, _ = ref.discretize(Acl, B, np.zeros((1, 12)), np.zeros((1, 4)), dt)
        x_ex = ref.dsim(Ad, Bd, u, x0)  # exact for inputs held per step
        errors.append(np.max(np.abs(x_rk[-1] - x_ex[-1])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.2), orders


@pytest.mark.parametrize("name,layout", ALL)
def test_rk4_exact_on_paper_model(name, layout):
    """A of the 6DOF model is nilpotent (A^4 = 0), so RK4 equals the exact ZOH solution."""
    A, B, C, D = ref.model_6dof(PRESETS[name](layout), "rotor")
    assert np.all(np.linalg.matrix_power(A, 4) == 0)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(200, 4)) * 1e-3
    x0 = rng.normal(size=12) * 0.1
    Ad, Bd, _, _ = ref.discretize(A, B, C, D, 1e-2)
    close(ref.rk4(A, B, u, x0, 1e-2), ref.dsim(Ad, Bd, u, x0), rtol=1e-11)


# ------------------------------------------------------------------------------ nonlinear


def test_rotation_and_euler_rate_helpers():
    phi, theta, psi = 0.3, -0.4, 1.2
    cf, sf, ct, stt, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                               np.cos(psi), np.sin(psi))
    Rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    Ry = np.array([[ct, 0, stt], [0, 1, 0], [-stt, 0, ct]])
    Rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    R = ref.rotation_matrix(phi, theta, psi)
    close(R, Rz @ Ry @ Rx, rtol=1e-15)
    close(R.T @ R, np.eye(3), rtol=1e-14)
    # the derivative uses the third column of R for the thrust direction
    x = np.zeros(12)
    x[6:9] = phi, theta, psi
    T = 3.0
    p = f450()
    F = np.full(4, T / 4)
    dx = ref.nl_derivative(p, x, F)
    close(dx[3:6], np.array([0, 0, p.g]) + R @ np.array([0, 0, -T]) / p.mass, rtol=1e-14)
    # Euler rates: W maps body rates to Euler-angle rates, W^-1 is the standard inverse
    Wm = ref.euler_rate_matrix(phi, theta)
    Winv = np.array([[1, 0, -stt], [0, cf, sf * ct], [0, -sf, cf * ct]])
    close(Wm @ Winv, np.eye(3), rtol=1e-14)
    x[9:12] = 0.5, -0.2, 0.7
    close(ref.nl_derivative(p, x, F)[6:9], Wm @ x[9:12], rtol=1e-14)
    # batched helper shapes
    assert ref.rotation_matrix(np.zeros(5), np.zeros(5), np.zeros(5)).shape == (5, 3, 3)


@pytest.mark.parametrize("name,layout", ALL)
def test_hover_stays_at_rest(name, layout):
    p = PRESETS[name](layout)
    F = np.full(4, ref.hover_force(p))
    dx = ref.nl_derivative(p, np.zeros(12), F)
    assert np.max(np.abs(dx)) <= 1e-15 * p.g
    x = ref.nl_rk4(p, np.tile(F, (500, 1)), np.zeros(12), 2e-3)
    assert x.shape == (501, 12)
    assert np.max(np.abs(x)) < 1e-12


@pytest.mark.parametrize("name", PRESETS)
def test_free_fall(name):
    p = PRESETS[name]()
    rng = np.random.default_rng(6)
    x0 = np.zeros(12)
    x0[6:9] = rng.normal(size=3) * 0.3  # any attitude: no thrust means no force but gravity
    dx = ref.nl_derivative(p, x0, np.zeros(4))
    assert dx[5] == p.g and dx[3] == 0 and dx[4] == 0
    dt, T = 1e-2, 100
    x = ref.nl_rk4(p, np.zeros((T, 4)), x0, dt)
    t = dt * np.arange(T + 1)
    close(x[:, 2], 0.5 * p.g * t**2, rtol=1e-13)
    close(x[:, 5], p.g * t, rtol=1e-13)
    close(x[:, 6:9], np.tile(x0[6:9], (T + 1, 1)), rtol=1e-15)


def test_torque_free_spin_conserves_momentum_and_energy():
    """Zero forces (zero torque), asymmetric random inertias: |I w| and w.I w / 2 are conserved.
    25 random vehicles run as one batch with per-run inertia."""
    rng = np.random.default_rng(11)
    N = 25
    I = rng.uniform(1e-3, 1e-2, size=(N, 3))
    p = {"mass": 0.5, "arm": 0.2, "inertia": I, "yaw_coeff": 0.03, "g": G,
         "max_rotor_force": None, "layout": "plus"}
    x0 = np.zeros((N, 12))
    x0[:, 9:12] = rng.uniform(-3, 3, size=(N, 3))
    dt, T = 1e-3, 1000
    x = ref.nl_rk4(p, np.zeros((T, 4)), x0, dt)
    w = x[:, :, 9:12]
    L = np.linalg.norm(I[:, None, :] * w, axis=2)
    E = 0.5 * np.sum(I[:, None, :] * w**2, axis=2)
    assert np.max(np.abs(L / L[:, :1] - 1)) < 1e-9
    assert np.max(np.abs(E / E[:, :1] - 1)) < 1e-9
    # the rates really do change (the test is not trivial)
    assert np.max(np.abs(w[:, -1] - w[:, 0])) > 0.1
    # and one run equals the same vehicle on its own
    p3 = make_params(0.5, 0.2, I[3], 0.03)
    close(x[3], ref.nl_rk4(p3, np.zeros((T, 4)), x0[3], dt), rtol=1e-13)


@pytest.mark.parametrize("name,layout", ALL)
def test_pure_yaw_torque(name, layout):
    p = PRESETS[name](layout)
    tau_z = 1e-3 * p.mass * p.arm
    F = np.linalg.solve(ref.mixer(p), [p.mass * p.g, 0, 0, tau_z])
    T = 500
    x = ref.nl_rk4(p, np.tile(F, (T, 1)), np.zeros(12), 2e-3)
    others = [i for i in range(12) if i not in (8, 11)]
    r_expected = tau_z / p.inertia[2] * 2e-3 * np.arange(T + 1)
    close(x[:, 11], r_expected, rtol=1e-10)
    assert np.max(np.abs(x[:, others])) <= 1e-12 * max(1.0, np.max(np.abs(x[:, 8])))
    assert abs(x[-1, 8]) > 0


@pytest.mark.parametrize("name,layout", ALL)
def test_jacobian_at_hover_equals_linear_rotor_model(name, layout):
    p = PRESETS[name](layout)
    A, B, _, _ = ref.model_6dof(p, "rotor")
    Aj, Bj = ref.nl_jacobian(p, eps=1e-6)
    np.testing.assert_allclose(Aj, A, rtol=0, atol=1e-6 * np.max(np.abs(A)))
    np.testing.assert_allclose(Bj, B, rtol=0, atol=1e-6 * np.max(np.abs(B)))
    # the structural zeros are exact zeros (or nearly so) in the numeric Jacobian
    assert np.max(np.abs(Aj[A == 0])) < 1e-6


@pytest.mark.parametrize("layout", ["plus", "x"])
def test_small_amplitude_linear_vs_nonlinear(layout):
    """From a tilt eps, linear and nonlinear trajectories differ by O(eps^2)."""
    p = f450(layout)
    A, B, _, _ = ref.model_6dof(p, "rotor")
    K = lqr_gain(p)
    diffs = []
    for eps in (1e-3, 5e-4):
        x0 = np.zeros(12)
        x0[6], x0[7] = eps, -eps
        x0[11] = eps
        T = 250
        F = np.tile(np.full(4, ref.hover_force(p)), (T, 1))
        xn = ref.nl_rk4(p, F, x0, 2e-3)
        xl = ref.rk4(A, B, np.zeros((T, 4)), x0, 2e-3)
        diffs.append(np.max(np.abs(xn - xl)))
    del K
    ratio = diffs[0] / diffs[1]
    assert 3.5 < ratio < 4.5, ratio


def test_nl_batch_and_per_run_parameters():
    rng = np.random.default_rng(7)
    N = 6
    p = crazyflie()
    mass = p.mass * rng.uniform(0.8, 1.2, N)
    inertia = np.array(p.inertia) * rng.uniform(0.8, 1.2, (N, 3))
    arm = p.arm * rng.uniform(0.9, 1.1, N)
    per_run = dict(mass=mass, inertia=inertia, arm=arm, yaw_coeff=np.full(N, p.yaw_coeff),
                   g=np.full(N, p.g), max_rotor_force=np.full(N, 0.09), layout="plus")
    singles = [make_params(mass[i], arm[i], inertia[i], p.yaw_coeff, max_rotor_force=0.09)
               for i in range(N)]
    X = rng.normal(size=(N, 12)) * 0.3
    F = rng.uniform(0.0, 0.1, size=(N, 4))
    d_batch = ref.nl_derivative(per_run, X, F)
    assert d_batch.shape == (N, 12)
    for i in range(N):
        close(d_batch[i], ref.nl_derivative(singles[i], X[i], F[i]), rtol=1e-14)
        W = ref.mixer(singles[i]) @ F[i]
        close(d_batch[i], ref.nl_derivative_wrench(singles[i], X[i], W), rtol=1e-14)
    T = 50
    Fs = rng.uniform(-0.02, 0.13, size=(N, T, 4))  # some need clipping
    xb = ref.nl_rk4(per_run, Fs, X, 2e-3)
    assert xb.shape == (N, T + 1, 12)
    for i in range(N):
        xi = ref.nl_rk4(singles[i], Fs[i], X[i], 2e-3)
        close(xb[i], xi, rtol=1e-12)
        # clipping each step equals pre-clipped forces without a limit
        nolim = make_params(mass[i], arm[i], inertia[i], p.yaw_coeff)
        close(xi, ref.nl_rk4(nolim, np.clip(Fs[i], 0, 0.09), X[i], 2e-3), rtol=1e-14)
    close(ref.nl_propagate(per_run, Fs, X, 2e-3), xb[:, -1], rtol=1e-14)
    # shared forces with a batch of states; constant forces with steps
    xs = ref.nl_propagate(p, Fs[0], X, 2e-3)
    close(xs[3], ref.nl_rk4(p, Fs[0], X[3], 2e-3)[-1], rtol=1e-13)
    xc = ref.nl_propagate(p, Fs[0, 0], X, 2e-3, steps=T)
    close(xc, ref.nl_propagate(p, np.tile(Fs[0, 0], (T, 1)), X, 2e-3), rtol=1e-15)


def test_clip_forces():
    p = crazyflie()
    F = np.array([-0.1, 0.05, 0.2, 0.1125])
    np.testing.assert_array_equal(ref.clip_forces(p, F), [0.0, 0.05, 0.1125, 0.1125])
    np.testing.assert_array_equal(ref.clip_forces(f450(), F * 100), [0.0, 5.0, 20.0, 11.25])
    per = {**vars(p), "max_rotor_force": np.array([0.1, np.inf])}
    np.testing.assert_array_equal(ref.clip_forces(per, np.array([F, F]) * 2),
                                  [[0, 0.1, 0.1, 0.1], [0, 0.1, 0.4, 0.225]])


def test_singular_pitch_returns_quietly():
    """Near theta = pi/2 the reference returns what IEEE arithmetic gives, without warnings."""
    p = f450()
    x = np.zeros(12)
    x[7] = np.pi / 2
    x[9:12] = 1.0
    dx = ref.nl_derivative(p, x, np.full(4, 1.0))
    assert abs(dx[8]) > 1e15
    x[7] = np.nan
    assert np.isnan(ref.nl_derivative(p, x, np.full(4, 1.0))[6])


# ---------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
@pytest.mark.parametrize("design", ["care", "dare"])
def test_closed_loop_converges_from_1m_offset(plant, design):
    p = f450()
    dt = 2e-3
    Q = np.diag([10.0] * 3 + [1.0] * 3 + [10.0] * 3 + [1.0] * 3)
    K = lqr_gain(p, Q) if design == "care" else dlqr_gain(p, dt, Q)
    # run 0: from a 1 m offset in x, y, z to the origin; run 1: from rest to a setpoint
    target = np.array([1.0, -2.0, -0.5, 0.3])
    x0 = np.zeros((2, 12))
    x0[0, :3] = 1.0
    x_ref = np.array([[np.zeros(4)], [target]])  # (N, 1, 4): per-run constant setpoints
    T = 3000
    res = ref.closed_loop(p, K, x0, x_ref, dt, T, plant=plant)
    assert res.x.shape == (2, T + 1, 12) and res.u.shape == (2, T, 4)
    assert res.F.shape == (2, T, 4) and res.saturated.shape == (2, T, 4)
    assert np.linalg.norm(res.x[0, -1]) < 1e-3 * np.linalg.norm(res.x[0, 0])
    assert np.all(res.F >= 0)
    close(res.x[1, -1, [0, 1, 2, 8]], target, rtol=1e-3)
    assert np.max(np.abs(res.x[1, -1, [3, 4, 5, 6, 7, 9, 10, 11]])) < 1e-2


def rk4_closed_matrices(p, K, dt):
    A, B, _, _ = ref.model_6dof(p)
    Phi, Gam = ref.rk4_transition(A, B, dt)
    return Phi - Gam @ K


@pytest.mark.parametrize("name,layout", ALL)
def test_closed_loop_linear_equals_dsim_of_closed_matrices(name, layout):
    p = PRESETS[name](layout, max_rotor_force=None)
    dt, T = 2e-3, 300
    K = lqr_gain(p)
    rng = np.random.default_rng(8)
    X0 = rng.normal(size=(3, 12)) * 1e-3  # small: no clipping
    res = ref.closed_loop(p, K, X0, np.zeros(12), dt, T, plant="linear")
    assert not res.saturated.any()
    Acl = rk4_closed_matrices(p, K, dt)
    for i in range(3):
        close(res.x[i], ref.dsim(Acl, np.zeros((12, 4)), np.zeros((T, 4)), X0[i]), rtol=1e-12)
        # replaying the commanded U through the linear RK4 gives the same trajectory
        A, B, _, _ = ref.model_6dof(p)
        close(res.x[i], ref.rk4(A, B, res.u[i], X0[i], dt), rtol=1e-12)
        close(res.u[i], -res.x[i, :-1] @ K.T, rtol=1e-12)
    # exact ZOH linear plant equals dsim(Ad - Bd K)
    resz = ref.closed_loop(p, K, X0, np.zeros(12), dt, T, plant="linear", linear_method="zoh")
    Ad, Bd, _, _ = ref.discretize(*ref.model_6dof(p), dt)
    close(resz.x[1], ref.dsim(Ad - Bd @ K, np.zeros((12, 4)), np.zeros((T, 4)), X0[1]),
          rtol=1e-12)
    # the batch result equals the propagation of the closed-loop matrix
    close(ref.closed_loop_final(p, K, X0, np.zeros(4), dt, T, plant="linear"),
          ref.propagate_batch_closed(Acl, X0, T), rtol=1e-12)


def test_closed_loop_control_every_and_feedforward():
    p = f450()
    dt, T, c = 2e-3, 120, 4
    K = lqr_gain(p)
    x0 = np.zeros(12)
    x0[0] = 1e-3
    ff = np.array([1e-4, 0.0, 0.0, 1e-6])
    res = ref.closed_loop(p, K, x0, np.zeros(4), dt, T, plant="linear", control_every=c,
                          feedforward=ff)
    # U is held for c steps and is -K x + ff at each update
    for k in range(T):
        j = (k // c) * c
        close(res.u[k], -K @ res.x[j] + ff, rtol=1e-12)
    # equivalent discrete system: c RK4 steps with the input held
    A, B, _, _ = ref.model_6dof(p)
    Phi, Gam = ref.rk4_transition(A, B, dt)
    Phic = np.linalg.matrix_power(Phi, c)
    Gamc = sum(np.linalg.matrix_power(Phi, i) for i in range(c)) @ Gam
    xs = ref.dsim(Phic - Gamc @ K, Gamc, np.tile(ff, (T // c, 1)), x0)
    close(res.x[::c], xs, rtol=1e-11)


def test_closed_loop_reference_series():
    p = f450()
    dt, T = 2e-3, 50
    K = lqr_gain(p)
    ref_series = np.zeros((T, 4))
    ref_series[:, 0] = np.linspace(0, 1e-3, T)
    res = ref.closed_loop(p, K, np.zeros(12), ref_series, dt, T, plant="linear")
    full = np.zeros((T, 12))
    full[:, 0] = ref_series[:, 0]
    close(res.u, -(res.x[:-1] - full) @ K.T, rtol=1e-12)
    # per-run constant setpoints (N, 1, 4)
    per_run = np.array([[[1e-3, 0, 0, 0]], [[0, 2e-3, 0, 0]]])
    rb = ref.closed_loop(p, K, np.zeros(12), per_run, dt, T, plant="linear")
    assert rb.x.shape == (2, T + 1, 12)
    close(rb.x[1], ref.closed_loop(p, K, np.zeros(12), per_run[1, 0], dt, T, "linear").x,
          rtol=1e-12)


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_closed_loop_true_parameters_per_run(plant):
    p = crazyflie()
    dt, T = 2e-3, 200
    K = lqr_gain(p)
    rng = np.random.default_rng(9)
    N = 4
    mass = p.mass * rng.uniform(0.9, 1.1, N)
    inertia = np.array(p.inertia) * rng.uniform(0.9, 1.1, (N, 3))
    fmax = np.array([0.1125, 0.09, 0.1, np.inf])
    X0 = rng.normal(size=(N, 12)) * 0.2
    per_run = {"mass": mass, "inertia": inertia, "max_rotor_force": fmax}
    res = ref.closed_loop(p, K, X0, np.zeros(4), dt, T, plant=plant, p_true=per_run)
    singles = [make_params(mass[i], p.arm, inertia[i], p.yaw_coeff,
                           max_rotor_force=None if np.isinf(fmax[i]) else fmax[i])
               for i in range(N)]
    res_list = ref.closed_loop(p, K, X0, np.zeros(4), dt, T, plant=plant, p_true=singles)
    close(res_list.x, res.x, rtol=1e-14)
    assert res.saturated.any()
    for i in range(N):
        r1 = ref.closed_loop(p, K, X0[i], np.zeros(4), dt, T, plant=plant, p_true=singles[i])
        close(res.x[i], r1.x, rtol=1e-12)
        np.testing.assert_array_equal(res.saturated[i], r1.saturated)
    # saturation mask matches the allocation of the nominal mixer and the clipping
    Minv = np.linalg.inv(ref.mixer(p))
    F_raw = (res.u + np.array([p.mass * p.g, 0, 0, 0])) @ Minv.T
    close(res.F, np.clip(F_raw, 0, fmax[:, None, None]), rtol=1e-12)
    np.testing.assert_array_equal(res.saturated, (F_raw < 0) | (F_raw > fmax[:, None, None]))
    # the nonlinear plant is the true vehicle driven by the applied forces
    if plant == "nonlinear":
        close(res.x[2], ref.nl_rk4(singles[2], res.F[2], X0[2], dt), rtol=1e-12)
    else:
        A, B, _, _ = ref.model_6dof(singles[2])
        Mt = ref.mixer(singles[2])
        w = res.F[2] @ Mt.T - np.array([mass[2] * p.g, 0, 0, 0])
        close(res.x[2], ref.rk4(A, B, w, X0[2], dt), rtol=1e-12)


def test_closed_loop_large_tilt_saturates():
    p = crazyflie()
    K = lqr_gain(p)
    x0 = np.zeros(12)
    x0[6] = 1.2
    res = ref.closed_loop(p, K, x0, np.zeros(4), 2e-3, 100)
    assert res.saturated.any()
    assert np.all(res.F <= 0.1125) and np.all(res.F >= 0)


# ---------------------------------------------------------------------------- Monte Carlo


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_montecarlo_equals_closed_loop(plant):
    p = f450(max_rotor_force=2.0)
    K = lqr_gain(p)
    rng = np.random.default_rng(10)
    N, T, dt = 8, 150, 2e-3
    samples = {
        "mass": p.mass * rng.uniform(0.9, 1.1, N),
        "inertia": np.array(p.inertia) * rng.uniform(0.9, 1.1, (N, 3)),
        "arm": p.arm * rng.uniform(0.95, 1.05, N),
        "yaw_coeff": p.yaw_coeff * rng.uniform(0.95, 1.05, N),
        "max_rotor_force": rng.uniform(1.2, 2.0, N),
        "x0": rng.normal(size=(N, 12)) * np.array([0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3),
    }
    res = ref.montecarlo(p, K, samples, np.zeros(4), dt, T, plant=plant)
    p_true = {k: v for k, v in samples.items() if k != "x0"}
    cl = ref.closed_loop(p, K, samples["x0"], np.zeros(4), dt, T, plant=plant, p_true=p_true)
    close(res.final, cl.x[:, -1], rtol=1e-14)
    assert res.mean.shape == res.std.shape == res.min.shape == res.max.shape == (T + 1, 12)
    close(res.mean, cl.x.mean(axis=0), rtol=1e-12)
    close(res.std, cl.x.std(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(res.min, cl.x.min(axis=0))
    np.testing.assert_array_equal(res.max, cl.x.max(axis=0))
    close(res.mean[-1], res.final.mean(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(res.count, N)
    assert not res.diverged.any()
    np.testing.assert_array_equal(res.saturated_steps, cl.saturated.any(axis=2).sum(axis=1))
    close(res.t, dt * np.arange(T + 1), rtol=1e-15)


def test_montecarlo_envelope_freezes_and_excludes():
    p = f450(max_rotor_force=1.5)
    K = lqr_gain(p)
    N, T = 4, 300
    x0 = np.zeros((N, 12))
    x0[:, 0] = [0.1, 0.2, 0.3, 0.0]
    x0[3, 7] = 1.4  # far beyond the envelope from the start
    res = ref.montecarlo(p, K, {"x0": x0}, np.zeros(4), 2e-3, T,
                         envelope={"theta_max": 1.0, "position_max": 100.0})
    assert res.diverged.tolist() == [False, False, False, True]
    assert res.diverged_step[3] == 0
    np.testing.assert_array_equal(res.count, 3)
    np.testing.assert_array_equal(res.final[3], x0[3])
    cl = ref.closed_loop(p, K, x0[:3], np.zeros(4), 2e-3, T)
    close(res.mean, cl.x.mean(axis=0), rtol=1e-12)
    close(res.final[:3], cl.x[:, -1], rtol=1e-14)
    # every run out of the envelope: statistics are NaN, without warnings
    res2 = ref.montecarlo(p, K, {"x0": x0[3:]}, np.zeros(4), 2e-3, 5, envelope={})
    res3 = ref.montecarlo(p, K, {"x0": x0[3:]}, np.zeros(4), 2e-3, 5,
                          envelope={"theta_max": 1.0})
    assert res2.count[0] == 1 and res3.count[0] == 0 and np.isnan(res3.mean).all()
