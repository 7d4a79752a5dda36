"""The command line: quadrs model, quadrs demo, usage errors."""

import json
import subprocess
import sys

import numpy as np
import pytest
import quadrs as qr
from quadrs.cli import main


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "quadrs", *args], capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL, cwd=cwd)


def test_model_json_matches_api(capsys):
    assert main(["model", "--preset", "crazyflie", "--dof", "6", "--dt", "0.01", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = qr.model_6dof(qr.QuadParams.preset("crazyflie")).discretize(0.01)
    np.testing.assert_array_equal(np.array(out["A"]), d.A)
    np.testing.assert_array_equal(np.array(out["B"]), d.B)
    assert out["states"][6:9] == ["phi", "theta", "psi"]


def test_model_text(capsys):
    assert main(["model", "--dof", "3", "--layout", "x"]) == 0
    text = capsys.readouterr().out
    assert "theta_dot" in text and "F4" in text and "layout 'x'" in text


def test_model_params_file(tmp_path, capsys):
    f = tmp_path / "v.toml"
    f.write_text('preset = "f450"\nmass = 1.0\n')
    assert main(["model", "--params", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["B"][5][0] == -1.0


@pytest.mark.slow
def test_demo_subprocess(tmp_path):
    r = run("demo", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "quadrs demo" in r.stdout and len(r.stdout.splitlines()) > 5
    assert (tmp_path / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.parametrize("args,prefix", [
    (["model", "--dof", "5"], "quadrs model: error: --dof: "),
    (["fly"], "quadrs: error: command: "),
    (["model", "--dt", "-1"], "quadrs model: error: --dt: "),
    (["model", "--preset", "dji"], "quadrs model: error: --preset: "),
])
def test_usage_errors(args, prefix):
    r = run(*args)
    assert r.returncode == 2
    assert r.stderr.startswith(prefix) and r.stderr.count("\n") == 1, r.stderr


def test_version():
    out = run("--version")
    assert out.returncode == 0 and out.stdout == f"quadrs {qr.__version__}\n", out
    assert qr.__version__ == qr._core.__version__
