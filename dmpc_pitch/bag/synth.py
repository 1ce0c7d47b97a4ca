"""A recording synthesized from an offline simulation (no ROS): for benchmarks and tests.

``write_sim_recording`` writes a ``sim.closed_loop.SimResult`` as the node graph would
publish it, every topic at the controller rate (``Ts``): /clock, /pitch/true,
/pitch_rate/true, /fin/command, /fin/deflection, /imu, /pitch/reference. The messages
are encoded here (CDR by ``struct``, equal byte for byte to rosbags' serializer: tested)
because serializing millions of messages through a generic serializer is the slow part.

Times: sample k is stamped t_k; receive and publish times add small deterministic
transport delays (``jitter_ns``, a seeded random draw), so timing analyses have
something to measure. They are synthetic: no process ran; say so wherever they are used.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..core import imu_cdr, scalar_cdr
from ..core.telemetry import rep103_imu
from .writer import BagWriter

ENCAP = imu_cdr.LITTLE_ENDIAN         # CDR little endian
cdr_float64 = scalar_cdr.float64_cdr
cdr_clock = scalar_cdr.clock_cdr


class ImuEncoder:
    """CDR of sensor_msgs/Imu with a fixed frame_id and covariances (REP-103 pitch signs)."""

    def __init__(self, frame_id: str = "base_link", rate_var: float = 1e-6, att_var: float = 1e-4):
        fid = frame_id.encode() + b"\x00"
        pad = imu_cdr.body_offset(len(fid)) - imu_cdr.HEAD_BYTES - len(fid)
        self._prefix = struct.Struct(f"<4siII{len(fid)}s{pad}x")     # core.imu_cdr: HEAD, frame_id
        self._fid = fid
        cov_o = [att_var, 0, 0, 0, att_var, 0, 0, 0, att_var]
        cov_w = [rate_var, 0, 0, 0, rate_var, 0, 0, 0, rate_var]
        cov_a = [-1.0] + [0.0] * 8                      # Imu.msg: no linear acceleration
        self._body = imu_cdr.BODY["<"]
        self._cov = (cov_o, cov_w, cov_a)

    def encode_full(self, t_ns: int, q_xyzw, w_xyz, a_xyz, accel_known: bool = True) -> bytes:
        """Any orientation (x, y, z, w), angular velocity and linear acceleration (REP-103 FLU);
        ``accel_known`` False: linear_acceleration_covariance[0] = -1 (Imu.msg: not known)."""
        co, cw, ca = self._cov
        if accel_known:
            ca = [0.0] * 9                              # known, covariance not known
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return (self._prefix.pack(ENCAP, sec, nsec, len(self._fid), self._fid)
                + self._body.pack(*q_xyzw, *co, *w_xyz, *cw, *a_xyz, *ca))

    def encode(self, t_ns: int, pitch_rad: float, rate_rad_s: float) -> bytes:
        qx, qy, qz, qw, wy = rep103_imu(pitch_rad, rate_rad_s)     # REP-103 (core.telemetry)
        co, cw, ca = self._cov
        sec, nsec = divmod(t_ns, 1_000_000_000)
        return (self._prefix.pack(ENCAP, sec, nsec, len(self._fid), self._fid)
                + self._body.pack(qx, qy, qz, qw, *co, 0.0, wy, 0.0, *cw, 0.0, 0.0, 0.0, *ca))


def write_sim_recording(path: Path | str, result, jitter_ns: int = 200_000, seed: int = 1,
                        start_ns: int = 0, compression: str = "zstd", progress=None) -> int:
    """Write ``result`` (SimResult) as a whole-loop recording at ``path``; returns the message count."""
    n = result.t_s.size
    Ts_ns = int(round(result.Ts_s * 1e9))
    t = start_ns + np.arange(n, dtype=np.int64) * Ts_ns
    rng = np.random.default_rng(seed)
    # per-topic delays after t_k: publish (send) and receive; command after the Imu
    d_pub = {name: rng.integers(0, jitter_ns, n) for name in ("imu", "cmd", "phys")}
    imu_enc = ImuEncoder()
    with BagWriter(path, compression=compression, chunk_bytes=768 * 1024, chunk_period_s=1e9) as w:
        c = {topic: w.add_topic(topic, msgtype) for topic, msgtype in (
            ("/clock", "rosgraph_msgs/msg/Clock"), ("/pitch/true", "std_msgs/msg/Float64"),
            ("/pitch_rate/true", "std_msgs/msg/Float64"), ("/fin/deflection", "std_msgs/msg/Float64"),
            ("/imu", "sensor_msgs/msg/Imu"), ("/pitch/reference", "std_msgs/msg/Float64"),
            ("/fin/command", "std_msgs/msg/Float64"))}
        pitch, rate = result.pitch_rad.tolist(), result.rate_rad_s.tolist()
        pm, rm = result.pitch_meas_rad.tolist(), result.rate_meas_rad_s.tolist()
        cmd, defl, ref = result.command_rad.tolist(), result.deflection_rad.tolist(), result.ref_rad.tolist()
        tl = t.tolist()
        dp, di, dc = d_pub["phys"].tolist(), d_pub["imu"].tolist(), d_pub["cmd"].tolist()
        write = w.write
        cc, cp, cr, cd, ci, cw, cu = (c[k] for k in ("/clock", "/pitch/true", "/pitch_rate/true",
                                                     "/fin/deflection", "/imu", "/pitch/reference",
                                                     "/fin/command"))
        seq = 0
        for k in range(n):
            tk = tl[k]
            seq += 1
            p = tk + dp[k]
            write(cc, tk + 50_000, cdr_clock(tk), tk, seq)
            write(cp, p + 60_000, cdr_float64(pitch[k]), p, seq)
            write(cr, p + 70_000, cdr_float64(rate[k]), p, seq)
            write(cd, p + 80_000, cdr_float64(defl[k]), p, seq)
            ti = tk + 100_000 + di[k]
            write(ci, ti + 50_000, imu_enc.encode(tk, pm[k], rm[k]), ti, seq)
            write(cw, tk + 120_000, cdr_float64(ref[k]), tk + 100_000, seq)
            tc = ti + 150_000 + dc[k]
            write(cu, tc + 60_000, cdr_float64(cmd[k]), tc, seq)
            if progress is not None and k % 36000 == 0:
                progress(k, n)
        count = w.message_count()
    return count
