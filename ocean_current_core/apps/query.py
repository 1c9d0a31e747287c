"""Point queries as records: what the CLI prints and what the ROS adapter serves."""

from __future__ import annotations

import csv
import math
from typing import Any

import numpy as np

from ..errors import GeodesyError, InvalidQueryError, OutOfDomainError
from ..geodesy import offset_to_geographic
from .validation import direction_deg


def record(u: float, v: float, method: str, time: str, **where: Any) -> dict:
    """A result record: u, v (m/s), speed (m/s), direction (degrees clockwise from north,
    the way the current flows), valid, method, time, and the position."""
    valid = bool(np.isfinite(u) and np.isfinite(v))
    rec = {"u": float(u) if valid else None, "v": float(v) if valid else None,
           "speed": float(math.hypot(u, v)) if valid else None,
           "direction_deg": float(direction_deg(u, v)) if valid else None,
           "valid": valid, "method": method, "time": time}
    rec.update(where)
    return rec


def source_name(field: object) -> str | None:
    """The name (path or URL) of the store a one-source field reads."""
    source = getattr(field, "source", None)  # the field of open_field
    if source is not None:
        return getattr(source, "name", None)
    holder = getattr(field, "tables", None) or getattr(field, "tiles", None)
    return getattr(getattr(holder, "source", None), "name", None)


def query_point(field: Any, lat: float, lon: float, depth: float, method: str) -> dict:
    """One point; an invalid one gets ``valid: false`` and its reason in ``reason``. Only a
    fault of the point is an invalid point: a damaged database or a bad method is an error.
    ``source`` names the store that answered (of several: the first with a value there) and
    ``time`` its snapshot or instant; None where the point is invalid."""
    layered = hasattr(field, "velocity_from")
    try:
        if layered:
            u, v, k = field.velocity_from(lat, lon, depth, method)
        else:
            u, v = field.velocity(lat, lon, depth, method)
    except (OutOfDomainError, InvalidQueryError, GeodesyError) as exc:
        rec = record(float("nan"), float("nan"), method, field.time, lat=lat, lon=lon,
                     depth=depth)
        rec["reason"] = str(exc)
        rec["source"] = None
        return rec
    if layered:
        rec = record(u, v, method, field.times[k], lat=lat, lon=lon, depth=depth)
        rec["source"] = field.names[k]
        return rec
    rec = record(u, v, method, field.time, lat=lat, lon=lon, depth=depth)
    rec["source"] = source_name(field)
    return rec


def read_points(path: str, origin: tuple[float, float] | None, geodesy: str
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                           np.ndarray | None]:
    """Points of a CSV file with a header: ``lat,lon,depth``, or ``east,north,depth`` (metres
    from ``origin``). Returns arrays lat, lon, depth (and east, north or None)."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise InvalidQueryError(f"{path}: cannot read the points file ({exc})") from None
    if not rows:
        raise InvalidQueryError(f"{path}: no points (expected a header and one row a point)")
    cols = set(rows[0])

    def column(name: str) -> np.ndarray:
        try:
            return np.array([float(r[name]) for r in rows])
        except (TypeError, ValueError) as exc:
            raise InvalidQueryError(f"{path}: column {name!r} has a value that is not a "
                                    f"number ({exc})") from None
    if {"lat", "lon", "depth"} <= cols:
        return column("lat"), column("lon"), column("depth"), None, None
    if {"east", "north", "depth"} <= cols:
        if origin is None:
            raise InvalidQueryError(f"{path}: east/north columns need --origin-lat and "
                                    "--origin-lon")
        e, n = column("east"), column("north")
        lat, lon = offset_to_geographic(origin[0], origin[1], e, n, geodesy)
        return np.atleast_1d(lat), np.atleast_1d(lon), column("depth"), e, n
    raise InvalidQueryError(f"{path}: expected columns lat,lon,depth or east,north,depth; "
                            f"found {','.join(rows[0])}")
