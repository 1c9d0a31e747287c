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
waiting is taken and handled in order: 0.13 ms per message under the same load, so a backlog
drains instead of growing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription


class TakeLoop:
    """Takes the messages of ``subscription`` (of ``node``, which no executor spins) on a
    thread of its own and calls ``callback`` with each, in the order received. ``stopped`` is
    set when the loop has ended (``close``, or ``callback`` raised: the exception is re-raised
    in the thread, so it is printed). Wakes at least every ``wake_s`` seconds to see whether it
    is to stop."""

    def __init__(self, node: Node, subscription: Subscription,
                 callback: Callable[[Any], None], name: str = "take loop",
                 wake_s: float = 0.1) -> None:
        self._node = node
        self._sub = subscription
        self._callback = callback
        self._wake_ns = int(wake_s * 1e9)
        self._stop = threading.Event()
        self.stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sub, context = self._sub, self._node.context
        try:
            with context.handle:
                wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
            try:
                while not self._stop.is_set():
                    with sub.handle:
                        wait_set.clear_entities()
                        wait_set.add_subscription(sub.handle)
                        wait_set.wait(self._wake_ns)
                        while not self._stop.is_set():
                            taken = sub.handle.take_message(sub.msg_type, sub.raw)
                            if taken is None:
                                break
                            self._callback(taken[0])
            finally:
                wait_set.destroy_when_not_in_use()
        finally:
            self.stopped.set()

    def close(self, timeout: float = 10.0) -> None:
        """Stop after the message in hand (bounded: the wait wakes every ``wake_s``)."""
        self._stop.set()
        self._thread.join(timeout=timeout)


__all__ = ["TakeLoop"]
