"""Riccati equations and LQR / LQE design with python-control's arguments and returns.

``quadrs.care``, ``dare``, ``lqr``, ``dlqr``, ``lqe`` and ``dlqe`` accept the call forms of
``control.care`` … ``control.dlqe`` and return the same values, so that a design written for
python-control runs on quadrs by changing the import. Every equation is solved by the Rust
core (the matrix sign function / doubling solvers of ``src/riccati/``), whatever ``method``
says:

* ``method=None`` or ``"scipy"``: solve. As in python-control, ``"scipy"`` refuses
  ``stabilizing=False`` (SciPy has no anti-stabilizing solver); ``None`` solves it.
* ``method="slycot"``: raises :class:`SlycotError` ("Can't find slycot ...") when slycot is not
  installed, as python-control does; when it is, quadrs solves (it never calls slycot).
* anything else: :class:`ArgumentError` ("Unknown method").

Errors name the argument first (``"Q: Q must be a symmetric matrix ..."``) and contain
python-control's wording. A bad shape is a ``ValueError`` (python-control: ``ControlDimension``,
also a ``ValueError``); the errors python-control raises as ``ControlArgument`` (a
``TypeError``) are :class:`ArgumentError`, which is both a ``ValueError`` and a ``TypeError``.

Differences from python-control (supersets): ``dare`` accepts ``R`` omitted (the identity);
``lqe``/``dlqe`` accept the cross covariance ``NN``; any symmetric ``Q`` with a stabilizing
solution is solved (python-control with SciPy does the same; slycot too). The closed-loop
eigenvalues are returned sorted by (real, imaginary) part, as a complex array.
"""

from __future__ import annotations

import importlib.util
import sys as _sys
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from . import _core
from ._validate import as_float_array
from .statespace import StateSpace

__all__ = ["ArgumentError", "DimensionError", "SlycotError", "care", "dare", "lqr", "dlqr", "lqe", "dlqe"]

#: Relative tolerance of the symmetry test (the Rust core uses the same).
_SYM_TOL = 1e-10

Design = Tuple[np.ndarray, np.ndarray, np.ndarray]


class ArgumentError(ValueError, TypeError):
    """A bad argument value that python-control reports as ``ControlArgument`` (a
    ``TypeError``): a ``ValueError`` and a ``TypeError`` at once."""


class SlycotError(ValueError, ImportError):
    """``method="slycot"`` without slycot installed (python-control: ``ControlSlycot``, an
    ``ImportError``)."""


class DimensionError(ValueError):
    """A matrix of the wrong shape (python-control: ``ControlDimension``, a ``ValueError``)."""


#: quadrs error → the python-control exception it stands for.
_PEER = {ArgumentError: "ControlArgument", SlycotError: "ControlSlycot", DimensionError: "ControlDimension"}
_PEER_CLASSES: Dict[Tuple[type, type], type] = {}


def _error(cls: type, msg: str) -> Exception:
    """``cls(msg)``; when python-control is imported, of a subclass of ``cls`` and of the
    matching python-control exception too, so that ``except control.ControlArgument`` (and
    python-control's own tests) catch quadrs' errors."""
    ct = _sys.modules.get("control")
    peer = getattr(ct, _PEER[cls], None) if ct is not None else None
    if not (isinstance(peer, type) and issubclass(peer, Exception)):
        return cls(msg)
    key = (cls, peer)
    if key not in _PEER_CLASSES:
        _PEER_CLASSES[key] = type(cls.__name__, (cls, peer), {"__module__": __name__, "__doc__": cls.__doc__})
    return _PEER_CLASSES[key](msg)


# ---- argument handling -------------------------------------------------------------------


def _mat(name: str, value: object) -> np.ndarray:
    """A 2-D float64 array from a scalar, 1-D (a row) or 2-D array_like, like python-control's
    ``np.array(x, ndmin=2)``; finite, real."""
    arr = as_float_array(name, value, (0, 1, 2))
    if arr.ndim == 0:
        return arr.reshape(1, 1)
    if arr.ndim == 1:
        return arr.reshape(1, -1)
    return arr


def _check(name: str, M: np.ndarray, rows: int, cols: int, square: bool = False,
           symmetric: bool = False) -> np.ndarray:
    """python-control's shape checks, in its order: square, symmetric, then the dimensions."""
    if (square or symmetric) and M.shape[0] != M.shape[1]:
        raise _error(DimensionError, f"{name}: {name} must be a square matrix, got shape {M.shape}")
    if symmetric and M.size:
        asym = float(np.max(np.abs(M - M.T)))
        if asym > _SYM_TOL * float(np.max(np.abs(M))):
            raise _error(ArgumentError, f"{name}: {name} must be a symmetric matrix "
                                f"(max |{name} - {name}ᵀ| = {asym:.3e})")
    if M.shape != (rows, cols):
        raise _error(DimensionError, f"{name}: Incompatible dimensions of {name} matrix; expected "
                         f"({rows}, {cols}) but found {M.shape}")
    return M


def _flag(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: must be True or False, got {value!r}")
    return bool(value)


def _method(method: object, stabilizing: bool) -> None:
    if method is not None and (not isinstance(method, str) or method not in ("scipy", "slycot")):
        raise _error(ArgumentError, f"method: Unknown method {method!r}; use None, 'scipy' or 'slycot'")
    if method == "slycot" and importlib.util.find_spec("slycot") is None:
        raise _error(SlycotError, "method: Can't find slycot module; method='slycot' needs slycot "
                          "installed (quadrs solves with its own solver for method=None or 'scipy')")
    if method == "scipy" and not stabilizing:
        raise _error(ArgumentError, "stabilizing: method='scipy' not valid when stabilizing is not True "
                            "(method=None solves for the anti-stabilizing solution)")


def _keywords(fname: str, kwargs: Dict[str, object], allowed: Sequence[str]) -> Tuple[object, ...]:
    unknown = [k for k in kwargs if k not in allowed]
    if unknown:
        raise TypeError(f"{unknown[0]}: unrecognized keywords {unknown} for {fname}() "
                        f"(it takes {', '.join(allowed)})")
    return tuple(kwargs.get(k) for k in allowed)


def _system(obj: object) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray, str]]:
    """(A, B, C, timebase) of a quadrs or python-control StateSpace, None for anything else;
    timebase is "continuous", "discrete" or "either" (python-control's ``dt=None``)."""
    if isinstance(obj, StateSpace):
        return obj.A, obj.B, obj.C, "discrete" if obj.is_discrete else "continuous"
    ct = _sys.modules.get("control")  # a python-control object implies python-control is imported
    if ct is not None:
        if isinstance(obj, ct.StateSpace):
            dt = obj.dt
            base = "either" if dt is None else ("continuous" if dt is not True and dt == 0 else "discrete")
            return (np.array(obj.A, dtype=float, ndmin=2), np.array(obj.B, dtype=float, ndmin=2),
                    np.array(obj.C, dtype=float, ndmin=2), base)
        if isinstance(obj, ct.LTI):
            raise _error(ArgumentError, "sys: LTI system must be in state space form (a StateSpace of "
                                f"python-control or quadrs), got {type(obj).__name__}")
    return None


def _timebase(args: Tuple[object, ...]) -> Optional[str]:
    sysinfo = _system(args[0]) if args else None
    return None if sysinfo is None else sysinfo[3]


def _split(fname: str, args: Tuple[object, ...], matrix_names: Sequence[str],
           sys_names: Sequence[str], optional: int) -> Tuple[Optional[Tuple[np.ndarray, ...]], list]:
    """The system matrices (from a StateSpace, or None) and the remaining positional
    arguments, with a clear error for too few or too many."""
    sysinfo = _system(args[0]) if args else None
    names = sys_names if sysinfo is not None else matrix_names
    forms = (f"{fname}({', '.join(sys_names)}[, …]) or {fname}({', '.join(matrix_names)}[, …])")
    if len(args) < len(names):
        raise _error(ArgumentError, f"{names[len(args)]}: not enough input arguments; call as {forms}")
    if len(args) > len(names) + optional:
        raise TypeError(f"args: too many positional arguments ({len(args)}); call as {forms}")
    return (None if sysinfo is None else sysinfo[:3]), list(args)


def _renamed(exc: ValueError, names: Dict[str, str]) -> Optional[ValueError]:
    """The core's error with its argument renamed (e.g. ``Q`` → ``QN`` in ``lqe``)."""
    head, sep, rest = str(exc).partition(": ")
    if sep and names.get(head, head) != head:
        return ValueError(f"{names[head]}: {rest}")
    return None


def _are(discrete: bool, A: object, B: object, Q: object, R: object, S: object, E: object,
         stabilizing: object, method: object, names: Dict[str, str]) -> Design:
    def nm(key: str) -> str:
        return names.get(key, key)

    stab = _flag("stabilizing", stabilizing)
    _method(method, stab)
    Am, Bm, Qm = _mat(nm("A"), A), _mat(nm("B"), B), _mat(nm("Q"), Q)
    n, m = Am.shape[0], Bm.shape[1]
    _check(nm("A"), Am, n, n, square=True)
    _check(nm("B"), Bm, n, m)
    _check(nm("Q"), Qm, n, n, square=True, symmetric=True)
    Rm = np.eye(m) if R is None else _check(nm("R"), _mat(nm("R"), R), m, m, square=True, symmetric=True)
    Sm = None if S is None else _check(nm("S"), _mat(nm("S"), S), n, m)
    Em = None if E is None else _check(nm("E"), _mat(nm("E"), E), n, n, square=True)
    try:
        X, K, re, im = _core.solve_riccati(Am, Bm, Qm, Rm, Sm, Em, discrete, stab)
    except ValueError as exc:
        new = _renamed(exc, names)
        if new is not None:
            raise new from None
        raise
    return X, re + 1j * im, K


# ---- Riccati equations -------------------------------------------------------------------


def care(A: object, B: object, Q: object, R: object = None, S: object = None, E: object = None,
         stabilizing: bool = True, method: Optional[str] = None) -> Design:
    r"""Solve the continuous-time algebraic Riccati equation (python-control's ``care``).

    .. math:: A^T X E + E^T X A - (E^T X B + S) R^{-1} (B^T X E + S^T) + Q = 0

    (``E = I``, ``S = 0`` by default: :math:`A^T X + X A - X B R^{-1} B^T X + Q = 0`).

    Parameters
    ----------
    A, B, Q : array_like
        (n, n), (n, m), (n, n) symmetric (any symmetric Q with a stabilizing solution).
        Scalars and 1-D rows are read as python-control does.
    R : array_like, optional
        (m, m) symmetric positive definite; default the identity.
    S : array_like, optional
        (n, m) cross weighting; default zero.
    E : array_like, optional
        (n, n) nonsingular descriptor matrix; default the identity.
    stabilizing : bool
        True: every generalized eigenvalue of (A − B G, E) has Re < 0; False: all Re > 0.
    method : {None, "scipy", "slycot"}
        Accepted for compatibility (see the module docstring); quadrs always solves.

    Returns
    -------
    X : ndarray (n, n)
        The symmetric solution.
    L : ndarray (n,) complex
        The closed-loop eigenvalues, eig(A − B G, E), sorted.
    G : ndarray (m, n)
        The gain :math:`G = R^{-1} (B^T X E + S^T)`.

    Notes
    -----
    Changed in this version: ``care`` used to return ``X`` alone; it now returns
    ``(X, L, G)`` like python-control.
    """
    return _are(False, A, B, Q, R, S, E, stabilizing, method, {})


def dare(A: object, B: object, Q: object, R: object = None, S: object = None, E: object = None,
         stabilizing: bool = True, method: Optional[str] = None) -> Design:
    r"""Solve the discrete-time algebraic Riccati equation (python-control's ``dare``).

    .. math:: A^T X A - E^T X E - (A^T X B + S) (R + B^T X B)^{-1} (B^T X A + S^T) + Q = 0

    Parameters as for :func:`care` (``A`` may be singular); ``stabilizing=True``: every
    generalized eigenvalue of (A − B G, E) inside the unit circle, False: all outside.

    Returns
    -------
    X : ndarray (n, n)
        The symmetric solution.
    L : ndarray (n,) complex
        The closed-loop eigenvalues, eig(A − B G, E), sorted.
    G : ndarray (m, n)
        The gain :math:`G = (R + B^T X B)^{-1} (B^T X A + S^T)`.

    Notes
    -----
    Changed in this version: ``dare`` used to return ``X`` alone; it now returns
    ``(X, L, G)`` like python-control.
    """
    return _are(True, A, B, Q, R, S, E, stabilizing, method, {})


# ---- LQR ---------------------------------------------------------------------------------


def _integral(A: np.ndarray, B: np.ndarray, C_int: object, discrete: bool) -> Tuple[np.ndarray, np.ndarray]:
    """The plant augmented with integrators z' = C x (z[k+1] = z[k] + C x[k] when discrete)."""
    n, m = A.shape[0], B.shape[1]
    if not isinstance(C_int, np.ndarray):
        raise _error(ArgumentError, "integral_action: Integral action must pass an array (the matrix C "
                            f"of the integrated outputs C x), got {type(C_int).__name__}")
    C = as_float_array("integral_action", C_int, (1, 2))
    if C.ndim != 2 or C.shape[1] != n:
        raise _error(ArgumentError, f"integral_action: Integral gain size must match system state size "
                            f"({n} columns), got shape {C.shape}")
    ni = C.shape[0]
    corner = np.eye(ni) if discrete else np.zeros((ni, ni))
    A_aug = np.block([[A, np.zeros((n, ni))], [C, corner]])
    B_aug = np.vstack([B, np.zeros((ni, m))])
    return A_aug, B_aug


def _lqr(fname: str, discrete: bool, args: Tuple[object, ...], method: object,
         integral_action: object) -> Design:
    ss, rest = _split(fname, args, ("A", "B", "Q", "R"), ("sys" if not discrete else "dsys", "Q", "R"), 1)
    if ss is not None:
        A, B = ss[0], ss[1]
        rest = rest[1:]
    else:
        A, B = rest[0], rest[1]
        rest = rest[2:]
    Q, R = rest[0], rest[1]
    N = rest[2] if len(rest) > 2 else None
    _method(method, True)
    Am, Bm = _mat("A", A), _mat("B", B)
    n = Am.shape[0]
    _check("A", Am, n, n, square=True)
    _check("B", Bm, n, Bm.shape[1])
    if integral_action is not None:
        Am, Bm = _integral(Am, Bm, integral_action, discrete)
    X, L, G = _are(discrete, Am, Bm, Q, R, N, None, True, method, {"S": "N"})
    return G, X, L


def lqr(*args: object, **kwargs: object) -> Design:
    r"""Linear quadratic regulator (python-control's ``lqr``).

    The gain K of u = −K x minimising

    .. math:: J = \int_0^\infty (x^T Q x + u^T R u + 2 x^T N u)\, dt

    for ẋ = A x + B u: :math:`K = R^{-1} (B^T S + N^T)` with S from :func:`care`.

    Call forms: ``lqr(sys, Q, R[, N])`` or ``lqr(A, B, Q, R[, N])``; ``sys`` is a quadrs or a
    python-control ``StateSpace``. Given a discrete-time system, ``lqr`` calls :func:`dlqr`,
    as python-control does (a python-control system with ``dt=None`` counts as continuous).

    Parameters
    ----------
    Q : array_like (n, n)
        State weight, symmetric (indefinite is fine when a stabilizing solution exists).
    R : array_like (m, m)
        Input weight, symmetric positive definite.
    N : array_like (n, m), optional
        Cross weight.
    integral_action : ndarray (k, n), optional
        Add k integrator states z' = C x with this C (python-control's ``integral_action``);
        ``Q`` is then (n + k, n + k) and K is (m, n + k).
    method : {None, "scipy", "slycot"}
        Accepted for compatibility; see the module docstring.

    Returns
    -------
    K : ndarray (m, n)
        The gain.
    S : ndarray (n, n)
        The Riccati solution.
    E : ndarray (n,) complex
        The closed-loop eigenvalues eig(A − B K), sorted.
    """
    method, integral_action = _keywords("lqr", kwargs, ("method", "integral_action"))
    if _timebase(args) == "discrete":
        return _lqr("dlqr", True, args, method, integral_action)
    return _lqr("lqr", False, args, method, integral_action)


def dlqr(*args: object, **kwargs: object) -> Design:
    r"""Discrete-time linear quadratic regulator (python-control's ``dlqr``).

    The gain K of u[k] = −K x[k] minimising

    .. math:: J = \sum_{k=0}^\infty (x^T Q x + u^T R u + 2 x^T N u)

    for x[k+1] = A x[k] + B u[k]: :math:`K = (R + B^T S B)^{-1} (B^T S A + N^T)` with S from
    :func:`dare`. Call forms ``dlqr(dsys, Q, R[, N])`` or ``dlqr(A, B, Q, R[, N])``; a
    continuous-time system is refused (a python-control system with ``dt=None`` is accepted).
    ``integral_action`` adds integrators z[k+1] = z[k] + C x[k]. Returns ``K, S, E`` as
    :func:`lqr`.
    """
    method, integral_action = _keywords("dlqr", kwargs, ("method", "integral_action"))
    if _timebase(args) == "continuous":
        raise _error(ArgumentError, "dsys: dsys must be discrete time (dt != 0); discretize it first or use lqr")
    return _lqr("dlqr", True, args, method, integral_action)


# ---- LQE ---------------------------------------------------------------------------------


def _lqe(fname: str, discrete: bool, args: Tuple[object, ...], method: object) -> Design:
    ss, rest = _split(fname, args, ("A", "G", "C", "QN", "RN"), ("sys", "QN", "RN"), 1)
    if ss is not None:
        A, G, C = ss
        rest = rest[1:]
    else:
        A, G, C = rest[0], rest[1], rest[2]
        rest = rest[3:]
    QN, RN = rest[0], rest[1]
    NN = rest[2] if len(rest) > 2 else None
    _method(method, True)
    Am, Gm, Cm = _mat("A", A), _mat("G", G), _mat("C", C)
    n = Am.shape[0]
    _check("A", Am, n, n, square=True)
    _check("G", Gm, n, Gm.shape[1])
    _check("C", Cm, Cm.shape[0], n)
    k, p = Gm.shape[1], Cm.shape[0]
    QNm = _check("QN", _mat("QN", QN), k, k, symmetric=True)
    RNm = _check("RN", _mat("RN", RN), p, p, symmetric=True)
    NNm = None if NN is None else _check("NN", _mat("NN", NN), k, p)
    with np.errstate(over="ignore", invalid="ignore"):  # the core reports non-finite weights
        S = None if NNm is None else Gm @ NNm
        W = Gm @ QNm @ Gm.T
        W = (W + W.T) / 2
    P, E, LT = _are(discrete, Am.T, Cm.T, W, RNm, S, None, True, method,
                    {"B": "C", "Q": "QN", "R": "RN", "S": "NN"})
    return LT.T, P, E


def lqe(*args: object, **kwargs: object) -> Design:
    r"""Linear quadratic estimator (Kalman filter; python-control's ``lqe``).

    For ẋ = A x + B u + G w, y = C x + D u + v with E{ww'} = QN, E{vv'} = RN, E{wv'} = NN:
    the gain L of x̂' = A x̂ + B u + L (y − C x̂ − D u), from

    .. math:: A P + P A^T - (P C^T + G N) R_N^{-1} (C P + N^T G^T) + G Q_N G^T = 0,
              \quad L = (P C^T + G N) R_N^{-1}

    Call forms ``lqe(sys, QN, RN[, NN])`` (G = sys.B, C = sys.C) or
    ``lqe(A, G, C, QN, RN[, NN])``; a discrete-time system is passed to :func:`dlqe`.
    ``method`` as for :func:`care`. (python-control refuses ``NN``; quadrs solves with it.)

    Returns
    -------
    L : ndarray (n, p)
        The estimator gain.
    P : ndarray (n, n)
        The error covariance (the Riccati solution).
    E : ndarray (n,) complex
        The estimator poles eig(A − L C), sorted.
    """
    (method,) = _keywords("lqe", kwargs, ("method",))
    if _timebase(args) == "discrete":
        return _lqe("dlqe", True, args, method)
    return _lqe("lqe", False, args, method)


def dlqe(*args: object, **kwargs: object) -> Design:
    r"""Discrete-time linear quadratic estimator (python-control's ``dlqe``).

    For x[k+1] = A x + B u + G w, y = C x + D u + v: P from

    .. math:: A P A^T - P - (A P C^T + G N) (C P C^T + R_N)^{-1} (C P A^T + N^T G^T)
              + G Q_N G^T = 0

    and L = ((C P C^T + R_N)^{-1} (C P A^T + N^T G^T))^T (python-control's convention). Call
    forms as for :func:`lqe`; a continuous-time system is refused. Returns ``L, P, E`` with E
    the eigenvalues of A − L C.
    """
    (method,) = _keywords("dlqe", kwargs, ("method",))
    if _timebase(args) == "continuous":
        raise _error(ArgumentError, "sys: dlqe() called with a continuous-time system; discretize it first or use lqe")
    return _lqe("dlqe", True, args, method)
