"""The batch: millions of points, grouped by snapshot and tile, evaluated as tasks.

Planning (here, reading no data, only axes): each point's time is resolved once per distinct
value to its ``(weight, snapshot)`` parts, by the same rule as the library's field
(:func:`~ocean_current_core.field.field_parts`). For each snapshot the points are located on its
grid and grouped by tile (an archive's tiles; the SQLite store's snapshot is one tile); a group
of more than ``task_points`` points is cut into tasks of at most that many. A point outside the
grid gets the grid's reason and no task. Each task returns its points' weighted u, v; the parts
are summed in the order the library sums them, so the answers equal the library's ``velocity``
on the same points.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import OceanCurrentError, TimeSelectionError
from ..field import field_parts
from ..curvilinear import grid_of
from ..grid import Grid
from ..interpolation import Method
from ..source import CurrentSource, location
from ..tiles import TileSet
from ..times import epoch_seconds
from .engine import Engine, using
from .points import Points
from .tasks import PlannedTask, PointResult, PointTask, evaluate_points
from .tasks import read_ahead as read_tile_ahead

DEFAULT_TASK_POINTS = 200_000
PLAN_BLOCK = 1 << 18  # points located at a time in the plan
READ_AHEAD_TILES = 8  # tiles read ahead of the task evaluated (this process's tasks)


class ReadAhead:
    """In this process: while a task is evaluated, the chunks of the next tasks' tiles are
    being read and decoded (:func:`~.tasks.read_ahead`: on zarr's own I/O loop and codec
    threads, which leave the interpreter lock while they read and decompress), so that a
    remote store's latency, and on local disk the decode, overlap the evaluation on this
    thread. No thread of ours: threads that each read and prepared a tile contended for the
    lock and were slower than none on local disk. Never more tiles ahead than a third of the
    memory budget holds (by the largest tile read so far); what was started and not taken is
    cancelled at the end. A read ahead that failed is read again by its task, which fails with
    its own error (as without reading ahead)."""

    def __init__(self, tasks: list[PlannedTask], depth: int = READ_AHEAD_TILES) -> None:
        from ..memory import default_budget
        self.tasks = tasks
        self.depth = depth
        self.budget = default_budget()  # the tasks' (tasks._budget)
        self.tile_bytes = 0
        self._started: list[tuple] = []
        self._next = 0  # the first task whose tile was not yet started

    @staticmethod
    def _key(task: PlannedTask) -> tuple:
        return task.source, task.time, task.token, task.method, task.tile

    def __iter__(self) -> Iterator[PointTask]:
        try:
            for k, task in enumerate(self.tasks):
                fits = self.depth if self.tile_bytes <= 0 else \
                    max(1, min(self.depth, self.budget.max_bytes // (3 * self.tile_bytes)))
                ahead = {self._key(t) for t in self.tasks[k:self._next]}
                if len(ahead) <= max(1, fits // 2):  # half gone: the next ones together
                    with TileSet.read_ahead_together():
                        while self._next < len(self.tasks) and len(ahead) <= fits:
                            t = self.tasks[self._next]
                            if self._key(t) not in ahead:
                                keys, size = read_tile_ahead(t)
                                self._started += keys
                                self.tile_bytes = max(self.tile_bytes, size)
                                ahead.add(self._key(t))
                            self._next += 1
                yield task.task()
        finally:
            TileSet.discard_ahead(self._started)


@dataclass
class BatchResult:
    """u, v (m/s, NaN where invalid) in the input's order; each invalid point's reason (an
    index into ``reason_texts``, -1 where the point is valid); what the run did (tasks, time
    per phase)."""

    u: np.ndarray
    v: np.ndarray
    reason_code: np.ndarray
    reason_texts: list[str]
    stats: dict = field(default_factory=dict)

    @property
    def valid(self) -> np.ndarray:
        """Where the point has an answer."""
        return np.isfinite(self.u) & np.isfinite(self.v)

    def reason(self, k: int) -> str | None:
        """Why point ``k`` is invalid (None where it is valid)."""
        c = int(self.reason_code[k])
        return None if c < 0 else self.reason_texts[c]


class _Reasons:
    """The run's reasons: one text table, a code per point, the first part's reason kept."""

    def __init__(self, n: int) -> None:
        self.code = np.full(n, -1, dtype=np.int16)
        self.texts: list[str] = []
        self._ids: dict[str, int] = {}

    def add(self, index: np.ndarray, codes: np.ndarray, texts: list[str]) -> None:
        if not texts:
            return
        remap = np.array([self._ids.setdefault(t, len(self._ids)) for t in texts],
                         dtype=np.int16)
        self.texts = list(self._ids)
        sel = codes >= 0
        where = index[sel]
        fresh = self.code[where] < 0
        self.code[where[fresh]] = remap[codes[sel][fresh]]


def resolve_parts(source: CurrentSource, points: Points, time: str | None, time_interpolation: str,
                  where: str) -> tuple[list[list[tuple[float, str]]], np.ndarray]:
    """The distinct time parts of the points and, per point, which of them it takes."""
    if points.times is None or points.size == 0:
        return [field_parts(source, time, time_interpolation)[0]], \
            np.zeros(points.size, dtype=np.int64)
    if time is not None:
        raise TimeSelectionError(f"{where}: the points have a time column: --time would be "
                                 "ignored; leave it out")
    distinct, inverse = np.unique(points.times.astype(str), return_inverse=True)
    values = [str(x) for x in distinct]
    epochs = [epoch_seconds(t) for t in source.times()]
    parts = []
    for k, value in enumerate(values):
        try:
            parts.append(field_parts(source, value, time_interpolation, epochs)[0])
        except OceanCurrentError as exc:
            row = int(np.argmax(inverse == k)) + 1
            raise TimeSelectionError(f"{where}: row {row}: time {str(value)!r}: {exc}") from None
    return parts, inverse.astype(np.int64)


def plan(source: CurrentSource, points: Points, method: Method, time: str | None = None,
         time_interpolation: str = "none", task_points: int = DEFAULT_TASK_POINTS,
         where: str = "points") -> tuple[list[PointTask], _Reasons]:
    """The tasks of a batch, and the reasons of the points that need none (outside the grid).
    ``method`` was parsed at the edge (the command line, the caller)."""
    planned, outside = _planned(source, points, method, time, time_interpolation, task_points,
                                where)
    return [p.task() for p in planned], outside


def _planned(source: CurrentSource, points: Points, method: Method, time: str | None,
             time_interpolation: str, task_points: int, where: str
             ) -> tuple[list[PlannedTask], _Reasons]:
    """:func:`plan`'s tasks, their points not gathered yet (:class:`~.tasks.PlannedTask`)."""
    if task_points < 1:
        raise OceanCurrentError(f"task_points must be at least 1 (got {task_points})")
    where_it_is = location(source)
    parts, which = resolve_parts(source, points, time, time_interpolation, where)
    # per snapshot: its groups of points (None: every point, in order) and their weights
    per_time: dict[str, list[tuple[np.ndarray | None, float]]] = {}
    for k, pk in enumerate(parts):
        sel = None if len(parts) == 1 else np.nonzero(which == k)[0]
        for w, t in pk:
            per_time.setdefault(t, []).append((sel, w))
    tasks: list[PlannedTask] = []
    outside = _Reasons(points.size)
    for t, groups in per_time.items():
        idx, w = groups[0]  # idx None: every point, in order
        wts: np.ndarray | None = None  # per point where the groups' weights differ, else w
        if len(groups) > 1:  # the input's order within each task
            sels = [np.arange(points.size) if g is None else g for g, _ in groups]
            idx = np.concatenate(sels)
            wts = np.concatenate([np.full(g.size, gw) for g, (_, gw) in zip(sels, groups)])
            order = np.argsort(idx, kind="stable")
            idx, wts = idx[order], wts[order]
        if idx is not None and idx.size == 0:
            continue
        tasks += _tasks_of(source, points, t, idx, w, wts, method, task_points, where_it_is,
                           outside)
    return tasks, outside


def _tasks_of(source: CurrentSource, points: Points, t: str, idx: np.ndarray | None, w: float,
              wts: np.ndarray | None, method: Method, task_points: int, where_it_is: str,
              outside: _Reasons) -> list[PlannedTask]:
    """The tasks of snapshot ``t`` for points ``idx`` (None: every point, in order), each
    with weight ``w`` (or ``wts``, per point): located in blocks of :data:`PLAN_BLOCK`
    points (a few megabytes of temporaries, used again block after block: this machine's
    first touch of fresh memory cost more than the arithmetic), grouped by tile."""
    token = source.change_token(t)
    tiles = TileSet(source, t, source.tile) if source.tile is not None else None
    grid: Grid
    if tiles is not None:
        grid = tiles.grid
    else:
        axes = source.grid(t)
        grid = grid_of(axes.lon, axes.lat)
    lat, lon = (points.lat, points.lon) if idx is None else (points.lat[idx], points.lon[idx])
    # A dense code per point, ordered as the tiles' keys (tile row, then column; a seam's
    # column -1 first), -1 outside the grid.
    width = tiles.nx // tiles.tx + 2 if tiles is not None else 1
    rows = tiles.ny // tiles.ty + 1 if tiles is not None else 1
    dense = np.empty(lat.size, dtype=np.int32 if rows * width < 2**31 else np.int64)
    out: list[np.ndarray] = []
    for s in range(0, lat.size, PLAN_BLOCK):
        e = min(s + PLAN_BLOCK, lat.size)
        i, j, _, _, ok = grid.locate(lat[s:e], lon[s:e])
        if tiles is not None:
            tj, ti = tiles.tile_of(i, j)
            np.copyto(dense[s:e], tj * width + ti + 1)
        else:
            dense[s:e] = 0
        if not ok.all():
            bad = np.flatnonzero(~ok)
            dense[s:e][bad] = -1
            out.append(bad + s)
    if out:
        bad = np.concatenate(out)
        codes, texts = grid.outside_reasons(lat[bad], lon[bad])
        outside.add(bad if idx is None else idx[bad], codes, texts)
    # numpy's stable sort of 16-bit codes is a radix sort (10^7 points: a quarter of the time
    # of sorting int64 keys)
    order = np.argsort(dense.astype(np.int16) if rows * width < 2**15 - 1 else dense,
                       kind="stable")
    cuts = np.flatnonzero(np.diff(dense[order])) + 1
    tasks: list[PlannedTask] = []
    for run in np.split(order, cuts):
        code = int(dense[run[0]]) if run.size else -1
        if code < 0:
            continue
        tile = (code // width, code % width - 1) if tiles is not None else None
        for s in range(0, run.size, task_points):
            tasks.append(PlannedTask(where_it_is, t, token, method, tile,
                                     run[s:s + task_points], idx, points, w, wts,
                                     last=s + task_points >= run.size, tile_points=run.size))
    return tasks


def run_batch(source: CurrentSource, points: Points, method: Method = Method.SPLINE,
              time: str | None = None, time_interpolation: str = "none", *,
              engine: Engine | None = None, task_points: int = DEFAULT_TASK_POINTS,
              progress: Callable[[int], None] | None = None, where: str = "points",
              on_result: Callable[[PointResult], None] | None = None,
              read_ahead: bool | None = None) -> BatchResult:
    """u, v at every point (see the module docstring); ``engine`` says where tasks run (this
    process when None); ``progress(points_done)``; ``on_result(result)`` after each task;
    ``read_ahead``: in this process, the next tasks' tiles read while a task is evaluated
    (:class:`ReadAhead`; None: wherever the source can, False: never)."""
    tasks, outside = _planned(source, points, method, time, time_interpolation, task_points,
                              where)
    n = points.size
    u = np.zeros(n)
    v = np.zeros(n)
    reasons = outside
    out = reasons.code >= 0
    u[out] = np.nan
    v[out] = np.nan
    done = int(out.sum())  # answered already: they need no task
    stats: dict[str, Any] = {"tasks": len(tasks), "points": n, "read_s": 0.0,
                             "precompute_s": 0.0, "evaluate_s": 0.0, "reasons_s": 0.0}
    pids: set[int] = set()
    with using(engine) as eng:
        # In this process, a tiled source's tiles are read ahead of their tasks: over a URL
        # the reads wait on the server, on local disk the decode runs beside the evaluation.
        ahead = read_ahead is not False
        feed = ReadAhead(tasks) if ahead and not eng.distributed and source.tile is not None \
            and len(tasks) > 1 else None
        results: Iterator[PointResult] = eng.map(
            evaluate_points, (t.task() for t in tasks) if feed is None else feed)
        # One snapshot: every point is in one task at most, whose answer is put in place
        # (0.0 + x, as the sum of several snapshots' parts starts, without reading u first).
        once = len({t.time for t in tasks}) <= 1
        for res in results:
            if once:
                u[res.index] = res.u + 0.0  # (a worker's answer may be read-only)
                v[res.index] = res.v + 0.0
            else:
                u[res.index] += res.u
                v[res.index] += res.v
            reasons.add(res.index, res.codes, res.texts)
            stats["read_s"] += res.read_s
            stats["precompute_s"] += res.precompute_s
            stats["evaluate_s"] += res.evaluate_s
            stats["reasons_s"] += res.reasons_s
            pids.add(res.pid)
            done += res.index.size
            if progress is not None:
                progress(done)
            if on_result is not None:
                on_result(res)
    bad = ~(np.isfinite(u) & np.isfinite(v))
    u[bad] = np.nan
    v[bad] = np.nan
    reasons.code[~bad] = -1
    stats["invalid"] = int(bad.sum())
    stats["workers"] = len(pids)
    return BatchResult(u, v, reasons.code, reasons.texts, stats)

