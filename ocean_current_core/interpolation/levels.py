"""Per-column depth axes (terrain-following s-levels): each column its own level depths.

A column of an s-level snapshot has the same number of levels as every other, at depths of its
own. Its breakpoints are its levels, plus 0 m on top when the shallowest level is the model's
top level (the held segment), plus, for ``newton``, 10 m and 3500 m clipped into the column's
range (so every column has the same number of segments; a clipped breakpoint makes a segment
of zero width, never chosen for a depth inside the column). A corner column is then evaluated
at the query depth in its own segment, and the corners are combined as on z-levels; where the
depth is outside a column's range that corner has no value (weight 0).

The fits are those of :mod:`.columns` (scipy's CubicSpline not-a-knot and PchipInterpolator,
the 4-point Newton cubic, linear), written here vectorised over columns whose knots differ:
the spline's derivative system solved as a batch, pchip's derivative rule as scipy writes it.
On one shared axis they give the answers of :mod:`.columns` (tested to 1e-12).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from ..errors import GridError, OutOfDomainError
from ..grid import Grid, short
from ..snapshot import Snapshot
from .columns import NEWTON_LINEAR_ABOVE_M, NEWTON_LINEAR_BELOW_M, valid_patterns
from .depth import EDGE_TOL_M
from .methods import Method

_SOLVE_CHUNK = 4096  # columns per batched spline solve
_GUESS_BINS = 4096
_GUESS_CLASSES = 32


def column_breaks(depth: np.ndarray, method: Method, held: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints ``(columns, nb)`` of the columns of ``depth`` ``(levels, rows, cols)``, and
    which columns have no usable axis (depths not finite or not ascending)."""
    nz = depth.shape[0]
    z = depth.reshape(nz, -1).T.astype(np.float64)
    bad = ~np.all(np.isfinite(z), axis=1) | (np.any(np.diff(z, axis=1) <= 0, axis=1)
                                              if nz > 1 else np.zeros(z.shape[0], bool))
    z[bad] = 0.0  # a column without a usable axis: every segment empty, and no data
    parts = [z]
    if held:
        parts.insert(0, np.minimum(0.0, z[:, :1]))
    if method == "newton":
        for b in (NEWTON_LINEAR_ABOVE_M, NEWTON_LINEAR_BELOW_M):
            parts.append(np.clip(np.full((z.shape[0], 1), b), z[:, :1], z[:, -1:]))
    out = np.sort(np.concatenate(parts, axis=1), axis=1)
    if out.shape[1] == 1:
        out = np.concatenate([out, out], axis=1)
    return np.ascontiguousarray(out), bad


class ColumnDepthAxes:
    """The breakpoints of every column; segment ``k`` of column ``c`` holds depths
    ``breaks[c, k] < h <= breaks[c, k + 1]`` (its top breakpoint in segment 0)."""

    def __init__(self, breaks: np.ndarray, empty: np.ndarray) -> None:
        self.breaks = breaks
        self.ncol, nb = breaks.shape
        self.nseg = nb - 1
        self._flat = breaks.ravel()
        self._steps = max(1, math.ceil(math.log2(nb + 1)))
        ok = ~empty
        self.max = float(breaks[ok, -1].max()) if ok.any() else 0.0
        self.top = breaks[:, 0].copy()
        self.top[empty] = np.inf
        self.bottom = np.where(empty, -np.inf, breaks[:, -1])
        self._lists: dict[int, list[float]] = {}
        self._top_list, self._bottom_list = self.top.tolist(), self.bottom.tolist()
        self._guess_table(empty)

    @property
    def nbytes(self) -> int:
        """Bytes held: the breakpoints, the per-column arrays and lists (a list's float about
        32 bytes), the guess table."""
        arrays = (self.breaks, self.top, self.bottom, self._top0, self._inv_span,
                  self._class_base, self._guess)
        lists = len(self._top_list) + len(self._bottom_list) + \
            sum(len(x) for x in self._lists.values())
        return int(sum(a.nbytes for a in arrays)) + 32 * lists

    def inside(self, h: np.ndarray) -> np.ndarray:
        """Depths within the deepest column's range (each column is checked per corner)."""
        return (h >= -EDGE_TOL_M) & (h <= self.max + EDGE_TOL_M)

    def _guess_table(self, empty: np.ndarray) -> None:
        """A first guess of the segment from the depth's fraction of its column's range: the
        typical breakpoint fractions (their median) of the columns of about the same range
        (s-levels stretch with depth: a column's fractions follow from its range), tabulated
        in ``_GUESS_BINS`` steps for each of ``_GUESS_CLASSES`` classes of range (quantiles of
        the columns' ranges)."""
        span = self.breaks[:, -1] - self.breaks[:, 0]
        ok = ~empty & (span > 0)
        self._top0 = np.ascontiguousarray(self.breaks[:, 0])  # a copy: 4x faster to gather
        self._inv_span = np.where(ok, 1.0 / np.where(ok, span, 1.0), 0.0)
        self._class_base = np.zeros(self.ncol, np.intp)
        if not ok.any():
            self._guess = np.zeros(_GUESS_BINS, np.intp)
            return
        frac = (self.breaks[ok] - self.breaks[ok, :1]) / span[ok, None]
        edges = np.quantile(span[ok], np.linspace(0.0, 1.0, _GUESS_CLASSES + 1)[1:-1])
        cls = np.searchsorted(edges, span[ok])
        t = (np.arange(_GUESS_BINS) + 0.5) / _GUESS_BINS
        table = np.zeros((_GUESS_CLASSES, _GUESS_BINS), np.intp)
        for c in np.unique(cls):
            typical = np.median(frac[cls == c], axis=0)
            table[c] = np.clip(np.searchsorted(typical, t, side="left") - 1, 0, self.nseg - 1)
        self._guess = table.ravel()
        self._class_base[ok] = cls * _GUESS_BINS

    def guess(self, h: np.ndarray, col: np.ndarray) -> np.ndarray:
        """The first guess of the segments of depths ``h`` in columns ``col`` (right for most
        points; :meth:`correct` makes it right)."""
        t = (h - self._top0[col]) * self._inv_span[col]
        return self._guess[self._class_base[col] +
                           np.clip((t * _GUESS_BINS).astype(np.intp), 0, _GUESS_BINS - 1)]

    def _binary(self, hh: np.ndarray, col: np.ndarray) -> np.ndarray:
        nb = self.nseg + 1
        lo = np.zeros(hh.shape, np.intp)
        hi = np.full(hh.shape, nb, np.intp)
        start = col * nb
        for _ in range(self._steps):  # lo = how many breakpoints lie above (< h)
            mid = (lo + hi) >> 1
            less = np.take(self._flat, start + np.minimum(mid, nb - 1)) < hh
            less &= mid < hi
            lo = np.where(less, mid + 1, lo)
            hi = np.where(less, hi, mid)
        return np.clip(lo - 1, 0, self.nseg - 1)

    def correct(self, hh: np.ndarray, col: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Segment ``k`` where it holds ``hh`` (most points: a neighbouring column's segment, or
        the guess, is right), moved where not (:meth:`move`). ``hh`` may lie beyond the
        column's range: segment 0 holds what is above it, the last what is below."""
        nb = self.nseg + 1
        flat = self._flat
        start = col * nb
        lo_ok = (k == 0) | (np.take(flat, start + k) < hh)
        hi_ok = (k == self.nseg - 1) | (np.take(flat, start + k + 1) >= hh)
        bad = np.nonzero(~(lo_ok & hi_ok))[0]
        if bad.size:
            k[bad] = self.move(hh[bad], col[bad], k[bad])
        return k

    def move(self, hh: np.ndarray, col: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The segments holding ``hh`` from segments ``k`` that do not: a step or two, then
        the binary search for the points still not there."""
        nb = self.nseg + 1
        last = self.nseg - 1
        flat = self._flat
        start = col * nb
        k = k.copy()
        for _ in range(2):
            k += (np.take(flat, start + k + 1) < hh) & (k < last)
            k -= (np.take(flat, start + k) >= hh) & (k > 0)
        still = ~(((k == 0) | (np.take(flat, start + k) < hh)) &
                  ((k == last) | (np.take(flat, start + k + 1) >= hh)))
        if still.any():
            k[still] = self._binary(hh[still], col[still])
        return k

    def _clipped(self, h: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        top, bottom = self.top[col], self.bottom[col]
        inside = (h >= top - EDGE_TOL_M) & (h <= bottom + EDGE_TOL_M)
        return np.clip(h, np.where(inside, top, 0.0), np.where(inside, bottom, 0.0)), inside

    def index(self, h: np.ndarray, col: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, dz, inside)`` of depths ``h`` in columns ``col``: the table row
        (``k * ncol + col``), the depth below the segment's top, and whether the column has the
        depth (to the tolerance; then on its range)."""
        hh, inside = self._clipped(h, col)
        k = self.correct(hh, col, self.guess(hh, col))
        return k * self.ncol + col, hh - np.take(self._flat, col * (self.nseg + 1) + k), inside

    def index_near(self, h: np.ndarray, col: np.ndarray, near: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`index`, starting from segment ``near`` (a neighbouring column's: its levels
        are alike, so a step or two finds the segment)."""
        hh, inside = self._clipped(h, col)
        k = self.correct(hh, col, near.copy())
        return k * self.ncol + col, hh - np.take(self._flat, col * (self.nseg + 1) + k), inside

    def check_scalar(self, h: float) -> float:
        """``h`` on the surface or the deepest level where within the tolerance; raises above
        the surface or below every column's deepest level."""
        if h < -EDGE_TOL_M:
            raise OutOfDomainError(f"depth {short(h)} m is above the sea surface (depth >= 0)")
        if h > self.max + EDGE_TOL_M:
            raise OutOfDomainError(f"depth {short(h)} m is below the deepest level "
                                   f"{short(self.max)} m of the data")
        return h


# -- fits on knots that differ per column --------------------------------------------------
def _slopes(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.diff(y, axis=0) / np.diff(z, axis=0)[:, :, None]


def _spline_derivatives(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot derivatives of scipy's not-a-knot CubicSpline, per column (z (L, m), y (L, m, 2))."""
    L, m = z.shape
    dx = np.diff(z, axis=0)
    sl = _slopes(z, y)
    out = np.empty_like(y)
    for s in range(0, m, _SOLVE_CHUNK):
        c = slice(s, s + _SOLVE_CHUNK)
        d, q = dx[:, c].T, sl[:, c].transpose(1, 0, 2)  # (n, L-1), (n, L-1, 2)
        n = d.shape[0]
        A = np.zeros((n, L, L))
        b = np.empty((n, L, 2))
        if L == 3:
            A[:, 0, 0] = A[:, 0, 1] = A[:, 2, 1] = A[:, 2, 2] = 1.0
            A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = d[:, 1], 2 * (d[:, 0] + d[:, 1]), d[:, 0]
            b[:, 0] = 2 * q[:, 0]
            b[:, 1] = 3 * (d[:, 0, None] * q[:, 1] + d[:, 1, None] * q[:, 0])
            b[:, 2] = 2 * q[:, 1]
        else:
            r = np.arange(1, L - 1)
            A[:, r, r - 1] = d[:, 1:]
            A[:, r, r] = 2 * (d[:, :-1] + d[:, 1:])
            A[:, r, r + 1] = d[:, :-1]
            b[:, 1:-1] = 3 * (d[:, 1:, None] * q[:, :-1] + d[:, :-1, None] * q[:, 1:])
            w = d[:, 0] + d[:, 1]
            A[:, 0, 0], A[:, 0, 1] = d[:, 1], w
            b[:, 0] = ((d[:, 0] + 2 * w)[:, None] * d[:, 1, None] * q[:, 0]
                       + (d[:, 0] ** 2)[:, None] * q[:, 1]) / w[:, None]
            w = d[:, -1] + d[:, -2]
            A[:, -1, -1], A[:, -1, -2] = d[:, -2], w
            b[:, -1] = ((d[:, -1] ** 2)[:, None] * q[:, -2]
                        + (2 * w + d[:, -1])[:, None] * d[:, -2, None] * q[:, -1]) / w[:, None]
        out[:, c] = np.linalg.solve(A, b).transpose(1, 0, 2)
    return out


def _edge(h0: np.ndarray, h1: np.ndarray, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    mask = np.sign(d) != np.sign(m0)
    mmm = ~mask & (np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3.0 * np.abs(m0))
    d = np.where(mask, 0.0, d)
    return np.where(mmm, 3.0 * m0, d)


def pchip_derivatives(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot derivatives of scipy's PchipInterpolator, per column (z (L, m), y (L, m, 2); n >= 3
    knots): its harmonic means and its one-sided ends, the same arithmetic."""
    hk = np.diff(z, axis=0)[:, :, None] * np.ones((1, 1, y.shape[2]))
    mk = _slopes(z, y)
    smk = np.sign(mk)
    cond = (smk[1:] != smk[:-1]) | (mk[1:] == 0) | (mk[:-1] == 0)
    w1 = 2 * hk[1:] + hk[:-1]
    w2 = hk[1:] + 2 * hk[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        whmean = (w1 / mk[:-1] + w2 / mk[1:]) / (w1 + w2)
        inner = np.where(cond, 0.0, 1.0 / whmean)
    dk = np.zeros_like(y)
    dk[1:-1] = inner
    dk[0] = _edge(hk[0], hk[1], mk[0], mk[1])
    dk[-1] = _edge(hk[-1], hk[-2], mk[-1], mk[-2])
    return dk


def _newton_taylor(z: np.ndarray, y: np.ndarray, p: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Taylor coefficients about ``a`` (nseg, m) of the Newton polynomial of each segment's
    interval ``p``: through levels m..m+3 around it (all levels when fewer than 4)."""
    L = z.shape[0]
    cols = np.arange(z.shape[1])[None, :]
    n = min(L, 4)
    first = np.clip(p - 1, 0, L - 4) if L >= 4 else np.zeros_like(p)
    x = [z[first + q, cols] for q in range(n)]
    dd = [y[first + q, cols] for q in range(n)]
    coefs = [dd[0]]
    for order in range(1, n):
        dd = [(dd[q + 1] - dd[q]) / (x[q + order] - x[q])[..., None] for q in range(len(dd) - 1)]
        coefs.append(dd[0])
    while len(coefs) < 4:
        coefs.append(np.zeros_like(coefs[0]))
        x.append(np.zeros_like(x[0]))
    f0, f1, f2, f3 = coefs
    d0, d1, d2 = [(a - x[q])[..., None] for q in range(3)]
    return np.stack([f0 + f1 * d0 + f2 * d0 * d1 + f3 * d0 * d1 * d2,
                     f1 + f2 * (d0 + d1) + f3 * (d0 * d1 + d0 * d2 + d1 * d2),
                     f2 + f3 * (d0 + d1 + d2), f3], axis=-1)


def _piece_taylor(method: Method, z: np.ndarray, y: np.ndarray, p: np.ndarray, a: np.ndarray
                  ) -> np.ndarray:
    """Taylor coefficients (nseg, m, 2, 4) about ``a`` of the method's piece on interval p."""
    L = z.shape[0]
    cols = np.arange(z.shape[1])[None, :]
    if L == 1:
        out = np.zeros(a.shape + (2, 4))
        out[..., 0] = y[0][None]
        return out
    if method == "newton" and L > 2:
        return _newton_taylor(z, y, p, a)
    z0, z1 = z[p, cols], z[p + 1, cols]
    y0, y1 = y[p, cols], y[p + 1, cols]
    h = (z1 - z0)[..., None]
    slope = (y1 - y0) / h
    if method in ("trilinear", "newton") or L == 2:
        c = [y0, slope, np.zeros_like(y0), np.zeros_like(y0)]
    else:
        s = _spline_derivatives(z, y) if method == "spline" else pchip_derivatives(z, y)
        s0, s1 = s[p, cols], s[p + 1, cols]
        t = (s0 + s1 - 2 * slope) / h
        c = [y0, s0, (slope - s0) / h - t, t / h]
    t = (a - z0)[..., None]
    return np.stack([c[0] + t * (c[1] + t * (c[2] + t * c[3])),
                     c[1] + t * (2 * c[2] + 3 * t * c[3]),
                     c[2] + 3 * t * c[3], c[3]], axis=-1)


def column_rows(snapshot: Snapshot, method: Method, breaks: np.ndarray) -> np.ndarray:
    """The table rows ``(nseg * ncol, width)`` of an s-level snapshot for ``method``, laid out
    like :class:`~.columns.ColumnCoefficients` (u c0..c3, v c0..c3; nearest: zA uA vA zB uB
    vB), with ``k * ncol + col`` for segment k of column col; NaN where there is no data."""
    nz, ny, nx = snapshot.u.shape
    ncol = ny * nx
    nseg = breaks.shape[1] - 1
    width = 6 if method == "nearest" else 8
    out = np.full((nseg, ncol, width), np.nan)
    zall = snapshot.depth.reshape(nz, ncol)
    uu, vv = snapshot.u.reshape(nz, ncol), snapshot.v.reshape(nz, ncol)
    valid = np.isfinite(uu) & np.isfinite(vv) & np.isfinite(zall)
    group = valid_patterns(valid)
    for g in np.unique(group):
        cols = np.nonzero(group == g)[0]
        levels = np.nonzero(valid[:, cols[0]])[0]
        if levels.size == 0:
            continue
        z = zall[np.ix_(levels, cols)]
        y = np.stack([uu[np.ix_(levels, cols)], vv[np.ix_(levels, cols)]], axis=-1)
        a, b = breaks[cols, :-1].T, breaks[cols, 1:].T
        top, bottom = z[0][None, :], z[-1][None, :]
        hold = (b <= top) & snapshot.held_above
        inside = (a >= top) & (b <= bottom)
        res = np.full((nseg, cols.size, width), np.nan)
        if method == "nearest":
            ia = np.clip((z[None, :, :] <= a[:, None, :]).sum(axis=1) - 1, 0, levels.size - 1)
            ib = np.clip((z[None, :, :] < b[:, None, :]).sum(axis=1), 0, levels.size - 1)
            c = np.arange(cols.size)[None, :]
            full = np.concatenate([z[ia, c][..., None], y[ia, c], z[ib, c][..., None],
                                   y[ib, c]], axis=-1)
            res[inside] = full[inside]
            held = np.concatenate([np.broadcast_to(top, a.shape)[..., None],
                                   np.broadcast_to(y[0][None], a.shape + (2,))] * 2, axis=-1)
            res[hold] = held[hold]
        else:
            p = np.clip((z[None, :, :] <= a[:, None, :]).sum(axis=1) - 1, 0,
                        max(levels.size - 2, 0))
            tay = _piece_taylor(method, z, y, p, a)
            if method == "newton" and levels.size > 2:
                lin = (b <= NEWTON_LINEAR_ABOVE_M) | (a >= NEWTON_LINEAR_BELOW_M)
                if lin.any():
                    tay = np.where(lin[..., None, None],
                                   _piece_taylor(Method.TRILINEAR, z, y, p, a), tay)
            full = tay.reshape(nseg, cols.size, 8)
            res[inside] = full[inside]
            res[hold] = 0.0
            res[hold, 0] = np.broadcast_to(y[0][None, :, 0], a.shape)[hold]
            res[hold, 4] = np.broadcast_to(y[0][None, :, 1], a.shape)[hold]
        out[:, cols] = res
    return out.reshape(nseg * ncol, width)


class ColumnRows:
    """The table of an s-level snapshot (the counterpart of ColumnCoefficients): its rows, and
    the per-column depth axes they are laid out on."""

    def __init__(self, snapshot: Snapshot, method: Method) -> None:
        breaks, empty = checked_breaks(snapshot, method)
        self.axes = ColumnDepthAxes(breaks, empty)
        self.rows = column_rows(snapshot, method, breaks)
        self.nseg = self.axes.nseg


def checked_breaks(snapshot: Snapshot, method: Method) -> tuple[np.ndarray, np.ndarray]:
    """:func:`column_breaks` of an s-level snapshot, refused where a column with data has no
    usable axis (the check of the table and of the fits on demand alike)."""
    breaks, empty = column_breaks(snapshot.depth, method, snapshot.held_above)
    has_data = (np.isfinite(snapshot.u) & np.isfinite(snapshot.v)).reshape(
        snapshot.u.shape[0], -1).any(axis=0)
    bad = empty & has_data
    if bad.any():
        c = int(np.argmax(bad))
        nx = snapshot.u.shape[2]
        raise GridError(f"snapshot {snapshot.time}: the level depths of column (row "
                        f"{c // nx}, column {c % nx}) are not finite and strictly "
                        "ascending down the column")
    return breaks, empty


def corner_columns(grid: Grid, i: np.ndarray, j: np.ndarray) -> list[np.ndarray]:
    """Column indices (row * nx + col) of the corners (i,j), (i+1,j), (i,j+1), (i+1,j+1)."""
    i1, j1 = grid.east(i), np.minimum(j + 1, grid.ny - 1)
    nx = grid.nx
    return [j * nx + i, j * nx + i1, j1 * nx + i, j1 * nx + i1]


def corner_segments(axes: ColumnDepthAxes, grid: Grid, i: np.ndarray, j: np.ndarray,
                    h: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per corner of the points' cells (corner_columns' order): :meth:`ColumnDepthAxes.index`,
    the first corner's segment the start of the others' search."""
    cols = corner_columns(grid, i, j)
    first = axes.index(h, cols[0])
    near = (first[0] - cols[0]) // axes.ncol
    return [first] + [axes.index_near(h, c, near) for c in cols[1:]]


def corners_scalar(axes: ColumnDepthAxes, grid: Grid, i: int, j: int, fx: float, fy: float,
                   h: float) -> list[tuple[int, float, float] | None]:
    """Per corner of one point's cell: (row, dz, weight), None where the column lacks depth
    ``h``: the segment search of :meth:`ColumnDepthAxes.index` for four columns in plain
    Python (the vehicle's per-call cost), each column's breakpoints cached as a list."""
    nx = grid.nx
    i1 = i + 1 if i + 1 < nx else i
    j1 = j + 1 if j + 1 < grid.ny else j
    gx, gy = 1.0 - fx, 1.0 - fy
    tops, bottoms, lists = axes._top_list, axes._bottom_list, axes._lists
    ncol, last = axes.ncol, axes.nseg - 1
    out: list[tuple[int, float, float] | None] = []
    for col, w in ((j * nx + i, gx * gy), (j * nx + i1, fx * gy), (j1 * nx + i, gx * fy),
                   (j1 * nx + i1, fx * fy)):
        top, bottom = tops[col], bottoms[col]
        if h < top - EDGE_TOL_M or h > bottom + EDGE_TOL_M:
            out.append(None)
            continue
        hh = top if h < top else (bottom if h > bottom else h)
        ax = lists.get(col)
        if ax is None:
            if len(lists) > 50_000:  # a bound on the cache of columns a vehicle has passed
                lists.clear()
            ax = lists[col] = axes.breaks[col].tolist()
        k = bisect.bisect_left(ax, hh) - 1
        k = 0 if k < 0 else (last if k > last else k)
        out.append((k * ncol + col, hh - ax[k], w))
    return out
