"""quadrs.trajectory (the Rust core's references and flatness feed-forward) against the NumPy
reference (quadrs.reference.trajectory, .flatness) to 1e-12 relative: evaluation at any shape of
t, at the joints and outside the domain; the feed-forward with and without drag on the presets;
argument errors naming the argument; no mutation of inputs; pickling and repr."""

import pickle

import numpy as np
import pytest
import quadrs as qr
from hypothesis import given, settings
from hypothesis import strategies as st
from quadrs import trajectory as tr
from quadrs.reference import flatness as rfl
from quadrs.reference import trajectory as rtr

WAYPOINTS = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, -1.0, 0.5], [3.0, 1.0, -2.0, 1.5],
                      [4.0, -1.0, -1.5, 0.2], [2.0, 0.5, 0.0, -0.4], [-1.0, 0.0, -0.5, 0.0]])
EIGHT = dict(amplitude=(0.85, 0.85, 0.0), period=5.0, center=(0.0, 0.0, -2.0))
RNG = np.random.default_rng(11)
SERIES_T = np.cumsum(RNG.uniform(0.05, 0.2, 30))
SERIES_P = np.cumsum(RNG.normal(scale=0.05, size=(30, 3)), axis=0)
SERIES_Y = np.cumsum(RNG.normal(scale=0.02, size=30))

#: (name, constructor arguments, keyword arguments), built by both modules.
CASES = [
    ("MinimumSnap", (WAYPOINTS,), {}),
    ("MinimumSnap", (WAYPOINTS[:, :3],), {"times": [0.0, 1.0, 2.5, 3.0, 5.0, 5.7]}),
    ("MinimumSnap", (WAYPOINTS[[0, 2]],), {"speed": 2.0, "yaw_speed": 0.5}),
    ("Circle", (1.5, 4.0), {"center": (1.0, -2.0, -3.0), "phase": 0.7, "yaw": 0.4, "duration": 6.0}),
    ("Lissajous", (), dict(EIGHT, duration=5.0)),
    ("Lissajous", ((1.0, 2.0, 0.5), 6.0), {"ratio": (3.0, 2.0, 1.0), "phase": (0.1, 0.2, 0.3), "yaw": -1.0}),
    ("Hover", ((1.0, 2.0, -3.0),), {"yaw": 0.3}),
    ("Series", (SERIES_T, SERIES_P), {"yaw": SERIES_Y}),
    ("Series", (SERIES_T[:4], SERIES_P[:4]), {}),
]
IDS = ["snap", "snap-times", "snap-two", "circle", "eight", "lissajous", "hover", "series", "series-four"]


def pair(case):
    name, args, kw = case
    return getattr(tr, name)(*args, **kw), getattr(rtr, name)(*args, **kw)


def times_for(ref):
    t0 = ref.t_start if np.isfinite(ref.t_start) else 0.0
    t1 = ref.t_end if np.isfinite(ref.t_end) else t0 + 7.0
    inner = np.linspace(t0, t1, 97)
    knots = getattr(ref, "times", getattr(ref, "t", np.array([])))
    return np.concatenate([inner, np.asarray(knots), [t0 - 1.0, t1 + 0.5, t1 + 1e6]])


def close(got, want, rtol=1e-12, what=""):
    """Agreement relative to the largest magnitude of the quantity over the times compared (exact
    for quantities that are 0)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    scale = np.max(np.abs(want), initial=0.0)
    err = np.max(np.abs(got - want), initial=0.0)
    assert err <= rtol * scale or err == 0.0, (what, err, scale)
    return err / scale if scale else 0.0


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_evaluate_matches_the_reference(case):
    ours, theirs = pair(case)
    assert (ours.t_start, ours.t_end) == (theirs.t_start, theirs.t_end)
    t = times_for(theirs)
    a, b = ours.evaluate(t), theirs.evaluate(t)
    assert type(a).__name__ == "FlatOutput" and a._fields == b._fields
    for f in a._fields:
        close(getattr(a, f), getattr(b, f), what=f)


@pytest.mark.parametrize("shape", [(), (1,), (5,), (2, 3), (2, 1, 4)])
def test_evaluate_keeps_the_shape_of_t(shape):
    ours, theirs = pair(CASES[0])
    t = np.random.default_rng(2).uniform(-1, ours.t_end + 1, shape)
    a, b = ours.evaluate(t), theirs.evaluate(t)
    for f in a._fields:
        assert getattr(a, f).shape == getattr(b, f).shape
        close(getattr(a, f), getattr(b, f), what=f)
    s = ours.evaluate(1.5)
    assert s.pos.shape == (3,) and s.yaw.shape == ()


def test_attributes_match_the_reference():
    for case in CASES[:3]:
        ours, theirs = pair(case)
        for f in ("waypoints", "times", "durations"):
            np.testing.assert_array_equal(getattr(ours, f), getattr(theirs, f))
        close(ours.coefficients, theirs.coefficients, what="coefficients")
    c, rc = pair(CASES[3])
    for f in ("radius", "period", "center", "phase", "yaw"):
        np.testing.assert_array_equal(getattr(c, f), getattr(rc, f))
    s, rs = pair(CASES[7])
    for f in ("t", "positions", "yaw"):
        np.testing.assert_array_equal(getattr(s, f), getattr(rs, f))


def ff_reference(theirs, t, p, drag):
    o = theirs.evaluate(t)
    return rfl.flat_to_state(*o, p, drag=drag)


@pytest.mark.parametrize("preset", ["f450", "crazyflie"])
@pytest.mark.parametrize("effects", [False, True])
@pytest.mark.parametrize("case", [CASES[0], CASES[1], CASES[3], CASES[4], CASES[6], CASES[7]],
                         ids=["snap", "snap-times", "circle", "eight", "hover", "series"])
def test_feedforward_matches_the_reference(case, preset, effects):
    p = qr.QuadParams.preset(preset, effects=effects)
    ours, theirs = pair(case)
    t = times_for(theirs).reshape(-1)
    a = ours.feedforward(t, p)
    b = ff_reference(theirs, t, p, p.drag if effects else None)
    assert a._fields == b._fields
    for f in a._fields:
        close(getattr(a, f), getattr(b, f), what=f)
    if effects:  # drag=False is the rigid body
        c = ours.feedforward(t, p, drag=False)
        d = ff_reference(theirs, t, p, None)
        close(c.wrench, d.wrench, what="wrench")


def test_feedforward_shapes_and_hover_balance():
    p = qr.QuadParams.preset("f450")
    h = tr.Hover((0.0, 0.0, -1.0))
    f = h.feedforward(np.zeros((2, 3)), p)
    assert f.state.shape == (2, 3, 12) and f.wrench.shape == (2, 3, 4)
    assert f.rotation.shape == (2, 3, 3, 3) and f.angular_acceleration.shape == (2, 3, 3)
    np.testing.assert_allclose(f.wrench[..., 0], p.mass * p.g, rtol=1e-15)
    np.testing.assert_array_equal(f.wrench[..., 1:], 0.0)
    one = tr.Lissajous(**EIGHT).feedforward(1.0, p)
    assert one.state.shape == (12,) and one.rotation.shape == (3, 3)


def test_angular_damping_adds_its_torque():
    p = qr.QuadParams.preset("f450", angular_drag=(1e-3, 2e-3, 3e-3))
    e = tr.Lissajous(**EIGHT)
    t = np.linspace(0, 5, 11)
    a, b = e.feedforward(t, p), e.feedforward(t, p, drag=False)
    w = a.state[:, 9:]
    close(a.wrench[:, 1:] - b.wrench[:, 1:], np.array(p.angular_drag) * w, rtol=1e-10)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-10, 10)] * 3), min_size=2, max_size=6),
       st.floats(0.3, 3.0), st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=8))
def test_minimum_snap_agrees_on_random_waypoints(points, speed, t):
    w = np.array(points)
    try:
        theirs = rtr.MinimumSnap(w, speed=speed)
    except ValueError as e:
        with pytest.raises(ValueError, match="^waypoints: "):
            tr.MinimumSnap(w, speed=speed)
        assert "coincide" in str(e)
        return
    ours = tr.MinimumSnap(w, speed=speed)
    tt = np.concatenate([np.array(t) % (theirs.t_end + 2) - 1, theirs.times, np.linspace(0.0, theirs.t_end, 50)])
    a, b = ours.evaluate(tt), theirs.evaluate(tt)
    for f in a._fields:
        close(getattr(a, f), getattr(b, f), rtol=1e-10, what=f)


@pytest.mark.parametrize("make, message", [
    (lambda: tr.MinimumSnap([[0.0, 0.0, 0.0]]), "^waypoints: need at least two"),
    (lambda: tr.MinimumSnap(np.zeros((3, 5))), "^waypoints: must have shape"),
    (lambda: tr.MinimumSnap([[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]]), "^waypoints: must be finite"),
    (lambda: tr.MinimumSnap(WAYPOINTS, times=[0.0, 1.0, 1.0, 2.0, 3.0, 4.0]), "^times: must be strictly increasing"),
    (lambda: tr.MinimumSnap(WAYPOINTS, times=[0.0, 1.0]), "^times: must have shape"),
    (lambda: tr.MinimumSnap(WAYPOINTS, speed=0.0), "^speed: "),
    (lambda: tr.MinimumSnap(WAYPOINTS, speed=(1.0, 2.0)), "^speed: must have shape"),
    (lambda: tr.MinimumSnap(WAYPOINTS, yaw_speed=np.inf), "^yaw_speed: "),
    (lambda: tr.MinimumSnap([[1.0, 2.0, 3.0]] * 2), "^waypoints: waypoints 0 and 1 coincide"),
    (lambda: tr.MinimumSnap([[0.0, 0.0, 0.0], [0.0, 0.0, 1.4e-128]]), "^waypoints: waypoints 0 and 1 coincide"),
    (lambda: tr.Circle(-1.0, 2.0), "^radius: "),
    (lambda: tr.Circle(1.0, 2.0, center=(0.0, 0.0)), "^center: must have shape"),
    (lambda: tr.Circle(1.0, 2.0, duration=-1.0), "^duration: "),
    (lambda: tr.Lissajous((1.0, 1.0, 0.0), 2.0, ratio=(1.0, -2.0, 0.0)), "^ratio: "),
    (lambda: tr.Lissajous((1.0, 1.0, 0.0), np.nan), "^period: "),
    (lambda: tr.Hover((0.0, 0.0, np.nan)), "^point: "),
    (lambda: tr.Series([0.0], [[0.0, 0.0, 0.0]]), "^t: need at least three"),
    (lambda: tr.Series([0.0, 1.0], np.zeros((2, 3))), "^t: need at least three"),
    (lambda: tr.Series([0.0, 1.0, 0.5], np.zeros((3, 3))), "^t: must be strictly increasing"),
    (lambda: tr.Series([0.0, 1.0], np.zeros((3, 3))), "^positions: must have shape"),
    (lambda: tr.Series([0.0, 1.0], np.zeros((2, 3)), yaw=[0.0]), "^yaw: must have shape"),
    (lambda: tr.Hover((0.0, 0.0, 0.0)).evaluate([0.0, np.nan]), "^t: "),
    (lambda: tr.Hover((0.0, 0.0, 0.0)).feedforward(0.0, qr.QuadParams.preset("f450"), drag=1), None),
])
def test_bad_arguments_name_themselves(make, message):
    if message is None:
        with pytest.raises(TypeError, match="^drag: "):
            make()
        return
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize("make, name", [
    (lambda: tr.MinimumSnap("abc"), "waypoints"),
    (lambda: tr.Circle(1.0, "2"), "period"),
    (lambda: tr.Lissajous([1j, 0, 0], 1.0), "amplitude"),
    (lambda: tr.Hover((0.0, 0.0, 0.0)).evaluate(None), "t"),
])
def test_wrong_types_are_type_errors(make, name):
    with pytest.raises(TypeError, match=f"^{name}: "):
        make()


def test_singular_feedforward_names_acc():
    # a vertical drop in free fall: 9.81 m/s^2 down for a Series sampled on a parabola
    t = np.linspace(0.0, 1.0, 11)
    fall = tr.Series(t, np.stack([0 * t, 0 * t, 0.5 * 9.81 * t ** 2], -1))
    with pytest.raises(ValueError, match="^acc: at sample"):
        fall.feedforward(np.linspace(0.3, 0.7, 5), qr.QuadParams.preset("f450"))


def test_inputs_are_not_modified_nor_kept():
    w = WAYPOINTS.copy()
    times = np.array([0.0, 1.0, 2.5, 3.0, 5.0, 5.7])
    m = tr.MinimumSnap(w, times=times)
    t = np.linspace(0, 6, 13)
    keep = (w.copy(), times.copy(), t.copy())
    m.evaluate(t)
    m.feedforward(t, qr.QuadParams.preset("f450"))
    for a, b in zip((w, times, t), keep):
        np.testing.assert_array_equal(a, b)
    w[0, 0] = 99.0  # the reference keeps its own copy
    assert m.waypoints[0, 0] == 0.0 and not np.shares_memory(m.times, times)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_pickle_and_repr(case):
    ours, _ = pair(case)
    back = pickle.loads(pickle.dumps(ours))
    t = times_for(ours)
    for f, g in zip(ours.evaluate(t), back.evaluate(t)):
        np.testing.assert_array_equal(f, g)
    assert repr(ours).startswith(type(ours).__name__ + "(")
    assert type(eval(repr(ours), {**vars(tr), "inf": np.inf, "nan": np.nan})) is type(ours)


def test_exported():
    assert qr.trajectory is tr
    for name in ("MinimumSnap", "Circle", "Lissajous", "Hover", "Series"):
        assert getattr(qr, name) is getattr(tr, name)
