"""Shared fixtures: presets, the NumPy reference, hypothesis profile."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("fast", max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fast"))


@pytest.fixture(params=["f450", "crazyflie"])
def preset(request):
    import quadrs as qr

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
