"""Sim-time rules of the node graph: which sample a message stands for, who may go on.

In sim time (``use_sim_time``) the loop's Float64 messages carry no stamp; a message is
identified by its place in its publisher's stream (docs/topics.md, "Which sample a
message is"): the i-th message of a counted stream stands for t_i = (i + offset) period.

    stream                 period   offset   publisher -> reader
    /pitch/true, rate      dt       0        plant -> sensor, recorder (t_0 = the start)
    /fin/deflection        dt       1        actuator -> plant (the i-th is delta_a(t_(i+1)))
    /fin/command           Ts       0        controller -> actuator (the k-th is u(k))
    /pitch/reference       Ts       0        reference -> controller (the k-th is w(t_k))
    air_data/airspeed,     Ts       0        plant (flying a profile) -> scheduled controller
      air_data/density                       (the k-th is V(t_k), rho(t_k))

Reliable, transient-local topics lose nothing, so counting is exact. The analysis reads
recordings with the same table (``STREAMS``), keyed by the topic keys of ``config.topics``
(the names' owner; timing does not import config: the reader maps keys to names).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator

#: topic key (``config.topics.TOPICS``) -> (period 'physics' or 'tick', offset): the counted
#: streams of the table above
STREAMS = {"pitch_true": ("physics", 0), "rate_true": ("physics", 0),
           "deflection": ("physics", 1), "reference": ("tick", 0),
           "command": ("tick", 0)}


class CountedStream:
    """The i-th message of a stream stands for t_i = (i + offset) * period_ns."""

    def __init__(self, period_ns: int, offset: int = 0):
        self.period_ns = int(period_ns)
        self.offset = int(offset)
        self.count = 0

    def next_ns(self) -> int:
        """The time of the message that has just arrived (counts it)."""
        t = (self.count + self.offset) * self.period_ns
        self.count += 1
        return t

    def time_of(self, i: int) -> int:
        return (i + self.offset) * self.period_ns


class ActuatorGate:
    """When the actuator may publish delta_a(t): every command it depends on is in.

    delta_a(t) depends on the commands issued at t_k <= t - Td (and t_k < t); the k-th
    command received is u(k), issued at t_k = k Ts. So the physics may run up to Td
    ahead of the last command, and the loop costs no round trip per tick.
    """

    def __init__(self, Ts_ns: int, dt_ns: int, delay_ns: int):
        self.Ts_ns, self.dt_ns, self.delay_ns = int(Ts_ns), int(dt_ns), int(delay_ns)
        self.commands = CountedStream(self.Ts_ns)
        self.next_i = 1                      # index of the next deflection to publish

    def command_time(self) -> int:
        """t_k of the command that has just arrived."""
        return self.commands.next_ns()

    def allowed(self, t_ns: int) -> bool:
        t_next_cmd = self.commands.count * self.Ts_ns
        return t_ns - self.delay_ns < t_next_cmd or (self.delay_ns == 0 and t_ns <= t_next_cmd)

    def due(self) -> Iterator[int]:
        """The times of the deflections that may be published now, in order."""
        while self.allowed(self.next_i * self.dt_ns):
            t = self.next_i * self.dt_ns
            self.next_i += 1
            yield t


class SamplePairing:
    """The sim-time controller's input order: Imu samples in stamp order, each paired with
    the reference (and, for a scheduled law, the flight condition) of the law tick it
    completes.

    ``tick_of(stamp_ns)`` says which tick a sample would complete (None: none, it only
    feeds the telemetry filter). A sample that completes tick k waits until the k-th
    reference is in and, while ``air_data`` is set, the k-th airspeed and density; the
    samples after it wait behind it, so the order is kept. ``stop_air_data()`` stops
    waiting for the flight condition (no publisher: the law flies as in real time).
    """

    def __init__(self, tick_of: Callable[[int], int | None], air_data: bool = False):
        self.tick_of = tick_of
        self.samples: deque = deque()        # (stamp_ns, sample) in arrival order
        self.refs: dict[int, float] = {}     # k -> w(t_k)
        self.n_refs = 0                      # the k-th reference received is w(t_k)
        self.air_data = bool(air_data)
        self.airspeed: dict[int, float] = {}     # k -> V(t_k) [m/s]
        self.density: dict[int, float] = {}      # k -> rho(t_k) [kg/m^3]
        self.n_airspeed = self.n_density = 0

    def add_reference(self, value_rad: float) -> None:
        self.refs[self.n_refs] = value_rad
        self.n_refs += 1

    def add_airspeed(self, value_m_s: float) -> None:
        self.airspeed[self.n_airspeed] = value_m_s
        self.n_airspeed += 1

    def add_density(self, value_kg_m3: float) -> None:
        self.density[self.n_density] = value_kg_m3
        self.n_density += 1

    def stop_air_data(self) -> None:
        self.air_data = False
        self.airspeed.clear()
        self.density.clear()

    def add_sample(self, stamp_ns: int, sample) -> None:
        self.samples.append((stamp_ns, sample))

    def _in(self, k: int) -> bool:
        return k in self.refs and (not self.air_data or (k in self.airspeed and k in self.density))

    def ready(self) -> Iterator[tuple[object, float | None, tuple[int, float, float] | None]]:
        """(sample, reference or None, (k, V, rho) or None) in order while their inputs are
        in; a tick's inputs are handed out once, with the sample of its tick."""
        while self.samples:
            stamp, sample = self.samples[0]
            k = self.tick_of(stamp)
            if k is None:
                self.samples.popleft()
                yield sample, None, None
                continue
            if not self._in(k):
                return
            self.samples.popleft()
            for d in (self.refs, self.airspeed, self.density):
                for old in [j for j in d if j < k]:     # ticks held without a sample
                    del d[old]
            air = (k, self.airspeed.pop(k), self.density.pop(k)) if self.air_data else None
            yield sample, self.refs.pop(k), air
