"""The data a whole-grid tool (validate, report) may load: a ``--box`` of the grid, or the
whole grid where it fits the memory budget; refused, saying so, where it would not."""

from __future__ import annotations

import math
from typing import Any

from ..errors import InvalidQueryError
from ..snapshot import Region, Snapshot

# Bytes per cell a validation or a report needs at once: the decoded u, v (16) and, for the
# method being validated, its tables over the grid and over the hold-out grid (~2 x 136).
BYTES_PER_CELL = 300


def parse_box(text: str) -> tuple[float, float, float, float]:
    """``LAT0,LAT1,LON0,LON1`` in degrees, south < north and west < east."""
    try:
        lat0, lat1, lon0, lon1 = (float(x) for x in text.split(","))
    except ValueError:
        raise InvalidQueryError(f"--box {text!r}: expected LAT0,LAT1,LON0,LON1 in degrees"
                                ) from None
    if not all(math.isfinite(x) for x in (lat0, lat1, lon0, lon1)) or not (lat0 < lat1 and
                                                                         lon0 < lon1):
        raise InvalidQueryError(f"--box {text!r}: needs finite LAT0 < LAT1 and LON0 < LON1")
    return lat0, lat1, lon0, lon1


def load(source: Any, time: str | None, box: str | None, budget_bytes: int) -> Snapshot:
    """The snapshot (or the ``box`` of it) that ``time`` names, if it fits the budget."""
    key = source.resolve_time(time)
    axes = source.grid(key)
    if box:
        lat0, lat1, lon0, lon1 = parse_box(box)
        south, north, west, east = axes.bounds
        if lat1 < south or lat0 > north or lon1 < west or lon0 > east:
            raise InvalidQueryError(f"--box {box}: outside the data (latitude "
                                    f"{south:g} .. {north:g}, longitude "
                                    f"{west:g} .. {east:g})")
        region = axes.region_of_box(lat0, lat1, lon0, lon1)
    else:
        region = axes.whole
    rows, cols = region.shape
    levels = axes.shape[0]
    need = rows * cols * levels * BYTES_PER_CELL
    if need > budget_bytes:
        what = f"--box {box}" if box else f"snapshot {key}"
        raise InvalidQueryError(
            f"{source.name}: {what} is {cols} x {rows} columns x {levels} levels: "
            f"about {need / 2 ** 20:.0f} MB to work on, over the memory budget of "
            f"{budget_bytes / 2 ** 20:.0f} MB; give a smaller --box LAT0,LAT1,LON0,LON1 "
            "(or a larger --cache-mb)")
    if region == axes.whole:
        return source.snapshot(key)
    return source.read_region(key, region)


__all__ = ["BYTES_PER_CELL", "Region", "load", "parse_box"]
