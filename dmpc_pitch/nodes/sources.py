"""Who publishes on a node's inputs: a second source is said once, named, and counted.

Any process on the ROS domain can publish on ``/fin/command`` or ``/imu`` (DDS security is
not available with the PyPI middleware). A node cannot refuse a second source's messages
one by one: rclpy gives a message no publisher identity (its ``MessageInfo`` has the
timestamps and sequence numbers, no publisher GID) and the ``events`` executor gives no
message info at all. What it can see is the ROS graph: the nodes that publish on each of
its input topics. ``SourceRule`` is the rule on those names (no rclpy here); the node asks
the graph once a second (``GraphNode.watch_sources``):

- the first publisher seen on a topic is its source (for the actuator's commands: the
  controller);
- every other publisher that appears is said once at WARN with both names ("is another
  loop, a replay or a test tool on this ROS domain?") and counted
  (``second_sources``, in the node's statistics); its messages are still taken (the fin
  command is clamped to the fin limit whoever sent it);
- a source that is gone and comes back, or a new one after it left (a restarted
  controller), is a hand-over: said once at INFO, not a second source.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SourceRule:
    """The publishers of one topic over time (node names, fully qualified)."""

    topic: str
    source: str | None = None
    others: set[str] = field(default_factory=set)
    count: int = 0                           # second sources said so far

    def update(self, publishers: list[str]) -> list[tuple[str, str]]:
        """The publishers now; returns the (level, text) lines to log (level 'warn' / 'info')."""
        now = sorted(set(publishers))
        out: list[tuple[str, str]] = []
        if self.source is None:
            self.source = now[0] if now else None
            if self.source is None:
                return out
        if self.source not in now:
            arrivals = [n for n in now if n not in self.others]
            if arrivals:                     # the source left, a new one came: a restart
                old, self.source = self.source, arrivals[0]
                out.append(("info", f"{self.topic}: now published by {self.source} ({old} is gone: "
                                    f"a hand-over)"))
        for name in now:
            if name != self.source and name not in self.others:
                self.others.add(name)
                self.count += 1
                out.append(("warn", f"a second publisher on {self.topic}: {name}, besides "
                                    f"{self.source}; its messages are taken too (ROS gives no "
                                    f"sender per message): is another loop, a replay or a test tool "
                                    f"on this ROS domain (or a restart, the old publisher not yet gone "
                                    f"from the graph)?"))
        self.others &= set(now)              # one that left and comes back is said again
        return out
