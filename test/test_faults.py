"""Fault tests on real node processes: fuzzing a live controller, message loss
and delay, a 0.5 s dropout, SIGKILL and restart, two hosts in network namespaces.

Real-time mode (the sim-time lockstep pairs messages by count, so it cannot lose one).
The loop's processes (and the observer that timestamps what they send) run with the
SCHED_RR real-time policy where the OS allows it, as on a flight computer
(``dmpc-pitch run --rt-priority``): the tests check the watchdog's timing and the loop's
response to faults, which a busy machine's scheduling stalls would otherwise swamp
(``make test-load``). Where the OS refuses, they run with the normal policy.
DDS stays on loopback (conftest) except in the two-host test, whose namespaces reach only
each other. Every process is ended by PID at the end of its test; figures are printed
(``pytest -s``) for the report.
"""

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import free_domain

from dmpc_pitch.bench.fault_tools import ROOT, Processes, write_params
from dmpc_pitch.timing.placement import Placement, PlacementError

LIMIT = 0.05
TS = 0.01


def _rt_prefix(priority: int = 20) -> list[str]:
    """The words that run a process at real-time ``priority`` (SCHED_RR); none where the OS refuses."""
    p = Placement(rt_priority=priority)
    try:
        p.check()
    except PlacementError:
        return []
    return p.command_prefix()


#: the loop's processes and the observer (module doc)
RT = _rt_prefix()


@contextlib.contextmanager
def rt_test_process(priority: int = 20):
    """This process at the loops' real-time priority while the block runs, where the OS allows
    it, for a test whose telemetry source is the test process itself (its rclpy threads,
    created inside the block, inherit it): beside busy processes the source then keeps up
    with the controller it feeds, as the loops' own source nodes do."""
    try:
        Placement(rt_priority=priority).apply()
    except OSError:
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

#: serial: its loops run at a real-time priority, above every normal process: beside them a
#: parallel worker's real-time tests lost messages (a recorder missed /clock samples of a
#: replay) and its own timing bounds were missed; make test runs it after the parallel part
pytestmark = [pytest.mark.slow, pytest.mark.ros, pytest.mark.serial]


# --------------------------------------------------------------------------------------
# processes
# --------------------------------------------------------------------------------------
@pytest.fixture(autouse=True)
def domain(monkeypatch):
    """A ROS domain no other cooperating test holds (ros_helpers), for every process here."""
    with free_domain() as d:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield d


@pytest.fixture
def procs(tmp_path):
    pr = Processes(tmp_path)
    yield pr
    pr.close()


def overlay(tmp: Path, name: str, sections: dict) -> Path:
    return write_params(tmp / f"{name}.yaml", sections)


#: the fault tests use a faster DMPC (Tr = 1 s settles in about 4 s, Tr = 7 s in 27 s)
FAST = {"controller": {"Tr_s": 1.0, "safety.diagnostics_period_s": 0.25},
        # the reference node starts with the loop, right after the observer, and its profile
        # at the first fin command it hears (the loop closed, as the simulated plant's first
        # Imu would be without the relay in between); the step 4 s later: the observer has
        # had the whole start-up and more than one Fast DDS announcement period (3 s) to
        # match the reference publisher, even when first announcements are lost on a loaded
        # machine (started only after the loop had closed, at 2.5 s the observer sometimes
        # matched it after the step)
        "reference": {"start_s": 4.0, "amplitude_rad": 0.1, "duration_s": 0.0,
                      "start_on": "fin/command", "start_timeout_s": 600.0}}


# --------------------------------------------------------------------------------------
# a peer node in the test process
# --------------------------------------------------------------------------------------
class Peer:
    """rclpy in the test process, on its own context: publish Imu, collect outputs."""

    def __init__(self, name: str = "fault_peer"):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Float64

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.imu_pub = self.node.create_publisher(Imu, "imu", QoSProfile(depth=100))
        self.commands: list[float] = []
        self.diagnostics: list = []
        self.diagnostics_stamp_ns: list[int] = []        # the header stamp of each status
        self.node.create_subscription(Float64, "fin/command", lambda m: self.commands.append(m.data),
                                      QoSProfile(depth=1000))
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diag, QoSProfile(depth=100))
        self.references: list[float] = []                # when each /pitch/reference came [monotonic s]
        self.node.create_subscription(Float64, "pitch/reference",
                                      lambda m: self.references.append(time.monotonic()),
                                      QoSProfile(depth=100))

    def _on_diag(self, msg) -> None:
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for s in msg.status:
            self.diagnostics.append((s.level[0] if isinstance(s.level, bytes) else s.level, s.message,
                                     {kv.key: kv.value for kv in s.values}))
            self.diagnostics_stamp_ns.append(stamp_ns)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return cond()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def wait_subscribed(peer: Peer, procs: Processes, name: str, timeout: float = 120.0) -> None:
    """Until the controller's Imu subscription matches ours (start-up is slow on a busy machine)."""
    ok = peer.spin_until(lambda: peer.imu_pub.get_subscription_count() >= 1 or not procs.alive(name),
                         timeout)
    assert ok and procs.alive(name), f"{name} did not start:\n{procs.log(name)[-2000:]}"


def imu_message(fields: dict):
    """An Imu from the fuzz fields (stamps already split into sec / nanosec)."""
    from sensor_msgs.msg import Imu

    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = fields["sec"], fields["nanosec"]
    m.header.frame_id = fields["frame_id"]
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = fields["q"]
    m.orientation_covariance[0] = fields["orientation_cov0"]
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = fields["w"]
    m.angular_velocity_covariance[0] = fields["rate_cov0"]
    m.linear_acceleration.x = fields["w"][0]
    return m


# --------------------------------------------------------------------------------------
# fuzzing a live controller
# --------------------------------------------------------------------------------------
#: samples the live fuzz has the controller count; the controller's reports in a row with
#: its count standing still that say the samples still missing were lost in transport
TARGET = 10_000
QUIET = 5


def test_fuzz_live_controller(procs, tmp_path):
    """>= 10 000 random and malformed Imu messages into a running controller process; the
    sender (this process) at the controller's real-time priority (rt_test_process)."""
    # the controller's own count of what it saw (/diagnostics every 5 ms: accepted +
    # rejected) paces the sender; the watchdog itself is fuzzed in test_fuzz_core and
    # tested live in the dropout test
    cfg = overlay(tmp_path, "fuzz", {"controller": {"safety.diagnostics_period_s": 0.005,
                                                    "safety.watchdog_periods": 100000,
                                                    "safety.startup_timeout_s": 1000.0}})
    procs.node("controller", "controller", params=[cfg])
    with rt_test_process():
        _fuzz_live(procs)
    assert "Traceback" not in procs.log("controller")


def _fuzz_live(procs) -> None:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
    from test_fuzz_core import any_quat, cov0, frame, number

    peer = Peer()
    try:
        wait_subscribed(peer, procs, "controller")
        int32 = st.integers(-2 ** 31, 2 ** 31 - 1)
        uint32 = st.integers(0, 2 ** 32 - 1)
        stamp = st.sampled_from(["now"] * 5 + ["back", "dup", "wild", "zero"])
        msg = st.fixed_dictionaries(dict(stamp=stamp, wsec=int32, wnsec=uint32, frame_id=frame,
                                         q=any_quat, orientation_cov0=cov0,
                                         w=st.tuples(number, number, number), rate_cov0=cov0))
        sent = [0]
        lost = [0]          # best effort: a sample the transport dropped is never counted
        last = [time.time_ns()]

        def send(fields: dict) -> None:
            now = time.time_ns()
            t = {"now": now, "back": last[0] - 30_000_000, "dup": last[0], "zero": 0}.get(fields["stamp"])
            if t is None or t < 0:
                fields["sec"], fields["nanosec"] = fields["wsec"], fields["wnsec"]
            else:
                fields["sec"], fields["nanosec"] = divmod(t, 1_000_000_000)
                last[0] = t
            peer.imu_pub.publish(imu_message(fields))
            sent[0] += 1

        def counted(d: dict) -> int:
            """The samples a report says the controller took: accepted + refused."""
            return int(d.get("accepted", 0)) + int(d.get("rejected", 0))

        def seen() -> int:
            return counted(peer.diagnostics[-1][2]) if peer.diagnostics else 0

        def drained(sent_ns: int) -> bool:
            """The controller counted every sample not lost, or made QUIET reports after
            ``sent_ns`` (its clock is the system clock) with its count standing still: nothing
            was left in its queue, the samples still missing were dropped in transport."""
            if seen() >= sent[0] - lost[0] or not procs.alive("controller"):
                return True
            recent = zip(peer.diagnostics[-4 * QUIET:], peer.diagnostics_stamp_ns[-4 * QUIET:], strict=True)
            after = [counted(d) for (_, _, d), t in recent if t > sent_ns]
            return len(after) >= QUIET and len(set(after[-QUIET:])) == 1

        @settings(max_examples=600, deadline=None, database=None,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                         HealthCheck.large_base_example])
        @given(st.lists(msg, min_size=26, max_size=26))
        def fuzz(batch):
            if seen() >= TARGET:
                return
            for i in range(0, len(batch), 8):          # the Imu queue (best effort) holds 10
                chunk = batch[i:i + 8]
                for fields in chunk:
                    send(dict(fields))
                sent_ns = time.time_ns()
                # a safety net only: the controller reports every 5 ms of its own clock
                assert peer.spin_until(lambda t=sent_ns: drained(t), 300.0), \
                    f"the controller stopped reporting:\n{procs.log('controller')[-2000:]}"
                assert procs.alive("controller"), procs.log("controller")[-2000:]
                lost[0] = max(lost[0], sent[0] - seen())

        fuzz()
        peer.spin_for(1.0)
        assert procs.alive("controller"), procs.log("controller")[-2000:]
        cmds = np.array(peer.commands)
        assert cmds.size > 0 and np.all(np.isfinite(cmds)) and np.all(np.abs(cmds) <= LIMIT)
        diag = peer.diagnostics[-1][2] if peer.diagnostics else {}
        n_seen = seen()
        print(f"\nfuzz live: sent {sent[0]} Imu, controller saw {n_seen}, {lost[0]} lost in transport "
              f"(accepted {diag.get('accepted')}, rejected {diag.get('rejected')}), "
              f"{cmds.size} commands, all finite, max |u| = {np.max(np.abs(cmds)):.4f} rad; "
              f"rejections: { {k: v for k, v in diag.items() if k.startswith('rejected_') and v != '0'} }")
        assert n_seen >= TARGET, f"only {n_seen} of {sent[0]} samples reached the controller"
        assert cmds.size <= int(diag.get("law_ticks", 0)) + int(diag.get("held_ticks", 0)) + \
            int(diag.get("failsafe_ticks", 0))                # at most one command per law tick
    finally:
        peer.close()


# --------------------------------------------------------------------------------------
# the closed loop in real time, with the relay between the sensor and the controller
# --------------------------------------------------------------------------------------
OBSERVED = ["/pitch/true", "/pitch/reference", "/fin/command", "/fin/deflection"]
GRAPH_NODES = ("plant", "actuator", "sensor")


def py(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


class Loop:
    """observer, reference, plant, actuator, sensor (on imu_raw), relay, controller
    [, recorder], and a peer node in this process. The reference starts with the rest and its
    profile at the first fin command (FAST); ``reference=False`` leaves it to
    ``start_reference``."""

    def __init__(self, folder: Path, relay_args=(), controller="controller", params=None,
                 prefix_rest=(), prefix_controller=(), env_rest=None, env_controller=None, peer=True,
                 record=False, reference=True):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.procs = Processes(folder)
        self.params = overlay(folder, "fast", {**FAST, **(params or {})})
        self.kind = controller
        self.prefix_rest, self.env_rest = list(prefix_rest) + RT, env_rest
        self.prefix_controller, self.env_controller = list(prefix_controller) + RT, env_controller
        rest = dict(prefix=self.prefix_rest, env=env_rest)
        # the peer first: its subscriptions match the nodes while they start
        self.peer = Peer() if peer else None
        self.npz = folder / "observed.npz"
        self.procs.start("observer", py("dmpc_pitch.bench.fault_tools", "observe", str(self.npz), *OBSERVED),
                         **rest)
        if reference:
            self.start_reference()
        self.bag_dir = folder / "bag"
        if record:
            self.procs.start("recorder", py("dmpc_pitch.bag.recorder_node", "--ros-args", "-p",
                                            f"output_dir:={self.bag_dir}"), **rest)
        for n in GRAPH_NODES:
            remap = ["-r", "imu:=imu_raw"] if n == "sensor" else []
            self.procs.node(n, n, *remap, params=[self.params], **rest)
        self.relay_stats = folder / "relay.json"
        self.procs.start("relay", py("dmpc_pitch.bench.fault_tools", *relay_args, "--stats",
                                     str(self.relay_stats)), **rest)
        self.start_controller("controller")

    def start_controller(self, name: str):
        return self.procs.node(name, self.kind, params=[self.params],
                               prefix=self.prefix_controller, env=self.env_controller)

    def wait_commands(self, n: int = 20, timeout: float = 120.0, name: str = "controller") -> None:
        """Until the loop is closed: ``n`` more fin commands seen."""
        start = len(self.peer.commands)
        ok = self.peer.spin_until(lambda: len(self.peer.commands) >= start + n
                                  or not self.procs.alive(name), timeout)
        assert ok and self.procs.alive(name), self.procs.log(name)[-2000:]

    def start_reference(self) -> None:
        self.procs.node("reference", "reference", params=[self.params],
                        prefix=self.prefix_rest, env=self.env_rest)

    def close(self):
        if self.peer is not None:
            self.peer.close()
        self.procs.close()

    def data(self) -> dict:
        """topic -> (receive time [s, system clock], values) from the observer."""
        assert self.npz.exists(), self.procs.log("observer")[-1000:]
        z = np.load(self.npz)
        out = {}
        for t in OBSERVED:
            key = t.strip("/").replace("/", "_")
            out[t] = (z[key + "_t_ns"] * 1e-9, z[key])
        return out

    def relay(self) -> dict:
        return json.loads(self.relay_stats.read_text())


def step_response(d: dict, amplitude: float = 0.1):
    """(t since the reference step, pitch) and the step's metrics (analysis.metrics)."""
    from dmpc_pitch.analysis.metrics import fin_metrics, step_metrics

    tr, ref = d["/pitch/reference"]
    assert ref.size and ref[0] < 0.5 * amplitude, "the observer missed the reference step"
    t_step = tr[np.argmax(ref >= 0.5 * amplitude)]
    tp, pitch = d["/pitch/true"]
    keep = tp >= t_step
    m = step_metrics(tp[keep] - t_step, pitch[keep], amplitude, y_initial=float(pitch[keep][0]))
    tc, cmd = d["/fin/command"]
    m.update(fin_metrics(tc[tc >= t_step] - t_step, cmd[tc >= t_step], LIMIT))
    return tp[keep] - t_step, pitch[keep], m


def run_step(loop: Loop, after_step_s: float) -> None:
    """Until the loop is closed and the reference's profile has started, then
    ``after_step_s`` past its step."""
    loop.wait_commands()
    refs = loop.peer.references
    assert loop.peer.spin_until(lambda: bool(refs), 120.0), loop.procs.log("reference")[-1000:]
    seen = Path(f"{loop.npz}.seen_pitch_reference")           # the observer has it too
    assert loop.peer.spin_until(seen.exists, 60.0), "the observer never saw /pitch/reference"
    assert time.monotonic() - refs[0] < FAST["reference"]["start_s"], "the observer matched after the step"
    loop.peer.spin_for(max(0.0, FAST["reference"]["start_s"] - (time.monotonic() - refs[0])) + after_step_s)


def last_diagnostics(peer: Peer) -> dict:
    assert peer.diagnostics, "no /diagnostics received"
    return peer.diagnostics[-1][2]


# --------------------------------------------------------------------------------------
# message loss and delay
# --------------------------------------------------------------------------------------
CONDITIONS = {"clean": [], "drop 10 %": ["--drop", "0.1"], "drop 30 %": ["--drop", "0.3"],
              "delay 20 ms": ["--delay-ms", "20"]}


def test_message_loss_and_delay_keep_the_loop_stable(tmp_path):
    """10 % and 30 % of the Imu dropped, 20 ms extra delay: DMPC step metrics vs the clean run."""
    rows = {}
    for i, (name, args) in enumerate(CONDITIONS.items()):
        loop = Loop(tmp_path / f"run{i}", relay_args=args)
        try:
            run_step(loop, 6.0)
            diag = last_diagnostics(loop.peer)
        finally:
            loop.close()
        _, pitch, m = step_response(loop.data())
        rows[name] = (m, loop.relay(), diag, pitch)
    print("\n| condition | rise s | settling s | overshoot % | ss error rad | fin at limit s "
          "| Imu dropped | catch-up steps | rejected | watchdog trips |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (m, relay, diag, _) in rows.items():
        print(f"| {name} | {m['rise_time_s']:.2f} | {m['settling_time_s']:.2f} | {m['overshoot_pct']:.2f} "
              f"| {m['ss_error']:.2e} | {m['time_at_limit_s']:.2f} | {relay['dropped']}/{relay['received']} "
              f"| {diag['held_ticks']} | {diag['rejected']} | {diag['watchdog_trips']} |")
    clean = rows["clean"][0]
    for name, (m, _relay, diag, pitch) in rows.items():
        n = pitch.size
        assert np.all(np.abs(pitch) < 0.2), name                       # bounded, no divergence
        err = np.abs(pitch - 0.1)
        assert err[-n // 6:].max() < max(0.01, 0.8 * err[n // 3:n // 2].max()), name   # decaying
        reasons = {k: v for k, v in diag.items() if k.startswith("rejected_") and v != "0"}
        assert diag["rejected"] == "0", (name, reasons)                # lost or late, never refused
        if diag["watchdog_trips"] == "0" and rows["clean"][2]["watchdog_trips"] == "0":
            # no stall of the machine in either run (a stall trips the watchdog, which is
            # a disturbance of its own): the step metrics match the clean run's
            assert m["settled"] and abs(m["ss_error"]) < 0.005, name
            assert m["overshoot_pct"] <= clean["overshoot_pct"] + 10.0, name
            assert m["settling_time_s"] <= 1.5 * clean["settling_time_s"] + 0.5, name
    for name, frac in (("drop 10 %", 0.1), ("drop 30 %", 0.3)):
        relay = rows[name][1]
        assert abs(relay["dropped"] / relay["received"] - frac) < 0.05


# --------------------------------------------------------------------------------------
# a 0.5 s telemetry dropout
# --------------------------------------------------------------------------------------
def test_dropout_failsafe_and_recovery(tmp_path):
    """No Imu for 0.5 s: the fins go to the safe value after N periods, then a slewed return."""
    periods, slew = 10, 0.5
    loop = Loop(tmp_path, relay_args=["--cut-s", "0.5"])
    try:
        run_step(loop, 4.0)
        before = last_diagnostics(loop.peer)
        loop.procs.procs["relay"].send_signal(signal.SIGUSR1)
        loop.peer.spin_for(3.0)
        diags = list(loop.peer.diagnostics)
    finally:
        loop.close()
    relay = loop.relay()
    last = diags[-1][2]
    trip_after = float(last["trip_after_s"])
    levels = [d[0] for d in diags]
    d = loop.data()
    tc, cmd = d["/fin/command"]
    cut0, cut1 = relay["last_before_cut_ns"] * 1e-9, relay["first_after_cut_ns"] * 1e-9
    safe = np.nonzero((tc > cut0) & (tc < cut1 + 0.05) & (cmd == 0.0))[0]
    first_safe_s = tc[safe[0]] - cut0
    back = int(np.searchsorted(tc, tc[safe[-1]], side="right"))
    du = np.abs(np.diff(cmd[back - 1:back + 10]))           # the slewed return from the safe value
    _, pitch = d["/pitch/true"]
    print(f"\ndropout: {relay['cut']} Imu cut ({(cut1 - cut0):.3f} s without one), watchdog after "
          f"{trip_after * 1e3:.1f} ms on the node clock (limit {periods} periods "
          f"= {periods * TS * 1e3:.0f} ms + 1 period), first safe command seen "
          f"{first_safe_s * 1e3:.1f} ms after the last Imu; "
          f"levels seen {sorted(set(levels))}; max |du| over the 10 commands after: {du.max():.4f} rad "
          f"(slew bound {slew * TS:.4f}); final pitch {pitch[-1]:.4f} rad")
    assert relay["cut"] >= 30
    assert last["state"] == "running"
    assert int(last["watchdog_trips"]) > int(before["watchdog_trips"])     # the cut tripped it
    assert int(last["recoveries"]) > int(before["recoveries"])             # and it came back
    assert periods * TS < trip_after <= (periods + 1) * TS + 0.05      # + scheduling slack
    assert 2 in levels and levels[-1] != 2                              # ERROR seen, and left
    assert np.all(cmd[safe[0]:back] == 0.0)                              # held at the safe value
    assert du.max() <= 2 * slew * TS + 1e-9                             # no jump (one lost sample)
    assert abs(pitch[-1] - 0.1) < 0.01 and np.all(np.abs(cmd) <= LIMIT)


# --------------------------------------------------------------------------------------
# SIGKILL and restart
# --------------------------------------------------------------------------------------
def test_controller_sigkill_and_restart(tmp_path):
    """The controller dies mid-run; the rest keeps running; a new one takes over."""
    # the new controller waits for the fin position this long before it starts from its own
    # state (safety.takeover_wait_s, 0.5 s by default): beside busy processes its discovery of
    # the actuator's writer once took longer ("no fin position ... within 0.5 s"), and what is
    # tested here is the take-over from the fins, not how fast a new process discovers them
    loop = Loop(tmp_path, record=True,
                params={"controller": {**FAST["controller"], "safety.takeover_wait_s": 5.0}})
    others = (*GRAPH_NODES, "relay", "observer", "reference")
    try:
        run_step(loop, 1.0)
        loop.procs.procs["controller"].kill()
        loop.procs.procs["controller"].wait(10)
        loop.peer.spin_for(1.0)
        dead = [n for n in others if not loop.procs.alive(n)]
        assert not dead, f"died with the controller: {dead}: " + \
            " | ".join(loop.procs.log(n)[-600:] for n in dead)
        t_restart = time.time()
        loop.start_controller("controller2")
        loop.wait_commands(name="controller2")
        loop.peer.spin_for(7.0)
        dead = [n for n in (*others, "controller2") if not loop.procs.alive(n)]
        assert not dead, f"died after the restart: {dead}"
        recorder_alive = loop.procs.alive("recorder")
    finally:
        loop.close()
    d = loop.data()
    tc, cmd = d["/fin/command"]
    gaps = np.diff(tc)
    g = int(np.argmax(gaps))
    td, defl = d["/fin/deflection"]
    held = defl[(td > tc[g] + 0.5) & (td < t_restart)]         # killed, not yet restarted
    tp, pitch = d["/pitch/true"]
    err0 = abs(pitch[np.searchsorted(tp, tc[g + 1])] - 0.1)
    print(f"\nSIGKILL: command gap {gaps[g]:.2f} s ({g + 1} commands before, {cmd.size - g - 1} after); "
          f"actuator held {held.mean():.5f} rad (spread {np.ptp(held):.1e}); first new command seen "
          f"{cmd[g + 1]:.5f} vs last old {cmd[g]:.5f}, "
          f"max |du| after {np.abs(np.diff(cmd[g + 1:])).max():.4f}; "
          f"pitch error {err0:.4f} rad at the take-over, {abs(pitch[-1] - 0.1):.4f} rad at the end")
    assert gaps[g] >= 1.0                                   # the commands stopped for the kill
    assert np.ptp(held) < 1e-4 and abs(held.mean() - cmd[g]) < 1e-3   # the actuator held it
    assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd) <= LIMIT)
    assert abs(pitch[-1] - 0.1) < max(0.01, 0.3 * err0)     # the new controller closes the loop
    # it took over from the fins (slewed, 0.005 rad a tick; a lost fin sample or two allowed),
    # not from its own start (a jump to the fin limit when the position came too late). The
    # new controller's first commands go out before a reader has matched its new writer (a
    # new process: discovery; beside busy processes the observer once missed six): the
    # recording's sequence numbers say how many it had sent by the first one kept
    if recorder_alive:                                      # the MCAP recording shows the gap
        from dmpc_pitch.analysis.log import read_log

        rec = read_log(sorted(loop.bag_dir.glob("*.mcap"))[-1], topics={"/fin/command": ()})
        series = rec.get("/fin/command")
        t_rec = series.log_time_ns * 1e-9
        k = int(np.argmax(np.diff(t_rec)))
        sent = int(series.sequence[k + 1])                  # the new writer's count, from 1
        first = float(series.fields["data"][k + 1])
        print(f"recording: /fin/command gap {np.diff(t_rec).max():.2f} s; the new controller's first "
              f"command kept is number {sent} of what it sent: {first:.5f} rad")
        assert np.diff(t_rec).max() >= 1.0
        assert 1 <= sent and abs(first - cmd[g]) <= 0.005 * sent + 0.015
    else:
        print("recorder died during the run (not part of this test): " + loop.procs.log("recorder")[-300:])
        assert abs(cmd[g + 1] - cmd[g]) <= 0.02


# --------------------------------------------------------------------------------------
# two hosts: network namespaces joined by a veth pair
# --------------------------------------------------------------------------------------
def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """Namespaces A (flight computer) and B (ground), a veth pair, nothing else."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("two-host test needs root and iproute2 (ip netns)")
    tag = f"{os.getpid() % 100000}"
    a, b, va, vb = f"dpa{tag}", f"dpb{tag}", f"dpva{tag}", f"dpvb{tag}"
    net = f"10.{200 + os.getpid() % 50}.{os.getpid() % 250}"
    ip_a, ip_b = f"{net}.1", f"{net}.2"
    made = []
    try:
        for ns in (a, b):
            _ip("netns", "add", ns)
            made.append(ns)
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        for ns, dev, addr in ((a, va, ip_a), (b, vb, ip_b)):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)   # discovery multicast on the link
    except subprocess.CalledProcessError as exc:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
        pytest.skip(f"network namespaces not allowed here: {exc.stderr.strip() or exc}")
    yield dict(a=a, b=b, va=va, vb=vb, ip_a=ip_a, ip_b=ip_b)
    for ns in (a, b):
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)


def veth_packets(ns: str, dev: str) -> tuple[int, int]:
    def read(name: str) -> int:
        out = subprocess.run(["ip", "netns", "exec", ns, "cat", f"/sys/class/net/{dev}/statistics/{name}"],
                             capture_output=True, text=True, check=True)
        return int(out.stdout)

    return read("rx_packets"), read("tx_packets")


def test_two_hosts_over_a_veth_pair(tmp_path, two_hosts):
    """The controller in namespace A, the rest of the graph in B; DDS over the veth only."""
    h = two_hosts
    dds = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    # discovery over the veth is slower than on loopback (seconds under load): the step
    # comes late enough that the observer has matched the reference publisher before it
    ref = {**FAST["reference"], "start_s": 10.0}
    loop = Loop(tmp_path, prefix_rest=["ip", "netns", "exec", h["b"]],
                prefix_controller=["ip", "netns", "exec", h["a"]],
                env_rest={**dds, "ROS_STATIC_PEERS": h["ip_a"]},
                env_controller={**dds, "ROS_STATIC_PEERS": h["ip_b"]}, peer=False,
                params={"reference": ref}, reference=False)
    try:
        deadline = time.monotonic() + 120.0
        while "DMPC gains" not in loop.procs.log("controller") and time.monotonic() < deadline:
            assert loop.procs.alive("controller"), loop.procs.log("controller")[-2000:]
            time.sleep(0.2)
        while veth_packets(h["a"], h["va"])[1] < 200 and time.monotonic() < deadline:
            time.sleep(0.2)                           # commands flowing out of A
        loop.start_reference()
        while "reference: step" not in loop.procs.log("reference") and time.monotonic() < deadline:
            time.sleep(0.2)
        started = time.monotonic()                    # the reference node's clock starts about now
        seen = Path(f"{loop.npz}.seen_pitch_reference")
        while not seen.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert seen.exists(), "the observer never saw /pitch/reference"
        assert time.monotonic() - started < ref["start_s"], "the observer matched after the step"
        time.sleep(max(0.0, ref["start_s"] - (time.monotonic() - started)) + 9.0)
        rx, tx = veth_packets(h["a"], h["va"])
        assert all(loop.procs.alive(n) for n in ("controller", *GRAPH_NODES, "relay", "observer"))
    finally:
        loop.close()
    d = loop.data()
    tc, cmd = d["/fin/command"]
    _, pitch = d["/pitch/true"]
    _, _, m = step_response(d)
    print(f"\ntwo hosts: {cmd.size} fin commands crossed the veth into B; veth in A rx {rx} / tx {tx} "
          f"packets; step: rise {m['rise_time_s']:.2f} s, settling {m['settling_time_s']:.2f} s, "
          f"final pitch {pitch[-1]:.4f} rad")
    assert cmd.size > 500 and rx > 500 and tx > 500
    assert np.all(np.abs(cmd) <= LIMIT)
    assert abs(pitch[-1] - 0.1) < 0.01                      # the loop is closed across the link


# --------------------------------------------------------------------------------------
# the controller alone against an external telemetry source: a replayed flight
# --------------------------------------------------------------------------------------
def test_controller_against_a_replayed_flight(tmp_path, procs):
    """docs/flight_logs.md recipe: only the controller runs; the replay node feeds the Imu and
    the attitude setpoint of a real PX4 flight (20 s of a ULog, imported with import-ulog) in
    place of the simulator. Real time: the replay plays the log at its own pace (irregular
    8-16 ms intervals, a 76 ms gap), which is the property under test."""
    pytest.importorskip("dmpc_pitch.bag.replay_node")
    from dmpc_pitch.analysis.log import read_log
    from dmpc_pitch.bag.ulog_import import import_ulog

    bag = tmp_path / "px4_flight"
    import_ulog(ROOT / "test" / "data" / "px4_sample_20s.ulg", bag)
    n_imu = len(read_log(bag, topics={"/imu": ()}).get("/imu"))
    cfg = overlay(tmp_path, "alone", {"controller": {"Tr_s": 1.0, "safety.diagnostics_period_s": 0.25}})
    # both at the loops' real-time priority: the log's own 76 ms gap leaves the watchdog (100 ms)
    # 24 ms, which a replay at normal priority beside busy processes overran once
    procs.node("controller", "controller", params=[cfg], prefix=RT)
    peer = Peer()
    try:
        wait_subscribed(peer, procs, "controller")
        procs.start("replay", py("dmpc_pitch.bag.replay_node", "--ros-args", "-p", f"bag:={bag}",
                                 "-p", "topics:=['/imu', '/pitch/reference']",
                                 "-p", "wait_for_subscribers_s:=10.0"), prefix=RT)
        assert peer.spin_until(lambda: not procs.alive("replay"), 120.0), procs.log("replay")[-1000:]
        peer.spin_for(1.0)
    finally:
        peer.close()
    assert procs.procs["replay"].returncode == 0, procs.log("replay")[-1000:]
    during = [d for d in peer.diagnostics if int(d[2]["accepted"]) > 0 and d[2]["state"] == "running"]
    last = peer.diagnostics[-1]
    cmds = np.array(peer.commands)
    print(f"\nreplayed PX4 flight: {n_imu} Imu in the log; the controller alone accepted "
          f"{during[-1][2]['accepted']}, rejected {during[-1][2]['rejected']}, levels while fed "
          f"{sorted({d[0] for d in during})}, after the end of the log: level {last[0]} "
          f"({last[1]}); final counts "
          f"{ {k: v for k, v in last[2].items() if v not in ('0', '0.0', 'nan')} }")
    fed = during[-1][2]
    # best-effort transport on loopback may lose a sample on a loaded machine; nothing is refused
    assert int(fed["accepted"]) >= 0.9 * n_imu and int(fed["rejected"]) == 0
    assert int(fed["watchdog_trips"]) == 0                            # the 76 ms gap is no trip
    assert {d[0] for d in during} <= {0, 1} and last[0] == 2          # fed: OK / WARN; then failsafe
    assert np.all(np.isfinite(cmds)) and np.all(np.abs(cmds) <= LIMIT)


# --------------------------------------------------------------------------------------
# the separate Float64 pitch topic, live
# --------------------------------------------------------------------------------------
def test_float64_pitch_topic_live(tmp_path, procs):
    """telemetry.pitch_source 'topic': Theta from pitch/measured, the Imu gives rate and stamp.
    (No take-over wait: the first samples come within its window of the node's start, and
    this test counts how they are judged.)"""
    from std_msgs.msg import Float64

    cfg = overlay(tmp_path, "topic", {"controller": {"telemetry.pitch_source": "topic",
                                                     "safety.diagnostics_period_s": 0.2,
                                                     "safety.takeover_wait_s": 0.0}})
    procs.node("controller", "controller", params=[cfg])
    peer = Peer()
    pitch_pub = peer.node.create_publisher(Float64, "pitch/measured", 10)
    try:
        wait_subscribed(peer, procs, "controller")
        assert peer.spin_until(lambda: pitch_pub.get_subscription_count() >= 1, 60.0)
        fields = dict(frame_id="imu_link", q=(math.nan,) * 4, orientation_cov0=0.0, w=(0.0, -0.02, 0.0),
                      rate_cov0=0.0)

        def imu_now():
            t = time.time_ns()
            peer.imu_pub.publish(imu_message({**fields, "sec": t // 10 ** 9, "nanosec": t % 10 ** 9}))

        # no pitch yet: stale. The controller's Imu reader is best-effort: what is sent before
        # it has matched this writer (our side sees the match first) is lost, so the stale
        # samples go on until its report counts one (once it took 270 ms: 17 of 20 lost)
        def stale_counted() -> int:
            return int(peer.diagnostics[-1][2].get("rejected_pitch_stale", "0")) if peer.diagnostics else 0

        sent = 0
        while sent < 20 or not stale_counted():
            assert sent < 6000, "the controller counted none of 60 s of Imu samples"
            imu_now()
            sent += 1
            peer.spin_for(0.01)
        for _ in range(50):                                   # pitch then Imu, every 10 ms
            pitch_pub.publish(Float64(data=0.05))
            peer.spin_for(0.002)
            imu_now()
            peer.spin_for(0.008)
        peer.spin_for(0.6)
        diag = last_diagnostics(peer)
    finally:
        peer.close()
    print(f"\npitch topic: accepted {diag['accepted']}, rejected_pitch_stale {diag['rejected_pitch_stale']}, "
          f"nonfinite {diag['rejected_nonfinite']}")
    assert int(diag["rejected_pitch_stale"]) >= 5 and int(diag["accepted"]) >= 40   # (first Imu may be lost)
    assert diag["rejected_nonfinite"] == "0"                  # the (NaN) quaternion is not read
