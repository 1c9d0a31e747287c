"""Messages <-> core values, in one place, testable without ``rclpy.init()``.

Frames (REP-103/REP-105): ``enu`` x east, y north, z up (depth = -z); ``ned`` x north, y east,
z down (depth = z). A pose's position is the vehicle's offset in metres from the deployment
point; a current is published in the same convention.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from geometry_msgs.msg import TwistStamped, Vector3

from ocean_current_core.errors import InvalidQueryError

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point
    from ocean_current_msgs.srv import (QueryCurrent_Response, QueryCurrentBatch_Request,
                                        QueryCurrentBatch_Response)

    # Either service's response: both carry `success` and `message`.
    Response = TypeVar("Response", QueryCurrent_Response, QueryCurrentBatch_Response)

FRAME_CONVENTIONS = ("enu", "ned")


def pose_to_offset(position: Point, convention: str) -> tuple[float, float, float]:
    """(east, north, depth) in metres from a ``geometry_msgs/Point``."""
    if convention == "ned":
        return float(position.y), float(position.x), float(position.z)
    return float(position.x), float(position.y), -float(position.z)


def current_to_twist(u: float, v: float, convention: str, stamp: Time,
                     frame_id: str, w: float = 0.0) -> TwistStamped:
    """A ``TwistStamped`` of the current (u east, v north, w up; m/s): ENU x=u, y=v, z=w; NED
    x=v, y=u, z=-w (down); angular zero. The field's currents are horizontal (w = 0); a
    perturbation's up component gives w."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    if convention == "ned":
        msg.twist.linear.x, msg.twist.linear.y = float(v), float(u)
        msg.twist.linear.z = -float(w)
    else:
        msg.twist.linear.x, msg.twist.linear.y = float(u), float(v)
        msg.twist.linear.z = float(w)
    return msg


def current_to_vector3(u: float, v: float, w: float = 0.0) -> Vector3:
    """The current as ``geometry_msgs/Vector3``, ENU m/s (x = u east, y = v north, z = w up)
    whatever the node's ``frame_convention``: what UUV Simulator / Plankton's per-vehicle
    current input and gz-sim's ``/model/<ns>/ocean_current`` (through ros_gz_bridge) take,
    both in the world's ENU frame."""
    return Vector3(x=float(u), y=float(v), z=float(w))


def fill_point_response(response: QueryCurrent_Response, u: float, v: float
                        ) -> QueryCurrent_Response:
    """QueryCurrent response: velocity x east, y north, z up (0)."""
    response.success = True
    response.message = ""
    response.velocity.x, response.velocity.y, response.velocity.z = float(u), float(v), 0.0
    return response


def fail(response: Response, message: str) -> Response:
    response.success = False
    response.message = message
    return response


def batch_arrays(request: QueryCurrentBatch_Request) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch request's arrays; unequal lengths raise InvalidQueryError naming them."""
    lat = np.asarray(request.latitude, dtype=np.float64)
    lon = np.asarray(request.longitude, dtype=np.float64)
    depth = np.asarray(request.depth, dtype=np.float64)
    if not (lat.size == lon.size == depth.size):
        raise InvalidQueryError(f"latitude, longitude and depth must have equal lengths "
                         f"(got {lat.size}, {lon.size}, {depth.size})")
    return lat, lon, depth


def fill_batch_response(response: QueryCurrentBatch_Response, u: np.ndarray, v: np.ndarray
                        ) -> QueryCurrentBatch_Response:
    valid = np.isfinite(u) & np.isfinite(v)
    response.success = True
    bad = int((~valid).sum())
    response.message = f"{bad} of {valid.size} points not valid" if bad else ""
    response.east = u.astype(np.float64)
    response.north = v.astype(np.float64)
    response.valid = valid.tolist()
    return response


def check_point(lat: float, lon: float, depth: float) -> str:
    """Why a point request is bad ('' when it is fine)."""
    for name, x in (("latitude", lat), ("longitude", lon), ("depth", depth)):
        if not math.isfinite(x):
            return f"{name} is {x}: not a finite number"
    return ""
