"""Shared fixtures and helpers: presets, the hypothesis profile, tolerance and bit-identity
comparisons, small studies and the error-message rule.

Test modules import the plain helpers with ``from conftest import ...`` (pytest puts this
directory on ``sys.path``)."""

import json
import os

import numpy as np
import pytest
import quadrs as qr
from hypothesis import HealthCheck, settings

settings.register_profile("fast", max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fast"))

F450 = qr.QuadParams.preset("f450")
CF = qr.QuadParams.preset("crazyflie")
#: The f450's fields as keyword arguments of QuadParams (bad-input tables change one of them).
F450_FIELDS = dict(mass=0.468, arm=0.225, inertia=(4.856e-3, 4.856e-3, 8.801e-3), yaw_coeff=0.038)

#: Every array of a MonteCarloResult, and the statistics alone (what a compact result keeps).
RESULT_FIELDS = ("t", "mean", "std", "min", "max", "count", "trajectories", "final", "status", "status_step",
                 "saturated_steps", "max_tilt")
STATISTICS = ("t", "mean", "std", "min", "max", "count", "trajectories")


@pytest.fixture(params=["f450", "crazyflie"])
def preset(request):
    return qr.QuadParams.preset(request.param)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def names_first(message, arg):
    """Whether an error message starts with the argument it is about: ``"arg: ..."``, or for an
    indexed name such as ``inertia[1]`` or ``samples['mass']`` also ``"inertia[1] (Iy): ..."``."""
    if message.startswith(f"{arg}: "):
        return True
    return arg.endswith("]") and message.startswith(f"{arg} (") and "): " in message


def rel_close(a, b, rtol=1e-12):
    """Same shape, NaN at the same places, and |a − b| ≤ rtol · max|b| (over finite b) elsewhere."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    finite = np.isfinite(b)
    scale = max(np.max(np.abs(b[finite])) if finite.any() else 0.0, 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def same_bits(a, b):
    """Whether two arrays have the same shape, dtype and bits (floats compared byte for byte)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))


def assert_same_bits(a, b, name="array"):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, f"{name}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
    assert same_bits(a, b), f"{name}: differs"


def assert_same_result(a, b, fields=RESULT_FIELDS, samples=True, meta=False):
    """Two Monte Carlo results with bit-identical ``fields`` (None where either is None), and
    with ``samples`` their samples, with ``meta`` their config and metrics."""
    for k in fields:
        va, vb = getattr(a, k), getattr(b, k)
        if va is None or vb is None:
            assert va is None and vb is None, k
        else:
            assert_same_bits(va, vb, k)
    if samples:
        assert sorted(a.samples) == sorted(b.samples)
        for k in a.samples:
            assert_same_bits(a.samples[k], b.samples[k], f"samples[{k!r}]")
    if meta:
        assert json.dumps(a.config, sort_keys=True) == json.dumps(b.config, sort_keys=True)
        assert json.dumps(a.metrics, sort_keys=True) == json.dumps(b.metrics, sort_keys=True)


def small_study(runs=40, steps=15, seed=3, params=F450, **kw):
    """A small Monte Carlo study of the f450: dispersed mass and inertia, spread positions
    (override any keyword of MonteCarlo)."""
    base = dict(runs=runs, steps=steps, seed=seed, dispersion=qr.Dispersion(mass=0.1, inertia=0.05),
                initial=qr.InitialState(std=[0.1] * 3 + [0.0] * 9))
    base.update(kw)
    return qr.MonteCarlo(params, **base)


def lqr_gain(p):
    """The LQR gain of the 6DOF model of ``p`` with the default (Bryson) weights."""
    return qr.lqr(qr.model_6dof(p), *qr.default_weights(p))[0]
