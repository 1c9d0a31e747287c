"""A subscription served on a thread of its own, without an executor: the node's pose stream,
and what a Python client receiving the node's currents at 1 kHz should use too.

Why (issue 24): rclpy's ``SingleThreadedExecutor`` builds a new wait set of every entity of its
nodes in Python for each message it dispatches. On this 2-core machine that cost 0.6 ms of CPU
per message when idle and 1.4 ms when loaded, so a 1 kHz stream needed most of a core for its
dispatch alone; and once the reader's history held a backlog (after a stall: a load burst, a
GC pause, a parameter change), each dispatch cost more (5.4 ms with 10 000 poses queued and the
reliable writer alive, against 0.6 ms with none), so the backlog grew until the history was full
and the oldest poses were dropped: four poses in five lost, never recovering while the stream
went on. Here one wait set on the one subscription is reused, and at each wake-up every message
waiting is taken off DDS into a deque of the loop's own and then handled in order: 0.13 ms per
message under the same load, and the same with a backlog, so a backlog drains instead of
growing.
"""

from __future__ import annotations

import threading
from collections import deque
from contextlib import ExitStack
from collections.abc import Callable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription


class TakeLoop:
    """Takes the messages of its subscriptions (of ``node``, which no executor spins) on a
    thread of its own and calls each subscription's callback with its messages, in the order
    received: ``subscription`` and ``callback`` the first (or none), :meth:`add` and
    :meth:`remove` for more at run time (the node's vehicles: one loop serves them all, so
    adding a vehicle costs no thread; the loop waits on all of them in one wait set).

    Each round takes every message waiting in DDS's histories into a queue of its own first,
    then handles at most ``batch`` of them: so DDS's history stays short (its cost per message
    grows with what it holds: taking one costs 0.54 ms with 10 000 held against 0.08 ms with a
    few), and a backlog waits in a deque, at a constant cost per message. The queue keeps the
    newest ``queue`` messages: older ones are dropped and counted (``dropped``), as KEEP_LAST
    would. ``stopped`` is set when the loop has ended (``close``, or a callback raised: the
    exception is re-raised in the thread, so it is printed). Wakes at least every ``wake_s``
    seconds to see whether it is to stop (and to take up subscriptions added or removed).

    ``after_round`` (optional) is called at the end of every round, on the loop's thread and
    inside the round (so :meth:`remove` waits for it too); it returns whether it holds work
    of its own that waits on something else (the node's poses parked for their tiles), and
    while it does the loop wakes every ``poll_s`` instead of ``wake_s`` to call it again."""

    def __init__(self, node: Node, subscription: Subscription | None = None,
                 callback: Callable[[Any], None] | None = None, name: str = "take loop",
                 wake_s: float = 0.1, queue: int = 10000, batch: int = 100,
                 after_round: Callable[[], bool] | None = None, poll_s: float = 0.002) -> None:
        self._node = node
        # (subscription, callback) pairs; a round holds the lock, so add/remove wait for it
        self._subs: list[tuple[Subscription, Callable[[Any], None]]] = []
        self._lock = threading.Lock()
        self._changed = True
        if subscription is not None:
            assert callback is not None, "a subscription needs its callback"
            self._subs.append((subscription, callback))
        self._wake_ns = int(wake_s * 1e9)
        self._wake_s = wake_s
        self._after_round = after_round
        self._poll_ns = int(poll_s * 1e9)
        self._holding = False  # after_round's last answer
        self.queue_max = queue
        self._batch = batch
        self._queue: deque[tuple[Subscription, Callable[[Any], None], Any]] = deque()
        self.dropped = 0        # the oldest messages dropped from a full queue
        self.most_queued = 0    # the longest the queue has been
        self._stop = threading.Event()
        self.stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def queued(self) -> int:
        """Messages taken and waiting to be handled."""
        return len(self._queue)

    def add(self, subscription: Subscription, callback: Callable[[Any], None]) -> None:
        """Serve ``subscription`` too, from the next round on."""
        with self._lock:
            self._subs = [*self._subs, (subscription, callback)]
            self._changed = True

    def remove(self, subscription: Subscription) -> None:
        """Serve ``subscription`` no more: when this returns, the loop holds none of its
        messages and will not touch it again (so it may be destroyed). Waits for the round
        in progress (at most ``wake_s`` and a batch)."""
        with self._lock:
            self._subs = [(s, c) for s, c in self._subs if s is not subscription]
            kept = [e for e in self._queue if e[0] is not subscription]
            self._queue.clear()
            self._queue.extend(kept)
            self._changed = True

    def _run(self) -> None:
        queue = self._queue
        handle = self._node.context.handle
        assert handle is not None, "the node's context is not initialised"
        wait_set = None
        try:
            while not self._stop.is_set():
                with self._lock:
                    subs = self._subs
                    if self._changed or wait_set is None:
                        if wait_set is not None:
                            wait_set.destroy_when_not_in_use()
                        with handle:
                            wait_set = _rclpy.WaitSet(max(1, len(subs)), 0, 0, 0, 0, 0, handle)
                        self._changed = False
                    if subs:
                        self._round(wait_set, subs, queue)
                if not subs:  # nothing to serve yet: wait for add() or close()
                    self._stop.wait(self._wake_s)
        finally:
            if wait_set is not None:
                wait_set.destroy_when_not_in_use()
            self.stopped.set()

    def _round(self, wait_set: Any, subs: list[tuple[Subscription, Callable[[Any], None]]],
               queue: deque[tuple[Subscription, Callable[[Any], None], Any]]) -> None:
        with ExitStack() as held:
            for sub, _ in subs:
                held.enter_context(sub.handle)
            if not queue:  # nothing in hand: wait for a message (or wake_s)
                wait_set.clear_entities()
                for sub, _ in subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.wait(self._poll_ns if self._holding else self._wake_ns)
            for sub, callback in subs:
                for _ in range(100 * self.queue_max):  # bounded: all that is there
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    queue.append((sub, callback, taken[0]))
        self.most_queued = max(self.most_queued, len(queue))
        while len(queue) > self.queue_max:
            queue.popleft()
            self.dropped += 1
        for _ in range(min(self._batch, len(queue))):
            _, callback, msg = queue.popleft()
            callback(msg)
        if self._after_round is not None:
            self._holding = self._after_round()

    def close(self, timeout: float = 10.0) -> None:
        """Stop after the messages in hand are handled up to ``batch`` (bounded: the wait
        wakes every ``wake_s``); what is still queued then is not handled."""
        self._stop.set()
        self._thread.join(timeout=timeout)


__all__ = ["TakeLoop"]
