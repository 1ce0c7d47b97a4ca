"""The envelope through the node processes (sim-time): the plant flies the profile and
publishes the flight condition, the scheduled controller takes it (nodes/air_data.py);
and the sim-time pairing of air data with law ticks (timing/lockstep.py)."""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import CONTROLLER_EXE, loop_configs, procs, ros_domain, run_loop  # noqa: F401

from dmpc_pitch.config.build import scenario_from_configs
from dmpc_pitch.config.kinds import DEFAULT_CONFIG
from dmpc_pitch.nodes.air_data import AirDataWait
from dmpc_pitch.sim.closed_loop import simulate
from dmpc_pitch.timing.lockstep import SamplePairing

DURATION_S = 3.0


def offline(controller, config, lag_ticks: int = 0, scheduled: bool = True):
    """The offline loop of the same files; the air data ``lag_ticks`` ticks old."""
    sc = scenario_from_configs(loop_configs(controller, config), CONTROLLER_EXE[controller])
    sc = sc.with_(schedule=sc.schedule.replace(enabled=scheduled))
    past = []

    def lagged(t_ns, V, rho):
        past.append((V, rho))
        V, rho = past[max(0, len(past) - 1 - lag_ticks)]
        return [(t_ns, V, rho)]

    return simulate(sc, DURATION_S, air_data=lagged)


def test_a_tick_waits_for_its_reference_and_its_flight_condition():
    """Sim time: the k-th airspeed and density go with tick k, whichever arrives last."""
    pairing = SamplePairing(lambda stamp: stamp, air_data=True)
    pairing.add_sample(0, "imu0")
    pairing.add_reference(0.0)
    assert list(pairing.ready()) == []                  # no flight condition yet
    pairing.add_airspeed(45.0)
    assert list(pairing.ready()) == []                  # half of it
    pairing.add_density(1.2)
    assert list(pairing.ready()) == [("imu0", 0.0, (0, 45.0, 1.2))]
    for k, v in enumerate((46.0, 47.0), start=1):       # air data ahead of the Imu: kept
        pairing.add_airspeed(v)
        pairing.add_density(1.1)
        pairing.add_reference(0.01 * k)
    pairing.add_sample(2, "imu2")                       # tick 1 held without a sample
    assert list(pairing.ready()) == [("imu2", 0.02, (2, 47.0, 1.1))]
    assert not pairing.airspeed and not pairing.density and not pairing.refs
    pairing.add_sample(3, "imu3")
    pairing.add_reference(0.03)
    assert list(pairing.ready()) == []
    pairing.stop_air_data()                             # nobody publishes: no more waiting
    assert list(pairing.ready()) == [("imu3", 0.03, None)]


def test_the_wait_for_air_data_gives_up_only_without_a_publisher():
    w = AirDataWait(start_s=0.0, wait_s=10.0, absent_s=2.0)
    assert w.poll(9.0, clock_seen=False, publishers=0, samples=0) == "wait"
    assert w.poll(10.0, clock_seen=False, publishers=0, samples=0) == "give_up"
    w = AirDataWait(start_s=0.0, wait_s=10.0, absent_s=2.0)
    assert w.poll(1.0, clock_seen=True, publishers=0, samples=0) == "wait"
    assert w.poll(2.9, clock_seen=True, publishers=0, samples=0) == "wait"
    assert w.poll(3.0, clock_seen=True, publishers=0, samples=0) == "give_up"
    w = AirDataWait(start_s=0.0, wait_s=10.0, absent_s=2.0)
    assert w.poll(60.0, clock_seen=True, publishers=1, samples=0) == "wait"   # matched: it comes
    assert w.poll(61.0, clock_seen=True, publishers=1, samples=2) == "done"


@pytest.mark.ros
@pytest.mark.parametrize("controller", ["compensator", "dmpc"])
def test_scheduled_loop_through_the_graph_flies_the_measured_condition(procs, controller):  # noqa: F811
    """The graph's controller schedules on the plant's air-data topics. In sim time tick k
    takes the k-th air-data pair (docs/envelope.md), so the commands are the offline loop's
    with the air data on time, to rounding, however late a sample is delivered; one tick
    of lag would already show, and the fixed law is far off."""
    config = [DEFAULT_CONFIG[controller], "envelope.yaml"]
    data = run_loop(procs, controller, DURATION_S, config=config)
    on_time, late = offline(controller, config), offline(controller, config, lag_ticks=1)
    fixed = offline(controller, config, scheduled=False)
    assert data.command_rad.size == on_time.t_s.size
    assert on_time.schedule_counts["scheduled_ticks"] == on_time.t_s.size
    err = np.max(np.abs(data.command_rad - on_time.command_rad))
    lag = np.max(np.abs(late.command_rad - on_time.command_rad))
    assert err <= 1e-12 < lag, (err, lag)
    assert np.max(np.abs(fixed.command_rad - on_time.command_rad)) > 5.0 * lag
    assert np.all(np.abs(data.command_rad) <= 0.05)


@pytest.mark.ros
def test_scheduled_controller_beside_a_plant_without_air_data_flies_its_design_point(procs):  # noqa: F811
    """A scheduled law in sim time waits for the counted flight condition only while one
    may come: beside a plant that flies no profile it says so once and flies the fixed law."""
    config = [DEFAULT_CONFIG["dmpc"], "envelope.yaml"]
    params = {"plant": {"profile.enabled": False}}
    data = run_loop(procs, "dmpc", 1.0, config=config, params=params)
    sc = scenario_from_configs(loop_configs("dmpc", config, params), CONTROLLER_EXE["dmpc"])
    fixed = simulate(sc.with_(schedule=sc.schedule.replace(enabled=False)), 1.0)
    assert data.command_rad.size == fixed.t_s.size
    np.testing.assert_allclose(data.command_rad, fixed.command_rad, rtol=0, atol=1e-12)
    out = procs.output("controller")
    assert out.count("no publisher on /air_data/airspeed") == 1, out
