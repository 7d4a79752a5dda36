"""The validity study: linear model versus the nonlinear Newton–Euler model."""

import argparse
import json
import math
import sys

import numpy as np
import pytest

import quadrs as qr
from quadrs.validity import DEFAULT_AMPLITUDES, ValidityResult, configure_parser, main, validity

F450 = qr.QuadParams.preset("f450")
G = F450.g


def parse(*argv):
    return configure_parser(argparse.ArgumentParser(prog="quadrs validity")).parse_args(list(argv))


@pytest.mark.parametrize("mode", ["tilt", "doublet"])
@pytest.mark.parametrize("axis", ["pitch", "roll", "both"])
def test_error_grows_with_amplitude(mode, axis):
    amps = [0.05, 0.2, 0.5, 0.8, 1.2]
    r = validity(F450, amps, mode=mode, horizon=1.0, dt=2e-3, axis=axis)  # no rotor saturation
    assert isinstance(r, ValidityResult)
    for name in ("pos_err_max", "pos_err_rms", "vert_err_max", "pos_rel"):
        v = getattr(r, name)
        assert np.all(np.diff(v) > 0), (name, v)
    assert np.all(r.status == "ok") and not np.any(r.saturated_steps)
    assert r.x_linear.shape == r.x_nonlinear.shape == (5, r.steps + 1, 12)
    if axis == "both" and mode == "doublet":  # the only case with coupled rotation
        assert np.all(np.diff(r.att_err_max) > 0)
    else:  # a single-axis rotation from rest is linear in both models
        assert np.all(r.att_err_max < 1e-12)


@pytest.mark.parametrize("mode,axis", [("tilt", "pitch"), ("tilt", "both"), ("doublet", "roll"), ("doublet", "both")])
def test_second_order_at_small_amplitude(mode, axis):
    r = validity(F450, [1e-3, 5e-4], mode=mode, horizon=0.5, dt=1e-3, axis=axis)
    assert np.all(r.pos_rel < 1e-3)
    # The linear model is exact to first order: halving the amplitude quarters the error.
    assert r.pos_err_max[0] / r.pos_err_max[1] == pytest.approx(4.0, rel=1e-3)
    assert r.pos_rel[0] / r.pos_rel[1] == pytest.approx(2.0, rel=1e-3)
    if mode == "doublet" and axis == "both":
        assert r.att_rel[0] < 1e-3
        assert r.att_err_max[0] / r.att_err_max[1] == pytest.approx(4.0, rel=1e-2)


@pytest.mark.parametrize("axis", ["pitch", "roll", "both"])
def test_tilt_closed_forms(axis):
    amps = np.array([0.05, 0.5, 1.0, 1.5])
    r = validity(F450, amps, mode="tilt", horizon=0.75, dt=1e-3, axis=axis)
    t = r.t
    assert t[-1] == pytest.approx(0.75)
    half_t2 = 0.5 * t**2
    phi = amps if axis in ("roll", "both") else np.zeros_like(amps)
    theta = amps if axis in ("pitch", "both") else np.zeros_like(amps)
    xl, xn = r.x_linear, r.x_nonlinear

    def close(got, want):
        scale = np.max(np.abs(want)) if np.any(want) else 1.0
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * scale)

    # Linear: x'' = -g theta0, y'' = g phi0, z'' = 0, attitude held.
    close(xl[..., 0], -G * theta[:, None] * half_t2)
    close(xl[..., 1], G * phi[:, None] * half_t2)
    close(xl[..., 2], np.zeros_like(xl[..., 2]))
    # Nonlinear with thrust m g and fixed tilt: a = [0, 0, g] - g R e3.
    close(xn[..., 0], -G * (np.sin(theta) * np.cos(phi))[:, None] * half_t2)
    close(xn[..., 1], G * np.sin(phi)[:, None] * half_t2)
    close(xn[..., 2], G * (1 - np.cos(theta) * np.cos(phi))[:, None] * half_t2)
    for k, ang in ((6, phi), (7, theta)):
        close(xl[..., k], np.broadcast_to(ang[:, None], xl[..., k].shape))
        close(xn[..., k], np.broadcast_to(ang[:, None], xn[..., k].shape))
    # The error metrics from the closed form (the error grows like t^2, max at the end).
    lin = np.stack([-theta, phi, 0 * phi], 1)
    nl = np.stack([-np.sin(theta) * np.cos(phi), np.sin(phi), 1 - np.cos(theta) * np.cos(phi)], 1)
    e = np.linalg.norm(lin - nl, axis=1)
    np.testing.assert_allclose(r.pos_err_max, G * e * half_t2[-1], rtol=1e-9)
    np.testing.assert_allclose(r.pos_rel, e / np.linalg.norm(lin, axis=1), rtol=1e-9)
    np.testing.assert_allclose(r.pos_err_rms, G * e * np.sqrt(np.mean(half_t2**2)), rtol=1e-9)
    np.testing.assert_allclose(r.vert_err_max, G * (1 - np.cos(theta) * np.cos(phi)) * half_t2[-1], rtol=1e-9)


@pytest.mark.parametrize("axis", ["pitch", "roll", "both"])
def test_doublet_linear_peak_is_the_amplitude(axis):
    amps = np.array([0.1, 0.7])
    r = validity(F450, amps, mode="doublet", horizon=0.5, dt=1.1e-3, axis=axis)  # 455 steps, not a multiple of 4
    idx = {"pitch": [7], "roll": [6], "both": [6, 7]}[axis]
    for k in idx:
        np.testing.assert_allclose(np.abs(r.x_linear[..., k]).max(axis=1), amps, rtol=1e-9)
        # held at the peak after the doublet
        np.testing.assert_allclose(r.x_linear[:, -1, k], amps, rtol=1e-9)
    np.testing.assert_allclose(r.lin_att_peak, amps * math.sqrt(len(idx)), rtol=1e-9)
    # the torque is on the requested axis only, zero after half the horizon
    tau = r.torque
    assert np.all(tau[:, 0] > 0) == (axis != "pitch") and np.all(tau[:, 1] > 0) == (axis != "roll")


def test_table_and_verdict_have_the_numbers():
    r = validity(F450, [0.1, 0.3, 0.5], horizon=1.0, dt=1e-3)
    table = r.table()
    assert len(table.splitlines()) == 3 + 3 + 1
    for j, a in enumerate(r.amplitudes):
        row = table.splitlines()[3 + j]
        assert row.split()[0] == f"{a:.4g}"
        assert f"{r.pos_err_max[j]:.4g}" in row and f"{r.pos_err_rms[j]:.4g}" in row
        assert f"{100 * r.pos_rel[j]:.3g}%" in row
    assert "> 10%" in table.splitlines()[-2]  # 0.5 rad exceeds 10 %
    v = r.verdict()
    assert r.first_exceeding() == 0.3
    assert "first exceeds 10% at 0.3 rad" in v
    assert f"{100 * r.pos_rel[2]:.3g}%" in v and f"{r.pos_err_max[2]:.3g} m" in v
    assert "does not hold at 0.5 rad" in v
    assert 0.1 < r.crossing() < 0.3
    # closed form of the crossing: sqrt((a - sin a)^2 + (1 - cos a)^2) / a = 0.1 near a = 0.2
    assert r.crossing() == pytest.approx(0.2, abs=0.01)
    # a looser tolerance: the claim holds
    loose = validity(F450, [0.1, 0.3, 0.5], horizon=1.0, dt=1e-3, threshold=0.3)
    assert loose.first_exceeding() is None
    assert "holds at 0.5 rad" in loose.verdict() and "stays within 30%" in loose.verdict()
    # 0.5 rad not in the sweep: interpolated between neighbours; outside the sweep: cannot judge
    assert "(interpolated)" in validity(F450, [0.4, 0.6], horizon=0.5).verdict()
    assert "cannot be judged" in validity(F450, [0.1, 0.2], horizon=0.5).verdict()


def test_doublet_table_has_torque_and_saturation_note():
    cf = qr.QuadParams.preset("crazyflie")  # max rotor force 0.1125 N: a fast doublet saturates
    r = validity(cf, [0.1, 1.0], mode="doublet", horizon=0.2, dt=1e-3)
    assert r.saturated_steps[0] == 0 and r.saturated_steps[1] > 0
    table = r.table()
    assert "tau [N m]" in table and f"{r.torque[0, 1]:.3g}" in table
    assert f"saturated {r.saturated_steps[1]} steps" in table
    assert "clipped at 1 rad" in r.verdict()


def test_defaults_and_to_dict_json():
    r = validity(F450, horizon=0.2, dt=1e-3)
    np.testing.assert_array_equal(r.amplitudes, DEFAULT_AMPLITUDES)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["mode"] == "tilt" and d["axis"] == "pitch" and d["steps"] == 200
    assert d["amplitudes"] == list(DEFAULT_AMPLITUDES)
    assert d["pos_rel"] == pytest.approx(r.pos_rel.tolist(), rel=1e-15)
    assert d["paper_claim_holds"] is False and d["at_paper_limit"]["pos_rel"] == pytest.approx(r.pos_rel[5])
    assert d["verdict"] == r.verdict() and d["params"]["mass"] == F450.mass


def test_main_text(capsys):
    assert main(parse("--amplitudes", "0.1,0.5", "--horizon", "0.5")) == 0
    out = capsys.readouterr().out
    assert "quadrs validity: f450" in out and "pos rel" in out and "paper's claim" in out
    r = validity(F450, [0.1, 0.5], horizon=0.5)
    assert r.table() in out and r.verdict() in out


def test_main_json_and_params_file(tmp_path, capsys):
    f = tmp_path / "v.toml"
    f.write_text('preset = "f450"\nmass = 1.0\n')
    args = parse("--params", str(f), "--mode", "doublet", "--axis", "roll", "--amplitudes", "0.2, 0.4",
                 "--horizon", "0.4", "--dt", "2e-3", "--threshold", "0.05", "--json")
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["params"]["mass"] == 1.0 and d["mode"] == "doublet" and d["axis"] == "roll"
    assert d["amplitudes"] == [0.2, 0.4] and d["threshold"] == 0.05 and d["steps"] == 200
    assert d["vehicle"] == str(f)


def test_main_layout_and_plot(tmp_path, capsys):
    # single-axis tilt: the attitude error is 0 and is left off the log plot (no warning)
    png = tmp_path / "v.png"
    assert main(parse("--preset", "crazyflie", "--layout", "x", "--amplitudes", "0.1,0.3", "--horizon", "0.3",
                      "--plot", str(png))) == 0
    assert "layout 'x'" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_writes_png(tmp_path):
    r = validity(F450, [0.05, 0.2, 0.5], mode="doublet", horizon=0.4, axis="both")
    path = tmp_path / "both.png"
    assert r.plot(path) == path
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_plot_without_matplotlib(tmp_path, monkeypatch):
    r = validity(F450, [0.1], horizon=0.1)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError, match=r"pip install 'quadrs\[plot\]'"):
        r.plot(tmp_path / "x.png")


@pytest.mark.parametrize(
    "kwargs,exc,name",
    [
        (dict(amplitudes=[0.1, float("nan")]), ValueError, "amplitudes"),
        (dict(amplitudes=[0.1, np.inf]), ValueError, "amplitudes"),
        (dict(amplitudes=[0.0]), ValueError, "amplitudes"),
        (dict(amplitudes=[-0.1]), ValueError, "amplitudes"),
        (dict(amplitudes=[1.6]), ValueError, "amplitudes"),
        (dict(amplitudes=[]), ValueError, "amplitudes"),
        (dict(amplitudes=[[0.1, 0.2]]), ValueError, "amplitudes"),
        (dict(amplitudes="0.1"), TypeError, "amplitudes"),
        (dict(amplitudes=[True]), TypeError, "amplitudes"),
        (dict(amplitudes=[0.1j]), TypeError, "amplitudes"),
        (dict(horizon=0.0), ValueError, "horizon"),
        (dict(horizon=-1.0), ValueError, "horizon"),
        (dict(horizon=float("inf")), ValueError, "horizon"),
        (dict(horizon="two"), TypeError, "horizon"),
        (dict(dt=0.0), ValueError, "dt"),
        (dict(dt=-1e-3), ValueError, "dt"),
        (dict(dt=3.0), ValueError, "dt"),
        (dict(dt=None), TypeError, "dt"),
        (dict(mode="step"), ValueError, "mode"),
        (dict(axis="yaw"), ValueError, "axis"),
        (dict(threshold=0.0), ValueError, "threshold"),
        (dict(threshold=float("nan")), ValueError, "threshold"),
        (dict(mode="doublet", horizon=3e-3, dt=1e-3), ValueError, "dt"),
    ],
)
def test_bad_arguments(kwargs, exc, name):
    with pytest.raises(exc, match=rf"^{name}:"):
        validity(F450, **{"amplitudes": [0.1], **kwargs})


def test_bad_params_and_cli_amplitudes(capsys):
    with pytest.raises(TypeError, match="^p:"):
        validity("f450")
    with pytest.raises(SystemExit):
        parse("--amplitudes", "0.1,abc")
    assert "--amplitudes" in capsys.readouterr().err
    with pytest.raises(ValueError, match="^--amplitudes:"):  # the CLI names its flags
        main(parse("--amplitudes", "0.1,2.0"))
