"""The interpolator: one snapshot, one method; what every method shares.

Construction validates the grid once (strictly ascending axes, shapes matching the data) and
precomputes the method's table; a query then locates its cell through the grid, its segment
through the depth axis, and evaluates. The two query paths (arrays, and one point in plain
Python for latency) differ only in how they evaluate; locating is the grid's and the depth
axis's, shared by both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import replace
from typing import Any, NoReturn, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from ..curvilinear import grid_of
from ..errors import GridError, InvalidQueryError, OutOfDomainError
from ..grid import Grid, short
from ..snapshot import Snapshot
from .columns import ColumnCoefficients, evaluation_axis
from .depth import EDGE_TOL_M, SharedDepthAxis, shared_depth_axis
from .fits import ColumnFits, Layout
from .levels import ColumnDepthAxes, ColumnRows, checked_breaks, corners_scalar
from .methods import Method, parse_method

_CHUNK = 16384  # points per vectorised block (keeps gathers in cache)


def refuse_point(lat: float, lon: float, depth: float) -> NoReturn:
    """Why a scalar query is not a point (numbers in short form: 1e+300, not 300 digits)."""
    for name, x in (("latitude", lat), ("longitude", lon), ("depth", depth)):
        if not math.isfinite(x):
            raise InvalidQueryError(f"{name} {x} is not finite")
        if abs(x) >= 1e300:
            raise InvalidQueryError(f"{name} {x:.6g} is not a position on the Earth")
    raise InvalidQueryError(f"query ({lat:.6g}, {lon:.6g}, {depth:.6g}) is not a point")


_NAMES = ("latitude", "longitude", "depth")


def query_scalars(lat: object, lon: object, depth: object) -> tuple[float, float, float]:
    """Three numbers of a one-point query as floats; a bool, a string, a complex number or
    anything else that is not a real number is refused (never silently taken as one)."""
    out = []
    for name, x in zip(_NAMES, (lat, lon, depth)):
        kind = np.asarray(x).dtype.kind if not isinstance(x, (float, int)) else "f"
        if isinstance(x, (bool, np.bool_)) or kind not in "fiu":
            raise InvalidQueryError(f"{name} {x!r} is not a real number")
        out.append(float(x))  # type: ignore[arg-type]
    return out[0], out[1], out[2]


def query_arrays(lat: ArrayLike, lon: ArrayLike, depth: ArrayLike
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three arrays of a query as float64, broadcast together; arrays that are not of real
    numbers (bool, complex, strings, objects) or shapes that do not broadcast are refused."""
    arrays = []
    for name, x in zip(_NAMES, (lat, lon, depth)):
        try:
            a = np.asarray(x)
        except (TypeError, ValueError) as exc:
            raise InvalidQueryError(f"{name}: not an array of numbers ({exc})") from None
        if a.dtype.kind not in "fiu":
            raise InvalidQueryError(f"{name}: an array of {a.dtype} values, not real numbers")
        arrays.append(a.astype(np.float64, copy=False))
    try:
        b = np.broadcast_arrays(*arrays)
    except ValueError:
        raise InvalidQueryError("latitude, longitude and depth have shapes "
                                f"{', '.join(str(a.shape) for a in arrays)}, which do not "
                                "broadcast together") from None
    return b[0], b[1], b[2]


# The method's name -> the class that computes it, filled by :func:`register` as each method's
# module is imported (``interpolation/__init__`` imports them all): this module imports none.
REGISTRY: dict[str, type[Interpolator]] = {}

_I = TypeVar("_I", bound="type[Interpolator]")


def register(*methods: str) -> Callable[[_I], _I]:
    """Class decorator: ``Interpolator(snapshot, m)`` builds the decorated class for each of
    ``methods`` (names of :data:`~.methods.METHODS`; one class per name)."""
    def add(cls: _I) -> _I:
        for m in methods:
            parse_method(m)  # at import: a name of METHODS
            if m in REGISTRY:
                raise ValueError(f"interpolation method {m!r} is registered twice "
                                 f"({REGISTRY[m].__name__} and {cls.__name__})")
            REGISTRY[m] = cls
        return cls
    return add


class Interpolator:
    """Queries of one snapshot with one method. ``Interpolator(snapshot, method)`` gives the
    class registered for the method (:func:`register`: :class:`~.nearest.NearestInterpolator`
    or :class:`~.table.TableInterpolator`); ``grid`` defaults to the snapshot's own (regular or
    curvilinear). A snapshot whose columns have their own level depths (s-levels) is queried
    column by column: each corner at the depth in its own levels (:mod:`.levels`).

    ``on_demand=True`` fits no column when built: a query fits the corner columns of its
    points that no query fitted before (:mod:`.fits`), with the same answers; for a few points
    on a large snapshot or tile (a batch's task, one command-line query). False (the default)
    fits every column now: the fastest for a stream of queries over the whole of it (a node).
    (A class longer than 200 lines: both ways of fitting share its validation and locating.)
    """

    method: Method

    def __new__(cls, snapshot: Snapshot, method: Method, grid: Grid | None = None,
                on_demand: bool = False) -> Interpolator:
        if cls is Interpolator:
            cls = REGISTRY[method]
        return super().__new__(cls)

    def __init__(self, snapshot: Snapshot, method: Method, grid: Grid | None = None,
                 on_demand: bool = False) -> None:
        if not snapshot.column_depths and not snapshot.held_above and snapshot.depth.size:
            # Not held above the shallowest level: the per-column rule says so exactly (the
            # shared-axis tables always hold it): the same axis given to every column.
            snapshot = replace(snapshot, depth=np.ascontiguousarray(np.broadcast_to(
                snapshot.depth[:, None, None], snapshot.u.shape)))
        self.snapshot = snapshot
        self.method = method
        self.grid = grid if grid is not None else grid_of(snapshot.lon, snapshot.lat)
        nz = snapshot.u.shape[0] if snapshot.column_depths else snapshot.depth.size
        expected = (nz, self.grid.ny, self.grid.nx)
        for name in ("u", "v"):
            if getattr(snapshot, name).shape != expected:
                raise GridError(f"snapshot {snapshot.time}: {name} has shape "
                                f"{getattr(snapshot, name).shape}, the grid needs {expected} "
                                "(depth, lat, lon)")
        self.per_column = snapshot.column_depths
        self.on_demand = on_demand
        self.depth: SharedDepthAxis | ColumnDepthAxes
        self.columns: ColumnCoefficients | ColumnRows | None = None
        self.fits: ColumnFits | None = None  # made by the method's class when on demand
        self.breaks: np.ndarray | None = None  # per-column breakpoints, for the fits
        if self.per_column:
            if snapshot.depth.shape != expected:
                raise GridError(f"snapshot {snapshot.time}: level depths have shape "
                                f"{snapshot.depth.shape}, the grid needs {expected}")
            if on_demand:
                breaks, empty = checked_breaks(snapshot, self.method)
                self.depth, self.breaks = ColumnDepthAxes(breaks, empty), breaks
            else:
                rows = ColumnRows(snapshot, self.method)
                self.columns, self.depth = rows, rows.axes
        else:
            if nz > 1 and not np.all(np.diff(snapshot.depth) > 0):
                raise GridError(f"snapshot {snapshot.time}: the depth axis must be strictly "
                                "ascending")
            if nz and snapshot.depth[0] < 0:
                raise GridError(f"snapshot {snapshot.time}: depths must be >= 0 (positive "
                                "down)")
            if on_demand:
                self.depth = shared_depth_axis(evaluation_axis(snapshot.depth, self.method))
            else:
                coefficients = ColumnCoefficients(snapshot, self.method)
                self.columns, self.depth = coefficients, shared_depth_axis(coefficients.axis)
        self.depth_max = self.depth.max
        self.nx, self.ny = self.grid.nx, self.grid.ny
        self.periodic = self.grid.periodic
        self._park = self.grid.corner_positions_scalar(0, 0)[0]
        self._bottom: list[list[float]] | None = None  # made at the first column_bottom()

    def _fits(self, layout: Layout) -> ColumnFits:
        """The fits on demand of this snapshot, held in ``layout``'s form (the class's)."""
        self.fits = ColumnFits(self.snapshot, self.method, self.depth.nseg, self.breaks, layout)
        return self.fits

    def count_in(self, budget: Any, key: Hashable, extra_bytes: int) -> None:
        """Keep this interpolator in ``budget`` (a :class:`~ocean_current_core.memory.
        MemoryBudget`) under ``key``, counted as its tables plus ``extra_bytes`` (its data);
        fits on demand are counted again as they grow."""
        budget.put(key, self, self.nbytes + extra_bytes)
        if self.fits is not None:
            # Told the fits' bytes; it holds no reference to this interpolator (a cycle
            # would keep the evicted ones, and their data, until a full garbage collection).
            rest = self.nbytes - self.fits.nbytes + extra_bytes
            self.fits.on_grow = lambda fitted: budget.resize(key, fitted + rest)

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed tables."""
        raise NotImplementedError

    # -- arrays -------------------------------------------------------------------------------
    def velocity(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike
                 ) -> tuple[np.ndarray, np.ndarray]:
        """u, v (m/s) at arrays of points; NaN in both where a point is invalid."""
        a, b, c = query_arrays(lat, lon, depth)
        shape = a.shape
        la, lo, dp = a.ravel(), b.ravel(), c.ravel()
        order = self._by_place(la, lo)
        if order is not None:
            la, lo, dp = la[order], lo[order], dp[order]
        u = np.empty(la.size)
        v = np.empty(la.size)
        for s in range(0, la.size, _CHUNK):
            sl = slice(s, s + _CHUNK)
            u[sl], v[sl] = self._block(la[sl], lo[sl], dp[sl])
        if order is not None:
            back_u, back_v = np.empty_like(u), np.empty_like(v)
            back_u[order], back_v[order] = u, v
            u, v = back_u, back_v
        return u.reshape(shape), v.reshape(shape)

    def _by_place(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray | None:
        """On per-column levels, many points are taken in the order of where they are (their
        first-guess bin on a curvilinear grid, their cell on a regular one), so that each block
        reads neighbouring columns' levels and rows; random points otherwise miss the cache at
        every corner. None (the given order) for a block's worth of points or fewer."""
        if not self.per_column or lat.size <= _CHUNK:
            return None
        with np.errstate(invalid="ignore"):
            key = self.grid.place_key(np.nan_to_num(lat), np.nan_to_num(lon)) \
                if hasattr(self.grid, "place_key") else None
        return None if key is None else np.argsort(key, kind="stable")

    def _block(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
            if not finite.all():  # NaN/inf in, NaN out: park them on a safe point first
                lat = np.where(finite, lat, self._park[0])
                lon = np.where(finite, lon, self._park[1])
                h = np.where(finite, h, 0.0)
            i, j, fx, fy, ok = self.grid.locate(lat, lon)
            ok &= finite & self.depth.inside(h)
            if isinstance(self.depth, ColumnDepthAxes):
                return self._evaluate_columns(lat, lon, h, i, j, fx, fy, ok)
            k, dz, h = self.depth.index(h, ok)
        base = (k * self.ny + j) * self.nx + i
        base[~ok] = 0
        return self._evaluate(lat, lon, h, i, j, fx, fy, base, dz, ok)

    def _evaluate(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray, i: np.ndarray,
                  j: np.ndarray, fx: np.ndarray, fy: np.ndarray, base: np.ndarray,
                  dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _evaluate_columns(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                          i: np.ndarray, j: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                          ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-column depth axes: each corner column of the cells (i, j) at depth ``h`` in its
        own levels (:mod:`.levels`), the corners weighed by (fx, fy)."""
        raise NotImplementedError

    def _evaluate_columns_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                                 corners: list[tuple[int, float, float] | None]
                                 ) -> tuple[float, float]:
        raise NotImplementedError

    def invalid_reasons(self, lat: np.ndarray, lon: np.ndarray, depth: np.ndarray
                        ) -> tuple[np.ndarray, list[str]]:
        """Why each of these points (all invalid) has no value, vectorised: an index into a
        list of reasons, in the order :meth:`velocity_scalar` checks them (not finite, outside
        the grid, outside the depth axis, no data around), naming the bound crossed but not
        the point's own value (the caller has it)."""
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.float64)
        finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(depth)
        outside = getattr(self.grid, "outside_reasons", None)
        code, texts = outside(np.where(finite, lat, 0.0), np.where(finite, lon, 0.0)) \
            if outside is not None else (np.full(lat.shape, -1, dtype=np.int16), [])
        code[~finite] = -1

        def mark(where: np.ndarray, text: str) -> None:
            where = where & (code < 0)
            if where.any():
                code[where] = len(texts)
                texts.append(text)
        mark(~finite, "a coordinate is not finite")
        mark(finite & (depth < -EDGE_TOL_M), "depth above the sea surface (depth >= 0)")
        mark(finite & (depth > self.depth.max + EDGE_TOL_M),
             f"depth below the deepest level {short(self.depth.max)} m of the data")
        mark(np.ones(lat.shape, bool), "no valid column around the point at its depth"
             if self.method == "nearest" else "no valid data around the point at its depth "
             "(land, or below the seabed of every surrounding column)")
        return code, texts

    # -- one point ----------------------------------------------------------------------------
    def velocity_scalar(self, lat: float, lon: float, depth: float) -> tuple[float, float]:
        """u, v (m/s) at one point, in plain Python (no numpy per call). Raises
        :class:`OutOfDomainError`, naming the bound crossed, where the point is invalid."""
        if not (-1e300 < lat < 1e300 and -1e300 < lon < 1e300 and -1e300 < depth < 1e300):
            refuse_point(lat, lon, depth)
        i, j, fx, fy = self.grid.locate_scalar(lat, lon)
        if isinstance(self.depth, ColumnDepthAxes):
            depth = self.depth.check_scalar(depth)
            return self._evaluate_columns_scalar(
                lat, lon, depth, i, j, corners_scalar(self.depth, self.grid, i, j, fx, fy, depth))
        k, dz, depth = self.depth.index_scalar(depth)
        nx, ny = self.nx, self.ny
        di = (1 if i < nx - 1 else 1 - nx) if nx > 1 else 0  # wraps east on a global grid
        dj = nx if ny > 1 else 0
        base = (k * ny + j) * nx + i
        return self._evaluate_scalar(lat, lon, depth, i, j, fx, fy, base, di, dj, dz)

    def _evaluate_scalar(self, lat: float, lon: float, depth: float, i: int, j: int, fx: float,
                         fy: float, base: int, di: int, dj: int, dz: float
                         ) -> tuple[float, float]:
        raise NotImplementedError

    def column_bottom(self, lat: float, lon: float) -> float:
        """The deepest depth (m) at which this method has a value at (lat, lon): the deepest
        valid level of the surrounding columns that the point's value can come from (those of
        non-zero bilinear weight; all four for ``nearest``). Raises where the point is outside
        the grid or no column around it has data."""
        i, j, fx, fy = self.grid.locate_scalar(lat, lon)
        i1 = (i + 1) % self.nx if self.nx > 1 else i
        j1 = j + 1 if self.ny > 1 else j
        corners = ((j, i, (1 - fx) * (1 - fy)), (j, i1, fx * (1 - fy)), (j1, i, (1 - fx) * fy),
                   (j1, i1, fx * fy))
        near = self.method == "nearest"
        if self._bottom is None:
            # Deepest valid level of every column (NaN: no valid level).
            snap = self.snapshot
            valid = np.isfinite(snap.u) & np.isfinite(snap.v)
            last = valid.shape[0] - 1 - np.argmax(valid[::-1], axis=0)
            deepest = np.take_along_axis(snap.depth, last[None], axis=0)[0] \
                if self.per_column else snap.depth[last]
            self._bottom = np.where(valid.any(axis=0), deepest, np.nan).tolist()
        found = [self._bottom[a][b] for a, b, w in corners if (w > 0.0 or near)]
        found = [z for z in found if z == z]
        if not found:
            raise OutOfDomainError(f"no valid column around ({short(lat)}, {short(lon)})")
        return max(found)
