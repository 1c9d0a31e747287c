"""The source protocol: what the field reads the current through.

A source is anything that holds snapshots in time: the SQLite store
(:class:`~ocean_current_core.store.CurrentDatabase`) today, a chunked archive next. The field
never asks for more than it needs: how it is best read (``tile``: whole, or by tiles), the
times, the bracket around an instant, a change token, the grid's axes, and a **region** (a
block of whole columns, a tile) of one snapshot; a whole snapshot is the region that covers
the grid.

What a source guarantees (the field and the methods rely on it, and check none of it on the
query path):

* axes ascending: longitude (degrees east, may exceed 180 but spans less than 360), latitude
  (degrees north), depth (metres, positive down, from the shallowest level);
* velocities in m/s, ``u`` eastward and ``v`` northward, shape ``(depth, lat, lon)``;
* NaN where a cell is invalid (land, below the seabed, fill), in ``u`` and ``v`` alike;
* whole columns: a region holds every depth level of its columns, so that per-column fits are
  the same as on the whole grid;
* times: ISO 8601 UTC keys (``YYYY-MM-DDTHH:MM:SSZ``), ascending; a token that changes when a
  snapshot is replaced, so that what was precomputed from the old one is not used for the new.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Protocol, runtime_checkable
from collections.abc import Hashable

import numpy as np

from .snapshot import Region, Snapshot


def location(source: CurrentSource) -> str:
    """Where a source is, the same from any working directory: its URL, or its absolute path
    (what caches key on, and what a task on another process opens)."""
    return path_location(source.name)


def is_url(name: str) -> bool:
    """Whether a store's name is a URL (``scheme://...``: http(s), s3, ...) rather than a
    local path: the one place that decides it."""
    return "://" in name


def path_location(name: str) -> str:
    """A store's name (a path or a URL) as :func:`location` gives it: the URL as it is, a path
    made absolute."""
    return name if is_url(name) else os.path.abspath(name)


@dataclass(frozen=True)
class GridAxes:
    """The axes of a snapshot's grid, without its data: what a region is cut from. On a
    curvilinear grid ``lon``/``lat`` are 2-D positions; with s-levels ``depth`` holds each
    column's own level depths ``(levels, rows, columns)``."""

    lon: np.ndarray
    lat: np.ndarray
    depth: np.ndarray

    @property
    def curvilinear(self) -> bool:
        """Whether the positions are 2-D."""
        return self.lon.ndim == 2

    @property
    def shape(self) -> tuple[int, int, int]:
        """(levels, rows, columns)."""
        ny, nx = self.lon.shape if self.curvilinear else (self.lat.size, self.lon.size)
        return (self.depth.shape[0] if self.depth.ndim == 3 else self.depth.size), ny, nx

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(south, north, west, east) in degrees, longitudes as the grid holds them."""
        if self.curvilinear:
            return (float(self.lat.min()), float(self.lat.max()), float(self.lon.min()),
                    float(self.lon.max()))
        return float(self.lat[0]), float(self.lat[-1]), float(self.lon[0]), float(self.lon[-1])

    @property
    def whole(self) -> Region:
        """The region that covers the whole grid."""
        return Region.whole(*self.shape[1:])

    def region_of_box(self, lat0: float, lat1: float, lon0: float, lon1: float) -> Region:
        """The smallest region whose columns enclose the box: from the last node at or below
        each lower bound to the first node at or above each upper bound, so that every point
        of the box has its four corners in it. On a curvilinear grid: the index box of the
        points within a cell's size of the box, one more row and column around."""
        if self.curvilinear:
            return self._curvilinear_box(lat0, lat1, lon0, lon1)
        j0 = max(int(np.searchsorted(self.lat, lat0, side="right")) - 1, 0)
        j1 = min(int(np.searchsorted(self.lat, lat1, side="left")) + 1, self.lat.size)
        i0 = max(int(np.searchsorted(self.lon, lon0, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(self.lon, lon1, side="left")) + 1, self.lon.size)
        return Region(j0, max(j1, j0 + 1), i0, max(i1, i0 + 1))

    def _curvilinear_box(self, lat0: float, lat1: float, lon0: float, lon1: float) -> Region:
        lon, lat = self.lon, self.lat
        ny, nx = lon.shape
        cell = max(float(np.max(np.abs(np.diff(lat, axis=a)))) for a in (0, 1)
                   if lat.shape[a] > 1) if lat.size > 1 else 0.0
        cell_lon = max(float(np.max(np.abs((np.diff(lon, axis=a) + 180) % 360 - 180)))
                       for a in (0, 1) if lon.shape[a] > 1) if lon.size > 1 else 0.0
        mid = 0.5 * (lon0 + lon1)
        x = mid + (lon - mid + 180.0) % 360.0 - 180.0
        near = (lat >= lat0 - cell) & (lat <= lat1 + cell) & (x >= lon0 - cell_lon) & \
            (x <= lon1 + cell_lon)
        if not near.any():
            return self.whole
        rows, cols = np.nonzero(near.any(axis=1))[0], np.nonzero(near.any(axis=0))[0]
        return Region(max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, ny),
                      max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, nx))


@runtime_checkable
class CurrentSource(Protocol):
    """Snapshots in time, read a region at a time (see the module docstring)."""

    @property
    def name(self) -> str:
        """What to call the source in messages (a path or a URL)."""
        ...

    @property
    def tile(self) -> tuple[int, ...] | None:
        """How the source is best served: ``(rows, columns)`` of the tiles it is read by (an
        archive's chunks: the field reads and precomputes only the tiles its queries need),
        or None to be read whole (the SQLite store holds a snapshot as one blob)."""
        ...

    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        ...

    def resolve_time(self, time: str | None) -> str:
        """The one snapshot that a user's ``time`` names (None: the first)."""
        ...

    def bracket(self, instant: str) -> tuple[tuple[str, float], tuple[str, float]]:
        """The snapshots just before/at and just after ``instant``, with their epochs."""
        ...

    def change_token(self, time: str) -> Hashable:
        """A value that changes when snapshot ``time`` is replaced."""
        ...

    def grid(self, time: str) -> GridAxes:
        """The axes of snapshot ``time`` (no data read)."""
        ...

    def read_region(self, time: str, region: Region) -> Snapshot:
        """The columns of ``region`` of snapshot ``time``."""
        ...

    def snapshot(self, time: str | None = None) -> Snapshot:
        """A whole snapshot (the region that covers the grid)."""
        ...
