"""``trilinear``, ``newton``, ``spline`` and ``pchip``: something in depth per column (the
precomputed Taylor coefficients of each segment), then bilinear in the cell, the weights
renormalised over the valid corners."""

from __future__ import annotations

import numpy as np

from ..errors import OutOfDomainError
from ..grid import Grid, short
from ..memory import aligned_zeros
from ..snapshot import Snapshot
from .base import Interpolator, register
from .depth import EDGE_TOL_M
from .levels import ColumnDepthAxes
from .methods import Method


@register("trilinear", "newton", "spline", "pchip")
class TableInterpolator(Interpolator):
    """The four polynomial methods. Per corner and component ``c0..c3`` (``c0, c1`` for
    trilinear) about the segment's top; invalid rows are zeros with a validity weight of 0,
    so the hot path needs no isfinite/where: an invalid corner just weighs nothing."""

    def __init__(self, snapshot: Snapshot, method: Method, grid: Grid | None = None) -> None:
        super().__init__(snapshot, method, grid)
        rows = self.columns.rows
        self.valid = np.isfinite(rows[:, 0])
        # trilinear needs c0, c1 only: 4 numbers a corner instead of 8 (half the gather).
        self.order = order = 2 if self.method == "trilinear" else 4
        keep = np.r_[0:order, 4:4 + order]
        zeroed = np.where(self.valid[:, None], rows[:, keep], 0.0)
        weight = self.valid.astype(np.float64)
        if self.per_column:
            # Corners differ in segment: no pairing. Each row carries what a corner needs, in
            # one or two cache lines: its segment's top and bottom breakpoints (to check the
            # segment and clip the depth without reading the column's levels), its validity,
            # and the coefficients: [a, b, valid, u c0.., v c0..].
            assert isinstance(self.depth, ColumnDepthAxes)
            breaks = self.depth.breaks
            self._seg = aligned_zeros((zeroed.shape[0], 8 if order == 2 else 12))
            self._seg[:, 0] = breaks[:, :-1].T.ravel()
            self._seg[:, 1] = breaks[:, 1:].T.ravel()
            self._seg[:, 2] = weight
            self._seg[:, 3:3 + 2 * order] = zeroed
            del rows, zeroed, self.valid
            self.columns.rows = None  # type: ignore[assignment]
            return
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
        del rows, zeroed
        self.columns.rows = None  # type: ignore[assignment]

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed tables."""
        if isinstance(self.depth, ColumnDepthAxes):
            return int(self._seg.nbytes) + self.depth.nbytes
        return int(self._pairs.nbytes + self._wpairs.nbytes)

    def _evaluate(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray, i: np.ndarray,
                  j: np.ndarray, fx: np.ndarray, fy: np.ndarray, base: np.ndarray,
                  dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dj = self.nx if self.ny > 1 else 0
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
                r2 = np.take(self._pairs, b, axis=0).reshape(n, 2, 4)
                cu = r2[:, :, 0] + dz[:, None] * r2[:, :, 1]
                cv = r2[:, :, 2] + dz[:, None] * r2[:, :, 3]
                num[:, 0] += w[:, 0] * cu[:, 0] + w[:, 1] * cu[:, 1]
                num[:, 1] += w[:, 0] * cv[:, 0] + w[:, 1] * cv[:, 1]
            else:
                r = np.take(self._pairs, b, axis=0).reshape(n, 2, 2, order)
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
        r = np.take(self._seg, k * ncol + col, axis=0)
        bad = np.nonzero(~(((k == 0) | (r[:, 0] < h)) & ((k == last) | (r[:, 1] >= h))))[0]
        if bad.size:
            k = k.copy()
            k[bad] = kb = axes.move(h[bad], col[bad], k[bad])
            r[bad] = np.take(self._seg, kb * ncol + col[bad], axis=0)
        return r, k

    def _evaluate_columns_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                                 corners: list[tuple[int, float, float] | None]
                                 ) -> tuple[float, float]:
        num_u = num_v = den = 0.0
        order = self.order
        seg = self._seg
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
        rows = self.rows
        gx, gy = 1.0 - fx, 1.0 - fy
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
            raise OutOfDomainError(f"no valid data around ({short(lat)}, {short(lon)}) at "
                                   f"{short(depth)} m (land, or below the seabed of every "
                                   "surrounding column)")
        return num_u / den, num_v / den
