"""The shipped tuned designs (config/dmpc_tuned.yaml, config/compensator_tuned.yaml) through
the node graph in sim-time (each node its own process, --params-file): the same step metrics
as the tuner's batch prediction (within 1 %; in fact to rounding)."""

from __future__ import annotations

import numpy as np
import pytest
from checkout import ROOT
from ros_helpers import procs, ros_domain, run_loop  # noqa: F401 (fixtures)

from dmpc_pitch.analysis.metrics import step_metrics
from dmpc_pitch.sim.batch import simulate_plants
from dmpc_pitch.tune import cli as tune_cli

pytestmark = pytest.mark.ros


DURATION_S = 12.0
SS_WINDOW_S = 3.0


def _metrics(t_s, pitch, amplitude):
    m = step_metrics(t_s, pitch, amplitude, ss_window_s=SS_WINDOW_S)
    return {k: m[k] for k in ("rise_time_s", "settling_time_s", "overshoot_pct", "settled")}


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_tuned_design_in_the_graph_agrees_with_the_batch_prediction(procs, kind):  # noqa: F811
    tuned = str(ROOT / "config" / f"{kind}_tuned.yaml")
    files = tune_cli.loop_files([tuned], kind)
    base = tune_cli.base_scenario(files, kind)
    nominal = tune_cli.base_scenario(files[:1], kind)
    if kind == "dmpc":                              # the tuned design, not the paper's
        assert base.dmpc.Tr_s != nominal.dmpc.Tr_s
    else:
        assert base.compensator.Kp != nominal.compensator.Kp
    pred = simulate_plants(base, [base.rocket], [base.actuator], duration_s=DURATION_S)
    data = run_loop(procs, kind, DURATION_S, config=[tuned])
    amp = base.reference.amplitude_rad
    want = _metrics(pred.t_s, pred.pitch_meas_rad[0], amp)
    got = _metrics(data.t_s, data.pitch_meas_rad, amp)
    assert want["settled"] and got["settled"]
    for k in ("rise_time_s", "settling_time_s", "overshoot_pct"):
        assert got[k] == pytest.approx(want[k], rel=0.01, abs=1e-9), k
    # and the trajectories themselves (the graph equals the offline loop to rounding)
    np.testing.assert_allclose(data.command_rad, pred.command_rad[0], rtol=0, atol=1e-12)
    k = data.n_pitch_ticks
    np.testing.assert_allclose(data.pitch_rad[:k], pred.pitch_rad[0][:k], rtol=0, atol=1e-12)
