"""The ``ocean_current`` node: vehicle poses in, ``TwistStamped`` currents out, point and batch
query services, the interpolation method (and the rest) as run-time parameters.

A thin adapter: every number comes from ``ocean_current_core``. Run it with
``ros2 run ocean_current current_node --ros-args --params-file config/ocean_current.yaml``
(or the ``current_node`` console script of a venv).

Threads: two, each of its own. The node ``ocean_current`` holds the parameters (and their
services), the query services and the status timer, spun by a single-threaded executor; the
poses in and the currents out are on a small node of its own, ``ocean_current_stream``, in the
same process and namespace (a global remap such as ``-r pose:=/vehicle/pose`` applies to both),
whose pose subscriptions (one per vehicle: ``vehicles``, see ``fleet.py``; or the single pair)
are served by one :class:`~ocean_current_ros.stream.TakeLoop` (no
executor: one wait set reused, every waiting pose taken at each wake-up; an executor's
dispatch cost grew with the backlog, and a 1 kHz stream behind by a few seconds never caught up
again, issue 24: see ``stream.py``). So a
parameter change, which builds the new serving state (the method's precompute: 0.1-0.5 s) and
returns only when it is built and validated, never stops the poses being answered with the old
state meanwhile; the swap is one reference assignment. Poses are answered one at a time, in
order. (rclpy's MultiThreadedExecutor with callback groups would do the same in one node, but
it dispatched only about 180 callbacks a second here: a 1 kHz stream lost four poses in five.)
The poses are taken off DDS at once (its history of the subscription: 1000) into the take
loop's queue, which keeps the last 10 000 (10 s at 1 kHz; bounded memory, a few MB, if the
node stalls; older ones dropped and counted as ``poses_dropped`` in ``~/status``).
"""

from __future__ import annotations

import array
import json
import os
import signal
import sys
from types import FrameType
from typing import Any, NoReturn

import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.clock import JumpThreshold, ROSClock, TimeJump
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
from std_msgs.msg import String

from ocean_current_core.errors import (ConfigError, GeodesyError, InvalidQueryError,
                                       OceanCurrentError, OutOfDomainError, TimeSelectionError)
from ocean_current_core.archive.concurrency import DEFAULT_CONCURRENCY, MAX_CONCURRENCY
from ocean_current_core.geodesy import offset_to_geographic
from ocean_current_core.interpolation import METHODS, parse_method
from ocean_current_core.perturbation import PARAMETERS as NOISE, PerturbationSettings
from ocean_current_msgs.srv import (QueryCurrent, QueryCurrent_Request, QueryCurrent_Response,
                                    QueryCurrentBatch, QueryCurrentBatch_Request,
                                    QueryCurrentBatch_Response)

from .conversions import (batch_arrays, check_point, fail, fill_batch_response,
                          fill_point_response, pose_to_offset)
from .diagnostics import diagnostic_array
from .fleet import Vehicle, VehicleTopics, check_names, vehicle_topics
from .serving import RUNTIME, Serving, Settings, build, follow_database, sources_status
from .stream import TakeLoop

NODE_NAME = "ocean_current"
STREAM_NODE_NAME = "ocean_current_stream"
POSE_QUEUE = 10000      # poses taken off DDS and waiting to be answered, at most
POSE_DDS_DEPTH = 1000   # DDS's own histories of the stream (kept short: see stream.py)
# A pose for which no current is known: outside the data (in space or time), or not a point.
OUTSIDE = (OutOfDomainError, InvalidQueryError, GeodesyError, TimeSelectionError)


def _descriptor(text: str, *, read_only: bool = False, low: float | None = None,
                high: float | None = None,
                kind: int = ParameterType.PARAMETER_STRING) -> ParameterDescriptor:
    """The parameter's descriptor: its type, its range (``floating_point_range`` or
    ``integer_range``, as ``ros2 param describe`` and rqt show them) and the type and range in
    words. Every value is checked by :func:`parameter_value` before rclpy sees it (at start-up
    before it is declared, at run time in :meth:`OceanCurrentNode.set_parameters_atomically`),
    so rclpy's own checks (which refuse an integer for a double and, at start-up, die with a
    traceback) never refuse one of ours. ``database`` (a string or a list) is dynamically
    typed."""
    words = _TYPE_WORDS.get(kind, "")
    if low is not None:
        words += f" in {low}..{high}"
    d = ParameterDescriptor(description=text, read_only=read_only,
                            additional_constraints=words)
    if kind in (ParameterType.PARAMETER_STRING_ARRAY, _TRIPLE):  # a string or a list of
        d.dynamic_typing = True                                      # them; a number or three
    else:
        d.type = ParameterType.PARAMETER_STRING_ARRAY if kind == _NAMES else kind
    if low is not None and high is not None and kind == ParameterType.PARAMETER_DOUBLE:
        d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                     to_value=float(high), step=0.0)]
    elif low is not None and high is not None and kind == ParameterType.PARAMETER_INTEGER:
        d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
    return d


_NAMES = 1000  # the kind of ``vehicles``: a STRING_ARRAY of names, never a string
_TRIPLE = 1001  # the noise_* parameters: one number for east, north and up, or three


# What each parameter type must hold (Python types), and how it is named in a message.
_TYPES: dict[int, tuple[type, ...]] = {
    ParameterType.PARAMETER_STRING: (str,), ParameterType.PARAMETER_DOUBLE: (float,),
    ParameterType.PARAMETER_INTEGER: (int,), ParameterType.PARAMETER_BOOL: (bool,),
    # the database: one store (a string) or several (a list; its items checked by Settings)
    ParameterType.PARAMETER_STRING_ARRAY: (str, list, tuple), _NAMES: (list, tuple),
    _TRIPLE: (int, float, list, tuple, array.array)}
_TYPE_WORDS = {ParameterType.PARAMETER_STRING: "a string",
               ParameterType.PARAMETER_DOUBLE: "a number (double)",
               ParameterType.PARAMETER_INTEGER: "an integer",
               ParameterType.PARAMETER_BOOL: "true or false",
               ParameterType.PARAMETER_STRING_ARRAY: "a string or a list of strings",
               _NAMES: "a list of names",
               _TRIPLE: "a number or a list of three numbers (east, north, up)"}


def _what(value: object) -> str:
    for t, words in ((bool, "true or false"), (int, "an integer"), (float, "a double"),
                     (str, "a string")):
        if isinstance(value, t):
            return words
    return f"a {type(value).__name__}"


def parameter_value(name: str, value: object) -> object:
    """``value`` as the node takes it for its parameter ``name``, or ConfigError naming the
    parameter, the value and what it must be: an integer given for a double (as YAML files and
    ``-p x:=67`` give it) is taken as the number; another type, or a value outside the
    parameter's range, is refused. The one check of a parameter's type and range, for the
    values given at start-up (``--ros-args -p``, ``--params-file``) and at run time."""
    spec = _SPECS.get(name)
    if spec is None:  # not one of ours (rclpy's own, e.g. use_sim_time)
        return value
    kind, low, high = spec
    if kind == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and \
            not isinstance(value, bool):
        value = float(value)
    types = _TYPES.get(kind)
    if types is not None and (not isinstance(value, types) or
                              (isinstance(value, bool) and bool not in types)):
        raise ConfigError(f"parameter {name}: {value!r} is {_what(value)}; it must be "
                          f"{_TYPE_WORDS[kind]}")
    if low is not None and not low <= value <= high:  # type: ignore[operator]
        raise ConfigError(f"parameter {name}: {value!r} is not in {low}..{high}")
    if kind == _NAMES:
        check_names(value)
    if kind == _TRIPLE:  # the numbers as floats (their ranges: PerturbationSettings.check)
        items = list(value) if isinstance(value, (list, tuple, array.array)) else [value]
        if isinstance(value, bool) or any(isinstance(x, bool) or
                                          not isinstance(x, (int, float)) for x in items):
            raise ConfigError(f"parameter {name}: {value!r} is {_what(value)}; it must be "
                              f"{_TYPE_WORDS[kind]}")
        floats = [float(x) for x in items if isinstance(x, (int, float))]
        return floats if isinstance(value, (list, tuple, array.array)) else floats[0]
    return value


def pose_qos(depth: int = POSE_QUEUE) -> QoSProfile:
    """The stream's QoS (see the module docstring): reliable, the last ``depth`` kept."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


_DBL, _INT = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER
# The node's parameters: (name, default, description, descriptor options).
PARAMETERS: tuple[tuple[str, object, str, dict[str, Any]], ...] = (
    # A string (one store) or a string array (several, in priority order): rclpy takes both
    # only with dynamic typing; anything else is refused by Settings.check.
    ("database", "", "current store: an SQLite file, a Zarr archive or its URL; or a list "
     "of them in priority order (the first with valid data at a point answers); empty: the "
     "embedded default (synthetic CORA grid)", {"kind": ParameterType.PARAMETER_STRING_ARRAY}),
    ("time", "", "snapshot time (ISO 8601, YYYY-MM-DD or YYYY-MM); empty: the first "
     "snapshot; with time_interpolation linear any instant between the first and last",
     {}),
    ("method", "spline", "interpolation method: " + "|".join(METHODS), {}),
    ("time_interpolation", "none", "none: one snapshot; linear: blend the two "
     "snapshots around `time`", {}),
    ("follow_stamp", False, "with time_interpolation linear: take each pose's current at "
     "`time` plus the time since the first pose's stamp, so a long run moves through "
     "the months", {"kind": ParameterType.PARAMETER_BOOL}),
    ("origin_latitude", 30.0, "deployment point latitude, degrees north",
     {"low": -89.999, "high": 89.999, "kind": _DBL}),
    ("origin_longitude", 130.0, "deployment point longitude, degrees east",
     {"low": -180.0, "high": 360.0, "kind": _DBL}),
    ("geodesy", "spherical", "offset -> lat/lon: spherical (the paper's Eq. 3) or wgs84 "
     "(tangent plane)", {}),
    ("frame_convention", "enu", "enu (x east, y north, z up) or ned (x north, y east, "
     "z down), for poses and currents", {}),
    ("frame_id", "world", "header.frame_id of the published currents", {}),
    ("cache_mb", 512, "memory budget (MB) for decoded snapshots and the methods' "
     "tables together, least recently used evicted", {"low": 16, "high": 1 << 20,
                                                       "kind": _INT}),
    ("tile_wait_s", 0.25, "on an archive: how long a pose waits for its tile to be "
     "read before it is skipped (and counted)", {"low": 0.0, "high": 10.0,
                                                 "kind": _DBL}),
    ("prefetch_lead_m", 5000.0, "on an archive: how far ahead along the vehicle's "
     "direction of travel tiles are read before they are needed", {
         "low": 0.0, "high": 1e6, "kind": _DBL}),
    ("read_concurrency", DEFAULT_CONCURRENCY, "on a Zarr archive: chunk requests in flight "
     "at once (a remote store's tiles are read that many requests at a time; changing it "
     "reopens the store)", {"low": 1, "high": MAX_CONCURRENCY, "kind": _INT}),
    ("pose_topic", "pose", "geometry_msgs/PoseStamped input (offset from the "
     "deployment point, m)", {"read_only": True}),
    ("current_topic", "current_velocity", "geometry_msgs/TwistStamped output (UUV "
     "Simulator / DAVE: remap to /hydrodynamics/current_velocity)", {"read_only": True}),
    ("vehicles", [], "vehicle names (namespaces): each N subscribes N/<pose_topic> and "
     "publishes N/<current_topic>, from one field, cache and budget; settable at run time; "
     "empty: the single <pose_topic> -> <current_topic> pair", {"kind": _NAMES}),
    ("perturbation", "none", "noise added to every vehicle's published current, advanced by "
     "the poses' stamps: none, gauss_markov (UUV Simulator's and DAVE's) or ou "
     "(Ornstein-Uhlenbeck); the services answer the field without it", {}),
    ("noise_seed", 0, "with each vehicle's name, the seed of its noise stream",
     {"kind": _INT, "low": 0, "high": 2 ** 32 - 1}),
    ("noise_amp", 0.0, "gauss_markov: the noise amplitude, m/s, >= 0 (one value or three: "
     "east, north, up)", {"kind": _TRIPLE}),
    ("noise_mu", 0.1, "the rate, 1/s: gauss_markov 0..1 (UUV's), ou > 0 (one value or three)",
     {"kind": _TRIPLE}),
    ("noise_min", -1.0, "gauss_markov: the lower limit, m/s, <= 0 (one value or three)",
     {"kind": _TRIPLE}),
    ("noise_max", 1.0, "gauss_markov: the upper limit, m/s, >= 0 and > noise_min (one value "
     "or three)", {"kind": _TRIPLE}),
    ("noise_sigma", 0.0, "ou: the stationary standard deviation, m/s, >= 0 (one value or "
     "three)", {"kind": _TRIPLE}),
    ("vector3_topic", "", "also publish the current as geometry_msgs/Vector3 (ENU m/s, "
     "whatever frame_convention) on N/<vector3_topic> per vehicle (or <vector3_topic> with no "
     "vehicles): UUV Simulator / Plankton's input, gz-sim's through ros_gz_bridge; empty: off",
     {"read_only": True}),
)

# The perturbation's parameters: read together into one PerturbationSettings.
NOISE_NAMES = ("perturbation", "noise_seed", *NOISE.values())

# name -> (type, low, high), from the table above.
_SPECS = {name: (extra.get("kind", ParameterType.PARAMETER_STRING), extra.get("low"),
                 extra.get("high")) for name, _, _, extra in PARAMETERS}


class PoseStream(Node):
    """The poses in and the currents out (each vehicle's subscription and publishers, made by
    :class:`~ocean_current_ros.fleet.Vehicle`), answered with the owner's serving state."""

    def __init__(self, owner: OceanCurrentNode, **kwargs: Any) -> None:
        # No executor spins this node (its subscription is taken by a TakeLoop), so it offers
        # no service: neither parameters nor the type description.
        super().__init__(STREAM_NODE_NAME, start_parameter_services=False,
                         parameter_overrides=[Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM,
                                                        value=False)], **kwargs)
        self.owner = owner


class OceanCurrentNode(Node):
    """Subscribes ``PoseStamped`` offsets, publishes ``TwistStamped`` currents, serves queries.
    Keyword arguments go to ``rclpy.node.Node`` (``context=`` for a private context); the
    pose stream is ``self.stream``, a node of its own (see the module docstring): spin both,
    e.g. with :func:`spin` or :class:`Runner`. It is longer than 200 lines: the parameters' start-up
    and run-time checks, the services and the status stay in the node, each a few lines."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._declare()
        self._noise = self._noise_from({})  # a bad combination: ConfigError, exit 2
        self._serving = Serving(self._settings_from({}))
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.poses_received = 0
        self.currents_published = 0
        self.poses_outside = 0
        self.errors = 0
        self.poses_tile_not_ready = 0
        self.pose_loop: TakeLoop | None = None  # set by Runner: the poses' queue and drops
        self.last_outside_reason = ""
        self.last_error = ""
        self.reloads = 0           # databases switched to after they changed under the node
        self.database_fault = ""   # why the database cannot be read now ("" when it can)
        self.poses_unstamped = 0   # stamp 0 under use_sim_time: refused
        self.clock_resets = 0      # the (simulated) clock jumped backwards
        self._status = self.create_publisher(String, "~/status", 10)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._last_status: dict | None = None  # the status of the previous /diagnostics
        # Requests wait while a parameter change is built (seconds on a loaded machine): kept
        # 1000 deep, not rclpy's 10, so that a client calling twice a second loses none.
        calls = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                           reliability=ReliabilityPolicy.RELIABLE)
        self.create_service(QueryCurrent, "query_current", self._on_query, qos_profile=calls)
        self.create_service(QueryCurrentBatch, "query_current_batch", self._on_query_batch,
                            qos_profile=calls)
        # On the node's clock: with use_sim_time, simulated time (the status waits for /clock).
        self.create_timer(1.0, self._publish_status)
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False), post_callback=self._on_clock_jump)
        extra = {k: v for k, v in kwargs.items() if k in ("context", "namespace")}
        self.stream = PoseStream(self, **extra)
        self.vehicles: dict[str, Vehicle] = {}  # by name ("": the single pair)
        self._set_vehicles(self._topics(self.get_parameter("vehicles").value))
        s = self._serving.settings
        self._say_steady(self._serving)
        pairs = ", ".join(f"{self.stream.resolve_topic_name(v.topics.pose)} -> "
                          f"{self.stream.resolve_topic_name(v.topics.current)}"
                          for v in self.vehicles.values())
        self.get_logger().info(
            f"serving {s.database} at {self._serving.field.time} with {s.method}; poses -> "
            f"currents: {pairs}")
        if self._sim_time():
            self.get_logger().info("use_sim_time: the node's clock is /clock's; until its first "
                                   "message ~/status and /diagnostics wait, and poses are "
                                   "answered by their own stamps (a stamp of 0 is refused)")

    def _declare(self) -> None:
        """Declare the parameters with the values given at start-up (``--ros-args -p``,
        ``--params-file``, ``parameter_overrides=``), each checked by
        :func:`parameter_value`: a bad one raises ConfigError (one line, exit 2)."""
        given = self._parameter_overrides  # rclpy's: what the command line and files give
        for name, default, text, extra in PARAMETERS:
            value = given[name].value if name in given else default
            if extra.get("kind") == _NAMES and value is None:  # `-p vehicles:=[]`: NOT_SET
                value = []
            value = parameter_value(name, value)
            if extra.get("kind") == _NAMES:  # an empty list would be taken as a BYTE_ARRAY
                self.declare_parameter(name, Parameter.Type.STRING_ARRAY,
                                       _descriptor(text, **extra), ignore_override=True)
                assert isinstance(value, list)
                self.set_parameters([Parameter(name, Parameter.Type.STRING_ARRAY, value)])
                continue
            self.declare_parameter(name, value, _descriptor(text, **extra),
                                   ignore_override=True)

    def set_parameters_atomically(self, parameter_list: list[Parameter]
                                  ) -> SetParametersResult:
        """rclpy's, after :func:`parameter_value` checked each of ours (an integer for a double
        taken as the number): a bad value is refused with our reason before rclpy's typed
        descriptors would refuse it with theirs. The parameter services call this."""
        parameter_list = self._coerce_parameters(list(parameter_list))
        for p in parameter_list:
            try:
                parameter_value(p.name, p.value)
            except ConfigError as exc:
                self.get_logger().warning(f"parameter change rejected: {exc}")
                return SetParametersResult(successful=False, reason=str(exc))
        return super().set_parameters_atomically(parameter_list)

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        """Each parameter as :meth:`set_parameters_atomically` sets it, one at a time."""
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    @staticmethod
    def _coerce_parameters(params: list[Parameter]) -> list[Parameter]:
        """Before a change is checked: an integer given for a double taken as the number."""
        out = []
        for p in params:
            kind = _SPECS.get(p.name, (None,))[0]
            if kind == ParameterType.PARAMETER_DOUBLE and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif kind == _NAMES and p.type_ in (Parameter.Type.BYTE_ARRAY,
                                                Parameter.Type.NOT_SET) and not p.value:
                p = Parameter(p.name, Parameter.Type.STRING_ARRAY, [])  # an empty list
            out.append(p)
        return out

    # -- parameters ---------------------------------------------------------------------------
    def _settings_from(self, changes: dict) -> Settings:
        values = {n: self.get_parameter(n).value for n in RUNTIME}
        values.update(changes)
        return Settings(**values)

    def _noise_from(self, changes: dict) -> PerturbationSettings:
        """The perturbation the parameters say, with ``changes`` over them (ConfigError names
        what is wrong: a value, its parameter and its range)."""
        values = {n: self.get_parameter(n).value for n in NOISE_NAMES}
        values.update({n: parameter_value(n, v) for n, v in changes.items() if n in values})
        return PerturbationSettings.from_values(
            values["perturbation"], values["noise_seed"],
            **{key: values[name] for key, name in NOISE.items()})

    def _set_noise(self, noise: PerturbationSettings) -> None:
        """Every vehicle perturbed by ``noise`` from its next pose (each process anew)."""
        self._noise = noise
        for vehicle in self.vehicles.values():
            vehicle.perturb(noise)
        self.get_logger().info(f"perturbation: {noise.describe()}")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        try:
            for p in params:
                parameter_value(p.name, p.value)
            noise = self._noise_from({p.name: p.value for p in params}) \
                if any(p.name in NOISE_NAMES for p in params) else None
        except ConfigError as exc:
            self.get_logger().warning(f"parameter change rejected: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        fleet = None
        for p in params:
            if p.name == "vehicles":
                try:
                    fleet = self._topics(p.value)
                except ConfigError as exc:
                    self.get_logger().warning(f"parameter change rejected: {exc}")
                    return SetParametersResult(successful=False, reason=str(exc))
        changes = {p.name: p.value for p in params if p.name in RUNTIME}
        if not changes:
            if fleet is not None:
                self._set_vehicles(fleet)
            if noise is not None:
                self._set_noise(noise)
            return SetParametersResult(successful=True)
        old = self._serving
        serving, why, ours = build(self._settings_from(changes), old)
        if serving is None:
            if ours:  # two call sites: rclpy's logger keeps one severity per call site
                self.get_logger().error(f"parameter change {changes} failed: {why}")
            else:
                self.get_logger().warning(f"parameter change {changes} rejected: {why}")
            return SetParametersResult(successful=False, reason=why)
        self._serving = serving  # one reference swap: the next message uses it whole
        old.retire(serving)
        if fleet is not None:
            self._set_vehicles(fleet)
        if noise is not None:
            self._set_noise(noise)
        self._say_steady(serving)
        self.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)

    def _say_steady(self, serving: Serving) -> None:
        if serving.varying is not None and serving.varying.steady:
            self.get_logger().info(f"{serving.db.path} has one snapshot: follow_stamp holds it "
                                   "as a steady field at every stamp")

    # -- vehicles -----------------------------------------------------------------------------
    def _topics(self, names: object) -> list[VehicleTopics]:
        """The topics of the fleet ``names`` (checked: ConfigError says what is wrong)."""
        return vehicle_topics(check_names(names), self.get_parameter("pose_topic").value,
                              self.get_parameter("current_topic").value,
                              self.get_parameter("vector3_topic").value,
                              self.stream.get_name(), self.stream.get_namespace())

    def _set_vehicles(self, fleet: list[VehicleTopics]) -> None:
        """Serve the vehicles of ``fleet``: the new ones added to the take loop, the ones no
        longer named removed from it (and destroyed); the others untouched, so their poses
        go on being answered. A vehicle whose topics changed is replaced."""
        wanted = {t.name: t for t in fleet}
        for name in [n for n, v in self.vehicles.items() if wanted.get(n) != v.topics]:
            vehicle = self.vehicles.pop(name)
            if self.pose_loop is not None:
                self.pose_loop.remove(vehicle.sub)  # the loop lets go of it first
            vehicle.destroy(self.stream)
            self._serving.tracks.pop(name, None)
            if name:
                self.get_logger().info(f"vehicle {name!r} removed")
        for name, topics in wanted.items():
            if name in self.vehicles:
                continue
            # Kept 1000 deep, not 10 000: a reliable writer's publish slows with the
            # unacknowledged samples it holds (a client that stops reading made single
            # publishes block 2.4 s at 10 000, 0.14 s at 1000, with the GIL held; issue 24).
            vehicle = Vehicle(self.stream, topics, self._on_vehicle_pose,
                              pose_qos(POSE_DDS_DEPTH), self._noise)
            self.vehicles[name] = vehicle
            if self.pose_loop is not None:
                self.pose_loop.add(vehicle.sub, vehicle.on_pose)
            if name:
                self.get_logger().info(f"vehicle {name!r}: poses on {topics.full['pose']}, "
                                       f"currents on {topics.full['current']}")

    def attach(self, loop: TakeLoop) -> None:
        """Serve every vehicle's poses by ``loop`` (the Runner's), and those added later."""
        self.pose_loop = loop
        for vehicle in self.vehicles.values():
            loop.add(vehicle.sub, vehicle.on_pose)

    # -- simulated time -----------------------------------------------------------------------
    def _sim_time(self) -> bool:
        """Whether the node's clock is /clock's (use_sim_time true)."""
        clock = self.get_clock()
        return isinstance(clock, ROSClock) and clock.ros_time_is_active

    def _on_clock_jump(self, jump: TimeJump) -> None:
        """The clock jumped backwards (with use_sim_time: the simulation was reset or a bag
        replayed from earlier): every vehicle's track starts again, and the time served
        under follow_stamp is taken again from the stamps (simulated seconds)."""
        if jump.delta.nanoseconds >= 0:
            return
        self.clock_resets += 1
        for vehicle in list(self.vehicles.values()):
            vehicle.reset()
        self._serving.tracks.clear()
        self.get_logger().info(f"the clock went back {-jump.delta.nanoseconds / 1e9:.3f} s: "
                               "the vehicles' tracks start again from the next pose")

    # -- topics -------------------------------------------------------------------------------
    def _on_vehicle_pose(self, vehicle: Vehicle, msg: PoseStamped) -> None:
        self.poses_received += 1
        vehicle.counts.poses_received += 1
        if vehicle.parked:  # behind its own poses waiting for a tile: answered in order
            self._park(vehicle, msg)
        elif not self._serve(vehicle, msg, may_wait=True):
            self._park(vehicle, msg)

    # A pose whose tile is not loaded yet waits for it (at most tile_wait_s) parked with its
    # vehicle, not on the take loop's thread: the other vehicles' poses are answered
    # meanwhile (one vehicle entering a new tile held up the whole fleet), and the vehicle's
    # own later poses wait behind it, so each vehicle's currents stay in the order of its
    # poses. The take loop calls revisit_parked after every round, every 2 ms while any wait.
    def _serve(self, vehicle: Vehicle, msg: PoseStamped, may_wait: bool) -> bool:
        serving = self._serving.acquire()
        try:
            return self._answer_pose(serving, vehicle, msg, may_wait)
        finally:
            serving.release()

    def _park(self, vehicle: Vehicle, msg: PoseStamped) -> None:
        wait = self._serving.settings.tile_wait_s
        vehicle.parked.append((msg, time.monotonic() + wait))
        if len(vehicle.parked) > POSE_QUEUE:  # bounded as the take loop's own queue is
            vehicle.parked.popleft()
            self._not_ready(vehicle, "?")

    def revisit_parked(self) -> bool:
        """Answer the parked poses whose tiles are now loaded, and count those whose wait is
        over as not ready; in each vehicle's order. Whether any still wait."""
        waiting = False
        for vehicle in list(self.vehicles.values()):
            parked = vehicle.parked
            while parked:
                msg, deadline = parked[0]
                if not self._serve(vehicle, msg, may_wait=time.monotonic() < deadline):
                    break
                parked.popleft()
            waiting = waiting or bool(parked)
        return waiting

    def _answer_pose(self, serving: Serving, vehicle: Vehicle, msg: PoseStamped,
                     may_wait: bool = False) -> bool:
        """Answer one pose (publish its current, or count why not): True; False when its
        tile is not loaded and ``may_wait`` (nothing done: the caller parks it)."""
        s = serving.settings
        east, north, depth = pose_to_offset(msg.pose.position, s.frame_convention)
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        sim = self._sim_time()
        if sim and stamp == 0.0:
            self.poses_unstamped += 1
            vehicle.counts.poses_unstamped += 1
            self.get_logger().warning(
                f"pose on {vehicle.topics.full['pose']} stamped 0 under use_sim_time: not "
                "answered; stamp the poses with the simulation's time (the publisher's clock "
                "has not started, or it leaves header.stamp unset)", throttle_duration_sec=5.0)
            return True
        try:
            lat, lon = offset_to_geographic(s.origin_latitude, s.origin_longitude, east, north,
                                            s.geodesy)
            epoch = None
            varying = serving.varying  # follow_stamp: the field at each pose's stamp
            if varying is not None and sim:  # `time` is the simulation's t = 0
                epoch = serving.start_epoch + stamp
            elif varying is not None:
                if serving.first_stamp is None:
                    serving.first_stamp = stamp
                epoch = serving.start_epoch + stamp - serving.first_stamp
            if serving.prefetch is not None:
                tile = serving.tile_ready(lat, lon, east, north, stamp, epoch, vehicle.name)
                if tile is not None:
                    if may_wait and s.tile_wait_s > 0:
                        return False
                    self._not_ready(vehicle, tile)
                    return True
            if varying is None or epoch is None:  # (epoch is set exactly when varying is)
                u, v = serving.field.velocity(lat, lon, depth, serving.method)
            else:
                u, v = varying.velocity(lat, lon, depth, epoch, serving.method)
        except OUTSIDE as exc:
            self.poses_outside += 1
            vehicle.counts.poses_outside += 1
            self.last_outside_reason = str(exc)
            self.get_logger().warning(f"no current for the pose at east {east:.1f} m, north "
                                      f"{north:.1f} m, depth {depth:.1f} m: {exc}",
                                      throttle_duration_sec=5.0)
            return True
        except OceanCurrentError as exc:  # the data cannot be read: never an invented value
            self.errors += 1
            vehicle.counts.errors += 1
            self.last_error = str(exc)
            self.get_logger().error(f"no current for a pose: {exc}", throttle_duration_sec=5.0)
            return True
        vehicle.publish(u, v, s.frame_convention, msg.header.stamp, s.frame_id)
        self.currents_published += 1
        return True

    def _not_ready(self, vehicle: Vehicle, tile: object) -> None:
        self.poses_tile_not_ready += 1
        vehicle.counts.poses_tile_not_ready += 1
        self.get_logger().warning(f"pose skipped: its tile {tile} was not read within "
                                  f"{self._serving.settings.tile_wait_s} s",
                                  throttle_duration_sec=5.0)

    def _publish_status(self) -> None:
        """Once a second of the node's clock: ``~/status`` and ``/diagnostics``."""
        self._check_database()
        status = self.status()
        self._status.publish(String(data=json.dumps(status)))
        self._diagnostics.publish(diagnostic_array(
            status, self._last_status, self.get_fully_qualified_name(),
            self.get_clock().now().to_msg()))
        self._last_status = status

    def _check_database(self) -> None:
        """Once a second: a database changed under the node (a snapshot replaced or added,
        another file at its path) is switched to whole, as a parameter change is; one that
        is gone or unreadable is reported and what was loaded is served on."""
        serving = self._serving
        new, fault, why = follow_database(serving)
        if new is not None:
            self._serving = new
            serving.retire(new)
            self.reloads += 1
            self.get_logger().info(f"{why}: now serving it ({new.field.time})")
        if fault and fault != self.database_fault:
            self.get_logger().warning(fault)
        self.database_fault = fault

    def status(self) -> dict:
        """Counts (and each named vehicle's), the serving time and method, the memory
        budget's figures, and the node's clock (``stamp``, seconds: simulated with
        use_sim_time)."""
        serving = self._serving
        loop = self.pose_loop
        clock = self.get_clock()
        return {"stamp": clock.now().nanoseconds / 1e9,
                "use_sim_time": self._sim_time(), "clock_resets": self.clock_resets,
                "database": serving.settings.database,
                "perturbation": self._noise.describe(),
                "vehicles": {n: v.counts.as_dict() for n, v in self.vehicles.items() if n},
                "poses_unstamped": self.poses_unstamped,
                "poses_received": self.poses_received,
                "poses_dropped": loop.dropped if loop else 0,
                "poses_queued": loop.queued if loop else 0,
                "currents_published": self.currents_published,
                "poses_outside": self.poses_outside, "errors": self.errors,
                "last_outside_reason": self.last_outside_reason, "last_error": self.last_error,
                "time": serving.field.time, "method": serving.settings.method,
                "poses_tile_not_ready": self.poses_tile_not_ready,
                "poses_waiting_for_tile": sum(len(v.parked) for v in
                                              list(self.vehicles.values())),
                "cache": serving.budget.stats(), "tiles": serving.tile_stats(),
                "prefetch": serving.prefetch.stats() if serving.prefetch else None,
                "reloads": self.reloads, "database_fault": self.database_fault,
                "sources": sources_status(serving)}

    # -- services -----------------------------------------------------------------------------
    def _on_query(self, request: QueryCurrent_Request, response: QueryCurrent_Response
                  ) -> QueryCurrent_Response:
        bad = check_point(request.latitude, request.longitude, request.depth)
        if bad:
            return fail(response, bad)
        serving = self._serving.acquire()
        try:
            field = serving.field_for(request.time)
            # A request's method (a name: the edge) parsed here, once; '' is the node's.
            method = parse_method(request.method) if request.method else serving.method
            u, v = field.velocity(request.latitude, request.longitude, request.depth, method)
        except OceanCurrentError as exc:
            return fail(response, str(exc))
        finally:
            serving.release()
        return fill_point_response(response, u, v)

    def _on_query_batch(self, request: QueryCurrentBatch_Request,
                        response: QueryCurrentBatch_Response) -> QueryCurrentBatch_Response:
        serving = self._serving.acquire()
        try:
            lat, lon, depth = batch_arrays(request)
            field = serving.field_for(request.time)
            method = parse_method(request.method) if request.method else serving.method
            u, v = field.velocity(lat, lon, depth, method)
        except OceanCurrentError as exc:
            return fail(response, str(exc))
        finally:
            serving.release()
        return fill_batch_response(response, u, v)

    def destroy_node(self) -> None:
        """Destroy the stream node too, and close the database."""
        self._jump.unregister()
        self.stream.destroy_node()
        self._serving.retire(None)
        super().destroy_node()


class Runner:
    """The node's executor and its pose stream's take loop, each in a thread of its own;
    ``close`` stops and joins both (bounded). Waiting is on an event, never on
    ``Thread.join``: a join that Ctrl-C interrupts can leave CPython believing a live thread
    has ended, and destroying the nodes under a spinning executor aborts the process at exit."""

    def __init__(self, node: OceanCurrentNode) -> None:
        self.executors = []
        self.threads = []
        self.stopped = threading.Event()
        ex = SingleThreadedExecutor(context=node.context)
        ex.add_node(node)
        th = threading.Thread(target=self._spin, args=(ex,), name=f"spin {node.get_name()}")
        th.start()
        self.executors.append(ex)
        self.threads.append(th)
        self.stream = TakeLoop(node.stream, name=f"take {node.stream.get_name()}",
                               queue=POSE_QUEUE, after_round=node.revisit_parked)
        node.attach(self.stream)

    def _spin(self, executor: SingleThreadedExecutor) -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
        finally:
            self.stopped.set()

    def wait(self) -> None:
        """Until the executor or the take loop stops (shutdown, or a callback raised); Ctrl-C
        interrupts."""
        while not (self.stopped.wait(0.5) or self.stream.stopped.is_set()):
            pass

    def close(self, timeout: float = 10.0) -> None:
        self.stream.close(timeout)
        for ex in self.executors:
            ex.shutdown(timeout_sec=timeout)
        for th in self.threads:
            th.join(timeout=timeout)


def spin(node: OceanCurrentNode) -> None:
    """Spin the node and its stream until shutdown (Ctrl-C lands in the main thread)."""
    runner = Runner(node)
    try:
        runner.wait()
    finally:
        runner.close()


def _terminate(signum: int, frame: FrameType | None) -> NoReturn:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> int:
    # Shut down in order: SIGINT/SIGTERM interrupt the main thread, which stops and joins both
    # executors, destroys the nodes, and only then shuts the context down (rclpy's own signal
    # handler would shut the context down under the spinning executors).
    signal.signal(signal.SIGTERM, _terminate)
    # And SIGINT raises KeyboardInterrupt even where the node inherited it ignored (started in
    # the background of a non-interactive shell, as a campaign script or `cmd &` in a script
    # does; Python then keeps SIG_IGN): rclpy's own handler, which other nodes keep, would
    # catch it there too, and without this the node ignored Ctrl-C and had to be killed.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    # Fast DDS publishes on its own thread: in the default synchronous mode a publish to a
    # reader that has fallen behind costs 1.6 ms instead of 0.3 (12 000 currents to a stopped
    # client: 19 s against 4.5 s), on the stream's thread (issue 24). A caller's choice stays.
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = OceanCurrentNode()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is None:  # stopped before it served anything: not a clean stop, and said
            print("current_node: interrupted while starting; nothing was served",
                  file=sys.stderr)
            code = 130
    except OceanCurrentError as exc:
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
