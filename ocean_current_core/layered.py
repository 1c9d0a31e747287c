"""Several products combined on purpose: sources in priority order, the first with valid data
at a point answers (as OpenDrift's readers in order).

Each source is a store of its own grid (``store.grids``: one grid per store) and resolves time
by itself (its own snapshot, or its own blend of two of its snapshots): nothing is blended
across products, neither in space nor in time. A source that has no snapshot for the asked
time is skipped (and said once); a point that no source has a value for is invalid, with each
source's reason. Every answer says which source gave it.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidQueryError, OutOfDomainError, TimeSelectionError
from .interpolation import Method, query_arrays, query_scalars
from .memory import MemoryBudget
from .notes import say_once
from .source import CurrentSource, path_location
from .tiles import TiledField
from .entry import whole_or_tiled
from .field import CurrentField


def field_of(source: CurrentSource, time: str | None, time_interpolation: str = "none",
             budget: MemoryBudget | None = None) -> CurrentField | TiledField:
    """The field of one source: whole, or tile by tile where the source is served by tiles
    (as :func:`~ocean_current_core.entry.open_field` chooses)."""
    return whole_or_tiled(source, time, time_interpolation, budget)


class LayeredField:
    """Fields in priority order (see the module docstring); ``names`` are their sources'.
    ``velocity`` is that of a field (floats raising where no source has a value; arrays with
    NaN there); ``velocity_from`` adds which source answered (its index, -1 for none)."""

    def __init__(self, fields: Sequence[Any], names: Sequence[str],
                 skipped: Sequence[tuple[str, str]] = ()) -> None:
        if not fields:
            raise TimeSelectionError("no source to answer from")
        self.fields = list(fields)
        self.names = list(names)
        self.skipped = list(skipped)  # (source, why) left out: no snapshot for the time
        self.time = self.fields[0].time
        self.times = [f.time for f in self.fields]
        self.answered = [0] * len(self.fields)  # scalar answers per source (the node's status)
        self._lock = threading.Lock()

    def prepare(self, method: Method | str) -> None:
        """Precompute (or check) ``method`` on every source."""
        for f in self.fields:
            f.prepare(method)

    def velocity(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                 method: Method | str = Method.SPLINE) -> tuple[Any, Any]:
        """The current (u east, v north) m/s of the first source with a value at each point."""
        u, v, _ = self.velocity_from(lat, lon, depth, method)
        return u, v

    def velocity_from(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                      method: Method | str = Method.SPLINE) -> tuple[Any, Any, Any]:
        """(u, v, index of the source that answered): scalars raise OutOfDomainError naming
        every source's reason where none has a value; arrays give NaN and -1 there."""
        if np.ndim(lat) == 0 and np.ndim(lon) == 0 and np.ndim(depth) == 0:
            la, lo, z = query_scalars(lat, lon, depth)
            reasons = []
            for k, f in enumerate(self.fields):
                try:
                    u, v = f.velocity(la, lo, z, method)
                except OutOfDomainError as exc:
                    reasons.append(f"{self.names[k]}: {exc}")
                    continue
                with self._lock:
                    self.answered[k] += 1
                return u, v, k
            reasons += [f"{name}: skipped: {why}" for name, why in self.skipped]
            raise OutOfDomainError(f"no source has a value there ({'; '.join(reasons)})")
        qa, qo, qz = query_arrays(lat, lon, depth)
        u_out = np.full(qa.shape, np.nan)
        v_out = np.full(qa.shape, np.nan)
        src = np.full(qa.shape, -1, dtype=np.int16)
        left = np.ones(qa.shape, dtype=np.bool_)
        for k, f in enumerate(self.fields):
            if not left.any():
                break
            a, b = f.velocity(qa[left], qo[left], qz[left], method)
            ok = np.isfinite(a) & np.isfinite(b)
            hit = tuple(w[ok] for w in np.nonzero(left))
            u_out[hit], v_out[hit], src[hit] = a[ok], b[ok], k
            left[hit] = False
        return u_out, v_out, src

    def source_of(self, index: int) -> str | None:
        """The name of source ``index`` (None for -1)."""
        return None if index < 0 else self.names[index]


def layered_field(sources: Sequence[CurrentSource], time: str | None = None, *,
                  time_interpolation: str = "none", budget: MemoryBudget | None = None
                  ) -> LayeredField:
    """The :class:`LayeredField` of ``sources`` (priority order) at ``time``, each source
    resolving it by itself; a source without a snapshot for it is skipped (said once), and
    when every one is, the refusal names each."""
    fields, names, skipped = [], [], []
    for s in sources:
        try:
            fields.append(field_of(s, time, time_interpolation, budget))
            names.append(s.name)
        except TimeSelectionError as exc:
            skipped.append((s.name, str(exc)))
    if not fields:
        raise TimeSelectionError("no source has a snapshot for that time: " +
                                 "; ".join(f"{n}: {why}" for n, why in skipped))
    for name, why in skipped:
        say_once(f"layer-skipped:{name}:{time}", f"{name} is skipped: {why}")
    return LayeredField(fields, names, skipped)


def check_distinct(paths: Sequence[str]) -> None:
    """Refuse a source given twice (it could never answer a point the first did not)."""
    seen: dict[str, str] = {}
    for p in paths:
        key = path_location(p)
        if key in seen:
            raise InvalidQueryError(f"--db {p} is given twice (as {seen[key]}); give each "
                                    "source once, in priority order")
        seen[key] = p


__all__ = ["LayeredField", "check_distinct", "field_of", "layered_field"]
