"""The command's name in its messages and the exit-status rules that commands share (here, not
in ``cli``, so that the sub-commands' own modules use them without importing ``cli`` back)."""

from __future__ import annotations

import sys

PROG = "ocean-current"


def invalid_points_status(n: int, bad: int, first: str | None) -> int:
    """The one rule of ``query`` and ``batch``: exit status 3 only when no point was answered
    (the command did nothing useful); when some were, 0, with the count of the invalid ones
    and the first one's reason on stderr (their rows say ``valid`` false and why)."""
    if n and bad == n:
        print(f"{PROG}: every point is invalid ({bad} of {n}); first: {first}", file=sys.stderr)
        return 3
    if bad:
        print(f"{PROG}: note: {bad} of {n} point(s) invalid, {n - bad} answered; first: "
              f"{first}", file=sys.stderr)
    return 0
