"""A batch over several sources in priority order (``ocean_current_core.layered``): every point
is asked of the first source; those it has no value for (outside its grid, on its land, no
snapshot for the point's time) of the next, and so on. Each source resolves the points' times
by itself; nothing is blended across sources. Each point's answer says which source gave it;
a point that no source answers keeps every source's reason."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import OceanCurrentError
from ..field import field_parts
from ..source import CurrentSource
from ..times import epoch_seconds
from ..interpolation import Method
from .engine import Engine
from .points import Points
from .run import DEFAULT_TASK_POINTS, BatchResult, run_batch


def _subset(points: Points, index: np.ndarray) -> Points:
    return Points(None, points.lat[index], points.lon[index], points.depth[index],
                  None if points.times is None else points.times[index], False)


def _usable(source: CurrentSource, points: Points, time: str | None,
            time_interpolation: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Which points ``source`` can take by time (it resolves their time to its snapshots),
    and for the others the code of why not into the texts."""
    n = points.size
    codes = np.full(n, -1, dtype=np.int32)
    if points.times is None or n == 0:
        try:
            field_parts(source, time, time_interpolation)
        except OceanCurrentError as exc:
            return np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int32), [str(exc)]
        return np.ones(n, dtype=bool), codes, []
    distinct, inverse = np.unique(points.times.astype(str), return_inverse=True)
    epochs = [epoch_seconds(t) for t in source.times()]
    texts: list[str] = []
    bad = np.full(distinct.size, -1, dtype=np.int32)
    for k, value in enumerate(distinct):
        try:
            field_parts(source, str(value), time_interpolation, epochs)
        except OceanCurrentError as exc:
            bad[k] = len(texts)
            texts.append(f"time {str(value)!r}: {exc}")
    codes = bad[inverse]
    return codes < 0, codes, texts


def run_layered_batch(sources: Sequence[CurrentSource], points: Points,
                      method: Method = Method.SPLINE, time: str | None = None,
                      time_interpolation: str = "none", *,
                      engine: Engine | None = None, task_points: int = DEFAULT_TASK_POINTS,
                      progress: Callable[[int], None] | None = None, where: str = "points"
                      ) -> tuple[BatchResult, np.ndarray]:
    """The batch of every point on the first source with a value there (module docstring):
    the result (reasons naming each source where none has a value) and, per point, the index
    of the source that answered (-1: none)."""
    n = points.size
    u, v = np.full(n, np.nan), np.full(n, np.nan)
    source = np.full(n, -1, dtype=np.int16)
    codes = np.full((n, len(sources)), -1, dtype=np.int32)  # per source: why not, if asked
    tables: list[list[str]] = []
    stats: dict = {"tasks": 0, "per_source": []}
    left = np.arange(n)
    for k, src in enumerate(sources):
        usable, why, texts = _usable(src, _subset(points, left), time, time_interpolation)
        table = [f"{src.name}: {t}" for t in texts]
        codes[left[~usable], k] = why[~usable]
        asked = left[usable]
        answered = 0
        if asked.size:
            res = run_batch(src, _subset(points, asked), method,
                            time if points.times is None else None, time_interpolation,
                            engine=engine, task_points=task_points,
                            progress=progress if k == 0 else None, where=where)
            stats["tasks"] += res.stats["tasks"]
            ok = res.valid
            u[asked[ok]], v[asked[ok]], source[asked[ok]] = res.u[ok], res.v[ok], k
            answered = int(ok.sum())
            base = len(table)
            table += [f"{src.name}: {t}" for t in res.reason_texts] + [f"{src.name}: invalid"]
            rc = res.reason_code[~ok].astype(np.int32)
            rc = np.where(rc >= 0, rc, len(res.reason_texts))
            codes[asked[~ok], k] = base + rc
            left = np.concatenate([left[~usable], asked[~ok]])
            left.sort()
        tables.append(table)
        stats["per_source"].append({"source": src.name, "asked": int(asked.size),
                                    "answered": answered})
    reason_code = np.full(n, -1, dtype=np.int32)
    texts_out: list[str] = []
    if left.size:  # every source's reason, one text per distinct combination
        combos, inverse = np.unique(codes[left], axis=0, return_inverse=True)
        for row in combos:
            texts_out.append("no source has a value: " + "; ".join(
                tables[k][c] for k, c in enumerate(row) if c >= 0))
        reason_code[left] = inverse.ravel()
    stats["invalid"] = int(left.size)
    stats["points"] = n
    return BatchResult(u, v, reason_code, texts_out, stats), source


__all__ = ["run_layered_batch"]
