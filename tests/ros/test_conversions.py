"""Message conversions without rclpy.init(), and the core's independence from ROS."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point

from ocean_current_core.errors import InvalidQueryError
from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch
from ocean_current_ros.conversions import (batch_arrays, check_point, current_to_twist,
                                           fill_batch_response, pose_to_offset)


def test_enu_and_ned_poses():
    p = Point(x=10.0, y=20.0, z=-30.0)
    assert pose_to_offset(p, "enu") == (10.0, 20.0, 30.0)
    assert pose_to_offset(Point(x=20.0, y=10.0, z=30.0), "ned") == (10.0, 20.0, 30.0)


def test_twists():
    t = current_to_twist(0.3, -0.4, "enu", Time(sec=5, nanosec=7), "world")
    assert (t.twist.linear.x, t.twist.linear.y, t.twist.linear.z) == (0.3, -0.4, 0.0)
    assert t.header.stamp.sec == 5 and t.header.stamp.nanosec == 7 and t.header.frame_id == "world"
    t = current_to_twist(0.3, -0.4, "ned", Time(), "w")
    assert (t.twist.linear.x, t.twist.linear.y, t.twist.linear.z) == (-0.4, 0.3, 0.0)
    assert t.twist.angular.x == t.twist.angular.y == t.twist.angular.z == 0.0


def test_batch_helpers():
    req = QueryCurrentBatch.Request(latitude=[1.0, 2.0], longitude=[3.0], depth=[4.0, 5.0])
    with pytest.raises(InvalidQueryError, match=r"equal lengths \(got 2, 1, 2\)"):
        batch_arrays(req)
    resp = fill_batch_response(QueryCurrentBatch.Response(), np.array([0.1, np.nan]),
                               np.array([0.2, np.nan]))
    assert resp.success and list(resp.valid) == [True, False] and "1 of 2" in resp.message
    assert check_point(float("inf"), 0.0, 0.0) == "latitude is inf: not a finite number"
    assert check_point(1.0, 2.0, 3.0) == ""
    assert QueryCurrent.Request().method == ""


@pytest.mark.slow
def test_the_core_imports_no_ros():
    code = ("import sys, ocean_current_core, ocean_current_core.apps.cli, "
            "ocean_current_core.store, ocean_current_core.field, "
            "ocean_current_core.apps.validation, ocean_current_core.apps.timing, "
            "ocean_current_core.apps.bag\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', "
            "'geometry_msgs', 'std_msgs', 'ocean_current_msgs', 'builtin_interfaces')]\n"
            "print(bad); sys.exit(1 if bad else 0)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
