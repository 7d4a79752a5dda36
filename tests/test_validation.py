"""Bad input never panics or crashes: it raises ValueError/TypeError/MemoryError naming the argument."""

import numpy as np
import pytest
import quadrs as qr
from conftest import F450, names_first
from conftest import F450_FIELDS as FIELDS


def s6():
    return qr.model_6dof(F450)


def d6():
    return s6().discretize(0.01)


U = np.zeros((10, 4))
X0 = np.zeros(12)

CASES = [
    # (name, callable, exception, the argument the message starts with: "<argument>: ...")
    ("mass zero", lambda: qr.QuadParams(**{**FIELDS, "mass": 0.0}), ValueError, "mass"),
    ("mass negative", lambda: qr.QuadParams(**{**FIELDS, "mass": -1.0}), ValueError, "mass"),
    ("mass nan", lambda: qr.QuadParams(**{**FIELDS, "mass": float("nan")}), ValueError, "mass"),
    ("mass string", lambda: qr.QuadParams(**{**FIELDS, "mass": "heavy"}), TypeError, "mass"),
    ("arm zero", lambda: qr.QuadParams(**{**FIELDS, "arm": 0.0}), ValueError, "arm"),
    ("inertia negative", lambda: qr.QuadParams(**{**FIELDS, "inertia": (1e-3, -1e-3, 1e-3)}), ValueError, "inertia[1]"),
    ("inertia inf", lambda: qr.QuadParams(**{**FIELDS, "inertia": (1e-3, np.inf, 1e-3)}), ValueError, "inertia[1]"),
    ("inertia length", lambda: qr.QuadParams(**{**FIELDS, "inertia": (1e-3, 1e-3)}), ValueError, "inertia"),
    ("inertia scalar", lambda: qr.QuadParams(**{**FIELDS, "inertia": 1e-3}), TypeError, "inertia"),
    ("yaw_coeff zero", lambda: qr.QuadParams(**{**FIELDS, "yaw_coeff": 0.0}), ValueError, "yaw_coeff"),
    ("g negative", lambda: qr.QuadParams(**FIELDS, g=-9.81), ValueError, "g"),
    ("max force too small", lambda: qr.QuadParams(**FIELDS, max_rotor_force=0.1), ValueError, "max_rotor_force"),
    ("max force negative", lambda: qr.QuadParams(**FIELDS, max_rotor_force=-1.0), ValueError, "max_rotor_force"),
    ("unknown layout", lambda: qr.QuadParams(**FIELDS, layout="h"), ValueError, "layout"),
    ("unknown preset", lambda: qr.QuadParams.preset("dji"), ValueError, "name"),
    ("unknown preset override", lambda: qr.QuadParams.preset("f450", colour="red"), ValueError, "colour"),
    ("from_dict unknown key", lambda: qr.QuadParams.from_dict({**FIELDS, "wings": 2}), ValueError, "wings"),
    ("from_dict missing key", lambda: qr.QuadParams.from_dict({"mass": 1.0}), ValueError, "arm"),
    ("model wrong type", lambda: qr.model_6dof({"mass": 1}), TypeError, "p"),
    ("model unknown inputs", lambda: qr.model_6dof(F450, inputs="thrust"), ValueError,
     "inputs"),
    ("A not square", lambda: qr.StateSpace(np.zeros((2, 3)), np.zeros((2, 1))), ValueError, "A"),
    ("A 3-D", lambda: qr.StateSpace(np.zeros((2, 2, 2)), np.zeros((2, 1))), ValueError, "A"),
    ("B wrong rows", lambda: qr.StateSpace(np.eye(2), np.zeros((3, 1))), ValueError, "B"),
    ("C wrong cols", lambda: qr.StateSpace(np.eye(2), np.zeros((2, 1)), np.zeros((1, 3))), ValueError, "C"),
    ("D wrong shape", lambda: qr.StateSpace(np.eye(2), np.zeros((2, 1)), np.eye(2), np.zeros((1, 1))), ValueError, "D"),
    ("A nan", lambda: qr.StateSpace(np.array([[np.nan]]), [[1.0]]), ValueError, "A"),
    ("A complex", lambda: qr.StateSpace(np.eye(2) * 1j, np.zeros((2, 1))), TypeError, "A"),
    ("A strings", lambda: qr.StateSpace([["a", "b"], ["c", "d"]], np.zeros((2, 1))), TypeError, "A"),
    ("dt zero", lambda: qr.StateSpace(np.eye(2), np.zeros((2, 1)), dt=0.0), ValueError, "dt"),
    ("discretize dt negative", lambda: s6().discretize(-0.01), ValueError, "dt"),
    ("discretize dt nan", lambda: s6().discretize(float("nan")), ValueError, "dt"),
    ("discretize unknown method", lambda: s6().discretize(0.01, method="magic"), ValueError, "method"),
    ("discretize discrete", lambda: d6().discretize(0.01), ValueError, "dt"),
    ("continuous simulate without dt", lambda: s6().simulate(U, X0), ValueError, "dt"),
    ("continuous simulate dt zero", lambda: s6().simulate(U, X0, dt=0.0), ValueError, "dt"),
    ("unknown sim method", lambda: s6().simulate(U, X0, dt=0.01, method="euler"), ValueError, "method"),
    ("discrete with method", lambda: d6().simulate(U, X0, method="rk4"), ValueError, "method"),
    ("discrete with other dt", lambda: d6().simulate(U, X0, dt=0.02), ValueError, "dt"),
    ("u wrong width", lambda: d6().simulate(np.zeros((10, 3)), X0), ValueError, "u"),
    ("u 4-D", lambda: d6().simulate(np.zeros((1, 1, 10, 4)), X0), ValueError, "u"),
    ("u nan", lambda: d6().simulate(np.full((10, 4), np.nan), X0), ValueError, "u"),
    ("u inf", lambda: d6().propagate(np.full((10, 4), np.inf), X0), ValueError, "u"),
    ("u object", lambda: d6().simulate(np.array([[object()] * 4] * 3), X0), TypeError, "u"),
    ("u complex", lambda: d6().simulate(np.zeros((10, 4), complex), X0), TypeError, "u"),
    ("constant u without steps", lambda: d6().simulate(np.zeros(4), X0), ValueError, "steps"),
    ("steps mismatch", lambda: d6().simulate(U, X0, steps=11), ValueError, "steps"),
    ("steps negative", lambda: d6().simulate(None, X0, steps=-1), ValueError, "steps"),
    ("steps float", lambda: d6().simulate(None, X0, steps=2.5), TypeError, "steps"),
    ("x0 wrong length", lambda: d6().simulate(U, np.zeros(11)), ValueError, "x0"),
    ("x0 nan", lambda: d6().simulate(U, np.full(12, np.nan)), ValueError, "x0"),
    ("x0 3-D", lambda: d6().simulate(U, np.zeros((2, 2, 12))), ValueError, "x0"),
    ("batch sizes differ", lambda: d6().simulate(np.zeros((3, 10, 4)), np.zeros((4, 12))), ValueError, "x0"),
    ("empty batch", lambda: d6().propagate(U, np.zeros((0, 12))), ValueError, "x0"),
    ("threads zero", lambda: d6().propagate(U, X0, threads=0), ValueError, "threads"),
    ("threads huge", lambda: d6().propagate(U, X0, threads=10**6), ValueError, "threads"),
    ("set_num_threads negative", lambda: qr.set_num_threads(-2), ValueError, "n"),
    ("output too large", lambda: d6().simulate(None, np.zeros((10**6, 12)), steps=10**9), MemoryError, "x"),
    ("printed unknown dof", lambda: qr.paper.printed_matrices("4dof", F450), ValueError, "dof"),
    ("ctrb shapes", lambda: qr.ctrb(np.eye(3), np.zeros((2, 1))), ValueError, "B"),
]


@pytest.mark.parametrize("name,call,exc,arg", CASES, ids=[c[0] for c in CASES])
def test_bad_input(name, call, exc, arg):
    with pytest.raises(exc) as info:
        call()
    assert names_first(str(info.value), arg), f"{name}: message {info.value!s} does not start with {arg!r}"


def test_rust_side_checks_reach_python_as_errors():
    # Call the extension directly, bypassing the Python wrapper's checks: the Rust validation
    # must still turn every problem into an exception, never a panic.
    from quadrs import _core

    phi, gam = np.eye(3), np.zeros((3, 1))
    with pytest.raises(ValueError, match=r"^x0: "):
        _core.propagate_linear(phi, gam, np.zeros(2), None, 5, 1, True)
    with pytest.raises(ValueError, match=r"^u: "):
        _core.propagate_linear(phi, gam, np.zeros(3), np.zeros((4, 1)), 5, 1, True)
    with pytest.raises(ValueError, match=r"^u: "):
        _core.propagate_linear(phi, gam, np.zeros(3), np.full((5, 1), np.nan), 5, 1, False)
    with pytest.raises(ValueError, match=r"^x0: "):
        _core.propagate_linear(phi, gam, np.zeros((2, 3)), None, 5, 3, False)
    with pytest.raises(MemoryError, match=r"^x: "):
        _core.propagate_linear(phi, gam, np.zeros(3), None, 2**40, 2**20, True)
    with pytest.raises(ValueError, match=r"^A: "):
        _core.propagate_linear(np.zeros((2, 3)), gam, np.zeros(3), None, 5, 1, True)
    with pytest.raises(ValueError, match=r"^mass: "):
        _core.check_params(type("P", (), dict(mass=-1.0, arm=1.0, inertia=(1.0, 1.0, 1.0), yaw_coeff=1.0, g=9.81,
                                                max_rotor_force=None, layout="plus"))())
