"""quadrs.care / dare / lqr / dlqr as drop-in replacements of python-control's.

The cases are python-control's own (control/tests/mateqn_test.py, statefbk_test.py,
and the LQR parts of matlab_test.py and optimal_test.py; stochsys_test.py and kwargs_test.py
are in tests/test_control_compat_lqe.py):
their matrices, their expected values and their tolerances (``assert_array_almost_equal``:
6 decimals, ``assert_almost_equal``: 7), with ``quadrs`` in place of ``control``. Where
python-control compares with a second method (slycot), the reference here is SciPy's
``solve_continuous_are`` / ``solve_discrete_are``. python-control is used only to build test
systems (``rss``, ``ss``, ``tf``) and, where the test compares, as the reference.
"""

import importlib.util

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from numpy import array, zeros
from numpy.testing import assert_array_almost_equal, assert_array_less
from scipy.linalg import eigvals, solve

import quadrs as qr
from quadrs import care, dare, dlqe, dlqr, lqe, lqr

HAVE_SLYCOT = importlib.util.find_spec("slycot") is not None
METHODS = [None, "scipy"] + (["slycot"] if HAVE_SLYCOT else [])


# ---- mateqn_test.py ------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_care(method):
    A = array([[-2, -1], [-1, -1]])
    Q = array([[0, 0], [0, 1]])
    B = array([[1, 0], [0, 4]])
    X, L, G = care(A, B, Q, method=method)
    M = A.T @ X + X @ A - X @ B @ B.T @ X + Q
    assert_array_almost_equal(M, zeros((2, 2)))
    assert_array_almost_equal(B.T @ X, G)
    # compare with SciPy (python-control compares slycot with scipy)
    X_scipy = sla.solve_continuous_are(A, B, Q, np.eye(2))
    assert_array_almost_equal(X_scipy, X)
    assert_array_almost_equal(np.sort(np.linalg.eigvals(A - B @ G)), np.sort(L))


@pytest.mark.parametrize("method", METHODS)
def test_care_g(method):
    A = array([[-2, -1], [-1, -1]])
    Q = array([[0, 0], [0, 1]])
    B = array([[1, 0], [0, 4]])
    R = array([[2, 0], [0, 1]])
    S = array([[0, 0], [0, 0]])
    E = array([[2, 1], [1, 2]])
    X, L, G = care(A, B, Q, R, S, E, method=method)
    Gref = solve(R, B.T @ X @ E + S.T)
    assert_array_almost_equal(Gref, G)
    assert_array_almost_equal(A.T @ X @ E + E.T @ X @ A - (E.T @ X @ B + S) @ Gref + Q, zeros((2, 2)))
    assert_array_almost_equal(sla.solve_continuous_are(A, B, Q, R, s=S, e=E), X)
    assert_array_almost_equal(np.sort(sla.eigvals(A - B @ G, E)), np.sort(L))


@pytest.mark.parametrize("method", METHODS)
def test_care_g2(method):
    A = array([[-2, -1], [-1, -1]])
    Q = array([[0, 0], [0, 1]])
    B = array([[1], [0]])
    R = 1
    S = array([[1], [0]])
    E = array([[2, 1], [1, 2]])
    X, L, G = care(A, B, Q, R, S, E, method=method)
    Gref = 1 / R * (B.T @ X @ E + S.T)
    assert_array_almost_equal(A.T @ X @ E + E.T @ X @ A - (E.T @ X @ B + S) @ Gref + Q, zeros((2, 2)))
    assert_array_almost_equal(Gref, G)
    assert_array_almost_equal(sla.solve_continuous_are(A, B, Q, np.eye(1), s=S, e=E), X)


@pytest.mark.parametrize("method", METHODS)
def test_dare(method):
    # Q indefinite: quadrs used to refuse this one
    A = array([[-0.6, 0], [-0.1, -0.4]])
    Q = array([[2, 1], [1, 0]])
    B = array([[2, 1], [0, 1]])
    R = array([[1, 0], [0, 1]])
    X, L, G = dare(A, B, Q, R, method=method)
    Gref = solve(B.T @ X @ B + R, B.T @ X @ A)
    assert_array_almost_equal(Gref, G)
    assert_array_almost_equal(X, A.T @ X @ A - A.T @ X @ B @ Gref + Q)
    assert_array_less(abs(eigvals(A - B @ G)), 1.0)
    assert_array_almost_equal(sla.solve_discrete_are(A, B, Q, R), X)

    A = array([[1, 0], [-1, 1]])
    Q = array([[0, 1], [1, 1]])
    B = array([[1], [0]])
    R = 2
    X, L, G = dare(A, B, Q, R, method=method)
    AtXA, AtXB, BtXA, BtXB = A.T @ X @ A, A.T @ X @ B, B.T @ X @ A, B.T @ X @ B
    assert_array_almost_equal(X, AtXA - AtXB @ solve(BtXB + R, BtXA) + Q)
    assert_array_almost_equal(BtXA / (BtXB + R), G)
    assert_array_less(abs(eigvals(A - B @ G)), 1.0)
    assert_array_almost_equal(sla.solve_discrete_are(A, B, Q, np.eye(1) * R), X)


def test_dare_compare():
    A = np.array([[-0.6, 0], [-0.1, -0.4]])
    Q = np.array([[2, 1], [1, 0]])
    B = np.array([[2, 1], [0, 1]])
    R = np.array([[1, 0], [0, 1]])
    S = np.zeros((A.shape[0], B.shape[1]))
    E = np.eye(A.shape[0])
    X_scipy, L_scipy, G_scipy = dare(A, B, Q, R, method="scipy")
    X_slicot, L_slicot, G_slicot = dare(A, B, Q, R, S, E, method="scipy")
    np.testing.assert_almost_equal(X_scipy, X_slicot)
    np.testing.assert_almost_equal(L_scipy, L_slicot)
    np.testing.assert_almost_equal(G_scipy, G_slicot)


@pytest.mark.parametrize("method", METHODS)
def test_dare_g(method):
    A = array([[-0.6, 0], [-0.1, -0.4]])
    Q = array([[2, 1], [1, 3]])
    B = array([[1, 5], [2, 4]])
    R = array([[1, 0], [0, 1]])
    S = array([[1, 0], [2, 0]])
    E = array([[2, 1], [1, 2]])
    X, L, G = dare(A, B, Q, R, S, E, method=method)
    Gref = solve(B.T @ X @ B + R, B.T @ X @ A + S.T)
    assert_array_almost_equal(Gref, G)
    assert_array_almost_equal(E.T @ X @ E, A.T @ X @ A - (A.T @ X @ B + S) @ Gref + Q)
    assert_array_less(abs(eigvals(A - B @ G, E)), 1.0)
    assert_array_almost_equal(sla.solve_discrete_are(A, B, Q, R, e=E, s=S), X)
    assert_array_almost_equal(np.sort_complex(eigvals(A - B @ G, E)), L)


@pytest.mark.parametrize("method", METHODS)
def test_dare_g2(method):
    A = array([[-0.6, 0], [-0.1, -0.4]])
    Q = array([[2, 1], [1, 3]])
    B = array([[1], [2]])
    R = 1
    S = array([[1], [2]])
    E = array([[2, 1], [1, 2]])
    X, L, G = dare(A, B, Q, R, S, E, method=method)
    AtXA, AtXB, BtXA, BtXB = A.T @ X @ A, A.T @ X @ B, B.T @ X @ A, B.T @ X @ B
    EtXE = E.T @ X @ E
    assert_array_almost_equal(EtXE, AtXA - (AtXB + S) @ solve(BtXB + R, BtXA + S.T) + Q)
    assert_array_almost_equal((BtXA + S.T) / (BtXB + R), G)
    assert_array_less(abs(eigvals(A - B @ G, E)), 1.0)
    assert_array_almost_equal(sla.solve_discrete_are(A, B, Q, np.eye(1), e=E, s=S), X)


def test_raise():
    A = array([[1, 0], [-1, -1]])
    Q = array([[2, 1], [1, 2]])
    Afq = array([[1, 0, 0], [-1, -1, 0]])
    Qfq = array([[2, 1, 0], [1, 2, 0]])
    Qfs = array([[2, 1], [-1, 2]])
    B = array([[1, 0], [0, 1]])
    Bf = array([[1, 0], [0, 1], [1, 1]])
    R = Q
    Rfs = Qfs
    Rfq = Qfq
    S = array([[0, 0], [0, 0]])
    Sf = array([[0, 0, 0], [0, 0, 0]])
    E = array([[2, 1], [1, 2]])
    Ef = array([[2, 1], [1, 2], [1, 2]])
    for exc_class in (ct.ControlDimension, ValueError):
        with pytest.raises(exc_class):
            care(Afq, B, Q)
    with pytest.raises(ct.ControlDimension):
        care(A, B, Qfq)
    with pytest.raises(ct.ControlDimension):
        care(A, Bf, Q)
    with pytest.raises(ct.ControlDimension):
        care(1, B, 1)
    for exc_class in (ct.ControlArgument, TypeError, ValueError):
        with pytest.raises(exc_class):
            care(A, B, Qfs)
    with pytest.raises(ct.ControlArgument):
        dare(A, B, Q, Rfs)
    for cdare in [care, dare]:
        with pytest.raises(ct.ControlDimension):
            cdare(Afq, B, Q, R, S, E)
        with pytest.raises(ct.ControlDimension):
            cdare(A, B, Qfq, R, S, E)
        with pytest.raises(ct.ControlDimension):
            cdare(A, Bf, Q, R, S, E)
        with pytest.raises(ct.ControlDimension):
            cdare(A, B, Q, R, S, Ef)
        with pytest.raises(ct.ControlDimension):
            cdare(A, B, Q, Rfq, S, E)
        with pytest.raises(ct.ControlDimension):
            cdare(A, B, Q, R, Sf, E)
        with pytest.raises(ct.ControlArgument):
            cdare(A, B, Qfs, R, S, E)
        with pytest.raises(ct.ControlArgument):
            cdare(A, B, Q, Rfs, S, E)


# ---- statefbk_test.py ----------------------------------------------------------------------

def check_LQR(K, S, poles, Q, R):
    S_expected = np.sqrt(Q @ R)
    K_expected = S_expected / R
    poles_expected = -np.squeeze(np.asarray(K_expected))
    np.testing.assert_array_almost_equal(S, S_expected)
    np.testing.assert_array_almost_equal(K, K_expected)
    np.testing.assert_array_almost_equal(poles, poles_expected)


def check_DLQR(K, S, poles, Q, R):
    S_expected = Q
    K_expected = 0
    poles_expected = -np.squeeze(np.asarray(K_expected))
    np.testing.assert_array_almost_equal(S, S_expected)
    np.testing.assert_array_almost_equal(K, K_expected)
    np.testing.assert_array_almost_equal(poles, poles_expected)


@pytest.mark.parametrize("method", METHODS)
def test_LQR_integrator(method):
    A, B, Q, R = (np.array([[X]]) for X in [0.0, 1.0, 10.0, 2.0])
    K, S, poles = lqr(A, B, Q, R, method=method)
    check_LQR(K, S, poles, Q, R)


def test_LQR_scalars():
    K, S, poles = lqr(0, 1, 10, 2)
    check_LQR(K, S, poles, np.array([[10.0]]), np.array([[2.0]]))


@pytest.mark.parametrize("method", METHODS)
def test_LQR_3args(method):
    sys = ct.ss(0.0, 1.0, 1.0, 0.0)
    Q, R = (np.array([[X]]) for X in [10.0, 2.0])
    K, S, poles = lqr(sys, Q, R, method=method)
    check_LQR(K, S, poles, Q, R)


@pytest.mark.parametrize("method", METHODS)
def test_DLQR_3args(method):
    dsys = ct.ss(0.0, 1.0, 1.0, 0.0, 0.1)
    Q, R = (np.array([[X]]) for X in [10.0, 2.0])
    K, S, poles = dlqr(dsys, Q, R, method=method)
    check_DLQR(K, S, poles, Q, R)


def test_DLQR_4args():
    A, B, Q, R = (np.array([[X]]) for X in [0.0, 1.0, 10.0, 2.0])
    K, S, poles = dlqr(A, B, Q, R)
    check_DLQR(K, S, poles, Q, R)


@pytest.mark.parametrize("cdlqr", [lqr, dlqr])
def test_lqr_badmethod(cdlqr):
    A, B, Q, R = 0, 1, 10, 2
    with pytest.raises(ct.ControlArgument, match="Unknown method"):
        cdlqr(A, B, Q, R, method="nosuchmethod")
    with pytest.raises(ValueError, match="^method: "):
        cdlqr(A, B, Q, R, method="nosuchmethod")


@pytest.mark.skipif(HAVE_SLYCOT, reason="slycot is installed")
@pytest.mark.parametrize("cdlqr", [lqr, dlqr, care, dare, lqe, dlqe])
def test_lqr_slycot_not_installed(cdlqr):
    args = (0, 1, 10, 2) if cdlqr in (lqr, dlqr, care, dare) else (0, 1, 1, 10, 2)
    with pytest.raises(ct.ControlSlycot, match="Can't find slycot"):
        cdlqr(*args, method="slycot")
    with pytest.raises(qr.SlycotError, match="^method: "):
        cdlqr(*args, method="slycot")


@pytest.mark.parametrize("cdlqr,solver", [(lqr, sla.solve_continuous_are), (dlqr, sla.solve_discrete_are)])
def test_LQR_indefinite_cross_weight(cdlqr, solver):
    # python-control's testLQR_warning / testDLQR_warning (xfail there: "warning not
    # implemented"): [Q N; N' R] is not positive semi-definite. quadrs does not warn either;
    # it solves when a stabilizing solution exists (as SciPy does), and refuses, naming Q,
    # when none exists.
    A = np.array([[-2, 3, 1], [-1, 0, 0], [0, 1, 0]])
    B = np.array([[-1, 0, 0]]).T
    Q = np.eye(3)
    R = np.eye(1)
    N = np.array([[1, 1, 2]]).T
    assert any(np.linalg.eigvals(np.block([[Q, N], [N.T, R]])) < 0)
    if cdlqr is lqr:
        # no stabilizing solution: the Hamiltonian has eigenvalues ±2.4048i; SciPy refuses too
        with pytest.raises(np.linalg.LinAlgError):
            solver(A, B, Q, R, s=N)
        with pytest.raises(ValueError, match="^Q: .*imaginary axis"):
            cdlqr(A, B, Q, R, N)
        return
    X_ref = solver(A, B, Q, R, s=N)
    K, S, E = cdlqr(A, B, Q, R, N)
    assert_array_almost_equal(S, X_ref)
    assert_array_almost_equal(K, solve(B.T @ S @ B + R, B.T @ S @ A + N.T))


@pytest.mark.parametrize("cdlqr", [lqr, dlqr])
def test_lqr_call_format(cdlqr):
    np.random.seed(17)
    sys = ct.rss(2, 3, 2)
    sys.dt = None  # treat as either continuous or discrete time
    Q = np.eye(sys.nstates)
    R = np.eye(sys.ninputs)
    N = np.zeros((sys.nstates, sys.ninputs))
    Kref, Sref, Eref = cdlqr(sys.A, sys.B, Q, R)
    K, S, E = cdlqr(sys, Q, R)
    np.testing.assert_array_almost_equal(Kref, K)
    np.testing.assert_array_almost_equal(Sref, S)
    np.testing.assert_array_almost_equal(Eref, E)
    K, S, E = cdlqr(sys, Q, R, N)
    np.testing.assert_array_almost_equal(Kref, K)
    np.testing.assert_array_almost_equal(Sref, S)
    np.testing.assert_array_almost_equal(Eref, E)
    # and the peer's answer
    Kc, Sc, Ec = getattr(ct, cdlqr.__name__)(sys, Q, R)
    np.testing.assert_array_almost_equal(Kc, K)
    np.testing.assert_array_almost_equal(Sc, S)
    np.testing.assert_array_almost_equal(np.sort_complex(Ec), E)
    with pytest.raises(ct.ControlDimension, match="Incompatible dimen"):
        cdlqr(sys.A, sys.C, Q, R)
    with pytest.raises(ct.ControlDimension, match="Q must be a square"):
        cdlqr(sys.A, sys.B, sys.C, R, Q)
    with pytest.raises(ct.ControlArgument, match="not enough input"):
        cdlqr(sys.A, sys.B)
    sys_tf = ct.tf(ct.rss(3, 1, 1))
    sys_tf.dt = None
    with pytest.raises(ct.ControlArgument, match="LTI system must be"):
        cdlqr(sys_tf, Q, R)


@pytest.mark.parametrize("method", [None, "scipy"])
def test_care_stabilizing(method):
    """statefbk_test.py test_care: stabilizing and anti-stabilizing feedback, continuous."""
    A = np.diag([1, -1])
    B = np.identity(2)
    Q = np.identity(2)
    R = np.identity(2)
    S = np.zeros((2, 2))
    E = np.identity(2)
    X, L, G = care(A, B, Q, R, S, E, stabilizing=True, method=method)
    assert np.all(np.real(L) < 0)
    if method is None:
        # python-control's slycot branch: quadrs solves for the anti-stabilizing solution
        X, L, G = care(A, B, Q, R, S, E, stabilizing=False, method=method)
        assert np.all(np.real(L) > 0)
        np.testing.assert_array_almost_equal(A.T @ X + X @ A - X @ X + Q, zeros((2, 2)))
        np.testing.assert_array_almost_equal(X, np.diag([1 - np.sqrt(2), -1 - np.sqrt(2)]))
    else:
        with pytest.raises(ct.ControlArgument, match="'scipy' not valid"):
            care(A, B, Q, R, S, E, stabilizing=False, method=method)


@pytest.mark.parametrize("stabilizing", [True, False])
def test_dare_stabilizing(stabilizing):
    """statefbk_test.py test_dare (its stabilizing=False case needs slycot there)."""
    A = np.diag([0.5, 2])
    B = np.identity(2)
    Q = np.identity(2)
    R = np.identity(2)
    S = np.zeros((2, 2))
    E = np.identity(2)
    X, L, G = dare(A, B, Q, R, S, E, stabilizing=stabilizing)
    sgn = {True: -1, False: 1}[stabilizing]
    assert np.all(sgn * (np.abs(L) - 1) > 0)
    res = A.T @ X @ A - X - A.T @ X @ B @ solve(B.T @ X @ B + R, B.T @ X @ A) + Q
    np.testing.assert_array_almost_equal(res, zeros((2, 2)))


def test_lqr_discrete():
    np.random.seed(5)
    csys = ct.rss(2, 1, 1)
    dsys = ct.drss(2, 1, 1)
    Q = np.eye(2)
    R = np.eye(1)
    K_csys, S_csys, E_csys = lqr(csys, Q, R)
    K_expl, S_expl, E_expl = lqr(csys.A, csys.B, Q, R)
    np.testing.assert_almost_equal(K_csys, K_expl)
    np.testing.assert_almost_equal(S_csys, S_expl)
    np.testing.assert_almost_equal(E_csys, E_expl)
    K_lqr, S_lqr, E_lqr = lqr(dsys, Q, R)
    K_dlqr, S_dlqr, E_dlqr = dlqr(dsys, Q, R)
    np.testing.assert_almost_equal(K_lqr, K_dlqr)
    np.testing.assert_almost_equal(S_lqr, S_dlqr)
    np.testing.assert_almost_equal(E_lqr, E_dlqr)
    asys = ct.ss(csys.A, csys.B, csys.C, csys.D, dt=None)
    K_asys, S_asys, E_asys = lqr(asys, Q, R)
    np.testing.assert_almost_equal(K_asys, K_expl)
    np.testing.assert_almost_equal(S_asys, S_expl)
    np.testing.assert_almost_equal(E_asys, E_expl)
    with pytest.raises(ct.ControlArgument, match="dsys must be discrete"):
        dlqr(csys, Q, R)


def test_lqr_quadrs_statespace():
    """quadrs' own StateSpace: lqr on a discrete one is dlqr (as python-control), bit for bit."""
    p = qr.QuadParams.preset("f450")
    s6 = qr.model_6dof(p)
    d6 = s6.discretize(0.01)
    Q, R = qr.default_weights(p)
    for got, want in ((lqr(d6, Q, R), dlqr(d6.A, d6.B, Q, R)), (lqr(s6, Q, R), lqr(s6.A, s6.B, Q, R))):
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
    with pytest.raises(ValueError, match="^dsys: "):
        dlqr(s6, Q, R)


@pytest.mark.parametrize("discrete", [False, True])
def test_lqr_integral(discrete):
    """statefbk_test.py test_lqr_integral_continuous / _discrete: the LQR part."""
    np.random.seed(11)
    sys = (ct.drss if discrete else ct.rss)(4, 4, 2, strictly_proper=True)
    sys.C = np.eye(4)
    C_int = np.eye(2, 4)
    nintegrators = C_int.shape[0]
    Qa, Ra = np.eye(sys.nstates + nintegrators), np.eye(sys.ninputs)
    K, _, _ = lqr(sys, Qa, Ra, integral_action=C_int)
    Kc, _, _ = ct.lqr(sys, Qa, Ra, integral_action=C_int)
    np.testing.assert_array_almost_equal(K, Kc)
    Kp, Ki = K[:, :sys.nstates], K[:, sys.nstates:]
    corner = np.eye(nintegrators) if discrete else np.zeros((nintegrators, nintegrators))
    A_clsys = np.block([[sys.A - sys.B @ Kp, -sys.B @ Ki], [C_int, corner]])
    poles = np.linalg.eigvals(A_clsys)
    assert np.all(np.abs(poles) < 1) if discrete else np.all(np.real(poles) < 0)
    # python-control builds its controller from this gain
    ctrl, clsys = ct.create_statefbk_iosystem(sys, K, integral_action=C_int)
    np.testing.assert_array_almost_equal(ctrl.C, -K[:, sys.nstates:])


@pytest.mark.parametrize("rss_fun,lqr_fun", [(ct.rss, lqr), (ct.drss, dlqr)])
def test_lqr_errors(rss_fun, lqr_fun):
    np.random.seed(3)
    sys = rss_fun(4, 4, 2, strictly_proper=True)
    with pytest.raises(ct.ControlArgument, match="must pass an array"):
        lqr_fun(sys, np.eye(sys.nstates), np.eye(sys.ninputs), integral_action="invalid argument")
    with pytest.raises(ct.ControlArgument, match="gain size must match"):
        lqr_fun(sys, np.eye(sys.nstates), np.eye(sys.ninputs), integral_action=np.eye(2, 3))
    with pytest.raises(TypeError, match="unrecognized keywords"):
        lqr_fun(sys, np.eye(sys.nstates), np.eye(sys.ninputs), integrator=None)


@pytest.mark.parametrize("nstates,noutputs,ninputs,nintegrators", [
    (2, 0, 1, 0), (2, 1, 1, 0), (4, 0, 2, 0), (4, 3, 2, 0), (2, 0, 1, 1), (4, 0, 2, 2), (4, 3, 2, 2)])
def test_statefbk_iosys_designs(nstates, noutputs, ninputs, nintegrators):
    """statefbk_test.py test_statefbk_iosys: its lqe and lqr designs, against python-control."""
    np.random.seed(nstates * 100 + noutputs * 10 + ninputs + nintegrators)
    if noutputs == 0:
        sys = ct.rss(nstates, nstates, ninputs, strictly_proper=True)
        sys.C = np.eye(nstates)
    else:
        sys = ct.rss(nstates, noutputs, ninputs, strictly_proper=True)
        L, _, _ = lqe(sys.A, sys.B, sys.C, np.eye(ninputs), np.eye(noutputs))
        Lc, _, _ = ct.lqe(sys.A, sys.B, sys.C, np.eye(ninputs), np.eye(noutputs))
        np.testing.assert_array_almost_equal(L, Lc)
    if nintegrators:
        C_int = np.eye(nintegrators, nstates)
        A_aug = np.block([[sys.A, np.zeros((sys.nstates, nintegrators))],
                          [C_int, np.zeros((nintegrators, nintegrators))]])
        B_aug = np.vstack([sys.B, np.zeros((nintegrators, ninputs))])
        C_aug = np.hstack([sys.C, np.zeros((sys.C.shape[0], nintegrators))])
        aug = ct.ss(A_aug, B_aug, C_aug, 0)
    else:
        aug = sys
    K, _, _ = lqr(aug, np.eye(nstates + nintegrators), np.eye(ninputs))
    Kc, _, _ = ct.lqr(aug, np.eye(nstates + nintegrators), np.eye(ninputs))
    np.testing.assert_array_almost_equal(K, Kc)


def test_gainsched_designs():
    """statefbk_test.py gain scheduling: lqr of the linearized unicycle at several points."""
    def unicycle_update(t, x, u, params):
        return np.array([np.cos(x[2]) * u[0], np.sin(x[2]) * u[0], u[1]])

    unicycle = ct.NonlinearIOSystem(unicycle_update, None, inputs=["v", "phi"], outputs=["x", "y", "theta"],
                                    states=["x_", "y_", "theta_"])
    Q = np.identity(unicycle.nstates)
    R = np.identity(unicycle.ninputs)
    for xe, ue in [([0, 0, 0], [10, 0]), ([0, 0, 0.5], [5, 0]), ([0, 0, -0.5], [15, 0.1])]:
        lin = unicycle.linearize(xe, ue)
        for got, want in zip(lqr(lin, Q, R), ct.lqr(lin, Q, R)):
            np.testing.assert_array_almost_equal(got, np.sort_complex(want) if got.dtype.kind == "c" else want)


# ---- matlab_test.py, optimal_test.py -------------------------------------------------------

def test_matlab_lqr():
    from control.matlab import lqr as mlqr
    A = np.array([[1.0, -2.0], [3.0, -4.0]])
    B = np.array([[5.0], [7.0]])
    ss2 = ct.ss(ct.tf([1, 1], [1, 2, 3, 1]))
    for args in ((A, B, np.eye(2), np.eye(1)), (ss2.A, ss2.B, 10 * np.eye(3), np.eye(1), [[1], [1], [2]])):
        K, S, E = lqr(*args)
        Km, Sm, Em = mlqr(*args)
        np.testing.assert_array_almost_equal(K, Km)
        np.testing.assert_array_almost_equal(S, Sm)
        np.testing.assert_array_almost_equal(E, np.sort_complex(Em))


def test_continuous_lqr_cost_to_go():
    """optimal_test.py test_continuous_lqr: S is the LQR cost to go."""
    opt = pytest.importorskip("control.optimal")
    sys = ct.ss([[0, 1], [-0.1, -0.01]], [[0], [1]], [[1, 0]], 0)
    Q = np.eye(sys.nstates)
    R = np.eye(sys.ninputs) * 10
    K, S, E = lqr(sys, Q, R)
    traj_cost = opt.quadratic_cost(sys, Q, R)
    term_cost = opt.quadratic_cost(sys, S, None)
    constraints = opt.input_range_constraint(sys, -np.ones(sys.ninputs), np.ones(sys.ninputs))
    x0 = np.ones(sys.nstates)
    res = opt.solve_optimal_trajectory(sys, np.linspace(0, 10, 5), x0, traj_cost, constraints,
                                       terminal_cost=term_cost, trajectory_method="shooting")
    assert res.success
    assert res.cost / (x0 @ S @ x0) < 1.2


def test_discrete_lqr_matches_finite_horizon():
    """optimal_test.py test_discrete_lqr: the LQR input is the optimal one with S as terminal cost."""
    opt = pytest.importorskip("control.optimal")
    A = [[0.5403, -0.8415], [0.8415, 0.5403]]
    B = [[-0.4597], [0.8415]]
    C = [[1, 0]]
    D = [[0]]
    sys = ct.ss(A, B, C, D, 1)
    Q = np.eye(2)
    R = 1
    K, S, E = dlqr(A, B, Q, R)
    integral_cost = opt.quadratic_cost(sys, Q, R)
    terminal_cost = opt.quadratic_cost(sys, S, None)
    lqr_sys = ct.ss(np.array(A) - np.array(B) @ K, B, C, D, 1)
    time = np.arange(0, 5, 1)
    x0 = np.array([1, 1])
    _, _, lqr_x = ct.input_output_response(lqr_sys, time, 0, x0, return_x=True)
    lqr_u = np.array(-K @ lqr_x[0:time.size])
    optctrl = opt.OptimalControlProblem(sys, time, integral_cost, terminal_cost=terminal_cost,
                                        initial_guess=lqr_u)
    res1 = optctrl.compute_trajectory(x0, return_states=True)
    np.testing.assert_almost_equal(res1.inputs, lqr_u[0])
    np.testing.assert_almost_equal(res1.states, lqr_x)
