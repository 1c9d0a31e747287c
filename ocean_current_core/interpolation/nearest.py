"""``nearest``, the paper's "without interpolation": of the 4 surrounding columns valid at
depth ``h``, the nearest one (great-circle distance), at its nearest valid level."""

from __future__ import annotations

import math

import numpy as np

from ..errors import OutOfDomainError
from ..grid import Grid, short
from ..snapshot import Snapshot
from .base import Interpolator, register
from .levels import ColumnDepthAxes, corner_segments
from .methods import Method


@register("nearest")
class NearestInterpolator(Interpolator):
    """Per column and depth segment, the nearest valid levels above/at and below/at it
    (``zA, uA, vA, zB, uB, vB``); a query picks the level, then the nearest valid column.
    On demand (:mod:`.fits`), the same rows of the columns fitted so far."""

    def __init__(self, snapshot: Snapshot, method: Method = Method.NEAREST,
                 grid: Grid | None = None, on_demand: bool = False) -> None:
        super().__init__(snapshot, method, grid, on_demand)
        if on_demand:
            self._fits(lambda rows, cols: rows)
            return
        assert self.columns is not None
        self.rows = self.columns.rows

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed tables (on demand: of the columns fitted so far)."""
        axes = self.depth.nbytes if isinstance(self.depth, ColumnDepthAxes) else 0
        return int(self.fits.nbytes if self.fits is not None else self.rows.nbytes) + axes

    def _rows_at(self, rows: list[np.ndarray]) -> list[np.ndarray]:
        """The table's rows at ``rows`` (one array per corner)."""
        if self.fits is None:
            return [np.take(self.rows, c, axis=0) for c in rows]
        return self.fits.take(rows)

    def _evaluate(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray, i: np.ndarray,
                  j: np.ndarray, fx: np.ndarray, fy: np.ndarray, base: np.ndarray,
                  dz: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        di = self.grid.east(i) - i
        dj = self.nx if self.ny > 1 else 0
        every = np.ones(h.size, bool)
        return self._nearest(lat, lon, h, i, j, [base, base + di, base + dj, base + dj + di],
                             [every] * 4, ok)

    def _evaluate_columns(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                          i: np.ndarray, j: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                          ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # A column without the depth is left out; the bilinear weights do not matter to the
        # nearest column (all four corners are candidates, as on z-levels).
        assert isinstance(self.depth, ColumnDepthAxes)
        found = corner_segments(self.depth, self.grid, i, j, h)
        return self._nearest(lat, lon, h, i, j, [np.where(ok, f[0], 0) for f in found],
                             [f[2] for f in found], ok)

    def _nearest(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray, i: np.ndarray,
                 j: np.ndarray, rows: list[np.ndarray], has: list[np.ndarray], ok: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Of the four corners' rows (where ``has``), the nearest valid one's nearest level."""
        best_d = np.full(h.size, np.inf)
        u = np.full(h.size, np.nan)
        v = np.full(h.size, np.nan)
        plat = np.radians(lat)
        cos_p = np.cos(plat)
        for r, present, (clat, clon) in zip(self._rows_at(rows), has,
                                            self.grid.corner_positions(i, j)):
            take_a = (h - r[:, 0]) <= (r[:, 3] - h)
            cu = np.where(take_a, r[:, 1], r[:, 4])
            cv = np.where(take_a, r[:, 2], r[:, 5])
            q = np.radians(clat)
            # Haversine, the longitude difference wrapped into [-180, 180): equal distances are
            # then equal to the bit, and a tie goes to the first (western, southern) corner.
            hav = np.sin((q - plat) / 2) ** 2 + cos_p * np.cos(q) * \
                np.sin(np.radians((clon - lon + 180.0) % 360.0 - 180.0) / 2) ** 2
            better = present & np.isfinite(cu) & (hav < best_d)
            best_d = np.where(better, hav, best_d)
            u = np.where(better, cu, u)
            v = np.where(better, cv, v)
        u[~ok] = np.nan
        v[~ok] = np.nan
        return u, v

    def _evaluate_columns_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                                 corners: list[tuple[int, float, float] | None]
                                 ) -> tuple[float, float]:
        return self._nearest_scalar(lat, lon, depth, i, j,
                                    [None if c is None else c[0] for c in corners])

    def _evaluate_scalar(self, lat: float, lon: float, depth: float, i: int, j: int, fx: float,
                         fy: float, base: int, di: int, dj: int, dz: float
                         ) -> tuple[float, float]:
        return self._nearest_scalar(lat, lon, depth, i, j,
                                    [base, base + di, base + dj, base + dj + di])

    def _nearest_scalar(self, lat: float, lon: float, depth: float, i: int, j: int,
                        rows: list[int | None]) -> tuple[float, float]:
        """Of the corners' rows (None: that column lacks the depth), the nearest valid one's
        nearest level, in plain Python."""
        best = None
        p = math.radians(lat)
        table = self.rows if self.fits is None else None
        if table is None:  # the corners' rows, fitted at once, at 0..3
            table = self._rows_at([np.array([0 if r is None else r for r in rows])])[0]
            rows = [None if r is None else k for k, r in enumerate(rows)]
        for row, (clat, clon) in zip(rows, self.grid.corner_positions_scalar(i, j)):
            if row is None:
                continue
            za, ua, va, zb, ub, vb = table[row].tolist()
            cu, cv = (ua, va) if (depth - za) <= (zb - depth) else (ub, vb)
            if cu != cu:
                continue
            q = math.radians(clat)
            hav = math.sin((q - p) / 2) ** 2 + math.cos(p) * math.cos(q) * \
                math.sin(math.radians((clon - lon + 180.0) % 360.0 - 180.0) / 2) ** 2
            if best is None or hav < best[0]:
                best = (hav, cu, cv)
        if best is None:
            raise OutOfDomainError(f"no valid column around ({short(lat)}, {short(lon)}) at "
                                   f"{short(depth)} m")
        return best[1], best[2]
