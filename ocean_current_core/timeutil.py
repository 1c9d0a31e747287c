"""Timestamps: ISO 8601 UTC strings, the database's snapshot keys."""

from __future__ import annotations

import datetime as _dt
import re

from .errors import TimeSelectionError

ISO_FORMAT = "%Y-%m-%dT%H:%M:%SZ"
UTC = _dt.timezone.utc

_FULL = re.compile(
    r"^(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2}):(\d{2})(?::(\d{2})(?:\.\d+)?)?)?(Z|[+-]00:?00)?$"
)
_MONTH = re.compile(r"^(\d{4})-(\d{2})$")


def iso(t: _dt.datetime) -> str:
    """Format a datetime (naive = UTC) as ``YYYY-MM-DDTHH:MM:SSZ``."""
    if t.tzinfo is not None:
        t = t.astimezone(UTC).replace(tzinfo=None)
    return t.strftime(ISO_FORMAT)


def parse_iso(text: str) -> _dt.datetime:
    """Parse a full or date-only ISO 8601 timestamp into an aware UTC datetime."""
    m = _FULL.match(text.strip())
    if not m:
        raise TimeSelectionError(
            f"time {text!r} is not an ISO 8601 timestamp (expected YYYY-MM-DD[THH:MM[:SS]][Z])"
        )
    y, mo, d, hh, mm, ss = (int(g) if g else 0 for g in m.groups()[:6])
    try:
        return _dt.datetime(y, mo, d, hh, mm, ss, tzinfo=UTC)
    except ValueError as exc:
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
