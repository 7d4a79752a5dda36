"""Nonlinear Newton–Euler model: the Rust core vs the NumPy reference, physics checks,
linearization, the Euler-angle singularity, determinism and bad input."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import quadrs as qr
from quadrs import reference as ref


def rel_close(a, b, rtol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


PRESET_LAYOUTS = [(n, lay) for n in ("f450", "crazyflie") for lay in ("plus", "x")]


@pytest.fixture(params=PRESET_LAYOUTS, ids=[f"{n}-{lay}" for n, lay in PRESET_LAYOUTS])
def vehicle(request):
    name, layout = request.param
    return qr.QuadParams.preset(name, layout=layout)


def random_states(rng, n, tilt=0.8):
    x = np.empty((n, 12))
    x[:, 0:3] = rng.uniform(-5, 5, (n, 3))
    x[:, 3:6] = rng.uniform(-2, 2, (n, 3))
    x[:, 6:8] = rng.uniform(-tilt, tilt, (n, 2))
    x[:, 8] = rng.uniform(-np.pi, np.pi, n)
    x[:, 9:12] = rng.uniform(-3, 3, (n, 3))
    return x


# ---- derivative ------------------------------------------------------------------------------

def test_derivative_single_and_batch_vs_reference(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle)
    X = random_states(rng, 7)
    F = rng.uniform(-0.5, 2.5, (7, 4)) * vehicle.hover_force  # derivative does not clip
    got = nl.derivative(X, F)
    assert got.shape == (7, 12)
    rel_close(got, ref.nl_derivative(vehicle, X, F))
    for i in range(7):
        one = nl.derivative(X[i], F[i])
        assert one.shape == (12,)
        rel_close(one, ref.nl_derivative(vehicle, X[i], F[i]))
        np.testing.assert_array_equal(one, got[i])
    # broadcasting one side of the batch
    rel_close(nl.derivative(X, F[0]), ref.nl_derivative(vehicle, X, np.broadcast_to(F[0], (7, 4))))
    rel_close(nl.derivative(X[0], F), ref.nl_derivative(vehicle, np.broadcast_to(X[0], (7, 12)), F))


def test_derivative_wrench_vs_reference(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle, inputs="wrench")
    X = random_states(rng, 5)
    W = np.column_stack([rng.uniform(0, 2, 5) * vehicle.mass * vehicle.g, rng.normal(scale=1e-3, size=(5, 3))])
    rel_close(nl.derivative(X, W), ref.nl_derivative_wrench(vehicle, X, W))
    # the rotor model is the wrench model behind the mixer
    F = rng.uniform(0, 2, (5, 4)) * vehicle.hover_force
    rel_close(qr.NonlinearQuad(vehicle).derivative(X, F), nl.derivative(X, F @ vehicle.mixer().T), 1e-13)


angle = st.floats(-1.45, 1.45)
state_st = st.tuples(
    st.lists(st.floats(-100, 100), min_size=6, max_size=6),
    st.tuples(angle, angle, st.floats(-10, 10)),
    st.lists(st.floats(-20, 20), min_size=3, max_size=3),
).map(lambda t: np.array([*t[0], *t[1], *t[2]]))


@given(state_st, st.lists(st.floats(0.0, 3.0), min_size=4, max_size=4),
       st.sampled_from(PRESET_LAYOUTS))
def test_derivative_hypothesis(x, f, which):
    p = qr.QuadParams.preset(which[0], layout=which[1])
    F = np.array(f) * p.hover_force
    got = qr.NonlinearQuad(p).derivative(x, F)
    want = ref.nl_derivative(p, x, F)
    rel_close(got, want)
    assert np.all(np.isfinite(got))


# ---- RK4 trajectories ----------------------------------------------------------------------

def test_rk4_shared_forces_vs_reference(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle)
    X0 = random_states(rng, 4, tilt=0.3) * 0.2
    F = rng.uniform(0.6, 1.4, (60, 4)) * vehicle.hover_force
    tr = nl.simulate(F, X0, dt=2e-3)
    want = ref.nl_rk4(vehicle, F, X0, 2e-3)
    assert tr.x.shape == (4, 61, 12)
    rel_close(tr.x, want)
    np.testing.assert_array_equal(tr.t, np.arange(61) * 2e-3)
    rel_close(nl.propagate(F, X0, dt=2e-3), want[:, -1])
    # single run
    tr1 = nl.simulate(F, X0[2], dt=2e-3)
    assert tr1.x.shape == (61, 12) and tr1.status == "ok" and tr1.status_step == -1
    rel_close(tr1.x, ref.nl_rk4(vehicle, F, X0[2], 2e-3))


def test_rk4_per_run_forces_vs_reference(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle)
    X0 = random_states(rng, 3, tilt=0.3) * 0.2
    F = rng.uniform(0.6, 1.4, (3, 40, 4)) * vehicle.hover_force
    rel_close(nl.simulate(F, X0, dt=1e-3).x, ref.nl_rk4(vehicle, F, X0, 1e-3))
    # per-run forces with one shared initial state
    rel_close(nl.simulate(F, X0[0], dt=1e-3).x, ref.nl_rk4(vehicle, F, X0[0], 1e-3))
    rel_close(nl.propagate(F, None, dt=1e-3), ref.nl_propagate(vehicle, F, np.zeros(12), 1e-3))


def test_rk4_constant_forces_with_steps(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle)
    F = np.array([1.02, 0.99, 1.01, 0.98]) * vehicle.hover_force
    x0 = random_states(rng, 1, tilt=0.2)[0] * 0.1
    tr = nl.simulate(F, x0, dt=1e-3, steps=80)
    assert tr.x.shape == (81, 12)
    rel_close(tr.x, ref.nl_rk4(vehicle, F, x0, 1e-3, steps=80))
    np.testing.assert_array_equal(tr.x, nl.simulate(np.tile(F, (80, 1)), x0, dt=1e-3).x)
    rel_close(nl.propagate(F, x0, dt=1e-3, steps=80), ref.nl_propagate(vehicle, F, x0, 1e-3, steps=80))
    # zero steps: the initial state
    np.testing.assert_array_equal(nl.propagate(F, x0, dt=1e-3, steps=0), x0)


def test_rk4_wrench_inputs_vs_reference(preset, rng):
    nl = qr.NonlinearQuad(preset, inputs="wrench")
    mg = preset.mass * preset.g
    W = np.column_stack([rng.uniform(0.8, 1.2, 50) * mg, rng.normal(scale=1e-4, size=(50, 3))])
    x0 = random_states(rng, 1, tilt=0.2)[0] * 0.1
    # the reference's wrench RK4: the same RK4 step on nl_derivative_wrench, input held
    want = [x0]
    for k in range(50):
        f = lambda s: ref.nl_derivative_wrench(preset, s, W[k])  # noqa: E731
        want.append(ref._rk4_step(f, want[-1], 1e-3))
    rel_close(nl.simulate(W, x0, dt=1e-3).x, np.array(want))


# ---- clipping ------------------------------------------------------------------------------

def saturated_steps_ref(p, F):
    """Steps with any rotor force clipped, counted from the reference's clip (F (N, T, 4))."""
    return np.sum(np.any(ref.clip_forces(p, F) != F, axis=-1), axis=-1)


def test_clipping_crazyflie_max_force(rng):
    p = qr.QuadParams.preset("crazyflie")
    assert p.max_rotor_force == 0.1125
    nl = qr.NonlinearQuad(p)
    F = rng.uniform(-0.02, 0.16, (3, 50, 4))  # above max_rotor_force and below 0
    F[2] = np.clip(F[2], 0.0, p.max_rotor_force)  # run 2 never saturates
    X0 = np.zeros((3, 12))
    tr = nl.simulate(F, X0, dt=1e-3)
    want_sat = saturated_steps_ref(p, F)
    assert want_sat[0] > 0 and want_sat[1] > 0 and want_sat[2] == 0
    np.testing.assert_array_equal(tr.saturated_steps, want_sat)
    rel_close(tr.x, ref.nl_rk4(p, F, X0, 1e-3))
    # clipping is what is applied: pre-clipped forces give the same bits, and no saturation
    tr_c = nl.simulate(ref.clip_forces(p, F), X0, dt=1e-3)
    np.testing.assert_array_equal(tr_c.x, tr.x)
    np.testing.assert_array_equal(tr_c.saturated_steps, [0, 0, 0])
    x, status, step, sat = nl.propagate(F, X0, dt=1e-3, return_status=True)
    np.testing.assert_array_equal(x, tr.x[:, -1])
    np.testing.assert_array_equal(sat, want_sat)
    assert list(status) == ["ok"] * 3 and list(step) == [-1] * 3


def test_clipping_only_lower_bound_without_max(rng):
    p = qr.QuadParams.preset("f450")
    assert p.max_rotor_force is None
    F = rng.uniform(-0.3, 5.0, (40, 4))  # way above hover: no upper limit, negatives clipped to 0
    tr = qr.NonlinearQuad(p).simulate(F, np.zeros(12), dt=1e-3)
    assert tr.saturated_steps == int(np.sum(np.any(F < 0, axis=-1))) > 0
    assert tr.saturated_steps == saturated_steps_ref(p, F[None])[0]
    rel_close(tr.x, ref.nl_rk4(p, F, np.zeros(12), 1e-3))


def test_clipping_user_max_force(rng):
    p = qr.QuadParams.preset("f450", max_rotor_force=1.5)
    F = rng.uniform(0.5, 2.0, (30, 4))
    tr = qr.NonlinearQuad(p).simulate(F, None, dt=1e-3)
    assert tr.saturated_steps == saturated_steps_ref(p, F[None])[0] > 0
    rel_close(tr.x, ref.nl_rk4(p, F, np.zeros(12), 1e-3))


def test_wrench_inputs_are_not_clipped(preset):
    nl = qr.NonlinearQuad(preset, inputs="wrench")
    W = np.array([10 * preset.mass * preset.g, 0.0, 0.0, 0.0])  # far above 4 max rotor forces
    tr = nl.simulate(W, None, dt=1e-3, steps=10)
    assert tr.saturated_steps == 0
    # vertical acceleration g - 10 g = -9 g, integrated exactly by RK4
    np.testing.assert_allclose(tr.x[:, 2], -9 * preset.g * tr.t**2 / 2, rtol=1e-12, atol=1e-15)


# ---- physics -------------------------------------------------------------------------------

def test_hover_stays_at_rest_exactly(vehicle):
    nl = qr.NonlinearQuad(vehicle)
    np.testing.assert_array_equal(nl.hover_input, np.full(4, vehicle.mass * vehicle.g / 4))
    np.testing.assert_array_equal(nl.derivative(np.zeros(12), nl.hover_input), np.zeros(12))
    tr = nl.simulate(nl.hover_input, None, dt=1e-3, steps=500)
    np.testing.assert_array_equal(tr.x, np.zeros((501, 12)))
    assert tr.saturated_steps == 0
    nw = qr.NonlinearQuad(vehicle, inputs="wrench")
    np.testing.assert_array_equal(nw.propagate(nw.hover_input, None, dt=1e-3, steps=500), np.zeros(12))
    # hover at another position and heading stays there too
    x0 = np.zeros(12)
    x0[[0, 1, 2, 8]] = [3.0, -2.0, -10.0, 0.0]
    np.testing.assert_array_equal(nl.propagate(nl.hover_input, x0, dt=1e-3, steps=200), x0)


def test_free_fall(vehicle):
    nl = qr.NonlinearQuad(vehicle)
    xd = nl.derivative(np.zeros(12), np.zeros(4))
    assert xd[5] == vehicle.g  # z'' = g exactly
    np.testing.assert_array_equal(np.delete(xd, 5), np.zeros(11))
    # also at any attitude (no thrust: attitude does not matter)
    x = np.zeros(12)
    x[6:9] = [0.4, -0.3, 1.0]
    assert nl.derivative(x, np.zeros(4))[5] == vehicle.g
    tr = nl.simulate(np.zeros(4), None, dt=1e-3, steps=1000)
    t = tr.t
    np.testing.assert_allclose(tr.x[:, 2], vehicle.g * t**2 / 2, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(tr.x[:, 5], vehicle.g * t, rtol=1e-13, atol=1e-16)
    np.testing.assert_array_equal(np.delete(tr.x, [2, 5], axis=1), 0.0)
    assert tr.saturated_steps == 0  # F = 0 is inside [0, max]


ASYM = qr.QuadParams(mass=0.5, arm=0.2, inertia=(1.0e-3, 2.0e-3, 2.5e-3), yaw_coeff=0.03)


@pytest.mark.parametrize("wrench", ["zero", "hover"])
def test_torque_free_spin_conserves_momentum_and_energy(wrench):
    p = ASYM
    I = np.array(p.inertia)
    nl = qr.NonlinearQuad(p, inputs="wrench")
    W = np.zeros(4) if wrench == "zero" else np.array([p.mass * p.g, 0, 0, 0])
    x0 = np.zeros(12)
    x0[9:12] = [0.4, -0.3, 6.0]  # mostly about the major axis: attitude stays away from θ = ±π/2
    dt, T = 1e-3, 2000
    tr = nl.simulate(W, x0, dt=dt, steps=T)
    assert tr.status == "ok"
    w = tr.x[:, 9:12]
    L = np.linalg.norm(w * I, axis=1)
    E = 0.5 * np.sum(I * w**2, axis=1)
    assert np.max(np.abs(L / L[0] - 1)) < 1e-9
    assert np.max(np.abs(E / E[0] - 1)) < 1e-9
    # not trivially constant: the body rates do change (asymmetric inertia)
    assert np.ptp(w[:, 0]) > 0.1 and np.ptp(w[:, 1]) > 0.1
    # RK4 accuracy: with coarse steps the drift is visible, and halving dt shrinks it > 10×
    def drift(h):
        wk = nl.simulate(W, x0, dt=h, steps=int(round(2.0 / h))).x[:, 9:12]
        return np.max(np.abs(0.5 * np.sum(I * wk**2, axis=1) / E[0] - 1))

    d1, d2 = drift(0.02), drift(0.01)
    assert 1e-12 < d2 < d1 / 10
    # the world-frame angular momentum R (I ω) is conserved too (checks the attitude kinematics)
    R = ref.rotation_matrix(tr.x[:, 6], tr.x[:, 7], tr.x[:, 8])
    Lw = np.einsum("tij,tj->ti", R, w * I)
    assert np.max(np.abs(Lw - Lw[0])) < 1e-7 * np.linalg.norm(Lw[0])


def test_pure_yaw_torque_changes_only_psi_and_r(preset):
    tau = 1e-3 * preset.yaw_coeff
    nw = qr.NonlinearQuad(preset, inputs="wrench")
    tr = nw.simulate(np.array([preset.mass * preset.g, 0, 0, tau]), None, dt=1e-3, steps=500)
    others = [i for i in range(12) if i not in (8, 11)]
    np.testing.assert_array_equal(tr.x[:, others], 0.0)
    rdot = tau / preset.inertia[2]
    np.testing.assert_allclose(tr.x[:, 11], rdot * tr.t, rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(tr.x[:, 8], rdot * tr.t**2 / 2, rtol=1e-12, atol=1e-18)
    # the same with rotor forces ("+" layout: τx, τy exactly 0, total thrust unchanged)
    p = preset.replace(layout="plus")
    delta = 0.01 * p.hover_force
    F = p.hover_force + delta * np.array([-1.0, 1.0, -1.0, 1.0])
    tr = qr.NonlinearQuad(p).simulate(F, None, dt=1e-3, steps=500)
    np.testing.assert_array_equal(tr.x[:, others], 0.0)
    assert tr.x[-1, 8] > 0 and tr.x[-1, 11] > 0  # positive yaw torque: nose right
    np.testing.assert_allclose(tr.x[:, 11], 4 * p.yaw_coeff * delta / p.inertia[2] * tr.t, rtol=1e-12, atol=1e-18)


def test_sign_conventions():
    p = qr.QuadParams.preset("f450")
    nl = qr.NonlinearQuad(p)
    h = p.hover_force
    # more thrust: climbs (z down, so z'' < 0)
    assert nl.derivative(np.zeros(12), np.full(4, 1.1 * h))[5] < 0
    # F2 > F4 (left rotor harder): positive roll torque, right side down
    assert nl.derivative(np.zeros(12), [h, 1.1 * h, h, 0.9 * h])[9] > 0
    # F1 > F3 (front harder): nose up, positive pitch
    assert nl.derivative(np.zeros(12), [1.1 * h, h, 0.9 * h, h])[10] > 0
    # positive pitch with hover thrust: accelerates backwards (x'' = -g θ); roll: y'' = g φ
    x = np.zeros(12)
    x[7] = 0.01
    assert nl.derivative(x, np.full(4, h))[3] < 0
    x = np.zeros(12)
    x[6] = 0.01
    assert nl.derivative(x, np.full(4, h))[4] > 0


# ---- linearization -------------------------------------------------------------------------

def test_linearize_at_hover_equals_model_6dof(vehicle):
    lin = qr.linearize(vehicle)
    m = qr.model_6dof(vehicle, inputs="rotor")
    assert not lin.is_discrete
    np.testing.assert_array_equal(lin.A, m.A)
    np.testing.assert_allclose(lin.B, m.B, rtol=0, atol=1e-9 * np.max(np.abs(m.B)))
    np.testing.assert_array_equal(lin.B, m.B)  # in fact exactly
    np.testing.assert_array_equal(lin.C, m.C)
    np.testing.assert_array_equal(lin.D, m.D)
    assert lin.outputs == m.outputs and lin.states == m.states
    lw = qr.linearize(vehicle, inputs="wrench")
    mw = qr.model_6dof(vehicle)
    np.testing.assert_array_equal(lw.A, mw.A)
    np.testing.assert_array_equal(lw.B, mw.B)
    # explicit defaults give the same
    np.testing.assert_array_equal(qr.linearize(vehicle, np.zeros(12), np.full(4, vehicle.hover_force)).B, m.B)
    # and the numerical Jacobian of the reference agrees
    A, B = ref.nl_jacobian(vehicle)
    rel_close(lin.A, A, 1e-8)
    rel_close(lin.B, B, 1e-8)


def test_linearize_nonzero_yaw_and_trim_vs_central_differences(vehicle, rng):
    x = np.zeros(12)
    x[8] = 0.7
    lin = qr.linearize(vehicle, x)
    A, B = ref.nl_jacobian(vehicle, x)
    rel_close(lin.A, A, 1e-6)
    rel_close(lin.B, B, 1e-6)
    assert lin.A[3, 6] != 0 and lin.A[4, 7] != 0  # yaw couples both tilts into x and y
    for _ in range(3):
        x = random_states(rng, 1, tilt=0.6)[0]
        F = rng.uniform(0.5, 1.5, 4) * vehicle.hover_force
        lin = qr.linearize(vehicle, x, F)
        A, B = ref.nl_jacobian(vehicle, x, F)
        rel_close(lin.A, A, 1e-6)
        rel_close(lin.B, B, 1e-6)
        # the wrench form at the same trim, through the mixer
        lw = qr.linearize(vehicle, x, vehicle.mixer() @ F, inputs="wrench")
        rel_close(lw.A, lin.A, 1e-13)
        rel_close(lw.B @ vehicle.mixer(), lin.B, 1e-12)


def test_small_amplitude_second_order(preset, rng):
    nl = qr.NonlinearQuad(preset)
    lin = qr.model_6dof(preset, inputs="rotor")
    d = np.zeros(12)
    d[6:9] = [1.0, -0.7, 0.5]  # tilt and heading
    d[9:12] = [0.3, 0.5, -0.4]  # rates (rad/s per rad of amplitude)
    dt, T = 2e-3, 500

    def err(eps):
        x0 = eps * d
        xn = nl.simulate(nl.hover_input, x0, dt=dt, steps=T).x
        xl = lin.simulate(None, x0, dt=dt, steps=T).x
        return np.max(np.abs(xn - xl)), np.max(np.abs(xl))

    e1, s1 = err(1e-4)
    e2, _ = err(2e-4)
    assert e1 < 1e-4 * s1  # the linear model is good at small angles...
    assert e2 / e1 == pytest.approx(4.0, rel=0.02)  # ...and its error is second order


# ---- singularity ---------------------------------------------------------------------------

def singular_batch(p):
    X0 = np.zeros((3, 12))
    X0[0, 6] = 0.05
    X0[1, 7], X0[1, 10] = 1.5, 5.0  # pitching up through θ = π/2 after ~14 ms
    X0[2, 7], X0[2, 9] = -0.1, 0.2
    return X0


def test_singular_pitch_flagged_and_frozen(preset):
    nl = qr.NonlinearQuad(preset)
    X0 = singular_batch(preset)
    F = np.full(4, preset.hover_force)
    tr = nl.simulate(F, X0, dt=1e-3, steps=40)  # simulate reports, it does not warn
    assert list(tr.status) == ["ok", "singular", "ok"]
    k = int(tr.status_step[1])
    assert tr.status_step[0] == tr.status_step[2] == -1
    assert 5 < k < 40
    # frozen at its last valid state, which is still below π/2 and finite
    np.testing.assert_array_equal(tr.x[1, k:], np.broadcast_to(tr.x[1, k], (41 - k, 12)))
    assert np.all(np.isfinite(tr.x)) and tr.x[1, k, 7] < np.pi / 2
    want = ref.nl_rk4(preset, F, X0[1], 1e-3, steps=40)
    rel_close(tr.x[1, : k + 1], want[: k + 1])
    assert want[k + 1, 7] > np.pi / 2 - 1e-6  # the next step would have crossed
    # the other runs are unaffected: the same bits as alone, and as the reference
    for i in (0, 2):
        np.testing.assert_array_equal(tr.x[i], nl.simulate(F, X0[i], dt=1e-3, steps=40).x)
        rel_close(tr.x[i], ref.nl_rk4(preset, F, X0[i], 1e-3, steps=40))
    # single run
    one = nl.simulate(F, X0[1], dt=1e-3, steps=40)
    assert one.status == "singular" and one.status_step == k
    # pitching down through -π/2 as well
    x = np.zeros(12)
    x[7], x[10] = -1.5, -5.0
    assert nl.simulate(F, x, dt=1e-3, steps=40).status == "singular"


def test_singular_propagate_warns_or_returns_status(preset):
    nl = qr.NonlinearQuad(preset)
    X0 = singular_batch(preset)
    F = np.full(4, preset.hover_force)
    full = nl.simulate(F, X0, dt=1e-3, steps=40)
    with pytest.warns(qr.QuadrsWarning, match="singular"):
        x = nl.propagate(F, X0, dt=1e-3, steps=40)
    np.testing.assert_array_equal(x, full.x[:, -1])
    # return_status: no warning (pytest turns warnings into errors)
    x2, status, step, sat = nl.propagate(F, X0, dt=1e-3, steps=40, return_status=True)
    np.testing.assert_array_equal(x2, x)
    assert list(status) == ["ok", "singular", "ok"]
    np.testing.assert_array_equal(step, full.status_step)
    np.testing.assert_array_equal(sat, [0, 0, 0])
    with pytest.warns(qr.QuadrsWarning):
        nl.propagate(F, X0[1], dt=1e-3, steps=40)
    assert nl.propagate(F, X0[1], dt=1e-3, steps=40, return_status=True)[1] == "singular"
    assert issubclass(qr.QuadrsWarning, Warning)


# ---- determinism ---------------------------------------------------------------------------

def test_batch_equals_loop_of_single_runs_bitwise(vehicle, rng):
    nl = qr.NonlinearQuad(vehicle)
    X0 = random_states(rng, 5, tilt=0.4) * 0.3
    F = rng.uniform(0.0, 2.5, (5, 30, 4)) * vehicle.hover_force
    tr = nl.simulate(F, X0, dt=1e-3)
    for i in range(5):
        one = nl.simulate(F[i], X0[i], dt=1e-3)
        np.testing.assert_array_equal(tr.x[i], one.x)
        assert tr.saturated_steps[i] == one.saturated_steps
    np.testing.assert_array_equal(nl.propagate(F, X0, dt=1e-3), tr.x[:, -1])


def test_threads_bit_identical(rng):
    p = qr.QuadParams.preset("crazyflie")
    nl = qr.NonlinearQuad(p)
    X0 = random_states(rng, 64, tilt=0.4) * 0.3
    F = rng.uniform(0.0, 0.13, (64, 20, 4))
    a = nl.simulate(F, X0, dt=1e-3, threads=1)
    b = nl.simulate(F, X0, dt=1e-3, threads=2)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.saturated_steps, b.saturated_steps)
    np.testing.assert_array_equal(nl.propagate(F, X0, dt=1e-3, threads=1), nl.propagate(F, X0, dt=1e-3, threads=2))
    np.testing.assert_array_equal(nl.propagate(F, X0, dt=1e-3, threads=2), a.x[:, -1])


# ---- bad input -----------------------------------------------------------------------------

P = qr.QuadParams.preset("f450")
NL = qr.NonlinearQuad(P)
F10 = np.full((10, 4), P.hover_force)

BAD = [
    ("params not QuadParams", lambda: qr.NonlinearQuad({"mass": 1.0}), TypeError, "p"),
    ("unknown inputs kind", lambda: qr.NonlinearQuad(P, inputs="thrust"), ValueError, "inputs"),
    ("derivative x length", lambda: NL.derivative(np.zeros(11), np.zeros(4)), ValueError, "x"),
    ("derivative F length", lambda: NL.derivative(np.zeros(12), np.zeros(3)), ValueError, "F"),
    ("derivative x nan", lambda: NL.derivative(np.full(12, np.nan), np.zeros(4)), ValueError, "x"),
    ("derivative F inf", lambda: NL.derivative(np.zeros(12), [np.inf, 0, 0, 0]), ValueError, "F"),
    ("derivative batch mismatch", lambda: NL.derivative(np.zeros((3, 12)), np.zeros((2, 4))), ValueError, "x"),
    ("derivative x 3-D", lambda: NL.derivative(np.zeros((1, 2, 12)), np.zeros(4)), ValueError, "x"),
    ("derivative complex", lambda: NL.derivative(np.zeros(12, complex), np.zeros(4)), TypeError, "x"),
    ("simulate F width", lambda: NL.simulate(np.zeros((10, 3)), None, dt=1e-3), ValueError, "F"),
    ("simulate F 4-D", lambda: NL.simulate(np.zeros((1, 1, 10, 4)), None, dt=1e-3), ValueError, "F"),
    ("simulate F nan", lambda: NL.simulate(np.full((10, 4), np.nan), None, dt=1e-3), ValueError, "F"),
    ("simulate x0 nan", lambda: NL.simulate(F10, np.full(12, np.nan), dt=1e-3), ValueError, "x0"),
    ("simulate x0 length", lambda: NL.simulate(F10, np.zeros(6), dt=1e-3), ValueError, "x0"),
    ("simulate x0 3-D", lambda: NL.simulate(F10, np.zeros((1, 1, 12)), dt=1e-3), ValueError, "x0"),
    ("simulate dt zero", lambda: NL.simulate(F10, None, dt=0.0), ValueError, "dt"),
    ("simulate dt negative", lambda: NL.simulate(F10, None, dt=-1e-3), ValueError, "dt"),
    ("simulate dt nan", lambda: NL.simulate(F10, None, dt=float("nan")), ValueError, "dt"),
    ("simulate dt string", lambda: NL.simulate(F10, None, dt="fast"), TypeError, "dt"),
    ("simulate method euler", lambda: NL.simulate(F10, None, dt=1e-3, method="euler"), ValueError, "method"),
    ("propagate method zoh", lambda: NL.propagate(F10, None, dt=1e-3, method="zoh"), ValueError, "method"),
    ("constant F without steps", lambda: NL.simulate(np.zeros(4), None, dt=1e-3), ValueError, "steps"),
    ("steps mismatch", lambda: NL.simulate(F10, None, dt=1e-3, steps=11), ValueError, "steps"),
    ("steps negative", lambda: NL.propagate(np.zeros(4), None, dt=1e-3, steps=-1), ValueError, "steps"),
    ("steps float", lambda: NL.propagate(np.zeros(4), None, dt=1e-3, steps=2.5), TypeError, "steps"),
    ("batch mismatch", lambda: NL.simulate(np.zeros((3, 10, 4)), np.zeros((2, 12)), dt=1e-3), ValueError, "x0"),
    ("empty batch", lambda: NL.propagate(F10, np.zeros((0, 12)), dt=1e-3), ValueError, "x0"),
    ("threads zero", lambda: NL.propagate(F10, None, dt=1e-3, threads=0), ValueError, "threads"),
    ("output too large", lambda: NL.simulate(np.zeros(4), np.zeros((10**6, 12)), dt=1e-3, steps=10**9),
     MemoryError, "GiB"),
    ("linearize p", lambda: qr.linearize("f450"), TypeError, "p"),
    ("linearize x_eq length", lambda: qr.linearize(P, np.zeros(11)), ValueError, "x_eq"),
    ("linearize x_eq 2-D", lambda: qr.linearize(P, np.zeros((1, 12))), ValueError, "x_eq"),
    ("linearize x_eq nan", lambda: qr.linearize(P, np.full(12, np.nan)), ValueError, "x_eq"),
    ("linearize u_eq length", lambda: qr.linearize(P, None, np.zeros(3)), ValueError, "u_eq"),
    ("linearize inputs", lambda: qr.linearize(P, inputs="torque"), ValueError, "inputs"),
]


@pytest.mark.parametrize("name,call,exc,word", BAD, ids=[c[0] for c in BAD])
def test_bad_input(name, call, exc, word):
    with pytest.raises(exc) as info:
        call()
    assert word in str(info.value), f"{name}: message {info.value!s} does not name {word!r}"


def test_linearize_at_singular_attitude_is_an_error():
    # θ = π/2: the Euler kinematics are singular; a clear error, never inf/nan entries
    x = np.zeros(12)
    x[7] = np.pi / 2
    with pytest.raises(ValueError, match="x_eq"):
        qr.linearize(P, x)


def test_bad_params_rejected_before_simulation():
    with pytest.raises(ValueError, match="mass"):
        qr.QuadParams(mass=0.0, arm=0.2, inertia=(1e-3, 1e-3, 2e-3), yaw_coeff=0.03)
    with pytest.raises(ValueError, match="inertia"):
        qr.QuadParams(mass=1.0, arm=0.2, inertia=(1e-3, -1e-3, 2e-3), yaw_coeff=0.03)
