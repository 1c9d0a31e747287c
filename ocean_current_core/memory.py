"""One memory budget, in bytes, for everything decoded or precomputed: snapshots' arrays and
the methods' tables alike. Least recently used entries are evicted first.

A process has a default budget (:func:`default_budget`, 512 MB, ``OCEAN_CURRENT_CACHE_MB``
overrides it); a node or a run may make its own (``MemoryBudget(cache_mb * 2**20)``) and hand
it to its database and fields. An entry larger than the whole budget is still kept (it is in
use) but everything else is evicted to make room, and ``over_budget`` counts such times.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

DEFAULT_CACHE_MB = 512


def aligned_zeros(shape: tuple[int, int], align: int = 64) -> np.ndarray:
    """Zeros whose rows start on cache-line boundaries (a 64-byte row is then one line)."""
    import numpy as np  # here: the command line's --help reads this module's default budget
    n = shape[0] * shape[1]
    raw = np.zeros(n + align // 8)
    offset = (-raw.ctypes.data % align) // 8
    return raw[offset:offset + n].reshape(shape)


class MemoryBudget:
    """An LRU of ``key -> (value, nbytes)`` holding at most ``max_bytes`` in all."""

    def __init__(self, max_bytes: int) -> None:
        if not max_bytes > 0:
            raise ValueError(f"a memory budget must be positive (got {max_bytes} bytes)")
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._lock = threading.Lock()
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self.evictions = 0
        self.over_budget = 0

    def get(self, key: Hashable) -> Any | None:
        """The value under ``key`` (now the most recently used), or None."""
        with self._lock:
            found = self._items.get(key)
            if found is None:
                self.misses += 1
                return None
            self._items.move_to_end(key)
            self.hits += 1
            return found[0]

    def contains(self, key: Hashable) -> bool:
        """Whether ``key`` is held (not counted as a hit or a miss, not made recent)."""
        with self._lock:
            return key in self._items

    def put(self, key: Hashable, value: Any, nbytes: int) -> Any:
        """Keep ``value`` under ``key``, evicting the least recently used to stay in budget."""
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.bytes -= old[1]
            self._items[key] = (value, int(nbytes))
            self.bytes += int(nbytes)
            self._evict()
        return value

    def _evict(self) -> None:
        """(Under the lock.) The least recently used evicted until the budget holds (the
        newest entry is kept even if it alone is over: counted in ``over_budget``)."""
        while self.bytes > self.max_bytes and len(self._items) > 1:
            _, (_, n) = self._items.popitem(last=False)
            self.bytes -= n
            self.evictions += 1
        if self.bytes > self.max_bytes:
            self.over_budget += 1

    def resize(self, key: Hashable, nbytes: int) -> None:
        """Count the entry under ``key`` (if held) as ``nbytes`` now, and make it the most
        recently used (it grew because it is in use: fits made on demand), evicting the
        least recently used to stay in budget."""
        with self._lock:
            found = self._items.get(key)
            if found is None:
                return
            self._items[key] = (found[0], int(nbytes))
            self._items.move_to_end(key)
            self.bytes += int(nbytes) - found[1]
            self._evict()

    def demote(self, key: Hashable) -> None:
        """Make the entry under ``key`` (if held) the least recently used: the first evicted
        when room is needed (a batch's tile after its last task), still there if it is not."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key, last=False)

    def get_or_make(self, key: Hashable, make: Callable[[], tuple[Any, int]]) -> Any:
        """The value under ``key``, made (``make() -> (value, nbytes)``) and kept if absent.
        Two threads may both make a missing value; the second one kept wins (both are equal)."""
        found = self.get(key)
        if found is not None:
            return found
        value, nbytes = make()
        return self.put(key, value, nbytes)

    def discard(self, predicate: Callable[[Hashable], bool]) -> int:
        """Drop every entry whose key matches; returns how many."""
        with self._lock:
            keys = [k for k in self._items if predicate(k)]
            for k in keys:
                self.bytes -= self._items.pop(k)[1]
        return len(keys)

    def keys(self) -> list[Hashable]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._items)

    def stats(self) -> dict[str, int]:
        """bytes, max_bytes, items, hits, misses, evictions, over_budget."""
        with self._lock:
            return {"bytes": self.bytes, "max_bytes": self.max_bytes,
                    "items": len(self._items), "hits": self.hits, "misses": self.misses,
                    "evictions": self.evictions, "over_budget": self.over_budget}


_default: MemoryBudget | None = None
_default_lock = threading.Lock()


def default_budget() -> MemoryBudget:
    """The process's shared budget (512 MB unless ``OCEAN_CURRENT_CACHE_MB`` says otherwise)."""
    global _default
    with _default_lock:
        if _default is None:
            mb = float(os.environ.get("OCEAN_CURRENT_CACHE_MB", DEFAULT_CACHE_MB))
            _default = MemoryBudget(int(mb * 2 ** 20))
        return _default
