"""The command's name in its messages, the exit-status rules and the argument types that
commands share (here, not in ``cli``, so that the sub-commands' own modules and the benchmarks
use them without importing ``cli``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from ..errors import OceanCurrentError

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


def count(text: str) -> int:
    """An argparse type: a whole number of at least 1 (a count of zero does nothing)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be at least 1")
    return n


def run_main(prog: str, main: Callable[[], int]) -> int:
    """``main()``'s status; the library's refusals as one line ``PROG: error: ...`` and their
    exit status (2 for bad input), as the ``ocean-current`` command gives them."""
    try:
        return int(main() or 0)
    except OceanCurrentError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
