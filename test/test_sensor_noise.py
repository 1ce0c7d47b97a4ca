"""Sensor noise (core/sensor.py SensorNoise): the figures a datasheet gives become the
per-sample statistics, none means the inputs unchanged, and the offline simulators apply it
once per sample, seeded."""

import numpy as np
import pytest

from dmpc_pitch.config.scenario import Scenario
from dmpc_pitch.core.params import ParameterError, SensorParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.core.sensor import SensorNoise
from dmpc_pitch.sim.closed_loop import simulate

BMI088 = dict(rate_noise_density=2.44e-4, rate_bias_rad_s=0.0175)


def test_noise_statistics_follow_the_density_and_the_sample_rate():
    n = 40000
    for fs in (100.0, 400.0):
        noise = SensorNoise(SensorParams(**BMI088, pitch_noise_rad=1e-3, noise_seed=4), fs)
        x = np.array([noise.apply(0.1, -0.2) for _ in range(n)])
        rate, pitch = x[:, 0] - 0.1, x[:, 1] + 0.2
        sigma = 2.44e-4 * np.sqrt(fs / 2.0)
        assert np.mean(rate) == pytest.approx(0.0175, abs=4 * sigma / np.sqrt(n))
        assert np.std(rate) == pytest.approx(sigma, rel=0.03)
        assert np.mean(pitch) == pytest.approx(0.0, abs=4e-3 / np.sqrt(n))
        assert np.std(pitch) == pytest.approx(1e-3, rel=0.03)
        assert abs(np.corrcoef(rate[1:], rate[:-1])[0, 1]) < 0.03          # white


def test_no_noise_gives_the_inputs_back():
    noise = SensorNoise(SensorParams(), 100.0)
    assert not noise.active
    assert noise.apply(0.123, -0.456) == (0.123, -0.456)
    # a bias alone is noise too: exact, no draw needed to see it
    assert SensorNoise(SensorParams(rate_bias_rad_s=0.01), 100.0).apply(0.1, 0.2) == (0.11, 0.2)


def test_the_simulator_applies_it_once_per_sample_seeded():
    """The paper's DMPC does not read the rate (its commands are those of a quiet run); with
    the estimator it does, seeded."""
    from dmpc_pitch.core.params import DMPCParams

    ref = ReferenceParams(kind="step", amplitude_rad=0.1, duration_s=3.0)
    sens = SensorParams(**BMI088, noise_seed=5)
    paper = dict(reference=ref)
    quiet = simulate(Scenario(**paper), duration_s=3.0)
    noisy = simulate(Scenario(**paper, sensor=sens), duration_s=3.0)
    assert np.array_equal(noisy.command_rad, quiet.command_rad)
    est = dict(reference=ref, dmpc=DMPCParams(estimator="poles", estimator_omega_rad_s=3.0))
    quiet = simulate(Scenario(**est), duration_s=3.0)
    a = simulate(Scenario(**est, sensor=sens), duration_s=3.0)
    b = simulate(Scenario(**est, sensor=sens), duration_s=3.0)
    assert np.array_equal(a.command_rad, b.command_rad)                    # seeded
    assert not np.array_equal(a.command_rad, quiet.command_rad)
    # the recorded measured rate is what the controller saw: the bias is in it
    assert np.mean(a.rate_meas_rad_s - a.rate_rad_s) == pytest.approx(0.0175, abs=2e-3)


def test_noise_parameters_are_checked():
    with pytest.raises(ParameterError, match="rate_noise_density"):
        SensorParams(rate_noise_density=-1.0)
    with pytest.raises(ParameterError, match="pitch_noise_rad"):
        SensorParams(pitch_noise_rad=2.0)
