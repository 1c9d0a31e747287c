"""Column fits: for every column of a snapshot and every depth segment, the Taylor coefficients
of the column's profile about the segment's top, for each method (the precompute)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..snapshot import Snapshot
from .methods import Method

if TYPE_CHECKING:
    from scipy.interpolate import PPoly

NEWTON_LINEAR_ABOVE_M = 10.0    # the paper: linear in depth for h < 10 m ...
NEWTON_LINEAR_BELOW_M = 3500.0  # ... and for h > 3500 m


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
    from scipy.interpolate import PPoly  # scipy where it is used: commands start without it
    return PPoly(c, z, extrapolate=False)


def _linear_at(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The piecewise-linear interpolant of ``y`` (levels ``z``, columns along axis 1) and its
    slope at ``x`` (each within [z[0], z[-1]]): the value and first derivative a linear
    ``PPoly`` gives, with the same arithmetic (segment j holds [z[j], z[j+1]), the last one its
    end too), without scipy, which a trilinear table does not need."""
    slope = np.diff(y, axis=0) / np.diff(z)[:, None]
    j = np.clip(np.searchsorted(z, x, side="right") - 1, 0, z.size - 2)
    return slope[j] * (x - z[j])[:, None] + y[j], slope[j]


def _on_breakpoint(z: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Which of ``starts`` (segment tops, each in [z[0], z[-1])) are breakpoints ``z`` of a
    fit, and the fit's interval of each (None: none is)."""
    j = np.clip(np.searchsorted(z, starts, side="right") - 1, 0, z.size - 2)
    at = np.nonzero(z[j] == starts)[0]
    return (at, j[at]) if at.size else None


def valid_patterns(valid: np.ndarray) -> np.ndarray:
    """A group number for each column of ``valid`` ``(levels, columns)``, the same for the
    columns with the same pattern of valid levels (a column's key is its mask packed into
    bytes: exact for any number of levels)."""
    packed = np.ascontiguousarray(np.packbits(valid.T, axis=1))
    keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
    return np.unique(keys, return_inverse=True)[1].ravel()


def _column_ppoly(method: Method, z: np.ndarray, y: np.ndarray) -> PPoly:
    from scipy.interpolate import CubicSpline, PchipInterpolator
    if method == "spline":
        return CubicSpline(z, y, axis=0, bc_type="not-a-knot", extrapolate=False)
    if method == "pchip":
        return PchipInterpolator(z, y, axis=0, extrapolate=False)
    if method == "newton":
        return _newton_ppoly(z, y)
    raise AssertionError(method)


def evaluation_axis(depth: np.ndarray, method: Method) -> np.ndarray:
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

    def __init__(self, snapshot: Snapshot, method: Method) -> None:
        self.method = method
        depth = snapshot.depth
        nz, ny, nx = snapshot.u.shape
        self.axis = evaluation_axis(depth, method)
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
        group = valid_patterns(vflat)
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

    def _fit(self, method: Method, z: np.ndarray, yu: np.ndarray, yv: np.ndarray, a: np.ndarray,
             b: np.ndarray) -> np.ndarray:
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
            linear = method == "trilinear" or z.size == 2
            if linear:
                lin = np.ones(ks.size, bool)
            elif method == "newton":
                lin = (b[ks] <= NEWTON_LINEAR_ABOVE_M) | (starts >= NEWTON_LINEAR_BELOW_M)
            else:
                lin = np.zeros(ks.size, bool)
            if lin.any():
                value, slope = _linear_at(z, y, starts[lin])
                res[ks[lin], :, 0], res[ks[lin], :, 4] = value[:, :m], value[:, m:]
                res[ks[lin], :, 1], res[ks[lin], :, 5] = slope[:, :m], slope[:, m:]
                res[ks[lin], :, 2:4] = 0.0
                res[ks[lin], :, 6:8] = 0.0
            if not lin.all():
                poly, use = _column_ppoly(method, z, y), np.nonzero(~lin)[0]
                # A segment that starts on a breakpoint of the fit (a valid level) has the
                # polynomial's own coefficients there: taken, not evaluated (the same numbers:
                # PPoly's derivative at its breakpoint is c * order!, divided again here).
                at = _on_breakpoint(z, starts[use])
                if at is not None:
                    k_at, j_at = ks[use[at[0]]], at[1]
                    c = poly.c[::-1, j_at]  # (order, segment, column): lowest power first
                    res[k_at, :, 0:4] = c[:, :, :m].transpose(1, 2, 0)
                    res[k_at, :, 4:8] = c[:, :, m:].transpose(1, 2, 0)
                    use = np.delete(use, at[0])
                for order in range(4) if use.size else ():
                    d = poly(starts[use], nu=order) / math.factorial(order)
                    res[ks[use], :, order] = d[:, :m]
                    res[ks[use], :, 4 + order] = d[:, m:]
        return res


def spans(valid: np.ndarray) -> np.ndarray:
    """Per column of ``valid`` ``(levels, columns)``: its first and last valid level and how
    many are valid (``-1, -1, 0`` where none is), as an ``(columns, 3)`` int array. Found by
    reductions along the levels in the smallest integers that hold them (a tile of 50 levels
    and 4225 columns: a seventh of the time of ``argmax`` and a ``bool`` sum)."""
    nz = valid.shape[0]
    small = np.dtype(np.uint8 if nz < 255 else np.uint16 if nz < 65535 else np.int64)
    flags: np.ndarray = valid.view(np.uint8) if valid.dtype == np.bool_ else \
        valid.astype(np.uint8)
    count = np.add.reduce(flags, axis=0, dtype=small)
    # the largest of (levels from the bottom + 1) where valid: nz - first (0 where none);
    # of (level + 1): last + 1 (0 where none)
    up: np.ndarray = np.arange(nz, 0, -1, dtype=small)[:, None]
    down: np.ndarray = np.arange(1, nz + 1, dtype=small)[:, None]
    from_bottom = np.maximum.reduce(flags * up, axis=0)
    from_top = np.maximum.reduce(flags * down, axis=0)
    out = np.empty((valid.shape[1], 3), dtype=np.int64)
    out[:, 0] = from_bottom
    np.subtract(nz, out[:, 0], out=out[:, 0])
    out[from_bottom == 0, 0] = -1
    out[:, 1] = from_top
    out[:, 1] -= 1
    out[:, 2] = count
    return out


def placed(depth: np.ndarray, axis: np.ndarray, span: np.ndarray, k: np.ndarray,
           col: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple]:
    """Whether segment ``k[p]`` of column ``col[p]`` (valid levels spanning ``span[col]``) is
    held (above the shallowest valid level) or inside (between the shallowest and the
    deepest), by the table's rule; the segments' tops and bottoms, and the columns' spans."""
    a, b = axis[:-1], axis[1:]
    if axis.size == 1:  # a single level at 0 m: one degenerate segment
        a = b = axis
    first, last, count = (x[col] for x in span.T)
    has = count > 0
    top = np.where(has, depth[np.maximum(first, 0)], np.inf)
    bottom = np.where(has, depth[np.maximum(last, 0)], -np.inf)
    ak, bk = a[k], b[k]
    return (bk <= top) & has, (ak >= top) & (bk <= bottom) & (ak < bk), ak, bk, \
        (first, last, count)


def brackets(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
             span: np.ndarray, k: np.ndarray, col: np.ndarray, where: tuple | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where segments ``k`` of columns ``col`` of ``u``, ``v`` ``(levels, columns)`` (valid
    levels spanning ``span[col]``, :func:`spans`) stand in their column, by the table's rule:
    the rows held (the segment above the shallowest valid level) with that level, the rows
    inside (between the shallowest and the deepest), and for those the valid levels at or above
    the segment's top and at or below its bottom, and those segments' tops:
    ``hold, first level, inside, ia, ib, top``; ``where``: :func:`placed`'s answer for these
    rows, where the caller has it already."""
    nz = u.shape[0]
    held, within, ak, bk, (first, last, count) = \
        placed(depth, axis, span, k, col) if where is None else where
    hold, inside = np.nonzero(held)[0], np.nonzero(within)[0]
    # A segment inside a column starts and ends on levels (0 m is above every valid level);
    # the valid levels around it are those, unless the column has a gap there: found once a
    # segment of the axis, taken for each row
    a, b = (axis[:-1], axis[1:]) if axis.size > 1 else (axis, axis)
    ka = k[inside]
    ia = np.clip(np.searchsorted(depth, a), 0, nz - 1)[ka]
    ib = np.clip(np.searchsorted(depth, b), 0, nz - 1)[ka]
    gaps = np.nonzero(count[inside] != last[inside] - first[inside] + 1)[0]
    if gaps.size:  # the deepest valid level at or above, the shallowest at or below
        cg = col[inside[gaps]]
        valid = np.isfinite(u[:, cg]) & np.isfinite(v[:, cg])
        level = np.arange(nz)[:, None]
        above = np.maximum.accumulate(np.where(valid, level, -1), axis=0)
        below = np.minimum.accumulate(np.where(valid, level, nz)[::-1], axis=0)[::-1]
        n = np.arange(gaps.size)
        ia[gaps] = np.clip(above[ia[gaps], n], 0, nz - 1)
        ib[gaps] = np.clip(below[ib[gaps], n], 0, nz - 1)
    return hold, first[hold], inside, ia, ib, ak[inside]


def weighed_rows(rows: np.ndarray, order: int) -> np.ndarray:
    """Rows ``u c0..c3, v c0..c3`` (NaN: no data) as the hot path reads them:
    ``u c0..c(order-1), v c0..c(order-1), valid``, zeros and a validity of 0 where invalid."""
    valid = np.isfinite(rows[:, 0])
    out = np.empty((rows.shape[0], 2 * order + 1))
    out[:, :2 * order] = np.where(valid[:, None], rows[:, np.r_[0:order, 4:4 + order]], 0.0)
    out[:, 2 * order] = valid
    return out


def _f64(x: np.ndarray) -> np.ndarray:
    return x.astype(np.float64, copy=False)


def linear_rows_at(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
                   k: np.ndarray, col: np.ndarray, method: Method,
                   span: np.ndarray | None = None) -> np.ndarray:
    """Rows of :class:`ColumnCoefficients` for ``trilinear`` or ``nearest`` on a shared depth
    axis (``depth`` its levels, ``axis`` their :func:`evaluation_axis`): the row of segment
    ``k[p]`` of column ``col[p]`` of ``u``, ``v`` ``(levels, columns)`` for every ``p``, with the
    table's arithmetic, computed for those rows alone (no table: the fits on demand); ``span``:
    :func:`spans` of the columns (None: found here). A segment's breakpoints are levels (or
    the 0 m on top, never inside a column), so the valid levels that bracket it are the valid
    level at or above its top and the one at or below its bottom (:func:`brackets`)."""
    if span is None:
        span = spans(np.isfinite(u) & np.isfinite(v))
    width = 6 if method == "nearest" else 8
    out = np.full((k.size, width), np.nan)
    hold, fh, inside, ia, ib, ai = brackets(depth, axis, u, v, span, k, col)
    ch, ci = col[hold], col[inside]
    # u, v may be as stored (float32, a tile read compact): the values taken are converted
    # (exactly) before any arithmetic, so the rows are those of float64 data to the bit.
    uh, vh = _f64(u[fh, ch]), _f64(v[fh, ch])
    top = depth[fh]
    if inside.size:
        za, zb = depth[ia], depth[ib]
        ua, va, ub, vb = (_f64(x) for x in (u[ia, ci], v[ia, ci], u[ib, ci], v[ib, ci]))
        if method == "nearest":
            out[inside] = np.stack([za, ua, va, zb, ub, vb], axis=-1)
        else:
            su, sv = (ub - ua) / (zb - za), (vb - va) / (zb - za)
            start = ai - za
            out[inside, 0], out[inside, 4] = su * start + ua, sv * start + va
            out[inside, 1], out[inside, 5] = su, sv
            out[inside, 2:4] = out[inside, 6:8] = 0.0
    if method == "nearest":
        out[hold] = np.stack([top, uh, vh, top, uh, vh], axis=-1)
    else:
        out[hold] = 0.0
        out[hold, 0], out[hold, 4] = uh, vh
    return out


def weighed_linear_rows_at(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
                           k: np.ndarray, col: np.ndarray,
                           span_of: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``weighed_rows(linear_rows_at(..., "trilinear", span), 2)`` (the rows trilinear reads on
    demand), to the bit, made straight in that form: a segment that starts on a level and
    whose two levels are valid in u and v (nearly every row read) is the line between them,
    taken from those four values alone; of the others, a row neither held nor inside its
    column's valid levels (:func:`placed`: land, below the seabed) has no data (zeros), and
    only the rest (the segment held above, gaps) go through :func:`linear_rows_at`;
    ``span_of(cols)`` (:func:`spans`, right at least at ``cols``) is asked for the columns of
    the rows the line does not make."""
    nz = depth.size
    off = axis.size - nz  # 1 where 0 m was put on top of the levels
    # Made as five arrays (u c0, u c1, v c0, v c1, valid), each contiguous; the rows are its
    # transpose.
    o = np.empty((5, k.size))
    out = o.T
    if nz < 2 or off not in (0, 1):  # no line between two levels: every row the table's way
        slow = np.arange(k.size)
    else:
        ncol = u.shape[1]
        # per segment: its upper level, the gap to the next and its top's offset from that
        # level (the same subtractions as per row, made once a segment)
        lev_of = np.maximum(np.arange(axis.size - 1) - off, 0)
        gap_of = depth[lev_of + 1] - depth[lev_of]
        start_of = axis[:-1] - depth[lev_of]
        at = lev_of[k] * ncol + col
        uf, vf = u.reshape(-1), v.reshape(-1)
        ua, va = _f64(uf[at]), _f64(vf[at])
        at += ncol
        ub, vb = _f64(uf[at]), _f64(vf[at])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            # all four finite where their sum is (a sum that overflows only sends a row the
            # slow way, which makes the same row)
            total = ua + ub
            total += va
            total += vb
            fast = np.isfinite(total)
            fast &= k >= off
            gap, start = gap_of[k], start_of[k]
            np.divide(np.subtract(ub, ua, out=ub), gap, out=o[1])
            np.divide(np.subtract(vb, va, out=vb), gap, out=o[3])
            np.add(np.multiply(o[1], start, out=o[0]), ua, out=o[0])
            np.add(np.multiply(o[3], start, out=o[2]), va, out=o[2])
        o[4] = np.isfinite(o[0])
        bad = np.nonzero(fast & (o[4] == 0.0))[0]  # a line that overflowed: no data
        out[bad, :4] = 0.0
        slow = np.nonzero(~fast)[0]
    if slow.size:
        span = span_of(col[slow])
        # neither held nor inside by the table's rule (land, below the column's deepest valid
        # level): no data
        held, within = placed(depth, axis, span, k[slow], col[slow])[:2]
        dead = ~(held | within)
        out[slow[dead]] = 0.0
        slow = slow[~dead]
        if slow.size:
            out[slow] = weighed_rows(linear_rows_at(depth, axis, u, v, k[slow], col[slow],
                                                    Method.TRILINEAR, span), 2)
    return out
