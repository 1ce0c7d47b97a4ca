"""``replay`` node: publish a recording's messages with their original timing and QoS.

    replay --ros-args -p bag:=bags/sample_dmpc.mcap [-p rate:=2.0] [-p start_offset_s:=5.0]
           [-p topics:="['/imu', '/pitch/reference']"] [-p remap:="['/imu=/imu_replayed']"]
           [-p clock:=true] [-p clock_rate_hz:=100.0] [-p wait_for_subscribers_s:=2.0]
           [-p message_order:=received]

Parameters: ``config.schema.ReplayParams`` (docs/parameters.md).

- timing: messages go out in the order and with the spacing of their send time
  (``message_order:=sent``, the default: the MCAP publish_time, or the log time where a
  recording has none) or of their receive time (``received``: the MCAP log_time, as
  ``ros2 bag play`` does); one at time t is published at wall time
  W0 + (t - (t_first + start_offset_s)) / rate. Send order is the default because it is
  what a controller fed from a recording needs: in a real-time recording whose recorder
  matched a publisher late, what came from the publisher's history was received after
  newer samples, and in receive order the controller would see those stamps go backwards;
- QoS: each topic's publisher uses the first of its recorded ``offered_qos_profiles``
  (reliability, durability, history, deadline, lifespan, liveliness; a keep-last depth
  of at least 10, because discovery does not carry the depth);
- ``topics`` selects (default: all), ``remap`` renames ('from=to'); ROS remapping
  (``-r /imu:=/x``) works too;
- ``clock:=true`` publishes rosgraph_msgs/Clock with the playback time (the recording's
  send or receive time, as ``message_order``) at ``clock_rate_hz``; the recording's own
  /clock is then not replayed.

Exits 0 at the end of the recording or on SIGINT/SIGTERM; 2 on a bad recording or
parameter (one line on stderr).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.duration import Duration

from ..config.schema import ReplayParams
from ..config.topics import TOPICS
from ..nodes.base import DescribedNode, run
from ..nodes.msgs import message_class
from .errors import BagError
from .qos import to_rclpy

CLOCK = TOPICS["clock"].name


class Replay(DescribedNode):
    """Opens the recording, makes one publisher per selected topic."""

    def __init__(self, args: list[str]):
        super().__init__("replay", args)
        p: ReplayParams = self.config[ReplayParams]
        self.bag, self.rate, self.offset_s = p.bag, p.rate, p.start_offset_s
        self.clock, self.clock_rate_hz = p.clock, p.clock_rate_hz
        self.wait_s, self.order = p.wait_for_subscribers_s, p.message_order
        if not self.bag:
            raise BagError("bag: expected the path of an MCAP recording (-p bag:=FILE)")
        self.renames = dict(r.split("=", 1) for r in p.remap)
        self._open(list(p.topics))

    def _open(self, topics: list[str]) -> None:
        from rosbags.rosbag2.metadata import parse_qos

        from ..analysis.log import LogError, read_raw

        if self.clock and CLOCK in topics:
            topics = [t for t in topics if t != CLOCK]
        try:
            self.raw = read_raw(self.bag, topics or None)      # all in memory, log-time order
        except LogError as exc:
            raise BagError(f"bag {self.bag!r}: cannot read it: {exc}") from None
        self.pubs = {}
        self.topics = []
        for cid, (ch, msgtype) in sorted(self.raw.channels.items(), key=lambda kv: kv[1][0].topic):
            if self.clock and ch.topic == CLOCK:
                continue
            offered = parse_qos(ch.metadata.get("offered_qos_profiles", ""))
            qos = to_rclpy(offered[0]) if offered else 10
            name = self.renames.get(ch.topic, ch.topic)
            self.pubs[cid] = self.create_publisher(message_class(msgtype), name, qos)
            self.topics.append(ch.topic)
        if self.clock:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = self.create_publisher(Clock, CLOCK, 10)
        raw = self.raw
        t = raw.log_time_ns
        if self.order == "sent":
            t = np.where(raw.publish_time_ns > 0, raw.publish_time_ns, raw.log_time_ns)
        self.order_idx = np.argsort(t, kind="stable")        # the playback sequence
        self.t_ns = t[self.order_idx]
        self.t_first, self.t_last = raw.start_ns, raw.end_ns   # the file's time range
        if t.size:                                  # send times come before receive times
            self.t_first = min(self.t_first, int(self.t_ns[0]))
            self.t_last = max(self.t_last, int(self.t_ns[-1]))
        self.get_logger().info(
            f"replaying {len(self.topics)} topics of {self.bag} ({(self.t_last - self.t_first) / 1e9:.1f} s) "
            f"at rate {self.rate:g} from +{self.offset_s:g} s in {self.order} order"
            + (", with /clock" if self.clock else ""))

    def wait_for_subscribers(self, stop) -> None:
        t_end = time.monotonic() + self.wait_s
        while not stop and time.monotonic() < t_end:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                time.sleep(0.2)                          # let the matching settle
                return
            time.sleep(0.02)

    def play(self, stop) -> int:
        """Publish until the end (or ``stop``); returns the number of messages sent."""
        from rosgraph_msgs.msg import Clock

        raw = self.raw
        start = self.t_first + int(round(self.offset_s * 1e9))
        first = int(np.searchsorted(self.t_ns, start))
        log, idx = self.t_ns.tolist(), self.order_idx.tolist()
        cids, data = raw.channel_id.tolist(), raw.data
        rate = self.rate
        clock_period_ns = int(1e9 / self.clock_rate_hz) if self.clock else None
        w0 = next_clock = time.monotonic_ns()

        last_clock = [start]

        def publish_clock(t_rec_ns: int) -> None:
            """The playback time, never backwards (a late loop may have run past it)."""
            t_rec_ns = last_clock[0] = max(t_rec_ns, last_clock[0])
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(max(t_rec_ns, 0), 1_000_000_000)
            self.clock_pub.publish(c)

        n = 0
        for k in range(first, len(log)):
            i = idx[k]
            cid = cids[i]
            if cid not in self.pubs:
                continue
            due = w0 + int((log[k] - start) / rate)
            while True:
                if stop:
                    return n
                now = time.monotonic_ns()
                if clock_period_ns is not None and now >= next_clock:
                    # not past the next message: the clock never runs ahead of the data
                    publish_clock(min(start + int((now - w0) * rate), log[k]))
                    next_clock += clock_period_ns
                if now >= due:
                    break
                wake = due if clock_period_ns is None else min(due, next_clock)
                time.sleep(max(0.0, (wake - now) / 1e9 - 0.0002))
            self.pubs[cid].publish(bytes(data[i]))
            n += 1
        if clock_period_ns is not None:
            publish_clock(self.t_last)
        return n

    def work(self, stop) -> int:
        """Wait for subscribers (if asked), play, let reliable readers have it all; status 0."""
        self.wait_for_subscribers(stop)
        t = time.monotonic()
        n = self.play(stop)
        for pub in self.pubs.values():           # reliable samples reach late readers
            pub.wait_for_all_acked(Duration(seconds=1.0))
        self.get_logger().info(f"replayed {n} messages in {time.monotonic() - t:.2f} s"
                               + (" (stopped)" if stop else ""))
        return 0

    def close(self) -> None:
        self.raw = None


def main(args: list[str] | None = None, exit_process: bool = True) -> int:
    return run(Replay, "replay", args, exit_process=exit_process)


if __name__ == "__main__":
    sys.exit(main())
