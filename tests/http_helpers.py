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
