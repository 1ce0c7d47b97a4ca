"""The nodes one by one: ros2-run layout, parameters (start-up and run time), Imu conventions."""

from __future__ import annotations

import math
import os
import random
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_helpers import ROOT, Procs, free_domain, procs, ros_domain  # noqa: F401 (fixtures)

from dmpc_pitch.config import generate, schema
from dmpc_pitch.config.build import law_from_config, scenario_from_configs
from dmpc_pitch.config.loading import loop_configs
from dmpc_pitch.core.params import ParameterError
from dmpc_pitch.timing.stats import Periods, percentile

NODES = ("plant", "actuator", "sensor", "controller", "compensator", "reference")
CONFIGS = [str(ROOT / "config" / "dmpc_nominal.yaml"), str(ROOT / "config" / "compensator_nominal.yaml")]


# --------------------------------------------------------------------------------------
# Without processes
# --------------------------------------------------------------------------------------
def test_generated_files_are_up_to_date():
    """config/*.yaml and the table in docs/parameters.md are what the specs generate."""
    out = generate.generated_outputs(ROOT)
    assert ROOT / "docs" / "parameters.md" in out
    stale = [str(p.relative_to(ROOT)) for p, text in out.items() if not p.exists() or p.read_text() != text]
    assert not stale, f"regenerate with python -m dmpc_pitch.config.generate --write: {stale}"


@pytest.mark.parametrize("controller", ["dmpc", "compensator"])
def test_nominal_yaml_is_the_offline_nominal(controller):
    """The nominal files reproduce the offline defaults (except the physics step: 2.5 ms)."""
    from dmpc_pitch.config.scenario import LoopParams, Scenario
    from dmpc_pitch.core.params import TimingParams

    exe = "controller" if controller == "dmpc" else "compensator"
    configs = loop_configs([ROOT / "config" / f"{controller}_nominal.yaml"], controller)
    sc = scenario_from_configs(configs, exe)
    ref = Scenario(loop=LoopParams(controller=controller), timing=TimingParams(physics_rate_hz=400.0))
    for name in ("rocket", "actuator", "sensor", "reference", "loop", "timing"):
        assert getattr(sc, name) == getattr(ref, name), name
    if controller == "dmpc":
        assert sc.dmpc == ref.dmpc
        assert law_from_config(configs[exe]).design.Kd == pytest.approx(-0.470355, rel=1e-5)


def test_corner_files_layer_on_the_nominal():
    configs = loop_configs([ROOT / "config" / "dmpc_nominal.yaml", ROOT / "config" / "corner_a0.6_d1.4.yaml"],
                           "dmpc")
    cfg = configs["plant"]
    assert (cfg.values()["CLalpha_factor"], cfg.values()["CLdelta_factor"]) == (0.6, 1.4)
    ctl = configs["controller"]
    assert ctl.values()["model.CLalpha_factor"] == 1.0        # the DMPC keeps the nominal model


@pytest.mark.parametrize("node, values, pattern", [
    ("actuator", {"delay_s": "abc"}, r"^delay_s = 'abc': expected a number in \[0\.0, 1\.0\] s$"),
    ("actuator", {"delay_s": math.nan}, r"^delay_s = nan: expected a finite number"),
    ("actuator", {"dellay_s": 0.01}, r"^unknown parameter dellay_s \(this node has: .*delay_s"),
    ("controller", {"H": 2.5}, r"^H = 2\.5: expected an integer in \[1, 10000\] samples$"),
    ("controller", {"model.m_kg": -1.0}, r"^model\.m_kg = -1\.0: expected a value in \(0\.0, inf\) kg$"),
    ("plant", {"rate_hz": 300.0}, r"^rate_hz = 300\.0: expected a rate whose period"),
    ("plant", {"physics_rate_hz": 250.0}, r"^physics_rate_hz = 250\.0: expected a multiple of rate_hz"),
    ("reference", {"step_values_rad": [0.5, 2.0]}, r"^step_values_rad = \[0\.5, 2\.0\]: expected a list"),
])
def test_validation_names_the_ros_parameter(node, values, pattern):
    with pytest.raises(ParameterError) as info:
        schema.validate(node, values)
    assert re.search(pattern, str(info.value)), str(info.value)


def test_runtime_fields_are_the_specs_runtime_ones():
    rt = {n: sorted(k for k, e in schema.entries(n).items() if e.runtime) for n in schema.NODES}
    assert rt["controller"] == ["Tr_s", "estimator", "estimator_omega_rad_s", "estimator_ratio_s2",
                                "estimator_zeta"]
    assert rt["compensator"] == ["Kp", "Kr"]
    assert all(not v for n, v in rt.items() if n not in ("controller", "compensator"))


def test_imu_round_trip_and_rep103_signs():
    pytest.importorskip("sensor_msgs")
    from dmpc_pitch.core.telemetry import TelemetryFilter
    from dmpc_pitch.nodes.msgs import ImuWriter, imu_sample

    w = ImuWriter("imu_link", 3e-6, 1e-6)
    m = w.message(1_234_567_890_123, rate_rad_s=0.2, pitch_rad=0.1)    # nose up, pitching up
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1234, 567_890_123)
    assert m.header.frame_id == "imu_link"
    assert m.angular_velocity.y == -0.2                                # REP-103: +y is nose-down
    assert m.orientation.y < 0 and m.orientation.w > 0                 # rotation of -Theta about +y
    q = np.array([m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w])
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    # the rotation maps body x (forward) to the world: nose up means +z component
    x, y, z, ww = q
    fwd_z = 2 * (x * z - ww * y)                                       # third row, first column of R(q)
    assert fwd_z == pytest.approx(math.sin(0.1), rel=1e-12)
    assert m.linear_acceleration_covariance[0] == -1.0
    assert m.angular_velocity_covariance[4] == 3e-6 and m.orientation_covariance[0] == 1e-6
    t = TelemetryFilter().imu(imu_sample(m), 1_234_567_890_123).sample     # the controller's reading
    assert t.t_ns == 1_234_567_890_123
    assert t.pitch_rad == pytest.approx(0.1, abs=1e-16) and t.rate_rad_s == 0.2
    m.orientation.y = math.nan
    assert TelemetryFilter().imu(imu_sample(m), 1_234_567_890_123).reason == "nonfinite"


def test_percentile_and_missed_periods():
    rng = np.random.default_rng(1)
    v = rng.integers(0, 1000, 501).tolist()
    for q in (50, 99):
        assert percentile(v, q) == pytest.approx(np.percentile(v, q))
    p = Periods(10)
    for t in (0, 10, 20, 50, 60, 61):
        p.record(t)
    s = p.summary()
    assert s["missed"] == 2 and s["n"] == 6
    assert s["jitter_max_ms"] == pytest.approx(20e-6)


# --------------------------------------------------------------------------------------
# Processes
# --------------------------------------------------------------------------------------
#: the line each node logs when it is constructed (with the nominal configuration)
READY = {"plant": r"plant \(linear", "actuator": r"Td = 15 ms", "sensor": r"frame 'imu_link'",
         "controller": r"DMPC gains \(designed.*Kd = -0\.470355", "compensator": r"Kp = -2\.2383",
         "reference": r"reference: step"}


def test_ros2_run_layout(procs):  # noqa: F811
    """Every node is <prefix>/lib/dmpc_pitch/<exe> (ament index), starts with --params-file
    and stops on SIGINT with status 0."""
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix("dmpc_pitch"))
    for exe in NODES:
        path = prefix / "lib" / "dmpc_pitch" / exe
        assert path.is_file(), f"{path} missing: run make install"
        procs.group.start(exe, [str(path), "--ros-args", "--params-file", CONFIGS[0],
                                "--params-file", CONFIGS[1]], procs.env)
    for exe, pattern in READY.items():
        procs.wait_line(exe, pattern, timeout=90.0)
    codes = procs.stop(*NODES)
    bad = {n: c for n, c in codes.items() if c != 0}
    assert not bad, "\n".join(f"--- {n} (status {c}):\n{procs.output(n)}" for n, c in bad.items())


BAD_START = {
    # name: (exe, ros args, expected line)
    "wrong_type": ("actuator", ["-p", "delay_s:=abc"],
                   r"^actuator: bad parameter: delay_s = 'abc': expected a number in \[0\.0, 1\.0\] s "
                   r"\(from -p delay_s:=abc\)$"),
    "out_of_range": ("actuator", ["--params-file", CONFIGS[0], "-p", "actuator:delay_s:=2.0"],
                     r"^actuator: bad parameter: delay_s = 2\.0: expected a value in \[0\.0, 1\.0\] s "
                     r"\(from -p actuator:delay_s:=2\.0\)$"),
    "unknown_name": ("plant", ["--params-file", CONFIGS[0], "-p", "plant:CLalpha_factr:=0.6"],
                     r"^plant: bad parameter: unknown parameter CLalpha_factr "
                     r"\(from -p plant:CLalpha_factr:=0\.6\); "
                     r"this node has: "),
    "nan": ("controller", ["--params-file", CONFIGS[0], "-p", "controller:Tr_s:=.nan"],
            r"^controller: bad parameter: Tr_s = nan: expected a finite number in \(0\.0, inf\) s "
            r"\(from -p "),
    "int_for_int": ("controller", ["-p", "H:=2.5"],
                    r"^controller: bad parameter: H = 2\.5: expected an integer in \[1, 10000\] samples "
                    r"\(from "),
    "relation": ("actuator", ["-p", "physics_rate_hz:=1000.0", "-p", "delay_s:=0.0155"],
                 r"^actuator: bad parameter: physics_rate_hz -> step 0\.001 s: expected a step that divides"),
    "rcl_type": ("sensor", ["-p", "use_sim_time:=5"], r"^sensor: bad parameter: .*use_sim_time"),
    # ROS 2 precedence would ignore these values silently: the node says so instead
    "wildcard_shadowed": ("controller", ["--params-file", CONFIGS[0], "--params-file", "{WILD}"],
                          r"^controller: bad parameter: Tr_s = 2\.0 from .*wild\.yaml \(all nodes\) has no "
                          r"effect: .*dmpc_nominal\.yaml \(controller\), which sets Tr_s = 7\.0"),
    "plain_p_shadowed": ("controller", ["--params-file", CONFIGS[0], "-p", "Tr_s:=2.0"],
                         r"^controller: bad parameter: Tr_s = 2\.0 from -p Tr_s:=2\.0 has no effect"),
    "later_file_wrong_type": ("controller", ["--params-file", CONFIGS[0], "--params-file", "{WRONG}"],
                              r"^controller: bad parameter: Tr_s = 'abc': expected a number .*wrong\.yaml"),
    "p_wrong_type": ("controller", ["--params-file", CONFIGS[0], "-p", "controller:Tr_s:=abc"],
                     r"^controller: bad parameter: Tr_s = 'abc': expected a number "
                     r".*-p controller:Tr_s:=abc"),
    "not_utf8": ("controller", ["--params-file", "{LATIN1}"],
                 r"^controller: (cannot start|bad parameter): .*(UTF-8|utf-8|octet|byte)"),
    "duplicate_key": ("controller", ["--params-file", "{DUP}"],
                      r"^controller: bad parameter: params file .*dup\.yaml: controller: parameter Tr_s "
                      r"twice \(lines 3 and 5\); expected each key once$"),
    "huge_file": ("controller", ["--params-file", "{HUGE}"],
                  r"^controller: bad parameter: params file .*huge\.yaml: 1\.3 MB; expected a params "
                  r"file of at most 1000 kB"),
    "Tr_below_Ts": ("controller", ["-p", "Tr_s:=0.001"],
                    r"^controller: bad parameter: .*Tr_s = 0\.001: expected at least the sampling time "
                    r"Ts = 0\.01 s"),
    "own_section_unknown": ("actuator", ["--params-file", "{OWN}"],
                            r"^actuator: bad parameter: unknown parameter Tr_s "
                            r"\(from .*own\.yaml \(actuator\)\)"),
}


def _param_files(folder: Path) -> dict[str, str]:
    """The params files the bad cases above name."""
    files = {
        "WILD": "/**:\n  ros__parameters:\n    Tr_s: 2.0\n",
        "WRONG": "controller:\n  ros__parameters:\n    Tr_s: abc\n",
        "LATIN1": "controller:\n  ros__parameters:\n    realization: 'compa\xf1ion'\n",
        "OWN": "actuator:\n  ros__parameters:\n    Tr_s: 2.0\n",
        "DUP": "controller:\n  ros__parameters:\n    Tr_s: 2.0\n    H: 5\n    Tr_s: 3.0\n",
        "HUGE": "controller:\n  ros__parameters:\n" + "".join(f"    k{i:06d}: 1.0\n" for i in range(75_000)),
    }
    out = {}
    for key, text in files.items():
        path = folder / f"{key.lower()}.yaml"
        path.write_bytes(text.encode("latin-1"))
        out[key] = str(path)
    return out


@pytest.fixture(scope="module")
def bad_starts(tmp_path_factory):
    """Start every bad case at once (they stop at once), collect status and output."""
    with free_domain() as d:
        folder = tmp_path_factory.mktemp("bad")
        files = _param_files(folder)
        p = Procs(d, folder)
        try:
            for name, (exe, args, _) in BAD_START.items():
                p.start(name, exe, "--ros-args", *[files.get(a.strip("{}"), a) if a.startswith("{") else a
                                                   for a in args])
            results = {name: (p.wait_exit(name, 90.0), p.output(name)) for name in BAD_START}
        finally:
            left = p.close()
        assert not left
    return results


@pytest.mark.parametrize("case", sorted(BAD_START))
def test_bad_parameter_stops_the_node_with_one_line(bad_starts, case):
    rc, out = bad_starts[case]
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert rc == 2, out
    assert len(lines) == 1, out
    assert re.search(BAD_START[case][2], lines[0]), lines[0]


#: one run per (executor, mode): the five loop nodes, exchanging messages; the controller
#: alternates so that every node type meets both executors (4 runs x 5 = 20 start/stops)
STOP_RUNS = {("events", "sim"): "controller", ("events", "real"): "compensator",
             ("single", "sim"): "compensator", ("single", "real"): "controller"}


@pytest.mark.parametrize("executor, mode", sorted(STOP_RUNS))
def test_nodes_stop_on_sigint_while_the_loop_runs(procs, executor, mode):  # noqa: F811
    """SIGINT to every node at once (as the launcher does) at a random moment while the
    loop exchanges messages: each exits with status 0 before the launcher would send
    SIGTERM, and says nothing about it (no traceback, no FATAL from a callback).

    (A SIGINT during a node's imports is a stop request too: ``nodes.entry`` installs the
    handling before the imports, and the node ends with status 0.)"""
    from dmpc_pitch.launcher import SIGINT_WAIT_S

    ctl = STOP_RUNS[(executor, mode)]
    cfg = CONFIGS[0] if ctl == "controller" else CONFIGS[1]
    nodes = ("actuator", "sensor", ctl, "reference", "plant")
    sim = "true" if mode == "sim" else "false"
    for n in nodes:                    # no duration: the plant runs until it is stopped
        procs.start(n, n, "--ros-args", "--params-file", cfg, "-p", f"use_sim_time:={sim}",
                    "-p", f"executor:={executor}")
    for n in nodes:                    # each is past its imports (run() handles signals from there)
        procs.wait_line(n, READY[n], timeout=120.0)
    procs.wait_line("plant", r"progress t = [1-9]", timeout=120.0)   # the loop is running (t >= 1 s)
    time.sleep(random.uniform(0.0, 0.5))
    for n in nodes:
        os.killpg(procs.group.procs[n].popen.pid, signal.SIGINT)
    codes = {n: procs.wait_exit(n, SIGINT_WAIT_S) for n in nodes}
    outputs = {n: procs.output(n) for n in nodes}
    # a node whose teardown hangs dumps every thread's stack and exits 1 (nodes/base.py):
    # the whole output of each such node, as text, so that the stack is in the report
    assert codes == dict.fromkeys(nodes, 0), "\n".join(
        f"--- {n} exited {c}:\n{outputs[n]}" for n, c in codes.items() if c != 0)
    # (an ERROR line of the supervisor, e.g. the start-up timeout on a loaded machine, is a
    # state change it reports on purpose; a traceback or a FATAL from a callback is not)
    noisy = {n: o[-800:] for n, o in outputs.items() if re.search(r"Traceback|FATAL", o)}
    assert not noisy, noisy
    # the middleware's own teardown is bounded and reported (nodes/base.py): seen, not hidden
    from dmpc_pitch.nodes.base import MIDDLEWARE_TEARDOWN_LINE

    slow = [n for n, o in outputs.items() if MIDDLEWARE_TEARDOWN_LINE in o]
    if slow:
        import warnings

        warnings.warn(f"middleware teardown did not return in time in: {', '.join(slow)}", stacklevel=1)


def _set(client_node, executor, target: str, params: list, timeout: float = 30.0):
    """set_parameters on a remote node through its service; returns results and new values."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(client_node, target)
    assert client.wait_for_services(timeout_sec=timeout), f"{target}: no parameter services"
    results = []
    if params:
        fut = client.set_parameters(params)
        executor.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), "set_parameters timed out"
        results = fut.result().results
    got = client.get_parameters([p.name for p in params])
    executor.spin_until_future_complete(got, timeout_sec=timeout)
    return results, got.result().values


def test_run_time_parameter_changes(procs):  # noqa: F811
    """Refused with the reason (and nothing changes); allowed ones take effect."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter, parameter_value_to_python

    procs.start("controller", "controller", "--ros-args", "--params-file", CONFIGS[0])
    procs.start("compensator", "compensator", "--ros-args", "--params-file", CONFIGS[1])
    procs.wait_line("controller", r"DMPC gains \(designed", 90.0)
    procs.wait_line("compensator", r"Kp = ", 90.0)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=procs.domain)
    node = rclpy.create_node("test_param_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        cases = [  # (target, name, value, accepted, reason pattern)
            ("controller", "Tr_s", -1.0, False, r"out of range"),                   # rclpy's range
            ("controller", "Tr_s", 0.0, False, r"Tr_s = 0\.0: expected a value in \(0\.0, inf\) s"),
            ("controller", "Tr_s", math.nan, False, r"out of range|finite"),
            ("controller", "H", 3, False, r"read-only"),
            ("controller", "Tr_s", "fast", False, r"[Ww]rong parameter type"),
            ("compensator", "Kp", math.inf, False, r"Kp = inf: expected a finite number"),
            ("compensator", "zeta_f", 0.9, False, r"read-only"),
            ("controller", "Tr_s", 1.0e-300, False, r"Tr_s = 1e-300: expected at least the sampling "
                                                     r"time Ts = 0\.01 s"),                # the floor
            ("controller", "Tr_s", 2**60 + 1, False, r"[Ww]rong parameter type"),  # no double is it
            ("compensator", "Kp", -2.0, True, r""),
            ("controller", "Tr_s", 3, True, r""),           # an integer, as people type it: 3.0
            ("controller", "Tr_s", 2.0, True, r""),
            ("controller", "estimator", "luenberger", False, r"estimator = 'luenberger': expected one of"),
            ("controller", "estimator", False, False, r"[Ww]rong parameter type"),    # what 'off' reads as
            ("controller", "estimator_zeta", 0.0, False, r"estimator_zeta = 0\.0: expected"),
            ("controller", "estimator", "poles", True, r""),
            ("controller", "estimator_omega_rad_s", 5.0, True, r""),
        ]
        for target, name, value, ok, reason in cases:
            results, values = _set(node, executor, target, [Parameter(name, value=value)])
            assert results[0].successful == ok, (target, name, value, results[0].reason)
            assert re.search(reason, results[0].reason), results[0].reason
            now = parameter_value_to_python(values[0])
            if ok:
                assert now == value
            else:
                assert now != value, (name, now)          # refused: nothing changed
        procs.wait_line("controller", r"redesigned at run time.*Tr = 2 s.*Kd = ", 30.0)
        # the estimator on, then moved to 5 rad/s (zeta 0.7): its poles in the log
        procs.wait_line("controller", r"redesigned at run time.*estimator poles, poles s = -3\.5", 30.0)
        procs.wait_line("compensator", r"retuned at run time: Kp = -2", 30.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    time.sleep(0.1)
    assert procs.stop("controller", "compensator") == {"controller": 0, "compensator": 0}


def test_wildcard_entries_of_other_nodes_pass(procs):  # noqa: F811
    """A '/**' value this node does not have belongs to another node: passed over."""
    wild = procs.log_dir / "wild.yaml"
    wild.write_text("/**:\n  ros__parameters:\n    Tr_s: 2.0\n")
    procs.start("actuator", "actuator", "--ros-args", "--params-file", CONFIGS[0], "--params-file", str(wild))
    procs.start("controller", "controller", "--ros-args", "--params-file", str(wild))
    procs.wait_line("actuator", READY["actuator"], 90.0)
    procs.wait_line("controller", r"DMPC gains \(designed, H = 5, Tr = 2 s", 90.0)   # its own: taken
    assert procs.stop("actuator", "controller") == {"actuator": 0, "controller": 0}


@pytest.mark.parametrize("exe", ["controller", "recorder", "plant"])
def test_help_prints_usage_and_starts_nothing(exe, tmp_path):
    import subprocess

    from dmpc_pitch.config.paths import executable

    p = subprocess.run(executable(exe) + ["--help"], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, timeout=120,
                       check=False)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"usage: ros2 run dmpc_pitch {exe}") and "parameters" in p.stdout
    assert list(tmp_path.iterdir()) == []                      # nothing written (no recording)


def test_empty_lists_are_parameters_ros_tools_can_read(procs):  # noqa: F811
    """Kxm1, step_times_s, step_values_rad (empty by default) have a value: get and list work."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    procs.start("controller", "controller", "--ros-args", "--params-file", CONFIGS[0])
    procs.start("reference", "reference", "--ros-args", "--params-file", CONFIGS[0])
    procs.wait_line("controller", READY["controller"], 90.0)
    procs.wait_line("reference", READY["reference"], 90.0)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=procs.domain)
    node = rclpy.create_node("test_empty_lists", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        for target, names in (("controller", ["Kxm1", "Tr_s"]),
                              ("reference", ["step_times_s", "step_values_rad"])):
            client = AsyncParameterClient(node, target)
            assert client.wait_for_services(timeout_sec=60.0)
            fut = client.get_parameters(names)
            executor.spin_until_future_complete(fut, timeout_sec=60.0)
            values = [parameter_value_to_python(v) for v in fut.result().values]
            assert all(v is not None for v in values), (target, values)     # "Parameter not set" before
            assert [list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v
                    for v in values][0] in ([], 7.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    assert procs.stop("controller", "reference") == {"controller": 0, "reference": 0}


def test_config_yaml_is_valid_ros_parameters():
    """Every generated file has the ros__parameters layout (what rcl parses)."""
    for path in (ROOT / "config").glob("*.yaml"):
        doc = yaml.safe_load(path.read_text())
        assert all("ros__parameters" in body for body in doc.values()), path


def test_explicit_gains_replace_the_designed_ones():
    base = schema.validate("controller", {})
    designed = law_from_config(base)
    d = designed.design
    same = law_from_config(schema.validate("controller", {"explicit_gains": True, "Kd": d.Kd,
                                                          "Kxm1": [float(v) for v in d.Kxm1]}))
    other = law_from_config(schema.validate("controller", {"explicit_gains": True, "Kd": 2 * d.Kd,
                                                           "Kxm1": [float(v) for v in d.Kxm1]}))
    u = [designed.step(k, 0.1, 0.001 * k, 0.0) for k in range(50)]
    assert [same.step(k, 0.1, 0.001 * k, 0.0) for k in range(50)] == u
    assert [other.step(k, 0.1, 0.001 * k, 0.0) for k in range(50)] != u
    with pytest.raises(ParameterError, match=r"Kxm1 = \[1\.0\]: expected 2 numbers"):
        law_from_config(schema.validate("controller", {"explicit_gains": True, "Kd": 1.0, "Kxm1": [1.0]}))


def test_teardown_bounds_the_middlewares_part_and_says_so(monkeypatch, capfd):
    """A destroy_node that does not return (as rcl's node finalization once did when every
    node of a loop left at once) holds the node up for MIDDLEWARE_TEARDOWN_S at most, and
    the node says so in one line; this package's own part ran first, in order."""
    import threading

    from dmpc_pitch.nodes import base

    monkeypatch.setattr(base, "MIDDLEWARE_TEARDOWN_S", 0.05)
    monkeypatch.setattr(base, "MIDDLEWARE_MIN_S", 0.01)
    release, calls = threading.Event(), []

    class Stuck:
        def close(self):
            calls.append("close")

        def destroy_node(self):
            calls.append("destroy_node")
            release.wait()

    class Spinner:
        def shutdown(self):
            calls.append("shutdown")

    assert base._teardown([Stuck()], Spinner(), "plant") is False          # the C streams are left alone
    release.set()
    err = capfd.readouterr().err
    assert calls == ["close", "shutdown", "destroy_node"]
    assert f"[WARN] [plant]: {base.MIDDLEWARE_TEARDOWN_LINE} 0.05 s" in err
    assert len(err.strip().splitlines()) == 1

    calls.clear()

    class Quick(Stuck):
        def destroy_node(self):
            calls.append("destroy_node")

    assert base._teardown([Quick()], Spinner(), "plant") is True
    assert calls == ["close", "shutdown", "destroy_node"]
    assert capfd.readouterr().err == ""


def test_the_reference_starts_on_the_imu_in_a_namespace_and_under_a_remap(procs):  # noqa: F811
    """Real time: the profile starts at the first Imu (start_on = 'imu'); in a namespace
    (/v1/imu) or under a remap the topic moves but is still the loop's Imu (the node looked the
    resolved name up in the loop's table and refused to start: every real-time run with
    --namespace or --remap imu:=... stopped there)."""
    import rclpy
    from sensor_msgs.msg import Imu

    procs.start("reference", "reference", "--ros-args", "--params-file", CONFIGS[0],
                "-r", "__ns:=/v1", "-r", "imu:=/telemetry/imu")
    procs.wait_line("reference", READY["reference"], 90.0)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=procs.domain)
    node = rclpy.create_node("imu_source", context=ctx)
    try:
        pub = node.create_publisher(Imu, "/telemetry/imu", 10)
        msg = Imu()
        msg.orientation.w = 1.0
        deadline = time.monotonic() + 90.0          # a hang guard; the event is the log line
        while "profile starts: /telemetry/imu" not in procs.output("reference"):
            assert procs.group.procs["reference"].popen.poll() is None, procs.output("reference")
            assert time.monotonic() < deadline, procs.output("reference")
            pub.publish(msg)
            time.sleep(0.05)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
