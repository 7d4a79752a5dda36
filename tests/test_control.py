"""Control: CARE/DARE and LQR/DLQR vs scipy and python-control; the closed loop (linear and
nonlinear plant, mixer, rotor saturation) vs the NumPy reference and vs StateSpace."""

import control
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import quadrs as qr
from quadrs import reference as ref


def rel_close(a, b, rtol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def care_residual(A, B, Q, R, S):
    G = B @ np.linalg.solve(R, B.T)
    terms = (A.T @ S, S @ A, S @ G @ S, Q)
    res = terms[0] + terms[1] - terms[2] + terms[3]
    return np.max(np.abs(res)) / max(sum(np.max(np.abs(t)) for t in terms), 1e-300)


def dare_residual(A, B, Q, R, S):
    ASB = A.T @ S @ B
    terms = (A.T @ S @ A, S, ASB @ np.linalg.solve(R + B.T @ S @ B, ASB.T), Q)
    res = terms[0] - terms[1] - terms[2] + terms[3]
    return np.max(np.abs(res)) / max(sum(np.max(np.abs(t)) for t in terms), 1e-300)


def sorted_eigs(E):
    return np.sort_complex(np.asarray(E, dtype=complex).ravel())


def weights(p, kind):
    return (np.eye(12), np.eye(4)) if kind == "identity" else qr.default_weights(p)


WEIGHTS = ["identity", "default"]


# ---- Riccati equations on the paper's model ------------------------------------------------

@pytest.mark.parametrize("kind", WEIGHTS)
def test_care_paper_model_vs_scipy(preset, kind):
    s6 = qr.model_6dof(preset)
    Q, R = weights(preset, kind)
    S = qr.care(s6.A, s6.B, Q, R)[0]
    want = sla.solve_continuous_are(s6.A, s6.B, Q, R)
    assert S.shape == (12, 12)
    rel_close(S, want, 1e-8)
    assert care_residual(s6.A, s6.B, Q, R, S) <= 1e-10
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-12 * np.max(np.abs(S)))
    assert np.min(np.linalg.eigvalsh((S + S.T) / 2)) > 0  # positive definite here
    # rotor-force inputs too
    s6r = qr.model_6dof(preset, inputs="rotor")
    Sr = qr.care(s6r.A, s6r.B, Q, R)[0]
    rel_close(Sr, sla.solve_continuous_are(s6r.A, s6r.B, Q, R), 1e-8)
    assert care_residual(s6r.A, s6r.B, Q, R, Sr) <= 1e-10


@pytest.mark.parametrize("kind", WEIGHTS)
@pytest.mark.parametrize("dt", [2e-3, 1e-2])
def test_dare_paper_model_zoh_vs_scipy(preset, kind, dt):
    d6 = qr.model_6dof(preset).discretize(dt)
    Q, R = weights(preset, kind)
    S = qr.dare(d6.A, d6.B, Q, R)[0]
    want = sla.solve_discrete_are(d6.A, d6.B, Q, R)
    rel_close(S, want, 1e-8)
    assert dare_residual(d6.A, d6.B, Q, R, S) <= 1e-10


def test_lqr_paper_model_vs_python_control(preset):
    s6 = qr.model_6dof(preset)
    for kind in WEIGHTS:
        Q, R = weights(preset, kind)
        K, S, E = qr.lqr(s6, Q, R)
        Kc, Sc, Ec = control.lqr(s6.A, s6.B, Q, R)
        assert K.shape == (4, 12) and S.shape == (12, 12) and E.shape == (12,)
        assert np.iscomplexobj(E)
        rel_close(K, Kc, 1e-8)
        rel_close(S, Sc, 1e-8)
        rel_close(sorted_eigs(E), sorted_eigs(Ec), 1e-8)
        # E are the eigenvalues of A - BK, all in the open left half-plane
        rel_close(sorted_eigs(E), sorted_eigs(np.linalg.eigvals(s6.A - s6.B @ K)), 1e-9)
        assert np.all(E.real < 0)
        # K = R^-1 B' S
        rel_close(K, np.linalg.solve(R, s6.B.T @ S), 1e-12)
        # plain-matrix call form: the same bits
        K2, S2, E2 = qr.lqr(s6.A, s6.B, Q, R)
        np.testing.assert_array_equal(K2, K)
        np.testing.assert_array_equal(S2, S)
        np.testing.assert_array_equal(E2, E)


def test_dlqr_paper_model_vs_python_control(preset):
    d6 = qr.model_6dof(preset).discretize(1e-2)
    for kind in WEIGHTS:
        Q, R = weights(preset, kind)
        K, S, E = qr.dlqr(d6, Q, R)
        Kc, Sc, Ec = control.dlqr(d6.A, d6.B, Q, R)
        rel_close(K, Kc, 1e-8)
        rel_close(S, Sc, 1e-8)
        rel_close(sorted_eigs(E), sorted_eigs(Ec), 1e-8)
        assert np.all(np.abs(E) < 1)
        rel_close(K, np.linalg.solve(R + d6.B.T @ S @ d6.B, d6.B.T @ S @ d6.A), 1e-10)
        K2, S2, E2 = qr.dlqr(d6.A, d6.B, Q, R)
        np.testing.assert_array_equal(K2, K)
        np.testing.assert_array_equal(S2, S)
        np.testing.assert_array_equal(E2, E)
        # closed_loop_poles of the design: the same eigenvalues, inside the unit circle
        poles = qr.closed_loop_poles(d6, K)
        rel_close(poles, sorted_eigs(E), 1e-9)
        assert np.all(np.abs(poles) < 1)
        np.testing.assert_array_equal(poles, np.sort_complex(poles))


def test_closed_loop_poles_continuous_and_open_loop(preset):
    s6 = qr.model_6dof(preset)
    K, _, E = qr.lqr(s6, *qr.default_weights(preset))
    poles = qr.closed_loop_poles(s6, K)
    assert poles.shape == (12,) and np.all(poles.real < 0)
    rel_close(poles, sorted_eigs(E), 1e-9)
    # no feedback: the paper's open loop, all twelve poles at zero
    np.testing.assert_array_equal(qr.closed_loop_poles(s6, np.zeros((4, 12))), np.zeros(12))
    with pytest.raises(ValueError, match="K"):
        qr.closed_loop_poles(s6, np.zeros((12, 4)))
    with pytest.raises(TypeError, match="sys"):
        qr.closed_loop_poles(s6.A, K)


def test_scalar_and_1x1_weights():
    # a 1-state system in closed form: S = a + sqrt(a^2 + b^2 q / r) r / b^2
    a, b, q, r = 0.5, 2.0, 3.0, 0.7
    S = qr.care([[a]], [[b]], [[q]], [[r]])[0]
    want = (a + np.sqrt(a * a + b * b * q / r)) * r / (b * b)
    assert S[0, 0] == pytest.approx(want, rel=1e-13)
    K, S2, E = qr.lqr(np.array([[a]]), np.array([[b]]), np.array([[q]]), r)  # scalar R accepted
    assert K[0, 0] == pytest.approx(b * want / r, rel=1e-13)
    assert E[0].real == pytest.approx(a - b * K[0, 0], rel=1e-13)
    # DARE, scalar: a = 2, b = 1, q = 0, r = 1 gives S^2 - 3S = 0; the stabilizing root is S = 3
    np.testing.assert_allclose(qr.dare([[2.0]], [[1.0]], [[0.0]], [[1.0]])[0], [[3.0]], rtol=1e-13)
    # Q = 0 with unstable, controllable A: the stabilizing solution still exists (2 I here)
    np.testing.assert_allclose(qr.care(np.eye(2), np.eye(2), np.zeros((2, 2)), np.eye(2))[0], 2 * np.eye(2),
                               rtol=1e-13, atol=1e-13)


# ---- random stabilizable systems -----------------------------------------------------------

def random_system(seed, n, m, discrete):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) / np.sqrt(n) * (1.3 if discrete else 1.0)
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q = C @ C.T / n + 0.1 * np.eye(n)
    D = rng.normal(size=(m, m))
    R = D @ D.T / m + 0.5 * np.eye(m)
    return A, B, Q, R


sys_st = st.tuples(st.integers(0, 2**31 - 1), st.integers(1, 8), st.integers(1, 3))


def distance_to_uncontrollability(A, B):
    """min over the eigenvalues λ of A of σ_min([A − λI, B]): how far (A, B) is from losing
    stabilizability. Near 0 the Riccati solution is ill-conditioned (huge S) and no solver,
    scipy included, can meet a 1e-8 agreement; those systems are left out of the comparison
    (see test_ill_conditioned_no_worse_than_scipy)."""
    n = A.shape[0]
    return min(np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)[-1]
               for lam in np.linalg.eigvals(A))


@settings(max_examples=15, deadline=None)
@given(sys_st)
def test_care_random_vs_scipy(args):
    seed, n, m = args
    A, B, Q, R = random_system(seed, n, m, False)
    assume(distance_to_uncontrollability(A, B) >= 0.05)
    S = qr.care(A, B, Q, R)[0]
    rel_close(S, sla.solve_continuous_are(A, B, Q, R), 1e-8)
    assert care_residual(A, B, Q, R, S) <= 1e-10
    K, S2, E = qr.lqr(A, B, Q, R)
    Kc, _, Ec = control.lqr(A, B, Q, R)
    rel_close(K, Kc, 1e-8)
    rel_close(S2, S, 1e-12)
    rel_close(sorted_eigs(E), sorted_eigs(Ec), 1e-8)
    assert np.all(E.real < 0)


@settings(max_examples=15, deadline=None)
@given(sys_st)
def test_dare_random_vs_scipy(args):
    seed, n, m = args
    A, B, Q, R = random_system(seed, n, m, True)
    assume(distance_to_uncontrollability(A, B) >= 0.05)
    S = qr.dare(A, B, Q, R)[0]
    rel_close(S, sla.solve_discrete_are(A, B, Q, R), 1e-8)
    assert dare_residual(A, B, Q, R, S) <= 1e-10
    K, _, E = qr.dlqr(A, B, Q, R)
    Kc, _, Ec = control.dlqr(A, B, Q, R)
    rel_close(K, Kc, 1e-8)
    rel_close(sorted_eigs(E), sorted_eigs(Ec), 1e-8)
    assert np.all(np.abs(E) < 1)


def test_ill_conditioned_no_worse_than_scipy():
    # nearly uncontrollable (distance ~0.009, S ~ 1e8): the solvers differ by ~1e-7 relative,
    # and quadrs' residual is the smaller one
    A, B, Q, R = random_system(110, 8, 1, False)
    assert distance_to_uncontrollability(A, B) < 0.05
    S, Ss = qr.care(A, B, Q, R)[0], sla.solve_continuous_are(A, B, Q, R)
    assert care_residual(A, B, Q, R, S) <= care_residual(A, B, Q, R, Ss)
    rel_close(S, Ss, 1e-5)


def test_stabilizable_but_not_controllable():
    # a stable mode no input reaches: stabilizable, so a solution exists
    A = np.diag([-1.0, 0.5])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    rel_close(qr.care(A, B, Q, R)[0], sla.solve_continuous_are(A, B, Q, R), 1e-10)
    Ad = np.diag([0.5, 1.2])
    rel_close(qr.dare(Ad, B, Q, R)[0], sla.solve_discrete_are(Ad, B, Q, R), 1e-10)


# ---- Riccati / LQR errors ------------------------------------------------------------------

I2, B2, I1 = np.eye(2), np.ones((2, 1)), np.eye(1)
S6 = qr.model_6dof(qr.QuadParams.preset("f450"))
D6 = S6.discretize(0.01)

ARE_BAD = [
    ("care B zero", lambda: qr.care(I2, np.zeros((2, 1)), I2, I1), ValueError, "stabilizable"),
    ("lqr B zero", lambda: qr.lqr(I2, np.zeros((2, 1)), I2, I1), ValueError, "B"),
    ("dare B zero", lambda: qr.dare(1.5 * I2, np.zeros((2, 1)), I2, I1), ValueError, "stabilizable"),
    ("dlqr B zero", lambda: qr.dlqr(1.5 * I2, np.zeros((2, 1)), I2, I1), ValueError, "B"),
    ("6dof no thrust input", lambda: qr.lqr(S6.A, S6.B[:, 1:], np.eye(12), np.eye(3)), ValueError, "B"),
    ("Q indefinite, no stabilizing solution", lambda: qr.care([[1.0]], [[1.0]], [[-2.0]], [[1.0]]), ValueError, "Q:"),
    ("lqr Q negative, no stabilizing solution", lambda: qr.lqr(I2, I2, -2 * I2, I2), ValueError, "Q:"),
    ("Q not symmetric", lambda: qr.care(I2, B2, np.array([[1.0, 2.0], [0.0, 1.0]]), I1), ValueError, "Q"),
    ("dare Q indefinite, no stabilizing solution", lambda: qr.dare([[1.0]], [[1.0]], [[-0.25]], [[1.0]]), ValueError, "Q:"),
    ("R singular", lambda: qr.care(I2, B2, I2, np.zeros((1, 1))), ValueError, "R"),
    ("R negative", lambda: qr.lqr(I2, B2, I2, -I1), ValueError, "R"),
    ("dlqr R negative", lambda: qr.dlqr(I2, B2, I2, -I1), ValueError, "R"),
    ("Q unobservable imaginary-axis mode", lambda: qr.lqr(S6, np.zeros((12, 12)), np.eye(4)), ValueError, "Q"),
    ("dare unit-circle mode unweighted", lambda: qr.dare([[1.0]], [[1.0]], [[0.0]], [[1.0]]), ValueError, "Q"),
    ("A not square", lambda: qr.care(np.ones((2, 3)), B2, I2, I1), ValueError, "A"),
    ("B rows", lambda: qr.care(I2, np.ones((3, 1)), I2, I1), ValueError, "B"),
    ("Q shape", lambda: qr.lqr(I2, B2, np.eye(3), I1), ValueError, "Q"),
    ("R shape", lambda: qr.dare(I2, B2, I2, np.eye(2)), ValueError, "R"),
    ("A nan", lambda: qr.care(np.full((2, 2), np.nan), B2, I2, I1), ValueError, "A"),
    ("Q complex", lambda: qr.care(I2, B2, I2 * 1j, I1), TypeError, "Q"),
    ("dlqr on continuous system", lambda: qr.dlqr(S6, np.eye(12), np.eye(4)), ValueError, "sys"),
    ("lqr wrong arity", lambda: qr.lqr(I2, B2, I2), TypeError, "lqr"),
    ("dlqr wrong arity", lambda: qr.dlqr(D6), TypeError, "dlqr"),
    ("bryson zero tolerance", lambda: qr.bryson([0.1, 0.0], [1.0]), ValueError, "max_state"),
    ("bryson negative input", lambda: qr.bryson([0.1], [-1.0]), ValueError, "max_input"),
    ("bryson nan", lambda: qr.bryson([np.nan], [1.0]), ValueError, "max_state"),
    ("default_weights p", lambda: qr.default_weights("f450"), TypeError, "p"),
]


@pytest.mark.parametrize("name,call,exc,word", ARE_BAD, ids=[c[0] for c in ARE_BAD])
def test_are_bad_input(name, call, exc, word):
    with pytest.raises(exc) as info:
        call()
    assert word in str(info.value), f"{name}: message {info.value!s} does not name {word!r}"


# ---- weights -------------------------------------------------------------------------------

def test_bryson():
    Q, R = qr.bryson([0.1, 0.5, 2.0], [4.0, 0.25])
    np.testing.assert_allclose(Q, np.diag([100.0, 4.0, 0.25]), rtol=1e-15)
    np.testing.assert_allclose(R, np.diag([1 / 16, 16.0]), rtol=1e-15)
    np.testing.assert_array_equal(Q, np.diag(np.diag(Q)))
    assert Q.shape == (3, 3) and R.shape == (2, 2)


def test_default_weights(preset):
    Q, R = qr.default_weights(preset)
    assert Q.shape == (12, 12) and R.shape == (4, 4)
    np.testing.assert_array_equal(Q, np.diag(np.diag(Q)))
    np.testing.assert_array_equal(R, np.diag(np.diag(R)))
    xmax = np.array([0.1] * 3 + [0.5] * 3 + [0.1, 0.1, 0.2] + [1.0] * 3)
    np.testing.assert_allclose(np.diag(Q), 1 / xmax**2, rtol=1e-15)
    mg = preset.mass * preset.g
    umax = np.array([0.3 * mg, 0.3 * preset.arm * mg / 2, 0.3 * preset.arm * mg / 2, 0.3 * preset.yaw_coeff * mg / 2])
    np.testing.assert_allclose(np.diag(R), 1 / umax**2, rtol=1e-14)
    # the design with them stabilizes the 6DOF model
    K, _, E = qr.lqr(qr.model_6dof(preset), Q, R)
    assert np.all(E.real < 0)


# ---- closed loop ---------------------------------------------------------------------------

def design(p):
    return qr.lqr(qr.model_6dof(p), *qr.default_weights(p))[0]


@pytest.fixture(scope="module")
def gains():
    return {name: design(qr.QuadParams.preset(name)) for name in ("f450", "crazyflie")}


def K_of(gains, p):
    return gains["crazyflie" if p == qr.QuadParams.preset("crazyflie") else "f450"]


def test_linear_closed_loop_converges_from_1m_offset(preset, gains):
    K = K_of(gains, preset)
    x0 = np.zeros(12)
    x0[:3] = [1.0, 1.0, 1.0]
    cl = qr.closed_loop(preset, K, plant="linear", x0=x0, dt=2e-3, steps=3000)
    assert cl.status == "ok" and cl.stable
    assert np.max(np.abs(cl.x[-1, :3])) < 0.01
    assert np.max(np.abs(cl.x[-1])) < 0.01
    # the same with a 1 m step of the setpoint instead
    cl = qr.closed_loop(preset, K, plant="linear", reference=[1.0, -1.0, -1.0, 0.0], dt=2e-3, steps=3000)
    assert np.max(np.abs(cl.x[-1, :3] - [1.0, -1.0, -1.0])) < 0.01


def test_nonlinear_closed_loop_converges_from_small_tilts(preset, gains):
    K = K_of(gains, preset)
    X0 = np.zeros((4, 12))
    X0[0, 6] = 0.1
    X0[1, 7] = -0.1
    X0[2, 6:9] = [0.1, 0.1, 0.1]
    X0[3, 9:12] = [0.3, -0.3, 0.2]
    cl = qr.closed_loop(preset, K, plant="nonlinear", x0=X0, dt=2e-3, steps=2000)
    assert list(cl.status) == ["ok"] * 4 and np.all(cl.stable)
    assert np.max(np.abs(cl.x[:, -1])) < 1e-3
    np.testing.assert_array_equal(cl.status_step, [-1] * 4)


def test_nonlinear_closed_loop_reports_saturation_and_divergence(gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    x0 = np.zeros(12)
    x0[6] = 0.5  # a larger tilt: the rotors saturate but the loop recovers
    cl = qr.closed_loop(p, K, plant="nonlinear", x0=x0, dt=2e-3, steps=2000)
    assert cl.status == "ok" and cl.saturated_steps > 0
    assert cl.saturated_steps == int(np.sum(np.any(cl.saturated, axis=-1)))
    assert np.all(cl.F <= p.max_rotor_force) and np.all(cl.F >= 0)
    assert np.max(np.abs(cl.x[-1])) < 1e-3
    # a large position step: saturated and out of the envelope (tilt > 1.4 rad)
    cl = qr.closed_loop(p, K, plant="nonlinear", reference=[5.0, 0.0, 0.0, 0.0], dt=2e-3, steps=1000)
    assert cl.status == "diverged" and not cl.stable
    k = cl.status_step
    assert 0 < k < 1000 and cl.saturated_steps > 0
    # x[k] is the first state outside the envelope (default max_tilt 1.4 rad)
    assert np.max(np.abs(cl.x[k, 6:8])) > 1.4 >= np.max(np.abs(cl.x[k - 1, 6:8]))
    np.testing.assert_array_equal(cl.x[k:], np.broadcast_to(cl.x[k], cl.x[k:].shape))  # frozen
    # a 1.5 rad initial roll with a low envelope: diverged at once
    x0 = np.zeros(12)
    x0[6] = 1.5
    cl = qr.closed_loop(p, K, plant="nonlinear", x0=x0, dt=2e-3, steps=500, envelope=qr.Envelope(max_tilt=1.0))
    assert cl.status == "diverged" and cl.status_step == 0
    # in a batch, the envelope stops only the run that leaves it
    X0 = np.zeros((3, 12))
    X0[1, 6] = 0.7
    X0[2, 6] = 0.2
    cl = qr.closed_loop(p, K, plant="nonlinear", x0=X0, dt=2e-3, steps=500, envelope=qr.Envelope(max_tilt=0.5))
    assert list(cl.status) == ["ok", "diverged", "ok"]
    np.testing.assert_array_equal(cl.stable, [True, False, True])
    alone = qr.closed_loop(p, K, plant="nonlinear", x0=X0[2], dt=2e-3, steps=500, envelope=qr.Envelope(max_tilt=0.5))
    np.testing.assert_array_equal(cl.x[2], alone.x)


def test_envelope_position_bound(gains):
    p = qr.QuadParams.preset("f450")
    x0 = np.zeros(12)
    x0[0] = 3.0
    cl = qr.closed_loop(p, gains["f450"], plant="linear", x0=x0, dt=2e-3, steps=100,
                        envelope=qr.Envelope(max_position=2.0))
    assert cl.status == "diverged" and cl.status_step == 0
    cl = qr.closed_loop(p, gains["f450"], plant="linear", x0=x0, dt=2e-3, steps=100,
                        envelope=qr.Envelope(max_tilt=np.inf, max_position=np.inf))
    assert cl.status == "ok"


def test_singular_closed_loop_is_reported(gains):
    # pitching through θ = π/2 with the envelope switched off: the run stops, flagged singular
    p = qr.QuadParams.preset("f450")
    x0 = np.zeros(12)
    x0[7], x0[10] = 1.5, 8.0
    cl = qr.closed_loop(p, np.zeros((4, 12)), plant="nonlinear", x0=x0, dt=2e-3, steps=50,
                        envelope=qr.Envelope(max_tilt=np.inf))
    assert cl.status == "singular" and cl.status_step >= 0
    assert np.all(np.isfinite(cl.x)) and np.max(cl.x[:, 7]) < np.pi / 2


def test_linear_closed_loop_equals_discrete_statespace(gains):
    """No saturation, p_true = None: the closed loop is x+ = (Phi - Gamma K) x + Gamma K r."""
    p = qr.QuadParams.preset("f450")
    K = gains["f450"]
    dt, T = 2e-3, 400
    A, B_U = ref.model_6dof(p)[:2]
    Phi, Gamma = ref.rk4_transition(A, B_U, dt)
    rng = np.random.default_rng(7)
    X0 = np.zeros((3, 12))
    X0[:, :3] = rng.uniform(-0.1, 0.1, (3, 3))
    X0[:, 6:9] = rng.uniform(-0.02, 0.02, (3, 3))
    r4 = np.array([0.05, -0.03, -0.05, 0.02])
    r = np.zeros(12)
    r[[0, 1, 2, 8]] = r4
    cl = qr.closed_loop(p, K, plant="linear", x0=X0, reference=r4, dt=dt, steps=T)
    np.testing.assert_array_equal(cl.saturated_steps, [0, 0, 0])
    assert not cl.saturated.any()
    ss = qr.StateSpace(Phi - Gamma @ K, Gamma @ K, dt=dt)
    tr = ss.simulate(r, X0, steps=T)
    rel_close(cl.x, tr.x, 1e-12)
    # the commanded inputs are U = -K (x - r), F = M^-1 (U + [m g, 0, 0, 0])
    rel_close(cl.u, -(cl.x[:, :-1] - r) @ K.T, 1e-12)
    hover = np.array([p.mass * p.g, 0, 0, 0])
    rel_close(cl.F, (cl.u + hover) @ np.linalg.inv(p.mixer()).T, 1e-12)
    # regulation to the origin, single run
    one = qr.closed_loop(p, K, plant="linear", x0=X0[0], dt=dt, steps=T)
    rel_close(one.x, qr.StateSpace(Phi - Gamma @ K, np.zeros((12, 1)), dt=dt).simulate(None, X0[0], steps=T).x,
              1e-12)


# ---- closed loop vs the NumPy reference ----------------------------------------------------

N_CL, T_CL, DT = 4, 250, 2e-3


def start_states(seed=3):
    rng = np.random.default_rng(seed)
    X0 = np.zeros((N_CL, 12))
    X0[:, :3] = rng.uniform(-0.8, 0.8, (N_CL, 3))
    X0[:, 6:8] = rng.uniform(-0.5, 0.5, (N_CL, 2))
    X0[:, 9:12] = rng.uniform(-0.5, 0.5, (N_CL, 3))
    return X0


def compare(cl, r, saturating=None):
    rel_close(cl.x, r.x)
    rel_close(cl.u, r.u)
    rel_close(cl.F, r.F)
    np.testing.assert_array_equal(cl.saturated, r.saturated)
    np.testing.assert_array_equal(cl.saturated_steps, np.sum(np.any(r.saturated, axis=-1), axis=-1))
    np.testing.assert_array_equal(cl.t, r.t)
    if saturating:
        assert np.all(np.asarray(cl.saturated_steps) > 0)
    assert np.all(np.asarray(cl.status) == "ok")


PLANTS = ["nonlinear", "linear"]


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_saturating(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states()
    sp = [0.2, 0.0, -0.3, 0.1]
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, reference=sp, dt=DT, steps=T_CL)
    r = ref.closed_loop(p, K, X0, sp, DT, T_CL, plant=plant)
    compare(cl, r, saturating=True)
    assert np.any(cl.F == p.max_rotor_force) and np.any(cl.F == 0.0)  # both bounds reached
    # final states only, vs the reference's final-state loop
    xf = qr.closed_loop(p, K, plant=plant, x0=X0, reference=sp, dt=DT, steps=T_CL, full=False)
    rel_close(xf.x, ref.closed_loop_final(p, K, X0, sp, DT, T_CL, plant=plant))
    # single run
    one = qr.closed_loop(p, K, plant=plant, x0=X0[1], reference=sp, dt=DT, steps=T_CL)
    compare(one, ref.closed_loop(p, K, X0[1], sp, DT, T_CL, plant=plant))


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_f450(plant, gains):
    p = qr.QuadParams.preset("f450")
    K = gains["f450"]
    X0 = start_states(5)
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant))


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_true_params_single(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    pt = p.replace(mass=0.031, inertia=(1.8e-5, 1.55e-5, 3.1e-5), arm=0.05, yaw_coeff=0.0065, max_rotor_force=0.13)
    K = gains["crazyflie"]
    X0 = start_states(11)
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, p_true=pt)
    r = ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, p_true=pt)
    compare(cl, r)
    # the true vehicle matters
    nominal = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL)
    assert np.max(np.abs(nominal.x - cl.x)) > 1e-4


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_true_params_list(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    rng = np.random.default_rng(2)
    plist = [p.replace(mass=m, inertia=tuple(np.array(p.inertia) * s)) for m, s in
             zip(rng.uniform(0.024, 0.030, N_CL), rng.uniform(0.9, 1.1, (N_CL, 3)))]
    K = gains["crazyflie"]
    X0 = start_states(12)
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, p_true=plist)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, p_true=plist))
    # one initial state, N vehicles: a batch of N, as in the reference
    cl1 = qr.closed_loop(p, K, plant=plant, x0=X0[1], dt=DT, steps=T_CL, p_true=plist)
    assert cl1.x.shape == (N_CL, T_CL + 1, 12)
    compare(cl1, ref.closed_loop(p, K, X0[1], np.zeros(4), DT, T_CL, plant=plant, p_true=plist))
    # run i flies vehicle i: the same bits as run i alone with p_true = plist[i]
    for i in (0, 3):
        one = qr.closed_loop(p, K, plant=plant, x0=X0[i], dt=DT, steps=T_CL, p_true=plist[i])
        np.testing.assert_array_equal(cl.x[i], one.x)


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_true_params_dict(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    rng = np.random.default_rng(4)
    d = dict(
        mass=rng.uniform(0.024, 0.030, N_CL),
        inertia=np.array(p.inertia) * rng.uniform(0.9, 1.1, (N_CL, 3)),
        arm=rng.uniform(0.04, 0.05, N_CL),
        yaw_coeff=rng.uniform(0.005, 0.007, N_CL),
        max_rotor_force=np.array([0.10, 0.12, np.inf, 0.1125]),
    )
    K = gains["crazyflie"]
    X0 = start_states(13)
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, p_true=d)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, p_true=d))
    assert np.all(cl.F[2] >= 0) and np.max(cl.F[2]) > 0  # run 2: no upper limit
    # default x0 (hover at the origin) for all N vehicles, towards a setpoint
    cl1 = qr.closed_loop(p, K, plant=plant, reference=[0.3, 0.0, -0.2, 0.0], dt=DT, steps=T_CL, p_true=d)
    assert cl1.x.shape == (N_CL, T_CL + 1, 12)
    compare(cl1, ref.closed_loop(p, K, np.zeros(12), [0.3, 0.0, -0.2, 0.0], DT, T_CL, plant=plant, p_true=d))
    # a dict with only some keys: the others are the nominal vehicle's
    d2 = dict(mass=d["mass"])
    cl2 = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, p_true=d2)
    plist = [p.replace(mass=float(m)) for m in d["mass"]]
    cl3 = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, p_true=plist)
    np.testing.assert_array_equal(cl2.x, cl3.x)


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_control_every(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states(14)
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, control_every=5)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, control_every=5))
    # U is held for 5 steps
    np.testing.assert_array_equal(cl.u[:, 0:5], np.broadcast_to(cl.u[:, :1], (N_CL, 5, 4)))
    assert np.any(cl.u[:, 5] != cl.u[:, 4])


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_feedforward(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states(15)
    rng = np.random.default_rng(5)
    ff = rng.normal(scale=2e-3, size=(T_CL, 4)) * [p.mass * p.g, 1e-2, 1e-2, 1e-2]
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, feedforward=ff)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, feedforward=ff))
    ffc = np.array([0.01 * p.mass * p.g, 0.0, 0.0, 1e-6])
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=T_CL, feedforward=ffc)
    compare(cl, ref.closed_loop(p, K, X0, np.zeros(4), DT, T_CL, plant=plant, feedforward=ffc))


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_setpoint_series(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states(16)
    series = np.zeros((T_CL, 4))
    series[:, 0] = np.linspace(0.0, 1.0, T_CL)
    series[T_CL // 2:, 2] = -0.5
    series[:, 3] = 0.2
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, reference=series, dt=DT, steps=T_CL)
    compare(cl, ref.closed_loop(p, K, X0, series, DT, T_CL, plant=plant))
    # full-state series (T, 12)
    full = np.zeros((T_CL, 12))
    full[:, [0, 1, 2, 8]] = series
    full[:, 3] = 1.0 / (T_CL * DT)  # velocity reference of the ramp
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, reference=full, dt=DT, steps=T_CL)
    compare(cl, ref.closed_loop(p, K, X0, full, DT, T_CL, plant=plant))


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_vs_reference_per_run_setpoints(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states(17)
    sp = np.random.default_rng(6).uniform(-1, 1, (N_CL, 1, 4))
    cl = qr.closed_loop(p, K, plant=plant, x0=X0, reference=sp, dt=DT, steps=T_CL)
    compare(cl, ref.closed_loop(p, K, X0, sp, DT, T_CL, plant=plant))
    # one initial state, N setpoints: a batch of N
    cl = qr.closed_loop(p, K, plant=plant, x0=X0[0], reference=sp, dt=DT, steps=T_CL)
    assert cl.x.shape == (N_CL, T_CL + 1, 12)
    compare(cl, ref.closed_loop(p, K, X0[0], sp, DT, T_CL, plant=plant))


# ---- shapes, determinism -------------------------------------------------------------------

def test_closed_loop_shapes_and_full_false(gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    X0 = start_states(20)
    T = 60
    one = qr.closed_loop(p, K, x0=X0[0], dt=DT, steps=T)
    assert isinstance(one, qr.ClosedLoopResult)
    assert one.t.shape == (T + 1,) and one.x.shape == (T + 1, 12)
    assert one.u.shape == one.F.shape == one.saturated.shape == (T, 4)
    assert one.saturated.dtype == bool
    assert isinstance(one.status, str) and isinstance(one.status_step, int) and isinstance(one.saturated_steps, int)
    np.testing.assert_array_equal(one.x[0], X0[0])
    np.testing.assert_array_equal(one.t, np.arange(T + 1) * DT)
    batch = qr.closed_loop(p, K, x0=X0, dt=DT, steps=T)
    assert batch.x.shape == (N_CL, T + 1, 12)
    assert batch.u.shape == batch.F.shape == batch.saturated.shape == (N_CL, T, 4)
    assert batch.status.shape == batch.status_step.shape == batch.saturated_steps.shape == (N_CL,)
    np.testing.assert_array_equal(batch.x[0], one.x)  # batch row = single run, bit for bit
    for full in (one, batch):
        fin = qr.closed_loop(p, K, x0=full.x[..., 0, :], dt=DT, steps=T, full=False)
        assert fin.u is None and fin.F is None and fin.saturated is None
        np.testing.assert_array_equal(fin.x, full.x[..., -1, :])
        np.testing.assert_array_equal(fin.saturated_steps, full.saturated_steps)
        np.testing.assert_array_equal(fin.status_step, full.status_step)
    assert qr.closed_loop(p, K, x0=X0[0], dt=DT, steps=T, full=False).x.shape == (12,)
    # defaults: hover at the origin stays there
    rest = qr.closed_loop(p, K, dt=DT, steps=T)
    np.testing.assert_array_equal(rest.x, np.zeros((T + 1, 12)))
    # p_true list makes a batch even of one
    lst = qr.closed_loop(p, K, x0=X0[:1], dt=DT, steps=T, p_true=[p])
    assert lst.x.shape == (1, T + 1, 12)
    np.testing.assert_array_equal(lst.x[0], one.x)
    # zero steps
    z = qr.closed_loop(p, K, x0=X0, dt=DT, steps=0)
    assert z.x.shape == (N_CL, 1, 12) and z.u.shape == (N_CL, 0, 4)


@pytest.mark.parametrize("plant", PLANTS)
def test_closed_loop_threads_and_batch_bitwise(plant, gains):
    p = qr.QuadParams.preset("crazyflie")
    K = gains["crazyflie"]
    rng = np.random.default_rng(21)
    X0 = np.zeros((40, 12))
    X0[:, :3] = rng.uniform(-1, 1, (40, 3))
    X0[:, 6:8] = rng.uniform(-0.6, 0.6, (40, 2))
    a = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=100, threads=1)
    b = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=100, threads=2)
    for f in ("x", "u", "F", "saturated", "status", "status_step", "saturated_steps"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    for i in (0, 17, 39):
        np.testing.assert_array_equal(a.x[i], qr.closed_loop(p, K, plant=plant, x0=X0[i], dt=DT, steps=100).x)
    c = qr.closed_loop(p, K, plant=plant, x0=X0, dt=DT, steps=100, threads=2, full=False)
    np.testing.assert_array_equal(c.x, a.x[:, -1])


# ---- closed-loop bad input -----------------------------------------------------------------

PF = qr.QuadParams.preset("f450")
KZ = np.zeros((4, 12))

CL_BAD = [
    ("p not QuadParams", lambda: qr.closed_loop("f450", KZ), TypeError, "p"),
    ("K wrong shape", lambda: qr.closed_loop(PF, np.zeros((12, 4))), ValueError, "K"),
    ("K nan", lambda: qr.closed_loop(PF, np.full((4, 12), np.nan)), ValueError, "K"),
    ("K 1-D", lambda: qr.closed_loop(PF, np.zeros(48)), ValueError, "K"),
    ("x0 nan", lambda: qr.closed_loop(PF, KZ, x0=np.full(12, np.nan), steps=5), ValueError, "x0"),
    ("x0 length", lambda: qr.closed_loop(PF, KZ, x0=np.zeros(6), steps=5), ValueError, "x0"),
    ("x0 empty batch", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((0, 12)), steps=5), ValueError, "x0"),
    ("unknown plant", lambda: qr.closed_loop(PF, KZ, plant="hybrid", steps=5), ValueError, "plant"),
    ("control_every zero", lambda: qr.closed_loop(PF, KZ, steps=5, control_every=0), ValueError, "control_every"),
    ("control_every float", lambda: qr.closed_loop(PF, KZ, steps=5, control_every=1.5), TypeError, "control_every"),
    ("dt zero", lambda: qr.closed_loop(PF, KZ, dt=0.0, steps=5), ValueError, "dt"),
    ("steps negative", lambda: qr.closed_loop(PF, KZ, steps=-1), ValueError, "steps"),
    ("reference series length", lambda: qr.closed_loop(PF, KZ, steps=5, reference=np.zeros((4, 4))), ValueError,
     "reference"),
    ("reference width", lambda: qr.closed_loop(PF, KZ, steps=5, reference=np.zeros(5)), ValueError, "reference"),
    ("reference nan", lambda: qr.closed_loop(PF, KZ, steps=5, reference=[np.nan, 0, 0, 0]), ValueError, "reference"),
    ("per-run setpoints count", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((3, 12)), steps=5,
                                                       reference=np.zeros((2, 1, 4))), ValueError, "reference"),
    ("per-run setpoints axis 1", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((3, 12)), steps=5,
                                                        reference=np.zeros((3, 2, 4))), ValueError, "reference"),
    ("p_true list length", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((3, 12)), steps=5, p_true=[PF, PF]),
     ValueError, "p_true"),
    ("p_true list item", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((2, 12)), steps=5, p_true=[PF, "f450"]),
     TypeError, "p_true"),
    ("p_true dict key", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((2, 12)), steps=5, p_true={"wings": [1, 2]}),
     ValueError, "p_true"),
    ("p_true dict length", lambda: qr.closed_loop(PF, KZ, x0=np.zeros((2, 12)), steps=5,
                                                  p_true={"mass": [1.0, 2.0, 3.0]}), ValueError, "p_true"),
    ("feedforward shape", lambda: qr.closed_loop(PF, KZ, steps=5, feedforward=np.zeros((4, 4))), ValueError,
     "feedforward"),
    ("envelope type", lambda: qr.closed_loop(PF, KZ, steps=5, envelope=1.4), TypeError, "envelope"),
    ("Envelope negative tilt", lambda: qr.Envelope(max_tilt=-1.0), ValueError, "max_tilt"),
    ("Envelope string", lambda: qr.Envelope(max_position="far"), TypeError, "max_position"),
    ("threads zero", lambda: qr.closed_loop(PF, KZ, steps=5, threads=0), ValueError, "threads"),
]


@pytest.mark.parametrize("name,call,exc,word", CL_BAD, ids=[c[0] for c in CL_BAD])
def test_closed_loop_bad_input(name, call, exc, word):
    with pytest.raises(exc) as info:
        call()
    assert word in str(info.value), f"{name}: message {info.value!s} does not name {word!r}"
