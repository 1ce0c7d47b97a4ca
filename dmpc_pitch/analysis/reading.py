"""What a recording's messages mean: sample times, signal fallbacks, late history, the Imu.

Shared by the report (``analysis.report``) and the re-run (``analysis.rerun``); no plotting
or text here. Signals are ``/topic[:field]`` specs (``analysis.log.parse_spec``).
"""

from __future__ import annotations

import math

import numpy as np

from ..config.topics import TOPICS
from ..timing.lockstep import STREAMS
from .log import IMU, Log, LogError, parse_spec, signal

#: this package's counted topics in sim time (``timing.lockstep``), by absolute name: the
#: i-th message of a publisher is for t = t0 + (i + offset) * period
COUNTED = {TOPICS[key].absolute: stream for key, stream in STREAMS.items()}
TIMES = ("auto", "stamp", "sequence")
IMU_TOPIC = TOPICS["imu"].absolute
PITCH_TRUE = TOPICS["pitch_true"].absolute


def sample_times(log: Log, topic: str, imu_topic: str = IMU_TOPIC, times: str = "auto"):
    """Sample times [ns] of an unstamped topic from its publisher's sequence numbers, or None.

    In sim time the graph's nodes count samples (docs/topics.md): the i-th message on a
    physics topic is for t0 + i dt, on a controller topic for t0 + k Ts. The sequence
    number is that i + 1 (DDS counts from 1), so the times are exact even if a message
    was lost; t0 and Ts come from the Imu stamps, dt = Ts / (physics steps per tick).
    'auto' uses this for the topics of ``COUNTED`` in a sim-time recording of this
    package's recorder; 'stamp' never; 'sequence' always (for those topics).
    """
    if times == "stamp" or topic not in COUNTED:
        return None
    rec = log.recorder
    if times == "auto" and not (rec is not None and rec.sim_time):
        return None
    imu = log.series.get(imu_topic)
    s = log.series.get(topic)
    if s is None or imu is None or len(imu) < 3 or not len(s) or not np.all(s.sequence > 0):
        return None
    st = np.sort(imu.stamp_ns)
    Ts = float(np.median(np.diff(st)))
    kind, offset = COUNTED[topic]
    period = Ts
    if kind == "physics":
        ref = log.series.get(PITCH_TRUE, s)
        span = (st[-1] - st[0]) / Ts
        per_tick = round((int(ref.sequence.max()) - 1) / span) if span > 0 else 1
        period = Ts / max(per_tick, 1)
    return (int(st[0]) + (s.sequence.astype(np.int64) - 1 + offset) * period).astype(np.int64)


def increasing(t, v, name: str, notes: list):
    """Sorted by time, finite values only; of samples with the same time the last one is kept
    (each noted)."""
    t = np.asarray(t, dtype=np.int64)
    v = np.asarray(v)
    finite = np.isfinite(v) if v.dtype.kind == "f" else np.ones(v.size, dtype=bool)
    if not finite.all():
        notes.append(f"{name}: {int(np.count_nonzero(~finite))} non-finite samples left out")
        t, v = t[finite], v[finite]
    if not t.size:
        return t, v
    order = np.argsort(t, kind="stable")
    t, v = t[order], np.asarray(v)[order]
    keep = np.append(t[1:] != t[:-1], True)
    if not keep.all():
        notes.append(f"{name}: {int(np.count_nonzero(~keep))} samples share a time with the next; "
                     "the later one is used")
    return t[keep], v[keep]


def find_imu(log: Log, spec: str, explicit: bool, notes: list) -> str | None:
    """The Imu topic to use: ``spec``'s topic if the log has it; with the default name and
    no such topic, the log's single ``sensor_msgs/Imu`` topic (noted); else None. A topic
    named explicitly that the log lacks is an error (a typo must not pass unseen)."""
    topic = parse_spec(spec)[0]
    if topic in log.available and log.available[topic][1]:
        return topic
    if explicit:
        log.get(topic)                                  # raises, listing what the log has
    found = log.topics_of_type(IMU)
    if len(found) == 1:
        notes.append(f"imu: no {topic}; the one sensor_msgs/Imu topic {found[0]} is used (--imu)")
        return found[0]
    if len(found) > 1:
        notes.append(f"imu: no {topic}; several sensor_msgs/Imu topics ({', '.join(found)}): "
                     "choose one with --imu")
    return None


def sig(log: Log, spec: str, name: str, notes: list, fallback: str | None = None,
        times: str = "auto", imu_topic: str = IMU_TOPIC):
    """(t_ns, values) of ``spec`` in time order (sample times where ``sample_times`` gives
    them), else of ``fallback`` (noted), else None (noted: why)."""
    try:
        t, v = signal(log, spec)
        seq_t = sample_times(log, parse_spec(spec)[0], imu_topic, times)
        if seq_t is not None:
            t = seq_t
            note = "times: sample times from the publishers' sequence numbers (sim-time recording)"
            if note not in notes:
                notes.append(note)
        out = increasing(t, v, name, notes)
        if not out[0].size:
            raise LogError(f"{parse_spec(spec)[0]} has no finite value")
        return out
    except LogError as exc:
        if fallback:
            try:
                out = increasing(*signal(log, fallback), name, notes)
                if out[0].size:
                    notes.append(f"{name}: {parse_spec(spec)[0]} not recorded, used {fallback}")
                    return out
            except LogError:
                pass
        notes.append(f"{name}: {str(exc).partition('; it has')[0]}")
        return None


def received_live(log: Log, s, notes: list) -> np.ndarray:
    """Mask of the messages of ``s`` whose receive time is a live delivery: in a real-time
    recording of this package's recorder, what it got from the publisher's history when
    it matched late (sent up to ``history_sent_until_ns``) arrived whenever it matched."""
    rec = log.recorder
    live = np.ones(len(s), dtype=bool)
    if not (rec is not None and rec.clock == "system"):
        return live
    until = rec.topic(s.topic).get("history_sent_until_ns") or 0
    if until:
        live = s.publish_time_ns > until
        notes.append(f"latency to command received: {int(np.count_nonzero(~live))} {s.topic} messages "
                     "sent before the recorder matched (delivered later from the publisher's history) "
                     "left out")
    return live


def json_safe(x):
    """Results made JSON-safe: numpy scalars to Python, NaN / inf to None (recursively)."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
