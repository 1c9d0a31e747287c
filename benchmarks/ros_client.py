"""What the ROS benchmarks share: a client node of their own beside the node's process, a clock,
a percentile."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections.abc import Iterator, Sequence

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


def now_ns() -> int:
    """The wall clock in nanoseconds (one clock for stamping and receiving)."""
    return time.time_ns()


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile of ``values`` (NaN for none)."""
    return float(np.percentile(np.asarray(values), q)) if len(values) else float("nan")


@contextlib.contextmanager
def client_node(name: str, domain: int, server: subprocess.Popen,
                stop_timeout_s: float) -> Iterator[Node]:
    """A client node of our own in a private context, spun on a thread, beside the node process
    ``server``; on leaving, the client is shut down and the server stopped by SIGINT (killed if
    it has not stopped in ``stop_timeout_s``)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=5)
        spin.join(timeout=10)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=stop_timeout_s)
        except subprocess.TimeoutExpired:
            server.kill()
