"""``dmpc-pitch import-ulog FLIGHT.ulg -o DIR``: a PX4 ULog as a rosbag2 recording.

    dmpc-pitch import-ulog flight.ulg -o bags/flight          # DIR/metadata.yaml + DIR/flight.mcap
    dmpc-pitch replay ... -p bag:=bags/flight                  # then play it into the controller

Writes what ``analysis.ulog`` reads from the log (docs/flight_logs.md): ``/imu``
(``sensor_msgs/Imu``, REP-103 ENU / FLU, one message per ``vehicle_attitude`` estimate at
its own time, header stamp = the log's time, ``frame_id`` base_link) and, where the log
has an attitude setpoint, ``/pitch/reference`` (``std_msgs/Float64``, nose-up positive).
Receive and publish times are the log's times. The recording is written into
``.DIR.partial/`` beside it and moved to ``DIR`` only when complete: a failed import
leaves nothing.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from ..analysis.log import FLOAT64, IMU, LogError
from ..analysis.ulog import IMU_TOPIC, REFERENCE_TOPIC, imu_fields, read_ulog
from .synth import ImuEncoder, cdr_float64

FRAME_ID = "base_link"


def _sensor_qos():
    """The offered QoS of a sensor driver (sensor data: best effort, keep last 5)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def import_ulog(path: Path | str, out: Path | str, allow_truncated: bool = False) -> dict:
    """Write the ULog at ``path`` as the rosbag2 directory ``out``; the facts of what was written."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    path, out = Path(path), Path(out)
    if out.exists():
        raise LogError(f"{out}: exists already, not overwriting (choose another -o)")
    flight = read_ulog(path, allow_truncated)
    f = imu_fields(flight)
    work = out.with_name(f".{out.name}.partial")            # DIR is made in here, then moved
    if work.exists():
        shutil.rmtree(work) if work.is_dir() else work.unlink()
    partial = work / out.name
    ts = get_typestore(Stores.ROS2_JAZZY)
    enc = ImuEncoder(FRAME_ID)
    accel_known = flight.accel_frd is not None
    n_ref = 0
    try:
        work.mkdir(parents=True)
        writer = Writer(partial, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        try:
            imu = writer.add_connection(IMU_TOPIC, IMU, typestore=ts, offered_qos_profiles=[_sensor_qos()])
            cols = [np.asarray(f[k]).tolist() for k in (
                "orientation.x", "orientation.y", "orientation.z", "orientation.w",
                "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
                "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z")]
            for i, t_ns in enumerate(f["stamp_ns"].tolist()):
                c = [col[i] for col in cols]
                writer.write(imu, t_ns, enc.encode_full(t_ns, c[0:4], c[4:7], c[7:10], accel_known))
            if flight.setpoint is not None:
                ref = writer.add_connection(REFERENCE_TOPIC, FLOAT64, typestore=ts)
                for t_us, v in zip(flight.setpoint[0].tolist(), flight.setpoint[1].tolist(), strict=True):
                    writer.write(ref, int(t_us) * 1000, cdr_float64(float(v)))
                n_ref = int(flight.setpoint[0].size)
            writer.set_custom_data("dmpc_pitch.ulog_import", json.dumps(dict(
                source=path.name, system=flight.system, rate_source=flight.rate_source,
                truncated_at=flight.truncated_at)))
        finally:
            writer.close()
        partial.rename(out)
        work.rmdir()
    except BaseException as exc:
        shutil.rmtree(work, ignore_errors=True)
        if isinstance(exc, OSError):
            raise LogError(f"{out}: cannot write the recording: {exc.strerror or exc}") from None
        raise
    return dict(out=str(out), imu=int(f["stamp_ns"].size), reference=n_ref, duration_s=flight.duration_s,
                rate_source=flight.rate_source, accel=accel_known, system=flight.system,
                rate_hz=(f["stamp_ns"].size - 1) / flight.duration_s if flight.duration_s > 0 else None)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ulog", help="PX4 ULog file (.ulg)")
    parser.add_argument("-o", "--out", help="the rosbag2 directory to write (default: out/<stem>; must "
                        "not exist)")
    parser.add_argument("--allow-truncated", action="store_true",
                        help="a log cut short: import its complete messages")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path("out") / Path(args.ulog).stem
    try:
        r = import_ulog(args.ulog, out, args.allow_truncated)
    except LogError as exc:
        print(f"import-ulog: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {r['out']}: {r['imu']} {IMU_TOPIC} ({r['rate_hz']:.4g} Hz over {r['duration_s']:.1f} s; "
          f"rates from {r['rate_source']}, linear acceleration "
          f"{'from sensor_combined' if r['accel'] else 'not in the log'})"
          + (f", {r['reference']} {REFERENCE_TOPIC} (attitude setpoint pitch)" if r["reference"] else
             ", no attitude setpoint: no reference"))
    return 0
