"""The command's name in its messages, the exit-status rules and the argument types that
commands share (here, not in ``cli``, so that the sub-commands' own modules and the benchmarks
use them without importing ``cli``)."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator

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


class Interrupts:
    """Whether a Ctrl-C reached this command. Python raises KeyboardInterrupt wherever the
    signal lands, and cleanup code it cuts short can turn it into another error (CPython's
    ``shutil.rmtree`` closes a descriptor twice and raises EBADF); a command that was
    interrupted reports that, however the interruption surfaced."""

    seen = False
    running = False

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        cls.seen = True
        if cls.running:  # not once the command has returned: it is done, and says so
            raise KeyboardInterrupt

    @classmethod
    @contextlib.contextmanager
    def watched(cls) -> Iterator[None]:
        """Python's own Ctrl-C handler, noting that it ran, while the block runs (in the main
        thread, if Python's handler is the one set; elsewhere the block runs as it is)."""
        cls.seen = False
        if threading.current_thread() is not threading.main_thread() or \
                signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            yield
            return
        signal.signal(signal.SIGINT, cls.handler)
        cls.running = True
        try:
            yield
        finally:
            cls.running = False
            signal.signal(signal.SIGINT, signal.default_int_handler)


def run_main(prog: str, main: Callable[[], int]) -> int:
    """``main()``'s status; the library's refusals as one line ``PROG: error: ...`` and their
    exit status (2 for bad input), as the ``ocean-current`` command gives them; a Ctrl-C as
    ``PROG: interrupted`` and 130, however it surfaced (:class:`Interrupts`): what was being
    written was written aside and is gone (outputs), or rolled back (stores); a closed pipe
    (``| head``) as 0."""
    def interrupted() -> int:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    with Interrupts.watched():
        try:
            return int(main() or 0)
        except KeyboardInterrupt:
            return interrupted()
        except OceanCurrentError as exc:
            if Interrupts.seen:
                return interrupted()
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return exc.exit_code
        except BrokenPipeError:
            return 0
        except Exception:
            if Interrupts.seen:  # cleanup cut short by the Ctrl-C failed in its turn
                return interrupted()
            raise
