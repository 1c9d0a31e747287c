"""``trilinear``, ``newton``, ``spline`` and ``pchip``: something in depth per column (the
precomputed Taylor coefficients of each segment), then bilinear in the cell, the weights
renormalised over the valid corners."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..errors import OutOfDomainError
from ..grid import Grid, short
from ..memory import aligned_zeros
from ..snapshot import Snapshot
from .base import Interpolator, register
from .columns import weighed_rows
from .fits import weighed_linear_layout
from .depth import EDGE_TOL_M
from .levels import ColumnDepthAxes
from .methods import Method


def segment_rows(rows: np.ndarray, order: int, top: np.ndarray, bottom: np.ndarray,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Rows of per-column levels as their hot path reads them (into ``out`` if given): the
    segment's top and bottom breakpoints, its validity, the coefficients,
    ``[a, b, valid, u c0.., v c0..]``, padded to 8 or 12 numbers (one or two cache lines)."""
    weighed = weighed_rows(rows, order)
    if out is None:
        out = np.zeros((rows.shape[0], 8 if order == 2 else 12))
    out[:, 0] = top
    out[:, 1] = bottom
    out[:, 2] = weighed[:, 2 * order]
    out[:, 3:3 + 2 * order] = weighed[:, :2 * order]
    return out



def _weighed(vu: np.ndarray, vv: np.ndarray, w: np.ndarray, fx: np.ndarray, fy: np.ndarray,
             ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u, v of points from their four corners' values ``vu``, ``vv`` and weights ``w`` (1
    valid, 0 not), ``(corner, point)`` in the order (i, j), (i+1, j), (i, j+1), (i+1, j+1):
    weighed as :meth:`TableInterpolator._evaluate` weighs the table's pairs, operation for
    operation (the south pair, then the north); NaN where no corner weighs or not ``ok``."""
    n = fx.size
    gx, gy = 1.0 - fx, 1.0 - fy
    num_u, num_v, den = np.zeros(n), np.zeros(n), np.zeros(n)
    for a, b, wy in ((0, 1, gy), (2, 3, fy)):
        w0, w1 = w[a] * (gx * wy), w[b] * (fx * wy)
        num_u += w0 * vu[a] + w1 * vu[b]
        num_v += w0 * vv[a] + w1 * vv[b]
        den += w0 + w1
    valid = ok & (den > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid, num_u / den, np.nan), np.where(valid, num_v / den, np.nan)

@register("trilinear", "newton", "spline", "pchip")
class TableInterpolator(Interpolator):
    """The four polynomial methods. Per corner and component ``c0..c3`` (``c0, c1`` for
    trilinear) about the segment's top; invalid rows are zeros with a validity weight of 0,
    so the hot path needs no isfinite/where: an invalid corner just weighs nothing.
    On demand (:mod:`.fits`), the same rows of the columns fitted so far.
    (A class longer than 200 lines: the table and the fits on demand share one evaluation.)"""

    def __init__(self, snapshot: Snapshot, method: Method, grid: Grid | None = None,
                 on_demand: bool = False) -> None:
        super().__init__(snapshot, method, grid, on_demand)
        # trilinear needs c0, c1 only: 4 numbers a corner instead of 8 (half the gather).
        self.order = order = 2 if self.method == "trilinear" else 4
        if on_demand:
            found = self.breaks
            if found is None:
                self._fits(weighed_linear_layout if order == 2 else
                           lambda rows, cols: weighed_rows(rows, order))
                return
            breaks: np.ndarray = found
            self._fits(lambda rows, cols: segment_rows(
                rows, order, breaks[cols, :-1].ravel(), breaks[cols, 1:].ravel()))
            return
        assert self.columns is not None
        rows = self.columns.rows
        if self.per_column:
            # Corners differ in segment: no pairing. Each row carries what a corner needs
            # (segment_rows), so the segment is checked and the depth clipped without reading
            # the column's levels.
            assert isinstance(self.depth, ColumnDepthAxes)
            breaks = self.depth.breaks
            self._seg = segment_rows(rows, order, breaks[:, :-1].T.ravel(),
                                     breaks[:, 1:].T.ravel(),
                                     aligned_zeros((rows.shape[0], 8 if order == 2 else 12)))
            del rows
            self.columns.rows = None  # type: ignore[assignment]
            return
        # weighed_rows' values, made in place of the rows' own columns (no copy of the table)
        self.valid = np.isfinite(rows[:, 0])
        zeroed = np.where(self.valid[:, None], rows[:, np.r_[0:order, 4:4 + order]], 0.0)
        weight = self.valid.astype(np.float64)
        # Corners (i, j) and its east neighbour side by side: row b of ``_pairs`` holds row b
        # and the row of the column east of it, so that one gather fetches both corners;
        # ``rows`` is a view of its first half.
        m, width = zeroed.shape
        b = np.arange(m)
        col = b % self.nx
        partner = b - col + self.grid.east(col)
        self._pairs = aligned_zeros((m, 2 * width))
        self._wpairs = np.zeros((m, 2))
        self._pairs[:, :width] = zeroed
        self._pairs[:, width:] = zeroed[partner]
        self._wpairs[:, 0] = weight
        self._wpairs[:, 1] = weight[partner]
        self.rows = self._pairs[:, :width]
        # The unpaired rows are in ``_pairs`` now: drop them, so that what the memory budget
        # counts (``nbytes``) is what is held.
        del rows, zeroed, weight
        self.columns.rows = None  # type: ignore[assignment]

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed tables (on demand: of the columns fitted so far)."""
        if self.fits is not None:
            axes = self.depth.nbytes if isinstance(self.depth, ColumnDepthAxes) else 0
            return self.fits.nbytes + axes
        if isinstance(self.depth, ColumnDepthAxes):
            return int(self._seg.nbytes) + self.depth.nbytes
        return int(self._pairs.nbytes + self._wpairs.nbytes)

    def _evaluate(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray, i: np.ndarray,
                  j: np.ndarray, fx: np.ndarray, fy: np.ndarray, base: np.ndarray,
                  dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.fits is not None and self.fits.lines_made_here:
            return self._evaluate_lines(base, fx, fy, dz, ok)
        if self.fits is not None and self.fits.hermite_made_here:
            return self._evaluate_corners(base, fx, fy, dz, ok)
        dj = self.nx if self.ny > 1 else 0
        north = base + dj
        pairs: Iterable[tuple[np.ndarray, np.ndarray]]
        if self.fits is None:  # gathered as they are used (one pair of rows in cache)
            pairs = ((np.take(self._pairs, b, axis=0), np.take(self._wpairs, b, axis=0))
                     for b in (base, north))
        else:
            pairs = self._fitted_pairs(base, north)
        gx, gy = 1.0 - fx, 1.0 - fy
        n = h.size
        order = self.order
        dzc = dz[:, None, None]
        num = np.zeros((n, 2))
        den = np.zeros(n)
        for (rb, w), wy in zip(pairs, (gy, fy)):
            # (point, corner, component, coefficient): Horner over the last axis for both
            # corners and both components at once.
            w[:, 0] *= gx * wy
            w[:, 1] *= fx * wy
            if order == 2:  # linear: c0 + dz c1, per corner and component
                r2 = rb.reshape(n, 2, 4)
                cu = r2[:, :, 0] + dz[:, None] * r2[:, :, 1]
                cv = r2[:, :, 2] + dz[:, None] * r2[:, :, 3]
                num[:, 0] += w[:, 0] * cu[:, 0] + w[:, 1] * cu[:, 1]
                num[:, 1] += w[:, 0] * cv[:, 0] + w[:, 1] * cv[:, 1]
            else:
                r = rb.reshape(n, 2, 2, order)
                c = r[..., order - 1]
                for q in range(order - 2, -1, -1):
                    c = r[..., q] + dzc * c
                num += w[:, 0, None] * c[:, 0] + w[:, 1, None] * c[:, 1]
            den += w[:, 0] + w[:, 1]
        valid = ok & (den > 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(valid, num[:, 0] / den, np.nan)
            v = np.where(valid, num[:, 1] / den, np.nan)
        return u, v

    def _evaluate_lines(self, base: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                        dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """trilinear on demand on a shared axis (:meth:`.fits.ColumnFits.lines`): the four
        corners' rows made in one call, as five contiguous arrays each, and weighed as
        :meth:`_evaluate` weighs the table's pairs, operation for operation (the same answers
        to the bit), without putting pairs together."""
        assert self.fits is not None
        n = base.size
        k, corners = self._corners(base)
        r = self.fits.lines(np.tile(k, 4), corners)
        r = r.T.reshape(5, 4, n)  # (u c0, u c1, v c0, v c1, valid) x corner x point
        return _weighed(r[0] + dz * r[1], r[2] + dz * r[3], r[4], fx, fy, ok)

    def _evaluate_corners(self, base: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                          dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """spline and pchip on demand on a shared axis: the four corners' values made in one
        call (:meth:`.fits.ColumnFits.hermite_values`, Horner's rule on each row as
        :meth:`_evaluate` applies it) and weighed as it weighs them, operation for operation
        (the same answers to the bit), without rows, pairs or their copies."""
        assert self.fits is not None
        n = base.size
        k, corners = self._corners(base)
        vu, vv, w = (x.reshape(4, n) for x in
                     self.fits.hermite_values(np.tile(k, 4), corners, np.tile(dz, 4)))
        return _weighed(vu, vv, w, fx, fy, ok)

    def _corners(self, base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segment of rows ``base`` and their four corner columns, (i, j), (i+1, j),
        (i, j+1), (i+1, j+1), one after the other."""
        assert self.fits is not None
        ncol, nx = self.fits.ncol, self.nx
        k = base // ncol
        c00 = base - k * ncol
        i = c00 % nx
        c10 = c00 - i + self.grid.east(i)
        dj = nx if self.ny > 1 else 0
        return k, np.concatenate([c00, c10, c00 + dj, c10 + dj])

    def _fitted_pairs(self, base: np.ndarray, north: np.ndarray
                      ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The rows ``_pairs`` and weights ``_wpairs`` would give at rows ``base`` and
        ``north`` (a corner and its east neighbour side by side), from the fits on demand."""
        assert self.fits is not None
        nx, width = self.nx, 2 * self.order
        east = []
        for b in (base, north):
            i = b % nx
            east.append(b - i + self.grid.east(i))
        r00, r10, r01, r11 = self.fits.take([base, east[0], north, east[1]])
        return [(np.concatenate([w[:, :width], e[:, :width]], axis=1),
                 np.stack([w[:, width], e[:, width]], axis=1))
                for w, e in ((r00, r10), (r01, r11))]

    def _evaluate_columns(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                          i: np.ndarray, j: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                          ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Corner by corner, each from the previous corner's segment (neighbouring columns'
        # levels are alike: right for nearly every point), the first from the depth axes'
        # guess; a row's own breakpoints say whether its segment holds the depth.
        axes = self.depth
        assert isinstance(axes, ColumnDepthAxes)
        order = self.order
        nx = self.nx
        c0 = j * nx + i
        east = self.grid.east(i) - i
        north = np.where(j < self.ny - 1, nx, 0)
        gx, gy = 1.0 - fx, 1.0 - fy
        if self.fits is not None:  # all four corners' columns fitted at once
            self.fits.ensure(np.concatenate([c0, c0 + east, c0 + north, c0 + north + east]))
        k = axes.guess(h, c0)
        num_u, num_v, den = np.zeros(h.size), np.zeros(h.size), np.zeros(h.size)
        for col, wb in ((c0, gx * gy), (c0 + east, fx * gy), (c0 + north, gx * fy),
                        (c0 + north + east, fx * fy)):
            r, k = self._corner_rows(h, col, k)
            a, b = r[:, 0].copy(), r[:, 1].copy()
            # The column has the depth (to the tolerance) where its segment's bounds do:
            # only the first and last segments can fail, where h is above or below them.
            w = np.where((h >= a - EDGE_TOL_M) & (h <= b + EDGE_TOL_M), wb * r[:, 2], 0.0)
            dz = np.minimum(np.maximum(h, a), b) - a
            cu, cv = r[:, 2 + order], r[:, 2 + 2 * order]
            for o in range(order - 2, -1, -1):
                cu = r[:, 3 + o] + dz * cu
                cv = r[:, 3 + order + o] + dz * cv
            num_u += w * cu
            num_v += w * cv
            den += w
        valid = ok & (den > 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(valid, num_u / den, np.nan)
            v = np.where(valid, num_v / den, np.nan)
        return u, v

    def _corner_rows(self, h: np.ndarray, col: np.ndarray, k: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The rows of segment ``k`` of columns ``col``, moved to the segment holding ``h``
        where ``k``'s does not (segment 0 holds what is above a column, the last what is
        below it), and the segments."""
        axes = self.depth
        assert isinstance(axes, ColumnDepthAxes)
        ncol, last = axes.ncol, axes.nseg - 1
        r = self._segments(k * ncol + col)
        bad = np.nonzero(~(((k == 0) | (r[:, 0] < h)) & ((k == last) | (r[:, 1] >= h))))[0]
        if bad.size:
            k = k.copy()
            k[bad] = kb = axes.move(h[bad], col[bad], k[bad])
            r[bad] = self._segments(kb * ncol + col[bad])
        return r, k

    def _segments(self, rows: np.ndarray) -> np.ndarray:
        """Rows of per-column levels (``segment_rows``) at table rows ``rows``."""
        if self.fits is None:
            return np.take(self._seg, rows, axis=0)
        return self.fits.take([rows])[0]

    def _evaluate_columns_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                                 corners: list[tuple[int, float, float] | None]
                                 ) -> tuple[float, float]:
        num_u = num_v = den = 0.0
        order = self.order
        if self.fits is None:
            seg = self._seg
        else:  # the corners' rows, fitted at once (others are not read: any row will do)
            found = [0 if c is None else c[0] for c in corners]
            seg = self.fits.take([np.array(found)])[0]
            corners = [None if c is None else (k, c[1], c[2]) for k, c in enumerate(corners)]
        for corner in corners:
            if corner is None or corner[2] <= 0.0:
                continue
            row, dz, w = corner
            r = seg[row].tolist()
            if r[2] == 0.0:  # no data in this segment
                continue
            cu, cv = r[2 + order], r[2 + 2 * order]
            for o in range(order - 2, -1, -1):
                cu = r[3 + o] + dz * cu
                cv = r[3 + order + o] + dz * cv
            num_u += w * cu
            num_v += w * cv
            den += w
        if den <= 0.0:
            raise OutOfDomainError(f"no valid data around ({short(lat)}, {short(lon)}) at "
                                   f"{short(depth)} m (land, or outside the levels of every "
                                   "surrounding column)")
        return num_u / den, num_v / den

    def _evaluate_scalar(self, lat: float, lon: float, depth: float, i: int, j: int, fx: float,
                         fy: float, base: int, di: int, dj: int, dz: float
                         ) -> tuple[float, float]:
        gx, gy = 1.0 - fx, 1.0 - fy
        num_u = num_v = den = 0.0
        linear = self.order == 2
        cs = (base, base + di, base + dj, base + dj + di)
        if self.fits is None:
            rows, valid = self.rows, self.valid
        else:  # the four corners' rows, fitted at once, at 0..3
            found = self.fits.take([np.array(cs)])[0]
            rows, valid = found[:, :2 * self.order], found[:, 2 * self.order] > 0.0
            cs = (0, 1, 2, 3)
        for c, w in zip(cs, (gx * gy, fx * gy, gx * fy, fx * fy)):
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
            raise OutOfDomainError(f"no valid data around ({short(lat)}, {short(lon)}) at "
                                   f"{short(depth)} m (land, or below the seabed of every "
                                   "surrounding column)")
        return num_u / den, num_v / den
