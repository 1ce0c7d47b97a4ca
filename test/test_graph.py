"""The whole loop through the real node processes (sim-time): equal to the offline loop.

Each run starts five processes on a domain of its own and observes /pitch/true, /imu and
/fin/command from the test process; the offline reference is ``sim.closed_loop.simulate``
for the same configuration (``ros_helpers.offline``, from the same YAML and overrides).
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import (  # noqa: F401 (fixtures)
    offline,
    offline_supervised,
    procs,
    ros_domain,
    run_loop,
    wait_for,
)

pytestmark = pytest.mark.ros

#: rounding level: the graph runs the same float operations in the same order as the
#: offline loop; only the Imu quaternion round trip (sin/cos/asin of the pitch) differs
ROUNDING = 1e-13
#: the observer must have at least this fraction of the plant's /pitch/true stream (it
#: normally has all of it; see ros_helpers.run_loop)
MIN_TRUE_FRACTION = 0.5

CASES = {
    # the compensator settles (2 %) in 5.8 s; the DMPC with Tr = 0.5 s in about 3 s
    "compensator": ("compensator", 6.5, {}),
    "dmpc": ("dmpc", 3.0, {"controller": {"Tr_s": 0.5}}),
}


def assert_equal_to_offline(data, ref, steps_per_tick: int = 4):
    """Every Imu sample and command, and the true pitch at the ticks, equal the offline loop.

    The plant's own count says one state per physics step was published; the true pitch
    is compared on the ticks the observer has (all of them unless it fell behind).
    """
    n = ref.t_s.size
    n_true = (n - 1) * steps_per_tick + 1
    assert data.command_rad.size == n and data.imu_stamps_ns.size == n
    assert data.n_steps == n_true                                 # one per physics step
    assert n_true >= data.n_true >= MIN_TRUE_FRACTION * n_true, (data.n_true, n_true)
    np.testing.assert_array_equal(data.imu_stamps_ns, np.arange(n) * 10_000_000)
    for name in ("command_rad", "pitch_meas_rad", "rate_meas_rad_s", "pitch_rad"):
        got = getattr(data, name)
        want = getattr(ref, name)[:got.size]
        err = np.max(np.abs(got - want))
        assert err <= ROUNDING * max(1.0, np.max(np.abs(want))), f"{name}: max |graph - offline| = {err:.3g}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_step_through_the_graph_reaches_the_reference_and_equals_offline(procs, case):  # noqa: F811
    controller, duration, params = CASES[case]
    graph = {}
    data = run_loop(procs, controller, duration, params=params, graph=graph)
    ref = offline(controller, duration, params=params)
    assert_equal_to_offline(data, ref)
    # the simulator side keeps its own sim clock (nodes.base.keep_own_clock): no /clock reader
    assert not graph["clock_readers"] & {"plant", "actuator", "sensor"}, graph
    assert abs(data.pitch_meas_rad[-1] - 0.1) < 0.002             # within 2 % of the step
    assert np.all(np.abs(data.command_rad) <= 0.05)


def test_two_runs_are_identical(procs, tmp_path):  # noqa: F811
    """The lockstep is deterministic, and the simulator side composed in one process
    (``--sim-process``, run_loop's default) is the same loop: a run of five processes and a
    composed one are equal to the bit."""
    a = run_loop(procs, "dmpc", 1.0, sim_process=False)
    procs.close()
    from ros_helpers import Procs

    second = Procs(procs.domain, tmp_path / "second")
    try:
        b = run_loop(second, "dmpc", 1.0, sim_process=True)
    finally:
        assert not second.close()
    for name in ("command_rad", "pitch_meas_rad", "rate_meas_rad_s", "imu_stamps_ns"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    k = min(a.n_pitch_ticks, b.n_pitch_ticks)            # the true pitch both observers have
    assert a.n_steps == b.n_steps and k >= MIN_TRUE_FRACTION * a.pitch_meas_rad.size
    np.testing.assert_array_equal(a.pitch_rad[:k], b.pitch_rad[:k])


def test_telemetry_topic_remapped(procs):  # noqa: F811
    """-r imu:=/telemetry/imu moves the sensor -> controller link; the loop is unchanged."""
    data = run_loop(procs, "compensator", 1.0, remaps=["imu:=/telemetry/imu"], imu_topic="/telemetry/imu")
    assert_equal_to_offline(data, offline("compensator", 1.0))
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=procs.domain)
    node = rclpy.create_node("remap_check", context=ctx)
    try:
        wait_for(lambda: "/telemetry/imu" in dict(node.get_topic_names_and_types()), 20.0,
                 "discovery of /telemetry/imu")
        names = dict(node.get_topic_names_and_types())
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    assert "/imu" not in names


@pytest.mark.slow
def test_physics_rate_is_a_parameter(procs):  # noqa: F811
    """At 1000 Hz the graph still equals the offline loop at a 1 ms step."""
    params = {n: {"physics_rate_hz": 1000.0} for n in ("plant", "actuator", "sensor", "compensator",
                                                         "reference")}
    data = run_loop(procs, "compensator", 1.0, params=params)
    assert_equal_to_offline(data, offline("compensator", 1.0, params=params), steps_per_tick=10)


@pytest.mark.slow
def test_nonlinear_plant_through_the_graph(procs):  # noqa: F811
    """body:=nonlinear (core NonlinearBody) in the plant node equals the offline loop too."""
    params = {"plant": {"body": "nonlinear"}}
    data = run_loop(procs, "compensator", 1.0, params=params)
    assert_equal_to_offline(data, offline("compensator", 1.0, params=params))


@pytest.mark.parametrize("imu_rate_hz", [1000.0, 200.0])
def test_fast_imu_through_the_graph_runs_the_law_at_ts(procs, imu_rate_hz):  # noqa: F811
    """A 1 kHz (200 Hz) Imu: the controller still runs its law at 100 Hz (one command per
    10 ms tick, the k-th for t_k) and the loop equals both the node-path offline loop at
    that Imu rate and the plain 100 Hz loop."""
    params = {n: {"physics_rate_hz": 1000.0} for n in ("plant", "actuator", "sensor", "controller",
                                                         "reference")}
    params["sensor"]["imu_rate_hz"] = imu_rate_hz
    params["controller"]["Tr_s"] = 0.5
    duration = 1.5
    data = run_loop(procs, "dmpc", duration, params=params)
    n = int(round(duration / 0.01)) + 1
    assert data.command_rad.size == n                          # one command per law tick
    assert data.imu_stamps_ns.size == int(round(duration * imu_rate_hz)) + 1
    ref = offline_supervised("dmpc", duration, params=params)
    np.testing.assert_allclose(data.command_rad, ref.command_rad, rtol=0, atol=ROUNDING)
    plain = offline("dmpc", duration, params=params)               # the 100 Hz loop
    np.testing.assert_allclose(data.command_rad, plain.command_rad, rtol=0, atol=ROUNDING)
