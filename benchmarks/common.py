"""What several benchmarks share: the checkout's root, the count type of their command lines,
and one way to run a benchmark's ``main`` so that a refusal is one line and an exit status."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from ocean_current_core.errors import OceanCurrentError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(ROOT, "scripts")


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
