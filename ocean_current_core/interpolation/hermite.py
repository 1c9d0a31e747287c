"""``spline`` and ``pchip`` on demand in Hermite form (issue 23): a column's fit is its
derivative at each valid level, found once per column and kept; a segment's coefficients are
made from the two levels around it only when a query's corner falls in it.

Both methods are cubic Hermite interpolants through the valid levels: between levels ``z0`` and
``z1`` the profile is fixed by the values and the derivatives there. scipy's ``CubicSpline``
(not-a-knot) and ``PchipInterpolator`` find the derivatives (a tridiagonal solve; a weighted
harmonic mean) and then make every interval's coefficients from them. :func:`slopes` finds
the derivatives with scipy's construction (spline: the same banded system, solved by the same
LAPACK call, applied once per set of knots to the identity, which gives the operator whose
product with the values is the derivatives, :func:`spline_operator`; pchip: the same harmonic
means), so that :func:`hermite_rows_at` gives the rows of :class:`~.columns.ColumnCoefficients`
(which uses scipy itself) to rounding: a batch of a few hundred points on a tile of 4096
columns then costs a matrix product per pattern of valid levels and a few operations per
corner, not 50 segments' rows of every column it touches.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Any

import numpy as np

from .columns import brackets
from .levels import pchip_derivatives
from .methods import Method


def _spline_slopes(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The derivatives at the knots of scipy's not-a-knot ``CubicSpline`` (``z``: n >= 3
    ascending knots, ``y``: (n, m) values), by scipy's own construction of the system."""
    from scipy.linalg import solve
    from scipy.linalg.lapack import dgtsv
    n = z.size
    dx = np.diff(z)
    dxr = dx[:, None]
    slope = np.diff(y, axis=0) / dxr
    if n == 3:  # scipy's special case: the parabola through the three points
        a = np.zeros((3, 3))
        b = np.empty((3, y.shape[1]))
        a[0, 0] = 1
        a[0, 1] = 1
        a[1, 0] = dx[1]
        a[1, 1] = 2 * (dx[0] + dx[1])
        a[1, 2] = dx[0]
        a[2, 1] = 1
        a[2, 2] = 1
        b[0] = 2 * slope[0]
        b[1] = 3 * (dxr[0] * slope[1] + dxr[1] * slope[0])
        b[2] = 2 * slope[1]
        return np.asarray(solve(a, b, overwrite_a=True, overwrite_b=True,
                                check_finite=False))
    a = np.zeros((3, n))
    b = np.empty((y.shape[1], n)).T  # in LAPACK's (column) order: not copied for the call
    a[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    a[0, 2:] = dx[:-1]
    a[-1, :-2] = dx[1:]
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    a[1, 0] = dx[1]
    a[0, 1] = z[2] - z[0]
    d = z[2] - z[0]
    b[0] = ((dxr[0] + 2 * d) * dxr[1] * slope[0] + dxr[0] ** 2 * slope[1]) / d
    a[1, -1] = dx[-2]
    a[-1, -2] = z[-1] - z[-3]
    d = z[-1] - z[-3]
    b[-1] = (dxr[-1] ** 2 * slope[-2] + (2 * d + dxr[-1]) * dxr[-2] * slope[-1]) / d
    # scipy's solve_banded((1, 1), a, b) is LAPACK's gtsv on these diagonals: called as it
    # calls it (its checks and copies cost more than the solve for a few hundred columns)
    _, _, _, s, info = dgtsv(a[2, :-1], a[1, :], a[0, 1:], b, True, True, True, True)
    if info:
        raise np.linalg.LinAlgError(f"the spline's system is singular (LAPACK gtsv: {info})")
    return np.asarray(s)


# knots (their bytes) -> the spline's derivative operator at them; a tile's patterns of valid
# levels are runs of one depth axis, so a few hundred at most, shared by every tile
_OPERATORS: dict[bytes, np.ndarray] = {}
_OPERATORS_MAX = 4096


def spline_operator(z: np.ndarray) -> np.ndarray:
    """``K`` ``(n, n)`` such that ``K @ y`` is :func:`_spline_slopes` ``(z, y)`` (to rounding)
    for values ``y`` ``(n, m)`` at the knots ``z`` (n >= 3): the not-a-knot spline's
    derivatives are linear in the values (the system's matrix depends on the knots alone, its
    right-hand side is linear in the values), so they are one matrix product, found once per
    set of knots by that construction applied to the identity."""
    key = np.ascontiguousarray(z, dtype=np.float64).tobytes()
    found = _OPERATORS.get(key)
    if found is None:
        found = np.ascontiguousarray(_spline_slopes(np.asarray(z, dtype=np.float64),
                                                    np.eye(z.size)))
        if len(_OPERATORS) >= _OPERATORS_MAX:
            _OPERATORS.clear()
        _OPERATORS[key] = found
    return found


_blas: tuple[int, Any] = (-1, None)  # (modules loaded then, this process's BLAS libraries)


def one_blas_thread() -> contextlib.AbstractContextManager:
    """BLAS on the calling thread alone (threadpoolctl), for the spline's products: they are
    small (one a pattern of valid levels), BLAS's own threads spin between calls and took the
    cores a batch's decoder needs (10^6 points, spline: 17.6 s of CPU in 9.0 s, against 10.2
    in 7.4 s on one thread), and the products' last bits depend on how many threads share
    them: on one, the same answers wherever they are made. The libraries are looked for
    again when modules were imported since (scipy brings its own)."""
    global _blas
    loaded, controller = _blas
    if loaded != len(sys.modules):
        from threadpoolctl import ThreadpoolController
        controller = ThreadpoolController()
        _blas = (len(sys.modules), controller)
    return controller.limit(limits=1, user_api="blas")


def _pchip_slopes(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The derivatives at the knots of scipy's ``PchipInterpolator`` (n >= 3 knots ``z`` shared
    by the columns of ``y``, u's then v's): :func:`~.levels.pchip_derivatives`'s arithmetic."""
    n, m = y.shape[0], y.shape[1] // 2
    pairs = y.reshape(n, 2, m).transpose(0, 2, 1)  # (knots, columns, u/v)
    d = pchip_derivatives(np.broadcast_to(z[:, None], (n, m)), pairs)
    return np.ascontiguousarray(d.transpose(0, 2, 1).reshape(n, 2 * m))


def slopes(method: Method, z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The derivative at each knot ``z`` (ascending) of ``method``'s interpolant of ``y``
    ``(knots, columns)``; with two knots, the chord's slope (the method is then linear)."""
    if z.size == 2:
        s = np.diff(y, axis=0) / (z[1] - z[0])
        return np.concatenate([s, s])
    if method == "spline":
        operator = spline_operator(z)
        with one_blas_thread():
            return operator @ y
    if method == "pchip":
        return _pchip_slopes(z, y)
    raise AssertionError(method)


def hermite_rows_at(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
                    su: np.ndarray, sv: np.ndarray, span: np.ndarray, k: np.ndarray,
                    col: np.ndarray, slot: np.ndarray, where: tuple | None = None
                    ) -> np.ndarray:
    """Rows of :class:`~.columns.ColumnCoefficients` (``u c0..c3, v c0..c3`` about the
    segment's top; NaN where invalid) of segments ``k`` of columns ``col`` of ``u``, ``v``
    ``(levels, columns)``, whose valid levels span ``span[col]`` (:func:`spans`) and whose
    derivatives at the levels are ``su[slot]``, ``sv[slot]``: the table's rule
    (:func:`brackets`; linear where a column has two valid levels: both derivatives are the
    chord's slope, so the cubic terms are 0) with the coefficients scipy makes of the
    derivatives (``CubicHermiteSpline``), taken about the segment's top; ``where``:
    :func:`~.columns.placed` of these rows, where the caller has it."""
    out = np.full((k.size, 8), np.nan)
    hold, yu, yv, inside, cu, cv = _coefficients(depth, axis, u, v, su, sv, span, k, col,
                                                 slot, where)
    out[hold] = 0.0
    out[hold, 0], out[hold, 4] = yu, yv
    if inside.size:
        out[inside, 0:4], out[inside, 4:8] = cu, cv
    return out


def hermite_values_at(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
                      su: np.ndarray, sv: np.ndarray, span: np.ndarray, k: np.ndarray,
                      col: np.ndarray, slot: np.ndarray, where: tuple | None,
                      dz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u and v at ``dz`` below the top of segment ``k[p]`` of column ``col[p]``, and the row's
    weight (1 valid, 0 not: then u and v are 0), as the table's evaluation makes them of
    ``weighed_rows(hermite_rows_at(...), 4)`` (Horner's rule on each row's coefficients, zeros
    where the row is invalid), to the bit, without the rows: each coefficient one contiguous
    array."""
    m = k.size
    hold, yu, yv, inside, cu, cv = _coefficients(depth, axis, u, v, su, sv, span, k, col,
                                                 slot, where)
    ru, rv = np.zeros((4, m)), np.zeros((4, m))
    ru[0, hold], rv[0, hold] = yu, yv
    valid = np.zeros(m, dtype=bool)
    valid[hold] = np.isfinite(ru[0, hold])
    if inside.size:
        ru[:, inside], rv[:, inside] = cu.T, cv.T
        valid[inside] = np.isfinite(cu[:, 0])
    bad = np.flatnonzero(~valid)
    if bad.size:  # (a row of no data, or one whose value overflowed: zeros, weighing nothing)
        ru[:, bad] = 0.0
        rv[:, bad] = 0.0
    return (ru[0] + dz * (ru[1] + dz * (ru[2] + dz * ru[3])),
            rv[0] + dz * (rv[1] + dz * (rv[2] + dz * rv[3])), valid.astype(np.float64))


def _coefficients(depth: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray,
                  su: np.ndarray, sv: np.ndarray, span: np.ndarray, k: np.ndarray,
                  col: np.ndarray, slot: np.ndarray, where: tuple | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray]:
    """What :func:`hermite_rows_at` puts in its rows: the rows held (their u and v, as
    float64) and the rows inside (their u and v coefficients, ``(inside, 4)`` each)."""
    hold, fh, inside, ia, ib, ai = brackets(depth, axis, u, v, span, k, col, where)
    ch = col[hold]
    yu, yv = u[fh, ch].astype(np.float64), v[fh, ch].astype(np.float64)
    coefficients = []
    if not inside.size:
        return hold, yu, yv, inside, np.empty((0, 4)), np.empty((0, 4))
    ci, si = col[inside], slot[inside]
    z0 = depth[ia]
    dx = depth[ib] - z0
    delta = ai - z0  # 0 where the segment starts on a valid level (a gap: not)
    shifted = np.nonzero(delta != 0)[0]
    # the values and derivatives taken by flat index (one gather each, the same elements)
    ncol, nz = u.shape[1], su.shape[1]
    va, vb = ia * ncol + ci, ib * ncol + ci
    da, db = si * nz + ia, si * nz + ib
    for values, ds in ((u, su), (v, sv)):
        # (a compact tile's float32 values converted exactly before any arithmetic)
        flat = values.reshape(-1)
        y0, y1 = flat[va].astype(np.float64), flat[vb].astype(np.float64)
        chord = (y1 - y0) / dx
        dflat = ds.reshape(-1)
        d0, d1 = dflat[da], dflat[db]
        t = (d0 + d1 - 2 * chord) / dx
        c = np.empty((inside.size, 4))  # about the interval's top: scipy's c[3], .., c[0]
        c[:, 0] = y0
        c[:, 1] = d0
        c[:, 2] = (chord - d0) / dx - t
        c[:, 3] = t / dx
        if shifted.size:  # about the segment's top instead (a gap above it): the value and
            # derivatives / order! PPoly gives at delta
            d, (c0, c1, c2, c3) = delta[shifted], c[shifted].T
            c[shifted] = np.stack([c0 + d * (c1 + d * (c2 + d * c3)),
                                   c1 + d * (2 * c2 + 3 * d * c3), c2 + 3 * d * c3, c3], axis=1)
        coefficients.append(c)
    return hold, yu, yv, inside, coefficients[0], coefficients[1]


__all__ = ["hermite_rows_at", "hermite_values_at", "slopes", "spline_operator"]
