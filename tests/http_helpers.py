"""A real HTTP file server for the tests: 127.0.0.1, an ephemeral port, stopped at the end."""

from __future__ import annotations

import functools
import http.server
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        pass


class _Server(http.server.ThreadingHTTPServer):
    def handle_error(self, request: object, client_address: object) -> None:
        pass  # a client that reads the first bytes and hangs up (a probe) is no error


@contextmanager
def serving(directory: str) -> Iterator[str]:
    """Serve ``directory`` over HTTP on loopback for the ``with`` block; yields the base URL."""
    server = _Server(("127.0.0.1", 0), functools.partial(_Quiet, directory=directory))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


class RequestLog:
    """What a :func:`delaying` server saw: each GET's path, when it came and when its answer
    began (monotonic s)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.requests: list[tuple[str, float, float]] = []
        self.release = threading.Event()  # lets the held requests answer
        self.holding = 0  # held requests waiting now

    def add(self, path: str, start: float, end: float) -> None:
        with self._lock:
            self.requests.append((path, start, end))

    def of(self, part: str) -> list[tuple[str, float, float]]:
        """The requests whose path holds ``part``."""
        with self._lock:
            return [r for r in self.requests if part in r[0]]

    def clear(self) -> None:
        with self._lock:
            self.requests.clear()

    def most_at_once(self, part: str = "") -> int:
        """The most requests (paths holding ``part``) the server was answering at once."""
        return most_at_once(self.of(part))


def most_at_once(requests: list[tuple[str, float, float]]) -> int:
    """The most of ``requests`` (a :class:`RequestLog`'s) that were being answered at once."""
    events = sorted([(s, 1) for _, s, _ in requests] + [(e, -1) for _, _, e in requests])
    now = best = 0
    for _, step in events:
        now += step
        best = max(best, now)
    return best


@contextmanager
def delaying(directory: str, delay_s: float, *, fail: tuple[str, ...] = (),
             hold: tuple[str, ...] = ()) -> Iterator[tuple[str, RequestLog]]:
    """Serve ``directory`` on loopback, every answer ``delay_s`` late, HTTP 500 for a path
    holding one of ``fail``, and a path holding one of ``hold`` answered only once the log's
    ``release`` is set (a slow request, as slow as the test wants; set at the end at the
    latest); yields the base URL and the server's own log of its requests. Stopped at the end
    of the ``with`` block."""
    import time

    log = RequestLog()

    class Delaying(_Quiet):
        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            start = time.monotonic()
            time.sleep(delay_s)
            if any(p in self.path for p in hold):
                with log._lock:
                    log.holding += 1
                log.release.wait(60)
                with log._lock:
                    log.holding -= 1
            # Logged as answered when the answer starts (the client may ask again as soon as
            # it has read it, before this thread would get to log it).
            log.add(self.path, start, time.monotonic())
            if any(p in self.path for p in fail):
                self.send_error(500, "failing on purpose (the test's)")
                return
            super().do_GET()

    server = _Server(("127.0.0.1", 0), functools.partial(Delaying, directory=directory))
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", log
    finally:
        log.release.set()
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)
