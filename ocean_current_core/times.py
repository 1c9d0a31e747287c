"""Time in one place: ISO 8601 UTC strings (the snapshot keys), what a user's ``time`` names
(a month, a day or an instant), which snapshot or instant it resolves to, and how snapshots
are blended in time. The store, the field and the float all decide these here."""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Sequence

from .errors import TimeSelectionError

ISO_FORMAT = "%Y-%m-%dT%H:%M:%SZ"
UTC = _dt.timezone.utc

# Date, optional time (seconds and fraction optional), optional zone: Z, +HH:MM, +HHMM or +HH.
_FULL = re.compile(
    r"^(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2}):(\d{2})(?::(\d{2})(\.\d+)?)?)?"
    r"(Z|[+-]\d{2}(?::?\d{2})?)?$"
)
_MONTH = re.compile(r"^(\d{4})-(\d{2})$")


def iso(t: _dt.datetime) -> str:
    """Format a datetime (naive = UTC) as ``YYYY-MM-DDTHH:MM:SSZ``; years below 1000 are
    zero-padded (``0021-01-01T00:00:00Z``), as ISO 8601 writes them."""
    if t.tzinfo is not None:
        t = t.astimezone(UTC).replace(tzinfo=None)
    return (f"{t.year:04d}-{t.month:02d}-{t.day:02d}T{t.hour:02d}:{t.minute:02d}:"
            f"{t.second:02d}Z")


def _zone(text: str) -> _dt.timezone:
    if text in ("", "Z"):
        return UTC
    sign = -1 if text[0] == "-" else 1
    digits = text[1:].replace(":", "")
    hours, minutes = int(digits[:2]), int(digits[2:] or 0)
    if hours > 23 or minutes > 59:
        raise ValueError(f"UTC offset {text} is out of range")
    return _dt.timezone(sign * _dt.timedelta(hours=hours, minutes=minutes))


def parse_iso(text: str) -> _dt.datetime:
    """Parse a full or date-only ISO 8601 timestamp into an aware UTC datetime; a UTC offset
    (``+02:00``) is converted to UTC."""
    m = _FULL.match(text.strip())
    if not m:
        raise TimeSelectionError(
            f"time {text!r} is not an ISO 8601 timestamp (expected "
            "YYYY-MM-DD[THH:MM[:SS]][Z|+HH:MM])")
    y, mo, d, hh, mm, ss = (int(g) if g else 0 for g in m.groups()[:6])
    try:
        t = _dt.datetime(y, mo, d, hh, mm, ss, tzinfo=_zone(m.group(8) or ""))
        return t.astimezone(UTC)
    except (ValueError, OverflowError) as exc:
        raise TimeSelectionError(f"time {text!r} is not a valid date: {exc}") from None


def epoch_seconds(text: str) -> float:
    """Seconds since 1970-01-01T00:00:00Z of an ISO timestamp."""
    return parse_iso(text).timestamp()


def classify(text: str) -> tuple[str, str]:
    """Split a user ``time`` argument into its kind and a normalised key.

    Returns ``("month", "YYYY-MM")``, ``("day", "YYYY-MM-DD")`` or ``("instant", ISO)``.
    """
    text = text.strip()
    if _MONTH.match(text):
        mo = int(text[5:7])
        if not 1 <= mo <= 12:
            raise TimeSelectionError(f"time {text!r}: month {mo} is not 1..12")
        return "month", text
    if re.match(r"^\d{4}-\d{2}-\d{2}$", text):
        parse_iso(text)
        return "day", text
    return "instant", iso(parse_iso(text))


def iso_from_epoch(epoch: float) -> str:
    """ISO 8601 UTC of seconds since 1970."""
    return iso(_dt.datetime.fromtimestamp(epoch, UTC))


TIME_INTERPOLATIONS = ("none", "linear")


def check_time_interpolation(time_interpolation: str) -> str:
    """``none`` or ``linear``, or a TimeSelectionError naming the choices."""
    if time_interpolation not in TIME_INTERPOLATIONS:
        raise TimeSelectionError(f"unknown time_interpolation {time_interpolation!r} "
                                 f"(choose {' or '.join(TIME_INTERPOLATIONS)})")
    return time_interpolation


def _shown(times: Sequence[str]) -> str:
    return ", ".join(times[:12]) + (" ..." if len(times) > 12 else "") if times else "none"


def resolve_snapshot(times: Sequence[str], time: str | None, where: str) -> str:
    """The one snapshot of ``times`` (ascending) that a user's ``time`` names: a full
    timestamp, a day ``YYYY-MM-DD`` or a month ``YYYY-MM``; None is the first. A day or month
    with several snapshots is an error that lists them."""
    if not times:
        raise TimeSelectionError(f"{where}: the database has no snapshot")
    if time is None:
        return times[0]
    kind, key = classify(time)
    found = [t for t in times if t == key] if kind == "instant" else \
        [t for t in times if t.startswith(key)]
    if len(found) == 1:
        return found[0]
    if not found:
        raise TimeSelectionError(f"no snapshot at {time!r} in {where} "
                                 f"(available: {_shown(times)})")
    raise TimeSelectionError(f"{time!r} matches {len(found)} snapshots: {', '.join(found)}; "
                             "give the full timestamp")


def resolve_instant(times: Sequence[str], time: str | None) -> str:
    """The instant a user's ``time`` names for time interpolation: a full timestamp as given;
    a day or month with exactly one snapshot, that snapshot; otherwise its first instant.
    None: the first snapshot."""
    if time is None:
        return times[0]
    kind, key = classify(time)
    if kind == "instant":
        return key
    found = [t for t in times if t.startswith(key)]
    if len(found) == 1:
        return found[0]
    return iso(parse_iso(key + ("-01" if kind == "month" else "")))


def blend(times: Sequence[str], epochs: Sequence[float], epoch: float,
          where: str) -> list[tuple[float, str]]:
    """``(weight, snapshot time)`` pairs, summing to 1, of the current at ``epoch``: the one
    snapshot at it, or the two around it, weighted linearly in time. One snapshot in all is a
    steady field, held at every instant (the caller says so); nothing else is extrapolated."""
    import bisect

    if len(times) == 1:
        return [(1.0, times[0])]
    if not times or epoch < epochs[0] or epoch > epochs[-1]:
        first, last = (times[0], times[-1]) if times else ("none", "none")
        raise TimeSelectionError(f"time {iso_from_epoch(epoch)} is outside the snapshots of "
                                 f"{where} ({first} .. {last}); nothing is extrapolated in time")
    k = min(max(bisect.bisect_right(epochs, epoch) - 1, 0), len(epochs) - 1)
    if k + 1 >= len(epochs) or epoch == epochs[k]:
        return [(1.0, times[k])]
    w = (epoch - epochs[k]) / (epochs[k + 1] - epochs[k])
    return [(1.0 - w, times[k]), (w, times[k + 1])]


def bracket(times: Sequence[str], epochs: Sequence[float], instant: str,
            where: str) -> tuple[tuple[str, float], tuple[str, float]]:
    """The snapshots just before/at and just after ``instant``, with their epochs (the same
    one twice at a snapshot, and for a steady one-snapshot source at any instant)."""
    parts = blend(times, epochs, epoch_seconds(instant), where)
    index = {t: k for k, t in enumerate(times)}
    a, b = parts[0][1], parts[-1][1]
    return (a, epochs[index[a]]), (b, epochs[index[b]])


def resolve_to_remove(times: Sequence[str], time: str, where: str) -> str:
    """The one snapshot of ``times`` that ``time`` names, for removal: as
    :func:`resolve_snapshot`, but a time not there is refused naming how many snapshots there
    are, their range, and (up to 12) which."""
    kind, key = classify(time)
    found = [t for t in times if t == key] if kind == "instant" else \
        [t for t in times if t.startswith(key)]
    if not found:
        held = f"it holds {len(times)} snapshot(s), {times[0]} .. {times[-1]}: " \
            f"{_shown(times)}" if times else "it holds no snapshot"
        raise TimeSelectionError(f"{where}: no snapshot at {time!r} to delete; {held}; "
                                 "nothing changed")
    return resolve_snapshot(times, time, where)
