"""Offline closed loop: convergence, limits, and the fine-step reference against the exact chain."""

import control as ct
import numpy as np
import pytest

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.actuator import actuator_tf
from dmpc_pitch.core.body_linear import body_rate_tf
from dmpc_pitch.core.params import ActuatorParams, ParameterError, RocketParams, SensorParams, TimingParams
from dmpc_pitch.core.sensor import sensor_tf
from dmpc_pitch.sim.closed_loop import simulate


@pytest.fixture(scope="module", params=["dmpc", "compensator"])
def nominal(request):
    return simulate(Scenario(loop=LoopParams(controller=request.param)))


def test_converges_with_zero_steady_state_error(nominal):
    assert nominal.pitch_rad[-1] == pytest.approx(0.1, abs=2e-4)
    tail = nominal.pitch_rad[nominal.t_s > 45.0]
    assert np.ptp(tail) < 1e-3


def test_fin_command_stays_in_limits(nominal):
    assert np.all(np.abs(nominal.command_rad) <= 0.05)
    assert np.all(np.isfinite(nominal.command_rad))


@pytest.mark.parametrize("a, d", [(0.6, 0.6), (1.4, 1.4), (0.6, 1.4), (1.4, 0.6)])
def test_dmpc_limits_hold_at_corners(a, d):
    sc = Scenario(rocket=RocketParams().varied(a, d), loop=LoopParams(controller="dmpc"))
    r = simulate(sc, duration_s=20.0)
    assert np.all(np.abs(r.command_rad) <= 0.05)


def test_fine_step_equals_exact_series_chain():
    """Block-by-block FOH coupling at 1 ms vs the exact ZOH discretization of Ga Grb Gs.

    The exact chain is driven open loop with the command sequence the closed loop
    produced, delayed by Td; the sampled measured rate must agree closely.
    """
    r = simulate(Scenario(loop=LoopParams(controller="compensator")), duration_s=5.0)
    p = RocketParams()
    G = ct.tf(*actuator_tf(ActuatorParams())) * ct.tf(*body_rate_tf(p)) * ct.tf(*sensor_tf(SensorParams()))
    dt = 1e-3
    Gd = ct.c2d(ct.ss(G), dt, "zoh")
    n = r.t_s.size * 10
    u = np.zeros(n)
    u[15:] = np.repeat(r.command_rad, 10)[: n - 15]    # Td = 15 ms on the 1 ms grid
    y = np.squeeze(ct.forced_response(Gd, T=np.arange(n) * dt, inputs=u).outputs)
    np.testing.assert_allclose(r.rate_meas_rad_s, y[::10], atol=5e-5 * np.max(np.abs(y)))
    # and the error is second order: it is the FOH coupling, not a lost sample


def test_physics_step_must_divide_ts():
    with pytest.raises(ParameterError, match="physics_rate_hz"):
        TimingParams(physics_rate_hz=1.0 / 0.003)


def test_physics_step_must_divide_the_delay():
    with pytest.raises(ParameterError, match="delay_s"):
        simulate(Scenario(timing=TimingParams(physics_rate_hz=500.0)), duration_s=0.1)


def test_simulate_into_a_closed_pipe_ends_quietly():
    """``dmpc-pitch simulate --csv /dev/stdout | head -1``: the reader goes away; the verb
    ends with status 141 (as a shell reports SIGPIPE), no BrokenPipeError traceback."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "dmpc_pitch.cli", "simulate", "--duration", "20",
                          "--csv", "/dev/stdout"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = p.stdout.readline()
    p.stdout.close()                                   # what head does after its lines
    err = p.stderr.read().decode()
    assert p.wait(120) == 141 and first, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_simulate_param_without_config_is_on_the_nominal_file_and_the_header_says_it():
    """``--param`` as ``dmpc-pitch run`` takes it: on the law's nominal params file when no
    ``--config`` is given (it was refused), and the header names every option applied."""
    from cli_helpers import run_cli

    bare = run_cli("simulate", "--duration", "3", "--param", "controller:Tr_s:=3.0")
    files = run_cli("simulate", "--duration", "3", "--config", "dmpc_nominal.yaml",
                    "--param", "controller:Tr_s:=3.0")
    nominal = run_cli("simulate", "--duration", "3", "--config", "dmpc_nominal.yaml")
    assert bare.returncode == files.returncode == nominal.returncode == 0, bare.stderr + files.stderr
    assert "(--param controller:Tr_s:=3.0)" in bare.stdout.splitlines()[0]
    assert bare.stdout.splitlines()[1:] == files.stdout.splitlines()[1:]      # the same run
    assert bare.stdout.splitlines()[1:] != nominal.stdout.splitlines()[1:]    # and Tr_s took effect
    tr = run_cli("simulate", "--duration", "3", "--Tr", "3")
    assert "(Tr = 3 s)" in tr.stdout.splitlines()[0]
    step = run_cli("simulate", "--param", "controller:Tr_s:=3.0", "--step", "0.2")
    assert step.returncode == 2 and "--param reference:amplitude_rad:=X" in step.stderr
