"""analysis.report on the sample recordings and on synthetic ones with known answers."""

import json
import math
import os
import shutil

import numpy as np
import pytest
from checkout import ROOT
from cli_helpers import run_cli

from dmpc_pitch.analysis import metrics
from dmpc_pitch.analysis.log import RECORDER_KEY, LogError
from dmpc_pitch.analysis.report import AnalysisOptions, analyze, analyze_arrays, write_report
from dmpc_pitch.bag.synth import ImuEncoder, cdr_float64
from dmpc_pitch.bag.writer import BagWriter
from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.params import TimingParams
from dmpc_pitch.sim.closed_loop import simulate

SAMPLE = {c: ROOT / "bags" / f"sample_{c}.mcap" for c in ("dmpc", "compensator")}


@pytest.fixture(scope="module", params=["dmpc", "compensator"])
def sample(request):
    c = request.param
    num, arr = analyze_arrays(SAMPLE[c])
    duration = float(arr["command"][0][-1])
    off = simulate(Scenario(loop=LoopParams(controller=c), timing=TimingParams(physics_rate_hz=400.0)),
                   duration_s=duration)
    return c, num, arr, off


def test_sample_steps_equal_the_offline_loop(sample):
    """The graph equals sim.closed_loop (test_graph.py), so the recorded step equals the offline one."""
    c, num, arr, off = sample
    (step,) = num["steps"]
    assert (step["t_step_s"], step["from_rad"], step["to_rad"]) == (0.0, 0.0, 0.1)
    t, y = arr["pitch"]
    ticks = np.abs(t / 0.01 - np.rint(t / 0.01)) < 1e-9
    assert ticks.sum() == off.t_s.size and np.max(np.abs(y[ticks] - off.pitch_rad)) < 1e-12
    ref = metrics.step_metrics(off.t_s, off.pitch_rad, 0.1, 0.0)
    for key in ("rise_time_s", "settling_time_s", "overshoot_pct"):
        # the recording has the 400 Hz pitch, the offline result the 100 Hz one: one
        # physics step of resolution
        assert step[key] == pytest.approx(ref[key], abs=0.0026 if key.endswith("_s") else 0.05), key


def test_sample_fins_and_oscillation_equal_the_offline_loop(sample):
    c, num, arr, off = sample
    fin = metrics.fin_metrics(off.t_s, off.command_rad, 0.05)
    for key in ("total_variation_rad", "time_at_limit_s", "max_abs_rad"):
        assert num["fin"]["command"][key] == pytest.approx(fin[key], rel=1e-9, abs=1e-12), key
    energy = metrics.oscillation_energy(off.t_s, off.command_rad)
    assert num["spectrum"]["command"]["energy"] == pytest.approx(energy, rel=1e-9)
    assert num["fin"]["deflection_exceeds_limit"] is False
    assert num["fin"]["deflection"]["max_abs_rad"] <= 0.05


def test_sample_recording_facts(sample):
    c, num, arr, off = sample
    rec = num["recording"]
    for topic in ("/pitch/true", "/pitch_rate/true", "/fin/deflection"):
        assert rec["topics"][topic]["sequence_gaps"] == 0
    assert rec["topics"]["/imu"]["count"] == off.t_s.size
    assert rec["recorder"]["clock"] == "sim"
    # lockstep: one command per sample, every period exactly Ts, none missed
    per = num["timing"]["command_period"]
    assert (per["missed_ticks"], per["min_ms"], per["max_ms"]) == (0, 10.0, 10.0)


def test_dmpc_oscillates_less_than_the_compensator():
    a, b = analyze(SAMPLE["dmpc"]), analyze(SAMPLE["compensator"])
    assert a["spectrum"]["rate"]["energy"] < 0.01 * b["spectrum"]["rate"]["energy"]
    assert a["fin"]["command"]["total_variation_rad"] < b["fin"]["command"]["total_variation_rad"]


def synthetic(path, n=3000, Ts_ns=10_000_000, missing=(1000, 1001, 2500), steps=((0, 0.0), (500, 0.1),
                                                                                    (1500, -0.05)),
              extra_commands=0, late_history=0):
    """Imu at k Ts; command sent 0.4 + 0.1 (k % 4) ms after the stamp (received 0.03 ms
    later); some ticks lost. ``extra_commands``: safe commands every Ts after the last
    sample. ``late_history``: the first commands received 3 s late, after newer ones,
    as a recorder that matched late gets them from the publisher's history (real time)."""
    ref_of = np.zeros(n)
    for k0, v in steps:
        ref_of[k0:] = v
    enc = ImuEncoder()
    late = []
    with BagWriter(path) as w:
        f64 = "std_msgs/msg/Float64"
        ci, cu = w.add_topic("/imu", "sensor_msgs/msg/Imu"), w.add_topic("/fin/command", f64)
        cw, cp = w.add_topic("/pitch/reference", f64), w.add_topic("/pitch/true", f64)
        y = 0.0
        seq = 0
        for k in range(n):
            t = 1_000_000_000 + k * Ts_ns
            y += 0.05 * (ref_of[k] - y)                      # a first-order response, pole 0.95
            w.write(cp, t + 50_000, cdr_float64(y), t, k + 1)
            w.write(cw, t + 60_000, cdr_float64(ref_of[k]), t, k + 1)
            if k in missing:
                continue
            w.write(ci, t + 100_000, enc.encode(t, y, 0.0), t + 80_000, k + 1)
            lat = 400_000 + 100_000 * (k % 4)
            seq += 1
            if seq <= late_history:
                late.append((t + lat, seq))
            else:
                w.write(cu, t + lat + 30_000, cdr_float64(0.01 * math.sin(k / 50)), t + lat, seq)
            if late and seq == late_history + 50:           # the history arrives now
                for j, (sent, s) in enumerate(late):
                    w.write(cu, t + lat + 40_000 + j, cdr_float64(0.0), sent, s)
        for j in range(extra_commands):
            t = 1_000_000_000 + (n + j) * Ts_ns + 500_000
            w.write(cu, t + 30_000, cdr_float64(0.0), t, seq + j + 1)
        if late_history:
            w.set_custom_data(RECORDER_KEY, json.dumps(dict(clock="system", topics={
                "/fin/command": dict(from_history=late_history, history_sent_until_ns=late[-1][0])})))
    return ref_of


def test_timing_and_latency_on_known_data(tmp_path):
    path = tmp_path / "syn.mcap"
    synthetic(path)
    num = analyze(path)
    per = num["timing"]["command_period"]
    assert per["missed_ticks"] == 3 and per["nominal_ms"] == 10.0
    assert sum(per["histogram"]["counts"]) == 3000 - 3 - 1
    lat = num["timing"]["latency_to_command_sent"]
    expect = np.array([0.4 + 0.1 * (k % 4) for k in range(3000) if k not in (1000, 1001, 2500)])
    assert lat["n"] == expect.size
    assert lat["p50_ms"] == pytest.approx(np.percentile(expect, 50))
    assert lat["max_ms"] == pytest.approx(0.7) and lat["min_ms"] == pytest.approx(0.4)
    assert num["timing"]["latency_to_command_received"]["p50_ms"] == pytest.approx(
        np.percentile(expect, 50) + 0.03)
    assert num["timing"]["sensor_period"]["missed_ticks"] == 3


def test_latency_pairs_each_sample_with_its_first_command(tmp_path):
    """Safe commands of a watchdog (here: 50 after the last sample, 10 ms apart) answer no
    new sample: counted, not timed (they once made the p99 latency seconds)."""
    path = tmp_path / "syn.mcap"
    synthetic(path, extra_commands=50)
    lat = analyze(path)["timing"]["latency_to_command_sent"]
    assert lat["n"] == 3000 - 3 and lat["max_ms"] == pytest.approx(0.7)
    assert lat["commands_without_new_sample"] == 50


def test_late_history_is_left_out_of_the_receive_latency_and_is_no_gap(tmp_path):
    """A real-time recorder that matched late got the first commands from the publisher's
    history, received after newer ones: the file order is not the sequence order, nothing
    is missing, and those receive times are not latencies."""
    path = tmp_path / "syn.mcap"
    synthetic(path, late_history=200)
    num = analyze(path)
    rec = num["recording"]
    assert (rec["dropped_by_sequence"], rec["before_first"]) == (3, 0)          # the 3 lost Imu
    cmd = rec["topics"]["/fin/command"]
    assert cmd["sequence_gaps"] == cmd["before_first"] == 0
    got = num["timing"]["latency_to_command_received"]
    assert got["n"] == 3000 - 3 - 200 and got["max_ms"] == pytest.approx(0.73)
    assert any("left out" in n for n in num["notes"])
    assert num["timing"]["latency_to_command_sent"]["n"] == 3000 - 3


def test_sequence_gaps_and_late_start_from_unordered_numbers():
    from dmpc_pitch.analysis.flight import before_first, sequence_gaps

    assert sequence_gaps([5, 6, 9, 1, 2, 3, 4]) == 2 and before_first([5, 6, 9, 1, 2]) == 0
    assert sequence_gaps([40, 41, 43]) == 1 and before_first([40, 41, 43]) == 39
    assert sequence_gaps([1, 2, 3, 1, 2]) == 0                 # two publishers: unknown


def test_steps_found_and_measured_on_known_data(tmp_path):
    path = tmp_path / "syn.mcap"
    synthetic(path)
    num = analyze(path)
    steps = num["steps"]
    found = [(s["t_step_s"], s["from_rad"], s["to_rad"]) for s in steps]
    assert found == [(5.0, 0.0, 0.1), (15.0, 0.1, -0.05)]
    # y(k) after a step: 1 - 0.95^(i+1) of the step; 10-90 % in ln(0.1)/ln(0.95) - ... samples
    i10, i90 = (math.ceil(math.log(1 - f) / math.log(0.95) - 1) for f in (0.1, 0.9))
    assert steps[0]["rise_time_s"] == pytest.approx((i90 - i10) * 0.01, abs=0.0101)
    assert steps[0]["overshoot_pct"] == pytest.approx(0.0, abs=1e-9)
    assert abs(steps[1]["ss_error_rad"]) < 1e-6


def test_missing_topic_lists_what_the_file_has(tmp_path):
    path = tmp_path / "syn.mcap"
    synthetic(path)
    listing = r"no topic '/nope'; it has /fin/command \(std_msgs/msg/Float64, 2997\)"
    with pytest.raises(LogError, match=listing):
        analyze(path, {"reference": "/nope:data"})
    # an absent optional topic is a note, not an error; the pitch falls back to the Imu
    num = analyze(path, {"pitch": "/pitch/true:data"})
    assert any("deflection" in n for n in num["notes"])


def test_comparison_report_files(tmp_path):
    r = write_report([SAMPLE["dmpc"], SAMPLE["compensator"]], tmp_path,
                     [AnalysisOptions(label="DMPC"), AnalysisOptions(label="compensator")])
    md = (tmp_path / "report.md").read_text()
    assert "| | DMPC | compensator |" in md and "settling time" in md
    for name in ("pitch.png", "rate.png", "fins.png", "spectra.png", "timing.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"({name})" in md
    data = json.loads((tmp_path / "report.json").read_text())
    assert [x["label"] for x in data["recordings"]] == ["DMPC", "compensator"]
    assert data["recordings"][1]["steps"][0]["overshoot_pct"] == r["results"][1]["steps"][0]["overshoot_pct"]


def cli(*args):
    """``dmpc-pitch analyze ARGS`` in this process (test_nodes starts the real executables)."""
    return run_cli("analyze", *args)


def test_cli_bad_inputs_are_one_line_without_traceback(tmp_path):
    cut = tmp_path / "cut.mcap"
    shutil.copy(SAMPLE["dmpc"], cut)
    os.truncate(cut, cut.stat().st_size - 5000)
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    cases = [((cut,), "finish-bag"), ((text,), "not an MCAP file"),
             ((tmp_path / "none.mcap",), "no such file"),
             ((SAMPLE["dmpc"], "--pitch", "/nope"), "it has /clock"),
             ((SAMPLE["dmpc"], "--times", "weird"), "expected one of auto")]
    for args, expect in cases:
        done = cli(*args, "-o", tmp_path / "out", "--no-plots")
        lines = [x for x in done.stderr.splitlines() if x.strip()]
        assert done.returncode == 2, (args, done.stderr)
        assert len(lines) == 1 and lines[0].startswith("analyze: "), (args, done.stderr)
        assert expect in lines[0], (args, done.stderr)
        assert "Traceback" not in done.stderr


def test_cli_writes_the_report(tmp_path):
    done = cli(SAMPLE["compensator"], "-o", tmp_path / "rep")
    assert done.returncode == 0, done.stderr
    assert "compensator" in done.stdout and (tmp_path / "rep" / "report.json").is_file()
