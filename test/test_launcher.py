"""The launcher: a whole run, Ctrl-C, a node that dies, bad arguments; the ROS launch file."""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_helpers import ROOT, alive, free_domain, ros_env

from dmpc_pitch import launcher

pytestmark = pytest.mark.ros


def _start(args, tmp_path, domain):
    cmd = [sys.executable, "-m", "dmpc_pitch.launcher", "--log-dir", str(tmp_path / "logs"), *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=ros_env(domain, tmp_path), start_new_session=True)


def _pids(text: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"started (\w+) \(pid (\d+)\)", text)}


def _wait_log(path, text: str, proc, timeout: float = 120.0) -> None:
    """Until a node's log (written by the launcher) has ``text``; the launcher must keep running."""
    deadline = time.monotonic() + timeout          # a hang guard, not a deadline for the test
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        assert proc.poll() is None, f"the launcher ended before {path.name} said {text!r}"
        time.sleep(0.05)
    raise AssertionError(f"{path.name} never said {text!r}")


def _read_until(proc, pattern: str, timeout: float) -> str:
    """Read the launcher's output until a line matches (the process keeps running)."""
    out = []
    deadline = time.monotonic() + timeout
    rx = re.compile(pattern)
    os.set_blocking(proc.stdout.fileno(), False)
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line:
            out.append(line)
            if rx.search(line):
                return "".join(out)
        elif proc.poll() is not None:
            break
        else:
            time.sleep(0.05)
    raise AssertionError(f"no line matching {pattern!r}:\n{''.join(out)}")


def test_run_to_the_end(tmp_path):
    """With the live view: it serves before the loop starts (its URL printed first)."""
    with free_domain() as d:
        p = subprocess.run([sys.executable, "-m", "dmpc_pitch.launcher", "--controller", "compensator",
                            "--duration", "2", "--log-dir", str(tmp_path / "logs"), "--live", "0"],
                           capture_output=True, text=True, env=ros_env(d, tmp_path), timeout=240,
                           check=False)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    pids = _pids(out)
    assert set(pids) == {"live", "plant", "actuator", "sensor", "compensator", "reference"}
    lines = out.splitlines()
    live = re.compile(r"\[run\] live view on ws://127\.0\.0\.1:\d+ ")
    url = next(i for i, ln in enumerate(lines) if live.match(ln))
    assert url < next(i for i, ln in enumerate(lines) if ln.startswith("[run] started actuator")), out
    assert "run complete (t = 2 s)" in out
    assert not [n for n, pid in pids.items() if alive(pid)]
    assert "end of run at t = 2.000 s" in (tmp_path / "logs" / "plant.log").read_text()


def test_a_clean_run_removes_its_temporary_log_folder(tmp_path):
    """Without --log-dir the node logs go to a temporary folder of the run's own, removed
    after a clean run (they piled up in /tmp), and the last line says so. With --quiet the
    processes started are one line (the tools that watch them read it)."""
    with free_domain() as d:
        p = subprocess.run([sys.executable, "-m", "dmpc_pitch.launcher", "--duration", "1", "--quiet"],
                           capture_output=True, text=True, env=ros_env(d, tmp_path), timeout=240,
                           check=False)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    started = [ln for ln in out.splitlines() if ln.startswith("[run] started")]
    assert len(started) == 1 and len(out.splitlines()) == 3, out            # header, started, end
    pids = launcher.started_pids(started[0])
    assert set(pids) == {"plant", "actuator", "sensor", "controller", "reference"}, out
    assert not [n for n, pid in pids.items() if alive(pid)]
    folder = re.search(r"logs in (\S*dmpc_pitch_run_\S+)", out).group(1)
    assert "node logs removed (--log-dir DIR keeps them)" in out.splitlines()[-1]
    assert not Path(folder).exists()


def test_ctrl_c_stops_every_process(tmp_path):
    with free_domain() as d:
        proc = _start(["--real-time", "--duration", "60"], tmp_path, d)
        try:
            out = _read_until(proc, r"started plant", 120.0)
            _wait_log(tmp_path / "logs" / "controller.log", "first valid sample", proc)   # the loop runs
            proc.send_signal(signal.SIGINT)
            rest, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    out += rest
    assert proc.returncode == 130, out
    assert "interrupted" in out
    pids = _pids(out)
    assert len(pids) == 5
    assert not [n for n, pid in pids.items() if alive(pid)], out


def test_a_node_that_dies_fails_the_run(tmp_path):
    with free_domain() as d:
        proc = _start(["--real-time", "--duration", "60"], tmp_path, d)
        try:
            out = _read_until(proc, r"started plant", 120.0)
            pids = _pids(out)
            _wait_log(tmp_path / "logs" / "sensor.log", "sensor: Imu at", proc)           # it is up
            os.kill(pids["sensor"], signal.SIGKILL)
            rest, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    out += rest
    assert proc.returncode == 1, out
    assert "sensor exited with status -9" in out
    assert not [n for n, pid in pids.items() if alive(pid)], out


def test_a_recorder_that_dies_does_not_end_a_real_time_flight(tmp_path):
    """Real time (the flight is the point: a logger's failure must not stop it): the
    recorder is killed mid-run; the loop flies to its end, the launcher says once that the
    recording stopped, and the run's exit status is 3, not 0."""
    with free_domain() as d:
        proc = _start(["--real-time", "--duration", "4", "--record", str(tmp_path / "rec")], tmp_path, d)
        try:
            out = _read_until(proc, r"started plant", 120.0)
            pids = _pids(out)
            _wait_log(tmp_path / "logs" / "controller.log", "first valid sample", proc)   # the loop runs
            os.kill(pids["recorder"], signal.SIGKILL)
            rest, _ = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    out += rest
    assert proc.returncode == launcher.RECORDING_LOST_STATUS == 3, out
    assert out.count("RECORDING STOPPED: recorder exited with status -9") == 1, out
    end = re.search(r"run complete, but the recording stopped: .*\(t = ([0-9.]+) s\)", out)
    assert end and float(end.group(1)) >= 3.99, out                  # flown to its end
    assert not [n for n, pid in pids.items() if alive(pid)], out
    # at its end the plant flew on until the launcher had stopped the controller (a plant that
    # stopped first tripped the controller's watchdog: an ERROR at the end of every flight)
    plant = (tmp_path / "logs" / "plant.log").read_text()
    assert "flying on until stopped" in plant and "not stopped within" not in plant, plant[-800:]


def test_a_second_loop_on_the_domain_is_stopped_at_its_start_and_the_first_flies_on(tmp_path):
    """Two runs on one ROS domain: the second's nodes see the first's publishers on their
    inputs at its start, and the second run stops with one line naming the domain; the first
    (past its own start) flies on, warned. Real time: the first loop must be flying while the
    second starts."""
    with free_domain() as d:
        first = _start(["--real-time", "--duration", "60"], tmp_path, d)
        second = None
        try:
            _read_until(first, r"started plant", 120.0)
            _wait_log(tmp_path / "logs" / "plant.log", "progress t = 6.", first)   # past its start
            second = subprocess.Popen([sys.executable, "-m", "dmpc_pitch.launcher", "--real-time",
                                       "--duration", "30", "--log-dir", str(tmp_path / "logs2")],
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      env=ros_env(d, tmp_path), start_new_session=True)
            out2, _ = second.communicate(timeout=120)
            assert first.poll() is None, "the first run ended"
            first.send_signal(signal.SIGINT)
            out1, _ = first.communicate(timeout=60)
        finally:
            for p in (first, second):
                if p is not None and p.poll() is None:
                    os.killpg(p.pid, signal.SIGKILL)
    assert second.returncode == 1, out2
    assert re.search(rf"stopped at the start: another loop on ROS domain {d}\? \w+: (a second publisher on "
                     r"|\d+ publishers on .* at once)", out2), out2
    assert not [n for n, pid in _pids(out2).items() if alive(pid)], out2
    assert first.returncode == 130, out1                 # stopped by us, not by the second run


def test_two_loops_share_a_domain_in_namespaces(tmp_path):
    """--namespace: a loop in /v1, recorded, beside a loop in the root namespace on the same
    ROS domain, at once: both complete, no node sees the other loop's publishers, the /v1
    loop takes its --param (through the params files made for its namespace) and its
    recording has the loop's own topic names (analysed as any)."""
    from dmpc_pitch.analysis.log import read_log

    with free_domain() as d:
        a = _start(["--duration", "3", "--namespace", "v1", "--record", str(tmp_path / "rec"),
                    "--param", "controller:Tr_s:=3.0"], tmp_path, d)
        try:
            b = subprocess.run([sys.executable, "-m", "dmpc_pitch.launcher", "--duration", "3",
                                "--log-dir", str(tmp_path / "logs_b")], capture_output=True, text=True,
                               env=ros_env(d, tmp_path), timeout=240, check=False)
            out_a, _ = a.communicate(timeout=240)
        finally:
            if a.poll() is None:
                os.killpg(a.pid, signal.SIGKILL)
    assert a.returncode == 0 and b.returncode == 0, out_a + b.stdout + b.stderr
    logs = [*(tmp_path / "logs").glob("*.log"), *(tmp_path / "logs_b").glob("*.log")]
    assert not [f.name for f in logs if "second publisher" in f.read_text() or " at once: " in f.read_text()]
    ctl = (tmp_path / "logs" / "controller.log").read_text()
    assert "[v1.controller]" in ctl and "Tr = 3 s" in ctl
    log = read_log(next((tmp_path / "rec").glob("*.mcap")))
    assert {"/imu", "/fin/command", "/pitch/true"} <= set(log.series), sorted(log.available)


def test_plan_in_a_namespace_moves_params_sections_and_topics(tmp_path):
    import argparse

    import yaml

    parser = argparse.ArgumentParser()
    launcher.add_arguments(parser)
    p = launcher.plan(parser.parse_args(["--namespace", "/v1/", "--duration", "2", "--record",
                                         str(tmp_path / "rec"), "--param", "actuator:delay_s:=0.02"]))
    try:
        cmd = p.commands["actuator"]
        assert "__ns:=/v1" in cmd and "/clock:=/v1/clock" in cmd and "/diagnostics:=/v1/diagnostics" in cmd
        files = [cmd[i + 1] for i, x in enumerate(cmd) if x == "--params-file"]
        sections = [yaml.safe_load(open(f)) for f in files]
        assert "/**" in sections[0] and "/v1/actuator" in sections[0] and "actuator" not in sections[0]
        assert sections[-1] == {"/v1/actuator": {"ros__parameters": {"delay_s": 0.02}}}
        assert not [x for x in cmd if x.startswith("actuator:")]               # no root-namespace -p
        rec = p.commands["recorder"]
        assert "/imu:=/v1/imu" in rec and "__ns:=/v1" not in rec                 # its names: the loop's
    finally:
        launcher.shutil.rmtree(p.temp_dir)


@pytest.mark.parametrize("args, message", [
    (["--param", "actuator:delay_s:=2.0"],
     "bad parameter: actuator: delay_s = 2.0: expected a value in [0.0, 1.0] s"),
    (["--param", "actuator:delay_s:=abc"], "bad parameter: actuator: delay_s = 'abc': expected a number"),
    (["--param", "nosuchnode:x:=1"], "node 'nosuchnode' is not a node of the package"),
    (["--config", "nosuch.yaml"], "--config nosuch.yaml: no such file"),
    (["--duration", "-1"], "--duration -1.0: expected > 0 s"),
    (["--physics-rate", "300"], "physics_rate_hz = 300.0: expected a rate whose period"),
    (["--real-time", "--param", "sensor:imu_rate_hz:=20.0"],
     "sensor: imu_rate_hz = 20.0 is below the controller's telemetry.min_rate_hz = 60.0"),
    (["--param", "sensor:imu_rate_hz:=80.0"], "in sim time the Imu period 12.5 ms must be a multiple or a "
                                               "divisor of Ts = 10 ms"),
    (["--param", "sensor:rate_hz:=20.0"], "sensor: rate_hz / physics_rate_hz = 20 / 400 Hz, the plant's "
                                          "100 / 400 Hz: every node runs on the same Ts"),
    (["--controller", "compensator", "--param", "controller:Tr_s:=2.0"],
     "node 'controller' is not in this run (the compensator loop runs: actuator, sensor, compensator, "
     "reference, plant)"),
    (["--controller", "dmpc", "--config", "compensator_nominal.yaml"],
     "--controller dmpc: the params files configure the compensator"),
    (["--param", "controller:limit_rad:=0.04"], "controller: limit_rad = 0.04, the actuator's 0.05"),
    (["--cpus", "4096"], "--cpus '4096': CPU 4096 is not available"),
    (["--cpus", "one"], "--cpus 'one': expected CPU numbers"),
    (["--rt-priority", "0"], "--rt-priority 0: expected 1-99 (SCHED_RR)"),
    (["--namespace", "9x"], "--namespace '9x': not a ROS namespace"),
])
def test_bad_arguments_fail_before_anything_starts(capsys, args, message):
    parser = __import__("argparse").ArgumentParser()
    launcher.add_arguments(parser)
    assert launcher.run(parser.parse_args(args)) == 2
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], out.err
    assert "started" not in out.out


def test_bad_argument_exit_status_from_the_command_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "dmpc_pitch.launcher", "--param", "actuator:delay_s:=2.0"],
                       capture_output=True, text=True, env=ros_env(0, tmp_path), timeout=120, check=False)
    assert p.returncode == 2
    assert p.stderr.strip() == ("dmpc-pitch run: bad parameter: actuator: delay_s = 2.0: expected a value "
                                "in [0.0, 1.0] s (from --param actuator:delay_s)")


def test_plan_passes_everything_to_the_nodes(tmp_path):
    parser = __import__("argparse").ArgumentParser()
    launcher.add_arguments(parser)
    args = parser.parse_args(["--controller", "compensator", "--config", "corner_a0.6_d1.4.yaml",
                              "--physics-rate", "1000", "--param", "compensator:Kp:=-2.0",
                              "--remap", "imu:=/telemetry/imu", "--duration", "5"])
    p = launcher.plan(args)
    assert p.nodes == ["actuator", "sensor", "compensator", "reference", "plant"]
    assert p.duration_s == 5.0
    plant, comp = " ".join(p.commands["plant"]), " ".join(p.commands["compensator"])
    assert "--params-file" in plant and "compensator_nominal.yaml" in plant
    assert "corner_a0.6_d1.4.yaml" in plant
    assert "plant:duration_s:=5.0" in plant and "-p physics_rate_hz:=1000.0" in plant
    assert "compensator:Kp:=-2.0" in comp and "-r imu:=/telemetry/imu" in comp
    assert p.env["ROS_AUTOMATIC_DISCOVERY_RANGE"]


def test_plan_with_the_simulator_side_in_one_process(tmp_path):
    """--sim-process: actuator, sensor and plant in one 'simulator' process, started where the
    plant was (last), with each node's own values by node name and the shared ones once."""
    parser = __import__("argparse").ArgumentParser()
    launcher.add_arguments(parser)
    p = launcher.plan(parser.parse_args(["--sim-process", "--duration", "5",
                                         "--param", "sensor:imu_rate_hz:=200",
                                         "--param", "actuator:delay_s:=0.02", "--remap", "imu:=/t/imu",
                                         "--stats-dir", str(tmp_path)]))
    assert p.nodes == ["controller", "reference", "simulator"] and p.plant == "simulator"
    assert p.placed == ("controller", "reference", "simulator")
    cmd = p.commands["simulator"]
    assert Path(cmd[0]).name == "simulator" or "dmpc_pitch.nodes.simulator_node" in cmd
    text = " ".join(cmd)
    for word in ("plant:duration_s:=5.0", "sensor:imu_rate_hz:=200", "actuator:delay_s:=0.02",
                 f"plant:stats_path:={tmp_path / 'plant.json'}",
                 f"sensor:stats_path:={tmp_path / 'sensor.json'}",
                 "-r imu:=/t/imu", "use_sim_time:=true"):
        assert word in text, word
    assert text.count("--params-file") == 1 and "dmpc_nominal.yaml" in text


def test_the_plants_lines_are_found_in_the_simulator_process_in_a_namespace_too():
    """In a composition the plant's progress and end are the lines its logger names: 'plant',
    or 'v1.plant' in namespace /v1; the sensor's or actuator's lines are not the plant's."""
    for logger in ("plant", "v1.plant", "a.b.plant"):
        pr = launcher._Progress(10.0, True, False, plant="simulator")
        pr.on_line("simulator", f"[INFO] [1797922739.7] [{logger}]: end of run at t = 10.000 s")
        assert pr.ended.is_set(), logger
    for logger in ("sensor", "v1.sensor", "v1.plantx"):
        pr = launcher._Progress(10.0, True, False, plant="simulator")
        pr.on_line("simulator", f"[INFO] [1797922739.7] [{logger}]: end of run at t = 10.000 s")
        assert not pr.ended.is_set(), logger


def test_a_run_with_the_simulator_side_in_one_process(tmp_path):
    """The same run end to end: the plant's progress and end are read from the simulator's
    output (its logger names them), and every process ends."""
    with free_domain() as d:
        p = subprocess.run([sys.executable, "-m", "dmpc_pitch.launcher", "--sim-process", "--duration", "1",
                            "--log-dir", str(tmp_path / "logs")],
                           capture_output=True, text=True, env=ros_env(d, tmp_path), timeout=240,
                           check=False)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    pids = _pids(out)
    assert set(pids) == {"controller", "reference", "simulator"}, out
    assert "run complete (t = 1 s)" in out
    assert not [n for n, pid in pids.items() if alive(pid)]
    log = (tmp_path / "logs" / "simulator.log").read_text()
    assert "[plant]: end of run at t = 1.000 s" in log and "[sensor]: sensor: Imu" in log


def test_the_controller_follows_the_config_and_the_header_says_what_runs(tmp_path):
    parser = __import__("argparse").ArgumentParser()
    launcher.add_arguments(parser)
    p = launcher.plan(parser.parse_args(["--config", "compensator_nominal.yaml"]))
    assert p.law == "compensator" and "compensator" in p.nodes and "controller" not in p.nodes
    p = launcher.plan(parser.parse_args(["--config", "corner_a0.6_d1.4.yaml"]))
    assert p.law == "dmpc"                                     # a plant-only file: the default


def test_ros_launch_file_mirrors_the_launcher():
    """launch/loop.launch.py (needs ROS launch, not here): the same table of node kinds."""
    tree = ast.parse((ROOT / "launch" / "loop.launch.py").read_text())
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    for word in ("plant", "dmpc_pitch", "use_sim_time"):
        assert word in strings, word
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "dmpc_pitch.config.kinds" in imported
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in ast.walk(tree))


def test_a_process_that_ignores_the_stop_requests_is_reported_then_killed(tmp_path, capfd):
    """The one that does not end on SIGINT or SIGTERM gets SIGKILL, and the report says which
    of its threads kept a CPU busy meanwhile (here its main thread, spinning)."""
    spin = ("import signal, sys\n"
            "for s in (signal.SIGINT, signal.SIGTERM):\n"
            "    signal.signal(s, lambda *a: None)\n"
            "print('ready', flush=True)\n"
            "while True:\n"
            "    pass\n")
    group = launcher.ProcessGroup(tmp_path)
    m = group.start("spinner", [sys.executable, "-c", spin], dict(os.environ))
    while "ready" not in m.lines:                   # its handlers are installed
        assert m.popen.poll() is None, m.lines
        time.sleep(0.01)
    group.stop(["spinner"], t_int=0.5, t_term=1.0)
    assert m.popen.returncode == -signal.SIGKILL
    err = capfd.readouterr().err
    line = next(ln for ln in err.splitlines() if ln.startswith("[run] spinner"))
    assert f"(pid {m.popen.pid}) did not end on SIGINT or SIGTERM" in line, err
    top = re.search(r"\(name, state, CPU time, CPU\): (\S+) (\w) ([\d.]+) s CPU \d+", line)
    assert top and top.group(2) == "R" and float(top.group(3)) > 0, line


def test_every_builder_refuses_a_misspelt_node_name():
    """simulate, envelope, rerun and the launcher build their configuration with loop_configs:
    a parameter for a node the loop does not have is refused there, not ignored."""
    from dmpc_pitch.config.kinds import DEFAULT_CONFIG
    from dmpc_pitch.config.loading import loop_configs
    from dmpc_pitch.config.paths import resolve_config
    from dmpc_pitch.core.params import ParameterError

    files = [resolve_config(DEFAULT_CONFIG["dmpc"])]
    with pytest.raises(ParameterError, match="node 'contoller' is not a node of the package"):
        loop_configs(files, "dmpc", {"contoller": {"Tr_s": 2.0}})
    with pytest.raises(ParameterError, match="node 'compensator' is not in this run"):
        loop_configs(files, "dmpc", {"compensator": {"Kp": -2.0}})
    assert loop_configs(files, "dmpc", {"controller": {"Tr_s": 2.0}})["controller"] is not None
