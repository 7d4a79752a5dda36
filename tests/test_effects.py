"""Vehicle effects (motor lag, drag, angular damping) and wind in the Rust core: exact motor
response, agreement with the NumPy reference, Dryden statistics, the hover balance in a
constant wind, the Jacobian, and bad inputs."""

import numpy as np
import pytest
import quadrs as qr
from quadrs import reference as ref
from quadrs.reference import effects as rfx
from scipy.linalg import solve_continuous_are
from scipy.signal import welch

F450 = qr.QuadParams.preset("f450")
ALL = dict(motor_tau=0.02, drag=(0.25, 0.3, 0.35), drag_quadratic=0.01, angular_drag=(1e-3, 2e-3, 3e-3))


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def lqr12(p):
    sys = qr.linearize(p.replace(**{k: (0.0 if k in ("motor_tau", "drag_quadratic") else (0.0, 0.0, 0.0))
                                     for k in ALL}), inputs="wrench")
    Q = np.diag([10, 10, 10, 1, 1, 1, 5, 5, 5, 1, 1, 1.0])
    R = np.eye(4) * 10
    P = solve_continuous_are(sys.A, sys.B, Q, R)
    return np.linalg.solve(R, sys.B.T @ P)


@pytest.mark.parametrize("ratio", [0.01, 0.1, 1.0, 10.0])
def test_motor_step_response_is_exact(ratio):
    tau = 0.01
    dt = ratio * tau
    p = F450.replace(motor_tau=tau)
    F = np.array([1.0, 1.4, 0.7, 1.2])
    tr = qr.NonlinearQuad(p).simulate(F, None, dt=dt, steps=50)
    t = np.arange(51) * dt
    want = F + (p.hover_force - F) * np.exp(-t / tau)[:, None]
    assert tr.x.shape == (51, 16)
    assert np.max(np.abs(tr.x[:, 12:] - want) / F) < 1e-12


def wind_full(seed=3):
    return qr.Wind(mean=(4.0, -2.0, 0.5), turbulence=qr.Dryden(intensity="moderate", altitude=20.0),
                   gusts=(qr.Gust(3.0, (0, 1, 0), start=0.1, length=0.2),), seed=seed)


def test_open_loop_matches_reference_with_every_effect():
    p = F450.replace(**ALL)
    w = wind_full()
    dt, T, N = 0.005, 120, 5
    rng = np.random.default_rng(0)
    F = p.hover_force * (1 + 0.2 * rng.standard_normal((N, T, 4)))
    x0 = 0.1 * rng.standard_normal((N, 16))
    x0[:, 12:] = p.hover_force * (1 + 0.1 * rng.standard_normal((N, 4)))
    nq = qr.NonlinearQuad(p)
    tr = nq.simulate(F, x0, dt=dt, wind=w)
    series = w.series(dt, T, N)
    want = ref.nl_rk4(p, F, x0, dt, wind=series)
    assert rel_err(tr.x, want) < 1e-12
    fin = nq.propagate(F, x0, dt=dt, wind=w)
    np.testing.assert_array_equal(fin, tr.x[:, -1])
    # 12 columns start the rotors at hover
    tr12 = nq.simulate(F, x0[:, :12], dt=dt, wind=w)
    assert np.all(tr12.x[:, 0, 12:] == p.hover_force)
    # wrench inputs
    W = np.einsum("ij,ntj->nti", p.mixer(), F)
    trw = qr.NonlinearQuad(p, inputs="wrench").simulate(W, x0, dt=dt, wind=w)
    assert rel_err(trw.x, ref.nl_rk4(p, W, x0, dt, wind=series, inputs="wrench")) < 1e-11


def test_wind_series_is_the_spec_filter():
    w = wind_full(seed=11)
    dt, T = 0.01, 300
    t = w.turbulence
    got = w.series(dt, T, 2)
    for run in range(2):
        z = w.normals(T, run)
        want = rfx.wind_series(dt, T, mean=w.mean, gusts=[vars(g) for g in w.gusts], normals=z,
                               sigma=t.sigma, length=t.length)
        assert rel_err(got[run], want) < 1e-12


@pytest.mark.parametrize("comp", [0, 1, 2])
def test_dryden_psd_and_variance(comp):
    # Rust's turbulence (64 runs x 12288 steps, a dt = 0.1 for the component tested): Welch PSD
    # (1024-sample segments, ~1500 averaged) within 10 % of the analytic Dryden PSD over
    # 0.1 a .. 2 a (most of its power), the variance within 5 % of sigma^2.
    V = 8.0
    t = qr.Dryden(w20=15.0, altitude=30.0)
    a = V / t.length[comp]
    dt = 0.1 / a
    w = qr.Wind(mean=(V, 0.0, 0.0), turbulence=t, seed=5 + comp)
    s = w.series(dt, 12288, 64) - np.asarray(w.mean)  # u north, v east, w down (heading 0)
    x = s[..., comp]
    assert abs(x.var() / t.sigma[comp] ** 2 - 1) < 0.05
    f, pxx = welch(x, fs=1 / dt, nperseg=1024, detrend=False, axis=-1)
    pxx = pxx.mean(axis=0)
    omega = 2 * np.pi * f
    band = (omega > 0.1 * a) & (omega < 2 * a)
    assert band.sum() > 20
    psd = rfx.dryden_psd(omega[band], t.sigma, t.length, V)[comp] * 2 * np.pi  # per Hz
    assert np.max(np.abs(pxx[band] / psd - 1)) < 0.10


def test_closed_loop_matches_reference_with_effects():
    p = F450.replace(**ALL)
    K12 = lqr12(p)
    w = qr.Wind(mean=(3.0, 1.0, 0.0), gusts=(qr.Gust(2.0, (1, 0, 0), 0.2, 0.5),))
    dt, T = 0.005, 200
    x0 = np.zeros(12)
    x0[:3] = (0.5, -0.3, 0.2)
    res = qr.closed_loop(p, K12, x0=x0, dt=dt, steps=T, wind=w)
    series = w.series(dt, T)[0]
    want = ref.closed_loop(p, K12, x0, np.zeros(12), dt, T, wind=series)
    assert res.x.shape == (T + 1, 16)
    assert rel_err(res.x, want.x) < 1e-12
    # a 4 x 16 gain feeds back the produced forces
    K16 = np.hstack([K12, 0.05 * np.ones((4, 4))])
    res16 = qr.closed_loop(p, K16, x0=x0, dt=dt, steps=T, wind=w)
    want16 = ref.closed_loop(p, K16, x0, np.zeros(12), dt, T, wind=series)
    assert rel_err(res16.x, want16.x) < 1e-12
    assert not np.array_equal(res16.x, res.x)
    # the linear plant with its linear effects
    lin = qr.closed_loop(p, K12, plant="linear", x0=x0, dt=dt, steps=T, wind=w)
    want_lin = ref.closed_loop(p, K12, x0, np.zeros(12), dt, T, plant="linear", wind=series)
    assert rel_err(lin.x, want_lin.x) < 1e-12


def test_montecarlo_matches_reference_closed_loop():
    p = F450.replace(**ALL)
    w = qr.Wind(mean=(2.0, 0.0, 0.0), gusts=(qr.Gust(1.5, (0, 1, 0), 0.1, 0.3),))
    dt, T = 0.005, 150
    x0 = np.zeros((3, 12))
    x0[:, 0] = (0.2, -0.1, 0.3)
    K = lqr12(p)
    mc = qr.MonteCarlo(p, controller=K, dt=dt, steps=T, samples={"x0": x0}, wind=w)
    r = mc.run()
    want = ref.closed_loop(p, K, x0, np.zeros(12), dt, T, wind=w.series(dt, T)[0])
    assert r.final.shape == (3, 16)
    assert rel_err(r.final, want.x[:, -1]) < 1e-12


def test_hover_balance_in_a_constant_wind():
    # Linear drag k, wind w north: at equilibrium the vehicle hovers still (v = 0), tilted so that
    # the thrust's horizontal part balances the drag k w: tan θ = k w / (m g) (pitch back, θ < 0
    # in NED with the wind from the south... the thrust leans into the wind).
    k, wn = 0.25, 4.0
    p = F450.replace(drag=(k, k, k))
    K = lqr12(p)
    res = qr.closed_loop(p, K, dt=0.01, steps=6000, wind=qr.Wind(mean=(wn, 0.0, 0.0)))
    x = res.x[-1]
    assert np.allclose(x[3:6], 0, atol=1e-9)
    tilt = np.arctan(k * wn / (p.mass * p.g))
    assert abs(abs(x[7]) - tilt) < 1e-9
    # drag k (w − v) pushes north: thrust must pull south, nose up (θ > 0 tilts −z toward −x)
    assert x[7] > 0
    # the drift: with no integrator the controller holds that tilt and the extra thrust
    # T − m g = m g (1/cos θ − 1) through a position offset: −K x_eq = [T − m g, 0, 0, 0]
    T = p.mass * p.g / np.cos(tilt)
    A = K[:, [0, 1, 2]]
    rhs = -np.array([T - p.mass * p.g, 0.0, 0.0, 0.0]) - K[:, 7] * tilt
    pos, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    assert np.allclose(A @ pos, rhs, atol=1e-9)  # consistent: the balance has one solution
    assert np.allclose(x[:3], pos, atol=1e-8)


def test_lqr_on_the_16_state_model_flies():
    p = F450.replace(motor_tau=0.05, drag=(0.25, 0.25, 0.25))
    sys = qr.linearize(p, inputs="wrench")
    assert sys.A.shape == (16, 16) and sys.states[12:] == ("F1", "F2", "F3", "F4")
    Q = np.diag([10, 10, 10, 1, 1, 1, 5, 5, 5, 1, 1, 1, 0.1, 0.1, 0.1, 0.1])
    K16, _, poles = qr.lqr(sys, Q, np.eye(4))
    assert np.all(poles.real < 0)
    x0 = np.zeros(12)
    x0[:3] = (1.0, -1.0, 0.5)
    res = qr.closed_loop(p, K16, x0=x0, dt=0.005, steps=2000)
    assert res.status == "ok" and np.max(np.abs(res.x[-1, :12])) < 1e-3
    assert np.allclose(res.x[-1, 12:], p.hover_force, rtol=1e-4)


def test_jacobian_matches_finite_differences():
    p = F450.replace(**ALL)
    rng = np.random.default_rng(2)
    x = 0.3 * rng.standard_normal(16)
    x[12:] = p.hover_force * (1 + 0.1 * rng.standard_normal(4))
    F = p.hover_force * (1 + 0.1 * rng.standard_normal(4))
    wind = np.array([2.0, -1.0, 0.5])
    sys = qr.linearize(p, x_eq=x, u_eq=F, wind=wind)
    A, B = ref.nl_jacobian(p, x_eq=x, F_eq=F, wind=wind)
    assert sys.A.shape == (16, 16)
    assert np.max(np.abs(sys.A - A)) < 1e-6 * max(1, np.max(np.abs(A)))
    assert np.max(np.abs(sys.B - B)) < 1e-6 * max(1, np.max(np.abs(B)))
    # hover, still air: the velocity rows gain −k/m, the motors −1/τ
    h = qr.linearize(p)
    assert np.allclose(np.diag(h.A)[3:6], -np.array(ALL["drag"]) / p.mass)
    assert np.allclose(np.diag(h.A)[12:], -1 / ALL["motor_tau"])
    # derivative vs the reference
    d = qr.NonlinearQuad(p).derivative(x, F, wind=wind)
    assert rel_err(d, ref.nl_derivative(p, x, F, wind=wind)) < 1e-12


@pytest.mark.filterwarnings("ignore:wind")
def test_wind_is_felt_through_drag_only():
    # a vehicle without drag flies the ideal plant in any wind, and zero effects are "off"
    F = np.full((50, 4), F450.hover_force * 1.01)
    nq = qr.NonlinearQuad(F450)
    base = nq.simulate(F, None, dt=0.01).x
    windy = nq.simulate(F, None, dt=0.01, wind=wind_full()).x
    assert base.tobytes() == windy.tobytes()
    zero = qr.QuadParams.preset("f450", motor_tau=0.0, drag=(0, 0, 0))
    assert qr.NonlinearQuad(zero).simulate(F, None, dt=0.01).x.tobytes() == base.tobytes()


@pytest.mark.parametrize("field, value, exc, start", [
    ("motor_tau", -1.0, ValueError, "motor_tau"),
    ("motor_tau", float("nan"), ValueError, "motor_tau"),
    ("drag", (0.1, float("inf"), 0.0), ValueError, "drag[1]"),
    ("drag", (0.1, -0.2, 0.0), ValueError, "drag[1]"),
    ("drag", 0.3, TypeError, "drag"),
    ("drag_quadratic", -0.1, ValueError, "drag_quadratic"),
    ("angular_drag", (0, 0), ValueError, "angular_drag"),
    ("angular_drag", "x", TypeError, "angular_drag"),
])
def test_bad_effect_fields(field, value, exc, start):
    with pytest.raises(exc) as e:
        F450.replace(**{field: value})
    assert str(e.value).startswith(start)


@pytest.mark.parametrize("build, exc, start", [
    (lambda: qr.Wind(mean=(1, 2)), ValueError, "mean"),
    (lambda: qr.Wind(mean=(1, float("nan"), 0)), ValueError, "mean[1]"),
    (lambda: qr.Wind(turbulence=qr.Dryden(w20=5.0)), ValueError, "turbulence"),
    (lambda: qr.Wind(turbulence="light"), TypeError, "turbulence"),
    (lambda: qr.Wind(gusts=(1,)), TypeError, "gusts[0]"),
    (lambda: qr.Wind(seed=-1), ValueError, "seed"),
    (lambda: qr.Dryden(intensity="gale"), ValueError, "intensity"),
    (lambda: qr.Dryden(w20=-1.0), ValueError, "w20"),
    (lambda: qr.Dryden(w20=5.0, altitude=0.0), ValueError, "altitude"),
    (lambda: qr.Dryden(sigma=(1, 1, 1)), ValueError, "sigma"),
    (lambda: qr.Dryden(sigma=(1, 1, 1), length=(1, 0, 1)), ValueError, "length[1]"),
    (lambda: qr.Dryden(w20=5.0, airspeed=-2.0), ValueError, "airspeed"),
    (lambda: qr.Gust(1.0, (0, 0, 0)), ValueError, "direction"),
    (lambda: qr.Gust(1.0, (1, 0, 0), start=-1.0), ValueError, "start"),
    (lambda: qr.Gust(1.0, (1, 0, 0), length=0.0), ValueError, "length"),
    (lambda: qr.Wind.from_dict({"speed": 3}), ValueError, "speed"),
    (lambda: qr.Wind.from_dict({"gusts": [{"amplitude": 1, "width": 2}]}), ValueError, "gusts[0].width"),
])
def test_bad_wind(build, exc, start):
    with pytest.raises(exc) as e:
        build()
    assert str(e.value).startswith(start)


def test_bad_calls_with_effects():
    p = F450.replace(motor_tau=0.02)
    nq = qr.NonlinearQuad(p)
    with pytest.raises(ValueError, match="^x0: "):
        nq.simulate(np.ones(4), np.zeros(15), dt=0.01, steps=3)
    with pytest.raises(ValueError, match="^x0: "):
        qr.NonlinearQuad(F450).simulate(np.ones(4), np.zeros(16), dt=0.01, steps=3)
    with pytest.raises(TypeError, match="^wind: "):
        nq.simulate(np.ones(4), None, dt=0.01, steps=3, wind=3.0)
    with pytest.raises(ValueError, match="^K: "):
        qr.closed_loop(F450, np.zeros((4, 16)), steps=3)
    with pytest.raises(ValueError, match="^plant: "):
        qr.Stepper(qr.NonlinearQuad(p), np.zeros((1, 12)), dt=0.01)
    with pytest.raises(ValueError, match="^params: "):
        qr.Stepper(qr.NonlinearQuad(F450), np.zeros((2, 12)), dt=0.01, params=[p, p])
    with pytest.raises(ValueError, match=r"^p_true\['drag'\]: "):
        qr.closed_loop(F450, np.zeros((4, 12)), p_true={"drag": [0.1, 0.2]}, steps=3)
    with pytest.raises(ValueError, match="^motor_tau: "):
        F450.replace(motor_tau=1e-320)
    with pytest.raises(ValueError, match=r"^drag\[0\]: "):
        F450.replace(drag=(1e308, 0, 0))
    with pytest.warns(qr.QuadrsWarning, match="^wind: "):
        qr.NonlinearQuad(F450).simulate(np.ones(4), None, dt=0.01, steps=3, wind=qr.Wind(mean=(1, 0, 0)))
    with pytest.raises(ValueError, match="^wind: "):
        nq.derivative(np.zeros(16), np.ones(4), wind=np.zeros(2))
    with pytest.raises(TypeError, match="^effects: "):
        qr.QuadParams.preset("f450", effects="yes")


def test_presets_with_effects_and_files(tmp_path):
    cf = qr.QuadParams.preset("crazyflie", effects=True)
    assert cf.motor_tau > 0 and cf.drag[0] > 0 and cf.n_states == 16
    assert qr.QuadParams.preset("crazyflie").n_states == 12
    assert qr.QuadParams.from_dict(cf.to_dict()) == cf
    w = wind_full()
    assert qr.Wind.from_dict(w.to_dict()).to_dict() == w.to_dict()
    path = tmp_path / "w.toml"
    path.write_text('[wind]\nmean = [3.0, 0.0, 0.0]\n[wind.turbulence]\nintensity = "light"\n'
                    '[[wind.gusts]]\namplitude = 2.0\ndirection = [0.0, 1.0, 0.0]\nstart = 1.0\nlength = 0.5\n')
    wt = qr.Wind.from_toml(path)
    assert wt.turbulence.w20 == pytest.approx(15 * 0.514444) and wt.gusts[0].amplitude == 2.0


# ---- Monte Carlo: dispersion of the effects and the wind, per-run samples, files, CLI ----------

FX = F450.replace(motor_tau=0.02, drag=(0.25, 0.25, 0.3))
WIND = qr.Wind(mean=(3.0, 1.0, 0.0), turbulence=qr.Dryden(intensity="light"),
               gusts=(qr.Gust(2.0, (0, 1, 0), 0.1, 0.2),))
DISP = qr.Dispersion(mass=0.05, motor_tau=0.3, drag=0.2, wind_speed=0.4, wind_direction=30.0, turbulence=0.5)


def fx_study(runs, **kw):
    return qr.MonteCarlo(FX, dt=0.005, steps=120, runs=runs, seed=4, wind=WIND, dispersion=DISP,
                         initial=qr.InitialState(std=[0.2] * 3 + [0] * 3 + [0.05] * 3 + [0] * 3), **kw)


def test_montecarlo_effect_draws_do_not_depend_on_n_threads_or_chunks():
    a = fx_study(2000).run(threads=2)
    b = fx_study(1000).run(threads=1, chunk_runs=1000)
    np.testing.assert_array_equal(a.final[:1000], b.final)
    for k in ("motor_tau", "drag", "wind", "turbulence"):
        np.testing.assert_array_equal(a.samples[k][:1000], b.samples[k])
    c = fx_study(2000).run(threads=1, chunk_runs=1000)
    assert a.mean.tobytes() == c.mean.tobytes() and a.final.tobytes() == c.final.tobytes()
    # the draws are what the dispersion says: motor_tau and drag within ±width, the wind turned
    tau = a.samples["motor_tau"]
    assert np.all(np.abs(tau / 0.02 - 1) <= 0.3) and tau.std() > 0
    heading = np.degrees(np.arctan2(a.samples["wind"][:, 1], a.samples["wind"][:, 0]) - np.arctan2(1.0, 3.0))
    assert np.all(np.abs(heading) <= 30 + 1e-9) and np.abs(heading).max() > 25
    speed = np.hypot(*a.samples["wind"][:, :2].T) / np.hypot(3.0, 1.0)
    assert np.all(np.abs(speed - 1) <= 0.4 + 1e-12)
    # re-running from the result (its samples) gives the same bits
    r = qr.MonteCarlo.from_result(a).run()
    assert r.final.tobytes() == a.final.tobytes()


def test_montecarlo_explicit_effect_samples(tmp_path):
    n = 8
    samples = {"motor_tau": np.full(n, 0.03), "drag": np.tile([0.1, 0.2, 0.3], (n, 1)),
               "wind": np.tile([0.0, 4.0, 0.0], (n, 1)), "turbulence": np.zeros(n), "x0": np.zeros((n, 12))}
    res = qr.MonteCarlo(FX, dt=0.005, steps=100, wind=WIND, samples=samples).run()
    np.testing.assert_array_equal(res.samples["wind"], samples["wind"])
    # no turbulence (factor 0) and the same wind for every run: the closed loop of one run
    p = FX.replace(motor_tau=0.03, drag=(0.1, 0.2, 0.3))
    w = qr.Wind(mean=(0.0, 4.0, 0.0), gusts=WIND.gusts)
    one = qr.closed_loop(p, res.config["K"], dt=0.005, steps=100, wind=w, full=False)
    assert rel_err(res.final[0], one.x) < 1e-12
    path = res.save(tmp_path / "fx.npz")
    back = qr.MonteCarloResult.load(path)
    np.testing.assert_array_equal(back.samples["drag"], res.samples["drag"])
    # a study without effects keeps its samples as before
    plain = qr.MonteCarlo(F450, dt=0.005, steps=20, runs=10).run()
    assert sorted(plain.samples) == ["arm", "inertia", "mass", "max_rotor_force", "x0", "yaw_coeff"]


@pytest.mark.parametrize("kw, start", [
    (dict(dispersion=qr.Dispersion(motor_tau=0.1)), "dispersion.motor_tau"),
    (dict(dispersion=qr.Dispersion(drag=0.1)), "dispersion.drag"),
    (dict(dispersion=qr.Dispersion(wind_speed=0.1)), "dispersion.wind_speed"),
    (dict(dispersion=qr.Dispersion(wind_direction=10.0)), "dispersion.wind_direction"),
    (dict(dispersion=qr.Dispersion(turbulence=0.1), wind=qr.Wind(mean=(1, 0, 0))), "dispersion.turbulence"),
    (dict(samples={"turbulence": -np.ones(3)}), "samples['turbulence']"),
    (dict(samples={"motor_tau": np.full(3, 0.01)}), "samples[0].motor_tau"),
])
@pytest.mark.filterwarnings("ignore:wind")
def test_montecarlo_bad_effect_dispersion(kw, start):
    with pytest.raises(ValueError) as e:
        mc = qr.MonteCarlo(F450, dt=0.005, steps=10, runs=None if "samples" in kw else 3, **kw)
        mc.run()
    assert str(e.value).startswith(start)
    with pytest.raises(ValueError, match="^dispersion.wind_direction: "):
        qr.Dispersion(wind_direction=200.0)
    with pytest.raises(ValueError, match="^dispersion.drag: "):
        qr.Dispersion(drag=1.5)


def test_cli_effect_flags(tmp_path):
    import subprocess
    import sys

    def run(*args):
        return subprocess.run([sys.executable, "-m", "quadrs", "montecarlo", "--runs", "1000", "--steps", "100",
                               "--no-plot", "--out", "", "--no-progress", "--json", *args],
                              capture_output=True, text=True, timeout=120)

    r = run("--effects", "--motor-tau", "0.02", "--wind", "4,0,0", "--turbulence", "light",
            "--gust", "3,0,1,0,0.1,0.2", "--wind-direction-dispersion", "20", "--drag-dispersion", "0.1")
    assert r.returncode == 0, r.stderr
    assert "metrics" in r.stdout
    for args, flag in ((("--drag", "1,-1,0"), "--drag"), (("--gust", "1,2"), "--gust"),
                       (("--wind-speed-dispersion", "0.2"), "--wind-speed-dispersion"),
                       (("--turbulence", "light"), "--turbulence"),
                       (("--motor-tau", "-1"), "--motor-tau"),
                       (("--motor-tau-dispersion", "0.2"), "--motor-tau-dispersion")):
        r = run(*args)
        assert r.returncode == 2 and f"error: {flag}" in r.stderr, (args, r.stderr)
    cfg = tmp_path / "mc.toml"
    cfg.write_text('wind = [3.0, 0.0, 0.0]\ndrag = [0.25]\ngust = [[2.0, 0.0, 1.0, 0.0, 0.1, 0.2]]\n')
    r = run("--config", str(cfg))
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("fields", [dict(drag=(0.25, 0.3, 0.35)), dict(angular_drag=(1e-3, 2e-3, 3e-3)),
                                    dict(drag_quadratic=0.02)])
def test_effects_without_motor_lag_match_the_reference(fields):
    # instant rotors with drag: every stage uses the command (not the previous step's force)
    p = F450.replace(**fields)
    w = qr.Wind(mean=(2.0, -1.0, 0.0), gusts=(qr.Gust(2.0, (0, 1, 0), 0.05, 0.1),))
    dt, T, N = 0.005, 80, 3
    rng = np.random.default_rng(5)
    F = p.hover_force * (1 + 0.3 * rng.standard_normal((N, T, 4)))
    x0 = 0.1 * rng.standard_normal((N, 12))
    series = w.series(dt, T, N)
    tr = qr.NonlinearQuad(p).simulate(F, x0, dt=dt, wind=w)
    assert tr.x.shape == (N, T + 1, 12)
    assert rel_err(tr.x, ref.nl_rk4(p, F, x0, dt, wind=series)) < 1e-12
    K = lqr12(p)
    x1 = np.zeros(12)
    x1[:3] = (0.5, -0.3, 0.2)
    res = qr.closed_loop(p, K, x0=x1, dt=dt, steps=T, wind=w)
    assert rel_err(res.x, ref.closed_loop(p, K, x1, np.zeros(12), dt, T, wind=series[0]).x) < 1e-12
    mc = qr.MonteCarlo(p, controller=K, dt=dt, steps=T, samples={"x0": np.tile(x1, (2, 1))}, wind=w).run()
    assert rel_err(mc.final[0], res.x[-1]) < 1e-12


def test_mixed_motor_lag_fleet_matches_the_reference():
    p = F450.replace(drag=(0.2, 0.2, 0.2))
    fleet = [p.replace(motor_tau=0.0), p.replace(motor_tau=0.02)]
    K = lqr12(p)
    x0 = np.zeros(12)
    x0[0] = 0.4
    res = qr.closed_loop(p, K, x0=x0, dt=0.005, steps=100, p_true=fleet)
    want = ref.closed_loop(p, K, np.tile(x0, (2, 1)), np.zeros(12), 0.005, 100, p_true=fleet)
    assert res.x.shape == (2, 101, 16)
    assert rel_err(res.x[:, :, :12], want.x[:, :, :12]) < 1e-12


def test_montecarlo_effect_path_is_decided_per_study():
    n = 2000
    drag = np.zeros((n, 3))
    drag[1000:] = 0.2
    samples = {"drag": drag}
    a = qr.MonteCarlo(F450, dt=0.005, steps=60, runs=n, seed=3, samples=samples,
                      initial=qr.InitialState(std=[0.2] * 3 + [0] * 9))
    r1 = a.run(chunk_runs=1000)
    r2 = a.run(chunk_runs=2000)
    assert r1.final.tobytes() == r2.final.tobytes()
    # explicit samples survive in the result and re-run it
    np.testing.assert_array_equal(r1.samples["drag"], drag)
    assert qr.MonteCarlo.from_result(r1).run().final.tobytes() == r1.final.tobytes()


def test_montecarlo_keeps_the_produced_forces():
    # with lagged motors a study's final states and kept runs have 16 columns, like closed_loop's
    p = FX
    K = lqr12(p)
    x0 = np.zeros((2, 12))
    x0[:, 0] = (0.3, -0.2)
    res = qr.MonteCarlo(p, controller=K, dt=0.005, steps=80, samples={"x0": x0}, wind=WIND,
                        dispersion=qr.Dispersion()).run(keep=2)
    assert res.final.shape == (2, 16) and res.trajectories.shape == (2, 81, 16)
    np.testing.assert_array_equal(res.trajectories[:, -1], res.final)
    assert np.all(res.trajectories[:, 0, 12:] == p.hover_force)
    assert res.mean.shape == (81, 12)  # the statistics cover the rigid-body states
    cl = qr.closed_loop(p, K, x0=x0, dt=0.005, steps=80, wind=qr.Wind(gusts=WIND.gusts, mean=WIND.mean))
    assert cl.x.shape == (2, 81, 16)
