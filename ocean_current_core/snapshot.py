"""A snapshot: one time step of the current field as arrays in memory, and regions of it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Region:
    """A block of whole columns: latitude rows ``j0:j1`` and longitude columns ``i0:i1``
    (half-open, grid indices), every depth level. A tile of the grid."""

    j0: int
    j1: int
    i0: int
    i1: int

    @classmethod
    def whole(cls, n_lat: int, n_lon: int) -> Region:
        """The region of every column of an ``n_lat`` x ``n_lon`` grid."""
        return cls(0, n_lat, 0, n_lon)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the region."""
        return self.j1 - self.j0, self.i1 - self.i0

    def check(self, n_lat: int, n_lon: int) -> Region:
        """This region, if it lies inside a grid of ``n_lat`` x ``n_lon`` columns."""
        if not (0 <= self.j0 < self.j1 <= n_lat and 0 <= self.i0 < self.i1 <= n_lon):
            raise ValueError(f"region {self} is not inside a grid of {n_lat} x {n_lon} columns")
        return self


@dataclass(frozen=True)
class Snapshot:
    """The current at one time.

    On a regular grid ``lon`` (degrees east, ascending, may exceed 180) and ``lat`` (degrees
    north, ascending) are 1-D axes; on a curvilinear grid both are 2-D ``(rows, columns)``
    arrays of the points' positions. ``depth`` (metres, positive down) is a 1-D ascending axis
    shared by every column (z-levels) or a ``(level, rows, columns)`` array of each column's own
    level depths, ascending down each column (terrain-following s-levels). ``u`` (east) and
    ``v`` (north) in m/s with shape ``(level, rows, columns)`` and NaN where the cell is
    invalid. ``time`` is ISO 8601 UTC. ``region`` says which block of its source's grid it
    holds (None: the whole grid). ``held_above``: whether the shallowest level is the model's
    top level, so that its value is held up to the surface (False for a file that kept only
    deeper levels: above them nothing is known).
    """

    time: str
    lon: np.ndarray
    lat: np.ndarray
    depth: np.ndarray
    u: np.ndarray
    v: np.ndarray
    source: str = ""
    snapshot_id: int = 0
    region: Region | None = None
    held_above: bool = True

    @property
    def curvilinear(self) -> bool:
        """Whether the positions are 2-D (a curvilinear grid)."""
        return self.lon.ndim == 2

    @property
    def column_depths(self) -> bool:
        """Whether each column has its own level depths (s-levels)."""
        return self.depth.ndim == 3

    @property
    def shape(self) -> tuple[int, int, int]:
        """(depth, lat, lon) sizes."""
        return self.u.shape

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays."""
        return int(self.u.nbytes + self.v.nbytes + self.lon.nbytes + self.lat.nbytes
                   + self.depth.nbytes)

    def cut(self, region: Region) -> Snapshot:
        """The block ``region`` of this (whole) snapshot, as a snapshot of its own."""
        ny, nx = self.u.shape[1:]
        region.check(ny, nx)
        rows, cols = slice(region.j0, region.j1), slice(region.i0, region.i1)
        if self.curvilinear:
            lon, lat = self.lon[rows, cols], self.lat[rows, cols]
        else:
            lon, lat = self.lon[cols], self.lat[rows]
        depth = self.depth[:, rows, cols] if self.column_depths else self.depth
        return replace(self, lon=np.ascontiguousarray(lon), lat=np.ascontiguousarray(lat),
                       depth=np.ascontiguousarray(depth),
                       u=np.ascontiguousarray(self.u[:, rows, cols]),
                       v=np.ascontiguousarray(self.v[:, rows, cols]), region=region)
