"""Attitude frames: PX4's NED / FRD to ROS's REP-103 ENU / FLU (numpy only).

PX4 (``vehicle_attitude.q``, Hamilton, w first) gives the rotation from the body frame
FRD (x forward, y right, z down) to the world frame NED (x north, y east, z down):
``v_NED = R(q) v_FRD``. A ROS ``sensor_msgs/Imu`` orientation (x, y, z, w) is the rotation
from the body frame FLU (x forward, y left, z up) to the world frame ENU (x east, y north,
z up): ``v_ENU = R(q') v_FLU``. So

    R(q') = R_ENU<-NED  R(q)  R_FRD<-FLU,            q' = q_EN (x) q (x) q_FR

with R_ENU<-NED = [[0 1 0] [1 0 0] [0 0 -1]] (a half turn about (x + y) / sqrt 2:
q_EN = (w 0, x 1/sqrt 2, y 1/sqrt 2, z 0)) and R_FRD<-FLU = diag(1, -1, -1) (a half turn
about x: q_FR = (w 0, x 1, y 0, z 0)); (x) is the Hamilton product. Body vectors (rates,
accelerations) map with R_FRD<-FLU, its own inverse: (x, y, z)_FLU = (x, -y, -z)_FRD.

The pitch is the middle angle of the ZYX (yaw, pitch, roll) decomposition in both
conventions; in NED / FRD it is positive nose-up (the paper's Theta), in ENU / FLU
positive nose-down (``core.telemetry``: Theta = -pitch_y), and the conversion keeps it:
Theta(q) = -pitch_y(q'). Yaw changes by the frames (north = 0 in NED, 90 deg in ENU).
"""

from __future__ import annotations

import numpy as np

_H = float(np.sqrt(0.5))
#: (w, x, y, z) of R_ENU<-NED and of R_FRD<-FLU
Q_ENU_NED = (0.0, _H, _H, 0.0)
Q_FRD_FLU = (0.0, 1.0, 0.0, 0.0)


def hamilton(a, b) -> tuple:
    """The Hamilton product a (x) b of quaternions given as (w, x, y, z) (arrays broadcast)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def ned_frd_to_enu_flu(w, x, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """PX4's attitude (w, x, y, z; FRD -> NED) as a ROS orientation (x, y, z, w; FLU -> ENU).

    The result is normalized and has w >= 0 (q and -q are the same rotation)."""
    q = tuple(np.asarray(v, dtype=float) for v in (w, x, y, z))
    rw, rx, ry, rz = hamilton(hamilton(Q_ENU_NED, q), Q_FRD_FLU)
    n = np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    s = np.where(rw < 0, -1.0, 1.0) / np.where(n > 0, n, 1.0)
    return rx * s, ry * s, rz * s, rw * s


def frd_to_flu(x, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A body vector (rate, acceleration) from FRD to FLU: (x, -y, -z)."""
    return np.asarray(x, dtype=float), -np.asarray(y, dtype=float), -np.asarray(z, dtype=float)


def pitch_ned_frd_rad(w, x, y, z) -> np.ndarray:
    """The nose-up pitch [rad] of a PX4 attitude (w, x, y, z): the middle ZYX angle."""
    w, x, y, z = (np.asarray(v, dtype=float) for v in (w, x, y, z))
    n = np.sqrt(w * w + x * x + y * y + z * z)
    n = np.where(n > 0, n, 1.0)
    return np.arcsin(np.clip(2.0 * (w * y - z * x) / (n * n), -1.0, 1.0))
