"""A pose stream across parameter changes loses no pose (issue 10): the node builds the new
serving state beside the old, answers poses with the old meanwhile, and swaps. Counts, not
timings: the stream is 200 Hz, a rate any loaded machine keeps (the 1 kHz figures belong to
`make soak`, issue 22), and every wait is for the state asserted, bounded."""

from __future__ import annotations

import json
import threading
import time

import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.srv import SetParameters
from ros_helpers import STARTUP, Client, Process, new_domain, parameter, script, warm_up
from std_msgs.msg import String
from test_ros_node import params_file

pytestmark = pytest.mark.slow  # every test here starts processes

RATE_HZ = 200
SECONDS = 6.0


def test_a_stream_across_method_and_time_changes_loses_no_pose(tmp_path, default_db_path):
    domain = new_domain()
    node = Process([script("current_node"), "--ros-args", "--params-file",
                    params_file(tmp_path, default_db_path, method="trilinear")], domain)
    client = Client(domain)
    try:
        n = client.node
        setp = n.create_client(SetParameters, "/ocean_current/set_parameters")
        assert setp.wait_for_service(timeout_sec=STARTUP), "the node did not come up"
        got, _ = client.collect(TwistStamped, "/current_velocity", depth=100000)
        status, _ = client.collect(String, "/ocean_current/status")
        pub = n.create_publisher(PoseStamped, "/pose", 1000)
        msg, warm = warm_up(client, pub, got, status)
        got.clear()
        results = []

        def change(**values):
            req = SetParameters.Request(parameters=[parameter(k, v) for k, v in values.items()])
            results.append(client.call(setp, req, timeout=30).results[0])

        changes = [(1.5, dict(method="spline")), (3.0, dict(time="2020-02")),
                   (4.5, dict(method="pchip"))]
        threads = []
        start = time.monotonic()
        sent = 0
        while sent < int(RATE_HZ * SECONDS):
            t = time.monotonic() - start
            while changes and t >= changes[0][0]:
                th = threading.Thread(target=change, kwargs=changes.pop(0)[1])
                th.start()
                threads.append(th)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + sent // 1000, \
                (sent % 1000) * 1_000_000
            msg.pose.position.x = 10.0 * (sent % 500)  # inside the data: 0..5 km east
            pub.publish(msg)
            sent += 1
            ahead = start + sent / RATE_HZ - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
        for th in threads:
            th.join(timeout=60)
        assert len(results) == 3 and all(r.successful for r in results), results
        done = client.wait_for(lambda: len(got) >= sent, timeout=120)
        assert done, f"{len(got)} currents for {sent} poses; node: {status[-1].data}"
        # The state asserted, waited for itself: a status published while the last change was
        # being built still says the method before it.
        def final() -> bool:
            st = json.loads(status[-1].data) if status else {}
            return st.get("currents_published", 0) >= warm + sent and \
                st.get("method") == "pchip"
        assert client.wait_for(final, timeout=60), status[-1].data
        st = json.loads(status[-1].data)
        assert st["poses_received"] == st["currents_published"] == warm + sent
        assert st["poses_outside"] == 0 and st["errors"] == 0
        assert len(got) == sent
        stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in got]
        assert stamps == sorted(stamps) and len(set(stamps)) == sent  # each once, in order
        assert st["method"] == "pchip" and st["time"].startswith("2020-02")
    finally:
        client.close()
        assert node.close() == 0, node.output
