"""The envelope through the node processes (sim-time): the plant flies the profile and
publishes the flight condition, the scheduled controller takes it (nodes/air_data.py)."""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import CONTROLLER_EXE, loop_configs, procs, ros_domain, run_loop  # noqa: F401

from dmpc_pitch.config.build import scenario_from_configs
from dmpc_pitch.config.kinds import DEFAULT_CONFIG
from dmpc_pitch.sim.closed_loop import simulate

pytestmark = pytest.mark.ros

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


@pytest.mark.parametrize("controller", ["compensator", "dmpc"])
def test_scheduled_loop_through_the_graph_flies_the_measured_condition(procs, controller):  # noqa: F811
    """The graph's controller schedules on the plant's air-data topics. Float64 samples are
    not paired with ticks (docs/envelope.md): a tick uses the sample of its own time or,
    when that arrives after the tick's Imu, the one before. So the commands lie within the
    offline loop's with the air data on time and one tick late, and far from the fixed law's."""
    config = [DEFAULT_CONFIG[controller], "envelope.yaml"]
    data = run_loop(procs, controller, DURATION_S, config=config)
    on_time, late = offline(controller, config), offline(controller, config, lag_ticks=1)
    fixed = offline(controller, config, scheduled=False)
    assert data.command_rad.size == on_time.t_s.size
    assert on_time.schedule_counts["scheduled_ticks"] == on_time.t_s.size
    err = np.max(np.abs(data.command_rad - on_time.command_rad))
    bound = np.max(np.abs(late.command_rad - on_time.command_rad))
    assert err <= 2.0 * bound + 1e-12, (err, bound)
    assert np.max(np.abs(fixed.command_rad - on_time.command_rad)) > 5.0 * bound
    assert np.all(np.abs(data.command_rad) <= 0.05)
