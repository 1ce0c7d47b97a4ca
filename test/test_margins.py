"""Loop margins: closed forms, python-control, closed-loop eigenvalues and simulation."""

import math

import control as ct
import numpy as np
import pytest

from dmpc_pitch.analysis.margins import (
    closed_loop,
    closed_loop_spectral_radius,
    compensator_controller,
    dmpc_controller,
    margins,
    plant_discrete,
    scenario_loop,
)
from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.laws import design_for_rocket
from dmpc_pitch.core.params import DMPCParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.sim.closed_loop import simulate

Ts = 0.01


@pytest.mark.parametrize("k", [0.2, 0.5, 1.0])
def test_discrete_integrator_closed_form(k):
    """L = k/(z - 1): |L| = 1 at 2 sin(w Ts/2) = k, phase -(90 + w Ts/2) deg, GM = 2/k at Nyquist."""
    L = ct.ss(ct.tf([k], [1.0, -1.0], Ts))
    m = margins(L)
    wc = 2.0 / Ts * math.asin(k / 2.0)
    pm = 90.0 - math.degrees(wc * Ts / 2.0)
    assert m["w_gain_crossover_rad_s"] == pytest.approx(wc, rel=1e-4)
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-3)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wc, rel=1e-4)
    assert m["closed_loop_stable"]
    assert m["gain_margin"] == pytest.approx(2.0 / k, rel=1e-12)    # -180 deg exactly at Nyquist


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # poly method evaluates the pole at z = 1
def test_matches_python_control_on_a_low_order_loop():
    """Second-order plant with a delay sample: our grid-based margins vs stability_margins' poly method."""
    G = ct.c2d(ct.tf([4.0], [1.0, 1.2, 0.0]), Ts, "zoh") * ct.tf([1.0], [1.0, 0.0], Ts)
    L = ct.ss(G)
    gm, pm, _sm, _wpc, wgc, _ws = ct.stability_margins(ct.tf(G), method="poly")
    m = margins(L)
    assert m["gain_margin"] == pytest.approx(gm, rel=1e-4)
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-3)
    assert m["w_gain_crossover_rad_s"] == pytest.approx(wgc, rel=1e-4)


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_linear_loop_equals_simulated_loop(kind):
    """The discrete plant and controller of the margins reproduce the simulator (no saturation)."""
    amp = 0.002
    sc = Scenario(reference=ReferenceParams(amplitude_rad=amp, duration_s=5.0),
                  loop=LoopParams(controller=kind))
    r = simulate(sc)
    P = plant_discrete(sc.rocket, sc.actuator, sc.sensor, Ts)
    if kind == "dmpc":
        C = dmpc_controller(design_for_rocket(sc.rocket, sc.dmpc, sc.Ts_s))
    else:
        C = compensator_controller(sc.compensator, sc.Ts_s)
    assert np.max(np.abs(r.command_rad)) < 0.05                     # linear regime
    y = ct.forced_response(closed_loop(P, C), T=r.t_s, inputs=np.full(r.t_s.size, amp)).outputs
    np.testing.assert_allclose(r.pitch_meas_rad, y[0], atol=2e-4 * amp)
    np.testing.assert_allclose(r.rate_meas_rad_s, y[1], atol=2e-4 * np.max(np.abs(y[1])))
    np.testing.assert_allclose(r.command_rad, y[2], atol=2e-4 * np.max(np.abs(y[2])))


@pytest.mark.parametrize("kind, dmpc", [("compensator", DMPCParams()),
                                        ("dmpc", DMPCParams(Tr_s=0.2)),
                                        ("dmpc", DMPCParams(Tr_s=0.5, H=10))])
def test_delay_margin_equals_eigenvalue_crossing(kind, dmpc):
    """Bisection on the exact closed-loop poles with an extra delay gives the same margin."""
    sc = Scenario(dmpc=dmpc)
    dm = margins(scenario_loop(sc, kind))["delay_margin_s"]
    lo, hi = 0.0, 2.0 * dm
    assert closed_loop_spectral_radius(scenario_loop(sc, kind, extra_delay_s=hi)) > 1.0
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        stable = closed_loop_spectral_radius(scenario_loop(sc, kind, extra_delay_s=mid)) < 1.0
        lo, hi = (mid, hi) if stable else (lo, mid)
    assert dm == pytest.approx(lo, rel=0.02)


def _envelope_growth(kind, dmpc, extra_s):
    """Ratio of the rate's peak in the last third to the middle third (small step: linear)."""
    sc = Scenario(dmpc=dmpc, reference=ReferenceParams(amplitude_rad=1e-4, duration_s=30.0),
                  loop=LoopParams(controller=kind))
    sc = sc.with_(actuator=sc.actuator.replace(delay_s=round(sc.actuator.delay_s + extra_s, 3)))
    r = simulate(sc)
    x = r.rate_rad_s
    n = x.size // 3
    return np.max(np.abs(x[2 * n:])) / np.max(np.abs(x[n:2 * n]))


@pytest.mark.parametrize("kind, dmpc", [("compensator", DMPCParams()), ("dmpc", DMPCParams(Tr_s=0.2))])
def test_delay_margin_against_simulation(kind, dmpc):
    """Extra actuator delay below the margin: oscillation decays; above it: it grows."""
    dm = margins(scenario_loop(Scenario(dmpc=dmpc), kind))["delay_margin_s"]
    assert _envelope_growth(kind, dmpc, 0.8 * dm) < 1.0
    assert _envelope_growth(kind, dmpc, 1.25 * dm) > 1.0


def test_cldelta_factor_is_a_loop_gain():
    """With b1 from CLdelta, CLdelta scales Grb, so the gain margin scales as 1/factor."""
    sc = Scenario()
    g1 = margins(scenario_loop(sc, "compensator"))["gain_margin"]
    g2 = margins(scenario_loop(sc, "compensator", CLdelta_factor=0.7))["gain_margin"]
    assert g2 == pytest.approx(g1 / 0.7, rel=1e-6)
