"""The command line (issue 11 items 7 and 12): every bad flag, configuration value or output path
is refused before any work, with exit status 2 and one line that names it, never a traceback."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import pytest

import quadrs as qr
from quadrs import montecarlo
from quadrs.cli import main

QUICK = ["--runs", "10", "--steps", "5", "--no-progress"]


@pytest.fixture
def no_study(monkeypatch):
    """Fail the test if a study or a demo flight starts."""
    def ran(*a, **k):
        raise AssertionError("the work started before the arguments were checked")

    monkeypatch.setattr(montecarlo.MonteCarlo, "run", ran)
    monkeypatch.setattr("quadrs.control.closed_loop", ran)


def usage_error(capsys, argv, prefix):
    """main(argv) exits with status 2 and prints exactly one line starting with ``prefix``."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert err.startswith(prefix), err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# -- item 7: output paths are checked before the study runs ---------------------------------------


def test_out_in_a_missing_directory_is_refused_before_the_study(no_study, capsys, tmp_path):
    usage_error(capsys, ["montecarlo", *QUICK, "--out", str(tmp_path / "nope" / "x.npz"), "--no-plot"],
                "quadrs montecarlo: error: --out: the directory ")


@pytest.mark.parametrize("flags,prefix", [
    (["--out", "res.dat", "--no-plot"], "--out: must end in .npz"),
    (["--out", "", "--plot", "mc.dat"], "--plot: 'mc.dat' must end in an image type"),
    (["--out", "", "--plot", "nope/mc.png"], "--plot: the directory "),
    (["--out", "sub.npz", "--no-plot"], "--out: sub.npz is a directory"),
])
def test_bad_output_paths_are_refused_before_the_study(no_study, capsys, tmp_path, monkeypatch, flags, prefix):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub.npz").mkdir()
    usage_error(capsys, ["montecarlo", *QUICK, *flags], f"quadrs montecarlo: error: {prefix}")


def test_existing_outputs_need_force(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mc.npz").write_bytes(b"earlier result")
    (tmp_path / "mc.png").write_bytes(b"earlier plot")
    with monkeypatch.context() as m:
        m.setattr(montecarlo.MonteCarlo, "run", lambda *a, **k: pytest.fail("the study ran"))
        usage_error(capsys, ["montecarlo", *QUICK], "quadrs montecarlo: error: --out: mc.npz exists; use --force")
        usage_error(capsys, ["montecarlo", *QUICK, "--out", "new.npz"],
                    "quadrs montecarlo: error: --plot: mc.png exists; use --force")
    assert (tmp_path / "mc.npz").read_bytes() == b"earlier result"
    assert main(["montecarlo", *QUICK, "--force"]) == 0
    out = capsys.readouterr().out
    assert "results written to mc.npz" in out and "plot written to mc.png" in out
    assert qr.MonteCarloResult.load(tmp_path / "mc.npz").config["runs"] == 10


def test_outputs_from_a_config_file_are_named_with_the_file(no_study, capsys, tmp_path):
    cfg = tmp_path / "study.toml"
    cfg.write_text(f'out = "{tmp_path / "nope" / "r.npz"}"\nno_plot = true\n')
    usage_error(capsys, ["montecarlo", *QUICK, "--config", str(cfg)],
                f"quadrs montecarlo: error: {cfg}: out: the directory ")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_directory_is_refused(no_study, capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        usage_error(capsys, ["montecarlo", *QUICK, "--out", str(ro / "r.npz"), "--no-plot"],
                    "quadrs montecarlo: error: --out: cannot write in ")
    finally:
        ro.chmod(0o700)


def test_demo_and_validity_plots_are_checked_first(no_study, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(importlib.import_module("quadrs.validity"), "validity", lambda *a, **k: pytest.fail("ran"))
    (tmp_path / "demo.png").write_bytes(b"x")
    usage_error(capsys, ["demo"], "quadrs demo: error: --plot: demo.png exists; use --force")
    usage_error(capsys, ["demo", "--plot", "nope/d.png"], "quadrs demo: error: --plot: the directory ")
    usage_error(capsys, ["validity", "--plot", "nope/v.png"], "quadrs validity: error: --plot: the directory ")
    usage_error(capsys, ["validity", "--plot", "v.txt"], "quadrs validity: error: --plot: 'v.txt' must end in")


# -- item 12: one line naming the flag or the file and key ----------------------------------------


@pytest.mark.parametrize("argv,prefix", [
    (["demo", "--dt", "0"], "quadrs demo: error: --dt: must be > 0"),
    (["demo", "--dt", "nan"], "quadrs demo: error: --dt: must be finite"),
    (["demo", "--duration", "inf"], "quadrs demo: error: --duration: must be finite"),
    (["demo", "--duration", "-1"], "quadrs demo: error: --duration: must be > 0"),
    (["demo", "--duration", "1e-6"], "quadrs demo: error: --duration: 1e-06 s is shorter than one step"),
    (["demo", "--duration", "1e300"], "quadrs demo: error: --duration: "),
    (["demo", "--max-rotor-force", "nan"], "quadrs demo: error: --max-rotor-force: must be finite"),
    (["demo", "--max-rotor-force", "0.1"], "quadrs demo: error: --max-rotor-force: 0.1 N per rotor cannot lift"),
    (["model", "--dt", "nan"], "quadrs model: error: --dt: must be finite"),
    (["model", "--dt", "inf"], "quadrs model: error: --dt: must be finite"),
    (["model", "--dt", "1e300"], "quadrs model: error: --dt: 1e+300 s is too large"),
    (["montecarlo", "--runs", str(2**63), "--no-progress"], "quadrs montecarlo: error: --runs: must be <= 2**63 - 1"),
    (["validity", "--horizon", "inf"], "quadrs validity: error: --horizon: must be finite"),
    (["validity", "--threshold", "nan"], "quadrs validity: error: --threshold: must be finite"),
    (["validity", "--dt", "5"], "quadrs validity: error: --dt: must be <= horizon"),
    (["validity", "--amplitudes", "0.1,nan"], "quadrs validity: error: --amplitudes: must be finite"),
    (["validity", "--amplitudes", "0.1,abc"], "quadrs validity: error: --amplitudes: expected comma-separated"),
    (["montecarlo", *QUICK, "--workers", "0"], "quadrs montecarlo: error: --workers: must be >= 1"),
    (["montecarlo", *QUICK, "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"],
     "quadrs montecarlo: error: --workers: give either a scheduler"),
    (["montecarlo", *QUICK, "--scheduler", "not-an-address"], "quadrs montecarlo: error: --scheduler: cannot start"),
    (["montecarlo", *QUICK, "--dt", "1e23"], "quadrs montecarlo: error: --dt: the LQR design"),
    (["montecarlo", *QUICK, "--threads", str(2**64)], "quadrs montecarlo: error: --threads: must be <= 2**63 - 1"),
    (["montecarlo", *QUICK, "--dt", "nan"], "quadrs montecarlo: error: --dt: must be finite"),
    (["montecarlo", *QUICK, "--dt", "inf"], "quadrs montecarlo: error: --dt: must be finite"),
    (["montecarlo", *QUICK, "--max-tilt", "nan"], "quadrs montecarlo: error: --max-tilt: must be > 0 (or inf)"),
    (["montecarlo", *QUICK, "--max-position", "-1"], "quadrs montecarlo: error: --max-position: must be > 0"),
    (["montecarlo", *QUICK, "--mass-dispersion", "nan"], "quadrs montecarlo: error: --mass-dispersion: must be"),
    (["montecarlo", *QUICK, "--position-std", "nan"], "quadrs montecarlo: error: --position-std: must be finite"),
    (["montecarlo", *QUICK, "--force-std", "-1"], "quadrs montecarlo: error: --force-std: must be >= 0"),
    (["montecarlo", *QUICK, "--torque-std", "inf"], "quadrs montecarlo: error: --torque-std: must be finite"),
    (["montecarlo", *QUICK, "--reference", "nan,0,0,0"], "quadrs montecarlo: error: --reference: must be finite"),
    (["montecarlo", *QUICK, "--seed", str(2**64)], "quadrs montecarlo: error: --seed: must be <= "),
    (["montecarlo", *QUICK, "--keep", "-1"], "quadrs montecarlo: error: --keep: must be >= 0"),
    (["montecarlo", *QUICK, "--chunk-runs", "0"], "quadrs montecarlo: error: --chunk-runs: must be >= 1"),
    (["montecarlo", *QUICK, "--control-every", "0"], "quadrs montecarlo: error: --control-every: must be >= 1"),
    (["montecarlo", *QUICK, "--bogus", "1"], "quadrs montecarlo: error: --bogus: unknown option"),
    (["montecarlo", *QUICK, "--params", "missing.toml"], "quadrs montecarlo: error: --params: cannot read"),
    (["demo", "--params", "missing.toml"], "quadrs demo: error: --params: cannot read"),
    (["montecarlo", *QUICK, "--config", "missing.toml"], "quadrs montecarlo: error: --config: cannot read"),
])
def test_bad_flags_are_one_line_naming_the_flag(no_study, capsys, tmp_path, monkeypatch, argv, prefix):
    monkeypatch.chdir(tmp_path)
    usage_error(capsys, argv + (["--out", "", "--no-plot"] if argv[0] == "montecarlo" else []), prefix)


CONFIG_CASES = [
    ('reference = "bad"', "reference: must be 4 numbers"),
    ('reference = "0,0,-1,0"', "reference: must be 4 numbers"),  # no numeric strings
    ('reference = [0, 0, "a", 0]', "reference: must be real numbers"),
    ("reference = [0, 0, 0]", "reference: must be 4 numbers"),
    ("plot = 7", "plot: must be a string"),
    ("params = 1", "params: must be a string"),  # never file descriptor 1
    ("out = false", "out: must be a string"),
    ('json = "false"', "json: must be true or false"),
    ("no_plot = 1", "no_plot: must be true or false"),
    ('no_progress = "yes"', "no_progress: must be true or false"),
    ("force = 0", "force: must be true or false"),
    ('runs = "10"', "runs: must be an integer"),
    ("runs = 10.0", "runs: must be an integer"),
    ("runs = true", "runs: must be an integer"),
    ("runs = 0", "runs: must be >= 1"),
    ('dt = "0.002"', "dt: must be a real number"),
    ("dt = nan", "dt: must be finite"),
    ("dt = true", "dt: must be a real number"),
    ("seed = -1", "seed: must be >= 0"),
    ("threads = 0", "threads: must be >= 1"),
    ("workers = 0", "workers: must be >= 1"),
    ('workers = "2"', "workers: must be an integer"),
    ("scheduler = 5", "scheduler: must be a scheduler address"),
    ("max_tilt = nan", "max_tilt: must be > 0 (or inf)"),
    ('max_tilt = "1.2"', "max_tilt: must be a number"),
    ("max_tilt = inf", None),  # allowed: the bound is off
    ("mass_dispersion = 1.5", "mass_dispersion: must be < 1.0"),
    ('mass_dispersion = "0.1"', "mass_dispersion: must be a real number"),
    ("position_std = -0.1", "position_std: must be >= 0"),
    ('plant = "quadratic"', "plant: must be one of"),
    ('preset = "dji"', "preset: unknown preset 'dji'"),
    ("preset = 1", "preset: must be a string"),
    ("layout = 3", "layout: must be a string"),
    ('layout = "h"', "layout: unknown layout"),
    ('dispersion_kind = "triangular"', "dispersion_kind: must be one of"),
]


@pytest.mark.parametrize("line,message", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_bad_config_values_name_the_file_and_key(no_study, capsys, tmp_path, monkeypatch, line, message):
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "study.toml"
    cfg.write_text(line + "\n")
    argv = ["montecarlo", *QUICK, "--config", str(cfg), "--out", "", "--no-plot"]
    if message is None:  # a valid value: the study is reached
        class Reached(Exception):
            pass

        def reached(*a, **k):
            raise Reached

        monkeypatch.setattr(montecarlo.MonteCarlo, "run", reached)
        with pytest.raises(Reached):
            main(argv)
        return
    usage_error(capsys, argv, f"quadrs montecarlo: error: {cfg}: {message}")


def test_a_bad_params_file_names_the_flag_the_file_and_the_key(no_study, capsys, tmp_path):
    v = tmp_path / "v.toml"
    v.write_text('preset = "f450"\nmass = "1"\n')
    usage_error(capsys, ["montecarlo", *QUICK, "--params", str(v), "--out", "", "--no-plot"],
                f"quadrs montecarlo: error: --params: {v}: mass: must be a real number")
    usage_error(capsys, ["model", "--params", str(v)], f"quadrs model: error: --params: {v}: mass: ")
    cfg = tmp_path / "study.toml"
    cfg.write_text(f'params = "{v}"\n')
    usage_error(capsys, ["montecarlo", *QUICK, "--config", str(cfg), "--out", "", "--no-plot"],
                f"quadrs montecarlo: error: {cfg}: params: {v}: mass: ")
    v.write_text("mass = = 1\n")
    usage_error(capsys, ["demo", "--params", str(v)], f"quadrs demo: error: --params: {v} is not valid TOML")


def test_config_switches_take_toml_booleans(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "study.toml"
    cfg.write_text('runs = 10\nsteps = 5\njson = false\nno_progress = true\nout = ""\nno_plot = true\n'
                   "reference = [0.0, 0.0, -1.0, 0.0]\n")
    assert main(["montecarlo", "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("quadrs Monte Carlo: 10 runs")  # the table, not JSON


def test_sizes_checked_by_the_study_name_the_flag(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    usage_error(capsys, ["montecarlo", "--runs", str(2**61), "--steps", "2", "--no-progress", "--out", "",
                         "--no-plot"], "quadrs montecarlo: error: --runs: ")
    usage_error(capsys, ["montecarlo", "--runs", "10", "--steps", str(2**60), "--no-progress", "--out", "",
                         "--no-plot"], "quadrs montecarlo: error: --keep: ")


def test_interrupt_is_exit_130_without_traceback(capsys, monkeypatch):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(montecarlo.MonteCarlo, "run", interrupted)
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", *QUICK, "--out", "", "--no-plot"])
    assert e.value.code == 130 and capsys.readouterr().err == "quadrs montecarlo: interrupted\n"


@pytest.mark.parametrize("argv,prefix", [
    (["demo", "--dt", "0"], "quadrs demo: error: --dt: "),
    (["demo", "--dt", "nan"], "quadrs demo: error: --dt: "),
    (["montecarlo", "--workers", "0"], "quadrs montecarlo: error: --workers: "),
])
def test_subprocess_errors_are_one_line(argv, prefix, tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadrs", *argv], capture_output=True, text=True, timeout=120,
                       stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith(prefix) and r.stderr.count("\n") == 1, r.stderr
    assert list(tmp_path.iterdir()) == []
