"""A user's own flight log: telemetry-only recordings, sqlite3 storage, PX4 ULog (no ROS).

The PX4 log is 20 s of a real flight log (``test/data/px4_sample_20s.ulg``, BSD-3, see
``test/data/README.md``); the others are written here, some broken on purpose.
"""

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from checkout import ROOT
from cli_helpers import run_cli
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from dmpc_pitch.analysis.log import LogError, read_log, read_raw, signal
from dmpc_pitch.analysis.report import AnalysisOptions, analyze
from dmpc_pitch.analysis.rerun import rerun
from dmpc_pitch.analysis.telemetry_review import review, stream_facts
from dmpc_pitch.analysis.ulog import read_ulog, read_ulog_log
from dmpc_pitch.bag.synth import ImuEncoder, cdr_float64
from dmpc_pitch.bag.ulog_import import import_ulog
from dmpc_pitch.bag.writer import BagWriter
from dmpc_pitch.core.frames import frd_to_flu, ned_frd_to_enu_flu, pitch_ned_frd_rad
from dmpc_pitch.core.telemetry import TelemetryFilter, theta_from_quaternion, theta_from_quaternions

ULOG = ROOT / "test" / "data" / "px4_sample_20s.ulg"
SAMPLE = ROOT / "bags" / "sample_dmpc.mcap"
TS = get_typestore(Stores.ROS2_JAZZY)
IMU, F64 = "sensor_msgs/msg/Imu", "std_msgs/msg/Float64"


def cli(*args):
    return run_cli(*args)


# --------------------------------------------------------------------------------------
# frames: PX4 NED / FRD -> REP-103 ENU / FLU
# --------------------------------------------------------------------------------------
M_EN = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)     # ENU <- NED
M_FR = np.diag([1.0, -1.0, -1.0])                                     # FRD <- FLU


def test_attitude_conversion_equals_scipy_on_random_attitudes():
    rng = np.random.default_rng(7)
    q_px4 = Rotation.random(500, random_state=rng)                  # FRD -> NED
    x, y, z, w = q_px4.as_quat().T                                  # scipy: x y z w
    ros = np.stack(ned_frd_to_enu_flu(w, x, y, z), axis=1)          # -> x y z w
    got = Rotation.from_quat(ros).as_matrix()
    want = M_EN @ q_px4.as_matrix() @ M_FR
    assert np.max(np.abs(got - want)) < 1e-12
    assert np.allclose(np.linalg.norm(ros, axis=1), 1.0) and np.all(ros[:, 3] >= 0)
    # the pitch the controller reads from the ROS orientation is PX4's nose-up pitch
    theta = theta_from_quaternions(*ros.T)
    assert np.max(np.abs(theta - pitch_ned_frd_rad(w, x, y, z))) < 1e-9
    # body vectors: FRD -> FLU is M_FR (its own inverse)
    v = rng.normal(size=(3, 50))
    assert np.array_equal(np.stack(frd_to_flu(*v)), M_FR @ v)


@pytest.mark.parametrize("theta", [0.2, -0.3, 1.0])
def test_a_nose_up_body_is_a_positive_theta(theta):
    """PX4: a rotation of +theta about FRD y (right) is nose-up; the controller must read +theta."""
    h = 0.5 * theta
    for yaw in (0.0, 1.0, -2.5):                                    # whatever the heading
        q = Rotation.from_euler("ZYX", [yaw, theta, 0.0])           # FRD -> NED, ZYX (yaw, pitch, roll)
        x, y, z, w = q.as_quat()
        ros = ned_frd_to_enu_flu(w, x, y, z)
        assert theta_from_quaternion(*(float(c) for c in ros)) == pytest.approx(theta, abs=1e-12)
    assert pitch_ned_frd_rad(math.cos(h), 0.0, math.sin(h), 0.0) == pytest.approx(theta, abs=1e-12)
    # a nose-up pitch rate: +q about FRD y is -y in FLU, i.e. the controller's Q = +q
    assert -frd_to_flu(0.0, 0.7, 0.0)[1] == pytest.approx(0.7)


def test_analysis_reads_the_theta_the_controller_reads_on_random_attitudes(tmp_path):
    """One Theta: the log analysis (arrays) and the controller's filter (one sample at a time)
    agree on attitudes with roll and yaw, where a pure-pitch formula would not."""
    rng = np.random.default_rng(3)
    rot = Rotation.from_euler("ZYX", np.column_stack([rng.uniform(-3, 3, 300), rng.uniform(-1.2, 1.2, 300),
                                                      rng.uniform(-1, 1, 300)]))
    path = tmp_path / "att.mcap"
    enc = ImuEncoder()
    with BagWriter(path) as bw:
        c = bw.add_topic("/imu", IMU)
        for k, q in enumerate(rot.as_quat()):
            t = 1_000_000_000 + k * 10_000_000
            bw.write(c, t, enc.encode_full(t, q, (0.0, 0.1, 0.0), (0.0, 0.0, 9.8)), t)
    _, th = signal(read_log(path), "/imu:pitch")
    f = TelemetryFilter()
    from dmpc_pitch.analysis.telemetry_review import imu_samples

    node = [f.imu(s, s.stamp_ns).sample.pitch_rad for s in imu_samples(read_log(path).series["/imu"].fields)]
    assert np.max(np.abs(th - np.array(node))) < 1e-12
    assert np.max(np.abs(th + 2 * np.arctan2(rot.as_quat()[:, 1], rot.as_quat()[:, 3]))) > 0.1


# --------------------------------------------------------------------------------------
# PX4 ULog
# --------------------------------------------------------------------------------------
def test_ulog_telemetry_is_read_at_its_own_timing():
    fl = read_ulog(ULOG)
    assert fl.t_us.size == 1866 and fl.rate_source.startswith("vehicle_attitude")
    d = np.diff(fl.t_us) / 1e3
    assert np.all(d > 0) and d.min() < 9 and d.max() > 60 and 90 < 1e3 / np.mean(d) < 98   # irregular ~94 Hz
    lg = read_ulog_log(ULOG)
    imu = lg.series["/imu"]
    assert np.array_equal(imu.stamp_ns, fl.t_us * 1000) and np.array_equal(imu.log_time_ns, imu.stamp_ns)
    _, th = signal(lg, "/imu:pitch")
    assert np.max(np.abs(th - pitch_ned_frd_rad(*fl.q_wxyz))) < 1e-9
    _, q = signal(lg, "/imu:rate")
    assert np.array_equal(q, fl.rate_frd[1])                       # Q = PX4's pitchspeed (nose-up +)
    assert lg.series["/pitch/reference"].fields["data"].size == 946


def _ulog_without(tmp_path, name):
    from pyulog import ULog

    u = ULog(str(ULOG))
    u._data_list = [d for d in u.data_list if d.name != name]      # pyulog has no public setter
    out = tmp_path / f"no_{name}.ulg"
    u.write_ulog(str(out))
    return out


def test_ulog_bad_input_is_one_line_and_writes_nothing(tmp_path):
    no_att = _ulog_without(tmp_path, "vehicle_attitude")
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(ULOG.read_bytes()[:300_000])
    text = tmp_path / "notes.ulg"
    text.write_text("not a log")
    cases = [(no_att, "no vehicle_attitude messages"), (cut, "truncated ULog"), (text, "not a PX4 ULog")]
    for path, expect in cases:
        for verb in ("analyze", "rerun", "import-ulog"):
            out = tmp_path / f"out_{verb}_{path.stem}"
            done = cli(verb, path, "-o", out)
            lines = [x for x in done.stderr.splitlines() if x.strip()]
            assert done.returncode == 2, (verb, path, done.stderr)
            assert len(lines) == 1 and lines[0].startswith(f"{verb}: ") and expect in lines[0], (verb, lines)
            assert not out.exists(), (verb, path)
    assert not list(tmp_path.glob(".*partial*"))
    # a cut log's complete messages, on request
    fl = read_ulog(cut, allow_truncated=True)
    assert 0 < fl.t_us.size < 1866 and fl.truncated_at is not None
    # an Imu without orientation cannot be made from a ULog (q is required)
    with pytest.raises(LogError, match="no vehicle_attitude"):
        read_ulog(no_att)


def test_ulog_analyzed_directly(tmp_path):
    out = tmp_path / "rep"
    done = cli("analyze", ULOG, "-o", out, "--html")
    assert done.returncode == 0, done.stderr
    num = json.loads((out / "report.json").read_text())
    tel = num["telemetry"]
    assert tel["samples"] == tel["accepted"] == 1866 and tel["refused_total"] == 0
    assert tel["watchdog_trips"] == 0 and tel["gaps"]["count"] >= 1 and tel["gaps"]["longest_ms"] > 60
    assert tel["held_ticks"] > 0                                      # slower intervals than Ts
    assert 7.0 < tel["interval_ms"]["p1"] < tel["interval_ms"]["p50"] < tel["interval_ms"]["p99"] < 17.0
    assert "fin" in num["omitted"] and "left out: fin" in done.stdout
    assert (out / "telemetry.png").exists() and (out / "report.html").stat().st_size > 10_000
    text = (out / "report.md").read_text()
    assert "## Telemetry" in text and "## Left out" in text and "fin: no fin command" in text


def test_ulog_imported_is_a_rosbag2_recording_of_the_same_telemetry(tmp_path):
    out = tmp_path / "flight"
    r = import_ulog(ULOG, out)
    assert r["imu"] == 1866 and r["reference"] == 946 and r["accel"]
    assert (out / "metadata.yaml").is_file() and (out / "flight.mcap").is_file()
    imported, direct = read_log(out), read_ulog_log(ULOG)
    a, b = imported.series["/imu"], direct.series["/imu"]
    assert np.array_equal(a.stamp_ns, b.stamp_ns) and np.array_equal(a.log_time_ns, b.log_time_ns)
    for k in ("orientation.x", "orientation.y", "orientation.z", "orientation.w", "angular_velocity.y",
              "linear_acceleration.z"):
        assert np.array_equal(a.fields[k], b.fields[k]), k
    assert np.array_equal(imported.series["/pitch/reference"].fields["data"],
                          direct.series["/pitch/reference"].fields["data"])
    raw = read_raw(out, ["/imu"])                                     # what replay plays
    assert raw.log_time_ns.size == 1866
    (ch, _), = raw.channels.values()
    assert "reliability: best_effort" in ch.metadata["offered_qos_profiles"]     # as a driver offers
    with pytest.raises(LogError, match="exists already"):
        import_ulog(ULOG, out)


def test_ulog_rerun_without_a_recorded_command(tmp_path):
    num, arr = rerun(ULOG)
    assert num["controller"] == "dmpc" and num["reference"] == "recorded /pitch/reference"
    assert num["accepted"] == num["samples"] == 1866 and not num["refused"]
    assert num["commands"] > 1700 and "paired" not in num
    assert np.all(np.isfinite(arr["command"])) and np.all(np.abs(arr["command"]) <= num["limit_rad"])
    held, _ = rerun(ULOG, reference_rad=0.05)
    assert held["reference"].startswith("constant 0.05")
    done = cli("rerun", ULOG, "--param", "controller:Tr_s:=3.0", "-o", tmp_path / "rr")
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "rr" / "rerun.json").read_text())["params"] == {"Tr_s": 3.0}
    assert "no recorded command" in done.stdout


# --------------------------------------------------------------------------------------
# telemetry-only recordings (a user's own topic names)
# --------------------------------------------------------------------------------------
def _telemetry_only(path, n=800, topic="/px4/imu", gap_at=400, nan_at=(100, 101)):
    """Imu at ~100 Hz with jitter, one 150 ms gap (a watchdog trip), two NaN samples."""
    enc = ImuEncoder()
    rng = np.random.default_rng(1)
    t = 5_000_000_000
    with BagWriter(path) as bw:
        c = bw.add_topic(topic, IMU)
        for k in range(n):
            t += 10_000_000 + int(rng.integers(-1_000_000, 1_000_000)) + (150_000_000 if k == gap_at else 0)
            th = 0.05 * math.sin(k * 0.02)
            q = (0.0, math.sin(-th / 2), 0.0, math.cos(-th / 2))
            w = (0.0, float("nan") if k in nan_at else -0.001 * math.cos(k * 0.02), 0.0)
            bw.write(c, t + 300_000, enc.encode_full(t, q, w, (0.0, 0.0, 9.8)), t + 200_000)


def test_a_telemetry_only_log_is_reviewed_not_refused(tmp_path):
    path = tmp_path / "imu_only.mcap"
    _telemetry_only(path)
    num = analyze(path)
    assert set(num["omitted"]) == {"steps", "tracking", "fin"}
    assert any("/px4/imu is used" in n for n in num["notes"])          # found by type
    tel = num["telemetry"]
    assert tel["topic"] == "/px4/imu" and tel["samples"] == 800
    assert tel["refused"] == {"nonfinite": 2} and tel["accepted"] == 798
    assert tel["watchdog_trips"] == 1 and tel["gaps"]["count"] == 1
    assert tel["gaps"]["longest_ms"] > 150 and 3.9 < tel["gaps"]["longest_at_s"] < 4.2
    assert 0.29e-3 < tel["clock_offset_s"]["median"] < 0.31e-3
    # the rerun: no reference anywhere: the first valid pitch, held, said once
    r, arr = rerun(path)
    assert r["reference"].startswith("held at the first valid pitch") and r["watchdog_trips"] == 1
    assert r["refused"] == {"nonfinite": 2}
    assert np.all(np.abs(arr["command"]) <= 0.05) and np.all(np.isfinite(arr["command"]))
    # a topic asked for by name that is not there is an error, not a silent omission
    with pytest.raises(LogError, match="no topic '/imu'"):
        analyze(path, AnalysisOptions(imu="/imu:x"))
    with pytest.raises(LogError, match="no topic '/nope'"):
        rerun(path, reference="/nope:data")


def test_an_imu_without_orientation_is_reviewed_and_the_rerun_says_what_is_missing(tmp_path):
    """orientation_covariance[0] = -1 (Imu.msg: no orientation): the analysis reviews the
    stream (the controller integrates the rate) but draws no Theta it does not have; the
    re-run, which needs Theta, says so in one line."""

    path = tmp_path / "no_q.mcap"
    enc = ImuEncoder()
    with BagWriter(path) as bw:
        c = bw.add_topic("/imu", IMU)
        for k in range(300):
            t = 2_000_000_000 + k * 10_000_000
            raw = bytearray(enc.encode_full(t, (0.0, 0.0, 0.0, 0.0), (0.0, -0.01, 0.0), (0.0, 0.0, 9.8)))
            q0 = 4 + ((12 + len(b"base_link\0") + 7) & ~7)
            raw[q0 + 32:q0 + 40] = np.float64(-1.0).tobytes()          # orientation_covariance[0]
            bw.write(c, t, bytes(raw), t)
    num = analyze(path)
    tel = num["telemetry"]
    assert tel["accepted"] == 300 and tel["without_orientation"] == 300 and not tel["refused"]
    assert "steps" in num["omitted"] and any("no orientation" in n for n in num["notes"])
    done = cli("rerun", path, "-o", tmp_path / "rr")
    assert done.returncode == 2 and "carries no orientation" in done.stderr and not (tmp_path / "rr").exists()
    assert len(done.stderr.strip().splitlines()) == 1


def test_rerun_reference_from_the_params_files_profile():
    num, arr = rerun(ULOG, profile=True)
    assert num["reference"].startswith("the params file's profile (step")
    w = arr["reference_at_cmd"]
    assert np.all(w == pytest.approx(0.1))                      # the nominal 0.1 rad step at t = 0


def test_a_log_without_telemetry_is_one_line(tmp_path):
    path = tmp_path / "none.mcap"
    with BagWriter(path) as bw:
        c = bw.add_topic("/battery", F64)
        bw.write(c, 1, cdr_float64(12.0), 1)
    for verb in ("analyze", "rerun"):
        done = cli(verb, path, "-o", tmp_path / verb)
        assert done.returncode == 2 and "no telemetry" in done.stderr, done.stderr
        assert "/battery" in done.stderr
        assert "Traceback" not in done.stderr and not (tmp_path / verb).exists()


def _stream(period_ns, n=200):
    from dmpc_pitch.analysis.log import Series

    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * period_ns
    z = np.zeros(t.size)
    fields = {"stamp_ns": t, "orientation.w": z + 1, "orientation.x": z, "orientation.y": z,
              "orientation.z": z, "angular_velocity.x": z, "angular_velocity.y": z, "angular_velocity.z": z}
    return Series("/imu", IMU, t, t, np.arange(1, t.size + 1, dtype=np.uint32), fields)


def test_review_counts_what_the_controller_would_do():
    """The review is the node's Supervisor: slower telemetry holds ticks; too slow trips."""
    from dmpc_pitch.analysis.controller import build_controller

    c = build_controller("dmpc")
    s = _stream(15_000_000)                                        # 66.7 Hz: above min_rate_hz 60
    r = review(s, c.law, c.limit_rad, c.Ts_s, c.supervisor, c.telemetry, reference_rad=0.0)
    span_ticks = (s.stamp_ns[-1] - s.stamp_ns[0]) // 10_000_000 + 1
    assert r.counts["accepted"] == 200 and r.counts["law_ticks"] == 200
    assert abs(r.counts["law_ticks"] + r.counts["held_ticks"] - span_ticks) <= 1
    assert r.counts["held_ticks"] > 90
    assert r.counts["rate_low_trips"] == 0 and r.counts["watchdog_trips"] == 0
    slow = _stream(20_000_000)                                     # 50 Hz: below it
    r = review(slow, c.law, c.limit_rad, c.Ts_s, c.supervisor, c.telemetry, reference_rad=0.0)
    assert r.counts["rate_low_trips"] == 1 and np.all(r.u_rad[5:] == c.supervisor.safe_command_rad)
    f = stream_facts(slow.stamp_ns, slow.log_time_ns)
    assert f["rate_hz"] == pytest.approx(50.0) and f["gaps"]["count"] == 0


# --------------------------------------------------------------------------------------
# sqlite3 storage
# --------------------------------------------------------------------------------------
def _in_log_time_order(reader):
    """``(channel, message)`` in log-time order, ties in file order: what the mcap reader's
    ``iter_messages(log_time_order=True)`` gives, by one sort instead of its heap (which
    costs about 1.5 s of CPU per pass over the sample recording)."""
    msgs = [(ch, m) for _s, ch, m in reader.iter_messages(log_time_order=False)]
    msgs.sort(key=lambda cm: cm[1].log_time)
    return msgs


def _copies(src: Path, sqlite_dir: Path, mcap: Path):
    """The messages of ``src`` as a sqlite3 rosbag2 directory and as an MCAP file holding what
    sqlite3 storage keeps (one time per message: publish time = receive time, no sequence
    numbers, no recorder metadata), so that both must analyse to the same numbers."""
    from mcap.reader import make_reader

    w = Writer(sqlite_dir, version=8, storage_plugin=StoragePlugin.SQLITE3)
    w.open()
    with open(src, "rb") as f, BagWriter(mcap) as bw:
        rd = make_reader(f)
        summ = rd.get_summary()
        conns = {c.id: (w.add_connection(c.topic, summ.schemas[c.schema_id].name, typestore=TS),
                        bw.add_topic(c.topic, summ.schemas[c.schema_id].name))
                 for c in summ.channels.values()}
        for ch, m in _in_log_time_order(rd):
            w.write(conns[ch.id][0], m.log_time, m.data)
            bw.write(conns[ch.id][1], m.log_time, m.data, m.log_time, 0)
    w.close()


def test_sqlite3_recordings_are_read_as_mcap_ones(tmp_path):
    d = tmp_path / "bag_sqlite"
    same = tmp_path / "same.mcap"
    _copies(SAMPLE, d, same)
    a, b = analyze(same), analyze(d)
    assert b["storage"] == "sqlite3" and b["telemetry"]["samples"] == a["telemetry"]["samples"] > 3000
    assert b["recording"]["all_topics"] == a["recording"]["all_topics"]
    for key in ("rise_time_s", "settling_time_s", "overshoot_pct"):
        assert b["steps"][0][key] == pytest.approx(a["steps"][0][key], rel=1e-12), key
    assert b["tracking"]["rms_rad"] == pytest.approx(a["tracking"]["rms_rad"], rel=1e-12)
    assert b["fin"]["command"]["total_variation_rad"] == pytest.approx(
        a["fin"]["command"]["total_variation_rad"], rel=1e-12)
    # the single .db3 file too
    db3 = next(d.glob("*.db3"))
    lone = tmp_path / "lone.db3"
    shutil.copy(db3, lone)
    assert analyze(lone)["tracking"]["rms_rad"] == pytest.approx(a["tracking"]["rms_rad"], rel=1e-12)
    # replay reads it: the same bytes at the same times
    ra, rb = read_raw(same, ["/imu", "/fin/command"]), read_raw(d, ["/imu", "/fin/command"])
    assert np.array_equal(ra.log_time_ns, rb.log_time_ns)
    assert sorted(zip(ra.log_time_ns.tolist(), map(bytes, ra.data), strict=True)) == \
        sorted(zip(rb.log_time_ns.tolist(), map(bytes, rb.data), strict=True))
    # rerun (the controller named: its /diagnostics are not read from sqlite3): as from the MCAP
    num, arr = rerun(d, controller="dmpc")
    ref, arr_ref = rerun(same, controller="dmpc")
    assert num["paired"] == ref["paired"] > 0 and np.array_equal(arr["rerun"], arr_ref["rerun"])
    assert num["diff_max_abs_rad"] == ref["diff_max_abs_rad"]


def test_a_damaged_sqlite3_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.db3"
    bad.write_bytes(b"SQLite format 3\x00" + os.urandom(2000))
    done = cli("analyze", bad, "-o", tmp_path / "o")
    assert done.returncode == 2 and done.stderr.startswith("analyze: ") and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------------------
# every read bounded by the message's own length
# --------------------------------------------------------------------------------------
def test_a_cut_imu_message_is_skipped_and_counted_never_read_into_the_next(tmp_path):
    from mcap.reader import make_reader

    cut = tmp_path / "cut.mcap"
    with open(SAMPLE, "rb") as f, BagWriter(cut) as bw:
        rd = make_reader(f)
        summ = rd.get_summary()
        conns = {c.id: bw.add_topic(c.topic, summ.schemas[c.schema_id].name) for c in summ.channels.values()}
        for key, value in read_log(SAMPLE, {}).custom_data.items():     # a sim-time recording still
            bw.set_custom_data(key, json.dumps(value))
        k = 0
        for ch, m in _in_log_time_order(rd):
            data = m.data
            if ch.topic == "/imu":
                k += 1
                if k % 50 == 0:
                    data = data[:10]
            bw.write(conns[ch.id], m.log_time, data, m.publish_time, m.sequence)
    whole, part = read_log(SAMPLE), read_log(cut)
    n = len(whole.series["/imu"])
    assert part.undecodable == {"/imu": n // 50} and len(part.series["/imu"]) == n - n // 50
    keep = (np.arange(1, n + 1) % 50) != 0
    for key in ("orientation.y", "angular_velocity.y", "stamp_ns"):
        assert np.array_equal(part.series["/imu"].fields[key], whole.series["/imu"].fields[key][keep]), key
    num = analyze(cut)
    assert num["recording"]["undecodable"] == {"/imu": n // 50}
    r, arr = rerun(cut)          # the law misses those samples (held ticks): only the rest pair
    assert r["undecodable"] == n // 50 and r["samples"] == r["paired"] == n - n // 50
    assert np.all(np.isfinite(arr["rerun"])) and np.all(np.abs(arr["rerun"]) <= 0.05)


def test_the_fast_decoder_equals_rosbags_on_random_and_damaged_messages():
    from dmpc_pitch.analysis.log import IMU_FIELDS, decode_fast

    rng = np.random.default_rng(11)
    Imu = TS.types[IMU]
    Header, Time = TS.types["std_msgs/msg/Header"], TS.types["builtin_interfaces/msg/Time"]
    Quat, Vec = TS.types["geometry_msgs/msg/Quaternion"], TS.types["geometry_msgs/msg/Vector3"]
    blobs, msgs = [], []
    for _ in range(400):
        fid = "".join(chr(97 + int(c)) for c in rng.integers(0, 26, int(rng.integers(0, 40))))
        v = rng.normal(size=10)
        m = Imu(Header(Time(int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))), fid),
                Quat(*v[:4]), rng.normal(size=9), Vec(*v[4:7]), rng.normal(size=9), Vec(*v[7:10]),
                rng.normal(size=9))
        raw = bytes(TS.serialize_cdr(m, IMU))
        if rng.random() < 0.3:                                       # damaged: cut anywhere
            raw = raw[:int(rng.integers(0, len(raw)))]
            m = None
        blobs.append(raw)
        msgs.append(m)
    lengths = np.array([len(b) for b in blobs])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    buf = np.frombuffer(b"".join(blobs) + bytes(8), dtype=np.uint8)
    fields, ok = decode_fast(IMU, buf, starts, lengths)
    assert ok.tolist() == [m is not None for m in msgs]               # every cut one refused
    good = [m for m in msgs if m is not None]
    assert fields["stamp_ns"].tolist() == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in good]
    for name in IMU_FIELDS:
        part, _, idx = name.partition(".")
        want = [getattr(getattr(m, part), idx) if not idx.isdigit() else getattr(m, part)[int(idx)]
                for m in good]
        assert np.array_equal(fields[name], want), name


def test_the_controller_bench_feeds_a_flight_at_its_own_timing(tmp_path):
    """``bench --only controller --flight``: the flight's own Imu samples, in stamp order,
    at their own intervals; a recording without an Imu is one line naming it."""
    import numpy as np

    from dmpc_pitch.analysis.ulog import imu_fields, read_ulog
    from dmpc_pitch.bench.controller_bench import Flight

    fl = Flight(str(ULOG))
    ref = imu_fields(read_ulog(ULOG))
    stamp = np.asarray(ref["stamp_ns"], dtype=np.int64)
    assert len(fl.offset_s) == np.unique(stamp).size
    assert fl.offset_s[0] == 0.0 and np.all(np.diff(fl.offset_s) > 0)
    assert fl.offset_s[-1] == pytest.approx((stamp.max() - stamp.min()) * 1e-9)
    assert 50.0 < fl.rate_hz < 150.0                       # the log's attitude stream: about 83 Hz
    i = len(fl.offset_s) // 2
    j = int(np.searchsorted(stamp, stamp.min() + round(fl.offset_s[i] * 1e9)))
    assert fl.values[i][3] == ref["orientation.w"][j] and fl.values[i][5] == ref["angular_velocity.y"][j]
    from sensor_msgs.msg import Imu

    m = Imu()
    fl.set(m, i)
    assert (m.orientation.w, m.angular_velocity.y) == (fl.values[i][3], fl.values[i][5])
    no_imu = tmp_path / "no_imu.mcap"
    from dmpc_pitch.bag.writer import BagWriter

    w = BagWriter(no_imu)
    w.open()
    w.close()
    with pytest.raises(RuntimeError, match=r"--flight .*no_imu.mcap: expected a recording with a "
                                           r"sensor_msgs/msg/Imu topic"):
        Flight(str(no_imu))
