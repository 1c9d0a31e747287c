"""The depth axis a method evaluates on, and the segment search along it.

Today one axis is shared by every column (z-level grids). A terrain-following grid gives each
column its own levels; it then supplies a depth axis of its own with the same two calls
(``index`` for arrays, ``index_scalar`` for one depth) and the methods stay as they are.
"""

from __future__ import annotations

import bisect
import threading
from collections import OrderedDict

import numpy as np

from ..errors import OutOfDomainError
from ..grid import short

EDGE_TOL_M = 1e-6  # metres: a depth this close to the surface or the deepest level is on it


class SharedDepthAxis:
    """Breakpoints ``axis`` (ascending, from 0 m or the first level) shared by all columns.
    A depth ``h`` is in segment ``k`` when ``axis[k] < h <= axis[k+1]`` (the top breakpoint
    itself is in segment 0); ``dz = h - axis[k]``."""

    def __init__(self, axis: np.ndarray) -> None:
        self.axis = np.ascontiguousarray(axis, dtype=np.float64)
        self.nseg = max(self.axis.size - 1, 1)
        self.max = float(self.axis[-1])
        self._list = self.axis.tolist()
        self._table = None
        if self.axis.size > 1:
            step = float(np.min(np.diff(self.axis)))
            if self.max / step < 2e6:
                grid = np.arange(int(self.max / step) + 2) * step
                self._step = step
                self._table = np.clip(np.searchsorted(self.axis, grid, side="left") - 1,
                                      0, self.nseg - 1).astype(np.intp)

    def inside(self, h: np.ndarray) -> np.ndarray:
        """Depths within the axis (to the tolerance)."""
        return (h >= -EDGE_TOL_M) & (h <= self.max + EDGE_TOL_M)

    def index(self, h: np.ndarray, ok: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(k, dz, h)`` of arrays of depths, ``h`` brought onto the axis where it was within
        the tolerance of an end (``ok`` False: any segment)."""
        h = np.clip(h, 0.0, self.max)
        if self._table is None:
            k = np.searchsorted(self.axis, h, side="left") - 1
            np.clip(k, 0, self.nseg - 1, out=k)
        else:
            hh = np.where(ok, h, 0.0)
            k = self._table[(hh / self._step).astype(np.intp)]
            # The table is at most one segment short (its step is the thinnest segment).
            nxt = np.minimum(k + 1, self.nseg)
            k = k + ((hh > self.axis[nxt]) & (k + 1 < self.nseg))
        return k, h - self.axis[k], h

    def index_scalar(self, h: float) -> tuple[int, float, float]:
        """``(k, dz, h)`` of one depth; raises OutOfDomainError above the surface or below the
        deepest level."""
        if h < 0.0:
            if h < -EDGE_TOL_M:
                raise OutOfDomainError(f"depth {short(h)} m is above the sea surface "
                                       "(depth >= 0)")
            h = 0.0
        elif h > self.max:
            if h > self.max + EDGE_TOL_M:
                raise OutOfDomainError(f"depth {short(h)} m is below the deepest level "
                                       f"{short(self.max)} m of the data")
            h = self.max
        ax = self._list
        k = min(max(bisect.bisect_left(ax, h) - 1, 0), self.nseg - 1)
        return k, h - ax[k], h


_AXES: OrderedDict[bytes, SharedDepthAxis] = OrderedDict()
_AXES_LOCK = threading.Lock()
_AXES_MAX = 32


def shared_depth_axis(axis: np.ndarray) -> SharedDepthAxis:
    """The :class:`SharedDepthAxis` of ``axis``, made once for every snapshot and tile on the
    same levels (a global archive's thousands of tiles share one; it is read-only)."""
    a = np.array(axis, dtype=np.float64)  # its own copy, read-only: it is shared
    a.setflags(write=False)
    key = a.tobytes()
    with _AXES_LOCK:
        found = _AXES.get(key)
        if found is not None:
            _AXES.move_to_end(key)
            return found
    made = SharedDepthAxis(a)
    with _AXES_LOCK:
        _AXES[key] = made
        while len(_AXES) > _AXES_MAX:
            _AXES.popitem(last=False)
    return made
