"""PX4 ULog flight logs (``.ulg``, read with pyulog) as this package's telemetry.

    read_ulog(path) -> UlogFlight        # PX4's own frames and times
    read_ulog_log(path) -> Log           # /imu (sensor_msgs/Imu, REP-103) + /pitch/reference

What is taken (docs/flight_logs.md):

- ``vehicle_attitude``: its timing is the Imu's (one Imu per attitude estimate, header stamp
  = the estimate's ``timestamp``, boot time, us -> ns) and its ``q`` (w, x, y, z; FRD -> NED)
  the orientation, converted to ENU / FLU (``core.frames``);
- body rates: ``vehicle_attitude``'s ``rollspeed, pitchspeed, yawspeed`` where the log has
  them (older PX4), else the nearest ``vehicle_angular_velocity.xyz``, else the nearest
  ``sensor_combined.gyro_rad``; FRD -> FLU;
- linear acceleration: the nearest ``sensor_combined.accelerometer_m_s2`` (FRD -> FLU),
  zero with covariance[0] = -1 ("not known", Imu.msg) where the log has none;
- the attitude setpoint's pitch (``vehicle_attitude_setpoint.q_d`` where it is set, else
  ``pitch_body`` in logs without q_d) as the Float64 reference, nose-up positive (the
  paper's sign), at the setpoint's own times; none if the setpoint was never set.

A ULog has no footer; a file whose last message runs past its end was cut (a logger that
lost power, a copy that stopped): refused with one line unless ``allow_truncated``, then
read up to the last complete message.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config.topics import TOPICS
from ..core.frames import frd_to_flu, ned_frd_to_enu_flu, pitch_ned_frd_rad
from .log import FLOAT64, IMU, ULOG_MAGIC, Log, LogError, Series

#: the topics a ULog gives, in this package's names
IMU_TOPIC, REFERENCE_TOPIC = TOPICS["imu"].absolute, TOPICS["reference"].absolute
#: uORB topics read
ATTITUDE, SETPOINT = "vehicle_attitude", "vehicle_attitude_setpoint"
ANGULAR_VELOCITY, SENSORS = "vehicle_angular_velocity", "sensor_combined"
HEADER_BYTES = 16


@dataclass
class UlogFlight:
    """A ULog's attitude telemetry in PX4's frames: times [us since boot]."""

    path: Path
    t_us: np.ndarray                       # vehicle_attitude timestamps
    q_wxyz: tuple                          # FRD -> NED, Hamilton, w first
    rate_frd: tuple                        # body rates [rad/s] at t_us
    rate_source: str                       # where the rates came from
    accel_frd: tuple | None                # [m/s^2] at t_us (nearest sensor_combined), or None
    setpoint: tuple | None                 # (t_us, pitch_rad) or None
    topics: dict = field(default_factory=dict)     # every logged topic -> message count
    system: str = ""                       # sys_name, version (the log's info)
    truncated_at: int | None = None        # byte offset of a cut-off last message, if any
    dropouts: int = 0                      # logger dropouts the log records

    @property
    def duration_s(self) -> float:
        return float(self.t_us[-1] - self.t_us[0]) * 1e-6 if self.t_us.size > 1 else 0.0


def check_complete(path: Path) -> tuple[int | None, int]:
    """(offset of the message that runs past the end of the file or None, messages complete).

    Walks the ULog's message headers (uint16 size, uint8 type) from the end of the file
    header; raises LogError if the file is not a ULog."""
    data = path.read_bytes()
    if not data.startswith(ULOG_MAGIC):
        raise LogError(f"{path}: not a PX4 ULog file (no ULog magic at the start)")
    if len(data) < HEADER_BYTES:
        return 0, 0
    pos, n, size = HEADER_BYTES, 0, len(data)
    unpack = struct.Struct("<HB").unpack_from
    while pos + 3 <= size:
        msg_size, _msg_type = unpack(data, pos)
        if pos + 3 + msg_size > size:
            return pos, n
        pos += 3 + msg_size
        n += 1
    return (pos if pos != size else None), n


def _dataset(ulog, name: str):
    found = [d for d in ulog.data_list if d.name == name]
    return min(found, key=lambda d: d.multi_id) if found else None


def _nearest(t_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the ``t_src`` sample nearest each ``t`` (t_src sorted)."""
    j = np.clip(np.searchsorted(t_src, t), 1, max(t_src.size - 1, 1))
    if t_src.size == 1:
        return np.zeros(t.size, dtype=np.int64)
    left = t_src[j - 1]
    return np.where(np.abs(t - left) <= np.abs(t_src[j] - t), j - 1, j)


def _vector(d, prefix: str, t: np.ndarray, time_key: str = "timestamp") -> tuple | None:
    keys = [f"{prefix}[{i}]" for i in range(3)]
    if d is None or not all(k in d.data for k in keys) or not len(d.data[time_key]):
        return None
    ts = d.data[time_key].astype(np.int64)
    order = np.argsort(ts, kind="stable")
    idx = order[_nearest(ts[order], t)]
    return tuple(d.data[k].astype(float)[idx] for k in keys)


def read_ulog(path: Path | str, allow_truncated: bool = False) -> UlogFlight:
    """The attitude telemetry of a ULog (module doc); LogError with one line on bad input."""
    path = Path(path)
    try:
        cut, complete = check_complete(path)
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror}") from None
    if cut is not None and not allow_truncated:
        raise LogError(f"{path}: truncated ULog: the message at byte {cut} runs past the end of the "
                       f"file ({complete} complete messages before it); --allow-truncated reads those")
    from pyulog import ULog

    try:
        ulog = ULog(str(path), [ATTITUDE, SETPOINT, ANGULAR_VELOCITY, SENSORS])
    except Exception as exc:          # pyulog raises plain exceptions for a damaged header
        raise LogError(f"{path}: cannot read it as a ULog: {exc}") from None
    topics = {d.name: len(d.data["timestamp"]) for d in ulog.data_list}
    att = _dataset(ulog, ATTITUDE)
    if att is None or not len(att.data["timestamp"]):
        have = ", ".join(sorted(topics)) or "none of them"
        raise LogError(f"{path}: no {ATTITUDE} messages (the attitude estimate this reads); of "
                       f"{', '.join((ATTITUDE, ANGULAR_VELOCITY, SENSORS, SETPOINT))} it has {have}")
    if not all(f"q[{i}]" in att.data for i in range(4)):
        raise LogError(f"{path}: {ATTITUDE} has no q[0..3] (the orientation); fields: "
                       f"{', '.join(sorted(att.data))}")
    t = att.data["timestamp"].astype(np.int64)
    order = np.argsort(t, kind="stable")
    keep = np.append(np.diff(t[order]) > 0, True)              # one sample per time
    idx = order[keep]
    t = t[idx]
    q = tuple(att.data[f"q[{i}]"].astype(float)[idx] for i in range(4))
    speeds = ("rollspeed", "pitchspeed", "yawspeed")
    if all(k in att.data for k in speeds):
        rate, source = tuple(att.data[k].astype(float)[idx] for k in speeds), f"{ATTITUDE}.rollspeed/..."
    else:
        av = _dataset(ulog, ANGULAR_VELOCITY)
        key = "timestamp_sample" if av is not None and "timestamp_sample" in av.data else "timestamp"
        rate, source = _vector(av, "xyz", t, key), f"{ANGULAR_VELOCITY}.xyz (nearest)"
        if rate is None:
            rate, source = _vector(_dataset(ulog, SENSORS), "gyro_rad", t), f"{SENSORS}.gyro_rad (nearest)"
        if rate is None:
            raise LogError(f"{path}: no body rates: {ATTITUDE} has no rollspeed/pitchspeed/yawspeed and "
                           f"the log has no {ANGULAR_VELOCITY} or {SENSORS} gyro samples")
    accel = _vector(_dataset(ulog, SENSORS), "accelerometer_m_s2", t)
    return UlogFlight(path, t, q, rate, source, accel, _setpoint(ulog), topics,
                      " ".join(str(ulog.msg_info_dict.get(k, "")) for k in ("sys_name", "ver_sw")).strip(),
                      cut, len(ulog.dropouts))


def _setpoint(ulog) -> tuple | None:
    """(t_us, pitch_rad) of the attitude setpoint, or None. With ``q_d`` in the log only its
    set samples count (|q_d| ~ 1 and ``q_d_valid`` where logged: PX4 logs an all-zero q_d
    while nothing commands the attitude); ``pitch_body`` only where the log has no q_d."""
    sp = _dataset(ulog, SETPOINT)
    if sp is None or not len(sp.data["timestamp"]):
        return None
    t = sp.data["timestamp"].astype(np.int64)
    if all(f"q_d[{i}]" in sp.data for i in range(4)):
        q = [sp.data[f"q_d[{i}]"].astype(float) for i in range(4)]
        pitch = pitch_ned_frd_rad(*q)
        valid = np.abs(np.sqrt(sum(c * c for c in q)) - 1.0) < 0.1
        if "q_d_valid" in sp.data:
            valid &= sp.data["q_d_valid"].astype(bool)
    elif "pitch_body" in sp.data:
        pitch = sp.data["pitch_body"].astype(float)
        valid = np.ones(t.size, dtype=bool)
    else:
        return None
    order = np.argsort(t, kind="stable")
    t, pitch, valid = t[order], pitch[order], valid[order]
    keep = np.append(np.diff(t) > 0, True) & np.isfinite(pitch) & valid
    return (t[keep], pitch[keep]) if keep.any() else None


def imu_fields(flight: UlogFlight) -> dict:
    """The Imu fields (``analysis.log.IMU_FIELDS`` names, REP-103 ENU / FLU) and stamp_ns."""
    qx, qy, qz, qw = ned_frd_to_enu_flu(*flight.q_wxyz)
    wx, wy, wz = frd_to_flu(*flight.rate_frd)
    n = flight.t_us.size
    if flight.accel_frd is not None:
        ax, ay, az = frd_to_flu(*flight.accel_frd)
        acc_cov = np.zeros(n)
    else:
        ax = ay = az = np.zeros(n)
        acc_cov = np.full(n, -1.0)
    return {"stamp_ns": flight.t_us * 1000,
            "orientation.x": qx, "orientation.y": qy, "orientation.z": qz, "orientation.w": qw,
            "angular_velocity.x": wx, "angular_velocity.y": wy, "angular_velocity.z": wz,
            "linear_acceleration.x": ax, "linear_acceleration.y": ay, "linear_acceleration.z": az,
            "orientation_covariance.0": np.zeros(n), "angular_velocity_covariance.0": np.zeros(n),
            "linear_acceleration_covariance.0": acc_cov}


def read_ulog_log(path: Path | str, allow_truncated: bool = False) -> Log:
    """A ULog as a ``Log``: ``/imu`` and, where the log has a setpoint, ``/pitch/reference``;
    log, publish and stamp times are the log's own (boot time)."""
    flight = read_ulog(path, allow_truncated)
    f = imu_fields(flight)
    t_ns = f["stamp_ns"]
    n = t_ns.size
    series = {IMU_TOPIC: Series(IMU_TOPIC, IMU, t_ns, t_ns, np.arange(1, n + 1, dtype=np.uint32), f)}
    if flight.setpoint is not None:
        ts = flight.setpoint[0] * 1000
        series[REFERENCE_TOPIC] = Series(REFERENCE_TOPIC, FLOAT64, ts, ts,
                                         np.arange(1, ts.size + 1, dtype=np.uint32),
                                         {"data": flight.setpoint[1]})
    available = {t: (s.msgtype, len(s)) for t, s in series.items()}
    custom = {"dmpc_pitch.ulog": dict(system=flight.system, rate_source=flight.rate_source,
                                      accel="sensor_combined (nearest)" if flight.accel_frd is not None
                                      else "none", topics=flight.topics, dropouts=flight.dropouts,
                                      truncated_at=flight.truncated_at)}
    return Log(Path(path), series, available, custom, int(t_ns[0]), {}, storage="ulog")
