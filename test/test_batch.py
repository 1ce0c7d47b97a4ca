"""Batch closed loop: equal to the scalar simulator run by run, fields, errors, limits."""

import numpy as np
import pytest

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.params import ActuatorParams, ParameterError, RocketParams, TimingParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.sim.batch import FIELDS, simulate_batch
from dmpc_pitch.sim.closed_loop import simulate

# a profile that drives both controllers into the fin limit and back out of it
STEPS = ReferenceParams(kind="steps", step_times_s=(0.0, 3.0), step_values_rad=(0.25, -0.05))
CORNERS = ([0.6, 1.0, 1.4], [1.4, 1.0, 0.6])


def _scalar(sc: Scenario, a: float, d: float, duration_s: float):
    return simulate(sc.with_(rocket=sc.rocket.varied(a, d)), duration_s=duration_s)


def _assert_equal_to_scalar(sc: Scenario, a, d, duration_s: float, rtol: float = 1e-12):
    r = simulate_batch(sc, a, d, duration_s=duration_s)
    for b in range(len(a)):
        s = _scalar(sc, a[b], d[b], duration_s)
        np.testing.assert_array_equal(r.t_s, s.t_s)
        for f in FIELDS:
            want, got = getattr(s, f), getattr(r, f)[b]
            scale = max(np.max(np.abs(want)), 1e-300)
            err = np.max(np.abs(got - want)) / scale
            assert err <= rtol, f"run {b} ({a[b]}, {d[b]}), {f}: relative error {err:.3g}"
    return r


@pytest.mark.parametrize("controller", ["dmpc", "compensator"])
def test_batch_equals_scalar_at_corners_and_nominal(controller):
    sc = Scenario(reference=STEPS, loop=LoopParams(controller=controller))
    r = _assert_equal_to_scalar(sc, *CORNERS, duration_s=6.0)
    # the comparison covered saturated samples (the limit is part of the semantics)
    assert np.any(np.abs(r.command_rad) == r.limit_rad)


@pytest.mark.parametrize("delay_s, physics_dt_s", [(0.005, 0.0025), (0.02, 0.0005), (0.0, 0.001)])
def test_batch_equals_scalar_for_other_delays_and_steps(delay_s, physics_dt_s):
    """Other delay staircases (Td < Ts, Td = 2 Ts, no delay) and physics steps."""
    sc = Scenario(actuator=ActuatorParams(delay_s=delay_s), reference=STEPS,
                  loop=LoopParams(controller="dmpc"), timing=TimingParams(physics_rate_hz=1.0 / physics_dt_s),
                  design_rocket=RocketParams().varied(1.2, 0.8))
    _assert_equal_to_scalar(sc, [0.6, 1.4], [0.6, 1.4], duration_s=2.0)


def test_fields_shapes_and_storage_type():
    sc = Scenario()
    keep = ("pitch_rad", "command_rad", "rate_rad_s")
    r = simulate_batch(sc, [1.0, 0.7, 1.3, 0.9], [1.0, 1.1, 0.6, 1.4], duration_s=1.0,
                       fields=keep, dtype=np.float32)
    n = int(round(1.0 / sc.Ts_s)) + 1
    assert r.runs == 4 and r.t_s.shape == (n,) and set(r.fields) == set(keep)
    for f in FIELDS:
        a = getattr(r, f)
        assert (a is None) == (f not in keep)
        if a is not None:
            assert a.shape == (4, n) and a.dtype == np.float32
    full = simulate_batch(sc, [1.0, 0.7, 1.3, 0.9], [1.0, 1.1, 0.6, 1.4], duration_s=1.0)
    np.testing.assert_allclose(r.pitch_rad, full.pitch_rad, rtol=1e-6, atol=1e-9)
    assert full.ref_rad.shape == (4, n)
    np.testing.assert_array_equal(full.run(2).pitch_rad, full.pitch_rad[2])
    assert np.all(np.isnan(r.run(0).deflection_rad))


def test_nonlinear_body_is_refused_clearly():
    with pytest.raises(ParameterError, match="linear body only"):
        simulate_batch(Scenario(loop=LoopParams(body="nonlinear")), [1.0], [1.0], duration_s=0.1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(CLalpha_factors=[1.0, 1.0], CLdelta_factors=[1.0]), "same length"),
    (dict(CLalpha_factors=[1.0, -0.5], CLdelta_factors=[1.0, 1.0]), "run 1 .*CLalpha_factor"),
    (dict(CLalpha_factors=[], CLdelta_factors=[]), "non-empty"),
    (dict(CLalpha_factors=[1.0], CLdelta_factors=[1.0], fields=("pitch",)), "fields"),
    (dict(CLalpha_factors=[1.0], CLdelta_factors=[1.0], duration_s=0.0), "duration_s"),
])
def test_bad_input_names_it(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        simulate_batch(Scenario(), **{"duration_s": 0.1, **kwargs})


@pytest.mark.parametrize("controller", ["dmpc", "compensator"])
def test_fin_limit_never_exceeded_over_a_random_batch(controller):
    rng = np.random.default_rng(7)
    a, d = rng.uniform(0.6, 1.4, 200), rng.uniform(0.6, 1.4, 200)
    sc = Scenario(reference=STEPS, loop=LoopParams(controller=controller))
    r = simulate_batch(sc, a, d, duration_s=5.0, fields=("command_rad",))
    assert np.all(np.isfinite(r.command_rad))
    assert np.max(np.abs(r.command_rad)) <= sc.actuator.limit_rad
    # the limit was reached (else the test shows nothing) in most runs
    assert np.mean(np.any(np.abs(r.command_rad) == sc.actuator.limit_rad, axis=1)) > 0.5


def test_batch_equals_python_control_closed_loop_when_unsaturated():
    """Independent computation: c2d'd blocks, interconnect, forced_response (no limit)."""
    from dmpc_pitch.bench.core_bench import Baseline

    for controller in ("dmpc", "compensator"):
        sc = Scenario(reference=ReferenceParams(amplitude_rad=0.01),
                      loop=LoopParams(controller=controller))
        r = simulate_batch(sc, [1.0, 1.3], [1.0, 0.7], duration_s=3.0)
        assert np.max(np.abs(r.command_rad)) < sc.actuator.limit_rad
        base = Baseline(sc, 3.0)
        for b, (a, d) in enumerate([(1.0, 1.0), (1.3, 0.7)]):
            out = base.run(a, d)
            for k, f in [("pitch", "pitch_rad"), ("rate_m", "rate_meas_rad_s"), ("u", "command_rad"),
                         ("defl", "deflection_rad")]:
                got = getattr(r, f)[b]
                np.testing.assert_allclose(out[k], got, rtol=0, atol=1e-10 * np.max(np.abs(got)))


def test_bench_dispatcher_reports_a_missing_suite(monkeypatch, capsys):
    import argparse

    from dmpc_pitch import bench_cli

    monkeypatch.setitem(bench_cli.SUITES, "nothing", ("dmpc_pitch.bench.no_such_suite", "none"))
    args = argparse.Namespace(only=["nothing"], runs=None, duration=None, baseline_runs=None,
                              quick=True)
    assert bench_cli.run(args) == 3
    assert "not available yet" in capsys.readouterr().err
    args.runs = 0
    assert bench_cli.run(args) == 2
