"""quadrs.lqe / dlqe as drop-in replacements of python-control's, and the keyword checks.

python-control's cases from control/tests/stochsys_test.py and kwargs_test.py (LQE/LQR parts),
with their matrices, expected values and tolerances; see tests/test_control_compat.py.
"""

import importlib.util

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from quadrs import dlqe, dlqr, lqe, lqr

HAVE_SLYCOT = importlib.util.find_spec("slycot") is not None
METHODS = [None, "scipy"] + (["slycot"] if HAVE_SLYCOT else [])


# ---- stochsys_test.py ----------------------------------------------------------------------

def check_LQE(L, P, poles, G, QN, RN):
    P_expected = np.sqrt(G @ QN @ G @ RN)
    L_expected = P_expected / RN
    poles_expected = -np.squeeze(np.asarray(L_expected))
    np.testing.assert_almost_equal(P, P_expected)
    np.testing.assert_almost_equal(L, L_expected)
    np.testing.assert_almost_equal(poles, poles_expected)


def check_DLQE(L, P, poles, G, QN, RN):
    P_expected = G.dot(QN).dot(G)
    L_expected = 0
    poles_expected = -np.squeeze(np.asarray(L_expected))
    np.testing.assert_almost_equal(P, P_expected)
    np.testing.assert_almost_equal(L, L_expected)
    np.testing.assert_almost_equal(poles, poles_expected)


@pytest.mark.parametrize("method", METHODS)
def test_LQE(method):
    A, G, C, QN, RN = (np.array([[X]]) for X in [0.0, 0.1, 1.0, 10.0, 2.0])
    L, P, poles = lqe(A, G, C, QN, RN, method=method)
    check_LQE(L, P, poles, G, QN, RN)


@pytest.mark.parametrize("method", METHODS)
def test_DLQE(method):
    A, G, C, QN, RN = (np.array([[X]]) for X in [0.0, 0.1, 1.0, 10.0, 2.0])
    L, P, poles = dlqe(A, G, C, QN, RN, method=method)
    check_DLQE(L, P, poles, G, QN, RN)


@pytest.mark.parametrize("cdlqe", [lqe, dlqe])
def test_lqe_call_format(cdlqe):
    np.random.seed(23)
    sys = ct.rss(4, 3, 2)
    sys.dt = None
    Q = np.eye(sys.ninputs)
    R = np.eye(sys.noutputs)
    N = np.zeros((sys.ninputs, sys.noutputs))
    Lref, Pref, Eref = cdlqe(sys.A, sys.B, sys.C, Q, R)
    L, P, E = cdlqe(sys, Q, R)
    np.testing.assert_almost_equal(Lref, L)
    np.testing.assert_almost_equal(Pref, P)
    np.testing.assert_almost_equal(Eref, E)
    Lc, Pc, Ec = getattr(ct, cdlqe.__name__)(sys, Q, R)  # the peer (P may be large here)
    np.testing.assert_allclose(L, Lc, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(P, Pc, rtol=1e-8, atol=1e-8)
    # python-control raises ControlNotImplemented for NN; quadrs solves with it
    L, P, E = cdlqe(sys, Q, R, N)
    np.testing.assert_almost_equal(Lref, L)
    np.testing.assert_almost_equal(Pref, P)
    with pytest.raises(ct.ControlDimension, match="Incompatible"):
        cdlqe(sys.A, sys.C, sys.B, Q, R)
    with pytest.raises(ct.ControlDimension, match="Incompatible"):
        cdlqe(sys.A, sys.B, sys.C, R, Q)
    with pytest.raises(ct.ControlArgument, match="not enough input"):
        cdlqe(sys.A, sys.C)
    sys_tf = ct.tf(ct.rss(3, 1, 1))
    sys_tf.dt = None
    with pytest.raises(ct.ControlArgument, match="LTI system must be"):
        cdlqe(sys_tf, Q, R)


@pytest.mark.parametrize("discrete", [False, True])
def test_lqe_cross_covariance_vs_scipy(discrete):
    np.random.seed(29)
    sys = (ct.drss if discrete else ct.rss)(4, 2, 2)
    QN, RN = np.eye(2), np.eye(2) * 2
    NN = 0.3 * np.ones((2, 2))
    L, P, E = (dlqe if discrete else lqe)(sys.A, sys.B, sys.C, QN, RN, NN)
    solver = sla.solve_discrete_are if discrete else sla.solve_continuous_are
    P_ref = solver(sys.A.T, sys.C.T, sys.B @ QN @ sys.B.T, RN, s=sys.B @ NN)
    np.testing.assert_array_almost_equal(P, P_ref)
    np.testing.assert_array_almost_equal(np.sort_complex(np.linalg.eigvals(sys.A - L @ sys.C)), E)


def test_lqe_discrete():
    np.random.seed(31)
    csys = ct.rss(2, 1, 1)
    dsys = ct.drss(2, 1, 1)
    Q = np.eye(1)
    R = np.eye(1)
    K_csys, S_csys, E_csys = lqe(csys, Q, R)
    K_expl, S_expl, E_expl = lqe(csys.A, csys.B, csys.C, Q, R)
    np.testing.assert_almost_equal(K_csys, K_expl)
    np.testing.assert_almost_equal(S_csys, S_expl)
    np.testing.assert_almost_equal(E_csys, E_expl)
    K_lqe, S_lqe, E_lqe = lqe(dsys, Q, R)
    K_dlqe, S_dlqe, E_dlqe = dlqe(dsys, Q, R)
    np.testing.assert_almost_equal(K_lqe, K_dlqe)
    np.testing.assert_almost_equal(S_lqe, S_dlqe)
    np.testing.assert_almost_equal(E_lqe, E_dlqe)
    asys = ct.ss(csys.A, csys.B, csys.C, csys.D, dt=None)
    K_asys, S_asys, E_asys = lqe(asys, Q, R)
    np.testing.assert_almost_equal(K_asys, K_expl)
    np.testing.assert_almost_equal(S_asys, S_expl)
    np.testing.assert_almost_equal(E_asys, E_expl)
    with pytest.raises(ct.ControlArgument, match="called with a continuous"):
        dlqe(csys, Q, R)


# ---- kwargs_test.py ------------------------------------------------------------------------

@pytest.mark.parametrize("function,moreargs", [
    (dlqe, ([[1]], [[1]])), (dlqr, ([[1, 0], [0, 1]], [[1]])),
    (lqe, ([[1]], [[1]])), (lqr, ([[1, 0], [0, 1]], [[1]]))])
def test_unrecognized_kwargs(function, moreargs):
    np.random.seed(37)
    sys = ct.rss(2, 1, 1)
    sys.dt = None
    function(sys, *moreargs)
    with pytest.raises(TypeError, match="unrecognized keyword"):
        function(sys, *moreargs, unknown=None)
