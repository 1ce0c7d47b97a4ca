"""QoS profiles: rclpy <-> rosbags (the ``offered_qos_profiles`` of a recording)."""

from __future__ import annotations

from rclpy.duration import Duration, Infinite
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

_NS_INF = 2**63 - 1


def _time(d: Duration) -> QosTime:
    ns = d.nanoseconds
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _duration(t: QosTime):
    ns = t.sec * 1_000_000_000 + t.nsec
    if ns >= _NS_INF or t.sec >= 2**31 - 1 or ns <= 0:     # rmw "infinite" / "default"
        return Infinite
    return Duration(nanoseconds=ns)


def to_rosbags(q: QoSProfile) -> Qos:
    """An rclpy profile (e.g. a publisher's, from the graph) as rosbags' Qos."""
    return Qos(QosHistory(int(q.history)), int(q.depth), QosReliability(int(q.reliability)),
               QosDurability(int(q.durability)), _time(q.deadline), _time(q.lifespan),
               QosLiveliness(int(q.liveliness)), _time(q.liveliness_lease_duration),
               bool(q.avoid_ros_namespace_conventions))


def _policy(enum, value, default):
    try:
        v = enum(int(value.value))
    except (ValueError, TypeError):
        return default
    return default if v.name in ("SYSTEM_DEFAULT", "UNKNOWN", "BEST_AVAILABLE") else v


def to_rclpy(q: Qos, min_depth: int = 10) -> QoSProfile:
    """A recorded profile as an rclpy profile for republishing.

    Discovery does not carry the history depth (the graph reports 0), so keep-last gets
    at least ``min_depth``.
    """
    history = _policy(HistoryPolicy, q.history, HistoryPolicy.KEEP_LAST)
    return QoSProfile(
        history=history, depth=max(int(q.depth), min_depth),
        reliability=_policy(ReliabilityPolicy, q.reliability, ReliabilityPolicy.RELIABLE),
        durability=_policy(DurabilityPolicy, q.durability, DurabilityPolicy.VOLATILE),
        deadline=_duration(q.deadline), lifespan=_duration(q.lifespan),
        liveliness=_policy(LivelinessPolicy, q.liveliness, LivelinessPolicy.AUTOMATIC),
        liveliness_lease_duration=_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def adapted(offered: list[QoSProfile], depth: int, expect_transient_local: bool = False) -> QoSProfile:
    """The subscription profile that matches all ``offered`` ones and loses least (as rosbag2).

    Reliable only if every publisher is reliable, transient-local only if every one is.
    With no publisher known: reliable, and volatile unless ``expect_transient_local``
    (the loop's own publishers are transient-local: subscribing so before they appear
    loses nothing they send before the match).
    """
    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.TRANSIENT_LOCAL if expect_transient_local else DurabilityPolicy.VOLATILE
    if offered:
        if any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered):
            rel = ReliabilityPolicy.BEST_EFFORT
        tl = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
        dur = DurabilityPolicy.TRANSIENT_LOCAL if tl else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)
