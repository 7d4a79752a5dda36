"""Monte Carlo dispersion of the sensors' noise and bias levels (``Dispersion.sensor_noise``,
``sensor_bias``): one factor per output and run, the filter keeping its design."""

import dataclasses

import numpy as np
import pytest
import quadrs as qr

P = qr.QuadParams.preset("f450")
DT = 0.01


def _design():
    Phi, Gamma, Qd = qr.period_model(P, DT, 1, 0.05, 5e-4)
    sens = qr.Sensors(bias=[0.01, -0.02, 0.0, 0.001, 0.0, 0.0], bias_std=0.02)
    kf = qr.kalman((Phi, Gamma), Qd, G=np.eye(12), sensors=sens)
    K = qr.dlqr(Phi, Gamma, *qr.default_weights(P))[0]
    return K, kf


def _study(kf, K, runs, dispersion, sensors=None, force_std=0.05):
    return qr.MonteCarlo(P, controller=K, estimator=kf, sensors=sensors, dt=DT, steps=150, runs=runs, seed=4,
                         dispersion=dispersion, initial=qr.InitialState(std=[0.1] * 3 + [0.0] * 9),
                         disturbance=qr.Disturbance(force_std=force_std))


def test_factors_are_drawn_per_output_and_run_and_scale_that_runs_sensors():
    K, kf = _design()
    # no force disturbance: its draws follow the dispersion's in the run's stream
    res = _study(kf, K, 16, qr.Dispersion(sensor_noise=0.3, sensor_bias=0.5), force_std=0.0).run(keep=16)
    nf, bf = res.estimation["noise_factor"], res.estimation["bias_factor"]
    assert nf.shape == bf.shape == (16, 6)
    assert np.all((nf >= 0.7) & (nf <= 1.3)) and np.all((bf >= 0.5) & (bf <= 1.5))
    assert len(np.unique(nf)) == nf.size  # one draw per output and run
    s = kf.sensors
    for i in (0, 5):
        # run i flown alone, its sensors scaled by its factors: the same bits
        sens = dataclasses.replace(s, noise=tuple(np.asarray(s.noise) * nf[i]), bias=tuple(bf[i] * np.asarray(s.bias)),
                                   bias_std=tuple(bf[i] * np.asarray(s.bias_std)))
        one = _study(kf, K, i + 1, qr.Dispersion(), sensors=sens, force_std=0.0).run(keep=i + 1)
        np.testing.assert_array_equal(one.trajectories[i], res.trajectories[i])
        np.testing.assert_array_equal(one.estimation["trajectories"][i], res.estimation["trajectories"][i])


def test_zero_widths_draw_nothing_and_other_draws_keep_their_runs():
    K, kf = _design()
    a = _study(kf, K, 24, qr.Dispersion(mass=0.1)).run(keep=0)
    b = _study(kf, K, 24, qr.Dispersion(mass=0.1, sensor_noise=0.2)).run(keep=0)
    assert "noise_factor" not in a.estimation
    for k in ("mass", "inertia", "x0"):
        np.testing.assert_array_equal(a.samples[k], b.samples[k])  # drawn after the vehicle and start
    assert not np.array_equal(a.estimation["rms"], b.estimation["rms"])


def test_dispersed_sensor_study_round_trips_files_and_is_thread_independent(tmp_path):
    K, kf = _design()
    mc = _study(kf, K, 300, qr.Dispersion(sensor_noise=0.2, sensor_bias=0.2, kind="normal"))
    a, b = mc.run(keep=2, threads=1), mc.run(keep=2, threads=2, chunk_runs=1)
    np.testing.assert_array_equal(a.estimation["noise_factor"], b.estimation["noise_factor"])
    np.testing.assert_array_equal(a.estimation["nees"], b.estimation["nees"])
    c = qr.MonteCarloResult.load(a.save(str(tmp_path / "s.npz")))
    np.testing.assert_array_equal(c.estimation["bias_factor"], a.estimation["bias_factor"])
    again = qr.MonteCarlo.from_result(c).run(keep=2)
    np.testing.assert_array_equal(again.estimation["noise_factor"], a.estimation["noise_factor"])


def test_sensor_dispersion_needs_an_estimator_and_a_valid_width():
    with pytest.raises(ValueError, match=r"^dispersion.sensor_noise: the study has no sensors"):
        qr.MonteCarlo(P, steps=10, runs=8, dispersion=qr.Dispersion(sensor_noise=0.1))
    with pytest.raises(ValueError, match=r"^dispersion.sensor_bias: "):
        qr.Dispersion(sensor_bias=1.5)


def test_sensor_factors_in_the_xarray_dataset():
    pytest.importorskip("xarray")
    K, kf = _design()
    res = _study(kf, K, 8, qr.Dispersion(sensor_noise=0.2)).run(keep=0)
    np.testing.assert_array_equal(res.to_xarray().sensor_noise_factor.values, res.estimation["noise_factor"])
