"""The ``quadrs montecarlo`` main job: default run, files, --config TOML, flags, usage errors."""

import json
import subprocess
import sys

import numpy as np
import pytest
import quadrs as qr
from conftest import STATISTICS, assert_same_result
from quadrs.cli import main

PNG = b"\x89PNG\r\n\x1a\n"
DEFAULT_STD = [0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "quadrs", "montecarlo", *args], capture_output=True, text=True,
                          timeout=180, stdin=subprocess.DEVNULL, cwd=cwd)


def api_study(**kw):
    """The study the CLI defaults describe (f450, uniform 10 % mass/inertia, seed 7, ...)."""
    base = dict(plant="nonlinear", dt=2e-3, steps=1000, runs=10_000, seed=7,
                dispersion=qr.Dispersion(mass=0.1, inertia=0.1), initial=qr.InitialState(std=DEFAULT_STD))
    base.update(kw)
    return qr.MonteCarlo(qr.QuadParams.preset("f450"), **base)


def assert_same(a, b):
    assert_same_result(a, b, fields=("final", *STATISTICS), samples=False)


@pytest.mark.slow
def test_default_run_writes_files_and_prints_summary(tmp_path):
    out, plot = tmp_path / "r.npz", tmp_path / "r.png"
    r = run("--runs", "2000", "--steps", "200", "--out", str(out), "--plot", str(plot))
    assert r.returncode == 0, r.stderr
    assert "2,000 runs x 200 steps" in r.stdout and "nonlinear plant, seed 7" in r.stdout
    for name in ("settled", "diverged", "max tilt", "saturat", "final mean", "theta"):
        assert name in r.stdout
    assert str(out) in r.stdout and str(plot) in r.stdout  # paths printed
    assert "quadrs montecarlo" in r.stderr and "100%" in r.stderr  # the tqdm progress bar
    assert plot.read_bytes()[:8] == PNG and plot.stat().st_size > 1000
    res = qr.MonteCarloResult.load(out)
    c = res.config
    assert (c["runs"], c["steps"], c["dt"], c["seed"], c["plant"]) == (2000, 200, 2e-3, 7, "nonlinear")
    assert qr.QuadParams.from_dict(c["params"]) == qr.QuadParams.preset("f450")
    assert c["dispersion"]["mass"] == 0.1 and c["dispersion"]["inertia"] == 0.1 and c["dispersion"]["kind"] == "uniform"
    assert c["initial"]["std"] == DEFAULT_STD
    # the command line is the API: the same study gives the same bits
    assert_same(res, api_study(runs=2000, steps=200).run())
    assert res.summary().splitlines()[0] in r.stdout


@pytest.mark.slow
def test_default_paths_in_working_directory(tmp_path):
    r = run("--runs", "1000", "--steps", "20", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "mc.npz").exists() and (tmp_path / "mc.png").read_bytes()[:8] == PNG
    assert "mc.npz" in r.stdout and "mc.png" in r.stdout
    assert "%|" not in r.stderr  # --no-progress


def test_no_output_files_and_json(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["montecarlo", "--runs", "50", "--steps", "10", "--no-progress", "--json", "--out", "",
                 "--no-plot"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["metrics"]["runs"] == 50 and out["metrics"]["steps"] == 10 and out["seconds"] > 0
    assert list(tmp_path.iterdir()) == []


CONFIG = """
runs = 1500
steps = 120
dt = 0.004
seed = 5
plant = "linear"
preset = "crazyflie"
mass_dispersion = 0.05
inertia_dispersion = 0.2
arm_dispersion = 0.02
yaw_dispersion = 0.03
max_force_dispersion = 0.04
dispersion_kind = "normal"
position_std = 0.3
velocity_std = 0.1
attitude_std = 0.05
rate_std = 0.2
force_std = 0.001
torque_std = 1e-6
reference = [0.5, 0.0, -1.0, 0.0]
max_tilt = 1.2
max_position = 50.0
control_every = 2
keep = 3
threads = 1
no_progress = true
"""

FLAGS = ["--runs", "1500", "--steps", "120", "--dt", "0.004", "--seed", "5", "--plant", "linear",
         "--preset", "crazyflie", "--mass-dispersion", "0.05", "--inertia-dispersion", "0.2",
         "--arm-dispersion", "0.02", "--yaw-dispersion", "0.03", "--max-force-dispersion", "0.04",
         "--dispersion-kind", "normal", "--position-std", "0.3", "--velocity-std", "0.1", "--attitude-std", "0.05",
         "--rate-std", "0.2", "--force-std", "0.001", "--torque-std", "1e-6", "--reference", "0.5,0,-1,0",
         "--max-tilt", "1.2", "--max-position", "50", "--control-every", "2", "--keep", "3", "--threads", "2",
         "--no-progress"]


def test_config_toml_equals_flags(tmp_path, capsys):
    cfg = tmp_path / "study.toml"
    cfg.write_text(CONFIG)
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["montecarlo", "--config", str(cfg), "--out", str(a), "--no-plot"]) == 0
    assert "1,500 runs x 120 steps" in capsys.readouterr().out
    assert main(["montecarlo", *FLAGS, "--out", str(b), "--no-plot"]) == 0
    ra, rb = qr.MonteCarloResult.load(a), qr.MonteCarloResult.load(b)
    c = ra.config
    assert (c["runs"], c["steps"], c["dt"], c["seed"], c["plant"], c["control_every"]) == (
        1500, 120, 0.004, 5, "linear", 2)
    assert qr.QuadParams.from_dict(c["params"]) == qr.QuadParams.preset("crazyflie")
    assert c["dispersion"] == dict(mass=0.05, inertia=0.2, arm=0.02, yaw_coeff=0.03, max_rotor_force=0.04,
                                   kind="normal", motor_tau=0.0, drag=0.0, wind_speed=0.0, wind_direction=0.0,
                                   turbulence=0.0, sensor_noise=0.0, sensor_bias=0.0)
    assert c["initial"]["std"] == [0.3] * 3 + [0.1] * 3 + [0.05] * 3 + [0.2] * 3
    assert c["disturbance"] == dict(force_std=0.001, torque_std=1e-6)
    assert c["envelope"] == dict(max_tilt=1.2, max_position=50.0)
    assert c["reference"] == [[0.5, 0.0, -1.0] + [0.0] * 9]
    assert ra.trajectories.shape == (3, 121, 12)
    assert ra.config == rb.config
    assert_same(ra, rb)  # threads 1 (file) and 2 (flags): same bits
    np.testing.assert_array_equal(ra.samples["x0"], rb.samples["x0"])


@pytest.mark.slow
def test_flags_override_config(tmp_path):
    cfg = tmp_path / "study.toml"
    cfg.write_text('runs = 1000\nsteps = 30\nseed = 5\nplant = "linear"\nout = "from_file.npz"\nno_plot = true\n'
                   'no_progress = true\n')
    r = run("--config", str(cfg), "--seed", "9", "--out", str(tmp_path / "x.npz"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = qr.MonteCarloResult.load(tmp_path / "x.npz")
    assert (res.config["runs"], res.config["seed"], res.config["plant"]) == (1000, 9, "linear")
    assert not (tmp_path / "from_file.npz").exists() and not (tmp_path / "mc.png").exists()


def test_params_file(tmp_path):
    (tmp_path / "v.toml").write_text('preset = "f450"\nmass = 0.6\nmax_rotor_force = 2.5\n')
    out = tmp_path / "v.npz"
    assert main(["montecarlo", "--params", str(tmp_path / "v.toml"), "--runs", "20", "--steps", "10",
                 "--max-force-dispersion", "0.1", "--no-progress", "--out", str(out), "--no-plot"]) == 0
    res = qr.MonteCarloResult.load(out)
    p = qr.QuadParams.from_dict(res.config["params"])
    assert p.mass == 0.6 and p.max_rotor_force == 2.5
    assert np.all(np.abs(res.samples["max_rotor_force"] / 2.5 - 1) <= 0.1)


@pytest.mark.slow
def test_python_dash_m_and_console_script(tmp_path):
    import shutil

    exe = shutil.which("quadrs")
    if exe is None:
        pytest.skip("the quadrs console script is not on PATH")
    r = subprocess.run([exe, "montecarlo", "--runs", "10", "--steps", "5", "--no-progress", "--out", "",
                        "--no-plot"], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert "10 runs x 5 steps" in r.stdout


# ---------------------------------------------------------------------------- usage errors


@pytest.mark.parametrize("args, word", [
    (["--runs", "many"], "--runs"),
    (["--runs", "2.5"], "--runs"),
    (["--steps"], "--steps"),
    (["--dt", "fast"], "--dt"),
    (["--plant", "quadratic"], "--plant"),
    (["--preset", "dji"], "--preset"),
    (["--dispersion-kind", "triangular"], "--dispersion-kind"),
    (["--reference", "1,2"], "--reference"),
    (["--reference", "a,b,c,d"], "--reference"),
    (["--bogus"], "--bogus"),
    (["--layout", "h"], "--layout"),
])
def test_bad_flags_give_usage_errors(args, word, capsys):
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "--no-progress", "--out", "", "--no-plot", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"quadrs montecarlo: error: {word}: ") and err.count("\n") == 1, err  # one line


@pytest.mark.parametrize("args, word", [
    (["--runs", "-5"], "--runs"),
    (["--runs", "0"], "--runs"),
    (["--steps", "0"], "--steps"),
    (["--dt", "-0.001"], "--dt"),
    (["--seed", "-1"], "--seed"),
    (["--mass-dispersion", "1.5"], "--mass-dispersion"),
    (["--dispersion-kind", "normal", "--inertia-dispersion", "0.5"], "--inertia-dispersion"),
    (["--max-force-dispersion", "0.1"], "--max-force-dispersion"),  # f450 has no rotor limit
    (["--position-std", "-1"], "--position-std"),
    (["--max-tilt", "0"], "--max-tilt"),
    (["--threads", "0"], "--threads"),
])
def test_bad_values_give_clear_errors(args, word, capsys):
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "--runs", "10", "--steps", "5", "--no-progress", "--out", "", "--no-plot", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"quadrs montecarlo: error: {word}: ") and err.count("\n") == 1, err


def test_bad_config_files(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    for text, prefix in [("runs = 10\nbogus_key = 1\n", f"{bad}: bogus_key: unknown key"),
                         ("runs = = 3\n", f"--config: cannot read {bad}: not valid TOML"),
                         ('runs = "ten"\n', f"{bad}: runs: must be an integer")]:
        bad.write_text(text)
        with pytest.raises(SystemExit) as e:
            main(["montecarlo", "--config", str(bad), "--steps", "5", "--no-progress", "--out", "", "--no-plot"])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith(f"quadrs montecarlo: error: {prefix}"), err
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "--config", str(tmp_path / "missing.toml")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith(f"quadrs montecarlo: error: --config: cannot read {tmp_path}"), err
    assert "missing.toml" in err


@pytest.mark.slow
def test_usage_error_subprocess():
    r = run("--runs", "many")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("quadrs montecarlo: error: --runs: ") and "Traceback" not in r.stderr


def test_estimator_flags(tmp_path):
    out = tmp_path / "lqg.npz"
    r = run("--runs", "1000", "--steps", "100", "--estimator", "kf", "--sensors", "outputs,gyro", "--noise", "0.01",
            "--sensor-bias-std", "0.001", "--out", str(out), "--no-plot", "--no-progress")
    assert r.returncode == 0, r.stderr
    res = qr.MonteCarloResult.load(out)
    assert res.estimation is not None and np.isfinite(res.estimation["nees"][-1])
    r = run("--runs", "200", "--steps", "50", "--estimator", "ekf", "--out", "", "--no-plot", "--no-progress")
    assert r.returncode == 0, r.stderr
    for args, flag in ((("--noise", "0.1"), "--noise"), (("--estimator", "kf", "--sensors", "sonar"), "--sensors"),
                       (("--estimator", "kf", "--noise", "1,2"), "--noise"),
                       (("--estimator", "kf", "--sensor-every", "0"), "--sensor-every"),
                       (("--estimator", "kf", "--process-noise", "-1"), "--process-noise"),
                       (("--estimator", "ukf"), "--estimator"),
                       (("--estimator", "ekf", "--plant", "linear"), "--estimator")):
        r = run("--runs", "10", "--steps", "5", "--out", "", "--no-plot", *args)
        assert r.returncode == 2 and f"error: {flag}" in r.stderr, (args, r.stderr)
