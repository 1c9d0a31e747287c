"""Fits on demand: the table's rows of only the columns that queries touch (issue 23).

The table path fits every column of a snapshot when its interpolator is built
(:class:`~.columns.ColumnCoefficients` on one shared depth axis, :func:`~.levels.column_rows`
on per-column levels). An interpolator built ``on_demand=True`` instead fits a column the first
time a query's cell has it as a corner, with that same code (the columns to fit, taken as a
snapshot of one row), and keeps the rows for later queries, tasks and calls on the snapshot.
Its answers are the table's: the same rows, found through the column's slot instead of its
index, and evaluated by the same code (``table``, ``nearest``). Three forms: ``trilinear`` and
``nearest`` on a shared axis keep nothing (each row made from the levels where it is read,
``columns.linear_rows_at``; trilinear's straight in the form its evaluation reads,
``columns.weighed_linear_rows_at``); ``spline`` and ``pchip`` on a shared axis keep each column's
derivatives at its levels and make a row from them where it is read (:mod:`.hermite`, the same
rows to rounding; the table's evaluation takes the corners' values straight from the rows'
coefficients, ``hermite_values``); ``newton``, and every method on per-column levels, keep
whole columns' rows.

A batch of a few hundred points on a tile of 4096 columns then fits a few hundred columns, not
4096; trilinear's rows (two numbers a segment and component) cost next to nothing to fit.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..snapshot import Snapshot
from .columns import (ColumnCoefficients, evaluation_axis, linear_rows_at, placed, spans,
                      valid_patterns, weighed_linear_rows_at, weighed_rows)
from .hermite import hermite_rows_at, hermite_values_at, slopes
from .levels import column_rows
from .methods import Method

# (raw rows of the columns, s * nseg + k order; the columns) -> the rows as the method reads them
Layout = Callable[[np.ndarray, np.ndarray], np.ndarray]
# what Hermite rows at (k, col) are made of: su, sv, spans, k, col, slots, columns.placed's answer
Found = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple]


def distinct(cols: np.ndarray, ncol: int) -> np.ndarray:
    """``np.unique(cols)`` of column numbers below ``ncol``, by marking them where they are
    many against ``ncol`` (a tile's few thousand corners: a fortieth of the time of sorting
    them), else by sorting."""
    if cols.size < 64 or ncol > 64 * cols.size:
        return np.unique(cols)
    seen = np.zeros(ncol, dtype=bool)
    seen[cols] = True
    return np.flatnonzero(seen)


def weighed_linear_layout(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """trilinear's layout on a shared axis (``weighed_rows`` of order 2), whose rows on demand
    are made straight in it (``columns.weighed_linear_rows_at``)."""
    return weighed_rows(rows, 2)


class ColumnFits:
    """The fitted rows of the columns fitted so far of one snapshot and method.

    A row is addressed as in the whole table, ``k * ncol + col`` (segment ``k`` of column
    ``col = row * nx + column``); it is held at ``slot[col] * nseg + k`` of ``rows``, in the
    form ``layout`` gives it (the method's hot-path form). ``breaks`` are the per-column
    breakpoints (None: the depth axis is shared). ``on_grow`` (set by whoever keeps the
    interpolator in a memory budget) is called with ``nbytes`` after columns were added, to count
    them.
    """

    def __init__(self, snapshot: Snapshot, method: Method, nseg: int,
                 breaks: np.ndarray | None, layout: Layout) -> None:
        nz, ny, nx = snapshot.u.shape
        self.snapshot = snapshot
        self.method = method
        self.nseg = nseg
        self.ncol = ny * nx
        self.breaks = breaks
        self.layout = layout
        self._u = snapshot.u.reshape(nz, -1)
        self._v = snapshot.v.reshape(nz, -1)
        self._z = snapshot.depth.reshape(nz, -1) if breaks is not None else None
        # trilinear and nearest on a shared axis: each row computed where it is read, from the
        # levels, and nothing kept (linear_rows_at); the others fit and keep whole columns.
        self._axis = evaluation_axis(snapshot.depth, method) \
            if breaks is None and method in ("trilinear", "nearest") else None
        # spline and pchip on a shared axis: each column's derivatives at its levels kept
        # (hermite), each row made from them where it is read
        self._hermite = evaluation_axis(snapshot.depth, method) \
            if breaks is None and method in ("spline", "pchip") else None
        # trilinear's rows on a shared axis: made by lines() in its layout
        self.lines_made_here = self._axis is not None and method == "trilinear" and \
            layout is weighed_linear_layout
        # spline's and pchip's values on a shared axis: made by hermite_values() for the
        # table's evaluation
        self.hermite_made_here = self._hermite is not None
        self._su = self._sv = np.empty((0, nz))  # per slot: the derivative at every level
        self._span: np.ndarray | None = None  # columns.spans of the columns, as they are used
        self._known = np.zeros(0, dtype=bool)  # the columns whose spans are in _span
        self.slot = np.full(self.ncol, -1, dtype=np.int64)
        self.count = 0  # columns fitted
        self.fit_s = 0.0  # seconds spent fitting them (a batch counts it as its precompute)
        self.rows = np.empty((0, 0))
        self.on_grow: Callable[[int], None] | None = None
        self._lock = threading.Lock()
        self._span_lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        """Bytes held: the rows or derivatives fitted (with the room reserved for more), the
        slots and the columns' spans."""
        return int(self.rows.nbytes + self.slot.nbytes + self._su.nbytes + self._sv.nbytes
                   + (self._span.nbytes + self._known.nbytes if self._span is not None else 0))

    def ensure(self, cols: np.ndarray) -> None:
        """Fit the columns of ``cols`` not fitted yet (all at once: one fit per pattern of
        valid levels, as the whole table does)."""
        if self._axis is not None:
            return
        with self._lock:
            cols = np.asarray(cols, dtype=np.int64).ravel()
            grew = self._ensure_slopes(cols) if self._hermite is not None else \
                self._ensure(cols)
        if grew and self.on_grow is not None:
            self.on_grow(self.nbytes)

    def take(self, rows: list[np.ndarray]) -> list[np.ndarray]:
        """The rows at whole-table addresses ``rows`` (one array of addresses per corner),
        their columns fitted first where they are not yet."""
        ncol = self.ncol
        ks = [np.asarray(r, dtype=np.int64) // ncol for r in rows]
        cols = [np.asarray(r, dtype=np.int64) - k * ncol for r, k in zip(rows, ks)]
        if self._axis is not None:
            return self._direct(ks, cols)
        if self._hermite is not None:
            return self._hermite_rows(ks, cols)
        with self._lock:
            grew = self._ensure(np.concatenate(cols) if len(cols) > 1 else cols[0])
            out = [np.take(self.rows, self.slot[c] * self.nseg + k, axis=0)
                   for c, k in zip(cols, ks)]
        if grew and self.on_grow is not None:
            self.on_grow(self.nbytes)
        return out

    def _ensure(self, cols: np.ndarray) -> bool:
        if cols.size == 0:
            return False
        missing = cols[self.slot[cols] < 0]
        if missing.size == 0:
            return False
        t0 = time.perf_counter()
        missing = distinct(missing, self.ncol)
        fitted = self.layout(table_rows(self, missing), missing)
        m, nseg = missing.size, self.nseg
        start, end = self.count * nseg, (self.count + m) * nseg
        if end > self.rows.shape[0]:  # room for twice as many: amortised growth
            grown = np.empty((max(end, 2 * self.rows.shape[0]), fitted.shape[1]))
            if start:
                grown[:start] = self.rows[:start]
            self.rows = grown
        self.rows[start:end] = fitted
        self.slot[missing] = self.count + np.arange(m)
        self.count += m
        self.fit_s += time.perf_counter() - t0
        return True

    def _direct(self, ks: list[np.ndarray], cols: list[np.ndarray]) -> list[np.ndarray]:
        """The rows at segments ``ks`` of columns ``cols``, computed from the levels of just
        those columns (trilinear, nearest)."""
        assert self._axis is not None
        sizes = np.cumsum([c.size for c in cols])[:-1]
        col, k = np.concatenate(cols), np.concatenate(ks)
        if self.lines_made_here:  # (which counts its own time)
            return np.split(self.lines(k, col), sizes)
        t0 = time.perf_counter()
        made = self.layout(linear_rows_at(self.snapshot.depth, self._axis, self._u, self._v,
                                          k, col, self.method, self._spans(col)), col)
        out = np.split(made, sizes)
        self.fit_s += time.perf_counter() - t0
        return out

    def lines(self, k: np.ndarray, col: np.ndarray) -> np.ndarray:
        """trilinear's rows (in its layout) at segments ``k`` of columns ``col``, made from
        those columns' levels (``columns.weighed_linear_rows_at``)."""
        assert self._axis is not None
        t0 = time.perf_counter()
        out = weighed_linear_rows_at(self.snapshot.depth, self._axis, self._u, self._v, k, col,
                                     self._spans)
        self.fit_s += time.perf_counter() - t0
        return out

    def _hermite_rows(self, ks: list[np.ndarray], cols: list[np.ndarray]) -> list[np.ndarray]:
        """The rows at segments ``ks`` of columns ``cols`` (spline, pchip), made from the
        columns' derivatives (found first where they are not yet)."""
        sizes = np.cumsum([c.size for c in cols])[:-1]
        col = np.concatenate(cols)
        k = np.concatenate(ks)
        assert self._hermite is not None
        found, grew = self._slopes_at(k, col)
        raw = hermite_rows_at(self.snapshot.depth, self._hermite, self._u, self._v, *found)
        out = np.split(self.layout(raw, col), sizes)
        if grew and self.on_grow is not None:
            self.on_grow(self.nbytes)
        return out

    def hermite_values(self, k: np.ndarray, col: np.ndarray, dz: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """spline's or pchip's u, v at ``dz`` below the top of segment ``k`` of columns
        ``col`` and each row's weight (``hermite.hermite_values_at``: what the table's
        evaluation makes of the rows :meth:`take` gives, to the bit, without making them)."""
        assert self._hermite is not None
        found, grew = self._slopes_at(k, col)
        out = hermite_values_at(self.snapshot.depth, self._hermite, self._u, self._v, *found,
                                dz)
        if grew and self.on_grow is not None:
            self.on_grow(self.nbytes)
        return out

    def _slopes_at(self, k: np.ndarray, col: np.ndarray) -> tuple[Found, bool]:
        """The derivatives the rows at segments ``k`` of columns ``col`` need, found first
        where they are not yet: (``su, sv, spans, k, col, slots, placed``, whether any were
        found now)."""
        assert self._hermite is not None
        with self._lock:
            t0 = time.perf_counter()
            # only the columns some corner reads inside their valid levels need derivatives
            # (a corner held above, below the seabed or on land reads none)
            span = self._spans(col)
            where = placed(self.snapshot.depth, self._hermite, span, k, col)
            grew = self._ensure_slopes(col[where[1]])
            if grew:  # the fit (the rows made of it are the evaluation's)
                self.fit_s += time.perf_counter() - t0
            return (self._su, self._sv, span, k, col, self.slot[col], where), grew

    def _spans(self, cols: np.ndarray) -> np.ndarray:
        """:func:`~.columns.spans` of the columns, an ``(ncol, 3)`` array right at least at
        ``cols``: found for those not found yet (a batch's few points a tile touch a few of
        its columns), for all of them at once where that is a third of the tile or more."""
        with self._span_lock:  # its own: the fits' lock may be held by the caller
            if self._span is None:
                self._span = np.zeros((self.ncol, 3), dtype=np.int64)
                self._known = np.zeros(self.ncol, dtype=bool)
            missing = cols[~self._known[cols]]
            if missing.size:
                missing = distinct(missing, self.ncol)
                if 3 * missing.size >= self.ncol:
                    missing = np.nonzero(~self._known)[0]
                    if missing.size == self.ncol:
                        missing = slice(None)
                found = spans(np.isfinite(self._u[:, missing]) & np.isfinite(self._v[:, missing]))
                self._span[missing] = found
                self._known[missing] = True
            return self._span

    def _ensure_slopes(self, cols: np.ndarray) -> bool:
        """(Under the lock.) The derivatives of the columns of ``cols`` not found yet, given
        the next slots (:func:`fit_patterns`)."""
        missing = distinct(cols[self.slot[cols] < 0], self.ncol)
        if missing.size == 0:
            return False
        nz, m = self._u.shape[0], missing.size
        start, end = self.count, self.count + m
        if end > self._su.shape[0]:  # room for twice as many: amortised growth
            cap = max(end, 2 * self._su.shape[0])
            grown = [np.empty((cap, nz)), np.empty((cap, nz))]
            grown[0][:start], grown[1][:start] = self._su[:start], self._sv[:start]
            self._su, self._sv = grown
        missing = fit_patterns(self, missing, start)
        self.slot[missing] = start + np.arange(m)
        self.count = end
        return True


def fit_patterns(fits: ColumnFits, missing: np.ndarray, start: int) -> np.ndarray:
    """(Under the fits' lock.) The derivatives of columns ``missing`` (sorted, distinct) of
    ``fits`` put at slots ``start`` on: one fit per pattern of valid levels (as the table
    fits; :func:`.hermite.slopes`), each pattern's columns given consecutive slots (only
    valid levels are ever read: the others are left unset); the columns in their slots'
    order."""
    nz, m = fits._u.shape[0], missing.size
    first, last, count = fits._spans(missing)[missing].T
    gaps = count != last - first + 1
    # a pattern of valid levels: its first and last (no gap), or every level's flag
    key = first * (nz + 1) + last
    if gaps.any():
        valid = np.isfinite(fits._u[:, missing[gaps]]) & np.isfinite(fits._v[:, missing[gaps]])
        key[gaps] = -1 - valid_patterns(valid)
    order = np.argsort(key, kind="stable")
    missing, key, first, last, count, gaps = (x[order] for x in (missing, key, first, last,
                                                                 count, gaps))
    bounds = np.concatenate([[0], np.nonzero(np.diff(key))[0] + 1, [m]])
    for g0, g1 in zip(bounds[:-1], bounds[1:]):
        if count[g0] < 2:
            continue  # held or nothing: no derivative needed
        c0, n, members = missing[g0], g1 - g0, missing[g0:g1]
        levels: slice | np.ndarray = slice(first[g0], last[g0] + 1)
        if gaps[g0]:
            levels = np.nonzero(np.isfinite(fits._u[:, c0]) & np.isfinite(fits._v[:, c0]))[0]
        # (a compact tile's float32 values converted exactly before any arithmetic)
        y = np.concatenate([fits._u[levels][:, members], fits._v[levels][:, members]],
                           axis=1, dtype=np.float64)
        d = slopes(fits.method, fits.snapshot.depth[levels], y)
        block = slice(start + g0, start + g1)
        if isinstance(levels, slice):
            fits._su[block, levels] = d[:, :n].T
            fits._sv[block, levels] = d[:, n:].T
        else:
            fits._su[block][:, levels] = d[:, :n].T
            fits._sv[block][:, levels] = d[:, n:].T
    return missing


def table_rows(fits: ColumnFits, cols: np.ndarray) -> np.ndarray:
    """The whole table's rows of columns ``cols`` of ``fits``' snapshot, in ``s * nseg + k``
    order: the columns fitted as a snapshot of one row of ``cols.size`` columns, by the table's
    own code."""
    nz = fits._u.shape[0]
    m = cols.size
    u = fits._u[:, cols].reshape(nz, 1, m)
    v = fits._v[:, cols].reshape(nz, 1, m)
    if fits.breaks is None:
        raw = ColumnCoefficients(replace(fits.snapshot, u=u, v=v, region=None), fits.method).rows
    else:
        assert fits._z is not None
        part = replace(fits.snapshot, u=u, v=v, depth=fits._z[:, cols].reshape(nz, 1, m),
                       region=None)
        raw = column_rows(part, fits.method, fits.breaks[cols])
    width = raw.shape[1]
    return raw.reshape(fits.nseg, m, width).transpose(1, 0, 2).reshape(m * fits.nseg, width)
