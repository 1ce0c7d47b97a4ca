"""The batch simulator with a plant per run (density, airspeed, actuator bandwidth, extra
loop delay) equals the scalar simulator run by run; the model-error filter of the DMPC."""

import numpy as np
import pytest

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.dmpc import DMPC
from dmpc_pitch.core.laws import design_for_rocket
from dmpc_pitch.core.params import ActuatorParams, DMPCParams, ParameterError, RocketParams, TimingParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.sim.batch import FIELDS, simulate_batch, simulate_plants
from dmpc_pitch.sim.closed_loop import simulate

STEPS = ReferenceParams(kind="steps", step_times_s=(0.0, 2.0), step_values_rad=(0.25, -0.05))
TIMING = TimingParams(physics_rate_hz=400.0)


def _assert_runs_equal_scalar(sc, rockets, actuators, duration_s, rtol=1e-11):
    r = simulate_plants(sc, rockets, actuators, duration_s=duration_s)
    for b, rocket in enumerate(rockets):
        # the controller stays designed on the scenario's model (not the run's rocket)
        run_sc = sc.with_(rocket=rocket, actuator=actuators[b] if actuators else sc.actuator,
                          design_rocket=sc.nominal_design_rocket())
        s = simulate(run_sc, duration_s=duration_s)
        for f in FIELDS:
            want, got = getattr(s, f), getattr(r, f)[b]
            err = np.max(np.abs(got - want)) / max(np.max(np.abs(want)), 1e-300)
            assert err <= rtol, f"run {b}, {f}: relative error {err:.3g}"
    return r


def _plants():
    base = RocketParams()
    rockets = [base.replace(rho_kg_m3=0.8, CLalpha_factor=0.7), base.replace(u_m_s=90.0),
               base.replace(rho_kg_m3=1.4, u_m_s=60.0, CLdelta_factor=1.3), base]
    a0 = ActuatorParams()
    slow = a0.replace(omega_rad_s=0.6 * a0.omega_rad_s, tau_lead_s=a0.tau_lead_s / 0.6,
                      tau_lag_s=a0.tau_lag_s / 0.6)
    acts = [a0.replace(delay_s=0.0225), slow,
            a0.replace(delay_s=0.0375, omega_rad_s=1.3 * a0.omega_rad_s), a0]
    return rockets, acts


@pytest.mark.parametrize("controller, Tf", [("dmpc", 0.0), ("dmpc", 0.4), ("compensator", 0.0)])
def test_plant_per_run_equals_scalar(controller, Tf):
    """Density, airspeed, actuator bandwidth and an extra delay per run; the controller's
    model delay stays the nominal 15 ms (the extra delay is unknown to it)."""
    sc = Scenario(reference=STEPS, loop=LoopParams(controller=controller), timing=TIMING,
                  dmpc=DMPCParams(Tr_s=0.4, model_error_filter_s=Tf))
    rockets, acts = _plants()
    r = _assert_runs_equal_scalar(sc, rockets, acts, 4.0)
    assert np.any(np.abs(r.command_rad) == r.limit_rad)          # the limit was active
    # the runs differ (the variations are real)
    assert np.min([np.max(np.abs(r.pitch_rad[b] - r.pitch_rad[3])) for b in range(3)]) > 1e-4


def test_rockets_only_and_factors_agree_with_simulate_batch():
    sc = Scenario(reference=STEPS, timing=TIMING)
    a, d = [0.6, 1.4, 1.0], [1.4, 0.6, 1.0]
    r1 = simulate_batch(sc, a, d, duration_s=2.0)
    r2 = simulate_plants(sc, [sc.rocket.varied(x, y) for x, y in zip(a, d, strict=True)], duration_s=2.0)
    r3 = simulate_plants(sc, [sc.rocket.varied(x, y) for x, y in zip(a, d, strict=True)], [sc.actuator] * 3,
                         duration_s=2.0)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(r1, f), getattr(r2, f))
        np.testing.assert_array_equal(getattr(r1, f), getattr(r3, f))   # equal actuators: shared path
    np.testing.assert_array_equal(r2.CLalpha_factors, a)


@pytest.mark.parametrize("acts, match", [
    ([ActuatorParams(delay_s=0.016), ActuatorParams()], "run 0 .*divides the actuator delay"),
    ([ActuatorParams(), ActuatorParams(limit_rad=0.1)], "run 1 .*limit_rad"),
    ([ActuatorParams(), ActuatorParams(tau_lag_s=0.0, tau_lead_s=0.0)], "run 1 .*same order"),
    ([ActuatorParams()], "one per run"),
])
def test_bad_per_run_actuators_are_named(acts, match):
    sc = Scenario(timing=TIMING)
    with pytest.raises(ParameterError, match=match):
        simulate_plants(sc, [RocketParams(), RocketParams()], acts, duration_s=0.1)


# --------------------------------------------------------------------------------------
# The model-error filter (core/dmpc.py)
# --------------------------------------------------------------------------------------
def test_filter_off_is_the_paper_law():
    """Tf = 0 gives the very same linear form (no extra state)."""
    p = DMPCParams(Tr_s=0.5)
    d0 = design_for_rocket(RocketParams(), p, 0.01)
    d1 = design_for_rocket(RocketParams(), p.replace(model_error_filter_s=0.0), 0.01)
    f0, f1 = DMPC(d0, 0.05).form, DMPC(d1, 0.05).form
    for name in ("L", "d", "M", "N", "E"):
        np.testing.assert_array_equal(getattr(f0, name), getattr(f1, name))
    assert d1.af == 0.0


@pytest.mark.parametrize("Tf", [0.05, 0.5, 3.0])
def test_filtered_kernel_equals_the_law_written_out(Tf):
    p = DMPCParams(Tr_s=0.5, model_error_filter_s=Tf, model_delay_s=0.025)
    d = design_for_rocket(RocketParams(), p, 0.01)
    a, b = DMPC(d, 0.05, p), DMPC(d, 0.05, p)
    assert len(a.state()) == 2 * d.n + d.delay_whole + 2
    rng = np.random.default_rng(3)
    for _ in range(300):
        w, y = 0.1, float(rng.normal(0.05, 0.02))
        assert a.step(0, w, y, 0.0) == pytest.approx(b.step_reference(w, y), abs=1e-13)
        np.testing.assert_allclose(a.state(), b.state(), rtol=1e-11, atol=1e-13)


def test_filter_changes_nothing_when_model_equals_plant():
    """Model = plant (no actuator/sensor, no mismatch): the error is 0, the filter idle."""
    p = DMPCParams(Tr_s=0.5, model_delay_s=0.0)
    d0 = design_for_rocket(RocketParams(), p, 0.01)
    d1 = design_for_rocket(RocketParams(), p.replace(model_error_filter_s=1.0), 0.01)
    c0, c1 = DMPC(d0, 1e9), DMPC(d1, 1e9)
    x1, x2 = np.zeros(d0.n), 0.0
    for _ in range(300):
        y = float(d0.Cm1 @ x1 + d0.K * x2)
        u0, u1 = c0.step(0, 0.1, y, 0.0), c1.step(0, 0.1, y, 0.0)
        assert u1 == pytest.approx(u0, abs=1e-12)
        x1, x2 = d0.Am1 @ x1 + d0.Bm1 * u0, x2 + d0.Ts_s * u0


def test_filtered_dmpc_settles_with_zero_steady_state_error():
    sc = Scenario(dmpc=DMPCParams(Tr_s=1.0, model_error_filter_s=0.5), timing=TIMING,
                  reference=ReferenceParams(amplitude_rad=0.02), rocket=RocketParams().varied(1.3, 0.8))
    r = simulate(sc, duration_s=30.0)
    assert abs(r.pitch_rad[-1] - 0.02) < 1e-5
