"""Timing statistics of a node: timer periods, latencies, counters -> one JSON at shutdown.

Pure Python (no rclpy): the benchmark reads the JSON, the tests check the arithmetic.
All times are integer nanoseconds; summaries are in milliseconds.
"""

from __future__ import annotations

import json
import math
import time
from array import array
from pathlib import Path


def percentile(values, q: float) -> float:
    """q-th percentile (0..100) by linear interpolation between order statistics (numpy's default)."""
    xs = sorted(values)
    if not xs:
        return math.nan
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


class Periods:
    """Call times of a periodic callback: period jitter and missed periods."""

    def __init__(self, nominal_ns: int):
        self.nominal_ns = int(nominal_ns)
        self.times = array("q")

    def record(self, t_ns: int) -> None:
        self.times.append(int(t_ns))

    def summary(self, since_ns: int | None = None) -> dict:
        t = [x for x in self.times if since_ns is None or x >= since_ns]
        periods = [b - a for a, b in zip(t, t[1:], strict=False)]
        jitter = [abs(p - self.nominal_ns) for p in periods]
        missed = sum(max(0, round(p / self.nominal_ns) - 1) for p in periods)
        ms = 1e-6
        return dict(n=len(t), nominal_ms=self.nominal_ns * ms,
                    period_mean_ms=(sum(periods) / len(periods) * ms) if periods else math.nan,
                    jitter_p50_ms=percentile(jitter, 50) * ms, jitter_p99_ms=percentile(jitter, 99) * ms,
                    jitter_max_ms=(max(jitter) * ms) if jitter else math.nan, missed=missed)


class Samples:
    """A distribution of durations, each recorded at a (monotonic) time."""

    def __init__(self):
        self.values = array("q")
        self.times = array("q")

    def record(self, value_ns: int, t_ns: int | None = None) -> None:
        self.values.append(int(value_ns))
        self.times.append(time.monotonic_ns() if t_ns is None else int(t_ns))

    def summary(self, since_ns: int | None = None) -> dict:
        v = [x for x, t in zip(self.values, self.times, strict=True) if since_ns is None or t >= since_ns]
        ms = 1e-6
        return dict(n=len(v), p50_ms=percentile(v, 50) * ms, p99_ms=percentile(v, 99) * ms,
                    max_ms=(max(v) * ms) if v else math.nan,
                    mean_ms=(sum(v) / len(v) * ms) if v else math.nan)


class NodeStats:
    """Named periods, samples and counters of one node."""

    def __init__(self, node: str, mode: str):
        self.node = node
        self.mode = mode
        self.periods: dict[str, Periods] = {}
        self.samples: dict[str, Samples] = {}
        self.counters: dict[str, float] = {}

    def period(self, name: str, nominal_ns: int) -> Periods:
        if name not in self.periods:
            self.periods[name] = Periods(nominal_ns)
        return self.periods[name]

    def sample(self, name: str) -> Samples:
        if name not in self.samples:
            self.samples[name] = Samples()
        return self.samples[name]

    def count(self, name: str, inc: float = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + inc

    def summary(self, since_ns: int | None = None) -> dict:
        return dict(node=self.node, mode=self.mode,
                    periods={k: v.summary(since_ns) for k, v in self.periods.items()},
                    samples={k: v.summary(since_ns) for k, v in self.samples.items()},
                    counters=dict(self.counters))

    def to_json(self) -> dict:
        """Summary plus the raw times/values (monotonic ns) so a reader can cut a warm-up."""
        d = self.summary()
        d["raw"] = dict(periods={k: dict(nominal_ns=v.nominal_ns, times=list(v.times))
                                 for k, v in self.periods.items()},
                        samples={k: dict(times=list(v.times), values=list(v.values))
                                 for k, v in self.samples.items()})
        return d

    def write(self, path: str | Path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(self.to_json(), allow_nan=True))


def from_json(d: dict) -> NodeStats:
    """A NodeStats back from ``to_json`` (counters and raw series)."""
    st = NodeStats(d["node"], d["mode"])
    st.counters = dict(d.get("counters", {}))
    raw = d.get("raw", {})
    for k, v in raw.get("periods", {}).items():
        st.period(k, v["nominal_ns"]).times.extend(v["times"])
    for k, v in raw.get("samples", {}).items():
        s = st.sample(k)
        s.values.extend(v["values"])
        s.times.extend(v["times"])
    return st
