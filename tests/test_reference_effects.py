"""Tests of the vehicle effects of the plain NumPy reference (docs/effects.md: motors, drag, wind)
against closed forms, physics and scipy. Like tests/test_reference.py they do not import quadrs:
the reference package is loaded straight from its path, so they pass without the Rust extension."""

import importlib.util
import pathlib
import sys
import types

import numpy as np
import pytest
import scipy.integrate as si
import scipy.linalg as sl
import scipy.signal as ss

_REF_DIR = pathlib.Path(__file__).parents[1] / "python" / "quadrs" / "reference"
_spec = importlib.util.spec_from_file_location(
    "quadrs_reference_effects", _REF_DIR / "__init__.py", submodule_search_locations=[str(_REF_DIR)]
)
ref = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = ref  # the package's relative imports find their parent here
_spec.loader.exec_module(ref)
fx = ref.effects

G = 9.81
ZERO_EFFECTS = dict(motor_tau=0.0, drag=(0.0, 0.0, 0.0), drag_quadratic=0.0, angular_drag=(0.0, 0.0, 0.0))


def f450(layout="plus", **kw):
    base = dict(mass=0.468, arm=0.225, inertia=(4.856e-3, 4.856e-3, 8.801e-3), yaw_coeff=1.140e-7 / 2.980e-6,
                g=G, max_rotor_force=None, layout=layout)
    base.update(kw)
    return types.SimpleNamespace(**base)


def close(a, b, rtol=1e-12):
    """|a - b| <= rtol * max(|b|) elementwise."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def lqr_gain(p):
    """LQR of the reference's 6DOF model (torques weighted so that the fast poles stay well inside
    the stability region of the 10 ms steps used here)."""
    A, B, _, _ = ref.model_6dof(p)
    Q = np.diag([10.0] * 3 + [1.0] * 3 + [10.0] * 3 + [1.0] * 3)
    R = np.diag([1.0, 100.0, 100.0, 100.0])
    S = sl.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ S)


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def count_calls(monkeypatch, name):
    """Count the calls of the effects module's function ``name`` (proves the effects path ran)."""
    calls = []
    orig = getattr(fx, name)

    def wrapped(*a, **k):
        calls.append(1)
        return orig(*a, **k)

    monkeypatch.setattr(fx, name, wrapped)
    return calls


# ------------------------------------------------------------------- effects off: same bits


def _results_equal(a, b):
    if isinstance(a, tuple):
        assert len(a) == len(b)
        for u, v in zip(a, b):
            _results_equal(u, v)
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype
        assert np.array_equal(a, b)


def test_zero_effects_nonlinear_same_bits(monkeypatch):
    p = f450(max_rotor_force=2.5)
    pz = f450(max_rotor_force=2.5, **ZERO_EFFECTS)
    pz_map = dict(vars(pz))
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 12)) * 0.3
    F = rng.uniform(0.0, 3.0, (5, 4))
    Fs = rng.uniform(0.0, 3.0, (40, 4))
    calls = count_calls(monkeypatch, "_effects_derivative")
    for q in (pz, pz_map):
        _results_equal(ref.nl_derivative(q, x, F), ref.nl_derivative(p, x, F))
        _results_equal(ref.nl_derivative(q, x[0], F[0]), ref.nl_derivative(p, x[0], F[0]))
        W = F @ ref.mixer(p).T
        _results_equal(ref.nl_derivative_wrench(q, x, W), ref.nl_derivative_wrench(p, x, W))
        _results_equal(ref.nl_rk4(q, Fs, x, 0.01), ref.nl_rk4(p, Fs, x, 0.01))
        _results_equal(ref.nl_rk4(q, Fs, x[1], 0.01), ref.nl_rk4(p, Fs, x[1], 0.01))
        _results_equal(ref.nl_propagate(q, Fs, x, 0.01), ref.nl_propagate(p, Fs, x, 0.01))
        _results_equal(ref.nl_jacobian(q), ref.nl_jacobian(p))
        # per-run parameters
        per = dict(pz_map, mass=rng.uniform(0.4, 0.5, 5), drag=np.zeros((5, 3)), motor_tau=np.zeros(5))
        per_plain = {k: v for k, v in per.items() if k not in ZERO_EFFECTS}
        _results_equal(ref.nl_rk4(per, Fs, x, 0.01), ref.nl_rk4(per_plain, Fs, x, 0.01))
    # a wind with every drag coefficient zero is not felt
    _results_equal(ref.nl_rk4(p, Fs, x, 0.01, wind=rng.normal(size=(40, 3))), ref.nl_rk4(p, Fs, x, 0.01))
    _results_equal(ref.nl_derivative(p, x, F, wind=[3.0, -1.0, 0.5]), ref.nl_derivative(p, x, F))
    assert len(calls) > 100  # the effects code path ran


@pytest.mark.parametrize("plant,method", [("nonlinear", "rk4"), ("linear", "rk4"), ("linear", "zoh")])
def test_zero_effects_closed_loop_and_montecarlo_same_bits(plant, method):
    p = f450(max_rotor_force=2.0)
    pz = f450(max_rotor_force=2.0, **ZERO_EFFECTS)
    K = lqr_gain(p)
    rng = np.random.default_rng(2)
    N, T, dt = 4, 60, 0.01
    x0 = rng.normal(size=(N, 12)) * 0.2
    kw = dict(plant=plant, linear_method=method, control_every=2)
    plain = ref.closed_loop(p, K, x0, np.zeros(4), dt, T, **kw)
    assert plain.saturated.any()
    cl = ref.loop._make_closed_loop(pz, K, x0, np.zeros(4), dt, T, plant, None, 2, None, method)
    assert type(cl) is ref.loop._EffectsClosedLoop
    _results_equal(tuple(ref.closed_loop(pz, K, x0, np.zeros(4), dt, T, **kw)), tuple(plain))
    _results_equal(tuple(ref.closed_loop(p, K, x0, np.zeros(4), dt, T, wind=np.ones((T, 3)), **kw)), tuple(plain))
    # per-run parameters from a list (the per-run products differ in rounding from the shared ones)
    _results_equal(tuple(ref.closed_loop(p, K, x0, np.zeros(4), dt, T, p_true=[pz] * N, **kw)),
                   tuple(ref.closed_loop(p, K, x0, np.zeros(4), dt, T, p_true=[p] * N, **kw)))
    _results_equal(ref.closed_loop_final(pz, K, x0, np.zeros(4), dt, T, **kw),
                   ref.closed_loop_final(p, K, x0, np.zeros(4), dt, T, **kw))
    mass = rng.uniform(0.45, 0.5, N)
    plain_mc = ref.montecarlo(p, K, {"mass": mass, "x0": x0}, np.zeros(4), dt, T, **kw)
    samples = {"mass": mass, "x0": x0, "motor_tau": np.zeros(N), "drag": np.zeros((N, 3)),
               "drag_quadratic": np.zeros(N), "angular_drag": np.zeros((N, 3)), "wind": np.ones((N, T, 3))}
    _results_equal(tuple(ref.montecarlo(p, K, samples, np.zeros(4), dt, T, **kw)), tuple(plain_mc))


# ------------------------------------------------------------------------------------- motors


@pytest.mark.parametrize("ratio", [0.01, 0.1, 1.0, 10.0])
@pytest.mark.parametrize("inputs", ["rotor", "wrench"])
def test_motor_step_response_exact(ratio, inputs):
    tau = 0.02
    dt = ratio * tau
    p = f450(motor_tau=tau)
    T = 60
    F0 = np.array([0.5, 0.7, 0.9, 1.1])
    Fc = np.array([2.0, 1.5, 0.25, 1.0])
    x0 = np.concatenate([np.zeros(12), F0])
    u = Fc if inputs == "rotor" else ref.mixer(p) @ Fc
    x = ref.nl_rk4(p, u, x0, dt, steps=T, inputs=inputs)
    assert x.shape == (T + 1, 16)
    t = dt * np.arange(T + 1)
    expected = Fc + (F0 - Fc) * np.exp(-t[:, None] / tau)
    close(x[:, 12:16], expected, rtol=1e-12)
    close(x[:, 12:16], ref.motor_response(F0, Fc, t[:, None], tau), rtol=1e-12)
    # and the final states of nl_propagate are the last row
    close(ref.nl_propagate(p, u, x0, dt, steps=T, inputs=inputs), x[-1], rtol=1e-14)


@pytest.mark.parametrize("ratio", [0.01, 1.0, 10.0])
def test_motor_stage_times(ratio):
    # equal forces on all four rotors, level attitude: no torque, the attitude stays level and
    # z'' = g - sum F(t) / m depends on time only, so one RK4 step is Simpson's rule on the
    # produced forces at 0, dt/2 (twice) and dt
    tau = 0.03
    dt = ratio * tau
    p = f450(motor_tau=tau)
    F0, Fc = 0.4, 1.6
    x0 = np.concatenate([np.zeros(12), np.full(4, F0)])
    T = 8
    x = ref.nl_rk4(p, np.full(4, Fc), x0, dt, steps=T)
    assert np.all(x[:, 6:12] == 0.0)

    def acc(t, Fstart):
        return G - 4.0 * (Fc + (Fstart - Fc) * np.exp(-t / tau)) / p.mass

    for k in range(T):
        Fk = x[k, 12]
        dv = dt / 6.0 * (acc(0.0, Fk) + 4.0 * acc(dt / 2, Fk) + acc(dt, Fk))
        close(x[k + 1, 5] - x[k, 5], np.array(dv), rtol=1e-12)


def test_motor_defaults_derivative_and_mixed_runs():
    tau = 0.05
    p = f450(motor_tau=tau)
    hover = p.mass * G / 4
    # a 12-column x0 starts the produced forces at hover: hovering stays at rest
    x = ref.nl_rk4(p, np.full(4, hover), np.zeros(12), 0.01, steps=20)
    assert x.shape == (21, 16)
    assert np.all(x[:, 12:16] == hover) and np.max(np.abs(x[:, :12])) < 1e-14
    # derivative: the body feels the produced forces, F' = (F_c - F) / tau
    rng = np.random.default_rng(3)
    x16 = np.concatenate([rng.normal(size=12) * 0.3, rng.uniform(0.5, 2.0, 4)])
    Fc = rng.uniform(0.5, 2.0, 4)
    d = ref.nl_derivative(p, x16, Fc)
    assert d.shape == (16,)
    close(d[:12], ref.nl_derivative(f450(), x16[:12], x16[12:16]), rtol=1e-14)
    close(d[12:], (Fc - x16[12:16]) / tau, rtol=1e-14)
    W = ref.mixer(p) @ Fc
    close(ref.nl_derivative_wrench(p, x16, W), d, rtol=1e-12)
    with pytest.raises(ValueError, match="^x: "):
        ref.nl_derivative(p, x16[:12], Fc)
    with pytest.raises(ValueError, match="^x0: "):
        ref.nl_rk4(f450(), np.full(4, hover), x16, 0.01, steps=2)
    # per run: a run with motor_tau = 0 flies the rigid body (instant rotors), the others lag
    Fs = rng.uniform(0.5, 2.0, (30, 4))
    per = dict(vars(f450()), motor_tau=np.array([0.0, tau]))
    xs = ref.nl_rk4(per, Fs, np.zeros(12), 0.01)
    assert xs.shape == (2, 31, 16)
    close(xs[0, :, :12], ref.nl_rk4(f450(), Fs, np.zeros(12), 0.01), rtol=1e-14)
    np.testing.assert_array_equal(xs[0, 1:, 12:16], Fs)
    close(xs[1], ref.nl_rk4(p, Fs, np.zeros(12), 0.01), rtol=1e-14)


# --------------------------------------------------------------------------------------- drag


def test_drag_force_frames_and_wind():
    k = np.array([0.3, 0.2, 0.1])
    c = 0.02
    kw = np.array([1e-3, 2e-3, 3e-3])
    p = f450(drag=tuple(k), drag_quadratic=c, angular_drag=tuple(kw))
    rng = np.random.default_rng(4)
    x = rng.normal(size=12)
    wind = rng.normal(size=3)
    R = ref.rotation_matrix(*x[6:9])
    vr = x[3:6] - wind
    F, tau = ref.drag_wrench(p, x, wind)
    # body-frame rotor drag is -diag(k) times the body-frame air velocity
    close(R.T @ (F + c * np.linalg.norm(vr) * vr), -k * (R.T @ vr), rtol=1e-14)
    close(tau, -kw * x[9:12], rtol=1e-14)
    # moving with the air: no drag force
    x2 = x.copy()
    x2[3:6] = wind
    assert np.max(np.abs(ref.drag_wrench(p, x2, wind)[0])) < 1e-15
    # the derivative is the rigid body plus the drag
    Fr = rng.uniform(0.5, 2.0, 4)
    d = ref.nl_derivative(p, x, Fr, wind=wind)
    d0 = ref.nl_derivative(f450(), x, Fr)
    close(d[3:6] - d0[3:6], F / p.mass, rtol=1e-12)
    close(d[9:12] - d0[9:12], tau / np.array(p.inertia), rtol=1e-12)
    close(np.delete(d, [3, 4, 5, 9, 10, 11]), np.delete(d0, [3, 4, 5, 9, 10, 11]), rtol=0)
    # the linear plant's terms: linear drag only, R = I
    dv, dw = ref.linear_drag(p, x, wind)
    close(dv, -k * vr / p.mass, rtol=1e-14)
    close(dw, -kw * x[9:12] / np.array(p.inertia), rtol=1e-14)
    # batches: per-run wind
    xb = rng.normal(size=(3, 12))
    wb = rng.normal(size=(3, 3))
    Fb, _ = ref.drag_wrench(p, xb, wb)
    for i in range(3):
        close(Fb[i], ref.drag_wrench(p, xb[i], wb[i])[0], rtol=1e-14)


@pytest.mark.parametrize("kz,c", [(0.2, 0.0), (0.0, 0.01), (0.2, 0.01)])
def test_terminal_velocity(kz, c):
    # falling with no thrust: k v + c v^2 = m g
    p = f450(drag=(0.2, 0.2, kz), drag_quadratic=c)
    m = p.mass
    v_term = m * G / kz if c == 0 else (-kz + np.sqrt(kz * kz + 4 * c * m * G)) / (2 * c)
    x = ref.nl_propagate(p, np.zeros(4), np.zeros(12), 0.05, steps=1500)  # 75 s: 32 time constants
    close(np.array(x[5]), np.array(v_term), rtol=1e-9)


def test_angular_damping_spin_decay():
    kr = 2e-3
    p = f450(angular_drag=(0.0, 0.0, kr))
    Iz = p.inertia[2]
    x0 = np.zeros(12)
    x0[11] = 3.0
    hover = np.full(4, p.mass * G / 4)
    dt, T = 0.01, 200
    x = ref.nl_rk4(p, hover, x0, dt, steps=T)
    t = dt * np.arange(T + 1)
    close(x[:, 11], 3.0 * np.exp(-kr / Iz * t), rtol=1e-9)
    close(x[:, 8], 3.0 * Iz / kr * (1 - np.exp(-kr / Iz * t)), rtol=1e-9)


# ------------------------------------------------------------------------- linearization


def test_jacobian_with_motors_and_drag():
    tau = 0.04
    k = np.array([0.3, 0.25, 0.1])
    kw = np.array([1e-3, 2e-3, 3e-3])
    p = f450(motor_tau=tau, drag=tuple(k), angular_drag=tuple(kw))
    A0, B0 = ref.nl_jacobian(f450())
    wind = np.array([4.0, -2.0, 0.5])
    A, B = ref.nl_jacobian(p, wind=wind)
    assert A.shape == (16, 16) and B.shape == (16, 4)
    m, inertia = p.mass, np.array(p.inertia)
    A_exp = np.zeros((16, 16))
    A_exp[:12, :12] = A0
    A_exp[:12, 12:] = B0  # B12 M: the rigid body's input matrix for the rotor forces
    A_exp[12:, 12:] = -np.eye(4) / tau
    A_exp[3:6, 3:6] += -np.diag(k) / m
    vr = -wind  # at rest
    A_exp[3:6, 6:9] += (skew(k * vr) - np.diag(k) @ skew(vr)) / m  # rotated drag, R = I + [delta]x
    A_exp[9:12, 9:12] += -np.diag(kw / inertia)
    B_exp = np.zeros((16, 4))
    B_exp[12:] = np.eye(4) / tau
    close(A, A_exp, rtol=1e-8)
    close(B, B_exp, rtol=1e-8)
    # wrench inputs: B = [0; M^-1 / tau]
    Aw, Bw = ref.nl_jacobian(p, wind=wind, inputs="wrench")
    close(Aw, A_exp, rtol=1e-8)
    close(Bw[12:], np.linalg.inv(ref.mixer(p)) / tau, rtol=1e-8)
    assert np.max(np.abs(Bw[:12])) < 1e-12


def test_jacobian_quadratic_drag_at_airspeed():
    c = 0.05
    p = f450(drag_quadratic=c)
    x = np.zeros(12)
    x[3:6] = [2.0, -1.0, 0.5]
    wind = np.array([-1.0, 1.0, 0.0])
    A, _ = ref.nl_jacobian(p, x_eq=x, wind=wind)
    A0, _ = ref.nl_jacobian(f450(), x_eq=x)
    vr = x[3:6] - wind
    s = np.linalg.norm(vr)
    close(A[3:6, 3:6] - A0[3:6, 3:6], -c * (s * np.eye(3) + np.outer(vr, vr) / s) / p.mass, rtol=1e-8)


# ------------------------------------------------------------------ hover in a constant wind


def _wind_equilibrium(p, k, w, direction):
    """Closed-form hover at rest in a horizontal wind of speed w (north or east), linear rotor
    drag k = (kx, ky, kz): in the body frame 0 = m g R^T e3 - T e3 + diag(k) R^T v_wind, so
    tan(tilt) = k_h w / (m g), T = m g cos(tilt) + kz w sin(tilt); the tilt is a pitch up
    (theta > 0) for a north wind and a roll left (phi < 0) for an east wind."""
    m = p.mass
    k_h = k[0] if direction == "north" else k[1]
    tilt = np.arctan(k_h * w / (m * G))
    thrust = m * G * np.cos(tilt) + k[2] * w * np.sin(tilt)
    phi, theta = (0.0, tilt) if direction == "north" else (-tilt, 0.0)
    return phi, theta, thrust


def _position_offset(K, m, phi, theta, thrust):
    """An integrator-free state feedback holds U = -K (x - x_ref) = [T - m g, 0, 0, 0] at the
    equilibrium: with the attitude fixed by the force balance, solve for x, y, z, psi."""
    rhs = -np.array([thrust - m * G, 0.0, 0.0, 0.0]) - K[:, 6] * phi - K[:, 7] * theta
    return np.linalg.solve(K[:, [0, 1, 2, 8]], rhs)


CASES = [((0.3, 0.3, 0.3), "north"), ((0.3, 0.3, 0.1), "north"), ((0.25, 0.35, 0.1), "east"),
         ((0.3, 0.3, 0.3), "east")]


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_hover_equilibrium_in_constant_wind(plant):
    p = f450()
    K = lqr_gain(p)
    w, T, dt = 5.0, 2000, 0.01
    N = len(CASES)
    drag = np.array([c[0] for c in CASES])
    winds = np.zeros((N, T, 3))
    for i, (_, d) in enumerate(CASES):
        winds[i, :, 0 if d == "north" else 1] = w
    res = ref.closed_loop(p, K, np.zeros(12), np.zeros(4), dt, T, plant=plant, p_true={"drag": drag},
                          wind=winds)
    for i, (k, d) in enumerate(CASES):
        x_end, F_end = res.x[i, -1], res.F[i, -1]
        if plant == "nonlinear":
            phi, theta, thrust = _wind_equilibrium(p, k, w, d)
            # the closed form is an equilibrium of the reference's derivative
            x_eq = np.zeros(12)
            x_eq[6:8] = phi, theta
            wind_vec = winds[i, 0]
            assert np.max(np.abs(ref.nl_derivative(dict(vars(p), drag=k), x_eq, np.full(4, thrust / 4),
                                                   wind=wind_vec))) < 1e-14
        else:
            # linear plant: v' = [-g theta, g phi, -U1/m] - diag(k) (v - v_w) / m = 0
            k_h = k[0] if d == "north" else k[1]
            tilt = k_h * w / (p.mass * G)
            phi, theta = (0.0, tilt) if d == "north" else (-tilt, 0.0)
            thrust = p.mass * G
        offset = _position_offset(K, p.mass, phi, theta, thrust)
        close(x_end[6:8], np.array([phi, theta]), rtol=1e-10)
        close(np.array(F_end.sum()), np.array(thrust), rtol=1e-10)
        close(x_end[[0, 1, 2, 8]], offset, rtol=1e-9)
        assert np.max(np.abs(x_end[[3, 4, 5, 9, 10, 11]])) < 1e-10
    # the isotropic cases: the tilt does not depend on kz; the anisotropic thrust does
    assert abs(res.x[0, -1, 7] - res.x[1, -1, 7]) < 1e-10
    if plant == "nonlinear":
        assert res.F[0, -1].sum() - res.F[1, -1].sum() > 1e-3
    # a constant wind given as (3,) is the same as the series
    r1 = ref.closed_loop(p, K, np.zeros(12), np.zeros(4), dt, 50, plant=plant, p_true={"drag": drag[0]},
                         wind=winds[0, 0])
    r2 = ref.closed_loop(p, K, np.zeros(12), np.zeros(4), dt, 50, plant=plant, p_true={"drag": drag[0]},
                         wind=winds[0, :50])
    _results_equal(tuple(r1), tuple(r2))


# ------------------------------------------------------------------ closed loop with motors


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
@pytest.mark.parametrize("gain", [12, 16])
def test_closed_loop_with_motors(plant, gain):
    tau = 0.03
    p = f450(motor_tau=tau, max_rotor_force=2.0, drag=(0.1, 0.1, 0.05))
    K12 = lqr_gain(p)
    K = K12 if gain == 12 else np.hstack([K12, 0.05 * np.ones((4, 4))])
    dt, T = 0.01, 400
    x0 = np.zeros((2, 12))
    x0[0, :3] = [0.5, -0.3, 0.2]
    x0[1, 6] = 0.2
    wind = np.tile([1.0, 0.5, 0.0], (T, 1))
    mass_true = np.array([0.5, 0.45])
    res = ref.closed_loop(p, K, x0, np.zeros(4), dt, T, plant=plant, wind=wind,
                          p_true={"mass": mass_true})
    assert res.x.shape == (2, T + 1, 16)
    # produced forces start at each TRUE vehicle's hover force and lag the clipped command
    close(res.x[:, 0, 12:16], np.repeat(mass_true[:, None] * G / 4, 4, axis=1), rtol=1e-15)
    e = np.exp(-dt / tau)
    close(res.x[:, 1:, 12:16], res.F + (res.x[:, :-1, 12:16] - res.F) * e, rtol=1e-13)
    # the controller: U = -K [x - x_ref; F - m_nom g_nom / 4]
    err = res.x[:, :-1].copy()
    err[..., 12:16] -= p.mass * G / 4
    close(res.u, -err[..., :gain] @ K.T, rtol=1e-12)
    # the closed loop settles near hover (a wind offset remains)
    assert np.max(np.abs(res.x[:, -1, 3:6])) < 1e-2 and np.max(np.abs(res.x[:, -1, 9:12])) < 1e-2
    # 16-column x0, final states, single run
    x16 = np.concatenate([x0[0], np.full(4, 1.0)])
    r16 = ref.closed_loop(p, K, x16, np.zeros(4), dt, 30, plant=plant)
    assert r16.x.shape == (31, 16) and np.all(r16.x[0, 12:] == 1.0)
    close(ref.closed_loop_final(p, K, x16, np.zeros(4), dt, 30, plant=plant), r16.x[-1], rtol=1e-15)
    if plant == "linear":
        with pytest.raises(ValueError, match="^linear_method: "):
            ref.closed_loop(p, K, x0, np.zeros(4), dt, 5, plant="linear", linear_method="zoh")


def test_closed_loop_linear_and_nonlinear_motors_agree_near_hover():
    p = f450(motor_tau=0.03, drag=(0.2, 0.2, 0.1), angular_drag=(1e-3, 1e-3, 1e-3))
    K = lqr_gain(p)
    x0 = np.zeros(12)
    x0[:3] = 1e-4
    wind = np.tile([1e-3, 0.0, 0.0], (200, 1))
    rn = ref.closed_loop(p, K, x0, np.zeros(4), 0.01, 200, wind=wind)
    rl = ref.closed_loop(p, K, x0, np.zeros(4), 0.01, 200, plant="linear", wind=wind)
    close(rl.x[:, :12], rn.x[:, :12], rtol=1e-3)  # second-order small terms only
    close(rl.x[:, 12:], rn.x[:, 12:], rtol=1e-6)


def test_montecarlo_with_effects_equals_closed_loop():
    p = f450(max_rotor_force=2.0)
    K = lqr_gain(p)
    rng = np.random.default_rng(5)
    N, T, dt = 5, 80, 0.01
    samples = {"mass": p.mass * rng.uniform(0.9, 1.1, N), "motor_tau": rng.uniform(0.01, 0.05, N),
               "drag": rng.uniform(0.0, 0.3, (N, 3)), "drag_quadratic": rng.uniform(0.0, 0.02, N),
               "angular_drag": rng.uniform(0.0, 2e-3, (N, 3)), "wind": rng.normal(size=(N, T, 3)),
               "x0": rng.normal(size=(N, 12)) * 0.1}
    res = ref.montecarlo(p, K, samples, np.zeros(4), dt, T)
    p_true = {k: v for k, v in samples.items() if k not in ("x0", "wind")}
    cl = ref.closed_loop(p, K, samples["x0"], np.zeros(4), dt, T, p_true=p_true, wind=samples["wind"])
    assert res.final.shape == (N, 16) and res.mean.shape == (T + 1, 12)
    _results_equal(res.final, cl.x[:, -1])
    close(res.mean, cl.x[:, :, :12].mean(axis=0), rtol=1e-14)
    close(res.std, cl.x[:, :, :12].std(axis=0), rtol=1e-12)
    with pytest.raises(ValueError, match="^wind: "):
        ref.montecarlo(p, K, samples, np.zeros(4), dt, T, wind=np.zeros((T, 3)))


def test_nl_rk4_per_run_wind_equals_single_runs():
    p = f450(drag=(0.3, 0.2, 0.1), drag_quadratic=0.01, motor_tau=0.02)
    rng = np.random.default_rng(6)
    T = 25
    wind = rng.normal(size=(3, T, 3))
    F = rng.uniform(0.5, 2.0, (T, 4))
    x = ref.nl_rk4(p, F, np.zeros(12), 0.01, wind=wind)
    assert x.shape == (3, T + 1, 16)
    for i in range(3):
        close(x[i], ref.nl_rk4(p, F, np.zeros(12), 0.01, wind=wind[i]), rtol=1e-14)


# ----------------------------------------------------------------------------------------- wind


def test_gust_shape():
    d = np.array([3.0, 4.0, 0.0])
    gusts = [dict(amplitude=2.0, direction=d, start=1.0, length=2.0),
             types.SimpleNamespace(amplitude=1.0, direction=(0.0, 0.0, -2.0), start=2.5, length=1.0)]
    t = np.array([0.0, 0.999, 1.0, 1.5, 2.0, 2.5, 3.0, 3.001, 5.0])
    v = ref.gust_velocity(t, gusts[:1])
    dh = d / 5.0
    expected = 2.0 * np.array([0, 0, 0, 0.5, 1.0, 0.5, 0, 0, 0])[:, None] * dh
    close(v, expected, rtol=1e-15)
    # symmetric about the middle, peak = amplitude
    tt = 1.0 + np.linspace(0.0, 2.0, 101)
    vv = ref.gust_velocity(tt, gusts[:1])
    close(vv, vv[::-1], rtol=1e-13)
    assert abs(np.linalg.norm(vv[50]) - 2.0) < 1e-15
    # two gusts add up; the wind series holds the value at t_k = k dt
    dt, T = 0.05, 80
    mean = np.array([1.0, -1.0, 0.2])
    w = ref.wind_series(dt, T, mean=mean, gusts=gusts)
    assert w.shape == (T, 3)
    tk = dt * np.arange(T)
    close(w, mean + ref.gust_velocity(tk, gusts[:1]) + ref.gust_velocity(tk, gusts[1:]), rtol=1e-15)
    assert abs(w[60, 2] - (0.2 - 1.0)) < 1e-15  # t = 3.0: the second gust at its peak, straight up


def test_dryden_low_altitude_and_intensity():
    w20 = 15 * ref.KNOT
    # at 1000 ft the low-altitude model meets the medium-altitude one: L_u = L_v = L_w, sigma_u = sigma_w
    s, L = ref.dryden_low_altitude(w20, 1000 * ref.FOOT)
    close(L, np.full(3, 1000 * ref.FOOT), rtol=1e-12)
    close(s, np.full(3, 0.1 * w20), rtol=1e-12)
    # clamping to [10, 1000] ft
    for lo, hi in ((0.5, 10 * ref.FOOT), (2000.0, 1000 * ref.FOOT)):
        for a, b in zip(ref.dryden_low_altitude(w20, lo), ref.dryden_low_altitude(w20, hi)):
            close(a, b, rtol=1e-15)
    # 100 ft by hand
    h = 100.0
    s, L = ref.dryden_low_altitude(10.0, h * ref.FOOT)
    base = 0.177 + 0.0823
    close(L, np.array([h / base ** 1.2, h / base ** 1.2, h]) * ref.FOOT, rtol=1e-14)
    close(s, np.array([1.0 / base ** 0.4, 1.0 / base ** 0.4, 1.0]), rtol=1e-14)
    # intensities
    z = np.random.default_rng(0).standard_normal((11, 5))
    for name, kt in (("light", 15), ("moderate", 30), ("severe", 45)):
        a = ref.wind_series(0.1, 10, mean=(5, 0, 0), normals=z, intensity=name, altitude=30.0)
        b = ref.wind_series(0.1, 10, mean=(5, 0, 0), normals=z, w20=kt * 1852 / 3600, altitude=30.0)
        close(a, b, rtol=1e-14)
    with pytest.raises(ValueError, match="^airspeed: "):
        ref.wind_series(0.1, 10, normals=z, intensity="light", altitude=30.0)
    with pytest.raises(ValueError, match="^normals: "):
        ref.wind_series(0.1, 10, mean=(5, 0, 0), normals=z[:10], intensity="light", altitude=30.0)


def test_dryden_psd_integrates_to_variance_and_is_the_filters_response():
    sigma, L, V = np.array([1.2, 0.9, 0.6]), np.array([150.0, 150.0, 40.0]), 8.0
    for i in range(3):
        total, _ = si.quad(lambda w, i=i: ref.dryden_psd(w, sigma, L, V)[i], 0, np.inf, limit=200)
        assert abs(total - sigma[i] ** 2) < 1e-8 * sigma[i] ** 2
    # one-sided PSD of y = C x, x' = A x + B eta (unit white noise): |H(i w)|^2 / pi
    a = V / L
    omega = np.array([0.0, 0.01, 0.1, 0.5, 2.0])
    psd = ref.dryden_psd(omega, sigma, L, V)
    for j, w in enumerate(omega):
        Hu = sigma[0] * np.sqrt(2 * a[0]) / (1j * w + a[0])
        assert abs(abs(Hu) ** 2 / np.pi - psd[0, j]) < 1e-13 * psd[0, 0]
        for comp in (1, 2):
            A2 = np.array([[0.0, 1.0], [-a[comp] ** 2, -2 * a[comp]]])
            C2 = sigma[comp] / np.sqrt(a[comp]) * np.array([a[comp] ** 2, np.sqrt(3) * a[comp]])
            H = C2 @ np.linalg.solve(1j * w * np.eye(2) - A2, np.array([0.0, 1.0]))
            assert abs(abs(H) ** 2 / np.pi - psd[comp, j]) < 1e-13 * psd[comp, 0]


@pytest.mark.parametrize("a_dt", [1e-3, 0.1, 1.0, 3.0, 20.0])
def test_dryden_filter_discretization_exact(a_dt):
    sigma, V = np.array([1.5, 1.0, 0.7]), 6.0
    L = np.array([120.0, 120.0, 30.0])
    dt = a_dt * L[0] / V
    f = ref.dryden_filter(sigma, L, V, dt)
    a = V / L
    P = np.diag([1 / (2 * a[0]), 1 / (4 * a[1] ** 3), 1 / (4 * a[1]), 1 / (4 * a[2] ** 3), 1 / (4 * a[2])])
    close(f.Linf @ f.Linf.T, P, rtol=1e-15)
    # the stationary covariance is preserved step to step: Ad P Ad^T + Ld Ld^T = P
    close(f.Ad @ P @ f.Ad.T + f.Ld @ f.Ld.T, P, rtol=1e-12)
    # output variances sigma^2
    close(np.diag(f.C @ P @ f.C.T), sigma ** 2, rtol=1e-14)
    # the u filter against its closed form; v and w against a quadrature of the integral
    close(np.array(f.Ad[0, 0]), np.array(np.exp(-a[0] * dt)), rtol=1e-13)
    close(np.array(f.Ld[0, 0]), np.array(np.sqrt(-np.expm1(-2 * a[0] * dt) / (2 * a[0]))), rtol=1e-12)
    for comp, i in ((1, 1), (2, 3)):
        A2 = np.array([[0.0, 1.0], [-a[comp] ** 2, -2 * a[comp]]])
        Bb = np.array([[0.0, 0.0], [0.0, 1.0]])
        Q, _ = si.quad_vec(lambda s, A2=A2, Bb=Bb: sl.expm(A2 * s) @ Bb @ sl.expm(A2.T * s), 0.0, dt, epsrel=1e-13)
        close(f.Ld[i:i + 2, i:i + 2] @ f.Ld[i:i + 2, i:i + 2].T, Q, rtol=1e-10)
        close(f.Ad[i:i + 2, i:i + 2], sl.expm(A2 * dt), rtol=1e-12)
        assert f.Ld[i, i + 1] == 0.0  # lower Cholesky factor


def test_dryden_stream_indexing_and_wind_frame():
    sigma, L, V, dt, T = np.array([1.0, 0.8, 0.5]), np.array([100.0, 100.0, 50.0]), 5.0, 0.1, 6
    f = ref.dryden_filter(sigma, L, V, dt)
    # an impulse in row j of the normals: row 0 starts the filters, row k + 1 advances after step k
    for col in range(5):
        for row in range(T + 1):
            z = np.zeros((T + 1, 5))
            z[row, col] = 1.0
            uvw = ref.dryden_turbulence(dt, T, z, sigma, L, V)
            x = np.zeros(5)
            expected = np.zeros((T, 3))
            for k in range(T):
                x = f.Linf @ z[0] if k == 0 else f.Ad @ x + f.Ld @ z[k]
                expected[k] = f.C @ x
            close(uvw, expected, rtol=1e-15)
            if row > 0 and row < T:
                assert np.all(uvw[:row] == 0.0) and np.any(uvw[row] != 0.0)
            if row == T:
                assert np.all(uvw == 0.0)
    # wind frame: u along the heading chi of the mean wind, v to its right, w down
    mean = np.array([-2.0, 3.0, 0.5])
    chi = np.arctan2(3.0, -2.0)
    z = np.random.default_rng(7).standard_normal((T + 1, 5))
    for cols, direction in (([0], [np.cos(chi), np.sin(chi), 0.0]), ([1, 2], [-np.sin(chi), np.cos(chi), 0.0]),
                            ([3, 4], [0.0, 0.0, 1.0])):
        zc = np.zeros_like(z)
        zc[:, cols] = z[:, cols]
        turb = ref.wind_series(dt, T, mean=mean, normals=zc, sigma=sigma, length=L) - mean
        along = turb @ np.array(direction)
        close(turb, along[:, None] * np.array(direction)[None, :], rtol=1e-14)
        assert np.max(np.abs(along)) > 0.01
    # no horizontal mean wind: u is north (airspeed given)
    zc = np.zeros_like(z)
    zc[:, 0] = z[:, 0]
    turb = ref.wind_series(dt, T, mean=(0.0, 0.0, 1.0), normals=zc, sigma=sigma, length=L, airspeed=V)
    assert np.all(turb[:, 1] == 0.0) and np.all(turb[:, 2] == 1.0)


def test_dryden_stationary_from_the_first_step():
    # an ensemble of runs: the variance is sigma^2 at every step, the start included (1 % noise)
    sigma, L, V, dt, T = np.array([2.0, 1.5, 1.0]), np.array([60.0, 60.0, 20.0]), 6.0, 0.5, 4
    z = np.random.default_rng(11).standard_normal((20000, T + 1, 5))
    uvw = ref.dryden_turbulence(dt, T, z, sigma, L, V)
    assert uvw.shape == (20000, T, 3)
    ratio = uvw.var(axis=0) / sigma ** 2
    assert np.all(np.abs(ratio - 1) < 0.05), ratio


def test_dryden_long_series_variance_and_welch_psd():
    # one shared a = V / L for the three components (a dt = 0.1): 2 x 64 runs of 12288 steps,
    # Welch with 1024-sample Hann segments (resolution 0.06 a), 3000 segments averaged:
    # a PSD bin has about 2 % noise, the variance about 0.5 %
    sigma, V = np.array([2.0, 1.5, 1.0]), 5.0
    L = np.full(3, 50.0)
    a = V / L[0]
    dt = 0.1 / a
    mean = np.array([3.0, 4.0, 0.0])  # |mean| = V: the default airspeed
    chi = np.arctan2(4.0, 3.0)
    N, T, nper = 64, 12288, 1024
    rng = np.random.default_rng(2024)
    sums, psds = [], []
    for _ in range(2):
        w = ref.wind_series(dt, T, mean=mean, normals=rng.standard_normal((N, T + 1, 5)), sigma=sigma, length=L)
        turb = w - mean
        u = turb[..., 0] * np.cos(chi) + turb[..., 1] * np.sin(chi)
        v = -turb[..., 0] * np.sin(chi) + turb[..., 1] * np.cos(chi)
        uvw = np.stack([u, v, turb[..., 2]])  # (3, N, T)
        sums.append((uvw ** 2).mean(axis=(1, 2)))
        freq, P = ss.welch(uvw, fs=1.0 / dt, nperseg=nper, detrend=False, axis=-1)
        psds.append(P.mean(axis=1))
    var = np.mean(sums, axis=0)
    assert np.all(np.abs(var / sigma ** 2 - 1) < 0.05), var / sigma ** 2
    omega = 2 * np.pi * freq
    measured = np.mean(psds, axis=0) / (2 * np.pi)  # one-sided per Hz -> per rad/s
    band = (omega >= 0.1 * a) & (omega <= 2.0 * a)
    assert band.sum() > 25
    analytic = ref.dryden_psd(omega[band], sigma, L, V)
    ratio = measured[:, band] / analytic
    assert np.all(np.abs(ratio - 1) < 0.10), (ratio.min(axis=1), ratio.max(axis=1))
    # the band carries most of the power (u: 2/pi (atan 2 - atan 0.1) = 64 %, v and w 55 %)
    power = [si.quad(lambda x, i=i: ref.dryden_psd(x, sigma, L, V)[i], 0.1 * a, 2 * a)[0] for i in range(3)]
    assert np.all(np.array(power) / sigma ** 2 > 0.5)


def test_dryden_long_series_variance_mil_parameters():
    # MIL-F-8785C at 30 m, light turbulence: L_u = 5 L_w; 64 runs x 8192 steps of 0.5 s
    mean = np.array([0.0, 5.0, 0.0])
    T, dt = 8192, 0.5
    z = np.random.default_rng(99).standard_normal((64, T + 1, 5))
    w = ref.wind_series(dt, T, mean=mean, normals=z, intensity="light", altitude=30.0)
    sigma, _ = ref.dryden_low_altitude(15 * ref.KNOT, 30.0)
    turb = w - mean  # heading east: u east, v south, w down
    var = np.array([(turb[..., 1] ** 2).mean(), (turb[..., 0] ** 2).mean(), (turb[..., 2] ** 2).mean()])
    assert np.all(np.abs(var / sigma ** 2 - 1) < 0.05), var / sigma ** 2


def test_effects_names_are_reexported():
    for name in fx.__all__:
        assert getattr(ref, name) is getattr(fx, name), name
    assert set(ref.EFFECT_FIELDS) == set(ZERO_EFFECTS)
