"""A curvilinear horizontal grid (2-D latitudes and longitudes, as ROMS, CROCO and NEMO write
them), behind the same interface as :class:`~.grid.RegularGrid`.

Locating a point: a lookup table of bins about half a cell in size over the grid's box, each
holding the cell whose centre is nearest to the bin's centre (found once per grid with a
KD-tree over the cells' centres, as unit vectors on the sphere), gives a first cell; the
point's coordinates in that cell come from inverting the bilinear map of its four corners
(Newton's method on ``x(fx, fy)``, as Parcels does on curvilinear grids, in degrees with
longitudes unwrapped around the grid's centre); where they fall outside [0, 1] the search walks
to the cell they point to, a few steps at most. One point at a time (a vehicle) starts from the
last cell found, one step at most, and from the table's guess when that fails. A point that no
cell holds is outside the grid. Grids are shared: ``grid_of`` keeps the last few built, by the
bytes of their positions (every method and every snapshot of a model's series use one grid).

``grid_of(lon, lat)`` picks the grid for a snapshot's coordinates: 1-D axes a regular grid,
2-D arrays a curvilinear one.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np
from scipy.spatial import cKDTree

from .errors import GridError, OutOfDomainError
from .grid import EDGE_TOL_DEG, Grid, Location, RegularGrid, short

_CELL_TOL = 1e-9        # fx, fy this far outside [0, 1] are still in the cell (then clipped)
_WALK_STEPS = 6         # cells walked from a first guess before the guess is given up
_NEWTON_STEPS = 8


_BIN_LIMIT = 8_000_000  # bins of the first-guess table at most (4 bytes each)
_SHARED: OrderedDict[bytes, CurvilinearGrid] = OrderedDict()
_SHARED_MAX = 8
_SHARED_LOCK = threading.Lock()


def grid_of(lon: np.ndarray, lat: np.ndarray) -> Grid:
    """The grid of a snapshot's coordinates: regular for 1-D axes, curvilinear for 2-D (one
    shared instance per set of positions)."""
    if np.ndim(lon) == 2 or np.ndim(lat) == 2:
        lon = np.ascontiguousarray(lon, dtype=np.float64)
        lat = np.ascontiguousarray(lat, dtype=np.float64)
        key = hashlib.sha1(lon.tobytes() + lat.tobytes() + repr(lon.shape).encode()).digest()
        with _SHARED_LOCK:
            found = _SHARED.get(key)
            if found is not None:
                _SHARED.move_to_end(key)
                return found
        grid = CurvilinearGrid(lon, lat)
        with _SHARED_LOCK:
            _SHARED[key] = grid
            while len(_SHARED) > _SHARED_MAX:
                _SHARED.popitem(last=False)
        return grid
    return RegularGrid(lon, lat)


def _unit(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    la, lo = np.radians(lat), np.radians(lon)
    return np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=-1)


def _guess_table(lon: np.ndarray, lat: np.ndarray, bounds: tuple[float, float, float, float],
                 tree: cKDTree) -> tuple[tuple, np.ndarray]:
    """The first-guess table: bins of about half a cell over the grid's box, each the cell whose
    centre is nearest to the bin's (the KD-tree is needed only here)."""
    w, e, s, n = bounds
    step_y = float(np.median(np.abs(np.diff(lat, axis=0)))) if lat.shape[0] > 1 else 1.0
    step_x = float(np.median(np.abs(np.diff(lon, axis=1)))) if lon.shape[1] > 1 else 1.0
    # Half a cell: the first guess is then the right cell for most points (about 6 in 10 with
    # one-cell bins, 8 in 10 with half-cell ones, measured on a rotated grid).
    dy = max(0.5 * max(step_y, float(np.median(np.abs(np.diff(lat, axis=1))))), 1e-9)
    dx = max(0.5 * max(step_x, float(np.median(np.abs(np.diff(lon, axis=0))))), 1e-9)
    ny_b, nx_b = int((n - s) / dy) + 2, int((e - w) / dx) + 2
    while ny_b * nx_b > _BIN_LIMIT:
        dy, dx = dy * 1.5, dx * 1.5
        ny_b, nx_b = int((n - s) / dy) + 2, int((e - w) / dx) + 2
    gx, gy = np.meshgrid(w + (np.arange(nx_b) + 0.5) * dx, s + (np.arange(ny_b) + 0.5) * dy)
    _, cell = tree.query(_unit(gy, gx).reshape(-1, 3), k=1)
    return (w, s, dx, dy, nx_b, ny_b), cell.astype(np.int32).reshape(ny_b, nx_b)


class CurvilinearGrid:
    """2-D ``lon``, ``lat`` of shape (ny, nx) (rows along j, columns along i), validated once:
    finite, at least 2 x 2 points, latitudes in -90..90, spanning under 360 degrees of
    longitude, and no cell folded over (the corners of every cell in the same turning sense)."""

    periodic = False

    def __init__(self, lon: np.ndarray, lat: np.ndarray) -> None:
        lon = np.asarray(lon, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)
        if lon.ndim != 2 or lon.shape != lat.shape:
            raise GridError(f"a curvilinear grid needs 2-D longitudes and latitudes of one "
                            f"shape (got {lon.shape} and {lat.shape})")
        if lon.shape[0] < 2 or lon.shape[1] < 2:
            raise GridError(f"a curvilinear grid needs at least 2 x 2 points (got {lon.shape})")
        if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
            raise GridError("the 2-D longitudes or latitudes have values that are not finite")
        if lat.min() < -90.0 or lat.max() > 90.0:
            raise GridError(f"latitudes leave -90..90 ({lat.min():g} .. {lat.max():g})")
        # Longitudes continuous across the grid (no jump at the antimeridian), centred.
        ref = float(lon.flat[0])
        lon = ref + np.mod(lon - ref + 180.0, 360.0) - 180.0
        if lon.max() - lon.min() >= 360.0:
            raise GridError(f"the grid spans {lon.max() - lon.min():g} degrees of longitude")
        self.lon, self.lat = np.ascontiguousarray(lon), np.ascontiguousarray(lat)
        self.ny, self.nx = lon.shape
        self.centre_lon = float(0.5 * (lon.min() + lon.max()))
        self.bounds = (float(lon.min()), float(lon.max()), float(lat.min()), float(lat.max()))
        x0, x1 = lon[:-1, :-1], lon[:-1, 1:]
        x2, x3 = lon[1:, :-1], lon[1:, 1:]
        y0, y1 = lat[:-1, :-1], lat[:-1, 1:]
        y2, y3 = lat[1:, :-1], lat[1:, 1:]
        # Each cell as x(fx, fy) = a + b fx + c fy + d fx fy (in degrees), for the inversion.
        self._coef = np.stack([x0, x1 - x0, x2 - x0, x0 - x1 - x2 + x3,
                               y0, y1 - y0, y2 - y0, y0 - y1 - y2 + y3], axis=-1
                              ).reshape(-1, 8)
        cross = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        cross2 = (x3 - x2) * (y3 - y1) - (x3 - x1) * (y3 - y2)
        sense = np.sign(np.concatenate([cross.ravel(), cross2.ravel()]))
        if np.any(sense == 0) or abs(sense.sum()) != sense.size:
            raise GridError("the 2-D longitudes and latitudes fold over or repeat a point "
                            "(a cell with corners in both turning senses or none)")
        centres = _unit(0.25 * (y0 + y1 + y2 + y3), 0.25 * (x0 + x1 + x2 + x3))
        self._bin, self._table = _guess_table(lon, lat, self.bounds,
                                              cKDTree(centres.reshape(-1, 3)))
        self._coef_rows = np.ascontiguousarray(self._coef.T)
        self._coef_list = self._coef.tolist()
        self._lon_list, self._lat_list = lon.tolist(), lat.tolist()
        self._last = (0, 0)

    def _bin_of(self, lat: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of the first-guess bins of points (``x``: unwrapped longitudes)."""
        w, s, dx, dy, nx_b, ny_b = self._bin
        return (np.clip(((lat - s) / dy).astype(np.intp), 0, ny_b - 1),
                np.clip(((x - w) / dx).astype(np.intp), 0, nx_b - 1))

    def place_key(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """A sort key of where points are: their first-guess bin, row by row."""
        by, bx = self._bin_of(lat, self._x(lon))
        return by.astype(np.int64) * self._table.shape[1] + bx

    def _first_guess(self, lat: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self._table[self._bin_of(lat, x)]

    # -- arrays -------------------------------------------------------------------------------
    def _x(self, lon: np.ndarray) -> np.ndarray:
        c = self.centre_lon
        return c + np.mod(lon - c + 180.0, 360.0) - 180.0

    def _invert(self, cell: np.ndarray, x: np.ndarray, y: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        a, b, c, d, e, f, g, h = np.take(self._coef_rows, cell, axis=1)  # 8 contiguous rows
        fx = np.full(x.shape, 0.5)
        fy = np.full(x.shape, 0.5)
        x, y = x - a, y - e  # relative to the cell's first corner: no rounding of the origin
        for _ in range(_NEWTON_STEPS):
            rx = b * fx + c * fy + d * fx * fy - x
            ry = f * fx + g * fy + h * fx * fy - y
            j11, j12 = b + d * fy, c + d * fx
            j21, j22 = f + h * fy, g + h * fx
            det = j11 * j22 - j12 * j21
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (j22 * rx - j12 * ry) / det
                dy = (j11 * ry - j21 * rx) / det
            fx = fx - dx
            fy = fy - dy
            if not (np.abs(dx).max(initial=0.0) > 1e-15 or np.abs(dy).max(initial=0.0) > 1e-15):
                break
        return fx, fy

    def locate(self, lat: np.ndarray, lon: np.ndarray) -> Location:
        """(i, j, fx, fy, ok) of arrays of points; ok False where no cell holds the point."""
        lat = np.asarray(lat, dtype=np.float64)
        x = self._x(np.asarray(lon, dtype=np.float64))
        ncx = self.nx - 1
        if lat.size == 0:
            z = np.zeros(0, np.intp)
            return z, z.copy(), np.zeros(0), np.zeros(0), np.zeros(0, bool)
        with np.errstate(invalid="ignore"):
            cell = self._first_guess(lat, x)
        ci, cj = cell % ncx, cell // ncx
        ok = np.zeros(lat.shape, bool)
        fx = np.zeros(lat.shape)
        fy = np.zeros(lat.shape)
        todo = np.arange(lat.size)
        for _ in range(_WALK_STEPS + 1):
            gx, gy = self._invert(cj[todo] * ncx + ci[todo], x[todo], lat[todo])
            inside = (gx >= -_CELL_TOL) & (gx <= 1 + _CELL_TOL) & \
                (gy >= -_CELL_TOL) & (gy <= 1 + _CELL_TOL)
            found = todo[inside]
            ok[found] = True
            fx[found], fy[found] = gx[inside], gy[inside]
            rest = ~inside
            todo, gx, gy = todo[rest], gx[rest], gy[rest]
            if todo.size == 0:
                break
            # The cell coordinates outside [0, 1] say how many cells away the point is (exact
            # on a uniform grid): jump there, at most 3 cells a step.
            si = np.clip(np.floor(gx), -3, 3).astype(np.intp)
            sj = np.clip(np.floor(gy), -3, 3).astype(np.intp)
            ni = np.clip(ci[todo] + si, 0, ncx - 1)
            nj = np.clip(cj[todo] + sj, 0, self.ny - 2)
            moved = (ni != ci[todo]) | (nj != cj[todo])  # stuck at the edge: outside
            todo, ni, nj = todo[moved], ni[moved], nj[moved]
            ci[todo], cj[todo] = ni, nj
        np.clip(fx, 0.0, 1.0, out=fx)
        np.clip(fy, 0.0, 1.0, out=fy)
        return ci.astype(np.intp), cj.astype(np.intp), fx, fy, ok

    def east(self, i: np.ndarray) -> np.ndarray:
        """The column after each ``i`` along the grid's i axis (itself at the last)."""
        return np.minimum(i + 1, self.nx - 1)

    def corner_positions(self, i: np.ndarray, j: np.ndarray
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(lat, lon) of the corners (i,j), (i+1,j), (i,j+1), (i+1,j+1), in degrees."""
        i1, j1 = self.east(i), np.minimum(j + 1, self.ny - 1)
        la, lo = self.lat, self.lon
        return [(la[j, i], lo[j, i]), (la[j, i1], lo[j, i1]), (la[j1, i], lo[j1, i]),
                (la[j1, i1], lo[j1, i1])]

    def corner_positions_scalar(self, i: int, j: int) -> list[tuple[float, float]]:
        """The same for one cell, as plain floats."""
        la, lo = self._lat_list, self._lon_list
        return [(la[j][i], lo[j][i]), (la[j][i + 1], lo[j][i + 1]),
                (la[j + 1][i], lo[j + 1][i]), (la[j + 1][i + 1], lo[j + 1][i + 1])]

    def outside_text(self) -> str:
        """Why a point is outside (without the point's own value)."""
        w, e, s, n = self.bounds
        return (f"outside the data's curvilinear grid ({self.ny} x {self.nx} points within "
                f"longitude {w:.6g}..{e:.6g}, latitude {s:.6g}..{n:.6g})")

    def outside_reasons(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Why each point is outside the grid: index into the reasons, -1 where inside."""
        ok = self.locate(lat, lon)[4]
        code = np.where(ok, -1, 0).astype(np.int16)
        return code, [f"position {self.outside_text()}"] if (~ok).any() else []

    # -- one point ----------------------------------------------------------------------------
    def _invert_scalar(self, cell: int, x: float, y: float) -> tuple[float, float]:
        a, b, c, d, e, f, g, h = self._coef_list[cell]
        fx = fy = 0.5
        x, y = x - a, y - e
        for _ in range(_NEWTON_STEPS):
            rx = b * fx + c * fy + d * fx * fy - x
            ry = f * fx + g * fy + h * fx * fy - y
            j11, j12, j21, j22 = b + d * fy, c + d * fx, f + h * fy, g + h * fx
            det = j11 * j22 - j12 * j21
            dx = (j22 * rx - j12 * ry) / det
            dy = (j11 * ry - j21 * rx) / det
            fx -= dx
            fy -= dy
            if abs(dx) < 1e-15 and abs(dy) < 1e-15:
                break
        return fx, fy

    def _walk(self, i: int, j: int, x: float, y: float, steps: int = _WALK_STEPS
              ) -> tuple[int, int, float, float] | None:
        ncx, ncy = self.nx - 1, self.ny - 1
        for _ in range(steps + 1):
            fx, fy = self._invert_scalar(j * ncx + i, x, y)
            si = -1 if fx < -_CELL_TOL else (1 if fx > 1 + _CELL_TOL else 0)
            sj = -1 if fy < -_CELL_TOL else (1 if fy > 1 + _CELL_TOL else 0)
            if si == 0 and sj == 0:
                return i, j, min(max(fx, 0.0), 1.0), min(max(fy, 0.0), 1.0)
            ni, nj = min(max(i + si, 0), ncx - 1), min(max(j + sj, 0), ncy - 1)
            if ni == i and nj == j:
                return None
            i, j = ni, nj
        return None

    def locate_scalar(self, lat: float, lon: float) -> tuple[int, int, float, float]:
        """(i, j, fx, fy) of one point: from the last cell found (one step at most), else from
        the table's guess; OutOfDomainError where no cell holds it."""
        if not -90.0 - EDGE_TOL_DEG <= lat <= 90.0 + EDGE_TOL_DEG:
            raise OutOfDomainError(f"latitude {short(lat)} is not a latitude")
        c = self.centre_lon
        x = c + (lon - c + 180.0) % 360.0 - 180.0
        # A vehicle: its last cell, or the one its cell coordinates there point to.
        found = self._walk(*self._last, x, lat, 1)
        if found is None:  # moved far (or another caller): the table's guess
            w, s, dx, dy, nx_b, ny_b = self._bin
            cell = int(self._table[min(max(int((lat - s) / dy), 0), ny_b - 1),
                                   min(max(int((x - w) / dx), 0), nx_b - 1)])
            ncx = self.nx - 1
            found = self._walk(cell % ncx, cell // ncx, x, lat)
        if found is None:
            raise OutOfDomainError(f"position ({short(lat)}, {short(lon)}) is "
                                   f"{self.outside_text()}")
        self._last = (found[0], found[1])
        return found
