"""The ``ocean_current`` node: vehicle poses in, ``TwistStamped`` currents out, point and batch
query services, the interpolation method (and the rest) as run-time parameters.

A thin adapter: every number comes from ``ocean_current_core``. Run it with
``ros2 run ocean_current current_node --ros-args --params-file config/ocean_current.yaml``
(or the ``current_node`` console script of a venv).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, replace

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

from ocean_current_core.apps.default_data import ensure_default_database
from ocean_current_core.errors import OceanCurrentError
from ocean_current_core.field import TIME_INTERPOLATIONS, TimeVaryingCurrent
from ocean_current_core.geodesy import GEODESY_MODELS, offset_to_geographic
from ocean_current_core.interpolation import METHODS
from ocean_current_core.store import CurrentDatabase
from ocean_current_core.times import epoch_seconds
from ocean_current_core.field import current_field
from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch

from .conversions import (FRAME_CONVENTIONS, batch_arrays, check_point, current_to_twist, fail,
                          fill_batch_response, fill_point_response, pose_to_offset)

NODE_NAME = "ocean_current"
RUNTIME = ("database", "time", "method", "time_interpolation", "follow_stamp",
           "origin_latitude", "origin_longitude", "geodesy", "frame_convention", "frame_id")


@dataclass(frozen=True)
class Settings:
    """The node's run-time parameters, validated together."""

    database: str
    time: str
    method: str
    time_interpolation: str
    follow_stamp: bool
    origin_latitude: float
    origin_longitude: float
    geodesy: str
    frame_convention: str
    frame_id: str


class Serving:
    """What the callbacks use: a database, the field at the chosen time, and the settings.
    Built whole from validated settings, then swapped in at once."""

    def __init__(self, settings: Settings, previous: Serving | None = None) -> None:
        s = settings
        for name, value, allowed in (("method", s.method, METHODS),
                                     ("time_interpolation", s.time_interpolation,
                                      TIME_INTERPOLATIONS),
                                     ("geodesy", s.geodesy, GEODESY_MODELS),
                                     ("frame_convention", s.frame_convention, FRAME_CONVENTIONS)):
            if value not in allowed:
                raise ValueError(f"{name} {value!r} is not one of {', '.join(allowed)}")
        if not s.frame_id:
            raise ValueError("frame_id must not be empty")
        if s.follow_stamp and s.time_interpolation != "linear":
            raise ValueError("follow_stamp needs time_interpolation 'linear' (the field's time "
                             "then advances with the poses' stamps)")
        path = s.database or ensure_default_database()
        if previous is not None and previous.db.path == path:
            self.db = previous.db
        else:
            self.db = CurrentDatabase(path)
        self.settings = replace(s, database=path)
        self.field = current_field(self.db, s.time or None, time_interpolation=s.time_interpolation)
        self.field.prepare(s.method)
        # follow_stamp: a pose's current is taken at `time` + (its stamp - the first stamp).
        self.varying = TimeVaryingCurrent(self.db, "linear") if s.follow_stamp else None
        self.start_epoch = epoch_seconds(self.field.time)
        self.first_stamp: float | None = None
        offset_to_geographic(s.origin_latitude, s.origin_longitude, 0.0, 0.0, s.geodesy)
        self._fields: dict[str, object] = {}

    def field_for(self, time: str):
        """The field of a service request's ``time`` ('' is the node's)."""
        if not time:
            return self.field
        found = self._fields.get(time)
        if found is None:
            found = current_field(self.db, time,
                                  time_interpolation=self.settings.time_interpolation)
            if len(self._fields) >= 16:
                self._fields.pop(next(iter(self._fields)))
            self._fields[time] = found
        return found


def _descriptor(text: str, *, read_only: bool = False, low=None, high=None,
                kind=ParameterType.PARAMETER_STRING) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only, type=kind)
    if low is not None:
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return d


class OceanCurrentNode(Node):
    """Subscribes ``PoseStamped`` offsets, publishes ``TwistStamped`` currents, serves queries."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        dbl = ParameterType.PARAMETER_DOUBLE
        self.declare_parameter("database", "", _descriptor(
            "SQLite current database; empty: the embedded default (synthetic CORA grid)"))
        self.declare_parameter("time", "", _descriptor(
            "snapshot time (ISO 8601, YYYY-MM-DD or YYYY-MM); empty: the first snapshot; with "
            "time_interpolation linear any instant between the first and last"))
        self.declare_parameter("method", "spline", _descriptor(
            "interpolation method: " + "|".join(METHODS)))
        self.declare_parameter("time_interpolation", "none", _descriptor(
            "none: one snapshot; linear: blend the two snapshots around `time`"))
        self.declare_parameter("follow_stamp", False, _descriptor(
            "with time_interpolation linear: take each pose's current at `time` plus the time "
            "since the first pose's stamp, so a long run moves through the months",
            kind=ParameterType.PARAMETER_BOOL))
        self.declare_parameter("origin_latitude", 30.0, _descriptor(
            "deployment point latitude, degrees north", low=-89.999, high=89.999, kind=dbl))
        self.declare_parameter("origin_longitude", 130.0, _descriptor(
            "deployment point longitude, degrees east", low=-180.0, high=360.0, kind=dbl))
        self.declare_parameter("geodesy", "spherical", _descriptor(
            "offset -> lat/lon: spherical (the paper's Eq. 3) or wgs84 (tangent plane)"))
        self.declare_parameter("frame_convention", "enu", _descriptor(
            "enu (x east, y north, z up) or ned (x north, y east, z down), for poses and currents"))
        self.declare_parameter("frame_id", "world", _descriptor(
            "header.frame_id of the published currents"))
        self.declare_parameter("pose_topic", "pose", _descriptor(
            "geometry_msgs/PoseStamped input (offset from the deployment point, m)",
            read_only=True))
        self.declare_parameter("current_topic", "current_velocity", _descriptor(
            "geometry_msgs/TwistStamped output (UUV Simulator / DAVE: remap to "
            "/hydrodynamics/current_velocity)", read_only=True))
        self._serving = Serving(self._settings_from({}))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.poses_received = 0
        self.currents_published = 0
        self.poses_outside = 0
        self.last_outside_reason = ""
        pose_topic = self.get_parameter("pose_topic").value
        current_topic = self.get_parameter("current_topic").value
        # Depth 100: a 1 kHz pose stream survives a scheduling hiccup without losing samples.
        self._pub = self.create_publisher(TwistStamped, current_topic, 100)
        self._status = self.create_publisher(String, "~/status", 10)
        self.create_subscription(PoseStamped, pose_topic, self._on_pose, 100)
        self.create_service(QueryCurrent, "query_current", self._on_query)
        self.create_service(QueryCurrentBatch, "query_current_batch", self._on_query_batch)
        self.create_timer(1.0, self._publish_status)
        s = self._serving.settings
        self.get_logger().info(
            f"serving {s.database} at {self._serving.field.time} with {s.method}; poses on "
            f"{self.resolve_topic_name(pose_topic)}, currents on "
            f"{self.resolve_topic_name(current_topic)}")

    # -- parameters ---------------------------------------------------------------------------
    def _settings_from(self, changes: dict) -> Settings:
        values = {n: self.get_parameter(n).value for n in RUNTIME}
        values.update(changes)
        return Settings(**values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in RUNTIME}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            serving = Serving(self._settings_from(changes), self._serving)
        except (OceanCurrentError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"parameter change {changes} rejected: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self._serving = serving  # one reference swap: the next message uses it whole
        self.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)

    # -- topics -------------------------------------------------------------------------------
    def _on_pose(self, msg: PoseStamped) -> None:
        self.poses_received += 1
        serving = self._serving
        s = serving.settings
        east, north, depth = pose_to_offset(msg.pose.position, s.frame_convention)
        try:
            lat, lon = offset_to_geographic(s.origin_latitude, s.origin_longitude, east, north,
                                            s.geodesy)
            if serving.varying is None:
                u, v = serving.field.velocity(lat, lon, depth, s.method)
            else:
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                if serving.first_stamp is None:
                    serving.first_stamp = stamp
                u, v = serving.varying.velocity(
                    lat, lon, depth, serving.start_epoch + stamp - serving.first_stamp, s.method)
        except OceanCurrentError as exc:
            self.poses_outside += 1
            self.last_outside_reason = str(exc)
            self.get_logger().warning(f"no current for the pose at east {east:.1f} m, north "
                                      f"{north:.1f} m, depth {depth:.1f} m: {exc}",
                                      throttle_duration_sec=5.0)
            return
        self._pub.publish(current_to_twist(u, v, s.frame_convention, msg.header.stamp,
                                           s.frame_id))
        self.currents_published += 1

    def _publish_status(self) -> None:
        self._status.publish(String(data=json.dumps(self.status())))

    def status(self) -> dict:
        return {"poses_received": self.poses_received,
                "currents_published": self.currents_published,
                "poses_outside": self.poses_outside,
                "last_outside_reason": self.last_outside_reason,
                "time": self._serving.field.time, "method": self._serving.settings.method}

    # -- services -----------------------------------------------------------------------------
    def _on_query(self, request, response):
        bad = check_point(request.latitude, request.longitude, request.depth)
        if bad:
            return fail(response, bad)
        serving = self._serving
        method = request.method or serving.settings.method
        try:
            field = serving.field_for(request.time)
            u, v = field.velocity(request.latitude, request.longitude, request.depth, method)
        except OceanCurrentError as exc:
            return fail(response, str(exc))
        return fill_point_response(response, u, v)

    def _on_query_batch(self, request, response):
        serving = self._serving
        method = request.method or serving.settings.method
        try:
            lat, lon, depth = batch_arrays(request)
            field = serving.field_for(request.time)
            u, v = field.velocity(lat, lon, depth, method)
        except (OceanCurrentError, ValueError) as exc:
            return fail(response, str(exc))
        return fill_batch_response(response, u, v)


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = OceanCurrentNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OceanCurrentError, ValueError) as exc:
        print(f"current_node: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            print(f"current_node: stopping: {json.dumps(node.status())}", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
