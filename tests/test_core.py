"""Core: models, discretization, RK4 and discrete propagation, compared with the NumPy
reference, scipy and python-control."""

import numpy as np
import pytest
import scipy.signal
from hypothesis import given
from hypothesis import strategies as st

import quadrs as qr
from quadrs import reference as ref

G = 9.81


def rel_close(a, b, rtol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


params_st = st.builds(
    # Iz between |Ix - Iy| and Ix + Iy: the principal moments of a rigid body
    lambda m, d, ix, iy, f, c, g, layout: qr.QuadParams(
        m, d, (ix, iy, abs(ix - iy) + f * (ix + iy - abs(ix - iy))), c, g, None, layout),
    st.floats(0.01, 20), st.floats(0.02, 1.0), st.floats(1e-6, 1.0), st.floats(1e-6, 1.0),
    st.floats(0.05, 1.0), st.floats(1e-4, 0.5), st.floats(1.0, 25.0), st.sampled_from(["plus", "x"]),
)


# ---- parameters ------------------------------------------------------------------------------

def test_presets_match_conventions():
    assert qr.presets() == ("f450", "crazyflie")
    f = qr.QuadParams.preset("f450")
    assert (f.mass, f.arm, f.inertia, f.g, f.max_rotor_force, f.layout) == (
        0.468, 0.225, (4.856e-3, 4.856e-3, 8.801e-3), 9.81, None, "plus")
    assert f.yaw_coeff == pytest.approx(0.03826, abs=5e-6)
    c = qr.QuadParams.preset("crazyflie")
    assert (c.mass, c.arm, c.yaw_coeff, c.max_rotor_force) == (0.027, 0.046, 0.005964552, 0.1125)
    assert c.inertia == (16.571710e-6, 16.655602e-6, 29.261652e-6)
    assert f.hover_force == pytest.approx(0.468 * 9.81 / 4)
    assert qr.QuadParams.preset("crazyflie", layout="x").layout == "x"


def test_params_round_trip(tmp_path, preset):
    d = preset.to_dict()
    assert qr.QuadParams.from_dict(d) == preset
    toml = tmp_path / "p.toml"
    mrf = "\"none\"" if preset.max_rotor_force is None else repr(preset.max_rotor_force)
    toml.write_text(
        "[params]\n"
        f"mass = {preset.mass!r}\narm = {preset.arm!r}\ninertia = {list(preset.inertia)!r}\n"
        f"yaw_coeff = {preset.yaw_coeff!r}\ng = {preset.g!r}\nmax_rotor_force = {mrf}\nlayout = \"{preset.layout}\"\n"
    )
    assert qr.QuadParams.from_toml(toml) == preset
    (tmp_path / "q.toml").write_text('preset = "f450"\nmass = 0.5\n')
    assert qr.QuadParams.from_toml(tmp_path / "q.toml").mass == 0.5


def test_mixer_matches_conventions(preset):
    d, c = preset.arm, preset.yaw_coeff
    M = np.array([[1, 1, 1, 1], [0, d, 0, -d], [d, 0, -d, 0], [-c, c, -c, c]])
    np.testing.assert_array_equal(preset.mixer(), M)
    rel_close(preset.mixer() @ preset.mixer_inverse(), np.eye(4), 1e-12)
    np.testing.assert_allclose(preset.mixer(), ref.mixer(preset), rtol=1e-15)


@given(params_st, st.lists(st.floats(0, 5), min_size=4, max_size=4))
def test_x_layout_torques(p, F):
    p = p.replace(layout="x")
    F1, F2, F3, F4 = F
    a = p.arm / np.sqrt(2)
    T, tx, ty, tz = p.mixer() @ np.array(F)
    assert T == pytest.approx(F1 + F2 + F3 + F4, rel=1e-12, abs=1e-12)
    assert tx == pytest.approx(a * (-F1 + F2 + F3 - F4), rel=1e-12, abs=1e-12)
    assert ty == pytest.approx(a * (F1 + F2 - F3 - F4), rel=1e-12, abs=1e-12)
    assert tz == pytest.approx(p.yaw_coeff * (-F1 + F2 - F3 + F4), rel=1e-12, abs=1e-12)


# ---- models ----------------------------------------------------------------------------------

def conventions_6dof(p):
    A = np.zeros((12, 12))
    A[0, 3] = A[1, 4] = A[2, 5] = 1
    A[3, 7] = -p.g
    A[4, 6] = p.g
    A[6, 9] = A[7, 10] = A[8, 11] = 1
    B = np.zeros((12, 4))
    B[5, 0] = -1 / p.mass
    B[9, 1] = 1 / p.inertia[0]
    B[10, 2] = 1 / p.inertia[1]
    B[11, 3] = 1 / p.inertia[2]
    C = np.zeros((6, 12))
    C[[0, 1, 2, 3, 4, 5], [0, 1, 2, 6, 7, 8]] = 1
    return A, B, C


def test_model_6dof_entries(preset):
    s = qr.model_6dof(preset)
    A, B, C = conventions_6dof(preset)
    np.testing.assert_array_equal(s.A, A)
    np.testing.assert_array_equal(s.B, B)
    np.testing.assert_array_equal(s.C, C)
    np.testing.assert_array_equal(s.D, np.zeros((6, 4)))
    assert (s.n_states, s.n_inputs, s.n_outputs) == (12, 4, 6)
    assert s.states[:3] == ("x", "y", "z") and s.inputs == ("U1", "U2", "U3", "U4")
    assert s.outputs == ("x", "y", "z", "phi", "theta", "psi")
    assert s.dt is None


@given(params_st)
def test_models_vs_reference(p):
    for got, want in zip(
        (qr.model_6dof(p).A, qr.model_6dof(p).B, qr.model_6dof(p, "rotor").B, qr.model_3dof(p).B),
        (ref.model_6dof(p)[0], ref.model_6dof(p)[1], ref.model_6dof(p, "rotor")[1], ref.model_3dof(p)[1]),
    ):
        rel_close(got, want, 1e-14)
    A, B, C = conventions_6dof(p)
    np.testing.assert_array_equal(qr.model_6dof(p).B, B)
    rel_close(qr.model_6dof(p, inputs="rotor").B, B @ p.mixer(), 1e-15)


def test_model_3dof_entries(preset):
    s = qr.model_3dof(preset)
    d, c = preset.arm, preset.yaw_coeff
    Ix, Iy, Iz = preset.inertia
    A = np.zeros((6, 6))
    A[0, 3] = A[1, 4] = A[2, 5] = 1
    np.testing.assert_array_equal(s.A, A)
    np.testing.assert_allclose(s.B[3], d / Ix * np.array([0, 1, 0, -1]), rtol=1e-15)
    np.testing.assert_allclose(s.B[4], d / Iy * np.array([1, 0, -1, 0]), rtol=1e-15)
    np.testing.assert_allclose(s.B[5], c / Iz * np.array([-1, 1, -1, 1]), rtol=1e-15)
    np.testing.assert_array_equal(s.B[:3], 0)
    np.testing.assert_array_equal(s.C, np.hstack([np.eye(3), np.zeros((3, 3))]))
    assert s.inputs == ("F1", "F2", "F3", "F4")


def test_poles_controllability(preset):
    s6 = qr.model_6dof(preset)
    np.testing.assert_array_equal(s6.poles(), np.zeros(12))
    assert s6.is_controllable() and s6.is_observable() and not s6.is_stable()
    np.testing.assert_array_equal(qr.ctrb(s6.A, s6.B)[:, :4], s6.B)
    assert qr.obsv(s6.A, s6.C).shape == (72, 12)


def test_to_scipy_and_control(preset):
    import control

    s = qr.model_6dof(preset)
    ss = s.to_scipy()
    np.testing.assert_array_equal(ss.A, s.A)
    cs = s.to_control()
    np.testing.assert_array_equal(cs.B, s.B)
    d = s.discretize(0.01)
    assert d.to_control().dt == 0.01 and d.to_scipy().dt == 0.01


# ---- the paper's errata ----------------------------------------------------------------------

def test_errata_records():
    ids = [e.id for e in qr.paper.errata()]
    assert ids == ["E1", "E2", "E3", "E4", "E5", "E6", "E7"]
    assert all(e.printed and e.correct and e.why for e in qr.paper.errata())


def test_printed_6dof_differs_in_exactly_the_errata_entries(preset):
    A_p, B_p, C_p, D_p = qr.paper.printed_matrices("6dof", preset)
    s = qr.model_6dof(preset)
    named = {(e[0], e[1], e[2]) for er in qr.paper.errata() if er.id in ("E3", "E4", "E5") for e in er.entries}
    diff = {("A", i, j) for i, j in zip(*np.nonzero(A_p != s.A))}
    diff |= {("B", i, j) for i, j in zip(*np.nonzero(B_p != s.B))}
    assert diff == named
    np.testing.assert_array_equal(C_p, s.C)
    np.testing.assert_array_equal(D_p, s.D)
    # eq. 26 itself only has the sign of 1/m wrong (E3)
    A26, B26, _, _ = qr.paper.printed_matrices("6dof", preset, source="eq26")
    np.testing.assert_array_equal(A26, s.A)
    assert {(i, j) for i, j in zip(*np.nonzero(B26 != s.B))} == {(5, 0)}
    assert B26[5, 0] == -s.B[5, 0]
    # the 3DOF matrices of eq. 21-22 carry no erratum
    s3 = qr.model_3dof(preset)
    for got, want in zip(qr.paper.printed_matrices("3dof", preset), (s3.A, s3.B, s3.C, s3.D)):
        np.testing.assert_array_equal(got, want)


# ---- discretization --------------------------------------------------------------------------

@pytest.mark.parametrize("method,scipy_method", [("zoh", "zoh"), ("euler", "euler"), ("tustin", "bilinear")])
def test_discretize_vs_scipy_and_reference(preset, method, scipy_method):
    for s in (qr.model_6dof(preset), qr.model_6dof(preset, "rotor"), qr.model_3dof(preset)):
        d = s.discretize(0.01, method=method)
        want = scipy.signal.cont2discrete((s.A, s.B, s.C, s.D), 0.01, method=scipy_method)[:4]
        mine = ref.discretize(s.A, s.B, s.C, s.D, 0.01, method)
        for got, w, r in zip((d.A, d.B, d.C, d.D), want, mine):
            rel_close(got, w, 1e-12)
            rel_close(got, r, 1e-12)
        assert d.dt == 0.01 and d.states == s.states


def test_discretize_general_system(rng):
    A = rng.normal(size=(5, 5))
    B = rng.normal(size=(5, 2))
    C = rng.normal(size=(3, 5))
    D = rng.normal(size=(3, 2))
    s = qr.StateSpace(A, B, C, D)
    for method, sm in [("zoh", "zoh"), ("tustin", "bilinear"), ("euler", "euler")]:
        d = s.discretize(0.05, method)
        for got, w in zip((d.A, d.B, d.C, d.D), scipy.signal.cont2discrete((A, B, C, D), 0.05, method=sm)[:4]):
            rel_close(got, w, 1e-12)


# ---- simulation ------------------------------------------------------------------------------

def test_discrete_simulate_vs_dlsim_and_reference(preset, rng):
    d = qr.model_6dof(preset).discretize(0.01)
    u = rng.normal(scale=0.01, size=(400, 4))
    x0 = rng.normal(size=12)
    tr = d.simulate(u, x0)
    assert tr.x.shape == (401, 12) and tr.y.shape == (400, 6) and tr.t.shape == (401,)
    np.testing.assert_allclose(tr.t, np.arange(401) * 0.01)
    rel_close(tr.x, ref.dsim(d.A, d.B, u, x0))
    rel_close(tr.y, ref.outputs(d.C, d.D, tr.x, u))
    _, y, x = scipy.signal.dlsim((d.A, d.B, d.C, d.D, d.dt), u, x0=x0)
    rel_close(tr.x[:-1], x)
    rel_close(tr.y, y)


def test_rk4_vs_reference(preset, rng):
    for s in (qr.model_6dof(preset), qr.model_3dof(preset), qr.StateSpace(rng.normal(size=(4, 4)), rng.normal(size=(4, 2)))):
        u = rng.normal(scale=0.01, size=(300, s.n_inputs))
        x0 = rng.normal(size=s.n_states)
        tr = s.simulate(u, x0, dt=1e-3, method="rk4")
        rel_close(tr.x, ref.rk4(s.A, s.B, u, x0, 1e-3))


def test_rk4_converges_with_order_four(rng):
    # A damped oscillator (not nilpotent, so RK4 is not exact); the exact reference is ZOH.
    A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.4, 1.0], [0.0, 0.0, -1.5]])
    B = np.array([[0.0], [1.0], [0.5]])
    s = qr.StateSpace(A, B)
    x0 = np.array([1.0, 0.0, -0.5])
    t_end, errs, hs = 2.0, [], [0.1, 0.05, 0.025, 0.0125]
    for h in hs:
        T = int(round(t_end / h))
        u = np.ones((T, 1))
        err = np.abs(s.simulate(u, x0, dt=h, method="rk4").x[-1] - s.simulate(u, x0, dt=h, method="zoh").x[-1]).max()
        errs.append(err)
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 3.8 <= order <= 4.2, (order, errs)


def test_zoh_simulation_is_exact_for_held_inputs(preset):
    s = qr.model_6dof(preset)
    u = np.zeros((100, 4))
    u[:, 0] = -0.1  # constant downward force: z(t) = 0.1/m t^2 / 2 (z down)
    tr = s.simulate(u, dt=0.01, method="zoh")
    t = tr.t[-1]
    assert tr.x[-1, 2] == pytest.approx(0.1 / preset.mass * t**2 / 2, rel=1e-12)


def test_batch_shapes_and_equals_loop_of_singles(preset, rng):
    d = qr.model_6dof(preset).discretize(0.01)
    N, T = 13, 50
    X0 = rng.normal(size=(N, 12))
    U = rng.normal(scale=0.01, size=(N, T, 4))
    tr = d.simulate(U, X0)
    assert tr.x.shape == (N, T + 1, 12) and tr.y.shape == (N, T, 6) and tr.batch
    for i in range(N):
        np.testing.assert_array_equal(tr.x[i], d.simulate(U[i], X0[i]).x)
    rel_close(tr.x, ref.dsim_batch(d.A, d.B, U, X0))
    # shared inputs, batch of starts
    tr2 = d.simulate(U[0], X0)
    assert tr2.x.shape == (N, T + 1, 12) and tr2.u.shape == (N, T, 4)
    np.testing.assert_array_equal(tr2.x[3], d.simulate(U[0], X0[3]).x)
    # one start, a batch of input sequences
    tr3 = d.simulate(U, X0[0])
    np.testing.assert_array_equal(tr3.x[5], d.simulate(U[5], X0[0]).x)
    # constant input
    tr4 = d.simulate(np.ones(4) * 1e-3, X0[0], steps=T)
    np.testing.assert_array_equal(tr4.x, d.simulate(np.ones((T, 4)) * 1e-3, X0[0]).x)
    assert tr4.u.shape == (T, 4)


def test_propagate_is_last_row_of_simulate(preset, rng):
    s = qr.model_6dof(preset)
    X0 = rng.normal(size=(21, 12))
    U = rng.normal(scale=0.01, size=(21, 80, 4))
    for kw in (dict(dt=2e-3, method="rk4"), dict(dt=2e-3, method="zoh")):
        np.testing.assert_array_equal(s.propagate(U, X0, **kw), s.simulate(U, X0, **kw).x[:, -1])
        np.testing.assert_array_equal(s.propagate(U[0], X0[0], **kw), s.simulate(U[0], X0[0], **kw).x[-1])
    d = s.discretize(0.01)
    rel_close(d.propagate(U, X0), ref.propagate_batch(d.A, d.B, U, X0))


def test_thread_count_gives_identical_bits(preset, rng):
    d = qr.model_6dof(preset).discretize(0.01)
    X0 = rng.normal(size=(1000, 12))
    U = rng.normal(scale=0.01, size=(60, 4))
    one = d.propagate(U, X0, threads=1)
    two = d.propagate(U, X0, threads=2)
    three = d.simulate(U, X0, threads=3).x[:, -1]
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one, three)
    old = qr.get_num_threads()
    try:
        qr.set_num_threads(1)
        assert qr.get_num_threads() == 1
        np.testing.assert_array_equal(d.propagate(U, X0), one)
    finally:
        qr.set_num_threads(0)
    assert qr.get_num_threads() >= 1 and old >= 1


def test_closed_loop_batch_vs_vectorized_reference(preset, rng):
    d = qr.model_6dof(preset).discretize(0.01)
    K = np.zeros((4, 12))
    K[0, 2] = K[0, 5] = -0.5  # a weak vertical loop, enough to make A - B K differ from A
    Acl = d.A - d.B @ K
    cl = qr.StateSpace(Acl, np.zeros((12, 0)), dt=0.01)
    X0 = rng.normal(size=(300, 12))
    rel_close(cl.propagate(None, X0, steps=200), ref.propagate_batch_closed(Acl, X0, 200))


def test_general_sizes(rng):
    for n, m, p in [(1, 1, 1), (3, 2, 1), (7, 3, 4), (12, 4, 6), (6, 4, 3), (20, 5, 2)]:
        s = qr.StateSpace(rng.normal(size=(n, n)) * 0.1, rng.normal(size=(n, m)), rng.normal(size=(p, n)),
                          rng.normal(size=(p, m)), dt=0.1)
        u = rng.normal(size=(30, m))
        x0 = rng.normal(size=n)
        tr = s.simulate(u, x0)
        rel_close(tr.x, ref.dsim(s.A, s.B, u, x0))
        rel_close(tr.y, ref.outputs(s.C, s.D, tr.x, u))


def test_zero_steps_and_zero_input(preset):
    d = qr.model_6dof(preset).discretize(0.01)
    tr = d.simulate(np.zeros((0, 4)), np.ones(12))
    assert tr.x.shape == (1, 12) and tr.y.shape == (0, 6)
    x = d.propagate(None, np.ones(12), steps=10)
    rel_close(x, np.linalg.matrix_power(d.A, 10) @ np.ones(12))


def test_version():
    assert isinstance(qr.__version__, str) and qr.__version__.count(".") == 2
