"""Loading tiles before they are needed: ahead of a vehicle along its direction of travel, and
the next snapshot in time, on a worker thread of its own, so that once warm a query never waits
on a read.

The policy for a query whose tile is not loaded yet (:meth:`Prefetcher.ready`): ask the worker
for it and wait at most ``wait_s``; if it is not there by then, the caller answers nothing for
that query and counts it (a pose stream skips a pose rather than stall behind a slow read; a
point service passes a longer wait). Requests are de-duplicated; the worker reads one tile at a
time, so the reads of a slow server queue up instead of piling up.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from concurrent.futures import Future

from .errors import OceanCurrentError
from .geodesy import offset_to_geographic
from .tiles import TileSet
from .interpolation import Method

TileKey = tuple[str, object, Method, int, int]  # (time, token, method, tj, ti)


class Prefetcher:
    """A worker thread that loads the tiles of a :class:`TileSet` into its memory budget."""

    def __init__(self, tiles: TileSet, lead_m: float = 5000.0) -> None:
        self.tiles = tiles
        self.lead_m = lead_m
        self._queue: queue.Queue[TileKey | None] = queue.Queue()
        self._pending: dict[TileKey, Future] = {}
        self._lock = threading.Lock()
        self.loaded = 0
        self.failures = 0
        self.lag_s = 0.0  # how long the last request waited in the queue before its read
        self._thread = threading.Thread(target=self._run, name="tile prefetch", daemon=True)
        self._thread.start()

    def request(self, key: TileKey) -> Future:
        """A future for tile ``key`` (done at once where it is loaded already)."""
        with self._lock:
            found = self._pending.get(key)
            if found is not None:
                return found
            f: Future = Future()
            if self.tiles.is_loaded(*key):
                f.set_result(True)
                return f
            f.set_running_or_notify_cancel()
            f.queued_at = time.monotonic()  # type: ignore[attr-defined]
            self._pending[key] = f
        self._queue.put(key)
        return f

    def ready(self, key: TileKey, wait_s: float) -> bool:
        """Whether tile ``key`` is loaded, waiting for it at most ``wait_s`` seconds."""
        if self.tiles.is_loaded(*key):
            return True
        f = self.request(key)
        try:
            return bool(f.result(timeout=wait_s))
        except TimeoutError:
            return False
        except OceanCurrentError:
            return False

    def ahead(self, times: list[str], tokens: list[object], method: Method, lat0: float,
              lon0: float, east: float, north: float, ve: float, vn: float,
              geodesy: str = "spherical") -> int:
        """Request the tiles from the position (``east``/``north`` metres from the origin
        ``lat0``/``lon0``) along the velocity (``ve``, ``vn`` m/s) up to the lead distance,
        for each of ``times``; returns how many were requested."""
        speed = math.hypot(ve, vn)
        steps = [0.0] if speed < 1e-9 else [self.lead_m * k / 8.0 for k in range(9)]
        keys = set()
        for d in steps:
            de, dn = (ve / speed * d, vn / speed * d) if speed >= 1e-9 else (0.0, 0.0)
            try:
                lat, lon = offset_to_geographic(lat0, lon0, east + de, north + dn, geodesy)
                i, j, _, _ = self.tiles.grid.locate_scalar(lat, lon)
            except OceanCurrentError:
                break  # past the edge of the data
            tj, ti = (int(x) for x in self.tiles.tile_index(i, j))
            for t, tok in zip(times, tokens):
                keys.add((t, tok, method, tj, ti))
        n = 0
        for key in keys:
            if not self.tiles.is_loaded(*key):
                self.request(key)
                n += 1
        return n

    def _run(self) -> None:
        while True:
            key = self._queue.get()
            if key is None:
                return
            with self._lock:
                f = self._pending.get(key)
            if f is None:
                continue
            self.lag_s = time.monotonic() - getattr(f, "queued_at", time.monotonic())
            try:
                self.tiles.interpolator(*key)
                self.loaded += 1
                result: bool | Exception = True
            except OceanCurrentError as exc:
                self.failures += 1
                result = exc
            with self._lock:
                self._pending.pop(key, None)
            if isinstance(result, Exception):
                f.set_exception(result)
            else:
                f.set_result(True)

    def stats(self) -> dict[str, float]:
        """Tiles loaded by the worker, failed loads, requests queued, the last queue lag."""
        return {"prefetched": self.loaded, "prefetch_failures": self.failures,
                "prefetch_queued": self._queue.qsize(), "prefetch_lag_s": round(self.lag_s, 4)}

    def close(self) -> None:
        """Stop the worker (after the read in progress)."""
        self._queue.put(None)
        self._thread.join(timeout=30)


__all__ = ["Prefetcher", "TileKey"]
