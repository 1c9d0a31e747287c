"""Loading tiles before they are needed: ahead of a vehicle along its direction of travel, and
the next snapshot in time, on worker threads of their own, so that once warm a query never waits
on a read.

The policy for a query whose tile is not loaded yet (:meth:`Prefetcher.ready`): ask the workers
for it and wait at most ``wait_s``; if it is not there by then, the caller answers nothing for
that query and counts it (a pose stream skips a pose rather than stall behind a slow read; a
point service passes a longer wait). Requests are de-duplicated and served most urgent first:
the tile a query waits for, then the next snapshot's, then the tiles ahead, nearest first.

Several tiles are in flight at once (``in_flight`` workers, 4 by default), so that over a
remote store the next tiles along the track and the next snapshot load together, each tile's
chunk requests themselves concurrent (the store's request concurrency bounds them all, see
``archive.fetch``); a slow or failed tile holds one worker and the others go on. What is read
ahead is bounded by the memory budget: never more tiles queued or in flight than half the
budget holds (by the largest tile loaded so far), so that reading ahead does not evict the
tiles in use.
"""

from __future__ import annotations

import itertools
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

DEFAULT_IN_FLIGHT = 4
NOW, NEXT, AHEAD = 0, 1, 2  # priorities: a query waits for it, the next snapshot, ahead


class Prefetcher:
    """Worker threads that load the tiles of a :class:`TileSet` into its memory budget,
    ``in_flight`` at a time."""

    def __init__(self, tiles: TileSet, lead_m: float = 5000.0,
                 in_flight: int = DEFAULT_IN_FLIGHT) -> None:
        if in_flight < 1:
            raise ValueError(f"a prefetcher needs at least one tile in flight (got {in_flight})")
        self.tiles = tiles
        self.lead_m = lead_m
        self.in_flight = in_flight
        self._queue: queue.PriorityQueue[tuple[int, int, TileKey | None]] = \
            queue.PriorityQueue()
        self._order = itertools.count()
        self._pending: dict[TileKey, Future] = {}
        self._started: set[TileKey] = set()
        self._lock = threading.Lock()
        self.loaded = 0
        self.failures = 0
        self.reading = 0
        self.peak_reading = 0
        self.lag_s = 0.0  # how long the last request waited in the queue before its read
        self._threads = [threading.Thread(target=self._run, name=f"tile prefetch {k}",
                                          daemon=True) for k in range(in_flight)]
        for t in self._threads:
            t.start()

    def request(self, key: TileKey, priority: int = NEXT) -> Future:
        """A future for tile ``key`` (done at once where it is loaded already); a request
        more urgent than the one pending moves it up the queue."""
        with self._lock:
            found = self._pending.get(key)
            if found is not None:
                if priority < getattr(found, "priority", AHEAD) and key not in self._started:
                    found.priority = priority  # type: ignore[attr-defined]
                    self._queue.put((priority, next(self._order), key))
                return found
            f: Future = Future()
            if self.tiles.is_loaded(*key):
                f.set_result(True)
                return f
            f.set_running_or_notify_cancel()
            f.queued_at = time.monotonic()  # type: ignore[attr-defined]
            f.priority = priority  # type: ignore[attr-defined]
            self._pending[key] = f
            self._queue.put((priority, next(self._order), key))
        return f

    def ready(self, key: TileKey, wait_s: float) -> bool:
        """Whether tile ``key`` is loaded, waiting for it at most ``wait_s`` seconds."""
        if self.tiles.is_loaded(*key):
            return True
        f = self.request(key, NOW)
        try:
            return bool(f.result(timeout=wait_s))
        except TimeoutError:
            return False
        except OceanCurrentError:
            return False

    def room(self) -> int:
        """How many more tiles may be queued or read now: half the memory budget's worth
        (by the largest tile loaded so far; before any, the workers' number), less those
        pending."""
        size = self.tiles.tile_bytes
        fits = self.in_flight if size <= 0 else \
            max(self.in_flight, self.tiles.budget.max_bytes // (2 * size))
        with self._lock:
            return max(int(fits) - len(self._pending), 0)

    def horizon_m(self, speed: float) -> float:
        """How far ahead tiles are requested at ``speed`` (m/s): the lead, or farther where
        the vehicle would cross it in twice the time a tile has taken to load so far (on
        average, with the others in flight beside it), so that a fast vehicle over a slow
        store finds its tiles loaded, several loading at once; a lead of 0 is no
        look-ahead."""
        if self.lead_m <= 0:
            return 0.0
        t = self.tiles
        per_tile = (t.timings["read_s"] + t.timings["precompute_s"]) / t.reads if t.reads else 0.0
        return max(self.lead_m, 2.0 * speed * per_tile)

    def ahead(self, times: list[str], tokens: list[object], method: Method, lat0: float,
              lon0: float, east: float, north: float, ve: float, vn: float,
              geodesy: str = "spherical") -> int:
        """Request the tiles from the position (``east``/``north`` metres from the origin
        ``lat0``/``lon0``) along the velocity (``ve``, ``vn`` m/s) up to the look-ahead
        (:meth:`horizon_m`), for each of ``times``; returns how many were requested."""
        speed = math.hypot(ve, vn)
        reach = self.horizon_m(speed)
        n_steps = min(8 * max(1, math.ceil(reach / self.lead_m)), 64) if self.lead_m > 0 else 1
        steps = [0.0] if speed < 1e-9 else [reach * k / n_steps for k in range(n_steps + 1)]
        keys: dict[TileKey, int] = {}  # each tile at its nearest step
        for step, d in enumerate(steps):
            de, dn = (ve / speed * d, vn / speed * d) if speed >= 1e-9 else (0.0, 0.0)
            try:
                lat, lon = offset_to_geographic(lat0, lon0, east + de, north + dn, geodesy)
                i, j, _, _ = self.tiles.grid.locate_scalar(lat, lon)
            except OceanCurrentError:
                break  # past the edge of the data
            tj, ti = (int(x) for x in self.tiles.tile_index(i, j))
            for t, tok in zip(times, tokens):
                keys.setdefault((t, tok, method, tj, ti), step)
        n = 0
        room = self.room()
        for key, step in sorted(keys.items(), key=lambda kv: kv[1]):
            if self.tiles.is_loaded(*key):
                continue
            with self._lock:
                fresh = key not in self._pending
            if fresh and n >= room:
                break  # the rest when the vehicle gets nearer (the memory budget's bound)
            self.request(key, AHEAD + step)
            n += fresh
        return n

    def _run(self) -> None:
        while True:
            _, _, key = self._queue.get()
            if key is None:
                return
            with self._lock:
                f = self._pending.get(key)
                if f is None or key in self._started:
                    continue  # done already, or taken by another worker (a re-prioritised key)
                self._started.add(key)
                self.reading += 1
                self.peak_reading = max(self.peak_reading, self.reading)
            self.lag_s = time.monotonic() - getattr(f, "queued_at", time.monotonic())
            try:
                self.tiles.interpolator(*key)
                result: bool | Exception = True
            except Exception as exc:  # noqa: BLE001 - to its future; the worker goes on
                result = exc
            with self._lock:
                self._pending.pop(key, None)
                self._started.discard(key)
                self.reading -= 1
                if isinstance(result, Exception):
                    self.failures += 1
                else:
                    self.loaded += 1
            if isinstance(result, Exception):
                f.set_exception(result)
            else:
                f.set_result(True)

    def stats(self) -> dict[str, float]:
        """Tiles loaded by the workers, failed loads, requests queued, reads in progress and
        the most at once, the last queue lag."""
        return {"prefetched": self.loaded, "prefetch_failures": self.failures,
                "prefetch_queued": self._queue.qsize(), "prefetch_reading": self.reading,
                "prefetch_peak_reading": self.peak_reading,
                "prefetch_lag_s": round(self.lag_s, 4)}

    def close(self) -> None:
        """Stop the workers (after the reads in progress)."""
        for _ in self._threads:
            self._queue.put((-1, next(self._order), None))
        for t in self._threads:
            t.join(timeout=30)


__all__ = ["DEFAULT_IN_FLIGHT", "Prefetcher", "TileKey"]
