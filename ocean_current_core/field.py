"""The current field: the paper's ``[u, v] = f_c(Lng0, Lat0, e, s, h, Date)``.

A :class:`CurrentField` is one instant: either one snapshot, or (``time_interpolation="linear"``,
the paper's stated future work) a linear blend in time of the two snapshots around the instant,
so that a month-long run does not jump at month ends. It answers with any method; a method's
precompute (:class:`~ocean_current_core.interpolation.Interpolator`) is built once per snapshot
and shared by every field of the same database.
"""

from __future__ import annotations

import threading

import numpy as np

from .errors import InvalidQueryError, TimeSelectionError
from .geodesy import offset_to_geographic
from .interpolation import METHODS, Interpolator, check_method
from .notes import say_once
from .snapshot import Snapshot
from .timeutil import classify, epoch_seconds, iso, parse_iso

TIME_INTERPOLATIONS = ("none", "linear")
_SCALARS = (float, int, np.float64, np.float32, np.int64)


class InterpolatorCache:
    """Interpolators by (snapshot id, method); a replaced snapshot gets a new id."""

    def __init__(self, max_snapshots: int = 4) -> None:
        self._lock = threading.Lock()
        self._items: dict[tuple[int, str], Interpolator] = {}
        self.max_snapshots = max_snapshots

    def get(self, snapshot: Snapshot, method: str) -> Interpolator:
        key = (snapshot.snapshot_id, method)
        with self._lock:
            found = self._items.get(key)
        if found is not None and found.snapshot is snapshot:
            return found
        interp = Interpolator(snapshot, method)
        with self._lock:
            self._items[key] = interp
            ids = list(dict.fromkeys(k[0] for k in self._items))
            for old in ids[:-self.max_snapshots]:
                for k in [k for k in self._items if k[0] == old]:
                    del self._items[k]
        return interp


class CurrentField:
    """The current at one instant: ``parts`` are ``(weight, snapshot)`` pairs summing to 1."""

    def __init__(self, parts: list[tuple[float, Snapshot]], time: str,
                 cache: InterpolatorCache | None = None, methods=()) -> None:
        self.parts = parts
        self.time = time
        self._cache = cache or InterpolatorCache()
        self._fast: dict[str, Interpolator] = {}
        for m in methods:
            self.prepare(m)

    @property
    def snapshots(self) -> list[Snapshot]:
        return [s for _, s in self.parts]

    def prepare(self, method: str) -> None:
        """Precompute ``method`` now (otherwise it happens at its first query)."""
        for _, snap in self.parts:
            self._cache.get(snap, check_method(method))

    def interpolators(self, method: str) -> list[tuple[float, Interpolator]]:
        return [(w, self._cache.get(s, method)) for w, s in self.parts]

    def velocity(self, lat, lon, depth, method: str = "spline"):
        """The current (u east, v north) in m/s at ``lat``/``lon`` (degrees) and ``depth``
        (metres, positive down).

        Scalars give a pair of floats and raise :class:`OutOfDomainError` (naming the bound
        crossed) where the point is invalid; arrays give two arrays with NaN in both where a
        point is invalid. Longitudes may be given in -180..180 or 0..360.
        """
        if method not in METHODS:
            check_method(method)
        if (type(lat) in _SCALARS and type(lon) in _SCALARS and type(depth) in _SCALARS) or (
                np.ndim(lat) == 0 and np.ndim(lon) == 0 and np.ndim(depth) == 0):
            try:
                lat, lon, depth = float(lat), float(lon), float(depth)
            except (TypeError, ValueError):
                raise InvalidQueryError(f"query ({lat!r}, {lon!r}, {depth!r}) is not a number"
                                        ) from None
            if len(self.parts) == 1:
                fast = self._fast.get(method)
                if fast is None:
                    fast = self._fast[method] = self._cache.get(self.parts[0][1], method)
                return fast.velocity_scalar(lat, lon, depth)
            u = v = 0.0
            for w, interp in self.interpolators(method):
                a, b = interp.velocity_scalar(lat, lon, depth)
                u += w * a
                v += w * b
            return u, v
        u = v = None
        for w, interp in self.interpolators(method):
            a, b = interp.velocity(lat, lon, depth)
            u = w * a if u is None else u + w * a
            v = w * b if v is None else v + w * b
        return u, v

    def velocity_at_offset(self, lat0: float, lon0: float, east, north, depth,
                           method: str = "spline", geodesy: str = "spherical"):
        """The paper's ``f_c``: the current at ``east``/``north`` metres from the deployment
        point (``lat0``, ``lon0``) and ``depth`` metres down."""
        lat, lon = offset_to_geographic(lat0, lon0, east, north, geodesy)
        return self.velocity(lat, lon, depth, method)


def shared_cache(db) -> InterpolatorCache:
    """The one interpolator cache of a database, shared by all its fields and runs."""
    cache = getattr(db, "_interpolators", None)
    if cache is None:
        cache = db._interpolators = InterpolatorCache(max_snapshots=6)
    return cache


def _check_time_interpolation(time_interpolation: str) -> None:
    if time_interpolation not in TIME_INTERPOLATIONS:
        raise TimeSelectionError(f"unknown time_interpolation {time_interpolation!r} "
                                 f"(choose {' or '.join(TIME_INTERPOLATIONS)})")


def field_at(db, time: str | None, time_interpolation: str) -> CurrentField:
    """Build the field of ``db`` at ``time`` (see :meth:`CurrentDatabase.field`)."""
    _check_time_interpolation(time_interpolation)
    cache = shared_cache(db)
    if time_interpolation == "none" or time is None:
        snap = db.snapshot(time)
        return CurrentField([(1.0, snap)], snap.time, cache)
    kind, key = classify(time)
    if kind == "instant":
        instant = key
    else:  # a month or day: its one snapshot if it has one, else the period's first instant
        try:
            instant = db.resolve_time(key)
        except TimeSelectionError:
            instant = iso(parse_iso(key + ("-01" if kind == "month" else "")))
    times = db.times()
    if len(times) == 1:  # a steady field: held at every instant (said once)
        say_steady(db.path, times[0])
        return CurrentField([(1.0, db.snapshot(times[0]))], instant, cache)
    (t0, e0), (t1, e1) = db.bracket(instant)
    if t0 == t1:
        return CurrentField([(1.0, db.snapshot(t0))], instant, cache)
    w1 = (epoch_seconds(instant) - e0) / (e1 - e0)
    return CurrentField([(1.0 - w1, db.snapshot(t0)), (w1, db.snapshot(t1))], instant, cache)


__all__ = ["METHODS", "TIME_INTERPOLATIONS", "CurrentField", "InterpolatorCache", "field_at"]


class TimeVaryingCurrent:
    """The current at any instant of a database, blending the two snapshots around it
    linearly (or holding the one snapshot of ``time`` when ``time_interpolation="none"``).

    A database with exactly one snapshot is a steady field: it is held for the whole run (as
    OpenDrift and Parcels treat a field with one time step), and a note says so once. This is
    the one exception to "nothing is extrapolated in time".

    For long runs (a float over weeks): the bracket is found by bisection on the snapshot times,
    and the interpolators come from the database's shared cache, so nothing is refitted.
    """

    def __init__(self, db, time_interpolation: str = "linear", time: str | None = None) -> None:
        _check_time_interpolation(time_interpolation)
        self.db = db
        self.mode = time_interpolation
        self._cache = shared_cache(db)
        self.times = db.times()
        if not self.times:
            raise TimeSelectionError(f"{db.path}: the database has no snapshot")
        self.epochs = [epoch_seconds(t) for t in self.times]
        self.steady = len(self.times) == 1
        if self.steady:
            self._fixed = self.times[0]
            if time_interpolation != "none":
                say_steady(db.path, self.times[0])
        else:
            self._fixed = db.resolve_time(time) if time_interpolation == "none" else None
        self._held: dict[tuple[str, str], Interpolator] = {}

    def _parts(self, epoch: float) -> list[tuple[float, str]]:
        """(weight, snapshot time) pairs at ``epoch``."""
        import bisect as _bisect
        if self._fixed is not None:
            return [(1.0, self._fixed)]
        e = self.epochs
        if epoch < e[0] or epoch > e[-1]:
            raise TimeSelectionError(
                f"time {iso_from_epoch(epoch)} is outside the snapshots ({self.times[0]} .. "
                f"{self.times[-1]}); nothing is extrapolated in time")
        k = min(max(_bisect.bisect_right(e, epoch) - 1, 0), len(e) - 1)
        if k + 1 >= len(e) or epoch == e[k]:
            return [(1.0, self.times[k])]
        w = (epoch - e[k]) / (e[k + 1] - e[k])
        return [(1.0 - w, self.times[k]), (w, self.times[k + 1])]

    def velocity(self, lat: float, lon: float, depth: float, epoch: float, method: str):
        """(u, v) m/s at ``epoch`` (seconds since 1970); raises where the point is invalid."""
        parts = self._parts(epoch)
        if len(parts) == 1:
            return self._interpolator(parts[0][1], method).velocity_scalar(lat, lon, depth)
        (wa, ta), (wb, tb) = parts
        a = self._interpolator(ta, method).velocity_scalar(lat, lon, depth)
        b = self._interpolator(tb, method).velocity_scalar(lat, lon, depth)
        return wa * a[0] + wb * b[0], wa * a[1] + wb * b[1]

    def bottom(self, lat: float, lon: float, epoch: float, method: str) -> float:
        """The deepest depth (m) with a value at (lat, lon) and ``epoch``: where two snapshots
        are blended, the shallower of their bottoms (the blend needs both)."""
        return min(self._interpolator(t, method).column_bottom(lat, lon)
                   for _, t in self._parts(epoch))

    def _interpolator(self, time: str, method: str) -> Interpolator:
        # Held for the whole run: a run sees the database as it was when it started.
        key = (time, method)
        found = self._held.get(key)
        if found is None:
            found = self._held[key] = self._cache.get(self.db.snapshot(time), method)
        return found


def say_steady(path: str, time: str) -> None:
    """The one note of a one-snapshot database used over time."""
    say_once(f"steady:{path}", f"{path} has one snapshot ({time}): it is held as a steady "
              "field at every time")


def iso_from_epoch(epoch: float) -> str:
    import datetime as _dt
    return iso(_dt.datetime.fromtimestamp(epoch, _dt.timezone.utc))
