"""The paper's 3-D interpolation methods, precomputed per snapshot, vectorised per query.

Every method is "something in depth per column, then bilinear in longitude/latitude degrees":

* ``nearest``   the paper's "without interpolation": of the 4 surrounding columns valid at depth
                ``h``, the nearest one (great-circle distance), at its nearest valid level;
* ``trilinear`` linear in depth between the two levels around ``h``, then bilinear;
* ``newton``    Newton's divided-difference cubic through 4 levels ``m..m+3`` with ``h`` between
                the middle two (the stencil shifted inwards at the ends of the column), linear for
                ``h < 10 m`` and ``h > 3500 m`` as in the paper; then bilinear;
* ``spline``    a cubic spline through all valid levels of each column, not-a-knot ends
                (MATLAB's ``spline``), then bilinear;
* ``pchip``     the shape-preserving piecewise cubic Hermite interpolant (Fritsch-Carlson, the end
                conditions of scipy's ``PchipInterpolator`` = MATLAB's ``pchip``), then bilinear.

Columns: a column's profile runs from its shallowest to its deepest valid level. Above the
shallowest level the value is held at that level; below the deepest valid level the column is
invalid. A column with 2 valid levels is linear; with 3, the polynomial methods use 3.
The bilinear weights are renormalised over the valid corners; with no valid corner (of non-zero
weight) the point is invalid. Outside the grid or deeper than every column: invalid (NaN); nothing
is extrapolated.

Precompute (at snapshot load, per method): for every column and every segment of the depth axis
the Taylor coefficients ``c0..c3`` of the column's profile about the segment's top, for u and v.
A query then only locates its cell (index search), gathers 4 rows of 8 numbers and evaluates
cubics (Horner) and the bilinear weights: no fit, no Python loop per point.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator, PPoly

from .errors import InvalidQueryError, OutOfDomainError
from .snapshot import Snapshot

METHODS = ("nearest", "trilinear", "newton", "spline", "pchip")
NEWTON_LINEAR_ABOVE_M = 10.0    # the paper: linear in depth for h < 10 m ...
NEWTON_LINEAR_BELOW_M = 3500.0  # ... and for h > 3500 m
# A point this close to a bound is on it (a user types -0.4583333 for a bound stored as float32
# -0.458333313); also how close to a single-node axis a query must be.
EDGE_TOL_DEG = 1e-6             # degrees, horizontally
EDGE_TOL_M = 1e-6               # metres, in depth
_CHUNK = 16384                  # points per vectorised block (keeps gathers in cache)


def _short(x: float) -> str:
    """A number in an error message: as Python writes it, or in short form when huge."""
    return repr(float(x)) if abs(x) < 1e15 else f"{x:.6g}"


def _refuse_point(lat: float, lon: float, depth: float):
    """Why a scalar query is not a point (numbers in short form: 1e+300, not 300 digits)."""
    for name, x in (("latitude", lat), ("longitude", lon), ("depth", depth)):
        if not math.isfinite(x):
            raise InvalidQueryError(f"{name} {x} is not finite")
        if abs(x) >= 1e300:
            raise InvalidQueryError(f"{name} {x:.6g} is not a position on the Earth")
    raise InvalidQueryError(f"query ({lat:.6g}, {lon:.6g}, {depth:.6g}) is not a point")


def check_method(method: str) -> str:
    if method not in METHODS:
        raise InvalidQueryError(f"unknown interpolation method {method!r} "
                                f"(choose one of {', '.join(METHODS)})")
    return method


# ---------------------------------------------------------------------------- column fits
def _newton_ppoly(z: np.ndarray, y: np.ndarray) -> PPoly:
    """Piecewise Newton cubics through 4 levels m..m+3 around each segment (fewer levels: the
    polynomial through all of them), in PPoly's local form about each segment's top."""
    n = z.size
    c = np.zeros((4, n - 1, y.shape[1]))
    for s in range(n - 1):
        if n >= 4:
            m = min(max(s - 1, 0), n - 4)
            idx = list(range(m, m + 4))
        else:
            idx = list(range(n))
        x = z[idx]
        # Divided differences f[x0], f[x0,x1], ... (the Newton form).
        dd = [y[i].astype(np.float64) for i in idx]
        coefs = [dd[0]]
        for order in range(1, len(idx)):
            dd = [(dd[i + 1] - dd[i]) / (x[i + order] - x[i]) for i in range(len(dd) - 1)]
            coefs.append(dd[0])
        while len(coefs) < 4:
            coefs.append(np.zeros_like(coefs[0]))
        f0, f1, f2, f3 = coefs
        d0, d1, d2 = (z[s] - x[0]), (z[s] - x[1]) if len(x) > 1 else 0.0, \
            (z[s] - x[2]) if len(x) > 2 else 0.0
        t0 = f0 + f1 * d0 + f2 * d0 * d1 + f3 * d0 * d1 * d2
        t1 = f1 + f2 * (d0 + d1) + f3 * (d0 * d1 + d0 * d2 + d1 * d2)
        t2 = f2 + f3 * (d0 + d1 + d2)
        c[:, s] = (f3, t2, t1, t0)  # PPoly: highest power first
    return PPoly(c, z, extrapolate=False)


def _linear_ppoly(z: np.ndarray, y: np.ndarray) -> PPoly:
    slope = np.diff(y, axis=0) / np.diff(z)[:, None]
    return PPoly(np.stack([slope, y[:-1]]), z, extrapolate=False)


def _column_ppoly(method: str, z: np.ndarray, y: np.ndarray) -> PPoly:
    if method == "trilinear" or z.size == 2:
        return _linear_ppoly(z, y)
    if method == "spline":
        return CubicSpline(z, y, axis=0, bc_type="not-a-knot", extrapolate=False)
    if method == "pchip":
        return PchipInterpolator(z, y, axis=0, extrapolate=False)
    if method == "newton":
        return _newton_ppoly(z, y)
    raise AssertionError(method)


def evaluation_axis(depth: np.ndarray, method: str) -> np.ndarray:
    """Breakpoints of the depth segments a method evaluates on: the levels, plus 0 m on top
    (the held segment) and, for ``newton``, 10 m and 3500 m where they fall between levels."""
    extra = [0.0] if depth[0] > 0 else []
    if method == "newton":
        extra += [b for b in (NEWTON_LINEAR_ABOVE_M, NEWTON_LINEAR_BELOW_M)
                  if depth[0] < b < depth[-1]]
    return np.unique(np.concatenate([depth, extra]))


class ColumnCoefficients:
    """Per-segment Taylor coefficients of every column of one snapshot, for one method.

    ``rows``: float64 array ``(nseg * nlat * nlon, 8)``: for segment ``k``, column ``(j, i)``
    the row ``(k * nlat + j) * nlon + i`` holds ``u c0..c3, v c0..c3`` about ``axis[k]``; NaN
    where the column is invalid. ``nearest`` instead holds ``(zA, uA, vA, zB, uB, vB)``, the
    nearest valid levels above/at and below/at the segment.
    """

    def __init__(self, snapshot: Snapshot, method: str) -> None:
        check_method(method)
        self.method = method
        depth = snapshot.depth
        nz, ny, nx = snapshot.u.shape
        self.axis = evaluation_axis(depth, "newton" if method == "newton" else method)
        a, b = self.axis[:-1], self.axis[1:]
        nseg = max(a.size, 1)
        width = 6 if method == "nearest" else 8
        out = np.full((nseg, ny, nx, width), np.nan)
        if self.axis.size == 1:  # a single level at 0 m: one degenerate segment
            a = b = self.axis
        valid = np.isfinite(snapshot.u) & np.isfinite(snapshot.v)
        cols_u = snapshot.u.reshape(nz, -1)
        cols_v = snapshot.v.reshape(nz, -1)
        vflat = valid.reshape(nz, -1)
        # Group columns by their pattern of valid levels: one fit per group, vectorised.
        # The key of a column is its mask packed into bytes: exact for any number of levels.
        packed = np.ascontiguousarray(np.packbits(vflat.T, axis=1))
        keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
        _, group = np.unique(keys, return_inverse=True)
        group = group.ravel()
        order = np.argsort(group, kind="stable")
        starts = np.searchsorted(group[order], np.arange(group.max() + 2))
        flat_out = out.reshape(nseg, ny * nx, width)
        for g in range(starts.size - 1):
            cols = order[starts[g]:starts[g + 1]]
            levels = np.nonzero(vflat[:, cols[0]])[0]
            if levels.size == 0:
                continue
            z = depth[levels]
            yu = cols_u[np.ix_(levels, cols)]
            yv = cols_v[np.ix_(levels, cols)]
            flat_out[:, cols, :] = self._fit(method, z, yu, yv, a, b)
        self.rows = np.ascontiguousarray(out.reshape(nseg * ny * nx, width))
        self.nseg = nseg

    def _fit(self, method, z, yu, yv, a, b) -> np.ndarray:
        m = yu.shape[1]
        res = np.full((a.size, m, 6 if method == "nearest" else 8), np.nan)
        top, bottom = z[0], z[-1]
        hold = b <= top          # segments above the shallowest valid level: held value
        inside = (a >= top) & (b <= bottom) & (a < b)
        if method == "nearest":
            for k in np.nonzero(hold)[0]:
                res[k] = np.column_stack([np.full(m, top), yu[0], yv[0]] * 2)
            for k in np.nonzero(inside)[0]:
                ia = np.searchsorted(z, a[k], side="right") - 1   # deepest valid level <= a
                ib = np.searchsorted(z, b[k], side="left")        # shallowest valid level >= b
                res[k] = np.column_stack([np.full(m, z[ia]), yu[ia], yv[ia],
                                          np.full(m, z[ib]), yu[ib], yv[ib]])
            return res
        res[hold, :, 0] = yu[0]
        res[hold, :, 4] = yv[0]
        res[hold, :, 1:4] = 0.0
        res[hold, :, 5:8] = 0.0
        if z.size >= 2 and inside.any():
            y = np.concatenate([yu, yv], axis=1)
            ks = np.nonzero(inside)[0]
            starts = a[ks]
            if method == "newton":
                lin = (b[ks] <= NEWTON_LINEAR_ABOVE_M) | (starts >= NEWTON_LINEAR_BELOW_M)
                polys = [(_column_ppoly("newton", z, y), ~lin), (_linear_ppoly(z, y), lin)]
            else:
                polys = [(_column_ppoly(method, z, y), np.ones(ks.size, bool))]
            for poly, use in polys:
                if not use.any():
                    continue
                for order in range(4):
                    d = poly(starts[use], nu=order) / math.factorial(order)
                    res[ks[use], :, order] = d[:, :m]
                    res[ks[use], :, 4 + order] = d[:, m:]
        return res


def _aligned_zeros(shape: tuple[int, int], align: int = 64) -> np.ndarray:
    """Zeros whose rows start on cache-line boundaries (a 64-byte row is then one line)."""
    n = shape[0] * shape[1]
    raw = np.zeros(n + align // 8)
    offset = (-raw.ctypes.data % align) // 8
    return raw[offset:offset + n].reshape(shape)


# ---------------------------------------------------------------------------- the interpolator
class Interpolator:
    """Queries of one snapshot with one method. Construction validates and precomputes."""

    def __init__(self, snapshot: Snapshot, method: str) -> None:
        self.snapshot = snapshot
        self.method = check_method(method)
        self.columns = ColumnCoefficients(snapshot, method)
        self.lon = np.ascontiguousarray(snapshot.lon, dtype=np.float64)
        self.lat = np.ascontiguousarray(snapshot.lat, dtype=np.float64)
        self.axis = self.columns.axis
        self.nx, self.ny = self.lon.size, self.lat.size
        self.nseg = self.columns.nseg
        self._uniform = {}
        for name, ax in (("lon", self.lon), ("lat", self.lat)):
            d = np.diff(ax)
            if d.size and np.allclose(d, d[0], rtol=0, atol=1e-9 * max(1.0, abs(d[0]))):
                self._uniform[name] = (float(ax[0]), float(d[0]))
        # A global grid (uniform longitudes closing the circle): the cell east of the last
        # longitude wraps to the first, so no point is lost between them.
        dlon = self._uniform.get("lon", (0.0, 0.0))[1]
        self.periodic = bool(self.nx > 2 and dlon > 0 and
                             abs(self.lon[-1] + dlon - self.lon[0] - 360.0) < 1e-6 * dlon)
        rows = self.columns.rows
        if self.method == "nearest":
            self.rows = rows
            self.valid = np.isfinite(rows[:, 1])
        else:
            # Invalid rows become zeros with a validity weight of 0: the hot path needs no
            # isfinite/where, an invalid corner just weighs nothing.
            self.valid = np.isfinite(rows[:, 0])
            # trilinear needs c0, c1 only: 4 numbers a corner instead of 8 (half the gather).
            self.order = order = 2 if self.method == "trilinear" else 4
            keep = np.r_[0:order, 4:4 + order]
            zeroed = np.where(self.valid[:, None], rows[:, keep], 0.0)
            weight = self.valid.astype(np.float64)
            # Corners (i, j) and (i + 1, j) side by side: row b of ``_pairs`` holds rows b and
            # b + 1, so that one gather fetches both corners; ``rows`` is a view of its first
            # half. A single-longitude grid pairs each row with itself.
            m, width = zeroed.shape
            self._pairs = _aligned_zeros((m, 2 * width))
            self._wpairs = np.zeros((m, 2))
            self._pairs[:, :width] = zeroed
            self._wpairs[:, 0] = weight
            if self.nx > 1:
                self._pairs[:-1, width:] = zeroed[1:]
                self._wpairs[:-1, 1] = weight[1:]
                if self.periodic:
                    last = np.arange(self.nx - 1, m, self.nx)
                    self._pairs[last, width:] = zeroed[last - (self.nx - 1)]
                    self._wpairs[last, 1] = weight[last - (self.nx - 1)]
            else:
                self._pairs[:, width:] = zeroed
                self._wpairs[:, 1] = weight
            self.rows = self._pairs[:, :width]
        self.depth_max = float(self.axis[-1])
        # Deepest valid level of every column (NaN: no valid level), for column_bottom().
        valid = np.isfinite(snapshot.u) & np.isfinite(snapshot.v)
        last = snapshot.depth.size - 1 - np.argmax(valid[::-1], axis=0)
        self._bottom = np.where(valid.any(axis=0), snapshot.depth[last], np.nan).tolist()
        self._depth_table = None
        if self.axis.size > 1:
            step = float(np.min(np.diff(self.axis)))
            if self.depth_max / step < 2e6:
                grid = np.arange(int(self.depth_max / step) + 2) * step
                self._depth_step = step
                self._depth_table = np.clip(np.searchsorted(self.axis, grid, side="left") - 1,
                                            0, self.nseg - 1).astype(np.intp)
        self._lon_list = self.lon.tolist()
        self._lat_list = self.lat.tolist()
        self._axis_list = self.axis.tolist()

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed tables."""
        if self.method == "nearest":
            return int(self.rows.nbytes)
        return int(self._pairs.nbytes + self._wpairs.nbytes)

    # -- index search -----------------------------------------------------------------------
    def _locate_axis(self, ax: np.ndarray, x: np.ndarray, name: str):
        """Cell index and fraction along one horizontal axis; ok=False outside."""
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

    def _shift_lon(self, lon: np.ndarray) -> np.ndarray:
        """Bring query longitudes (any convention) into the grid's range."""
        lo = self.lon[0]
        if lon.size and lon.min() >= lo and lon.max() < lo + 360.0:
            return lon
        x = lo + np.mod(lon - lo, 360.0)
        if not self.periodic:  # just west of the west edge: not 360 degrees east of it
            x = np.where((x > self.lon[-1] + EDGE_TOL_DEG) & (x - 360.0 >= lo - EDGE_TOL_DEG),
                         x - 360.0, x)
        return x

    def velocity(self, lat, lon, depth) -> tuple[np.ndarray, np.ndarray]:
        """u, v (m/s) at arrays of points; NaN in both where a point is invalid."""
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.float64)
        lat, lon, depth = np.broadcast_arrays(lat, lon, depth)
        shape = lat.shape
        lat, lon, depth = lat.ravel(), lon.ravel(), depth.ravel()
        u = np.empty(lat.size)
        v = np.empty(lat.size)
        for s in range(0, lat.size, _CHUNK):
            sl = slice(s, s + _CHUNK)
            u[sl], v[sl] = self._block(lat[sl], lon[sl], depth[sl])
        return u.reshape(shape), v.reshape(shape)

    def _block(self, lat, lon, h):
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
            if not finite.all():  # NaN/inf in, NaN out: park them on a safe node first
                lat = np.where(finite, lat, self.lat[0])
                lon = np.where(finite, lon, self.lon[0])
                h = np.where(finite, h, 0.0)
            x = self._shift_lon(lon)
            i, fx, okx = self._locate_axis(self.lon, x, "lon")
            j, fy, oky = self._locate_axis(self.lat, lat, "lat")
            ok = finite & okx & oky & (h >= -EDGE_TOL_M) & (h <= self.depth_max + EDGE_TOL_M)
            h = np.clip(h, 0.0, self.depth_max)
            k = self._depth_index(h, ok)
            dz = h - self.axis[k]
        di = 1 if self.nx > 1 else 0
        dj = self.nx if self.ny > 1 else 0
        base = (k * self.ny + j) * self.nx + i
        base[~ok] = 0
        if self.method == "nearest":
            if self.periodic:
                di = np.where(i == self.nx - 1, 1 - self.nx, 1)
            corners = (base, base + di, base + dj, base + dj + di)
            return self._nearest(lat, x, h, i, j, corners, ok)
        gx, gy = 1.0 - fx, 1.0 - fy
        n = h.size
        order = self.order
        dzc = dz[:, None, None]
        num = np.zeros((n, 2))
        den = np.zeros(n)
        for b, wy in ((base, gy), (base + dj, fy)):
            # (point, corner, component, coefficient): Horner over the last axis for both
            # corners and both components at once.
            w = np.take(self._wpairs, b, axis=0)
            w[:, 0] *= gx * wy
            w[:, 1] *= fx * wy
            if order == 2:  # linear: c0 + dz c1, per corner and component
                r = np.take(self._pairs, b, axis=0).reshape(n, 2, 4)
                cu = r[:, :, 0] + dz[:, None] * r[:, :, 1]
                cv = r[:, :, 2] + dz[:, None] * r[:, :, 3]
                num[:, 0] += w[:, 0] * cu[:, 0] + w[:, 1] * cu[:, 1]
                num[:, 1] += w[:, 0] * cv[:, 0] + w[:, 1] * cv[:, 1]
            else:
                r = np.take(self._pairs, b, axis=0).reshape(n, 2, 2, order)
                c = r[..., order - 1]
                for q in range(order - 2, -1, -1):
                    c = r[..., q] + dzc * c
                num += w[:, 0, None] * c[:, 0] + w[:, 1, None] * c[:, 1]
            den += w[:, 0] + w[:, 1]
        num_u, num_v = num[:, 0], num[:, 1]
        valid = ok & (den > 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(valid, num_u / den, np.nan)
            v = np.where(valid, num_v / den, np.nan)
        return u, v

    def _depth_index(self, h: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Segment of each depth: the last breakpoint strictly above it (``h`` in
        ``(axis[k], axis[k+1]]``; the top breakpoint itself is in segment 0)."""
        if self._depth_table is None:
            k = np.searchsorted(self.axis, h, side="left") - 1
            np.clip(k, 0, self.nseg - 1, out=k)
            return k
        hh = np.where(ok, h, 0.0)
        k = self._depth_table[(hh / self._depth_step).astype(np.intp)]
        # The table is at most one segment short (its step is the thinnest segment).
        nxt = np.minimum(k + 1, self.nseg)
        k = k + ((hh > self.axis[nxt]) & (k + 1 < self.nseg))
        return k

    def _nearest(self, lat, x, h, i, j, corners, ok):
        ii = (i, (i + 1) % self.nx if self.nx > 1 else i)
        jj = (j, j + (1 if self.ny > 1 else 0))
        best_d = np.full(h.size, np.inf)
        u = np.full(h.size, np.nan)
        v = np.full(h.size, np.nan)
        plat = np.radians(lat)
        cos_p = np.cos(plat)
        for n, c in enumerate(corners):
            r = np.take(self.rows, c, axis=0)
            take_a = (h - r[:, 0]) <= (r[:, 3] - h)
            cu = np.where(take_a, r[:, 1], r[:, 4])
            cv = np.where(take_a, r[:, 2], r[:, 5])
            clat = np.radians(self.lat[jj[n // 2]])
            clon = self.lon[ii[n % 2]]
            hav = np.sin((clat - plat) / 2) ** 2 + cos_p * np.cos(clat) * \
                np.sin(np.radians(clon - x) / 2) ** 2
            better = np.isfinite(cu) & (hav < best_d)
            best_d = np.where(better, hav, best_d)
            u = np.where(better, cu, u)
            v = np.where(better, cv, v)
        u[~ok] = np.nan
        v[~ok] = np.nan
        return u, v

    # -- the scalar fast path -----------------------------------------------------------------
    def velocity_scalar(self, lat: float, lon: float, depth: float) -> tuple[float, float]:
        """u, v (m/s) at one point, in plain Python (no numpy per call). Raises
        :class:`OutOfDomainError`, naming the bound crossed, where the point is invalid."""
        if not (-1e300 < lat < 1e300 and -1e300 < lon < 1e300 and -1e300 < depth < 1e300):
            _refuse_point(lat, lon, depth)
        lo, la = self._lon_list, self._lat_list
        x = lo[0] + (lon - lo[0]) % 360.0
        if x > lo[-1] + EDGE_TOL_DEG and x - 360.0 >= lo[0] - EDGE_TOL_DEG \
                and not self.periodic:
            x -= 360.0  # just west of the west edge
        i, fx = self._locate_scalar(lo, x, "longitude", lon)
        j, fy = self._locate_scalar(la, lat, "latitude", lat)
        if depth < 0.0:
            if depth < -EDGE_TOL_M:
                raise OutOfDomainError(f"depth {_short(depth)} m is above the sea surface "
                                       "(depth >= 0)")
            depth = 0.0
        if depth > self.depth_max:
            if depth > self.depth_max + EDGE_TOL_M:
                raise OutOfDomainError(f"depth {_short(depth)} m is below the deepest level "
                                       f"{_short(self.depth_max)} m of the data")
            depth = self.depth_max
        ax = self._axis_list
        k = min(max(bisect.bisect_left(ax, depth) - 1, 0), self.nseg - 1)
        dz = depth - ax[k]
        nx, ny = self.nx, self.ny
        di = (1 if i < nx - 1 else 1 - nx) if nx > 1 else 0  # wraps east on a global grid
        dj = nx if ny > 1 else 0
        base = (k * ny + j) * nx + i
        rows = self.rows
        gx, gy = 1.0 - fx, 1.0 - fy
        if self.method == "nearest":
            return self._nearest_scalar(lat, x, depth, i, j, base, di, dj)
        num_u = num_v = den = 0.0
        valid = self.valid
        linear = self.order == 2
        for c, w in ((base, gx * gy), (base + di, fx * gy), (base + dj, gx * fy),
                     (base + dj + di, fx * fy)):
            if w > 0.0 and valid[c]:
                if linear:
                    r0, r1, r4, r5 = rows[c].tolist()
                    num_u += w * (r0 + dz * r1)
                    num_v += w * (r4 + dz * r5)
                else:
                    r0, r1, r2, r3, r4, r5, r6, r7 = rows[c].tolist()
                    num_u += w * (r0 + dz * (r1 + dz * (r2 + dz * r3)))
                    num_v += w * (r4 + dz * (r5 + dz * (r6 + dz * r7)))
                den += w
        if den <= 0.0:
            raise OutOfDomainError(f"no valid data around ({lat}, {lon}) at {depth} m "
                                   "(land, or below the seabed of every surrounding column)")
        return num_u / den, num_v / den

    def column_bottom(self, lat: float, lon: float) -> float:
        """The deepest depth (m) at which this method has a value at (lat, lon): the deepest
        valid level of the surrounding columns that the point's value can come from (those of
        non-zero bilinear weight; all four for ``nearest``). Raises where the point is outside
        the grid or no column around it has data."""
        lo = self._lon_list
        x = lo[0] + (lon - lo[0]) % 360.0
        if x > lo[-1] + EDGE_TOL_DEG and x - 360.0 >= lo[0] - EDGE_TOL_DEG \
                and not self.periodic:
            x -= 360.0
        i, fx = self._locate_scalar(lo, x, "longitude", lon)
        j, fy = self._locate_scalar(self._lat_list, lat, "latitude", lat)
        nx, ny = self.nx, self.ny
        i1 = (i + 1) % nx if nx > 1 else i
        j1 = j + 1 if ny > 1 else j
        corners = ((j, i, (1 - fx) * (1 - fy)), (j, i1, fx * (1 - fy)), (j1, i, (1 - fx) * fy),
                   (j1, i1, fx * fy))
        near = self.method == "nearest"
        found = [self._bottom[a][b] for a, b, w in corners if (w > 0.0 or near)]
        found = [z for z in found if z == z]
        if not found:
            raise OutOfDomainError(f"no valid column around ({lat:.6g}, {lon:.6g})")
        return max(found)

    def _locate_scalar(self, ax: list, x: float, name: str, given: float):
        n = len(ax)
        if n == 1:
            if abs(x - ax[0]) > EDGE_TOL_DEG:
                raise OutOfDomainError(f"{name} {_short(given)} is not the data's only "
                                       f"{name} {_short(ax[0])}")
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
            raise OutOfDomainError(f"{name} {_short(given)} is outside the data ({side} bound "
                                   f"{_short(bound)})")
        i = min(max(bisect.bisect_right(ax, x) - 1, 0), n - 2)
        return i, (x - ax[i]) / (ax[i + 1] - ax[i])

    def _nearest_scalar(self, lat, x, depth, i, j, base, di, dj):
        best = None
        p = math.radians(lat)
        for c, ci, cj in ((base, i, j), (base + di, i + di, j), (base + dj, i, j + (dj > 0)),
                          (base + dj + di, i + di, j + (dj > 0))):
            za, ua, va, zb, ub, vb = self.rows[c].tolist()
            cu, cv = (ua, va) if (depth - za) <= (zb - depth) else (ub, vb)
            if cu != cu:
                continue
            q = math.radians(self._lat_list[cj])
            hav = math.sin((q - p) / 2) ** 2 + math.cos(p) * math.cos(q) * \
                math.sin(math.radians(self._lon_list[ci] - x) / 2) ** 2
            if best is None or hav < best[0]:
                best = (hav, cu, cv)
        if best is None:
            raise OutOfDomainError(f"no valid column around ({lat}, {x}) at {depth} m")
        return best[1], best[2]

