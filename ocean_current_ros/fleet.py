"""Several vehicles in one node (issue 21): the ``vehicles`` parameter's names checked as ROS
names, each vehicle's topics, its counts, and the messages one answer publishes for it.

A vehicle ``N`` subscribes ``N/<pose_topic>`` and publishes ``N/<current_topic>`` (and, with
``vector3_topic`` X, ``N/X``): relative names, so the node's namespace (``__ns``) and remaps
apply to them as to the single pair (``vehicles`` empty: ``<pose_topic>`` -> ``<current_topic>``,
the vehicle named ""). Every name is expanded as rclpy expands it and checked by rclpy's own
validation; two names of the fleet that expand to one topic are refused (a topic carries one
type, and a vehicle's input is never another's output).
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING

from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3
from rclpy.expand_topic_name import expand_topic_name
from rclpy.validate_full_topic_name import validate_full_topic_name

from ocean_current_core.errors import ConfigError
from ocean_current_core.perturbation import Perturbation, PerturbationSettings

from .conversions import current_to_twist, current_to_vector3

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

# rcl's source position at the end of its message, and the name it repeats at the start
_RCL_WHERE = re.compile(r",? at /\S+:\d+\s*$")
_RCL_NAME = re.compile(r"^(topic name '[^']*' is invalid|Invalid topic name): *")


@dataclass(frozen=True)
class VehicleTopics:
    """One vehicle's topic names: as given to rclpy (relative) and as expanded (full)."""

    name: str       # "" for the single pair of an empty ``vehicles``
    pose: str
    current: str
    vector3: str    # "" when vector3_topic is off
    full: dict[str, str] = field(default_factory=dict)  # role -> the expanded name


def _join(vehicle: str, topic: str) -> str:
    return f"{vehicle}/{topic}" if vehicle else topic


def _expand(what: str, name: str, node_name: str, namespace: str) -> str:
    """``name`` expanded in the node's namespace, or ConfigError naming ``what`` and why."""
    try:
        full = expand_topic_name(name, node_name, namespace)
        validate_full_topic_name(full)
    except Exception as exc:  # noqa: BLE001 - rclpy raises ValueError or its own exceptions
        why = _RCL_NAME.sub("", _RCL_WHERE.sub("", str(exc).splitlines()[0])).strip(" :")
        raise ConfigError(f"{what}: {name!r} is not a valid ROS topic name ({why})") from None
    return full


def check_names(value: object) -> list[str]:
    """The ``vehicles`` parameter as names, or ConfigError: a list of strings, each non-empty,
    without ``~`` or ``{}`` substitutions (a vehicle name is a namespace such as ``auv1`` or
    ``fleet/auv1``), none twice."""
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"vehicles {value!r} is not a list of names; give e.g. [auv1, auv2] "
                          "(or [] for the single pose -> current_velocity pair)")
    seen: set[str] = set()
    for name in value:
        if not name.strip():
            raise ConfigError(f"vehicles {list(value)!r}: an empty name; give each vehicle's "
                              "name, e.g. auv1")
        if any(c in name for c in "~{}"):
            raise ConfigError(f"vehicles: {name!r} is not a vehicle name (no '~' or '{{}}': "
                              "a name is a namespace such as auv1 or fleet/auv1)")
        if name in seen:
            raise ConfigError(f"vehicles: {name!r} is given twice; each vehicle once")
        seen.add(name)
    return list(value)


def vehicle_topics(names: list[str], pose_topic: str, current_topic: str, vector3_topic: str,
                   node_name: str, namespace: str) -> list[VehicleTopics]:
    """Each vehicle's topics (one pair named "" when ``names`` is empty), expanded in
    ``namespace`` and checked: an invalid name, or two roles on one expanded topic (two
    vehicles that are one, a vector3 output on a current or pose topic), raise ConfigError
    saying which."""
    out = []
    owner: dict[str, tuple[str, str]] = {}  # expanded name -> (what it is, its role)
    for vehicle in check_names(names) or [""]:
        rel = {"pose": _join(vehicle, pose_topic), "current": _join(vehicle, current_topic)}
        if vector3_topic:
            rel["vector3"] = _join(vehicle, vector3_topic)
        full = {}
        for role, name in rel.items():
            what = f"vehicle {vehicle!r}" if vehicle else f"{role}_topic"
            full[role] = _expand(what, name, node_name, namespace)
            this = f"the {role} topic of vehicle {vehicle!r}" if vehicle else f"the {role} topic"
            if full[role] in owner:
                other, other_role = owner[full[role]]
                hint = "a topic carries one type: choose another vector3_topic" \
                    if "vector3" in (role, other_role) else \
                    "each vehicle once, on topics of its own"
                raise ConfigError(f"{full[role]} would be both {other} and {this}; {hint}")
            owner[full[role]] = (this, role)
        out.append(VehicleTopics(vehicle, rel["pose"], rel["current"], rel.get("vector3", ""),
                                 full))
    return out


@dataclass
class VehicleCounts:
    """What one vehicle's poses came to."""

    poses_received: int = 0
    currents_published: int = 0
    poses_outside: int = 0
    errors: int = 0
    poses_tile_not_ready: int = 0
    poses_unstamped: int = 0  # stamp 0 under use_sim_time: refused
    perturbation_resets: int = 0  # stamps that went backwards: the perturbation started over

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class Vehicle:
    """One vehicle on the node's stream node: its pose subscription (served by the take loop,
    never an executor), its publishers, its counts and its name (the prefetch's track of it
    is kept by the serving state, by this name). ``callback(vehicle, pose)`` answers a pose."""

    def __init__(self, stream: Node, topics: VehicleTopics,
                 callback: Callable[[Vehicle, PoseStamped], None], qos: QoSProfile,
                 noise: PerturbationSettings | None = None) -> None:
        self.name = topics.name
        self.topics = topics
        self.counts = VehicleCounts()
        # poses waiting for their tile (with the monotonic time their wait ends), in order:
        # only the take loop's thread touches it
        self.parked: deque[tuple[PoseStamped, float]] = deque()
        self.logger = stream.get_logger()
        self.perturbation = Perturbation(noise or PerturbationSettings(), self.name)
        self.on_pose: Callable[[PoseStamped], None] = partial(callback, self)
        self.current_pub = stream.create_publisher(TwistStamped, topics.current, qos)
        self.vector3_pub = stream.create_publisher(Vector3, topics.vector3, qos) \
            if topics.vector3 else None
        self.sub = stream.create_subscription(PoseStamped, topics.pose, self.on_pose, qos)

    def publish(self, east: float, north: float, convention: str, stamp: Time,
                frame_id: str) -> None:
        """Publish one answer, the current ``east``, ``north`` (m/s) at the pose's ``stamp``:
        the TwistStamped in the node's frame convention, and the ENU Vector3 when it is on.
        The one place where what a vehicle is sent is made from the field's answer: the
        vehicle's perturbation, advanced to the stamp, is added here, to both (the services
        answer the field without it)."""
        p = self.perturbation  # once: a parameter change may replace it meanwhile
        resets = p.resets
        de, dn, du = p.at(stamp.sec + 1e-9 * stamp.nanosec)
        if p.resets != resets:
            self.counts.perturbation_resets += 1
            if self.counts.perturbation_resets == 1:  # said once; counted in ~/status
                self.logger.warning(
                    f"{self.topics.full.get('pose', self.name)}: a pose stamped before the "
                    f"previous one (a simulation reset or a bag played again): the "
                    f"{p.settings.model} perturbation starts over from 0 "
                    f"(said once; ~/status counts perturbation_resets)")
        east, north = east + de, north + dn
        self.current_pub.publish(current_to_twist(east, north, convention, stamp, frame_id, du))
        if self.vector3_pub is not None:
            self.vector3_pub.publish(current_to_vector3(east, north, du))
        self.counts.currents_published += 1

    def perturb(self, noise: PerturbationSettings) -> None:
        """Perturb with ``noise`` from now on: a new process, started at 0 at the next pose."""
        self.perturbation = Perturbation(noise, self.name)

    def reset(self) -> None:
        """The simulation went back in time (its clock jumped backwards): the perturbation's
        processes start again from 0 (and its stream from the start), as for a stamp that
        went backwards. (A new process swapped in whole: the take loop's thread may be
        advancing the old one at this moment.)"""
        self.perturbation = Perturbation(self.perturbation.settings, self.name)

    def destroy(self, stream: Node) -> None:
        """Destroy its subscription and publishers (after the take loop let go of it)."""
        stream.destroy_subscription(self.sub)
        stream.destroy_publisher(self.current_pub)
        if self.vector3_pub is not None:
            stream.destroy_publisher(self.vector3_pub)


__all__ = ["Vehicle", "VehicleCounts", "VehicleTopics", "check_names", "vehicle_topics"]
