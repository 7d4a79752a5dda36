"""``quadrs track``: a dispersed fleet tracking a figure-eight, a circle or waypoints from a file."""

import json

import numpy as np
import pytest
import quadrs as qr
from quadrs.cli import main

FAST = ["--runs", "40", "--no-progress", "--dt", "0.005"]


def test_figure8_writes_result_and_plot(tmp_path, capsys):
    out, png = tmp_path / "t.npz", tmp_path / "t.png"
    assert main(["track", "--shape", "figure8", *FAST, "--out", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "tracking (tolerance 0.1 m, 5 s of flight)" in text
    res = qr.MonteCarloResult.load(str(out))
    assert res.config["steps"] == 1000 and res.config["trajectory"]["kind"] == "Lissajous"
    assert res.tracking["rms"].shape == (40,)
    assert np.all(res.tracking["rms"] < 0.1)
    pytest.importorskip("matplotlib")
    assert png.stat().st_size > 10_000


def test_circle_and_waypoints(tmp_path, capsys):
    assert main(["track", "--shape", "circle", "--size", "1.5", "--period", "4", *FAST, "--json", "--out", "",
                 "--no-plot"]) == 0
    m = json.loads(capsys.readouterr().out)["metrics"]
    assert m["tracking_max_p99"] < 0.2
    wp = tmp_path / "wp.txt"
    wp.write_text("# x y z yaw\n0 0 -1 0\n2, 1, -1.5, 0.2\n\n4 0 -1 0.5  # the end\n")
    assert main(["track", "--shape", "waypoints", str(wp), "--speed", "2", *FAST, "--json", "--out", "",
                 "--no-plot", "--tolerance", "0.05"]) == 0
    out = json.loads(capsys.readouterr().out)["metrics"]
    assert out["tracking_time_within_p50"] > 0


@pytest.mark.parametrize("args, word", [
    (["--shape", "square"], "--shape"),
    (["--shape", "figure8", "extra.txt"], "--shape"),
    (["--shape", "waypoints"], "--shape"),
    (["--shape", "waypoints", "/no/such/file.txt"], "--shape"),
    (["--shape", "waypoints", __file__], "--shape"),
    (["--shape", "figure8", "--steps", "5000"], "--steps"),
    (["--shape", "circle", "--size", "1,2"], "--size"),
    (["--shape", "figure8", "--period", "0"], "--period"),
    (["--shape", "figure8", "--tolerance", "-1"], "--tolerance"),
    (["--runs", "10"], "--shape"),
])
def test_bad_track_flags_name_the_flag(args, word, capsys):
    with pytest.raises(SystemExit) as e:
        main(["track", "--no-progress", "--out", "", "--no-plot", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"quadrs track: error: {word}: ") and err.count("\n") == 1, err


def test_sensor_dispersion_flags(capsys):
    assert main(["montecarlo", "--runs", "20", "--steps", "20", "--no-progress", "--json", "--out", "", "--no-plot",
                 "--estimator", "kf", "--sensor-noise-dispersion", "0.2"]) == 0
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "--runs", "20", "--steps", "20", "--no-progress", "--out", "", "--no-plot",
              "--sensor-noise-dispersion", "0.2"])
    assert e.value.code == 2
    assert capsys.readouterr().err.startswith("quadrs montecarlo: error: --sensor-noise-dispersion: ")
