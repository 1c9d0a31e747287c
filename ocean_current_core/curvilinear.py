"""A curvilinear horizontal grid (2-D latitudes and longitudes, as ROMS, CROCO and NEMO write
them), behind the same interface as :class:`~.grid.RegularGrid`.

Locating a point: a lookup table of bins about half a cell in size over the grid's box, each
holding the cell whose centre is nearest to the bin's centre (found once per grid with a
KD-tree over the cells' centres, as unit vectors on the sphere), gives a first cell; the
point's coordinates in that cell come from inverting the bilinear map of its four corners
(in closed form, the root of a quadratic, as Parcels does on curvilinear grids, in degrees with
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
import math
import threading
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np

from .errors import GridError, OutOfDomainError
from .grid import EDGE_TOL_DEG, Grid, Location, RegularGrid, short
from .memory import aligned_zeros

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

_CELL_TOL = 1e-9        # fx, fy this far outside [0, 1] are still in the cell (then clipped)
_WALK_STEPS = 6         # cells walked from a first guess before the guess is given up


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


def _invert(coef: np.ndarray, sense: float, x: np.ndarray, y: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """The cell coordinates (fx, fy) of points in cells whose bilinear maps are ``coef``
    (rows a..h, one a point), solved exactly: eliminating fx leaves ``A fy^2 + B fy + C = 0``,
    whose two roots are the two points the (plane-filling, two-to-one) bilinear map sends to
    the point, one on each side of the line where its Jacobian vanishes. The first root tried
    is ``C / q`` (the stable form; the one that tends to the affine map's as the cell becomes
    a parallelogram); where it is not in the cell, the other (``q / A``) where that one is;
    where neither is (the point is outside), the one farther on the cell's side of that line
    (where the Jacobian has the grid's turning sense ``sense``; a root on the line itself,
    which rounding puts on either side, loses), so that the coordinates point to the cell that
    holds the point."""
    a, b, c, d = coef[:, 0], coef[:, 1], coef[:, 2], coef[:, 3]
    e, f, g, h = coef[:, 4], coef[:, 5], coef[:, 6], coef[:, 7]
    x, y = x - a, y - e  # relative to the cell's first corner: no rounding of the origin
    qa = g * d - h * c
    qb = g * b - f * c + h * x - d * y
    qc = f * x - b * y
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        q = -0.5 * (qb + np.copysign(np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0)), qb))
        fy = qc / q
        fx = _fx_of(fy, x, y, b, c, d, f, g, h)
        out = np.nonzero(~_inside(fx, fy))[0]
        if out.size:
            b, c, d, f, g, h = b[out], c[out], d[out], f[out], g[out], h[out]
            fy2 = q[out] / qa[out]
            fx2 = _fx_of(fy2, x[out], y[out], b, c, d, f, g, h)
            side = (b * h - d * f) * (fx2 - fx[out]) + (d * g - c * h) * (fy2 - fy[out])
            other = _inside(fx2, fy2) | (~(side * sense <= 0.0) & np.isfinite(fx2) &
                                         np.isfinite(fy2))
            fx[out[other]], fy[out[other]] = fx2[other], fy2[other]
    return fx, fy


def _fx_of(fy: np.ndarray, x: np.ndarray, y: np.ndarray, b: np.ndarray, c: np.ndarray,
           d: np.ndarray, f: np.ndarray, g: np.ndarray, h: np.ndarray) -> np.ndarray:
    den_x, den_y = b + d * fy, f + h * fy  # from the better-conditioned equation
    by_x = np.abs(den_x) >= np.abs(den_y)
    return np.where(by_x, (x - c * fy) / np.where(by_x, den_x, 1.0),
                    (y - g * fy) / np.where(by_x, 1.0, den_y))


def _invert_one(coef: list[float], sense: float, x: float, y: float) -> tuple[float, float]:
    """:func:`_invert` for one point in plain Python."""
    a, b, c, d, e, f, g, h = coef
    x, y = x - a, y - e
    qa = g * d - h * c
    qb = g * b - f * c + h * x - d * y
    qc = f * x - b * y
    q = -0.5 * (qb + math.copysign(math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0)), qb))
    roots = []
    for fy in ((qc / q if q != 0.0 else math.nan), (q / qa if qa != 0.0 else math.nan)):
        den_x, den_y = b + d * fy, f + h * fy
        if abs(den_x) >= abs(den_y):
            fx = (x - c * fy) / den_x if den_x != 0.0 else math.nan
        else:
            fx = (y - g * fy) / den_y if den_y != 0.0 else math.nan
        if -_CELL_TOL <= fx <= 1 + _CELL_TOL and -_CELL_TOL <= fy <= 1 + _CELL_TOL:
            return fx, fy
        roots.append((fx, fy))
    (fx, fy), (fx2, fy2) = roots
    side = (b * h - d * f) * (fx2 - fx) + (d * g - c * h) * (fy2 - fy)
    if not side * sense <= 0.0 and math.isfinite(fx2) and math.isfinite(fy2):
        return fx2, fy2
    return fx, fy


def _inside(fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    return (fx >= -_CELL_TOL) & (fx <= 1 + _CELL_TOL) & (fy >= -_CELL_TOL) & \
        (fy <= 1 + _CELL_TOL)


class CurvilinearGrid:
    """2-D ``lon``, ``lat`` of shape (ny, nx) (rows along j, columns along i), validated once:
    finite, at least 2 x 2 points, latitudes in -90..90, spanning under 360 degrees of
    longitude, and no cell folded over (the corners of every cell in the same turning sense).

    It is longer than 200 lines: the arrays' and the one-point search paths (each vectorised or
    scalar for speed) and their "outside" messages, which say where the point is against the
    cells and the box, stay beside the search they describe."""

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
        self._coef = aligned_zeros(((self.ny - 1) * (self.nx - 1), 8))
        self._coef[:] = np.stack([x0, x1 - x0, x2 - x0, x0 - x1 - x2 + x3,
                                  y0, y1 - y0, y2 - y0, y0 - y1 - y2 + y3], axis=-1
                                 ).reshape(-1, 8)
        cross = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        cross2 = (x3 - x2) * (y3 - y1) - (x3 - x1) * (y3 - y2)
        sense = np.sign(np.concatenate([cross.ravel(), cross2.ravel()]))
        if np.any(sense == 0) or abs(sense.sum()) != sense.size:
            raise GridError("the 2-D longitudes and latitudes fold over or repeat a point "
                            "(a cell with corners in both turning senses or none)")
        self._sense = float(sense[0])
        centres = _unit(0.25 * (y0 + y1 + y2 + y3), 0.25 * (x0 + x1 + x2 + x3))
        from scipy.spatial import cKDTree  # here: half a second to import, for curvilinear grids
        self._bin, self._table = _guess_table(lon, lat, self.bounds,
                                              cKDTree(centres.reshape(-1, 3)))
        self._coef_list = self._coef.tolist()
        self._lon_list, self._lat_list = lon.tolist(), lat.tolist()
        self._last = (0, 0)

    def _bin_of(self, lat: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of the first-guess bins of points (``x``: unwrapped longitudes)."""
        w, s, dx, dy, nx_b, ny_b = self._bin
        return (np.clip(((lat - s) / dy).astype(np.intp), 0, ny_b - 1),
                np.clip(((x - w) / dx).astype(np.intp), 0, nx_b - 1))

    def place_key(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """A sort key of where points are: their tile of 32 x 32 first-guess bins (or larger
        ones, so that the key fits 16 bits and sorts by radix), row by row."""
        w, s, dx, dy, nx_b, ny_b = self._bin
        side = 32
        while -(-nx_b // side) * -(-ny_b // side) > 65535:
            side *= 2
        ntx = -(-nx_b // side)
        ty = np.clip((lat - s) * (1.0 / (dy * side)), 0, -(-ny_b // side) - 1).astype(np.uint16)
        tx = np.clip((self._x(lon) - w) * (1.0 / (dx * side)), 0, ntx - 1).astype(np.uint16)
        return ty * np.uint16(ntx) + tx

    def _first_guess(self, lat: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self._table[self._bin_of(lat, x)]

    # -- arrays -------------------------------------------------------------------------------
    def _x(self, lon: np.ndarray) -> np.ndarray:
        """Longitudes within 180 degrees of the grid's centre (as they are where they are)."""
        c = self.centre_lon
        if lon.size and lon.min() >= c - 180.0 and lon.max() < c + 180.0:
            return lon
        return np.where((lon >= c - 180.0) & (lon < c + 180.0), lon,
                        c + np.mod(lon - c + 180.0, 360.0) - 180.0)

    def locate(self, lat: np.ndarray, lon: np.ndarray) -> Location:
        """(i, j, fx, fy, ok) of arrays of points; ok False where no cell holds the point."""
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        ncx = self.nx - 1
        if lat.size == 0:
            z = np.zeros(0, np.intp)
            return z, z.copy(), np.zeros(0), np.zeros(0), np.zeros(0, bool)
        x = self._x(lon)
        with np.errstate(invalid="ignore"):
            cell = self._first_guess(lat, x)
        fx, fy = _invert(np.take(self._coef, cell, axis=0), self._sense, x, lat)
        ok = _inside(fx, fy)
        if not ok.all():
            self._walk_many(cell, x, lat, fx, fy, ok)
            fx[~ok] = 0.0
            fy[~ok] = 0.0
        np.clip(fx, 0.0, 1.0, out=fx)
        np.clip(fy, 0.0, 1.0, out=fy)
        cell = cell.astype(np.intp, copy=False)
        return cell % ncx, cell // ncx, fx, fy, ok

    def _walk_many(self, cell: np.ndarray, x: np.ndarray, lat: np.ndarray, fx: np.ndarray,
                   fy: np.ndarray, ok: np.ndarray) -> None:
        """The points whose first cell does not hold them (``ok`` False), in place: a walk to
        the cell their coordinates point to (exact on a uniform grid), at most 3 cells a step
        and ``_WALK_STEPS`` steps."""
        ncx = self.nx - 1
        w, e, s, n = self.bounds
        # Beyond the grid's box no cell holds a point: those are not walked.
        todo = np.nonzero(~ok & (lat >= s - EDGE_TOL_DEG) & (lat <= n + EDGE_TOL_DEG) &
                          (x >= w - EDGE_TOL_DEG) & (x <= e + EDGE_TOL_DEG))[0]
        gx, gy = fx[todo], fy[todo]
        for step in range(_WALK_STEPS + 1):
            if step:
                gx, gy = _invert(np.take(self._coef, cell[todo], axis=0), self._sense, x[todo],
                                 lat[todo])
            inside = _inside(gx, gy)
            found = todo[inside]
            ok[found] = True
            fx[found], fy[found] = gx[inside], gy[inside]
            rest = ~inside
            todo, gx, gy = todo[rest], gx[rest], gy[rest]
            if todo.size == 0:
                return
            ci, cj = cell[todo] % ncx, cell[todo] // ncx
            si = np.clip(np.floor(np.nan_to_num(gx)), -3, 3).astype(np.intp)
            sj = np.clip(np.floor(np.nan_to_num(gy)), -3, 3).astype(np.intp)
            ni = np.clip(ci + si, 0, ncx - 1)
            nj = np.clip(cj + sj, 0, self.ny - 2)
            moved = (ni != ci) | (nj != cj)  # stuck at the edge: outside
            todo, ni, nj = todo[moved], ni[moved], nj[moved]
            gx, gy = gx[moved], gy[moved]
            cell[todo] = nj * ncx + ni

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

    def _box_text(self) -> str:
        w, e, s, n = self.bounds
        return f"longitude {w:.6g}..{e:.6g}, latitude {s:.6g}..{n:.6g}"

    def _in_box(self, lat: np.ndarray, x: np.ndarray) -> np.ndarray:
        w, e, s, n = self.bounds
        return (lat >= s - EDGE_TOL_DEG) & (lat <= n + EDGE_TOL_DEG) & \
            (x >= w - EDGE_TOL_DEG) & (x <= e + EDGE_TOL_DEG)

    def outside_text(self, in_box: bool = False) -> str:
        """Why a point is outside (without the point's own value): beyond the grid's lon/lat
        box, or (``in_box``) inside the box, which a curvilinear grid does not fill, but in
        none of its cells."""
        if in_box:
            return (f"outside the data's curvilinear grid: its lon/lat box ({self._box_text()})"
                    f" contains the point, but none of its {self.ny - 1} x {self.nx - 1} cells "
                    "does")
        return (f"outside the data's curvilinear grid ({self.ny} x {self.nx} points; beyond "
                f"their lon/lat box, {self._box_text()})")

    def edge_distance(self, lat: float, lon: float) -> tuple[float, float, float]:
        """(metres, lat, lon) of the grid's edge point nearest to a point outside the grid
        (great circle on the paper's sphere): how far the point is from the data."""
        from .geodesy import great_circle_distance

        la, lo = self.lat, self.lon
        ring_lat = np.concatenate([la[0], la[:, -1], la[-1], la[:, 0]])
        ring_lon = np.concatenate([lo[0], lo[:, -1], lo[-1], lo[:, 0]])
        d = great_circle_distance(lat, lon, ring_lat, ring_lon)
        k = int(np.argmin(d))
        return float(d[k]), float(ring_lat[k]), float(ring_lon[k])

    def outside_reasons(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Why each point is outside the grid: index into the reasons (0 beyond the grid's
        lon/lat box, 1 inside the box but in no cell), -1 where inside."""
        ok = self.locate(lat, lon)[4]
        in_box = self._in_box(np.asarray(lat, dtype=np.float64),
                              self._x(np.asarray(lon, dtype=np.float64)))
        if ok.all():
            return np.full(ok.shape, -1, dtype=np.int16), []
        texts: list[str] = []
        code = np.full(ok.shape, -1, dtype=np.int16)
        for where, boxed in ((~ok & ~in_box, False), (~ok & in_box, True)):
            if where.any():  # only the reasons some point has
                code[where] = len(texts)
                texts.append(f"position {self.outside_text(boxed)}")
        return code, texts

    # -- one point ----------------------------------------------------------------------------
    def _walk(self, i: int, j: int, x: float, y: float, steps: int = _WALK_STEPS
              ) -> tuple[int, int, float, float] | None:
        ncx, ncy = self.nx - 1, self.ny - 1
        for _ in range(steps + 1):
            fx, fy = _invert_one(self._coef_list[j * ncx + i], self._sense, x, y)
            if fx != fx or fy != fy:  # no coordinates in this cell (degenerate there)
                return None
            in_x, in_y = -_CELL_TOL <= fx <= 1 + _CELL_TOL, -_CELL_TOL <= fy <= 1 + _CELL_TOL
            if in_x and in_y:
                return i, j, min(max(fx, 0.0), 1.0), min(max(fy, 0.0), 1.0)
            # As the arrays' walk: to the cell the coordinates point to, 3 cells a step at most.
            si = 0 if in_x else int(min(max(math.floor(max(min(fx, 4.0), -4.0)), -3), 3))
            sj = 0 if in_y else int(min(max(math.floor(max(min(fy, 4.0), -4.0)), -3), 3))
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
        x = lon if c - 180.0 <= lon < c + 180.0 else c + (lon - c + 180.0) % 360.0 - 180.0
        # A vehicle: its last cell, or the one its cell coordinates there point to.
        found = self._walk(*self._last, x, lat, 1)
        if found is None:  # moved far (or another caller): the table's guess
            w, s, dx, dy, nx_b, ny_b = self._bin
            cell = int(self._table[min(max(int((lat - s) / dy), 0), ny_b - 1),
                                   min(max(int((x - w) / dx), 0), nx_b - 1)])
            ncx = self.nx - 1
            found = self._walk(cell % ncx, cell // ncx, x, lat)
        if found is None:
            in_box = bool(self._in_box(np.array(lat, dtype=np.float64),
                                       np.array(x, dtype=np.float64)))
            text = self.outside_text(in_box)
            if in_box:  # how far from the data (on the error path only: every edge point)
                d, elat, elon = self.edge_distance(lat, lon)
                text += (f"; the nearest of the grid's edge points, ({elat:.6g}, {elon:.6g}), "
                         f"is {d / 1e3:.3g} km away")
            raise OutOfDomainError(f"position ({short(lat)}, {short(lon)}) is {text}")
        self._last = (found[0], found[1])
        return found
