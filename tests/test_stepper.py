"""The stepper: one step per call, the same bits as the batch calls, states updated in place."""

from __future__ import annotations

import numpy as np
import pytest
import quadrs as qr

F450 = qr.QuadParams.preset("f450")
CF = qr.QuadParams.preset("crazyflie")


def _bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("method", ["zoh", "rk4"])
def test_linear_steps_give_the_bits_of_simulate(method: str) -> None:
    s6 = qr.model_6dof(F450)
    rng = np.random.default_rng(1)
    u = rng.normal(scale=1e-2, size=(50, 4))
    X0 = rng.normal(size=(9, 12))
    s = qr.Stepper(s6, X0, dt=0.01, method=method)
    x = s.x
    for k in range(50):
        out = s.step(u[k])
        assert out is x  # the same array, updated in place
    want = s6.propagate(u, X0, dt=0.01, method=method)
    assert _bits(x, want)
    assert s.steps == 50 and s.t == pytest.approx(0.5)


def test_discrete_system_per_vehicle_inputs_and_one_vehicle() -> None:
    d = qr.model_3dof(F450).discretize(0.005)
    rng = np.random.default_rng(2)
    U = rng.normal(scale=1e-2, size=(4, 30, 4))
    X0 = rng.normal(size=(4, 6))
    s = qr.Stepper(d, X0)
    for k in range(30):
        s.step(np.ascontiguousarray(U[:, k]))
    assert _bits(s.x, d.propagate(U, X0))
    one = qr.Stepper(d, X0[0])
    assert one.x.shape == (6,)
    for k in range(30):
        one.step(U[0, k])
    assert _bits(one.x, d.simulate(U[0], x0=X0[0]).x[-1])
    assert one.status == "ok" and one.status_step == -1


def test_nonlinear_steps_give_the_bits_of_propagate() -> None:
    rng = np.random.default_rng(3)
    X0 = rng.normal(scale=0.2, size=(21, 12))
    F = CF.hover_force * (1 + rng.normal(scale=0.6, size=(40, 4)))  # some clipped
    nl = qr.NonlinearQuad(CF)
    s = qr.Stepper(nl, X0, dt=2e-3)
    for k in range(40):
        s.step(F[k])
    xf, status, step, sat = nl.propagate(F, X0, dt=2e-3, return_status=True)
    assert _bits(s.x, xf)
    assert list(s.status) == list(status) and list(s.saturated_steps) == list(sat)
    assert sat.sum() > 0


def test_a_fleet_of_vehicles_and_a_large_fleet_in_parallel() -> None:
    rng = np.random.default_rng(4)
    n = 1500  # above the size that steps on the pool
    X0 = rng.normal(scale=0.1, size=(n, 12))
    masses = F450.mass * (1 + 0.1 * rng.uniform(-1, 1, n))
    s = qr.Stepper(qr.NonlinearQuad(F450), X0, dt=2e-3, params={"mass": masses}, threads=2)
    F = np.full((n, 4), F450.hover_force)
    for _ in range(5):
        s.step(F)
    one = qr.Stepper(qr.NonlinearQuad(F450.replace(mass=float(masses[7]))), X0[7], dt=2e-3)
    for _ in range(5):
        one.step(F[7])
    assert _bits(s.x[7], one.x)


def test_a_failed_vehicle_is_frozen_until_reset() -> None:
    X0 = np.zeros((3, 12))
    X0[1, 7] = np.pi / 2 - 1e-9  # at the singularity
    s = qr.Stepper(qr.NonlinearQuad(F450), X0, dt=1e-3)
    s.step(np.full(4, F450.hover_force))
    s.step(np.full(4, F450.hover_force))
    assert list(s.status) == ["ok", "singular", "ok"]
    assert list(s.status_step) == [-1, 0, -1]
    assert _bits(s.x[1], X0[1])
    s.reset()
    assert s.steps == 0 and list(s.status) == ["ok"] * 3 and not s.x.any()


@pytest.mark.parametrize("make, exc, match", [
    (lambda: qr.Stepper("plant"), TypeError, r"^plant: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), np.zeros(5), dt=0.01), ValueError, r"^x0: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), np.zeros((0, 12)), dt=0.01), ValueError, r"^x0: "),
    (lambda: qr.Stepper(qr.model_6dof(F450)), ValueError, r"^dt: "),
    (lambda: qr.Stepper(qr.NonlinearQuad(F450)), ValueError, r"^dt: "),
    (lambda: qr.Stepper(qr.NonlinearQuad(F450), dt=-1.0), ValueError, r"^dt: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), dt=0.01, method="euler"), ValueError, r"^method: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), dt=0.01).step(np.zeros(3)), ValueError, r"^u: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), dt=0.01).step([np.nan] * 4), ValueError, r"^u: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), dt=0.01).step("1"), TypeError, r"^u: "),
    (lambda: qr.Stepper(qr.model_6dof(F450), dt=0.01, params=F450), ValueError, r"^params: "),
    (lambda: qr.Stepper(qr.NonlinearQuad(F450), np.zeros((2, 12)), dt=1e-3, params=[F450]), ValueError,
     r"^params: "),
])
def test_bad_inputs_name_the_argument(make, exc, match) -> None:
    with pytest.raises(exc, match=match):
        make()


def test_the_callers_arrays_are_not_kept() -> None:
    X0 = np.zeros((2, 12))
    s = qr.Stepper(qr.NonlinearQuad(F450), X0, dt=1e-3)
    s.step(np.full(4, F450.hover_force * 1.1))
    assert not X0.any() and X0.flags.writeable


def test_inputs_that_alias_the_states_or_a_read_only_state_array_do_not_panic() -> None:
    d = qr.StateSpace(np.eye(2) * 0.5, np.eye(2), dt=0.1)  # m == n: the states can be the input
    s = qr.Stepper(d, np.ones((3, 2)))
    want = 0.5 * np.ones((3, 2)) + np.ones((3, 2))
    assert np.array_equal(s.step(s.x), want)
    nl = qr.Stepper(qr.NonlinearQuad(F450), np.zeros((2, 12)), dt=1e-3)
    nl.step(nl.x[0, :4] + F450.hover_force)  # a view of the states as the input
    s.x.flags.writeable = False
    with pytest.raises(ValueError, match=r"^x: "):
        s.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"^x: "):
        s.reset()


def test_per_vehicle_inputs_must_have_the_fleets_shape() -> None:
    s = qr.Stepper(qr.StateSpace(np.eye(2), np.ones((2, 3)), dt=0.1), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"^u: "):
        s.step(np.zeros((2, 3)))  # 6 values, but not (3 vehicles, 3 inputs)
    s.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"^x0: "):
        s.reset(np.zeros((2, 2)))


def test_a_vehicle_leaving_the_envelope_stops_there_as_in_a_closed_loop() -> None:
    nl = qr.NonlinearQuad(CF)
    X0 = np.zeros((3, 12))
    X0[1, 9] = 3.0  # rolling at 3 rad/s: leaves |phi| <= 0.5 after about 0.17 s
    X0[2, 0] = 1.95  # drifts out of |x| <= 2 at 1 m/s
    X0[2, 3] = 1.0
    env = qr.Envelope(max_tilt=0.5, max_position=2.0)
    bounded = qr.Stepper(nl, X0, dt=0.01, envelope=env)
    free = qr.Stepper(nl, X0, dt=0.01)
    F = np.full(4, CF.hover_force)
    seen = []
    for _ in range(30):
        bounded.step(F)
        seen.append(free.step(F).copy())
    assert list(bounded.status) == ["ok", "diverged", "diverged"]
    s1, s2 = bounded.status_step[1], bounded.status_step[2]
    assert abs(seen[s1 - 1][1, 6]) > 0.5 >= abs(seen[s1 - 2][1, 6])  # x[k] is outside, x[k - 1] was not
    assert _bits(bounded.x[1], seen[s1 - 1][1]) and _bits(bounded.x[2], seen[s2 - 1][2])  # frozen where it left
    assert _bits(bounded.x[0], free.x[0])
    with pytest.raises(ValueError, match="^envelope: "):
        qr.Stepper(qr.model_6dof(CF), np.zeros(12), dt=0.01, envelope=env)
    with pytest.raises(TypeError, match="^envelope: "):
        qr.Stepper(nl, X0, dt=0.01, envelope=(0.5, 2.0))


def test_resetting_some_vehicles_leaves_the_others_flying() -> None:
    nl = qr.NonlinearQuad(CF)
    X0 = np.zeros((4, 12))
    X0[2, 9] = 50.0
    s = qr.Stepper(nl, X0, dt=0.01, envelope=qr.Envelope(max_tilt=0.5))
    F = np.full(4, CF.hover_force)
    for _ in range(5):
        s.step(F)
    assert s.status[2] == "diverged"
    before = s.x.copy()
    new = np.full((2, 12), 0.01)
    s.reset(new, runs=[2, 3])
    assert list(s.status) == ["ok"] * 4 and s.steps == 5
    assert _bits(s.x[[0, 1]], before[[0, 1]]) and _bits(s.x[[2, 3]], new)
    s.reset(np.zeros(12), runs=np.array([1]))
    assert _bits(s.x[1], np.zeros(12))
    for bad, exc in (([4], ValueError), ([-1], ValueError), ([[0]], TypeError), ([0.5], TypeError)):
        with pytest.raises(exc, match="^runs: "):
            s.reset(np.zeros(12), runs=bad)
    with pytest.raises(ValueError, match="^x0: "):
        s.reset(np.zeros((3, 12)), runs=[0, 1])


def test_episode_uniforms_come_from_each_vehicles_own_stream() -> None:
    from quadrs import _core

    u = lambda s, r, e, n=5: _core.episode_uniforms(np.array(s, np.uint64), np.array(r, np.uint64),  # noqa: E731
                                                    np.array(e, np.uint64), n)
    a = u([7, 7, 7], [0, 1, 1], [0, 0, 3])
    assert a.shape == (3, 5) and np.all((a >= 0) & (a < 1))
    assert _bits(a[2], u([7], [1], [3])[0])  # a row depends on (seed, run, episode) only
    assert _bits(a[1, :3], u([7], [1], [0], 3)[0])  # a prefix of the same stream
    assert len({row.tobytes() for row in np.vstack([a, u([8], [0], [0])])}) == 4
    with pytest.raises(ValueError, match="^count: "):
        u([1], [0], [0], 0)
    with pytest.raises(ValueError, match="^episode: "):
        u([1], [0], [2**63])
