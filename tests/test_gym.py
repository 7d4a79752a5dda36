"""The Gymnasium environments: gymnasium's checker, seeding, the vector env against single envs,
terminations, truncation, action scales, the reward formula and argument errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import quadrs as qr

gym = pytest.importorskip("gymnasium")
import quadrs.gym as qg  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

CF = qr.QuadParams.preset("crazyflie")


def _bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_import_quadrs_does_not_import_gymnasium_and_a_missing_gymnasium_names_the_extra() -> None:
    code = "import sys, quadrs; assert 'gymnasium' not in sys.modules, 'imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
    code = ("import sys; sys.modules['gymnasium'] = None\n"
            "try:\n    import quadrs.gym\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert "quadrs[gym]" in out and "gymnasium >= 1.0" in out


@pytest.mark.parametrize("env_id", sorted(qg.ENV_IDS))
@pytest.mark.parametrize("kwargs", [{}, {"actions": "wrench"}, {"normalize_obs": True}])
def test_check_env_passes_on_every_env(env_id: str, kwargs: dict) -> None:
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped)  # pytest turns its warnings into errors
    env.close()


def test_the_ids_make_single_and_vector_envs() -> None:
    env = gym.make("quadrs/Waypoints-v0")
    assert isinstance(env.unwrapped, qg.QuadrotorEnv) and env.unwrapped.cfg.task == "waypoints"
    envs = gym.make_vec("quadrs/Hover-v0", num_envs=7, actions="wrench")
    assert isinstance(envs, qg.QuadrotorVectorEnv) and envs.num_envs == 7 and envs.cfg.actions == "wrench"
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (7, 12) and obs.dtype == np.float32 and obs in envs.observation_space
    qg._register()  # registering twice is harmless
    assert gym.spec("quadrs/Hover-v0").vector_entry_point == "quadrs.gym:QuadrotorVectorEnv"


def _rollout(env, seed, actions, resets=2):
    """Observations and rewards of ``resets`` episodes (the first seeded) under ``actions``."""
    out = []
    for e in range(resets):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        out.append(obs)
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            out += [obs, np.float64(r)]
            if term or trunc:
                break
    return out


def test_episodes_are_reproducible_by_seed() -> None:
    acts = np.random.default_rng(0).uniform(-1, 1, size=(40, 4)).astype(np.float32)
    env = qg.QuadrotorEnv()
    a = _rollout(env, 5, acts)
    b = _rollout(qg.QuadrotorEnv(), 5, acts)
    assert all(_bits(x, y) for x, y in zip(a, b))
    c = _rollout(env, 6, acts)
    assert not _bits(a[0], c[0])
    # episode 1 of seed 5 is not episode 0 again, and a seeded reset starts over
    first, _ = env.reset(seed=5)
    second, _ = env.reset()
    assert _bits(first, a[0]) and not _bits(first, second)
    # np_random follows gymnasium's seeding
    env.reset(seed=5)
    want = np.random.Generator(np.random.PCG64(np.random.SeedSequence(5))).integers(1 << 30)
    assert env.np_random.integers(1 << 30) == want
    # another vehicle index, another stream
    other, _ = qg.QuadrotorEnv(vehicle=1).reset(seed=5)
    assert not _bits(other, first)


@pytest.mark.parametrize("task", ["hover", "waypoints"])
@pytest.mark.parametrize("actions", ["rotor", "wrench"])
def test_the_vector_env_flies_the_trajectories_of_single_envs(task: str, actions: str) -> None:
    n, steps = 6, 120
    kw = dict(task=task, actions=actions, max_episode_steps=25, waypoints=[(0.2, 0, -1), (0, 0, -1)]
              if task == "waypoints" else None, waypoint_radius=0.3)
    rng = np.random.default_rng(1)
    scale = np.array([0.2, 0.6, 0.6, 0.6]) if actions == "wrench" else 0.3
    vec = qg.QuadrotorVectorEnv(n, **kw)
    hover = vec.cfg.a_hover
    acts = (hover + scale * rng.uniform(-1, 1, size=(steps, n, 4))).astype(np.float32)
    singles = [qg.QuadrotorEnv(vehicle=i, **kw) for i in range(n)]
    obs, _ = vec.reset(seed=11)
    got = [obs]
    want = [np.stack([e.reset(seed=11)[0] for e in singles])]
    done = np.zeros(n, bool)
    ends = 0
    for k in range(steps):
        obs, r, term, trunc, _ = vec.step(acts[k])
        got += [obs, r, term, trunc]
        rows = []
        for i, e in enumerate(singles):
            if done[i]:  # next-step autoreset: the action is ignored, the next episode starts
                rows.append((e.reset()[0], 0.0, False, False))
            else:
                rows.append(e.step(acts[k, i])[:4])
        o, rr, tt, tr = (np.array(c) for c in zip(*rows))
        want += [o, rr.astype(np.float64), tt, tr]
        done = tt | tr
        ends += done.sum()
    assert ends >= n  # episodes did end (and restart) along the way
    for g, w in zip(got, want):
        assert _bits(g, w)


def test_a_vehicle_leaving_the_envelope_terminates_with_the_crash_penalty() -> None:
    env = qg.QuadrotorEnv(envelope=qr.Envelope(max_tilt=0.4, max_position=3.0), spread=qg.Spread(0, 0, 0, 0),
                          actions="wrench", reward=qg.Reward(crash=50.0))
    env.reset(seed=0)
    roll = env.cfg.a_hover.copy()
    roll[1] = 1.0  # the largest roll torque
    for k in range(200):  # noqa: B007 (k is checked after the loop)
        obs, r, term, trunc, info = env.step(roll)
        if term:
            break
    assert term and not trunc and info["status"] == "diverged" and k > 0
    assert abs(env.state[6]) > 0.4 and obs[6] == np.float32(env.state[6])
    assert r < -50.0 + 1.0
    # drifting out of the position box
    env = qg.QuadrotorEnv(envelope=qr.Envelope(max_position=1.5), spread=qg.Spread(0, 0, 0, 0))
    env.reset(seed=0)
    for _ in range(500):
        *_, term, trunc, info = env.step(np.full(4, -1.0))  # rotors off: falls
        if term:
            break
    assert term and info["status"] == "diverged" and env.state[2] > 1.5


def test_episodes_are_truncated_at_max_episode_steps() -> None:
    env = qg.QuadrotorEnv(max_episode_steps=7)
    env.reset(seed=3)
    flags = [env.step(env.cfg.a_hover)[2:4] for _ in range(7)]
    assert flags == [(False, False)] * 6 + [(False, True)]
    vec = qg.QuadrotorVectorEnv(3, max_episode_steps=7)
    vec.reset(seed=3)
    for k in range(7):
        *_, term, trunc, _ = vec.step(np.tile(vec.cfg.a_hover, (3, 1)))
        assert not term.any() and trunc.all() == (k == 6)
    obs, r, term, trunc, _ = vec.step(np.zeros((3, 4)))  # the autoreset step
    assert not (term.any() or trunc.any()) and np.all(r == 0)
    single = qg.QuadrotorEnv(max_episode_steps=7)
    single.reset(seed=3)
    assert _bits(obs[0], single.reset()[0])  # vehicle 0's episode 1


def test_action_scales_come_from_the_mixer_and_the_rotor_limit() -> None:
    f_max = CF.max_rotor_force
    env = qg.QuadrotorEnv(params=CF)
    a = np.random.default_rng(2).uniform(-1, 1, size=(10, 4))
    assert np.allclose(env.input_to_action(env.action_to_input(a)), a, rtol=0, atol=1e-15)
    assert np.allclose(env.action_to_input([-1, 0, 1, 1]), [0, f_max / 2, f_max, f_max])
    assert np.allclose(env.action_to_input(env.cfg.a_hover), CF.hover_force)
    assert np.allclose(env.action_to_input([2.0, -3.0, 0, 0]), [f_max, 0, f_max / 2, f_max / 2])  # clipped
    w = qg.QuadrotorEnv(params=CF, actions="wrench")
    M = CF.mixer()
    hi = w.action_to_input(np.ones(4))
    assert np.allclose(hi, [4 * f_max, CF.arm * f_max, CF.arm * f_max, 2 * CF.yaw_coeff * f_max])
    assert np.allclose(w.action_to_input(-np.ones(4)), [0, -hi[1], -hi[2], -hi[3]])
    assert np.allclose(w.action_to_input(w.cfg.a_hover), [CF.weight, 0, 0, 0])
    assert np.allclose(w.input_to_action(w.action_to_input(a)), a, rtol=0, atol=1e-15)
    # a wrench flies as the rotor forces M⁻¹ U through the stepper
    w.reset(seed=4)
    x0 = w.state
    act = np.array([0.1, 0.05, -0.02, 0.01])
    w.step(act)
    s = qr.Stepper(qr.NonlinearQuad(CF), x0[None, :], dt=w.cfg.dt)
    s.step((w.action_to_input(act) @ np.linalg.inv(M).T)[None, :])
    assert np.allclose(w.state, s.x[0], rtol=0, atol=1e-14)


def test_the_reward_on_a_hand_computed_case() -> None:
    rw = qg.Reward(alive=2.0, position=0.5, velocity=0.0, attitude=0.0, rate=0.0, action=3.0, crash=0.0)
    env = qg.QuadrotorEnv(params=CF, target=(1.0, 2.0, -1.0), spread=qg.Spread(0, 0, 0, 0), reward=rw)
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs, [-1, -2, 0] + [0] * 9)  # the state error, at the start (0, 0, -1), level, at rest
    # hovering one step keeps the vehicle at rest: r = 2 − 0.5 (1² + 2²) − 3·0 = −0.5
    _, r, *_ = env.step(env.cfg.a_hover)
    assert r == pytest.approx(-0.5, abs=1e-9)
    # every term, on the state after one step, as the docstring writes it
    env = qg.QuadrotorEnv(params=CF, target=(1.0, 2.0, -1.0), reward=qg.Reward())
    env.reset(seed=1)
    a = env.cfg.a_hover + np.array([0.1, -0.05, 0.0, 0.02])
    _, r, *_ = env.step(a)
    e = env.state - np.r_[1.0, 2.0, -1.0, np.zeros(9)]
    w = qg.Reward()
    want = (w.alive - w.position * e[:3] @ e[:3] - w.velocity * e[3:6] @ e[3:6] - w.attitude * e[6:9] @ e[6:9]
            - w.rate * e[9:] @ e[9:] - w.action * np.sum((a - env.cfg.a_hover) ** 2))
    assert r == pytest.approx(want, rel=1e-12)


def test_waypoints_are_visited_in_order_and_the_last_ends_the_episode() -> None:
    wps = np.array([(0.0, 0.0, -1.0), (0.0, 0.0, -1.05)])
    rw = qg.Reward(waypoint=7.0)
    env = qg.QuadrotorEnv("waypoints", waypoints=wps, waypoint_radius=0.1, spread=qg.Spread(0, 0, 0, 0), reward=rw)
    obs, info = env.reset(seed=0)
    assert info["waypoint"] == 0 and np.allclose(obs[:3], 0)
    obs, r, term, _, info = env.step(env.cfg.a_hover)  # at the first waypoint already
    assert info["waypoint"] == 1 and not term and r > 7.0 - 1e-6 and np.allclose(obs[:3], [0, 0, 0.05])
    obs, r, term, _, info = env.step(env.cfg.a_hover)
    assert term and info["is_success"] and r > 7.0


@pytest.mark.parametrize("kwargs, exc, arg", [
    (dict(dt=-1), ValueError, "dt"),
    (dict(dt="0.01"), TypeError, "dt"),
    (dict(task="loop"), ValueError, "task"),
    (dict(actions="thrust"), ValueError, "actions"),
    (dict(max_episode_steps=0), ValueError, "max_episode_steps"),
    (dict(max_episode_steps=1.5), TypeError, "max_episode_steps"),
    (dict(normalize_obs=1), TypeError, "normalize_obs"),
    (dict(params=qr.QuadParams.preset("f450")), ValueError, "params"),
    (dict(params=qr.QuadParams.preset("crazyflie", effects=True)), ValueError, "params"),
    (dict(params={"mass": 1}), TypeError, "params"),
    (dict(target=(0, 0)), ValueError, "target"),
    (dict(target=(0, 0, -20)), ValueError, "target"),
    (dict(start=(9.8, 0, 0)), ValueError, "start"),
    (dict(waypoints=[(0, 0, -1)]), ValueError, "waypoints"),
    (dict(task="waypoints", target=(0, 0, -1)), ValueError, "target"),
    (dict(task="waypoints", waypoints=np.zeros((0, 3))), ValueError, "waypoints"),
    (dict(task="waypoints", waypoints=[(0, 0, np.nan)]), ValueError, "waypoints"),
    (dict(waypoint_radius=0), ValueError, "waypoint_radius"),
    (dict(envelope=(1.0, 2.0)), TypeError, "envelope"),
    (dict(spread=qg.Spread(attitude=2.0)), ValueError, "spread"),
    (dict(reward={"alive": 1}), TypeError, "reward"),
    (dict(vehicle=-1), ValueError, "vehicle"),
    (dict(render_mode="human"), ValueError, "render_mode"),
])
def test_bad_arguments_name_the_argument(kwargs: dict, exc: type, arg: str) -> None:
    with pytest.raises(exc) as e:
        qg.QuadrotorEnv(**kwargs)
    assert str(e.value).startswith(f"{arg}: ")
    if "vehicle" not in kwargs:
        with pytest.raises(exc) as e:
            qg.QuadrotorVectorEnv(2, **kwargs)
        assert str(e.value).startswith(f"{arg}: ")


def test_bad_weights_seeds_and_actions_name_the_argument() -> None:
    with pytest.raises(ValueError, match="^crash: "):
        qg.Reward(crash=-1)
    with pytest.raises(TypeError, match="^rate: "):
        qg.Spread(rate=True)
    with pytest.raises(ValueError, match="^num_envs: "):
        qg.QuadrotorVectorEnv(0)
    env, vec = qg.QuadrotorEnv(), qg.QuadrotorVectorEnv(3)
    with pytest.raises(ValueError, match="^seed: "):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="^seed: "):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"^seed\[1\]: "):
        vec.reset(seed=[1, 2.5, 3])
    env.reset(seed=0)
    vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="^action: "):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="^action: "):
        env.step([0, 0, np.nan, 0])
    with pytest.raises(ValueError, match="^actions: "):
        vec.step(np.zeros((2, 4)))


def test_the_callers_arrays_are_never_modified_nor_shared() -> None:
    target, wps = np.array([0.5, 0.0, -1.0]), np.array([(0.5, 0, -1.0), (0, 0, -1.0)])
    kept = target.copy(), wps.copy()
    env = qg.QuadrotorEnv(target=target)
    wenv = qg.QuadrotorVectorEnv(4, "waypoints", waypoints=wps)
    target[0], wps[0, 0] = 9.0, 9.0  # changing them afterwards changes nothing either
    assert env.cfg.targets[0, 0] == 0.5 and wenv.cfg.targets[0, 0] == 0.5
    target[0], wps[0, 0] = kept[0][0], kept[1][0, 0]
    obs0, _ = env.reset(seed=0)
    a = np.array([2.0, -2.0, 0.3, 0.1], dtype=np.float32)  # outside the box: clipped, not written back
    a_kept = a.copy()
    obs1, *_ = env.step(a)
    assert _bits(a, a_kept) and not np.shares_memory(obs0, obs1)
    A = np.random.default_rng(0).uniform(-2, 2, size=(4, 4))
    A_kept = A.copy()
    o0, _ = wenv.reset(seed=0)
    o1, *_ = wenv.step(A)
    assert _bits(A, A_kept) and not np.shares_memory(o0, o1)
    assert _bits(target, kept[0]) and _bits(wps, kept[1])
    s = wenv.states
    s[:] = 0.0
    assert not np.allclose(wenv.states, 0.0)


@pytest.mark.slow
def test_the_example_flies_the_lqr_through_the_env(tmp_path) -> None:
    import pathlib

    script = pathlib.Path(__file__).parent.parent / "examples" / "gym_hover.py"
    out = tmp_path / "fig.png"
    res = subprocess.run([sys.executable, str(script), str(out)], check=True, capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.stat().st_size > 10_000 and "0 crashed" in res.stdout
