"""Real rclpy processes for the tests: a node started by its console script, and a client in the
test process with a private Context, an executor spinning in a thread, bounded waits."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

TIMEOUT = 20.0
STARTUP = 120.0  # a node process coming up, on a loaded machine
_domains = itertools.count()


def new_domain() -> int:
    """A ROS domain of this test's own (the range 110..199 is left to the tests). Under
    pytest-xdist each worker takes a slice of the range of its own, so that two tests running
    at once on two workers never share a domain."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # "gw0", "gw1", ... under xdist
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if worker.startswith("gw") and 1 < count <= 90:
        width = 90 // count
        return 110 + int(worker[2:]) * width + (os.getpid() * 7 + next(_domains)) % width
    return 110 + (os.getpid() * 7 + next(_domains)) % 90


def ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never beyond this machine
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONFAULTHANDLER"] = "1"  # a crash of a node process shows every thread's stack
    return env


def script(name: str) -> str:
    return os.path.join(os.path.dirname(sys.executable), name)


class Process:
    """A console script in its own process; stopped with SIGINT (then killed) at close. Its
    output goes to a file, read at close: a pipe that nobody reads until then fills (64 KB)
    and blocks the process in its next log line (the node fuzz found it: a 40 s stall)."""

    def __init__(self, args: list[str], domain: int, cwd: str | None = None,
                 sigint_ignored: bool = False) -> None:
        import tempfile
        self._log = tempfile.TemporaryFile(mode="w+")
        # ``sigint_ignored``: start it as a script's background job starts, with SIGINT ignored
        # (bash's `trap '' INT` is kept across exec; no preexec_fn, unsafe in a threaded test).
        if sigint_ignored:
            args = ["bash", "-c", "trap '' INT; exec \"$@\"", "sigint-ignored", *args]
        self.proc = subprocess.Popen(args, env=ros_env(domain), cwd=cwd,
                                     stdout=self._log, stderr=subprocess.STDOUT, text=True)
        self.output = ""

    def close(self, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout)
        self._log.seek(0)
        self.output = self._log.read()
        self._log.close()
        return self.proc.returncode


class Client:
    """A test-side node in a private context, its executor spinning in a thread."""

    def __init__(self, domain: int, name: str = "test_client", context: Context | None = None,
                 executor=None) -> None:
        self.own_context = context is None
        self.context = context or Context()
        if self.own_context:
            rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = executor or SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def call(self, client, request, timeout: float = TIMEOUT):
        assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not there"
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(timeout), f"{client.srv_name}: no answer in {timeout} s"
        return future.result()

    def collect(self, msg_type, topic: str, depth: int = 100):
        """Subscribe and collect messages into a list; returns (list, event set on each)."""
        got: list = []
        event = threading.Event()

        def on_msg(msg):
            got.append(msg)
            event.set()
        self.node.create_subscription(msg_type, topic, on_msg, depth)
        return got, event

    def wait_for(self, predicate, timeout: float = TIMEOUT, step: float = 0.02) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(step)
        return predicate()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=10.0)
        assert not self.thread.is_alive(), "the executor thread did not stop"
        self.node.destroy_node()
        if self.own_context:
            rclpy.shutdown(context=self.context)


def parameter(name: str, value):
    """An rcl_interfaces Parameter of a Python value."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    if isinstance(value, bool):
        pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    elif isinstance(value, float):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    elif isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    elif isinstance(value, list):  # a list of strings (an empty one too)
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return Parameter(name=name, value=pv)


def warm_up(client: Client, pub, got: list, status: list):
    """Publish a pose 20 m down until a current comes back (the graph shows a subscription
    before the publisher has matched it), then wait until the node's own count says every
    warm-up answer has arrived. Returns (the pose message, the warm-up count)."""
    import json

    from geometry_msgs.msg import PoseStamped
    # Bounded generously: on a loaded 2-core machine a node process takes 30 s and more to
    # come up, and a short wait is a flaky test, not a finding.
    assert client.wait_for(lambda: pub.get_subscription_count() > 0, timeout=STARTUP)
    msg = PoseStamped()
    msg.pose.position.z = -20.0
    msg.pose.orientation.w = 1.0
    end = time.monotonic() + STARTUP
    while not got and time.monotonic() < end:
        pub.publish(msg)
        time.sleep(0.05)
    assert got, "no current came back during the warm-up"
    assert client.wait_for(lambda: status and json.loads(status[-1].data)[
        "currents_published"] == len(got) == json.loads(status[-1].data)["poses_received"],
        timeout=STARTUP)
    return msg, len(got)
