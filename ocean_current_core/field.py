"""The current field: the paper's ``[u, v] = f_c(Lng0, Lat0, e, s, h, Date)``.

The field reads through the source protocol (``ocean_current_core.source``): it never knows
which store it reads from. It owns the methods' precomputed tables, kept per (source, snapshot,
change token, method, region) in the one memory budget, so that a replaced snapshot is never
served from its old tables and a long run does not keep every snapshot it passed.

Time is blended one way (:func:`ocean_current_core.times.blend`): a :class:`CurrentField` is
the field at one instant (one snapshot, or the two around the instant weighted linearly in
time, the paper's stated future work); a :class:`TimeVaryingCurrent` is the same blend with the
instant moving (a float over weeks, a node following its poses' stamps). A source with one
snapshot is a steady field, held at every instant (said once).
"""

from __future__ import annotations

import time as time_module
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import TimeSelectionError
from .geodesy import offset_to_geographic
from .interpolation import (METHODS, Interpolator, Method, parse_method, query_arrays,
                            query_scalars)
from .memory import MemoryBudget, default_budget
from .notes import say_once
from .snapshot import Region, Snapshot
from .source import CurrentSource, location
from .times import (TIME_INTERPOLATIONS, blend, check_time_interpolation, classify,
                    epoch_seconds, iso_from_epoch, resolve_instant)

_SCALARS = (float, int, np.float64, np.float32, np.int64)


def say_steady(name: str, time: str) -> None:
    """The one note of a one-snapshot source used over time."""
    say_once(f"steady:{name}", f"{name} has one snapshot ({time}): it is held as a steady "
             "field at every time")


class Tables:
    """The methods' interpolators of one source, in a memory budget: precomputed whole, or
    (``on_demand``) fitting only the columns their queries touch (:mod:`.interpolation.fits`;
    the same answers)."""

    def __init__(self, source: CurrentSource, budget: MemoryBudget | None = None,
                 region: Region | None = None, on_demand: bool = False) -> None:
        self.source = source
        self.budget = budget or getattr(source, "budget", None) or default_budget()
        self.region = region
        self.on_demand = on_demand
        self._name = location(source)
        self.timings = {"read_s": 0.0, "precompute_s": 0.0}  # spent on misses, for benchmarks

    def get(self, time: str, token: Hashable, method: Method,
            on_demand: bool | None = None) -> Interpolator:
        """The interpolator of snapshot ``time`` (as of ``token``) with ``method``, on demand
        or not as ``on_demand`` says (None: as the tables were made)."""
        lazy = self.on_demand if on_demand is None else on_demand
        key = ("table", self._name, time, token, method, self.region) + \
            (("on demand",) if lazy else ())
        found = self.budget.get(key)
        if found is not None:
            return found
        t0 = time_module.perf_counter()
        snap = self.snapshot(time)  # kept in the budget by the store itself
        t1 = time_module.perf_counter()
        interp = Interpolator(snap, method, on_demand=lazy)
        self.timings["read_s"] += t1 - t0
        self.timings["precompute_s"] += time_module.perf_counter() - t1
        interp.count_in(self.budget, key, 0)
        return interp

    def snapshot(self, time: str) -> Snapshot:
        """The data the tables are made from: the snapshot, or its region."""
        if self.region is None:
            return self.source.snapshot(time)
        return self.source.read_region(time, self.region)


def _blend_scalar(parts: Sequence[tuple[float, Interpolator]], lat: float, lon: float,
                  depth: float) -> tuple[float, float]:
    if len(parts) == 1:
        return parts[0][1].velocity_scalar(lat, lon, depth)
    u = v = 0.0
    for w, interp in parts:
        a, b = interp.velocity_scalar(lat, lon, depth)
        u += w * a
        v += w * b
    return u, v


def _blend_arrays(parts: Sequence[tuple[float, Interpolator]], lat: ArrayLike, lon: ArrayLike,
                  depth: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    (w, first), *rest = parts
    a, b = first.velocity(lat, lon, depth)
    u, v = w * a, w * b
    for w, interp in rest:
        a, b = interp.velocity(lat, lon, depth)
        u, v = u + w * a, v + w * b
    return u, v


class CurrentField:
    """The current at one instant: ``parts`` are ``(weight, snapshot time)`` pairs summing to
    1, each read (as of its change token when the field was made) through ``tables``."""

    def __init__(self, tables: Tables, parts: list[tuple[float, str]], time: str,
                 methods: Sequence[Method] = ()) -> None:
        self.tables = tables
        self.time = time
        self.parts = [(w, t, tables.source.change_token(t)) for w, t in parts]
        self._held: dict[str, list[tuple[float, Interpolator]]] = {}
        for m in methods:
            self.prepare(m)

    @property
    def snapshots(self) -> list[Snapshot]:
        """The snapshots blended (their regions, where the field reads a region)."""
        return [self.tables.snapshot(t) for _, t, _ in self.parts]

    def prepare(self, method: Method | str) -> None:
        """Precompute ``method`` now (otherwise it happens at its first query); a name is
        parsed (refused in one line when it names no method)."""
        self.interpolators(parse_method(method))

    def interpolators(self, method: Method) -> list[tuple[float, Interpolator]]:
        """``(weight, interpolator)`` of each part; held by the field while it is in use."""
        found = self._held.get(method)
        if found is None:
            found = [(w, self.tables.get(t, tok, method)) for w, t, tok in self.parts]
            self._held[method] = found
        return found

    def velocity(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                 method: Method | str = Method.SPLINE) -> tuple[Any, Any]:
        """The current (u east, v north) in m/s at ``lat``/``lon`` (degrees) and ``depth``
        (metres, positive down), with ``method`` (a name is parsed at its first use: the
        public API is an edge).

        Scalars give a pair of floats and raise :class:`OutOfDomainError` (naming the bound
        crossed) where the point is invalid; arrays give two arrays with NaN in both where a
        point is invalid. Longitudes may be given in -180..180 or 0..360.
        """
        parts = self._held.get(method)
        if parts is None:
            parts = self.interpolators(parse_method(method))
        if type(lat) is float and type(lon) is float and type(depth) is float:
            return _blend_scalar(parts, lat, lon, depth)
        if (type(lat) in _SCALARS and type(lon) in _SCALARS and type(depth) in _SCALARS) or (
                np.ndim(lat) == 0 and np.ndim(lon) == 0 and np.ndim(depth) == 0):
            return _blend_scalar(parts, *query_scalars(lat, lon, depth))
        return _blend_arrays(parts, *query_arrays(lat, lon, depth))

    def velocity_at_offset(self, lat0: float, lon0: float, east: ArrayLike, north: ArrayLike,
                           depth: ArrayLike, method: Method | str = Method.SPLINE,
                           geodesy: str = "spherical") -> tuple[Any, Any]:
        """The paper's ``f_c``: the current at ``east``/``north`` metres from the deployment
        point (``lat0``, ``lon0``) and ``depth`` metres down."""
        lat, lon = offset_to_geographic(lat0, lon0, east, north, geodesy)
        return self.velocity(lat, lon, depth, method)


def current_field(source: CurrentSource, time: str | None = None, *,
                  time_interpolation: str = "none", budget: MemoryBudget | None = None,
                  region: Region | None = None, on_demand: bool = False) -> CurrentField:
    """The :class:`CurrentField` of ``source`` at ``time``.

    ``time_interpolation="none"``: ``time`` names one snapshot (a full timestamp, a day or a
    month; None: the first). ``"linear"``: ``time`` is any instant between the first and the
    last snapshot (a month or day with one snapshot names it; one without, its first instant)
    and the field blends the two snapshots around it. ``region`` reads a block of the grid only.
    ``on_demand``: fit only the columns that queries touch (a few queries: the command line's
    ``query``), not the whole snapshot at its first query (many: the default).
    """
    parts, instant = field_parts(source, time, time_interpolation)
    return CurrentField(Tables(source, budget, region, on_demand), parts, instant)


def field_parts(source: CurrentSource, time: str | None, time_interpolation: str,
                epochs: Sequence[float] | None = None) -> tuple[list[tuple[float, str]], str]:
    """The ``(weight, snapshot time)`` parts of the field at ``time`` and the instant (or
    snapshot) they make: the one rule of :func:`current_field`, the tiled field and the batch.
    ``epochs`` (of ``source.times()``) saves computing them again for many times."""
    check_time_interpolation(time_interpolation)
    if time_interpolation == "none" or time is None:
        key = source.resolve_time(time)
        return [(1.0, key)], key
    times = source.times()
    if not times:
        raise TimeSelectionError(f"{source.name}: the database has no snapshot")
    instant = resolve_instant(times, time)
    if len(times) == 1:
        say_steady(source.name, times[0])
    if epochs is None:
        epochs = [epoch_seconds(t) for t in times]
    return blend(times, epochs, epoch_seconds(instant), source.name), instant


def field_at(source: CurrentSource, time: str | None, time_interpolation: str) -> CurrentField:
    """``current_field(source, time, time_interpolation=...)`` (the older name)."""
    return current_field(source, time, time_interpolation=time_interpolation)


class TimeVaryingCurrent:
    """The current at any instant of a source: the blend of :class:`CurrentField` with the
    instant moving, or the one snapshot of ``time`` held when ``time_interpolation="none"``.

    Only the bracket in use is held; the rest lives in the memory budget, evicted least
    recently used, so a run over a year of daily snapshots stays within it. Each snapshot's
    change token is taken at the start: a snapshot replaced during the run is said once, and
    the run goes on with the replacement.
    """

    def __init__(self, source: CurrentSource, time_interpolation: str = "linear",
                 time: str | None = None, budget: MemoryBudget | None = None) -> None:
        check_time_interpolation(time_interpolation)
        self.source = source
        self.mode = time_interpolation
        self.tables = Tables(source, budget)
        self.times = source.times()
        if not self.times:
            raise TimeSelectionError(f"{source.name}: the database has no snapshot")
        self.epochs = [epoch_seconds(t) for t in self.times]
        self.steady = len(self.times) == 1
        if self.steady and time_interpolation != "none":
            say_steady(source.name, self.times[0])
        self._fixed = source.resolve_time(time) if time_interpolation == "none" else None
        # Each snapshot's change token as the run saw it (a replacement is taken up once).
        self.tokens: dict[str, Hashable] = {t: source.change_token(t) for t in self.times}
        self._key: tuple | None = None
        self._interps: list[Interpolator] = []

    def _interpolator(self, time: str, method: Method) -> Interpolator:
        token = self.tokens[time]
        interp = self.tables.budget.get(("table", self.tables._name, time, token, method, None))
        if interp is None:
            now = self.source.change_token(time)
            if now != token:
                say_once(f"replaced:{self.source.name}:{time}",
                         f"{self.source.name}: snapshot {time} was replaced during the run; "
                         "the run goes on with the replacement")
                self.tokens[time] = token = now
            interp = self.tables.get(time, token, method)
        return interp

    def _blend(self, epoch: float, method: Method) -> list[tuple[float, Interpolator]]:
        pairs = [(1.0, self._fixed)] if self._fixed is not None else \
            blend(self.times, self.epochs, epoch, self.source.name)
        key = (method, *(t for _, t in pairs))
        if key != self._key:  # a new bracket: only then is the budget asked
            self._interps = [self._interpolator(t, method) for _, t in pairs]
            self._key = key
        return [(w, i) for (w, _), i in zip(pairs, self._interps)]

    def velocity(self, lat: float, lon: float, depth: float, epoch: float,
                 method: Method) -> tuple[float, float]:
        """(u, v) m/s at ``epoch`` (seconds since 1970); raises where the point is invalid."""
        return _blend_scalar(self._blend(epoch, method), lat, lon, depth)

    def bottom(self, lat: float, lon: float, epoch: float, method: Method) -> float:
        """The deepest depth (m) with a value at (lat, lon) and ``epoch``: where two snapshots
        are blended, the shallower of their bottoms (the blend needs both)."""
        return min(i.column_bottom(lat, lon) for _, i in self._blend(epoch, method))


__all__ = ["METHODS", "TIME_INTERPOLATIONS", "CurrentField", "Tables", "TimeVaryingCurrent",
           "classify", "current_field", "field_at", "field_parts", "iso_from_epoch"]
