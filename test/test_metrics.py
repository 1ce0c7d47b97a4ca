"""Metrics on signals with known answers (closed forms, python-control, Parseval)."""

import math

import control as ct
import numpy as np
import pytest

from dmpc_pitch.analysis.metrics import (
    dominant_frequency_hz,
    fin_metrics,
    oscillation_energy,
    spectrum,
    step_metrics,
)

DT = 1e-3


def first_order(tau=1.0, t_end=20.0, amp=1.0, t_step=0.0, y0=0.0):
    t = np.arange(0.0, t_end, DT)
    y = y0 + amp * (1.0 - np.exp(-np.clip(t - t_step, 0.0, None) / tau))
    return t, y


@pytest.mark.parametrize("tau", [0.5, 1.0, 3.0])
@pytest.mark.parametrize("amp", [0.1, -2.0])
def test_first_order_rise_and_settling(tau, amp):
    t, y = first_order(tau=tau, amp=amp, t_end=12 * tau)
    m = step_metrics(t, y, amp)
    assert m["rise_time_s"] == pytest.approx(math.log(9.0) * tau, abs=2 * DT)    # 2.197 tau
    assert m["settling_time_s"] == pytest.approx(math.log(50.0) * tau, abs=2 * DT)  # 3.912 tau
    assert m["overshoot_pct"] == 0.0
    assert m["undershoot_pct"] == 0.0
    assert m["settled"]
    # mean over the last 10 % of exp: 1 - mean(exp(-t/tau)) on [10.8 tau, 12 tau]
    tail = 1.0 - np.exp(-np.arange(10.8 * tau, 12 * tau, DT) / tau).mean()
    assert m["ss_error"] == pytest.approx(amp * (1.0 - tail), rel=1e-3)


def test_offset_and_delayed_step():
    t, y = first_order(tau=1.0, amp=0.3, t_step=5.0, y0=0.2, t_end=30.0)
    m = step_metrics(t, y, y_final_ref=0.5, y_initial=0.2, t_step_s=5.0, ss_window_s=2.0)
    assert m["rise_time_s"] == pytest.approx(math.log(9.0), abs=2 * DT)
    assert m["settling_time_s"] == pytest.approx(math.log(50.0), abs=2 * DT)
    assert m["ss_window_s"] == 2.0
    assert m["final_value"] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_closed_form(zeta):
    sys = ct.tf([1.0], [1.0, 2 * zeta, 1.0])
    t = np.arange(0.0, 60.0, DT)
    y = np.squeeze(ct.step_response(sys, T=t).outputs)
    m = step_metrics(t, y, 1.0)
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
                                               rel=1e-3)
    assert m["peak_time_s"] == pytest.approx(math.pi / math.sqrt(1 - zeta**2), abs=2 * DT)
    ref = ct.step_info(sys, T=t)
    assert m["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=2 * DT)
    assert m["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=2 * DT)


def test_unsettled_and_unreached():
    t = np.arange(0.0, 10.0, DT)
    slow = 0.5 * (1 - np.exp(-t))                    # reaches only half of the step
    m = step_metrics(t, slow, 1.0)
    assert math.isnan(m["rise_time_s"]) and math.isnan(m["settling_time_s"])
    assert not m["settled"]
    assert m["ss_error"] == pytest.approx(0.5, abs=0.01)
    osc = 1.0 + 0.5 * np.sin(2 * np.pi * t)           # never settles into 2 %
    m = step_metrics(t, osc, 1.0)
    assert not m["settled"]
    assert m["overshoot_pct"] == pytest.approx(50.0, abs=0.01)


def test_non_minimum_phase_undershoot():
    sys = ct.tf([-1.0, 1.0], [1.0, 2.0, 1.0])
    t = np.arange(0.0, 30.0, DT)
    y = np.squeeze(ct.step_response(sys, T=t).outputs)
    m = step_metrics(t, y, 1.0)
    assert m["undershoot_pct"] == pytest.approx(ct.step_info(sys, T=t)["Undershoot"], rel=1e-6)
    assert m["undershoot_pct"] > 10.0


def test_bad_input_names_the_argument():
    t = np.arange(5.0)
    with pytest.raises(ValueError, match="step"):
        step_metrics(t, t, 0.0, 0.0)
    with pytest.raises(ValueError, match="same length"):
        step_metrics(t, t[:-1], 1.0)
    with pytest.raises(ValueError, match="finite"):
        step_metrics(t, np.array([0, 1, np.nan, 1, 1.0]), 1.0)
    with pytest.raises(ValueError, match="limit_rad"):
        fin_metrics(t, t, 0.0)


def test_fin_metrics_known_signal():
    Ts = 0.01
    t = np.arange(0.0, 10.0 + Ts / 2, Ts)            # 5 whole periods, ends at u = 0
    limit = 0.05
    u = np.clip(0.1 * np.sin(2 * np.pi * 0.5 * t), -limit, limit)
    m = fin_metrics(t, u, limit)
    # |0.1 sin| >= 0.05 for 2/3 of each period: the arcsine fraction
    assert m["time_at_limit_s"] == pytest.approx(10.0 * (1 - 2 * math.asin(0.5) / math.pi),
                                                 abs=4 * Ts)
    # total variation of the clipped sine: 4 * 0.05 per period (5 periods)
    assert m["total_variation_rad"] == pytest.approx(5 * 4 * limit, rel=1e-3)
    assert m["max_abs_rad"] == limit
    assert m["fraction_at_limit"] == pytest.approx(m["time_at_limit_s"] / (10.0 + Ts))


@pytest.mark.parametrize("f_hz", [0.3, 2.0, 7.0])
def test_sinusoid_energy_above_and_below_cutoff(f_hz):
    dt, T, A = 0.01, 40.0, 0.2
    t = np.arange(0.0, T, dt)
    x = A * np.sin(2 * np.pi * f_hz * t)
    e = oscillation_energy(t, x, 1.0)
    expected = A**2 * T / 2 if f_hz > 1.0 else 0.0
    assert e == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert oscillation_energy(t, x, 0.0) == pytest.approx(np.sum(x**2) * dt, rel=1e-9)  # Parseval
    assert dominant_frequency_hz(t, x) == pytest.approx(f_hz, abs=1.0 / T)


def test_energy_splits_a_sum_of_tones():
    t = np.arange(0.0, 50.0, 0.01)
    low, high = 1.0 * np.sin(2 * np.pi * 0.3 * t), 0.1 * np.sin(2 * np.pi * 1.6 * t)
    e = oscillation_energy(t, low + high, 1.0)
    assert e == pytest.approx(np.sum(high**2) * 0.01, rel=1e-6)


def test_decaying_transient_energy_independent_of_record_length():
    def rec(T):
        t = np.arange(0.0, T, 0.01)
        return t, np.exp(-t) * np.sin(2 * np.pi * 3.0 * t)
    e20 = oscillation_energy(*rec(20.0), 1.0)
    e80 = oscillation_energy(*rec(80.0), 1.0)
    assert e20 == pytest.approx(e80, rel=1e-3)


def test_non_uniform_times_are_resampled():
    rng = np.random.default_rng(1)
    t = np.cumsum(0.01 + 1e-4 * rng.standard_normal(4000))
    x = 0.2 * np.sin(2 * np.pi * 2.0 * t)
    e = oscillation_energy(t, x, 1.0)
    assert e == pytest.approx(0.2**2 * (t[-1] - t[0]) / 2, rel=0.02)
    f, p = spectrum(t, x)
    assert f[np.argmax(p)] == pytest.approx(2.0, abs=0.1)


def test_a_spectrum_that_only_decays_has_no_dominant_frequency():
    """A decaying transient's largest bin above the cut-off sits at the band's edge: not an
    oscillation (the report said 1.02 Hz for such a DMPC step response)."""
    dt, T = 0.01, 40.0
    t = np.arange(0.0, T, dt)
    decay = 0.1 * np.exp(-t / 1.5)
    assert math.isnan(dominant_frequency_hz(t, decay, 1.0))
    ringing = decay + 0.01 * np.exp(-t / 8.0) * np.sin(2 * np.pi * 2.1 * t)
    assert dominant_frequency_hz(t, ringing, 1.0) == pytest.approx(2.1, abs=1.0 / T)
