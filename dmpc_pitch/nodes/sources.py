"""Who publishes on a node's inputs: a second source is said once, named, and counted.

Any process on the ROS domain can publish on ``/fin/command`` or ``/imu`` (DDS security is
not available with the PyPI middleware). A node cannot refuse a second source's messages
one by one: rclpy gives a message no publisher identity (its ``MessageInfo`` has the
timestamps and sequence numbers, no publisher GID) and the ``events`` executor gives no
message info at all. What it can see is the ROS graph: the nodes that publish on each of
its input topics: each publisher's endpoint GID and, once discovery has it, its node's
name. ``SourceRule`` is the rule on those (no rclpy here); the node counts the publishers
once a second and asks the graph who they are when a count changed or a name is still
unknown (``GraphNode.check_sources``):

- the first publisher seen on a topic is its source (for the actuator's commands: the
  controller; the actuator looks at the graph the moment it starts on its first command
  publisher); several at the first look are named together, once (which came first is not
  known);
- every other publisher that appears is said once at WARN with both names ("is another
  loop, a replay or a test tool on this ROS domain?") and counted
  (``second_sources``, in the node's statistics); its messages are still taken (the fin
  command is clamped to the fin limit whoever sent it);
- a source that is gone and comes back, or a new one after it left (a restarted
  controller), is a hand-over: said once at INFO, not a second source.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

#: what the rule's warning lines say, for a reader of a node's output (dmpc-pitch run stops a
#: run whose nodes say it at the start)
SECOND_SOURCE_LINE = re.compile(r"a second publisher on \S+: .+?, besides \S+"
                                r"|\d+ publishers on \S+ at once: [^;]+")

#: the name the graph gives an endpoint whose node it does not know yet (discovery order)
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


@dataclass
class SourceRule:
    """The publishers of one topic over time.

    A publisher is its endpoint GID (known as soon as the endpoint is; the node's name can
    come later in discovery) labelled with its node's name, fully qualified. ``update``
    also takes bare names (each name its own publisher).
    """

    topic: str
    source: str | None = None                # the source's GID
    others: set[str] = field(default_factory=set)
    names: dict[str, str] = field(default_factory=dict)      # GID -> node name, once known
    count: int = 0                           # second sources said so far

    @property
    def unnamed(self) -> bool:
        """A publisher it knows (source or other) whose node's name discovery has not given yet."""
        return any(g not in self.names for g in (self.source, *self.others) if g is not None)

    def name(self, gid: str | None) -> str:
        return self.names.get(gid, "a publisher the graph does not name yet")

    def update(self, publishers: list[str] | list[tuple[str, str]]) -> list[tuple[str, str]]:
        """The publishers now, as (GID, node name) or names; returns the (level, text) lines
        to log (level 'warn' / 'info')."""
        pairs = [(p, p) if isinstance(p, str) else p for p in publishers]
        for gid, name in pairs:
            if UNKNOWN_NODE not in name:
                self.names[gid] = name
        now = sorted({gid for gid, _ in pairs}, key=lambda g: (self.name(g), g))
        out: list[tuple[str, str]] = []
        if self.source is None:
            if not now:
                return out
            self.source = now[0]
            if len(now) > 1:                 # at the first look: which came first is not known
                self.others.update(now[1:])
                self.count += len(now) - 1
                out.append(("warn", f"{len(now)} publishers on {self.topic} at once: "
                                    f"{', '.join(self.name(g) for g in now)}; the messages of all are "
                                    f"taken (ROS gives no sender per message): is another loop, a "
                                    f"replay or a test tool on this ROS domain?"))
                return out
        if self.source not in now:
            arrivals = [g for g in now if g not in self.others]
            if arrivals:                     # the source left, a new one came: a restart
                old, self.source = self.source, arrivals[0]
                out.append(("info", f"{self.topic}: now published by {self.name(self.source)} "
                                    f"({self.name(old)} is gone: a hand-over)"))
        for gid in now:
            if gid != self.source and gid not in self.others:
                self.others.add(gid)
                self.count += 1
                out.append(("warn", f"a second publisher on {self.topic}: {self.name(gid)}, besides "
                                    f"{self.name(self.source)}; its messages are taken too (ROS gives no "
                                    f"sender per message): is another loop, a replay or a test tool "
                                    f"on this ROS domain (or a restart, the old publisher not yet gone "
                                    f"from the graph)?"))
        self.others &= set(now)              # one that left and comes back is said again
        return out
