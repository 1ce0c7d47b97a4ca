"""The recorder in a real graph run (launcher --record): every message the graph published.

An independent observer (test/ros_helpers.py, keep-all) collects what the loop publishes
at 100 Hz; the recording, read by the mcap library and by rosbags, must hold the same
messages, every topic's sequence numbers from 1 without a gap (/clock and /diagnostics
too), and its analysis must equal the offline simulation of the same configuration.
In real time the recording must start with each publisher's first message: the
reference step and the plant at rest before the loop acts.
"""

import subprocess
import sys

import numpy as np
import pytest
from ros_helpers import Observer, free_domain, ros_env, wait_for
from test_bag_recorder import by_topic_mcap, by_topic_rosbags, recorder_stats

from dmpc_pitch.analysis.report import analyze_arrays
from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.params import TimingParams
from dmpc_pitch.sim.closed_loop import simulate

pytestmark = pytest.mark.ros
DATA = ("/pitch/true", "/pitch_rate/true", "/fin/deflection", "/imu", "/pitch/reference", "/fin/command")
#: what the observer collects: its executor takes one message per callback, too slow for
#: the 400 Hz topics of a faster-than-real-time run (those are checked by their sequence
#: numbers and against the offline loop instead)
OBSERVED = ("/imu", "/pitch/reference", "/fin/command")


def assert_from_the_first(mc, topics):
    """Each topic's recorded sequence numbers are 1, 2, ..., n (one publisher each)."""
    for topic in topics:
        seqs = sorted(m.sequence for m, _ in mc[topic])
        assert seqs == list(range(1, len(seqs) + 1)), (topic, seqs[:3], len(seqs))


def test_sim_time_graph_run_is_recorded_completely(tmp_path):
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    duration = 3.0
    with free_domain() as d:
        obs = Observer(d, {t: (Imu if t == "/imu" else Float64) for t in OBSERVED}, name="bag_graph_observer")
        try:
            cmd = [sys.executable, "-m", "dmpc_pitch.launcher", "--controller", "compensator", "--sim-time",
                   "--duration", str(duration),
                   "--record", str(tmp_path / "rec"), "--log-dir", str(tmp_path / "logs"), "--quiet"]
            done = subprocess.run(cmd, env=ros_env(d, tmp_path), capture_output=True, text=True,
                                  timeout=300, check=False)
            assert done.returncode == 0, done.stdout + done.stderr
            (path,) = sorted((tmp_path / "rec").glob("*.mcap"))
            assert f"[run] recorder: wrote {path}" in done.stdout and "complete" in done.stdout
            mc, meta = by_topic_mcap(path)
            # the observer's executor takes one message per callback: let it catch up
            wait_for(lambda: all(obs.count(t) >= len(mc[t]) for t in OBSERVED), 60.0, "the observer")
            seen = {t: [bytes(b) for b in obs.data[t]] for t in OBSERVED}
        finally:
            obs.close()
    rb = by_topic_rosbags(path)
    assert_from_the_first(mc, (*DATA, "/clock", "/diagnostics"))
    for topic in DATA:
        rec = sorted(mc[topic], key=lambda m: m[0].sequence)
        assert sorted(raw for _, raw, _ in rb[topic]) == sorted(bytes(m.data) for m, _ in rec), topic
        if topic in seen:        # what the observer saw, up to the recorder's stop (it is stopped last,
            #                      but a node may still publish while it is being stopped)
            assert seen[topic][:len(rec)] == [bytes(m.data) for m, _ in rec], topic
    stats = recorder_stats(meta)
    assert all(stats[t]["dropped"] == stats[t]["before_start"] == 0 for t in stats), stats
    num, arr = analyze_arrays(path)
    sc = Scenario(loop=LoopParams(controller="compensator"), timing=TimingParams(physics_rate_hz=400.0))
    off = simulate(sc, duration_s=duration)
    t, y = arr["pitch"]
    ticks = np.abs(t / 0.01 - np.rint(t / 0.01)) < 1e-9
    assert np.max(np.abs(y[ticks] - off.pitch_rad)) < 1e-12
    assert np.max(np.abs(arr["command"][1] - off.command_rad)) < 1e-12
    assert_a_cut_recording_repairs_to_its_prefix(path, tmp_path, num, off)


def assert_a_cut_recording_repairs_to_its_prefix(path, tmp_path, intact, off):
    """Half of the file's bytes, repaired by finish-bag: still a sim-time recording (the
    recorder's start record), analysed like the intact prefix it holds: no missed ticks,
    commands at their sample times (equal to the offline loop), the re-run pairs every
    sample it has."""
    from dmpc_pitch.analysis.log import LogError, read_log
    from dmpc_pitch.analysis.rerun import recorded_controller, rerun
    from dmpc_pitch.bag.repair import finish

    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    fixed = tmp_path / "fixed.mcap"
    finish(cut, fixed)
    num, arr = analyze_arrays(fixed)
    assert num["recording"]["recorder"]["clock"] == "sim"
    assert num["timing"]["command_period"]["missed_ticks"] == 0
    t, u = arr["command"]
    k = np.rint(t / 0.01).astype(int)
    assert t.size > 50 and np.max(np.abs(u - off.command_rad[k])) < 1e-12
    assert intact["recording"]["recorder"]["clock"] == "sim"
    if recorded_controller(fixed) is None:    # the cut kept no /diagnostics report naming the law
        with pytest.raises(LogError, match="give --controller"):
            rerun(fixed)
    numbers, _ = rerun(fixed, controller="compensator")
    # the cut may fall after samples and before their commands: the file is in the order
    # the recorder received them, and a command the middleware delivered late (a repaired
    # loss holds back the writer's later samples; seen once: 62 ticks) lies further on in
    # the file than its sample. The re-run pairs exactly the samples whose tick's command
    # the repaired file holds.
    stamps = read_log(fixed, topics={"/imu": ()}).series["/imu"].fields["stamp_ns"]
    ticks_imu = np.rint(stamps / 1e7).astype(int)
    assert numbers["samples"] == ticks_imu.size
    assert numbers["paired"] == np.intersect1d(ticks_imu, k).size, numbers
    assert numbers["paired"] > 50 and numbers["diff_max_abs_rad"] < 1e-12


def test_real_time_graph_run_is_recorded_from_the_first_message(tmp_path):
    """Real time: the loop starts during discovery; the launcher starts it only after the
    recorder has subscribed, and the loop publishers keep their history (transient-local,
    launcher.RECORD_QUEUE_DEPTH), so what was sent before the recorder matched still
    arrives: nothing is missing at the start (300-3000 messages were before). 8 s: under
    heavy load a participant's discovery can take one 3 s announcement period, and the
    history arrives only once the recorder has matched the publisher (in a 3 s run under
    two busy loops the recorder once matched /pitch/reference only at its end: 288 of 292
    counted as before_start)."""
    with free_domain() as d:
        cmd = [sys.executable, "-m", "dmpc_pitch.launcher", "--controller", "dmpc", "--real-time",
               "--duration", "8", "--record", str(tmp_path / "rec"), "--log-dir", str(tmp_path / "logs"),
               "--quiet"]
        done = subprocess.run(cmd, env=ros_env(d, tmp_path), capture_output=True, text=True,
                              timeout=300, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    (path,) = sorted((tmp_path / "rec").glob("*.mcap"))
    mc, meta = by_topic_mcap(path)
    assert_from_the_first(mc, (*DATA, "/diagnostics"))
    stats = recorder_stats(meta)
    assert all(stats[t]["dropped"] == stats[t]["before_start"] == 0 for t in stats), stats
    first = {t: min(mc[t], key=lambda m: m[0].sequence)[1] for t in ("/pitch/reference", "/pitch/true")}
    assert first["/pitch/reference"].data == 0.1          # the step itself (start_s = 0) ...
    assert first["/pitch/true"].data == 0.0               # ... and the plant at rest before it
    assert "complete" in (tmp_path / "logs" / "recorder.log").read_text()
    num, _ = analyze_arrays(path)
    assert num["recording"]["before_first"] == num["recording"]["dropped_by_sequence"] == 0
    (step,) = num["steps"]
    assert (step["from_rad"], step["to_rad"]) == (0.0, 0.1)
