"""Timestamps: ISO 8601 UTC strings, the database's snapshot keys."""

from __future__ import annotations

import datetime as _dt
import re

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
