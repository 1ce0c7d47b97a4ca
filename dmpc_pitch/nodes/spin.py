"""How a node waits for work: a lean wait-set loop, or one of rclpy's executors.

``executor`` parameter (docs/latency.md has what each costs):

- ``events`` (default): rclpy's EventsExecutor, driven by ``spin_until_future_complete``
  with a timeout (``spin_for``: every callback due runs in its C++ loop; ``spin_once``
  came back to Python after each one: 9 % of a composed simulator's profile; its
  ``spin()`` hangs). Measured the cheapest (docs/latency.md); its callbacks get no
  message info.
- ``waitset``: ``WaitSetLoop``, one rcl wait set over the node's entities,
  rebuilt only when they change; every message a ready subscription holds is taken at
  once and handed to its callback, timers and services (the parameter services) are
  served the same way. No task machinery, no per-wake generator; in Python, it costs more
  than the EventsExecutor's C++ loop.
- ``single``: rclpy's SingleThreadedExecutor.

All three run the node's callbacks in this thread, one at a time, so the nodes need no
locks; the choice changes only what the middleware costs.

The nodes that take their messages themselves, with no executor (recorder, live), sleep
on a ``SubscriptionPoller``: a wait set of their subscriptions only.

This is the one module that uses rclpy's implementation module (the rcl wait set, its
error types: ``NATIVE_ERRORS``); test/test_architecture.py checks that no other does.
"""

from __future__ import annotations

import inspect
import time

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..config.schema import EXECUTORS

#: what rcl raises when a call fails (a node that cannot start, ...)
RCLError = _rclpy.RCLError
#: what rclpy's native calls raise on a handle that went bad (a crash seen once in an
#: executor-based recorder was a SystemError)
NATIVE_ERRORS = (InvalidHandle, RCLError, SystemError)


class WaitSetLoop:
    """A minimal single-node executor (module doc): ``spin_once(timeout_sec)``, ``shutdown()``."""

    def __init__(self, node):
        self.node = node
        self._ws = None
        self._counts = None
        self._with_info: dict[int, bool] = {}

    def add_node(self, node) -> None:            # executor interface
        if node is not self.node:
            raise ValueError("WaitSetLoop runs one node")

    def _wait_set(self, subs, guards, timers, clients, services, n_events):
        counts = (len(subs), len(guards), len(timers), len(clients), len(services), n_events)
        if counts != self._counts:
            ctx = self.node.context
            with ctx.handle:
                self._ws = _rclpy.WaitSet(*counts, ctx.handle)
            self._counts = counts
        return self._ws

    def spin_once(self, timeout_sec: float | None = None) -> None:
        node = self.node
        ctx = node.context
        if not ctx.ok():
            raise ExternalShutdownException()
        subs, timers, services = list(node.subscriptions), list(node.timers), list(node.services)
        guards, clients, waitables = list(node.guards), list(node.clients), list(node.waitables)
        n_events = sum(w.get_num_entities().num_events for w in waitables)
        ws = self._wait_set(subs, guards, timers, clients, services, n_events)
        timeout_ns = -1 if timeout_sec is None else int(timeout_sec * 1e9)
        ws.clear_entities()
        try:
            with ctx.handle:
                for entities, add in ((subs, ws.add_subscription), (guards, ws.add_guard_condition),
                                      (timers, ws.add_timer), (clients, ws.add_client),
                                      (services, ws.add_service)):
                    for e in entities:
                        with e.handle:
                            add(e.handle)
                for w in waitables:
                    with w:
                        w.add_to_wait_set(ws)
                ws.wait(timeout_ns)
            ready_subs = set(ws.get_ready_entities("subscription"))
            ready_timers = set(ws.get_ready_entities("timer"))
            ready_services = set(ws.get_ready_entities("service"))
            ready_guards = set(ws.get_ready_entities("guard_condition"))
            ready_waitables = [w for w in waitables if w.is_ready(ws)]
        except InvalidHandle:          # an entity went away while waiting: next round
            self._counts = None
            return
        finally:
            ws.clear_entities()
        if not ctx.ok():
            raise ExternalShutdownException()
        for t in timers:
            try:
                if t.handle.pointer in ready_timers and t.handle.is_timer_ready():
                    with t.handle:
                        t.handle.call_timer()
                    t.callback()
            except InvalidHandle:
                pass
        for s in subs:
            try:
                if s.handle.pointer in ready_subs:
                    self._take_all(s)
            except InvalidHandle:
                pass
        for g in guards:
            if g.handle.pointer in ready_guards and g.callback is not None:
                g.callback()
        for s in services:
            try:
                if s.handle.pointer in ready_services:
                    with s.handle:
                        taken = s.handle.service_take_request(s.srv_type.Request)
                    if taken is not None and taken[1] is not None:
                        request, header = taken
                        s.send_response(s.callback(request, s.srv_type.Response()), header)
            except InvalidHandle:
                pass
        for w in ready_waitables:
            coro = w.execute(w.take_data())
            try:
                coro.send(None)
            except StopIteration:
                pass

    def _take_all(self, sub) -> None:
        """Every message the subscription holds, each to its callback, in order (with the
        message info, a dict, if the callback takes two arguments, as rclpy does)."""
        take, mt, raw, cb = sub.handle.take_message, sub.msg_type, sub.raw, sub.callback
        with_info = self._with_info.get(id(sub))
        if with_info is None:
            with_info = self._with_info[id(sub)] = takes_message_info(cb)
        while True:
            with sub.handle:
                taken = take(mt, raw)
            if taken is None:
                return
            if with_info:
                cb(taken[0], taken[1])
            else:
                cb(taken[0])

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._ws = None
        return True


class SubscriptionPoller:
    """Sleep until one of some (raw) subscriptions holds a message, or a timeout: one rcl
    wait set of those subscriptions only, made anew when they change (or after ``reset``).

    Only a way to sleep: the caller takes from its subscriptions itself. ``wait`` raises
    what rclpy raises (``NATIVE_ERRORS``, ...); the wait set is then made anew next time.
    """

    def __init__(self, context):
        self.context = context
        self._ws = None
        self._subs = None          # the subscriptions the wait set was made for

    def reset(self) -> None:
        """Make the wait set anew at the next wait."""
        self._ws = self._subs = None

    def wait(self, subs: list, timeout_s: float) -> None:
        """Block until a subscription of ``subs`` has a message, or ``timeout_s`` (none: sleep)."""
        if not subs:
            time.sleep(timeout_s)
            return
        try:
            if self._ws is None or self._subs != subs:
                self._ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, self.context.handle)
                self._subs = subs
            ws = self._ws
            ws.clear_entities()
            with self.context.handle:
                for sub in subs:
                    with sub.handle:
                        ws.add_subscription(sub.handle)
                ws.wait(int(timeout_s * 1e9))
            ws.clear_entities()                   # no pointer to a subscription left behind
        except Exception:
            self.reset()
            raise


def takes_message_info(callback) -> bool:
    """rclpy's rule: a callback that cannot take one argument but takes two gets the info."""
    sig = inspect.signature(callback)
    try:
        sig.bind(object())
        return False
    except TypeError:
        pass
    sig.bind(object(), object())
    return True


def make_spinner(kind: str, node):
    """The waiting strategy ``kind`` (EXECUTORS) with ``node`` added."""
    if kind == "waitset":
        loop = WaitSetLoop(node)
    elif kind == "events":
        from rclpy.experimental import EventsExecutor

        loop = EventsExecutor()
        loop.add_node(node)
    elif kind == "single":
        loop = SingleThreadedExecutor()
        loop.add_node(node)
    else:
        raise ValueError(f"executor = {kind!r}: expected one of {', '.join(EXECUTORS)}")
    return loop


def spin_for(spinner, done, timeout_sec: float) -> None:
    """Run ``spinner``'s callbacks for up to ``timeout_sec``, returning early once the future
    ``done`` completes. The EventsExecutor runs them all in its C++ loop
    (``spin_until_future_complete``); the others return after each wake (``spin_once``)."""
    if isinstance(spinner, (WaitSetLoop, SingleThreadedExecutor)):
        spinner.spin_once(timeout_sec=timeout_sec)
    else:
        spinner.spin_until_future_complete(done, timeout_sec=timeout_sec)
