"""Reliability (issue 11): results are never lost (atomic saves, exact paths, no silent
overwrite), bad files are refused with one error type, kept arrays are copies, and every bad
input is named."""

from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np
import pytest

import quadrs as qr
from quadrs import mc_result

F450 = qr.QuadParams.preset("f450")


def small_study(**kw):
    base = dict(runs=40, steps=15, seed=3, dispersion=qr.Dispersion(mass=0.1, inertia=0.05),
                initial=qr.InitialState(std=[0.1] * 3 + [0.0] * 9))
    base.update(kw)
    return qr.MonteCarlo(F450, **base)


@pytest.fixture(scope="module")
def result():
    return small_study().run(keep=3)


def assert_same(a, b):
    for k in ("t", "mean", "std", "min", "max", "count", "trajectories", "final", "status", "status_step",
              "saturated_steps", "max_tilt"):
        va, vb = getattr(a, k), getattr(b, k)
        if va is None or vb is None:
            assert va is None and vb is None, k
        else:
            np.testing.assert_array_equal(va, vb, err_msg=k)
    assert sorted(a.samples) == sorted(b.samples)
    for k in a.samples:
        np.testing.assert_array_equal(a.samples[k], b.samples[k], err_msg=k)
    assert a.config == b.config and a.metrics == b.metrics


# -- item 10: the caller's arrays are neither changed nor kept ----------------------------------


def test_statespace_leaves_the_callers_arrays_alone():
    A, B, C, D = np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1))
    s = qr.StateSpace(A, B, C, D)
    for m in (A, B, C, D):
        assert m.flags.writeable
    A[0, 0] = 5.0
    B[:] = 7.0
    assert s.A[0, 0] == 1.0 and s.B[0, 0] == 1.0
    assert not s.A.flags.writeable  # the system's own copy is read-only


def test_monte_carlo_copies_what_it_keeps():
    m = np.full(40, F450.mass)
    K = qr.LQR().gain(F450, 2e-3)
    ref = np.zeros((15, 4))
    Q, R = qr.default_weights(F450)
    mc = small_study(runs=None, samples={"mass": m}, controller=K, reference=ref)
    lqr = qr.LQR(Q=Q, R=R)
    mc_lqr = small_study(controller=lqr)
    first, first_lqr = mc.run(keep=0), mc_lqr.run(keep=0)
    for arr in (m, K, ref, Q, R):
        assert arr.flags.writeable
        arr *= 2.0
    assert_same(mc.run(keep=0), first)
    assert_same(small_study(controller=lqr).run(keep=0), first_lqr)


def test_trajectories_do_not_share_the_callers_inputs():
    d = qr.model_6dof(F450).discretize(0.01)
    u = np.zeros((5, 4))
    tr = d.simulate(u, np.zeros(12))
    u[:] = 1.0
    assert not np.shares_memory(tr.u, u) and np.all(tr.u == 0)
    F = np.full((5, 4), F450.hover_force)
    nt = qr.NonlinearQuad(F450).simulate(F, dt=0.01)
    F[:] = 0.0
    assert np.all(nt.u == F450.hover_force)


# -- item 13: validation gaps -------------------------------------------------------------------

D6 = qr.model_6dof(F450).discretize(0.01)
NL = qr.NonlinearQuad(F450)
K0 = np.zeros((4, 12))
F450_FIELDS = dict(mass=0.468, arm=0.225, inertia=(4.856e-3, 4.856e-3, 8.801e-3), yaw_coeff=0.038)

GAPS = [
    # numeric strings are not numbers
    ("mass string", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": "1"}), TypeError, "mass"),
    ("inertia strings", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": ("1e-3", "1e-3", "2e-3")}), TypeError,
     r"inertia\[0\]"),
    ("discretize string", lambda: qr.model_6dof(F450).discretize("0.1"), TypeError, "dt"),
    ("mc dt string", lambda: qr.MonteCarlo(F450, runs=4, dt="0.002"), TypeError, "dt"),
    ("dispersion string", lambda: qr.Dispersion(mass="0.1"), TypeError, r"dispersion\.mass"),
    ("string-dtype x0", lambda: D6.propagate(None, np.array(["0"] * 12), steps=2), TypeError, "x0"),
    ("string-dtype u", lambda: D6.propagate(np.array([["0"] * 4] * 3), np.zeros(12)), TypeError, "u"),
    ("bytes-dtype A", lambda: qr.StateSpace(np.array([[b"1"]]), [[1.0]]), TypeError, "A"),
    ("object strings", lambda: D6.propagate(np.array([[0.0, "1", 0, 0]] * 3, dtype=object), np.zeros(12)),
     TypeError, "u"),
    ("reference strings", lambda: qr.MonteCarlo(F450, runs=4, reference=["0", "0", "0", "0"]), TypeError,
     "reference"),
    ("initial mean string", lambda: qr.InitialState(mean="0"), TypeError, r"initial\.mean"),
    ("p_true strings", lambda: qr.closed_loop(F450, K0, steps=2, p_true={"mass": ["0.5"]}), TypeError,
     r"p_true\['mass'\]"),
    # huge or negative integers are named, not OverflowError
    ("steps 2**64", lambda: D6.propagate(None, np.zeros(12), steps=2**64), ValueError, "steps"),
    ("threads 2**64", lambda: D6.propagate(None, np.zeros(12), steps=1, threads=2**64), ValueError, "threads"),
    ("set_num_threads 2**64", lambda: qr.set_num_threads(2**64), ValueError, "n"),
    ("chunk negative start", lambda: qr.MonteCarlo(F450, runs=10, steps=5).chunk(-1000, 10), ValueError, "start"),
    ("chunk negative count", lambda: qr.MonteCarlo(F450, runs=10, steps=5).chunk(0, -1), ValueError, "count_"),
    ("mc steps 2**64", lambda: qr.MonteCarlo(F450, runs=4, steps=2**64), ValueError, "steps"),
    ("mc keep 2**64", lambda: qr.MonteCarlo(F450, runs=4, steps=2).run(keep=2**64), ValueError, "keep"),
    ("nl steps 2**64", lambda: NL.propagate(np.zeros(4), dt=0.01, steps=2**64), ValueError, "steps"),
    ("closed loop steps 2**64", lambda: qr.closed_loop(F450, K0, steps=2**64), ValueError, "steps"),
    # empty batches: refused everywhere, naming the array that carries the batch
    ("empty u batch", lambda: D6.propagate(np.zeros((0, 5, 4))), ValueError, "u"),
    ("empty F batch", lambda: NL.propagate(np.zeros((0, 5, 4)), dt=0.01), ValueError, "F"),
    ("empty F batch simulate", lambda: NL.simulate(np.zeros((0, 5, 4)), dt=0.01), ValueError, "F"),
    ("empty derivative batch", lambda: NL.derivative(np.zeros((0, 12)), np.zeros(4)), ValueError, "x"),
    ("empty derivative F batch", lambda: NL.derivative(np.zeros(12), np.zeros((0, 4))), ValueError, "F"),
    ("empty bryson", lambda: qr.bryson([], [1.0]), ValueError, "max_state"),
    # silent infinities and subnormals
    ("bryson tiny", lambda: qr.bryson([1e-200], [1.0]), ValueError, "max_state"),
    ("bryson huge", lambda: qr.bryson([1.0], [1e200]), ValueError, "max_input"),
    ("mass 1e308", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 1e308}), ValueError, "mass"),
    ("mass subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 1e-310}), ValueError, "mass"),
    ("arm subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "arm": 5e-324}), ValueError, "arm"),
    ("inertia subnormal", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-310, 1e-310, 1e-310)}),
     ValueError, r"inertia\[0\] \(Ix\)"),
    ("weight overflows", lambda: qr.QuadParams(**{**F450_FIELDS, "mass": 100.0}, g=1e307), ValueError, "mass"),
    ("arm over inertia overflows", lambda: qr.QuadParams(**{**F450_FIELDS, "arm": 1e300,
                                                            "inertia": (1e-10, 1e-10, 1e-10)}),
     ValueError, r"inertia\[0\] \(Ix\)"),
    # inertias that no rigid body has
    ("Ix + Iy < Iz", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-3, 2e-3, 3.5e-3)}), ValueError,
     "inertia"),
    ("Iy + Iz < Ix", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (5e-3, 1e-3, 2e-3)}), ValueError,
     "inertia"),
    ("Ix + Iz < Iy", lambda: qr.QuadParams(**{**F450_FIELDS, "inertia": (1e-3, 5e-3, 2e-3)}), ValueError,
     "inertia"),
    # paths are paths, never file descriptors
    ("params from fd 1", lambda: qr.QuadParams.from_toml(1), TypeError, "path"),
]


@pytest.mark.parametrize("name,call,exc,arg", GAPS, ids=[g[0] for g in GAPS])
def test_validation_gap_is_closed(name, call, exc, arg):
    with pytest.raises(exc, match=rf"^{arg}: "):
        call()


def test_scalar_initial_std_broadcasts():
    assert qr.InitialState(std=0.1).std == (0.1,) * 12
    assert qr.InitialState(mean=0.5).mean == (0.5,) * 12


def test_a_flat_plate_is_a_rigid_body():
    p = qr.QuadParams(**{**F450_FIELDS, "inertia": (0.1, 0.2, 0.1 + 0.2)})
    assert p.inertia[2] == 0.1 + 0.2


def test_default_weights_blame_the_vehicle():
    # each field is in range, Bryson's weights for its scale are not
    p = qr.QuadParams(mass=1e-150, arm=1e-150, inertia=(1.0, 1.0, 1.0), yaw_coeff=1e-150, g=1e-150)
    with pytest.raises(ValueError, match=r"^p: Bryson's rule overflows"):
        qr.default_weights(p)


def test_scalars_for_one_dimensional_arguments_still_work():
    Q, R = qr.bryson(0.5, 2.0)
    assert Q.shape == (1, 1) and Q[0, 0] == 4.0 and R[0, 0] == 0.25
