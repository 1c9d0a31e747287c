"""Tiles, not snapshots: a field that reads and precomputes only the tiles its queries need.

The grid is cut into tiles of ``(rows, columns)`` whole columns (every depth level, so that the
per-column fits are the whole grid's). A tile's interpolator is built on the tile plus a halo of
one column to the east and one row to the north: every cell whose south-west corner lies in the
tile is then whole inside it, and its answers equal those on the whole grid (tested to 1e-12).
On a global grid the seam cell, between the last longitude and the first, is a two-column tile
of its own. Tiles and their tables live in the one memory budget, least recently used evicted.
"""

from __future__ import annotations

import time as time_module
from contextlib import AbstractContextManager
from collections.abc import Hashable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import DatabaseError, InvalidQueryError
from .field import TimeVaryingCurrent, field_parts
from .curvilinear import grid_of
from .interpolation import Interpolator, Method, parse_method, query_arrays, query_scalars
from .memory import MemoryBudget, default_budget
from .snapshot import Region, Snapshot
from .source import CurrentSource, location
from .times import blend

_SCALARS = (float, int, np.float64, np.float32, np.int64)
SEAM = -1  # the tile column of a global grid's seam cell
# On demand, these methods take only the values of levels valid in both u and v, converted
# as they are read (columns.linear_rows_at; spline's and pchip's derivatives and Hermite rows,
# interpolation.fits and .hermite): their tiles can be read as stored (float32), half the
# memory, and need no masking.
COMPACT_METHODS = frozenset({"trilinear", "nearest", "spline", "pchip"})


class TileSet:
    """The tiles of one source's grid and their interpolators (in a memory budget)."""

    def __init__(self, source: CurrentSource, time: str, tile: tuple[int, ...],
                 budget: MemoryBudget | None = None, on_demand: bool = False) -> None:
        if len(tile) != 2 or tile[0] < 1 or tile[1] < 1:
            raise InvalidQueryError(f"a tile must be at least 1 x 1 columns (got {tile})")
        self.source = source
        self.budget = budget or getattr(source, "budget", None) or default_budget()
        self.axes = source.grid(time)
        self.grid = grid_of(self.axes.lon, self.axes.lat)
        self.ty, self.tx = tile
        self.ny, self.nx = self.axes.shape[1:]
        self.park = self.grid.corner_positions_scalar(0, 0)[0]  # a point inside, for NaN in
        self._name = location(source)
        self.reads = 0
        self.read_failures = 0
        # A tile whose read failed is retried with backoff: 0.5 s, doubling, at most 30 s.
        self._failed: dict[tuple, tuple[float, float]] = {}
        self.timings = {"read_s": 0.0, "precompute_s": 0.0}  # spent on misses, for benchmarks
        self.tile_bytes = 0  # the largest tile (data and tables) loaded: what a read-ahead costs
        self.on_demand = on_demand  # interpolators fit the columns queried only (see Tables)

    def region(self, tj: int, ti: int) -> Region:
        """Tile (tj, ti) with its halo (one row north, one column east, where there are)."""
        return Region(tj * self.ty, min((tj + 1) * self.ty + 1, self.ny),
                      ti * self.tx, min((ti + 1) * self.tx + 1, self.nx))

    def tile_of(self, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tj, ti) of cells (i, j); the seam cell of a global grid is tile column SEAM."""
        ti = i // self.tx
        if self.grid.periodic:
            ti = np.where(i == self.nx - 1, SEAM, ti)
        return j // self.ty, ti

    @staticmethod
    def keys(tj: np.ndarray, ti: np.ndarray) -> np.ndarray:
        """One int64 per tile (tj, ti), the seam's column included, for grouping points."""
        return (tj.astype(np.int64) << 32) + (ti.astype(np.int64) + 1)

    @staticmethod
    def from_key(key: int) -> tuple[int, int]:
        """The (tj, ti) of a :meth:`keys` value."""
        return int(key >> 32), int(key & 0xFFFFFFFF) - 1

    def tile_index(self, i: int, j: int) -> tuple[int, int]:
        """(tj, ti) of one cell."""
        ti = SEAM if (self.grid.periodic and i == self.nx - 1) else i // self.tx
        return j // self.ty, ti

    def _key(self, time: str, token: Hashable, method: Method, tj: int, ti: int,
             on_demand: bool | None) -> tuple:
        """The budget's key of that tile's interpolator, on demand or not (None: as the tile
        set was made)."""
        lazy = self.on_demand if on_demand is None else on_demand
        return ("tile", self._name, time, token, method, self.ty, self.tx, tj, ti) + \
            (("on demand",) if lazy else ())

    def is_loaded(self, time: str, token: Hashable, method: Method, tj: int, ti: int,
                  on_demand: bool | None = None) -> bool:
        """Whether that tile's interpolator (on demand or not, as :meth:`interpolator` takes
        ``on_demand``) is in the memory budget."""
        return self.budget.contains(self._key(time, token, method, tj, ti, on_demand))

    def demote(self, time: str, token: Hashable, method: Method, tj: int, ti: int,
               on_demand: bool | None = None) -> None:
        """That tile's interpolator made the first to leave the memory budget (see
        :meth:`~ocean_current_core.memory.MemoryBudget.demote`)."""
        self.budget.demote(self._key(time, token, method, tj, ti, on_demand))

    def interpolator(self, time: str, token: Hashable, method: Method, tj: int,
                     ti: int, on_demand: bool | None = None) -> Interpolator:
        """The interpolator of tile (tj, ti) of snapshot ``time`` with ``method``, on demand
        or not as ``on_demand`` says (None: as the tile set was made)."""
        lazy = self.on_demand if on_demand is None else on_demand
        key = self._key(time, token, method, tj, ti, lazy)
        found = self.budget.get(key)
        if found is not None:
            return found
        now = time_module.monotonic()
        failed = self._failed.get((time, tj, ti))
        if failed is not None and now < failed[0]:
            raise DatabaseError(f"{self.source.name}: tile ({tj}, {ti}) of {time} could not be "
                                f"read; retrying in {failed[0] - now:.1f} s")
        t0 = time_module.perf_counter()
        try:
            snap = self.read(time, tj, ti, compact=lazy and method in COMPACT_METHODS)
        except DatabaseError:
            self.read_failures += 1
            delay = min(2 * failed[1], 30.0) if failed else 0.5
            self._failed[(time, tj, ti)] = (now + delay, delay)
            raise
        self._failed.pop((time, tj, ti), None)
        self.reads += 1
        t1 = time_module.perf_counter()
        interp = Interpolator(snap, method, on_demand=lazy)
        self.timings["read_s"] += t1 - t0
        self.timings["precompute_s"] += time_module.perf_counter() - t1
        self.tile_bytes = max(self.tile_bytes, interp.nbytes + snap.nbytes)
        interp.count_in(self.budget, key, snap.nbytes)
        return interp

    def read(self, time: str, tj: int, ti: int, compact: bool = False) -> Snapshot:
        """The data of tile (tj, ti) of snapshot ``time``, with its halo (no budget, no
        retry: :meth:`interpolator` adds those); ``compact``: as stored where the source can
        (an archive's float32: ``read_region_compact``), for interpolators that convert what
        they read (:data:`COMPACT_METHODS` on demand)."""
        if ti == SEAM:
            return self._seam(time, tj)
        compact_read = getattr(self.source, "read_region_compact", None) if compact else None
        if compact_read is not None:
            return compact_read(time, self.region(tj, ti))
        return self.source.read_region(time, self.region(tj, ti))

    def read_ahead(self, time: str, tj: int, ti: int) -> list[tuple]:
        """Start reading tile (tj, ti) of ``time`` for a later :meth:`read` of it, where the
        source can (an archive: its chunks read and decoded on zarr's I/O loop meanwhile);
        the keys of what was started, for :meth:`discard_ahead`."""
        start = getattr(self.source, "read_ahead", None)
        if start is None:
            return []
        if ti == SEAM:
            rows = self.region(tj, 0)
            return start(time, Region(rows.j0, rows.j1, self.nx - 1, self.nx)) + \
                start(time, Region(rows.j0, rows.j1, 0, 1))
        return list(start(time, self.region(tj, ti)))

    @staticmethod
    def read_ahead_together() -> AbstractContextManager:
        """Within it, :meth:`read_ahead` of several tiles starts their reads at its end, all
        together (chunks side by side read at once: :func:`.archive.fetch.started_together`)."""
        from .archive.fetch import started_together
        return started_together()

    @staticmethod
    def discard_ahead(keys: list[tuple]) -> None:
        """Forget what :meth:`read_ahead` started under ``keys`` and no read took."""
        if keys:
            from .archive.fetch import discard_ahead
            discard_ahead(keys)

    def stats(self) -> dict[str, int]:
        """Tiles read, reads that failed, tiles waiting for a retry."""
        return {"tiles_read": self.reads, "read_failures": self.read_failures,
                "tiles_retrying": len(self._failed)}

    def _seam(self, time: str, tj: int) -> Snapshot:
        """The cell between the last longitude and the first (+360) of a global grid."""
        rows = self.region(tj, 0)
        west = self.source.read_region(time, Region(rows.j0, rows.j1, self.nx - 1, self.nx))
        east = self.source.read_region(time, Region(rows.j0, rows.j1, 0, 1))
        return replace(west, lon=np.array([west.lon[0], east.lon[0] + 360.0]),
                       u=np.concatenate([west.u, east.u], axis=2),
                       v=np.concatenate([west.v, east.v], axis=2), region=None)


class TiledField:
    """The current at one instant, read and precomputed tile by tile (see the module
    docstring); the same answers as :class:`~ocean_current_core.field.CurrentField`."""

    def __init__(self, tiles: TileSet, parts: list[tuple[float, str]], time: str) -> None:
        self.tiles = tiles
        self.time = time
        self.parts = [(w, t, tiles.source.change_token(t)) for w, t in parts]

    def _interps(self, method: Method, tj: int, ti: int) -> list[tuple[float, Interpolator]]:
        return [(w, self.tiles.interpolator(t, tok, method, tj, ti))
                for w, t, tok in self.parts]

    def prepare(self, method: Method | str) -> None:
        """Parse the method now (tiles are built at their first query)."""
        parse_method(method)

    def velocity(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                 method: Method | str = Method.SPLINE) -> tuple[Any, Any]:
        """As :meth:`CurrentField.velocity`: floats (raising where invalid) for scalars,
        arrays (NaN where invalid) for arrays; a name is parsed (the public API's edge)."""
        method = parse_method(method)
        if np.ndim(lat) == 0 and np.ndim(lon) == 0 and np.ndim(depth) == 0:
            return self._velocity_scalar(*query_scalars(lat, lon, depth), method)
        return self._velocity_arrays(*query_arrays(lat, lon, depth), method)

    def _velocity_scalar(self, la: float, lo: float, z: float,
                         method: Method) -> tuple[float, float]:
        i, j, _, _ = self.tiles.grid.locate_scalar(la, lo)
        tj, ti = (int(x[0]) for x in self.tiles.tile_of(np.array([i]), np.array([j])))
        u = v = 0.0
        for w, interp in self._interps(method, tj, ti):
            a, b = interp.velocity_scalar(la, lo, z)
            u, v = u + w * a, v + w * b
        return u, v

    def _velocity_arrays(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                         method: Method) -> tuple[np.ndarray, np.ndarray]:
        la, lo, z = query_arrays(lat, lon, depth)
        shape = la.shape
        la, lo, z = la.ravel(), lo.ravel(), z.ravel()
        u = np.full(la.size, np.nan)
        v = np.full(la.size, np.nan)
        finite = np.isfinite(la) & np.isfinite(lo) & np.isfinite(z)
        i, j, _, _, ok = self.tiles.grid.locate(np.where(finite, la, self.tiles.park[0]),
                                                np.where(finite, lo, self.tiles.park[1]))
        ok &= finite
        tj, ti = self.tiles.tile_of(i, j)
        key = TileSet.keys(tj, ti)
        for k in np.unique(key[ok]):
            sel = np.nonzero(ok & (key == k))[0]
            a_tj, a_ti = TileSet.from_key(k)
            uu = vv = None
            for w, interp in self._interps(method, a_tj, a_ti):
                a, b = interp.velocity(la[sel], lo[sel], z[sel])
                uu = w * a if uu is None else uu + w * a
                vv = w * b if vv is None else vv + w * b
            u[sel], v[sel] = uu, vv
        return u.reshape(shape), v.reshape(shape)


def tiled_field(source: CurrentSource, time: str | None = None, *,
                time_interpolation: str = "none", tile: tuple[int, ...] = (64, 64),
                budget: MemoryBudget | None = None, on_demand: bool = False) -> TiledField:
    """The :class:`TiledField` of ``source`` at ``time`` (as ``current_field``)."""
    parts, instant = field_parts(source, time, time_interpolation)
    return TiledField(TileSet(source, parts[0][1], tile, budget, on_demand), parts, instant)


class TiledTimeVaryingCurrent(TimeVaryingCurrent):
    """:class:`TimeVaryingCurrent` read tile by tile: only the tile under the point (and its
    bracket in time) is held, the rest lives in the memory budget. A run sees each snapshot
    as it was when the run started (its slot or row id then)."""

    def __init__(self, source: CurrentSource, time_interpolation: str = "linear",
                 time: str | None = None, budget: MemoryBudget | None = None,
                 tile: tuple[int, ...] = (64, 64)) -> None:
        super().__init__(source, time_interpolation, time, budget)
        self.tiles = TileSet(source, self.times[0], tile, self.tables.budget)

    def _parts_at(self, lat: float, lon: float, epoch: float,
                  method: Method) -> list[tuple[float, Interpolator]]:
        pairs = [(1.0, self._fixed)] if self._fixed is not None else \
            blend(self.times, self.epochs, epoch, self.source.name)
        i, j, _, _ = self.tiles.grid.locate_scalar(lat, lon)
        tj, ti = (int(x[0]) for x in self.tiles.tile_of(np.array([i]), np.array([j])))
        key = (method, tj, ti, *(t for _, t in pairs))
        if key != self._key:
            self._interps = [self.tiles.interpolator(t, self.tokens[t], method, tj, ti)
                             for _, t in pairs]
            self._key = key
        return [(w, interp) for (w, _), interp in zip(pairs, self._interps)]

    def velocity(self, lat: float, lon: float, depth: float, epoch: float,
                 method: Method) -> tuple[float, float]:
        """(u, v) m/s at ``epoch`` (seconds since 1970); raises where the point is invalid."""
        u = v = 0.0
        for w, interp in self._parts_at(lat, lon, epoch, method):
            a, b = interp.velocity_scalar(lat, lon, depth)
            u, v = u + w * a, v + w * b
        return u, v

    def bottom(self, lat: float, lon: float, epoch: float, method: Method) -> float:
        """The deepest depth (m) with a value at (lat, lon) and ``epoch``."""
        return min(i.column_bottom(lat, lon) for _, i in self._parts_at(lat, lon, epoch, method))


def time_varying(source: CurrentSource, time_interpolation: str = "linear",
                 time: str | None = None, budget: MemoryBudget | None = None
                 ) -> TimeVaryingCurrent:
    """A :class:`TimeVaryingCurrent`, tile by tile where the source is served by tiles (its
    ``tile``)."""
    if source.tile is not None:
        return TiledTimeVaryingCurrent(source, time_interpolation, time, budget,
                                       tile=source.tile)
    return TimeVaryingCurrent(source, time_interpolation, time, budget)


__all__: Sequence[str] = ["SEAM", "TileSet", "TiledField", "TiledTimeVaryingCurrent",
                          "tiled_field", "time_varying"]
