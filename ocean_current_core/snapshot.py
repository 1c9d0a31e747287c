"""A snapshot: one time step of the current field as arrays in memory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Snapshot:
    """The current at one time on a regular grid.

    ``lon`` (degrees east, ascending, may exceed 180), ``lat`` (degrees north, ascending),
    ``depth`` (metres, positive down, ascending); ``u`` (east) and ``v`` (north) in m/s with
    shape ``(depth, lat, lon)`` and NaN where the cell is invalid. ``time`` is ISO 8601 UTC.
    """

    time: str
    lon: np.ndarray
    lat: np.ndarray
    depth: np.ndarray
    u: np.ndarray
    v: np.ndarray
    source: str = ""
    snapshot_id: int = 0

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.u.shape  # type: ignore[return-value]

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of valid cells, shape (depth, lat, lon)."""
        return np.isfinite(self.u)

    @property
    def nbytes(self) -> int:
        return int(self.u.nbytes + self.v.nbytes + self.lon.nbytes + self.lat.nbytes
                   + self.depth.nbytes)
