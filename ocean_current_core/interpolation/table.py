"""``trilinear``, ``newton``, ``spline`` and ``pchip``: something in depth per column (the
precomputed Taylor coefficients of each segment), then bilinear in the cell, the weights
renormalised over the valid corners."""

from __future__ import annotations

import numpy as np

from ..errors import OutOfDomainError
from ..grid import Grid, short
from ..snapshot import Snapshot
from .base import Interpolator
from .columns import aligned_zeros


class TableInterpolator(Interpolator):
    """The four polynomial methods. Per corner and component ``c0..c3`` (``c0, c1`` for
    trilinear) about the segment's top; invalid rows are zeros with a validity weight of 0,
    so the hot path needs no isfinite/where: an invalid corner just weighs nothing."""

    def __init__(self, snapshot: Snapshot, method: str, grid: Grid | None = None) -> None:
        super().__init__(snapshot, method, grid)
        rows = self.columns.rows
        self.valid = np.isfinite(rows[:, 0])
        # trilinear needs c0, c1 only: 4 numbers a corner instead of 8 (half the gather).
        self.order = order = 2 if self.method == "trilinear" else 4
        keep = np.r_[0:order, 4:4 + order]
        zeroed = np.where(self.valid[:, None], rows[:, keep], 0.0)
        weight = self.valid.astype(np.float64)
        if self.per_column:  # corners differ in segment: no pairing (see _evaluate_columns)
            self.rows = np.ascontiguousarray(zeroed)
            self._pairs, self._wpairs = self.rows, weight
            self._valid_bytes = self.valid.tobytes()  # one byte a row: indexed as a plain int
            del rows, zeroed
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
                          i: np.ndarray, j: np.ndarray,
                          found: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                          weights: list[np.ndarray], ok: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        order = self.order
        n = h.size
        num = np.zeros((n, 2))
        den = np.zeros(n)
        for pair in ((0, 1), (2, 3)):
            part_num = np.zeros((n, 2))
            part_den = np.zeros(n)
            for q in pair:
                row = np.where(ok, found[q][0], 0)
                w = weights[q] * found[q][2] * np.take(self._wpairs, row)
                r = np.take(self.rows, row, axis=0).reshape(n, 2, order)
                dz = found[q][1][:, None]
                c = r[..., order - 1]
                for o in range(order - 2, -1, -1):
                    c = r[..., o] + dz * c
                part_num += w[:, None] * c
                part_den += w
            num += part_num
            den += part_den
        valid = ok & (den > 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(valid, num[:, 0] / den, np.nan)
            v = np.where(valid, num[:, 1] / den, np.nan)
        return u, v

    def _evaluate_columns_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                                 corners: list[tuple[int, float, float] | None]
                                 ) -> tuple[float, float]:
        num_u = num_v = den = 0.0
        order = self.order
        valid = self._valid_bytes
        for corner in corners:
            if corner is None or corner[2] <= 0.0 or not valid[corner[0]]:
                continue
            row, dz, w = corner
            r = self.rows[row].tolist()
            cu, cv = r[order - 1], r[2 * order - 1]
            for o in range(order - 2, -1, -1):
                cu = r[o] + dz * cu
                cv = r[order + o] + dz * cv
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
