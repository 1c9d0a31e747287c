"""What the node serves: a database, the field at the chosen time, and the settings, built
whole from validated settings and then swapped in at once. No rclpy here: it is tested with
the core alone."""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from ocean_current_core.archive.concurrency import DEFAULT_CONCURRENCY, check_concurrency
from ocean_current_core.default_data import ensure_default_database
from ocean_current_core.entry import Field, open_current, open_field
from ocean_current_core.errors import ConfigError, OceanCurrentError
from ocean_current_core.prefetch import Prefetcher
from ocean_current_core.geodesy import GEODESY_MODELS, offset_to_geographic
from ocean_current_core.interpolation import METHODS, Method, parse_method
from ocean_current_core.layered import LayeredField, check_distinct, layered_field
from ocean_current_core.memory import MemoryBudget
from ocean_current_core.source import is_url
from ocean_current_core.sources import open_source
from ocean_current_core.times import TIME_INTERPOLATIONS, epoch_seconds

from .conversions import FRAME_CONVENTIONS

if TYPE_CHECKING:
    from ocean_current_core.field import TimeVaryingCurrent
    from ocean_current_core.sources import Source

RUNTIME = ("database", "time", "method", "time_interpolation", "follow_stamp",
           "origin_latitude", "origin_longitude", "geodesy", "frame_convention", "frame_id",
           "cache_mb", "tile_wait_s", "prefetch_lead_m", "read_concurrency")


@dataclass(frozen=True)
class Settings:
    """The node's run-time parameters, validated together."""

    database: str | list[str] | tuple[str, ...]  # one store, or several in priority order
    time: str
    method: str
    time_interpolation: str
    follow_stamp: bool
    origin_latitude: float
    origin_longitude: float
    geodesy: str
    frame_convention: str
    frame_id: str
    cache_mb: int = 512
    tile_wait_s: float = 0.25
    prefetch_lead_m: float = 5000.0
    read_concurrency: int = DEFAULT_CONCURRENCY

    def check(self) -> None:
        """Raise ConfigError naming the first value that is wrong."""
        for name, value, allowed in (("method", self.method, METHODS),
                                     ("time_interpolation", self.time_interpolation,
                                      TIME_INTERPOLATIONS),
                                     ("geodesy", self.geodesy, GEODESY_MODELS),
                                     ("frame_convention", self.frame_convention,
                                      FRAME_CONVENTIONS)):
            if value not in allowed:
                raise ConfigError(f"{name} {value!r} is not one of {', '.join(allowed)}")
        if not self.frame_id:
            raise ConfigError("frame_id must not be empty")
        if self.follow_stamp and self.time_interpolation != "linear":
            raise ConfigError("follow_stamp needs time_interpolation 'linear' (the field's "
                              "time then advances with the poses' stamps)")
        if self.cache_mb < 16:
            raise ConfigError(f"cache_mb {self.cache_mb} is below 16 MB")
        if not 0.0 <= self.tile_wait_s <= 10.0:
            raise ConfigError(f"tile_wait_s {self.tile_wait_s} is not in 0..10 s")
        if not 0.0 <= self.prefetch_lead_m <= 1e6:
            raise ConfigError(f"prefetch_lead_m {self.prefetch_lead_m} is not in 0..1e6 m")
        check_concurrency(self.read_concurrency, "read_concurrency")
        if len(database_paths(self.database)) > 1 and self.follow_stamp:
            raise ConfigError("follow_stamp works on one database; with a list each store "
                              "answers at `time` (its own snapshot or blend)")


def database_paths(value: object) -> list[str]:
    """The ``database`` parameter as paths: a string (one store; '' the embedded default) or
    a list of strings (several stores, in priority order: the first with valid data at a
    point answers)."""
    if isinstance(value, str):
        return [value] if value else []
    if isinstance(value, (list, tuple)) and all(isinstance(p, str) for p in value):
        if any(not p.strip() for p in value):
            raise ConfigError(f"database {list(value)!r}: an empty name in the list; give "
                              "each store's path or URL")
        check_distinct(list(value))
        return list(value)
    raise ConfigError(f"database {value!r} is neither a path nor a list of paths")


class Layers:
    """Several open stores served together (``database`` a list): closed together."""

    def __init__(self, paths: list[str], budget: MemoryBudget,
                 concurrency: int | None = None) -> None:
        self.path = tuple(paths)
        self.sources: list = []
        try:
            for p in paths:
                self.sources.append(open_source(p, budget=budget, concurrency=concurrency))
        except BaseException:
            self.close()
            raise

    def times(self) -> list[list[str]]:
        """Each store's snapshot times."""
        return [s.times() for s in self.sources]

    def close(self) -> None:
        for s in self.sources:
            s.close()


def check_layers(serving: Serving) -> tuple[str, str]:
    """:meth:`Serving.check` of several stores: each file's identity and snapshots."""
    layers = serving.db
    known = serving.identity  # None: the files could not be read when they were opened
    assert isinstance(layers, Layers) and isinstance(serving.field, LayeredField)
    for k, path in enumerate(layers.path):
        try:
            if not is_url(path) and file_identity(path) != (known[k] if known else None):
                return "changed", f"{path} was replaced by another file"
        except OSError as exc:
            return "fault", f"{path}: the database cannot be read ({exc}); serving what was loaded"
    try:
        for f in serving.field.fields:
            for _, t, token in f.parts:
                source = f.tables.source if hasattr(f, "tables") else f.tiles.source
                if source.change_token(t) != token:
                    return "changed", f"snapshot {t} was replaced in {source.name}"
        if layers.times() != serving.times:
            return "changed", "the snapshots of " + ", ".join(layers.path) + " changed"
    except OceanCurrentError as exc:
        return "fault", f"{exc}; serving what was loaded"
    return "ok", ""


def sources_status(serving: Serving) -> list[dict]:
    """Which stores answer: each with its time and, with several, how many scalar answers
    (poses and point queries) it gave; with one, every answer is its (``answered`` None)."""
    field = serving.field
    if not isinstance(field, LayeredField):
        return [{"database": serving.settings.database, "time": field.time, "answered": None}]
    counts = dict.fromkeys(field.names, 0)
    for f in (field, *serving._fields.values()):
        if isinstance(f, LayeredField):
            for name, n in zip(f.names, f.answered):
                counts[name] += n
    times = dict(zip(field.names, field.times))
    return [{"database": p, "time": times.get(p), "answered": counts.get(p, 0),
             "skipped": next((why for n, why in field.skipped if n == p), None)}
            for p in serving.db.path]


def file_identity(path: str) -> tuple[int, int] | None:
    """(device, inode) of a local database (the directory of an archive); None for a URL.
    Another file copied or renamed over the path has another."""
    if is_url(path):
        return None
    st = os.stat(path)
    return st.st_dev, st.st_ino


@dataclass
class Track:
    """One vehicle's last pose and look-ahead, for the prefetch of the tiles ahead of it."""

    last_pose: tuple[float, float, float] | None = None  # east, north (m), stamp (s)
    last_tile: tuple[int, int] | None = None
    last_ahead: tuple[float, float] | None = None  # where the last look-ahead was


class Serving:
    """A database, the field at the chosen time and the settings. Callbacks ``acquire`` it
    while they use it; a replaced one is ``retire``d and its database closed once no callback
    holds it any more (a database the next serving shares stays open)."""

    def __init__(self, settings: Settings, previous: Serving | None = None,
                 reopen: bool = False) -> None:
        settings.check()
        paths = database_paths(settings.database)
        path: str | tuple[str, ...] = tuple(paths) if len(paths) > 1 else \
            paths[0] if paths else ensure_default_database()
        same_budget = previous is not None and previous.settings.cache_mb == settings.cache_mb
        self.budget: MemoryBudget = previous.budget if previous is not None and same_budget \
            else MemoryBudget(settings.cache_mb * 2 ** 20)
        self.db: Layers | Source
        self.identity: tuple[int, int] | tuple[tuple[int, int] | None, ...] | None
        same_reads = previous is not None and \
            previous.settings.read_concurrency == settings.read_concurrency
        if previous is not None and previous.db.path == path and same_budget and same_reads \
                and not reopen:
            self.db = previous.db
            self.identity = previous.identity
        else:  # names a missing database
            n = settings.read_concurrency
            self.db = Layers(paths, self.budget, n) if isinstance(path, tuple) else \
                open_source(path, budget=self.budget, concurrency=n)
            try:
                self.identity = tuple(file_identity(p) for p in path) if isinstance(
                    path, tuple) else file_identity(path)
            except OSError:  # gone again already: check() will say so
                self.identity = None
        self.varying: TimeVaryingCurrent | None
        try:
            self.settings: Settings = replace(settings, database=path)
            # The method parameter was checked by settings.check(): parsed once, here; below,
            # the Method is taken as it is.
            self.method: Method = parse_method(settings.method)
            s = self.settings
            self.field = self._field(s.time or None)
            self.field.prepare(self.method)
            # follow_stamp: a pose's current is taken at `time` + (its stamp - the first stamp).
            self.varying = open_current(self.db, "linear", budget=self.budget) \
                if s.follow_stamp and not isinstance(self.db, Layers) else None  # see check()
            self.start_epoch = epoch_seconds(self.field.time)
            offset_to_geographic(s.origin_latitude, s.origin_longitude, 0.0, 0.0, s.geodesy)
        except BaseException:
            if previous is None or self.db is not previous.db:
                self.db.close()
            raise
        self.times = self.db.times()
        self.first_stamp: float | None = None
        # On an archive: a worker loads the tiles ahead of the vehicle (and the one a pose
        # needs, which waits for it at most tile_wait_s).
        tiles = self.varying.tiles if self.varying is not None and hasattr(
            self.varying, "tiles") else \
            self.field.tiles if isinstance(self.field, Field) and self.varying is None \
            else None
        self.prefetch = Prefetcher(tiles, self.settings.prefetch_lead_m) if tiles else None
        # Each vehicle's track (by name; "" the single pair): the tiles ahead of each are read.
        self.tracks: dict[str, Track] = {}
        self._fields: dict[str, Field | LayeredField] = {}
        self._users = 0
        self._retired = False
        self._closed = False
        self._lock = threading.Lock()

    def check(self) -> tuple[str, str]:
        """Whether what is served is still what the database holds: ``("ok", "")``,
        ``("changed", why)`` (another file at the path, a snapshot replaced or added: build
        a new serving to switch to it) or ``("fault", why)`` (the file gone or unreadable:
        keep serving what is loaded, and say so)."""
        path = self.settings.database
        if isinstance(self.db, Layers):
            return check_layers(self)
        assert isinstance(path, str) and not isinstance(self.field, LayeredField)  # one store
        if not is_url(path):
            try:
                now = file_identity(path)
            except FileNotFoundError:
                return "fault", f"{path}: the database is gone; serving what was loaded"
            except OSError as exc:
                return "fault", (f"{path}: the database cannot be read ({exc.strerror}); "
                                 "serving what was loaded")
            if now != self.identity:
                return "changed", f"{path} was replaced by another file"
            if not os.access(path, os.R_OK):
                return "fault", (f"{path}: the database is not readable; serving what was "
                                 "loaded")
        try:
            for _, t, token in self.field.parts:
                if self.db.change_token(t) != token:
                    return "changed", f"snapshot {t} was replaced in {path}"
            if self.db.times() != self.times:
                return "changed", f"the snapshots of {path} changed"
        except OceanCurrentError as exc:
            return "fault", f"{exc}; serving what was loaded"
        return "ok", ""

    def _field(self, time: str | None) -> Field | LayeredField:
        """The field at ``time`` (:func:`open_field`: whole on the SQLite store, tile by tile
        on an archive, in its chunks' tiles, so that a global archive is served in the memory
        budget)."""
        mode = self.settings.time_interpolation
        if isinstance(self.db, Layers):  # several stores: the first with a value answers
            return layered_field(self.db.sources, time, time_interpolation=mode,
                                 budget=self.budget)
        return open_field(self.db, time, time_interpolation=mode, method=self.method,
                          budget=self.budget)

    def field_for(self, time: str) -> Field | LayeredField:
        """The field of a service request's ``time`` ('' is the node's)."""
        if not time:
            return self.field
        found = self._fields.get(time)
        if found is None:
            found = self._field(time)
            if len(self._fields) >= 16:
                self._fields.pop(next(iter(self._fields)))
            self._fields[time] = found
        return found

    def _parts(self, epoch: float | None) -> tuple[list[tuple[str, object]],
                                                   list[tuple[str, object]]]:
        """(times now, times ahead) with their tokens: the field's parts, or with
        follow_stamp the bracket at ``epoch`` and the next snapshot after it."""
        if epoch is None:
            assert isinstance(self.field, Field) and self.field.tiles is not None
            return [(t, tok) for _, t, tok in self.field.parts], []
        v = self.varying
        assert v is not None
        from ocean_current_core.times import blend
        now = [t for _, t in blend(v.times, v.epochs, epoch, v.source.name)]
        k = v.times.index(now[-1])
        nxt = v.times[k + 1:k + 2]
        return [(t, v.tokens[t]) for t in now], [(t, v.tokens[t]) for t in nxt]

    def tile_ready(self, lat: float, lon: float, east: float, north: float,
                   stamp: float, epoch: float | None = None, vehicle: str = ""
                   ) -> tuple[int, int] | None:
        """On an archive: None when the pose's tile is loaded, else the tile that is not
        (asked for first, never waited for here: the node parks the pose, at most
        tile_wait_s); and the tiles ahead along the direction of
        travel requested from the prefetch worker, when the tile changes or the vehicle has
        moved a quarter of the lead (each vehicle, by name, on its own track; one worker and
        one memory budget for all). With follow_stamp, the snapshot after the current
        bracket is read ahead too (the next time step before it is needed)."""
        assert self.prefetch is not None
        s = self.settings
        tiles = self.prefetch.tiles
        i, j, _, _ = tiles.grid.locate_scalar(lat, lon)
        tile = tiles.tile_index(i, j)
        now, later = self._parts(epoch)
        parts = [(1.0, t, tok) for t, tok in now + later]
        for t, tok in later:
            self.prefetch.request((t, tok, self.method, *tile))
        ready = all(self.prefetch.ready((t, tok, self.method, *tile), 0.0) for t, tok in now)
        track = self.tracks.get(vehicle)
        if track is None:
            track = self.tracks[vehicle] = Track()
        moved = track.last_ahead is None or math.hypot(
            east - track.last_ahead[0], north - track.last_ahead[1]) >= 0.25 * s.prefetch_lead_m
        if track.last_pose is not None and (tile != track.last_tile or moved):
            pe, pn, pt = track.last_pose
            dt = stamp - pt
            ve, vn = ((east - pe) / dt, (north - pn) / dt) if dt > 0 else (0.0, 0.0)
            self.prefetch.ahead([t for _, t, _ in parts], [tok for _, _, tok in parts],
                                self.method, s.origin_latitude, s.origin_longitude, east, north,
                                ve, vn, s.geodesy)
            track.last_ahead = (east, north)
        track.last_tile, track.last_pose = tile, (east, north, stamp)
        return None if ready else tile

    def tile_stats(self) -> dict | None:
        """Tiles read, failed reads and tiles waiting for a retry (None: not tiled)."""
        sets = [f.tiles for f in (self.field, *self._fields.values())
                if isinstance(f, Field) and f.tiles is not None]
        if self.varying is not None and hasattr(self.varying, "tiles"):
            sets.append(self.varying.tiles)
        if not sets:
            return None
        return {k: sum(t.stats()[k] for t in sets) for k in sets[0].stats()}

    def acquire(self) -> Serving:
        with self._lock:
            self._users += 1
        return self

    def release(self) -> None:
        with self._lock:
            self._users -= 1
            close = self._retired and self._users == 0
        if close:
            self._close()

    def retire(self, successor: Serving | None) -> None:
        """This serving is replaced by ``successor``: close its database when unused."""
        with self._lock:
            self._retired = True
            self._keep_db = successor is not None and successor.db is self.db
            close = self._users == 0
        if close:
            self._close()

    def _close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self.prefetch is not None:
            self.prefetch.close()
        if not getattr(self, "_keep_db", False):
            self.db.close()

    @property
    def db_closed(self) -> bool:
        return self._closed and not getattr(self, "_keep_db", False)


def build(settings: Settings, previous: Serving | None, reopen: bool = False
          ) -> tuple[Serving | None, str, bool]:
    """A new serving state, or (None, why not, whether the failure is a fault of ours rather
    than of the settings): a parameter change and a database switch are refused alike, and
    the node serves on with what it has."""
    try:
        return Serving(settings, previous, reopen=reopen), "", False
    except (OceanCurrentError, TypeError) as exc:
        return None, str(exc), False
    except Exception as exc:  # noqa: BLE001 - never a dead parameter service
        return None, f"{type(exc).__name__}: {exc}", True


def follow_database(serving: Serving) -> tuple[Serving | None, str, str]:
    """Once a second: (a serving of the changed database to switch to, or None; the fault to
    report, or ""; why it changed). See :meth:`Serving.check`."""
    kind, why = serving.check()
    if kind != "changed":
        return None, why if kind == "fault" else "", ""
    new, reason, _ = build(serving.settings, serving, reopen=True)
    if new is None:
        return None, f"{why}, but it cannot be served ({reason}); serving what was loaded", ""
    new.first_stamp = serving.first_stamp  # follow_stamp goes on where it was
    return new, "", why
