"""The one-run small-call path of StateSpace.simulate / propagate gives the general path's
results bit for bit, and leaves everything else (errors included) to the general path."""

import numpy as np
import pytest
import quadrs as qr


def _systems():
    p = qr.QuadParams.preset("f450")
    d = qr.model_6dof(p).discretize(1e-3)
    yield d
    yield qr.model_3dof(p).discretize(2e-3)
    rng = np.random.default_rng(3)
    yield qr.StateSpace(rng.normal(size=(5, 5)) * 0.3, rng.normal(size=(5, 2)), dt=0.1)


@pytest.mark.parametrize("steps", [0, 1, 10, 500])
def test_small_call_equals_general_path(steps):
    rng = np.random.default_rng(steps)
    for d in _systems():
        n, m = d.n_states, d.n_inputs
        u = rng.normal(size=(steps, m))
        x0 = rng.normal(size=n)
        x0[0] = 0.0
        fast = d.simulate(u, x0)
        slow = d.simulate(u, x0, steps=steps)  # steps given: the general path
        for a, b in ((fast.t, slow.t), (fast.x, slow.x), (fast.u, slow.u), (fast.y, slow.y)):
            assert a.shape == b.shape and a.dtype == b.dtype
            assert a.tobytes() == b.tobytes()
        assert not np.may_share_memory(fast.u, u)
        zero = d.simulate(u)
        assert zero.x.tobytes() == d.simulate(u, np.zeros(n), steps=steps).x.tobytes()
        assert d.propagate(u, x0).tobytes() == d.propagate(u, x0, steps=steps).tobytes()
        assert d.propagate(u, x0).tobytes() == fast.x[-1].tobytes()


def test_small_call_leaves_errors_to_the_general_path():
    d = qr.model_6dof(qr.QuadParams.preset("f450")).discretize(1e-3)
    u = np.zeros((10, 4))
    bad = u.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"^u: must be finite"):
        d.simulate(bad, np.zeros(12))
    x0 = np.zeros(12)
    x0[2] = np.inf
    with pytest.raises(ValueError, match=r"^x0:"):
        d.simulate(u, x0)
    with pytest.raises(ValueError, match=r"^x0:"):
        d.propagate(u, np.zeros(11))
    with pytest.raises(ValueError, match=r"^u:"):
        d.simulate(np.zeros((10, 3)), np.zeros(12))
    # Not float64 / not contiguous / lists: the general path converts them.
    ref = d.simulate(u + 1.0, np.ones(12)).x
    assert d.simulate((u + 1.0).astype(np.float32), np.ones(12, dtype=int)).x.tobytes() == ref.tobytes()
    assert d.simulate(np.asfortranarray(u + 1.0), list(np.ones(12))).x.tobytes() == ref.tobytes()
    assert d.simulate(np.asfortranarray(u + 1.0), np.ones(12)).x.tobytes() == ref.tobytes()
    assert d.propagate(np.asfortranarray(u + 1.0), np.ones(12)).tobytes() == ref[-1].tobytes()
    assert d.simulate((u + 1.0)[::-1][::-1], np.ones(12)).x.tobytes() == ref.tobytes()
    assert d.simulate(np.ones((10, 8))[:, ::2], np.ones(12)).x.tobytes() == ref.tobytes()


def test_derivative_one_state_path():
    p = qr.QuadParams.preset("f450")
    rng = np.random.default_rng(4)
    for inputs in ("rotor", "wrench"):
        nl = qr.NonlinearQuad(p, inputs=inputs)
        x, F = rng.normal(size=12) * 0.3, rng.normal(size=4) + 2.0
        fast = nl.derivative(x, F)
        slow = nl.derivative(list(x), list(F))  # lists: the general path
        assert fast.shape == (12,) and fast.tobytes() == slow.tobytes()
        bad = x.copy()
        bad[4] = np.nan
        with pytest.raises(ValueError, match=r"^x: must be finite"):
            nl.derivative(bad, F)
        assert nl.derivative(np.ones(24)[::2], F).tobytes() == nl.derivative(list(np.ones(12)), F).tobytes()


def test_params_keep_their_checked_core_copy_for_themselves_only():
    import copy
    import dataclasses
    import pickle
    import types

    from quadrs import _core

    p = qr.QuadParams.preset("f450")
    want = _core.model_6dof(p, "wrench")
    # A copy of the fields (the handle included) onto another object with one field changed is
    # read field by field: the handle answers only for the object it was made for.
    other = types.SimpleNamespace(**{**vars(p), "mass": 2 * p.mass})
    assert other._core is p._core
    got = _core.model_6dof(other, "wrench")
    assert got[1][5, 0] == -1.0 / (2 * p.mass) != want[1][5, 0]
    fields = types.SimpleNamespace(**dataclasses.asdict(p))
    assert all(a.tobytes() == b.tobytes() for a, b in zip(_core.model_6dof(fields, "wrench"), want))
    # Pickles and copies carry the fields, and get their own handle, checked again.
    for q in (pickle.loads(pickle.dumps(p)), copy.copy(p), copy.deepcopy(p), p.replace(g=9.81)):
        assert q == p and q._core is not p._core
        assert all(a.tobytes() == b.tobytes() for a, b in zip(_core.model_6dof(q, "wrench"), want))
    assert p.replace(mass=2 * p.mass)._core is not p._core
    assert qr.model_6dof(p.replace(mass=2 * p.mass)).B[5, 0] == -1.0 / (2 * p.mass)
    with pytest.raises(TypeError):
        pickle.dumps(p._core)  # the handle itself is never shipped


def test_subclasses_and_handle_less_objects_are_read_field_by_field():
    import dataclasses
    import pickle

    from quadrs import _core

    @dataclasses.dataclass(frozen=True)
    class Heavier(qr.QuadParams):
        def __post_init__(self) -> None:
            super().__post_init__()
            object.__setattr__(self, "mass", 2 * self.mass)  # a field set after the check

    p = Heavier(**qr.QuadParams.preset("f450").to_dict())
    assert "_core" not in vars(p)
    assert qr.model_6dof(p).B[5, 0] == -1.0 / p.mass
    q = pickle.loads(pickle.dumps(qr.QuadParams.preset("crazyflie")))
    assert q == qr.QuadParams.preset("crazyflie")

    class Slotted:  # takes no weak reference: checked, and read field by field afterwards
        __slots__ = tuple(f.name for f in dataclasses.fields(qr.QuadParams))

    s = Slotted()
    for k, v in dataclasses.asdict(qr.QuadParams.preset("f450")).items():
        setattr(s, k, v)
    _core.check_params(s)
    assert _core.model_6dof(s, "wrench")[1].tobytes() == qr.model_6dof(qr.QuadParams.preset("f450")).B.tobytes()


def test_period_model_names_dt_when_its_step_matrices_overflow():
    with pytest.raises(ValueError, match=r"^dt: "):
        qr.period_model(qr.QuadParams.preset("f450"), 1e300)
