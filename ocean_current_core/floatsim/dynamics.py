"""A profiling float (the paper's Section 3.4, Table 6), moving with the modelled current.

Vertical motion: buoyancy, gravity and quadratic drag, ``z`` positive down, ``w = dz/dt``::

    m dw/dt = m g - rho(z) V(z, oil) g - 1/2 rho(z) Cd A w |w|

with the hull volume ``V`` and the water density ``rho`` linear in depth between the table's
values at 0 m and 100 m (and extrapolated linearly beyond), ``Cd`` 0.77 diving and 0.46 rising,
no added mass (as in the paper). The oil bladder moves the table's 100 mL: in to dive, out to
rise. The cycle is an explicit state machine: DESCENT (oil in) -> DRIFT at the dive depth (held:
the pump trims the bladder to neutral) -> ASCENT (oil out) -> SURFACE -> DESCENT ... The
integrator is classical RK4 with a fixed step; a step that would cross the target depth is
shortened to land on it exactly, so the float never overshoots.

Horizontal motion: the float moves with the water, ``d(east, north)/dt = (u, v)`` of the model at
its position, depth and time (RK4 as well), its geographic position kept with the project's
geodesy (offsets from the deployment point).

Table 6 checked against itself. As printed, the float (54.7 kg) is heavier than the water it
displaces at the surface (1025.32 x 0.052884 = 54.223 kg) and at 100 m even with the oil out
(1026.66 x (0.052734 + 0.0001) = 54.243 kg): taken literally it can never rise. Every other value
is consistent with a working float, so we keep them and re-ballast the float, as a float engineer
would, to the middle of the only mass window in which it both sinks at the surface with the oil
in and rises from the dive depth with the oil out: 54.223 .. 54.243 kg -> 54.233 kg
(``ballast="auto"``; give ``mass_kg`` and ``ballast="as_given"`` to take a mass literally).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Protocol

from ..errors import ConfigError, OceanCurrentError
from ..geodesy import great_circle_distance, offset_to_geographic
from ..interpolation import Method

G = 9.81  # m s-2


class Current(Protocol):
    """What the float drifts in: any current as a function of position, depth and time (the
    modelled field is one; an analytic one is another). ``bottom`` (optional) is the deepest
    depth with data at a position."""

    def velocity(self, lat: float, lon: float, depth: float, epoch: float,
                 method: Method) -> tuple[float, float]:
        """(u east, v north) in m/s; raises OceanCurrentError where it has none."""
        ...
MAX_DT_S = 600.0    # the longest integration step accepted
BOTTOM_FRACTION = 0.9  # the float dives at most to this fraction of the data's deepest level


def check_dt(dt: float) -> float:
    """An integration step in (0, 600] s, or a ConfigError saying what is wrong."""
    if not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0 or dt > MAX_DT_S:
        raise ConfigError(f"--dt {dt!r}: the integration step must be a finite number of "
                          f"seconds in (0, {MAX_DT_S:g}]")
    return float(dt)


@dataclass(frozen=True)
class FloatParameters:
    """Table 6 of the paper (SI units), plus the mission's timing."""

    mass_kg: float = 54.7
    volume_surface_m3: float = 0.052884
    volume_100m_m3: float = 0.052734
    density_surface_kg_m3: float = 1025.32
    density_100m_kg_m3: float = 1026.66
    area_m2: float = 0.77
    drag_dive: float = 0.77
    drag_rise: float = 0.46
    dive_depth_m: float = 100.0
    oil_volume_m3: float = 100e-6
    drift_s: float = 7200.0          # time held at the dive depth (not in Table 6)
    surface_s: float = 900.0         # time at the surface between dives (not in Table 6)
    ballast: str = "auto"            # "auto": re-ballast (see the module docstring); "as_given"

    def volume(self, z: float, oil_out: float) -> float:
        """Displaced volume (m3) at depth z (m) with ``oil_out`` (0..1) of the bladder out."""
        return self.volume_surface_m3 + (self.volume_100m_m3 - self.volume_surface_m3) * z / 100.0 \
            + oil_out * self.oil_volume_m3

    def density(self, z: float) -> float:
        """Water density (kg/m3) at depth z (m), linear between the table's 0 m and 100 m."""
        return self.density_surface_kg_m3 + (self.density_100m_kg_m3 -
                                             self.density_surface_kg_m3) * z / 100.0

    def mass_window(self) -> tuple[float, float]:
        """(lowest, highest) mass that sinks at the surface with the oil in and rises from the
        dive depth with the oil out."""
        return (self.density(0.0) * self.volume(0.0, 0.0),
                self.density(self.dive_depth_m) * self.volume(self.dive_depth_m, 1.0))

    def effective_mass(self) -> float:
        """The mass used: as given, or re-ballasted into the working window (module docstring)."""
        if self.ballast == "as_given":
            return self.mass_kg
        lo, hi = self.mass_window()
        if lo < self.mass_kg < hi:
            return self.mass_kg
        return 0.5 * (lo + hi)

    def check(self) -> list[str]:
        """What is inconsistent in the parameters, in words ([] when consistent)."""
        notes = []
        lo, hi = self.mass_window()
        if not lo < self.mass_kg < hi:
            notes.append(f"mass {self.mass_kg} kg is outside the window {lo:.3f} .. {hi:.3f} kg "
                         "in which the float sinks at the surface with the oil in and rises from "
                         f"{self.dive_depth_m:g} m with the oil out")
        if lo >= hi:
            notes.append("no mass makes this float work: the bladder is too small for the "
                         "hull's compression and the density change")
        return notes


def load_parameters(path: str | None) -> FloatParameters:
    """Defaults, overridden by the keys of a YAML file (any FloatParameters field)."""
    p = FloatParameters()
    if not path:
        return p
    import yaml
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the float parameters ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of float parameters")
    known = {f.name: f.type for f in fields(FloatParameters)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown float parameter(s) {', '.join(unknown)} "
                          f"(known: {', '.join(known)})")
    try:
        values = {k: (str(v) if k == "ballast" else float(v)) for k, v in data.items()}
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: a float parameter is not a number ({exc})") from None
    p = replace(p, **values)  # type: ignore[arg-type]  # checked field by field below
    if p.ballast not in ("auto", "as_given"):
        raise ConfigError(f"{path}: ballast {p.ballast!r} must be 'auto' or 'as_given'")
    for name in ("volume_surface_m3", "volume_100m_m3", "density_surface_kg_m3",
                 "density_100m_kg_m3", "area_m2", "drag_dive", "drag_rise", "dive_depth_m",
                 "mass_kg"):
        if getattr(p, name) <= 0:
            raise ConfigError(f"{path}: {name} must be positive (got {getattr(p, name)})")
    return p


class Phase(enum.Enum):
    """The float's phases, in the order of a dive cycle."""
    DESCENT = "descent"
    DRIFT = "drift"
    ASCENT = "ascent"
    SURFACE = "surface"


NEXT = {Phase.DESCENT: Phase.DRIFT, Phase.DRIFT: Phase.ASCENT, Phase.ASCENT: Phase.SURFACE,
        Phase.SURFACE: Phase.DESCENT}


def vertical_acceleration(p: FloatParameters, mass: float, z: float, w: float,
                          oil_out: float, drag: float) -> float:
    """dw/dt (m s-2, positive down) of the float at depth z moving at w."""
    rho = p.density(max(z, 0.0))
    buoyancy = rho * p.volume(max(z, 0.0), oil_out) * G
    return (mass * G - buoyancy - 0.5 * rho * drag * p.area_m2 * w * abs(w)) / mass


def terminal_velocity(p: FloatParameters, mass: float, z: float, oil_out: float,
                      drag: float) -> float:
    """The analytic balance of buoyancy and drag at depth z (m/s, positive down)."""
    rho = p.density(z)
    net = (mass - rho * p.volume(z, oil_out)) * G
    return math.copysign(math.sqrt(2 * abs(net) / (rho * drag * p.area_m2)), net)


def neutral_depth(p: FloatParameters, mass: float, oil_out: float) -> float | None:
    """Depth (m) where rho(z) V(z) = mass (linear model, may be beyond 100 m), or None."""
    # rho(z) V(z) is quadratic in z: (r0 + r1 z)(v0 + v1 z) = mass
    r0, r1 = p.density_surface_kg_m3, (p.density_100m_kg_m3 - p.density_surface_kg_m3) / 100.0
    v0 = p.volume_surface_m3 + oil_out * p.oil_volume_m3
    v1 = (p.volume_100m_m3 - p.volume_surface_m3) / 100.0
    a, b, c = r1 * v1, r0 * v1 + r1 * v0, r0 * v0 - mass
    if abs(a) < 1e-18:
        return -c / b if b else None
    disc = b * b - 4 * a * c
    if disc < 0:
        return None
    roots = sorted(((-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)))
    pos = [r for r in roots if r >= 0]
    return pos[0] if pos else None


def rk4_vertical(p: FloatParameters, mass: float, z: float, w: float, oil_out: float,
                 drag: float, dt: float) -> tuple[float, float]:
    """One RK4 step of (z, w)."""
    def f(zz: float, ww: float) -> tuple[float, float]:
        return ww, vertical_acceleration(p, mass, zz, ww, oil_out, drag)
    k1 = f(z, w)
    k2 = f(z + 0.5 * dt * k1[0], w + 0.5 * dt * k1[1])
    k3 = f(z + 0.5 * dt * k2[0], w + 0.5 * dt * k2[1])
    k4 = f(z + dt * k3[0], w + dt * k3[1])
    return (z + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            w + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


@dataclass
class FloatState:
    """Where the float is and what it is doing."""
    t: float            # s since the start
    east: float         # m from the deployment point
    north: float
    z: float            # m, positive down
    w: float            # m/s, positive down
    phase: Phase
    cycle: int
    phase_t: float = 0.0


@dataclass
class Trajectory:
    """One float's run: rows every ``record_every`` s, the cycle ends, why it stopped (if)."""
    method: Method
    rows: list = field(default_factory=list)  # (t, lat, lon, east, north, depth, u, v, phase)
    cycle_ends: list = field(default_factory=list)  # (cycle, t, lat, lon)
    stopped: str = ""
    deepest_target: float = 0.0  # m: the deepest dive target used (bottom rule applied)


class FloatDynamics:
    """The float's vertical phase machine, one step at a time (the horizontal motion is the
    caller's: it knows where its currents come from, a database or a ROS node)."""

    def __init__(self, params: FloatParameters, dt: float) -> None:
        self.p = params
        self.dt = check_dt(dt)
        self.mass = params.effective_mass()
        self.state = FloatState(0.0, 0.0, 0.0, 0.0, 0.0, Phase.DESCENT, 1)
        # The depth the float dives to and drifts at: the configured one, lowered by the
        # caller where the data end shallower (see ``simulate``).
        self.target_depth = params.dive_depth_m

    def vertical_step(self) -> tuple[float, float, float, bool]:
        """(step length, new depth, new vertical speed, phase done) of the next step; a step
        that would cross the target depth is shortened to land on it."""
        s, p = self.state, self.p
        step = self.dt
        if s.phase is Phase.DESCENT and s.z >= self.target_depth:
            # The seabed rose under the descending float: the dive ends where it is allowed.
            return 0.0, self.target_depth, 0.0, True
        if s.phase in (Phase.DESCENT, Phase.ASCENT):
            down = s.phase is Phase.DESCENT
            oil, drag = (0.0, p.drag_dive) if down else (1.0, p.drag_rise)
            target = self.target_depth if down else 0.0
            z1, w1 = rk4_vertical(p, self.mass, s.z, s.w, oil, drag, step)
            if (z1 >= target) if down else (z1 <= target):
                lo, hi = 0.0, step  # bisect the step length that reaches the target
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    zm, _ = rk4_vertical(p, self.mass, s.z, s.w, oil, drag, mid)
                    if (zm >= target) if down else (zm <= target):
                        hi = mid
                    else:
                        lo = mid
                return hi, target, 0.0, True
            return step, z1, w1, False
        limit = p.drift_s if s.phase is Phase.DRIFT else p.surface_s
        step = min(step, limit - s.phase_t) if limit - s.phase_t > 0 else step
        # Drifting, the float is held at its depth (``simulate`` raises it with the seabed).
        return step, s.z, 0.0, s.phase_t + step >= limit - 1e-9

    def advance(self, step: float, z: float, w: float, done: bool, de: float, dn: float) -> bool:
        """Apply a step (and the caller's horizontal displacement); True when a cycle ended."""
        s = self.state
        s.east += de
        s.north += dn
        s.t += step
        s.phase_t += step
        s.z, s.w = z, w
        if not done:
            return False
        ended = s.phase is Phase.SURFACE
        s.phase = NEXT[s.phase]
        s.phase_t = 0.0
        return ended


def simulate(current: Current | None, params: FloatParameters, origin: tuple[float, float],
             start_epoch: float, cycles: int, method: Method, dt: float = 2.0,
             geodesy: str = "spherical", record_every: float = 60.0,
             progress: Callable[[str], None] | None = None) -> Trajectory:
    """Run ``cycles`` dive cycles from the surface at ``origin``. ``current.velocity(lat, lon,
    depth, epoch, method)`` gives (u, v); ``current=None`` is still water.

    The dive target is the lesser of the configured dive depth and 90 % of the deepest level
    with data under the float (``current.bottom(lat, lon, epoch, method)``, where the current
    has one), re-evaluated at every step of the descent and the drift: where the seabed of the
    data rises under a drifting float, the float rises with it. So the float never leaves the
    data through the bottom."""
    dyn = FloatDynamics(params, dt)
    bottom_of = getattr(current, "bottom", None)
    s = dyn.state
    traj = Trajectory(method)
    next_record = 0.0
    lat0, lon0 = origin

    def uv(east: float, north: float, z: float, t: float) -> tuple[float, float]:
        if current is None:
            return 0.0, 0.0
        lat, lon = offset_to_geographic(lat0, lon0, east, north, geodesy)
        return current.velocity(lat, lon, max(z, 0.0), start_epoch + t, method)

    def here() -> tuple[float, float]:
        return offset_to_geographic(lat0, lon0, s.east, s.north, geodesy)

    try:
        u, v = uv(0.0, 0.0, 0.0, 0.0)
    except OceanCurrentError as exc:
        traj.stopped = f"stopped at t = 0 s: {exc}"
        return traj
    max_steps = int(cycles * (params.drift_s + params.surface_s + 4 * 3600) / dt) + 10
    for _ in range(max_steps):
        if s.t >= next_record - 1e-9:
            traj.rows.append((s.t, *here(), s.east, s.north, s.z, u, v, s.phase.value))
            next_record = s.t + record_every
        if bottom_of is not None and s.phase in (Phase.DESCENT, Phase.DRIFT):
            # The bottom where the step starts and where the last current takes it by its end:
            # the whole step stays above the data's bottom.
            ahead = offset_to_geographic(lat0, lon0, s.east + u * dt, s.north + v * dt, geodesy)
            try:
                deepest = min(bottom_of(*here(), start_epoch + s.t, method),
                              bottom_of(*ahead, start_epoch + s.t + dt, method))
            except OceanCurrentError as exc:
                traj.stopped = f"stopped at t = {s.t:.0f} s: {exc}"
                break
            dyn.target_depth = min(params.dive_depth_m, BOTTOM_FRACTION * deepest)
            traj.deepest_target = max(traj.deepest_target, dyn.target_depth)
            if s.phase is Phase.DRIFT and s.z > dyn.target_depth:
                s.z = dyn.target_depth  # the seabed rose under the drifting float: up with it
        step, z_new, w_new, done = dyn.vertical_step()
        # Horizontal: RK4 with the current at the float's depth along the step.
        try:
            zm = 0.5 * (s.z + z_new)
            k1 = uv(s.east, s.north, s.z, s.t)
            k2 = uv(s.east + 0.5 * step * k1[0], s.north + 0.5 * step * k1[1], zm,
                    s.t + 0.5 * step)
            k3 = uv(s.east + 0.5 * step * k2[0], s.north + 0.5 * step * k2[1], zm,
                    s.t + 0.5 * step)
            k4 = uv(s.east + step * k3[0], s.north + step * k3[1], z_new, s.t + step)
        except OceanCurrentError as exc:
            traj.stopped = f"stopped at t = {s.t:.0f} s: {exc}"
            break
        u, v = k4
        cycle = s.cycle
        if dyn.advance(step, z_new, w_new, done,
                       step / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                       step / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])):
            traj.cycle_ends.append((cycle, s.t, *here()))
            if progress:
                progress(f"{method}: cycle {cycle}/{cycles} done at t = {s.t / 3600:.2f} h")
            if cycle >= cycles:
                traj.rows.append((s.t, *here(), s.east, s.north, s.z, u, v, "end"))
                break
            s.cycle += 1
    else:
        traj.stopped = traj.stopped or "stopped: step limit reached"
    return traj


def pairwise_separation(trajectories: dict[str, Trajectory]) -> list[dict]:
    """Distance (m) between every two methods' floats at the end of each cycle."""
    names = list(trajectories)
    out = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            ta, tb = trajectories[names[a]], trajectories[names[b]]
            for (ca, _, la, lo), (_, _, lb, lob) in zip(ta.cycle_ends, tb.cycle_ends):
                out.append({"a": names[a], "b": names[b], "cycle": ca,
                            "separation_m": great_circle_distance(la, lo, lb, lob)})
    return out


__all__ = ["BOTTOM_FRACTION", "FloatDynamics", "FloatParameters", "Phase", "Trajectory",
           "check_dt", "load_parameters", "neutral_depth", "pairwise_separation", "simulate",
           "terminal_velocity"]
