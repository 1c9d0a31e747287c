"""Positions as people write them: ``35.87 S``, ``139.00 W``, never ``-35.87 N``.

One helper for every text the commands print (query, float, ensemble, info, the report's
captions and figures), so that they all say a latitude and a longitude the same way.
"""

from __future__ import annotations

import math


def _magnitude(x: float, decimals: int) -> str:
    """``|x|`` with ``decimals`` decimals, or in short scientific form when it is huge (a
    mistyped 1e300 stays readable)."""
    if abs(x) >= 1e7:
        return f"{abs(x):.6g}"
    return f"{abs(x):.{decimals}f}"


def _hemisphere(x: float, decimals: int, positive: str, negative: str) -> str:
    if not math.isfinite(x):
        return f"{x}"  # nan, inf, -inf: no hemisphere
    text = _magnitude(x, decimals)
    # A value that rounds to zero is on the equator or the prime meridian: no "0.000 S".
    zero = float(text) == 0.0
    return f"{text} {positive if x >= 0 or zero else negative}"


def latitude(lat: float, decimals: int = 5) -> str:
    """A latitude in degrees: ``35.87000 S`` for -35.87."""
    return _hemisphere(float(lat), decimals, "N", "S")


def wrap_longitude(lon: float) -> float:
    """A longitude in degrees in (-180, 180] (itself when not finite or huge)."""
    if not math.isfinite(lon) or abs(lon) >= 1e7:
        return lon
    x = (lon + 180.0) % 360.0 - 180.0
    return 180.0 if x == -180.0 else x


def longitude(lon: float, decimals: int = 5) -> str:
    """A longitude in degrees, east or west of Greenwich: ``139.00000 W`` for -139 or 221."""
    return _hemisphere(wrap_longitude(float(lon)), decimals, "E", "W")


def labelled(text: str, axis: str) -> str:
    """A number already written (``-139``, ``3.333349``: as rounded by the caller) with its
    hemisphere: ``axis`` "lat" gives N/S, "lon" E/W."""
    positive, negative = ("N", "S") if axis == "lat" else ("E", "W")
    if text.startswith("-") and float(text) != 0.0:
        return f"{text[1:]} {negative}"
    return f"{text.lstrip('-')} {positive}"


def axes_label(grid: dict | None) -> str:
    """What the three numbers of a grid's shape count, as ``info`` and ``months`` print them:
    longitudes x latitudes on a regular grid, the grid's own i (columns) x j (rows) on a
    curvilinear one (ROMS's xi x eta, NEMO's x x y), then depths, or levels on s-levels.
    ``grid``: a catalog entry's ``grid`` (``layout``, ``vertical``)."""
    grid = grid or {}
    curvilinear = grid.get("layout") == "curvilinear"
    s_levels = grid.get("vertical") == "s-levels"
    return (("i x j" if curvilinear else "lon x lat") + (" x level" if s_levels else " x depth")
            + (", curvilinear" if curvilinear else "") + (", s-levels" if s_levels else ""))


def position(lat: float, lon: float, decimals: int = 5, sep: str = " ") -> str:
    """``35.87000 S 18.00000 E``: a latitude and a longitude."""
    return f"{latitude(lat, decimals)}{sep}{longitude(lon, decimals)}"


__all__ = ["axes_label", "labelled", "latitude", "longitude", "position", "wrap_longitude"]
