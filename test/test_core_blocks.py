"""Blocks: exact discretization, delay, limits, parameter validation, no ROS in the core."""

import math
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from checkout import ROOT

from dmpc_pitch.core.actuator import Actuator, actuator_tf
from dmpc_pitch.core.body_linear import body_rate_tf, coefficients
from dmpc_pitch.core.delay import TransportDelay, split_delay_matrices
from dmpc_pitch.core.limits import clamp_fin, clamp_fin_array
from dmpc_pitch.core.lti import LTIBlock, StateSpace, discretize
from dmpc_pitch.core.params import (
    ActuatorParams,
    DMPCParams,
    ParameterError,
    RocketParams,
    SensorParams,
    TimingParams,
)
from dmpc_pitch.core.sensor import RateSensor, sensor_tf

P = RocketParams()


def test_core_never_imports_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None; sys.modules['std_msgs'] = None;"
            "sys.modules['sensor_msgs'] = None;"
            "import pkgutil, importlib, dmpc_pitch.core, dmpc_pitch.sim, dmpc_pitch.analysis,"
            " dmpc_pitch.repro, dmpc_pitch.config, dmpc_pitch.timing;"
            "[importlib.import_module(m.name)"
            " for p in (dmpc_pitch.core, dmpc_pitch.config, dmpc_pitch.timing, dmpc_pitch.sim,"
            " dmpc_pitch.analysis, dmpc_pitch.repro)"
            " for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(ROOT))


def test_body_coefficients_closed_form():
    c = coefficients(P)
    q = 0.5 * 1.225 * 75.0 ** 2
    qS = q * 0.12566
    CMa = 23.5 * -0.0921 / 3.386
    assert c.a0 == pytest.approx(-qS * CMa * 3.386 / 253.1, rel=1e-12)
    assert c.b1 == pytest.approx(qS * 3.0197 * -0.8285 / 253.1, rel=1e-12)
    assert c.b0 == pytest.approx(qS ** 2 * 3.0197 / (260 * 75 * 253.1) * (23.5 * -0.8285 + CMa * 3.386))
    printed = coefficients(P.replace(b1_reading="CLalpha"))
    assert printed.b1 / c.b1 == pytest.approx(23.5 / 3.0197)


@pytest.mark.parametrize("hold", ["zoh", "foh"])
@pytest.mark.parametrize("dt", [1e-3, 5e-3, 1e-2])
@pytest.mark.parametrize("tf", [actuator_tf(ActuatorParams()), sensor_tf(SensorParams()), body_rate_tf(P)])
def test_discretization_keeps_dc_gain_and_poles(tf, dt, hold):
    ss = StateSpace.from_tf(*tf)
    Phi, G0, G1 = discretize(ss, dt, hold)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Phi)),
                               np.sort_complex(np.exp(np.linalg.eigvals(ss.A) * dt)), rtol=1e-9)
    dc_d = (ss.C @ np.linalg.solve(np.eye(ss.n) - Phi, G0 + G1) + ss.D).item()
    assert dc_d == pytest.approx(ct.dcgain(ct.tf(*tf)), rel=1e-9)


def test_zoh_step_matches_python_control():
    ss = StateSpace.from_tf(*actuator_tf(ActuatorParams()))
    b = LTIBlock(ss, "zoh")
    t = np.arange(0, 0.3, 1e-3)
    y = [b.step(int(round(ti * 1e9)), 1.0)[0] for ti in t]
    ref = ct.step_response(ct.c2d(ct.ss(ss.A, ss.B, ss.C, ss.D), 1e-3), T=t).outputs
    # the block's input switches to 1 at t=0, so its output lags one sample like ct's step
    np.testing.assert_allclose(np.r_[0.0, y[:-1]][1:], np.squeeze(ref)[:-1], atol=1e-12)


def test_foh_ramp_is_exact():
    """A ramp input is linear between samples, so FOH must equal the exact solution."""
    ss = StateSpace.from_tf(*sensor_tf(SensorParams()))
    b = LTIBlock(ss, "foh")
    t = np.arange(0, 0.2, 5e-3)
    y = np.array([b.step(int(round(ti * 1e9)), ti)[0] for ti in t])
    ref = ct.forced_response(ct.ss(ss.A, ss.B, ss.C, ss.D), T=np.linspace(0, t[-1], 20001),
                             inputs=np.linspace(0, t[-1], 20001))
    np.testing.assert_allclose(y, np.interp(t, ref.time, np.squeeze(ref.outputs)), atol=2e-9)


def test_transport_delay_is_exact_on_a_staircase():
    d = TransportDelay(15_000_000)
    for k in range(5):
        d.push(k * 10_000_000, float(k + 1))
    # value k+1 issued at 10k ms is in effect on [10k + 15, 10k + 25) ms
    got = [d.value_at(t * 1_000_000) for t in range(0, 60)]
    want = [0.0] * 15 + [1.0] * 10 + [2.0] * 10 + [3.0] * 10 + [4.0] * 10 + [5.0] * 5
    assert got == want


def test_split_delay_equals_fine_simulation():
    """x(k+1) = Phi x + G_old u(k-2) + G_new u(k-1) equals 1 ms stepping with the delay line."""
    ss = StateSpace.from_tf(*body_rate_tf(P))
    Phi, G_old, G_new, m = split_delay_matrices(ss, 0.01, 0.015)
    assert m == 1
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, 40)
    x = np.zeros(ss.n)
    hist = [0.0, 0.0]
    fine = LTIBlock(ss, "zoh")
    dl = TransportDelay(15_000_000)
    for k in range(40):
        dl.push(k * 10_000_000, u[k])
        x = Phi @ x + G_old[:, 0] * hist[1] + G_new[:, 0] * hist[0]
        hist = [u[k], hist[0]]
        for j in range(1, 11):
            t = k * 10_000_000 + j * 1_000_000
            fine.step(t, dl.value_at(t))
        np.testing.assert_allclose(fine.x, x, atol=1e-12)


def test_actuator_limits_the_command():
    a = Actuator(ActuatorParams())
    assert a.command(0, 0.3) == 0.05
    assert a.command(10_000_000, -7.0) == -0.05
    assert a.command(20_000_000, math.nan) == 0.0
    assert a.command(30_000_000, math.inf) == 0.0          # core.limits: non-finite -> 0 here


@pytest.mark.parametrize("u, safe, expected", [
    (0.3, 0.0, 0.05), (-7.0, 0.0, -0.05), (0.01, 0.0, 0.01), (math.nan, 0.02, 0.02),
    (math.inf, 0.02, 0.02), (-math.inf, -0.01, -0.01),
])
def test_one_clamp_one_rule_for_non_finite(u, safe, expected):
    """The one clamp: within +-limit, and a non-finite value gives the given safe value."""
    assert clamp_fin(u, 0.05, safe) == expected
    arr = np.array([u, 0.0])
    assert clamp_fin_array(arr, 0.05, safe)[0] == expected


def test_sensor_pitch_is_integrated_measured_rate():
    s = RateSensor(SensorParams())
    t = np.arange(1, 2001) * 1_000_000
    out = np.array([s.step(int(ti), 0.2) for ti in t])
    # after the sensor settles the pitch grows at the measured rate, 0.2 rad/s
    assert out[-1, 0] == pytest.approx(0.2, rel=1e-6)
    assert (out[-1, 1] - out[-1001, 1]) == pytest.approx(0.2 * 1.0, rel=1e-6)


@pytest.mark.parametrize("cls, field, value, words", [
    (RocketParams, "m_kg", -260.0, "m_kg"),
    (RocketParams, "rho_kg_m3", math.nan, "finite"),
    (DMPCParams, "H", 0, "H"),
    (TimingParams, "rate_hz", 0.0, "rate_hz"),
    (TimingParams, "rate_hz", -100.0, "rate_hz"),
    (TimingParams, "physics_rate_hz", 250.0, "multiple"),
    (ActuatorParams, "limit_rad", math.inf, "limit_rad"),
    (DMPCParams, "ar_reading", "exp(-Tr)", "ar_reading"),
    (DMPCParams, "H", 2.5, "integer"),
])
def test_bad_configuration_names_the_field(cls, field, value, words):
    with pytest.raises(ParameterError) as e:
        cls(**{field: value})
    assert field in str(e.value) and words in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_parameter_is_refused():
    with pytest.raises(ParameterError, match="unknown parameter"):
        RocketParams.from_dict({"mass": 3.0})


# --------------------------------------------------------------------------------------
# core.lti's conversions are scipy.signal's (written out to keep scipy.signal out of the
# node processes' start-up)
# --------------------------------------------------------------------------------------
def _random_tf(rng, order: int, proper: str):
    """num/den with stable poles (real, or a complex pair), den not monic."""
    poles = list(-rng.uniform(0.5, 50.0, order))
    if order >= 2 and rng.random() < 0.5:
        re, im = -rng.uniform(0.5, 20.0), rng.uniform(0.5, 30.0)
        poles[:2] = [complex(re, im), complex(re, -im)]
    den = np.real(np.poly(poles)) * rng.uniform(0.2, 5.0)
    n_num = {"strict": order, "biproper": order + 1, "low": max(1, order - 1)}[proper]
    return rng.normal(size=n_num) * rng.uniform(0.1, 100.0), den


@pytest.mark.parametrize("seed", range(12))
def test_lti_conversions_equal_scipy_signal(seed):
    """tf2ss, ss2tf and cont2discrete (zoh, foh, tustin) against scipy.signal on random
    single-input systems of order 1-4, proper and strictly proper."""
    import scipy.signal

    from dmpc_pitch.core import lti

    rng = np.random.default_rng(seed)
    order = 1 + seed % 4
    num, den = _random_tf(rng, order, ("strict", "biproper", "low")[seed % 3])
    ours, ref = lti.tf2ss(num, den), scipy.signal.tf2ss(num, den)
    for a, b in zip(ours, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
    A, B, C, D = ref
    for a, b in zip(lti.ss2tf(A, B, C, D), scipy.signal.ss2tf(A, B, C, D), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))
    dt = rng.uniform(1e-3, 2e-2)
    for method in ("zoh", "foh", "tustin", "bilinear"):
        got, want = lti.cont2discrete(ref, dt, method), scipy.signal.cont2discrete(ref, dt, method=method)
        for a, b in zip(got[:4], want[:4], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=method)
        assert got[4] == want[4]


def test_lti_conversion_bad_input():
    from dmpc_pitch.core import lti

    with pytest.raises(ValueError, match="improper"):
        lti.tf2ss([1.0, 2.0, 3.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="denominator"):
        lti.tf2ss([1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="expected one of"):
        lti.cont2discrete(lti.tf2ss([1.0], [1.0, 1.0]), 0.01, "impulse")


def test_node_processes_do_not_import_scipy_signal():
    """The node modules start without scipy.signal, scipy.stats, python-control or
    matplotlib (each costs a second or more of every node process's start-up)."""
    import subprocess
    import sys

    from dmpc_pitch.config.kinds import NODE_KINDS

    heavy = ("scipy.signal", "scipy.stats", "control", "matplotlib")
    code = ("import importlib, sys\n"
            f"for m in {[k.module for k in NODE_KINDS.values()]!r}: importlib.import_module(m)\n"
            f"print(' '.join(h for h in {heavy!r} if h in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"a node module imports {out.stdout.strip()}"
