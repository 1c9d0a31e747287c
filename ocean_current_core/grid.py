"""The horizontal grid as an interface: locate a point -> its cell's indices and weights.

Both query paths of every method (vectorised and scalar) find their cell through a grid; the
methods never look at coordinates themselves. :class:`RegularGrid` (1-D ascending longitudes
and latitudes, global ones wrapping in longitude) is today's implementation; a curvilinear
grid (:mod:`.curvilinear`) implements the same things: ``locate`` (arrays), ``locate_scalar``
(one point, raising where it is outside), ``corner_positions`` (for the nearest-column
distances) and ``outside_reasons``.

A cell is ``(i, j)`` .. ``(i + 1, j + 1)`` in index space; ``fx``, ``fy`` in [0, 1] are the
point's coordinates in the cell, so the bilinear weights are ``(1-fx)(1-fy)``, ``fx(1-fy)``,
``(1-fx)fy``, ``fx fy`` for the corners ``(i, j)``, ``(i+1, j)``, ``(i, j+1)``, ``(i+1, j+1)``.
The east neighbour of the last column is the first on a global grid, itself otherwise.
"""

from __future__ import annotations

import bisect
from typing import Protocol

import numpy as np

from .errors import GridError, OutOfDomainError

# A point this close to a bound is on it (a user types -0.4583333 for a bound stored as float32
# -0.458333313); also how close to a single-node axis a query must be.
EDGE_TOL_DEG = 1e-6
# (i, j, fx, fy, ok) of arrays of points
Location = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def short(x: float) -> str:
    """A number in an error message: as Python writes it, or in short form when huge."""
    return repr(float(x)) if abs(x) < 1e15 else f"{x:.6g}"


class Grid(Protocol):
    """What a method needs of a horizontal grid (see the module docstring)."""

    nx: int          # columns along i (longitude on a regular grid)
    ny: int          # rows along j
    periodic: bool   # the last column's east neighbour is the first

    def locate(self, lat: np.ndarray, lon: np.ndarray) -> Location:
        """``(i, j, fx, fy, ok)`` of arrays of points; ``ok`` False outside the grid."""
        ...

    def locate_scalar(self, lat: float, lon: float) -> tuple[int, int, float, float]:
        """``(i, j, fx, fy)`` of one point; raises OutOfDomainError naming the bound crossed."""
        ...

    def east(self, i: np.ndarray) -> np.ndarray:
        """The column index east of ``i`` (wrapping on a global grid)."""
        ...

    def corner_positions(self, i: np.ndarray, j: np.ndarray
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(lat, lon) in degrees of the corners (i,j), (i+1,j), (i,j+1), (i+1,j+1)."""
        ...

    def corner_positions_scalar(self, i: int, j: int) -> list[tuple[float, float]]:
        """The same for one cell, as plain floats."""
        ...

    def outside_reasons(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Why each point is outside: an index into the reasons (-1 inside), and the reasons."""
        ...


def _strictly_ascending(values: np.ndarray, name: str) -> np.ndarray:
    a = np.ascontiguousarray(values, dtype=np.float64)
    if a.ndim != 1 or a.size == 0:
        raise GridError(f"{name} axis must be 1-D and not empty (shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise GridError(f"{name} axis has values that are not finite")
    if a.size > 1 and not np.all(np.diff(a) > 0):
        k = int(np.argmax(~(np.diff(a) > 0))) + 1
        raise GridError(f"{name} axis must be strictly ascending ({a[k - 1]!r} then "
                             f"{a[k]!r} at index {k})")
    return a


class RegularGrid:
    """1-D ascending longitudes and latitudes, validated once here. Uniform axes are located
    by arithmetic, others by bisection; uniform longitudes that close the circle wrap."""

    def __init__(self, lon: np.ndarray, lat: np.ndarray) -> None:
        self.lon = _strictly_ascending(lon, "longitude")
        self.lat = _strictly_ascending(lat, "latitude")
        if self.lon[-1] - self.lon[0] >= 360.0:
            raise GridError(f"longitude axis spans {self.lon[-1] - self.lon[0]:g} degrees "
                                 "(360 or more)")
        if self.lat[0] < -90.0 or self.lat[-1] > 90.0:
            raise GridError(f"latitude axis leaves -90..90 ({self.lat[0]:g} .. "
                                 f"{self.lat[-1]:g})")
        self.nx, self.ny = self.lon.size, self.lat.size
        self._uniform: dict[str, tuple[float, float]] = {}
        for name, ax in (("lon", self.lon), ("lat", self.lat)):
            d = np.diff(ax)
            # np.allclose(d, d[0], rtol=0, atol=...) on finite steps, without its overhead
            # (a batch makes the grid of every tile it reads)
            if d.size and np.abs(d - d[0]).max() <= 1e-9 * max(1.0, abs(d[0])):
                self._uniform[name] = (float(ax[0]), float(d[0]))
        dlon = self._uniform.get("lon", (0.0, 0.0))[1]
        self.periodic = bool(self.nx > 2 and dlon > 0 and
                             abs(self.lon[-1] + dlon - self.lon[0] - 360.0) < 1e-6 * dlon)
        self._lon_list = self.lon.tolist()
        self._lat_list = self.lat.tolist()

    # -- arrays -------------------------------------------------------------------------------
    def shift_lon(self, lon: np.ndarray) -> np.ndarray:
        """Query longitudes (any convention) in the grid's range where they can be."""
        lo = self.lon[0]
        if lon.size and lon.min() >= lo and lon.max() < lo + 360.0:
            return lon
        x = lo + np.mod(lon - lo, 360.0)
        if not self.periodic:  # just west of the west edge: not 360 degrees east of it
            x = np.where((x > self.lon[-1] + EDGE_TOL_DEG) & (x - 360.0 >= lo - EDGE_TOL_DEG),
                         x - 360.0, x)
        return x

    def _axis(self, ax: np.ndarray, x: np.ndarray, name: str
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = ax.size
        if n == 1:
            ok = np.abs(x - ax[0]) <= EDGE_TOL_DEG
            return np.zeros(x.shape, np.intp), np.zeros(x.shape), ok
        if name == "lon" and self.periodic:  # x is in [lon0, lon0 + 360): always inside
            x0, dx = self._uniform[name]
            t = (x - x0) / dx
            i = np.floor(t)
            np.clip(i, 0, n - 1, out=i)
            return i.astype(np.intp), t - i, np.ones(x.shape, bool)
        ok = (x >= ax[0] - EDGE_TOL_DEG) & (x <= ax[-1] + EDGE_TOL_DEG)
        x = np.clip(x, ax[0], ax[-1])  # within the tolerance of a bound: on it
        if name in self._uniform:
            x0, dx = self._uniform[name]
            t = (x - x0) / dx
            i = np.floor(t)
            np.clip(i, 0, n - 2, out=i)
            return i.astype(np.intp), t - i, ok
        i = np.searchsorted(ax, x, side="right") - 1
        np.clip(i, 0, n - 2, out=i)
        return i, (x - ax[i]) / (ax[i + 1] - ax[i]), ok

    def locate(self, lat: np.ndarray, lon: np.ndarray) -> Location:
        """(i, j, fx, fy, ok) of arrays of points; ok False outside the grid."""
        x = self.shift_lon(lon)
        i, fx, okx = self._axis(self.lon, x, "lon")
        j, fy, oky = self._axis(self.lat, lat, "lat")
        return i, j, fx, fy, okx & oky

    def east(self, i: np.ndarray) -> np.ndarray:
        """The column east of each ``i`` (the first, east of the last, on a global grid)."""
        if self.nx == 1:
            return i
        e = i + 1
        return np.where(e >= self.nx, 0 if self.periodic else self.nx - 1, e)

    def corner_positions(self, i: np.ndarray, j: np.ndarray
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(lat, lon) of the corners (i,j), (i+1,j), (i,j+1), (i+1,j+1), in degrees."""
        i1 = self.east(i)
        j1 = np.minimum(j + 1, self.ny - 1)
        return [(self.lat[j], self.lon[i]), (self.lat[j], self.lon[i1]),
                (self.lat[j1], self.lon[i]), (self.lat[j1], self.lon[i1])]

    def corner_positions_scalar(self, i: int, j: int) -> list[tuple[float, float]]:
        """The same for one cell, as plain floats."""
        i1 = (i + 1) % self.nx if self.nx > 1 else i
        j1 = min(j + 1, self.ny - 1)
        la, lo = self._lat_list, self._lon_list
        return [(la[j], lo[i]), (la[j], lo[i1]), (la[j1], lo[i]), (la[j1], lo[i1])]

    def outside_reasons(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Why each point is outside the grid, for arrays: an index into a list of reasons
        (-1 where the point is inside), the bound :meth:`locate_scalar` names, without the
        point's own value (the caller has it). Longitude is checked first, as there."""
        lo, la = self._lon_list, self._lat_list
        code = np.full(lat.shape, -1, dtype=np.int16)
        texts: list[str] = []

        def mark(where: np.ndarray, text: str) -> None:
            where = where & (code < 0)
            if where.any():
                code[where] = len(texts)
                texts.append(text)
        x = lo[0] + np.mod(lon - lo[0], 360.0)
        if not self.periodic:
            x = np.where((x > lo[-1] + EDGE_TOL_DEG) & (x - 360.0 >= lo[0] - EDGE_TOL_DEG),
                         x - 360.0, x)
        for name, ax, v in (("longitude", lo, x), ("latitude", la, lat)):
            if len(ax) == 1:
                mark(np.abs(v - ax[0]) > EDGE_TOL_DEG,
                     f"{name} is not the data's only {name} {short(ax[0])}")
                continue
            if name == "longitude" and self.periodic:
                continue
            out = (v < ax[0] - EDGE_TOL_DEG) | (v > ax[-1] + EDGE_TOL_DEG)
            west = np.mod(ax[0] - v, 360.0) < np.mod(v - ax[-1], 360.0) \
                if name == "longitude" else v < ax[0]
            low, high = ("west", "east") if name == "longitude" else ("south", "north")
            mark(out & west, f"{name} outside the data ({low} bound {short(ax[0])})")
            mark(out & ~west, f"{name} outside the data ({high} bound {short(ax[-1])})")
        return code, texts

    # -- one point ----------------------------------------------------------------------------
    def locate_scalar(self, lat: float, lon: float) -> tuple[int, int, float, float]:
        """(i, j, fx, fy) of one point; OutOfDomainError names the bound crossed."""
        lo = self._lon_list
        x = lo[0] + (lon - lo[0]) % 360.0
        if x > lo[-1] + EDGE_TOL_DEG and x - 360.0 >= lo[0] - EDGE_TOL_DEG \
                and not self.periodic:
            x -= 360.0  # just west of the west edge
        i, fx = self._axis_scalar(lo, x, "longitude", lon)
        j, fy = self._axis_scalar(self._lat_list, lat, "latitude", lat)
        return i, j, fx, fy

    def _axis_scalar(self, ax: list[float], x: float, name: str, given: float
                     ) -> tuple[int, float]:
        n = len(ax)
        if n == 1:
            if abs(x - ax[0]) > EDGE_TOL_DEG:
                raise OutOfDomainError(f"{name} {short(given)} is not the data's only {name} "
                                       f"{short(ax[0])}")
            return 0, 0.0
        if name == "longitude" and self.periodic:
            x0, dx = self._uniform["lon"]
            i = min(int((x - x0) / dx), n - 1)
            return i, (x - x0) / dx - i
        if ax[0] - EDGE_TOL_DEG <= x < ax[0]:
            x = ax[0]
        elif ax[-1] < x <= ax[-1] + EDGE_TOL_DEG:
            x = ax[-1]
        if x < ax[0] or x > ax[-1]:
            if name == "longitude":  # x was shifted east of the grid's west edge: which is nearer?
                west = (ax[0] - x) % 360.0 < (x - ax[-1]) % 360.0
            else:
                west = x < ax[0]
            side = ("west" if name == "longitude" else "south") if west else \
                ("east" if name == "longitude" else "north")
            bound = ax[0] if west else ax[-1]
            raise OutOfDomainError(f"{name} {short(given)} is outside the data ({side} bound "
                                   f"{short(bound)})")
        i = min(max(bisect.bisect_right(ax, x) - 1, 0), n - 2)
        return i, (x - ax[i]) / (ax[i + 1] - ax[i])
