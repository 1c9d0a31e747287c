"""HYCOM's ``Date`` variable beside the time axis, whichever reader opened the file: the two
say the same thing twice and must agree (or the user chooses one, ``--time-source``)."""

from __future__ import annotations

import datetime as _dt
from typing import Any

import numpy as np

from ..errors import InputFileError
from ..times import epoch_seconds, iso_from_epoch
from .base import attr


# -- HYCOM's Date variable beside the time axis --------------------------------------------
# HYCOM archive files (archv2ncdf2d/3z) carry ``Date`` (units "day as %Y%m%d.%f": YYYYMMDD and
# the fraction of the day) beside their ``MT`` axis. The two say the same thing twice: they
# must agree within DATE_TOLERANCE_S, or the user chooses one (``time_source``).
TIME_SOURCES = ("axis", "date")
DATE_TOLERANCE_S = 1.0


def _time_dim(f: Any) -> str | None:
    """The time dimension of an opened file, whichever reader opened it."""
    axes = getattr(f, "axes", None)
    if isinstance(axes, dict):
        return axes["time"].dim if "time" in axes else None
    dims = getattr(f, "_dims", None)
    if isinstance(dims, dict):
        return dims.get("time")
    return getattr(f, "time_dim", None)


def _date_variable(ds: Any, tdim: str | None, steps: int) -> Any:
    """The file's ``Date`` (by name or by its units) along the time dimension, or None."""
    for name, var in ds.variables.items():
        units = " ".join(attr(var, "units").lower().split())
        if name == tdim or (name != "Date" and not units.startswith("day as %y%m%d")):
            continue
        if (tdim is not None and var.dimensions == (tdim,)) or (var.ndim == 0 and steps == 1):
            return var
    return None


def _decode_date(var: Any, path: str) -> tuple[np.ndarray, list[float]]:
    """A ``Date`` variable's values and their instants (seconds since 1970)."""
    values = np.ma.filled(np.ma.asarray(var[...]).astype(np.float64), np.nan).ravel()
    out = []
    for k, x in enumerate(values):
        try:
            if not np.isfinite(x):
                raise ValueError(x)
            day = int(np.floor(x))
            start = _dt.datetime(day // 10000, day // 100 % 100, day % 100,
                                 tzinfo=_dt.timezone.utc)
        except (ValueError, OverflowError):
            raise InputFileError(f"{path}: {var.name!r} value {x!r} at index {k} is not a date "
                                 "YYYYMMDD.f (day and fraction of the day)") from None
        out.append(float(start.timestamp() + (x - day) * 86400.0))
    return values, out


def check_dates(f: Any, path: str, time_source: str | None) -> Any:
    """Check a file's times against its HYCOM ``Date`` variable, or take the one the user
    chose (``time_source``: ``axis`` or ``date``); refused when they disagree and none is
    chosen, naming both values."""
    if time_source is not None and time_source not in TIME_SOURCES:
        raise InputFileError(f"{path}: --time-source {time_source!r}: expected one of "
                             f"{', '.join(TIME_SOURCES)}")
    tdim = _time_dim(f)
    var = _date_variable(f._ds, tdim, len(f.times))
    if var is None:
        if time_source is not None:
            raise InputFileError(f"{path}: --time-source {time_source}: the file has no Date "
                                 "variable (YYYYMMDD.f, as HYCOM writes beside its time axis) "
                                 "to choose between")
        return f
    raw, dates = _decode_date(var, path)
    if len(dates) != len(f.times):
        raise InputFileError(f"{path}: {var.name!r} has {len(dates)} values for "
                             f"{len(f.times)} time steps")
    axis = np.array([epoch_seconds(t) for t in f.times])
    if var.dtype.kind in "iu":  # whole days (YYYYMMDD): the day is what is said twice
        axis = np.floor(axis / 86400.0) * 86400.0
    off = np.abs(axis - np.array(dates))
    k = int(np.argmax(off))
    if time_source is None and off[k] > DATE_TOLERANCE_S:
        tvar = f._ds.variables.get(getattr(getattr(f, "axes", {}).get("time"), "variable", None)
                                   or tdim or "")
        said = f" ({float(np.ravel(tvar[...])[k]):.10g} {attr(tvar, 'units')})" \
            if tvar is not None else ""
        raise InputFileError(
            f"{path}: the time axis {tvar.name if tvar is not None else 'time'!r} says "
            f"{f.times[k]}{said} but {var.name!r} says {iso_from_epoch(round(dates[k]))} "
            f"({raw[k]:.6f}) at step {k}, {off[k]:.6g} s apart; choose one with "
            "--time-source axis or --time-source date")
    if time_source == "date":
        times = [iso_from_epoch(round(x)) for x in dates]
        if len(set(times)) != len(times):
            raise InputFileError(f"{path}: {var.name!r} repeats time steps "
                                 f"({', '.join(times)})")
        f.times = times
    return f
