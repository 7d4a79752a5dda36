"""The generalized Riccati equations beyond python-control's cases: any symmetric Q, cross term
and descriptor against SciPy on random problems; the caller's arrays; errors that name the
argument; the old call forms keep their bits."""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import solve

import quadrs as qr
from quadrs import care, dare, dlqe, dlqr, lqe, lqr


@st.composite
def generalized_problems(draw):
    n = draw(st.integers(1, 5))
    m = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    W = rng.standard_normal((n, n))
    Q = (W + W.T) / 2  # indefinite in general
    V = rng.standard_normal((m, m))
    R = V @ V.T + np.eye(m)
    S = rng.standard_normal((n, m)) * draw(st.sampled_from([0.0, 0.3]))
    E = np.eye(n) + draw(st.sampled_from([0.0, 0.2])) * rng.standard_normal((n, n))
    return A, B, Q, R, S, E


def _scipy_or_none(solver, *args, **kw):
    try:
        X = solver(*args, **kw)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return X if np.all(np.isfinite(X)) else None


@settings(deadline=None)
@given(generalized_problems(), st.booleans())
def test_generalized_vs_scipy(problem, discrete):
    """Any symmetric Q, cross term S, descriptor E: where SciPy finds the stabilizing solution
    (and it is well conditioned), quadrs finds the same one."""
    A, B, Q, R, S, E = problem
    if discrete:
        A = 0.8 * A
    solver = sla.solve_discrete_are if discrete else sla.solve_continuous_are
    X_ref = _scipy_or_none(solver, A, B, Q, R, e=E, s=S)
    assume(X_ref is not None and np.linalg.norm(X_ref) < 1e4)
    if discrete:
        K_ref = solve(B.T @ X_ref @ B + R, B.T @ X_ref @ A + S.T)
    else:
        K_ref = solve(R, B.T @ X_ref @ E + S.T)
    if discrete:
        res = A.T @ X_ref @ A - E.T @ X_ref @ E - (A.T @ X_ref @ B + S) @ K_ref + Q
    else:
        res = A.T @ X_ref @ E + E.T @ X_ref @ A - (E.T @ X_ref @ B + S) @ K_ref + Q
    assume(np.linalg.norm(res) <= 1e-9 * max(1.0, np.linalg.norm(X_ref)))  # SciPy's answer solves it
    poles = sla.eigvals(A - B @ K_ref, E)
    margin = np.min(1 - np.abs(poles)) if discrete else np.min(-poles.real)
    assume(margin > 1e-3)  # SciPy's answer is stabilizing, with room for rounding
    X, L, G = (dare if discrete else care)(A, B, Q, R, S, E)
    scale = max(1.0, np.linalg.norm(X_ref))
    np.testing.assert_allclose(X, X_ref, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(G, K_ref, rtol=0, atol=1e-6 * max(1.0, np.linalg.norm(K_ref)))
    # the same closed-loop poles (as a set: compare the characteristic polynomials)
    np.testing.assert_allclose(np.poly(L), np.poly(poles), rtol=0,
                               atol=1e-6 * max(1.0, np.max(np.abs(poles))) ** len(poles))


def test_caller_arrays_untouched():
    A = np.array([[-0.6, 0.0], [-0.1, -0.4]])
    B = np.array([[1.0, 5.0], [2.0, 4.0]])
    Q = np.array([[2.0, 1.0], [1.0, 3.0]])
    R = np.eye(2)
    S = np.array([[1.0, 0.0], [2.0, 0.0]])
    E = np.array([[2.0, 1.0], [1.0, 2.0]])
    args = (A, B, Q, R, S, E)
    copies = [a.copy() for a in args]
    for fn in (care, dare):
        fn(*args)
    lqr(A, B, Q, R, S)
    lqe(A, B, B, Q, R, S)
    for a, c in zip(args, copies):
        np.testing.assert_array_equal(a, c)
        assert a.flags.writeable


@pytest.mark.parametrize("call,arg", [
    (lambda: care([[1.0]], [[1.0]], [[-2.0]]), "Q"),
    (lambda: dare([[1.0]], [[1.0]], [[-0.25]]), "Q"),
    (lambda: care(np.eye(2), np.eye(2), np.eye(2), E=[[1.0, 2.0], [2.0, 4.0]]), "E"),
    (lambda: care(np.eye(2), np.eye(2), np.eye(2), S=np.ones((2, 3))), "S"),
    (lambda: lqr(np.eye(2), np.eye(2), np.eye(2), np.eye(2), np.ones((3, 2))), "N"),
    (lambda: lqe(np.eye(2), np.eye(2), np.eye(2), np.eye(2), np.eye(2), np.ones((3, 2))), "NN"),
    (lambda: lqe(np.eye(2), np.eye(2), np.eye(2), [[1.0, 2.0], [0.0, 1.0]], np.eye(2)), "QN"),
    (lambda: lqe(np.eye(2), np.eye(2), np.eye(2), -3 * np.eye(2), np.eye(2)), "QN"),
    (lambda: dlqe(np.eye(2), np.eye(2), np.eye(2), np.eye(2), -np.eye(2)), "RN"),
    (lambda: care(np.eye(2), np.eye(2), np.eye(2), stabilizing="yes"), "stabilizing"),
    (lambda: care(np.eye(2), np.eye(2), np.eye(2) * 1j), "Q"),
    (lambda: lqr(np.eye(2), np.eye(2), np.eye(2)), "R"),
    (lambda: lqr(), "A"),
])
def test_errors_name_the_argument(call, arg):
    with pytest.raises((ValueError, TypeError)) as info:
        call()
    assert str(info.value).startswith(f"{arg}: "), str(info.value)


@pytest.mark.parametrize("discrete", [False, True])
def test_standard_calls_keep_their_bits(preset, discrete):
    """The python-control-compatible entry points run the standard solver unchanged for the
    old call forms: the same bits as the old bindings (``_core.lqr_design`` / ``solve_are``)."""
    s6 = qr.model_6dof(preset)
    sys = s6.discretize(2e-3) if discrete else s6
    Q, R = qr.default_weights(preset)
    K, S, E = (dlqr if discrete else lqr)(sys, Q, R)
    Ko, So, re, im = qr._core.lqr_design(np.asarray(sys.A), np.asarray(sys.B), Q, R, discrete)
    for got, want in ((K, Ko), (S, So), (E, re + 1j * im)):
        assert got.tobytes() == want.tobytes()
    X, L, G = (dare if discrete else care)(sys.A, sys.B, Q, R, np.zeros((12, 4)), np.eye(12))
    assert X.tobytes() == qr._core.solve_are(np.asarray(sys.A), np.asarray(sys.B), Q, R, discrete).tobytes()
    assert G.tobytes() == Ko.tobytes()
