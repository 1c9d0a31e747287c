"""What a task does, wherever it runs (this process, or a dask worker): evaluate one group of
points on one tile (or the whole grid) of one snapshot, or run one float of an ensemble.

A task carries its points with it (no shared state but the files), so that dask can run it
again on another worker when the one running it dies. Each process keeps its open sources and
its interpolators (in its memory budget), so that tasks on the same tile or snapshot that land on
the same worker read it once. A snapshot replaced since the batch was planned is refused, not
mixed in.

Which path a task takes (issue 23; the answers are the same; decided by the points of its
whole tile, so that a tile's tasks share one interpolator): a tile with fewer points than it
has columns fits only the corner columns of its points' cells, on demand, and keeps them for
later tasks on the tile (a few hundred points on a global archive's tile of
4096 columns: fitting all of them cost 3 times the read); a tile with at least as many points
as columns takes the precomputed table of the whole tile, whose evaluation is the faster one
per point (the regional grid's 200 000-point tasks on 12 423 columns).
"""

from __future__ import annotations

import os
import threading
import time as time_module
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DatabaseError
from ..field import Tables
from ..floatsim import FloatParameters, simulate
from ..memory import MemoryBudget, default_budget
from ..entry import open_current
from ..tiles import TileSet
from ..interpolation import Method

_lock = threading.Lock()
_open: dict[tuple, Any] = {}
_tilesets: dict[tuple, TileSet] = {}
_tables: dict[tuple, Tables] = {}
_currents: dict[tuple, Any] = {}


def _kept(store: dict, key: tuple, make: Callable[[], Any]) -> Any:
    """``store[key + (this thread,)]``, made once (SQLite connections stay with their
    thread, and so does what reads through them)."""
    key = (*key, threading.get_ident())
    with _lock:
        found = store.get(key)
    if found is None:
        found = make()
        with _lock:
            store[key] = found
    return found


def _source(path: str) -> Any:
    """This thread's open source at ``path``."""
    from ..sources import open_source
    return _kept(_open, (path,), lambda: open_source(path, budget=_budget()))


def _budget() -> MemoryBudget:
    return default_budget()


def close_all() -> None:
    """Close every source this process opened for tasks (the single-process path's end)."""
    with _lock:
        sources = list(_open.values())
        _open.clear()
        _tilesets.clear()
        _tables.clear()
        _currents.clear()
    for src in sources:
        src.close()


@dataclass(frozen=True)
class PointTask:
    """One group of points on one tile (``tile`` = (tj, ti)) or the whole grid (None) of one
    snapshot, each point with its weight in the time blend; ``last``: the last task of its tile
    in the plan (its interpolator is then the first to leave the memory budget, before the
    chunks the next tiles share)."""

    source: str
    time: str
    token: Hashable
    method: Method
    tile: tuple[int, int] | None
    index: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    depth: np.ndarray
    weight: np.ndarray
    last: bool = False
    tile_points: int = 0  # the points of its tile (or snapshot) in all its tasks (0: its own)


@dataclass(frozen=True)
class PlannedTask:
    """A :class:`PointTask` as planned, its points not gathered yet: the rows ``rows`` of the
    snapshot's points ``at`` (None: every point, in order) of ``points``, weighed ``weight``
    (or ``weights[rows]``). :meth:`task` gathers them; a batch does so as each task is about
    to run, so that its tasks' copies of the points (40 bytes a point) are never all made at
    once."""

    source: str
    time: str
    token: Hashable
    method: Method
    tile: tuple[int, int] | None
    rows: np.ndarray
    at: np.ndarray | None
    points: Any  # batch.points.Points
    weight: float
    weights: np.ndarray | None
    last: bool
    tile_points: int

    def task(self) -> PointTask:
        """The task, its points gathered."""
        p = self.rows if self.at is None else self.at[self.rows]
        pts = self.points
        w = np.full(self.rows.size, self.weight) if self.weights is None else \
            self.weights[self.rows]
        return PointTask(self.source, self.time, self.token, self.method, self.tile, p,
                         pts.lat[p], pts.lon[p], pts.depth[p], w, last=self.last,
                         tile_points=self.tile_points)


@dataclass
class PointResult:
    """A task's answer: weighted u, v at its points, the reasons of its invalid points, and
    where its time went (read and precompute: only what was not already in the budget; reasons:
    the scalar queries that name why a point is invalid)."""

    index: np.ndarray
    u: np.ndarray
    v: np.ndarray
    codes: np.ndarray       # per point: an index into texts, -1 where the point has a value
    texts: list[str]
    read_s: float
    precompute_s: float
    evaluate_s: float
    reasons_s: float
    pid: int


def _holder(task: PointTask | PlannedTask, src: Any) -> Tables | TileSet:
    """This thread's tables (whole grid) or tile set (a tiled source) for the task."""
    if task.tile is None:
        return _kept(_tables, (task.source,), lambda: Tables(src, _budget()))
    return _kept(_tilesets, (task.source, task.time),
                 lambda: TileSet(src, task.time, src.tile, _budget()))


def _interpolator(task: PointTask, holder: Tables | TileSet) -> Any:
    """The task's interpolator: fitting on demand when the task has fewer points than its
    tile or snapshot has columns (docs/batch.md: which path each caller takes), else the
    precomputed table; the read-ahead asks for the same one."""
    if isinstance(holder, TileSet):
        assert task.tile is not None
        return holder.interpolator(task.time, task.token, task.method, *task.tile,
                                   on_demand=_on_demand(task, holder))
    return holder.get(task.time, task.token, task.method, on_demand=_on_demand(task, holder))


def _on_demand(task: PointTask | PlannedTask, holder: Tables | TileSet) -> bool:
    """Whether the task's interpolator fits on demand (docs/batch.md): where the points of
    its tile (all its tasks', so that they share one interpolator and one read) need fewer
    rows than the table would make. On a shared depth axis trilinear,
    nearest, spline and pchip make 4 rows a point on demand against the table's row for every
    segment of every column; newton, and every method on per-column levels, fit whole columns
    on demand as the table does: fewer points than columns."""
    axes = holder.axes if isinstance(holder, TileSet) else holder.source.grid(task.time)
    columns = holder.ty * holder.tx if isinstance(holder, TileSet) else \
        axes.shape[1] * axes.shape[2]
    points = task.tile_points or (task.lat.size if isinstance(task, PointTask) else
                                  task.rows.size)
    if task.method != "newton" and np.ndim(axes.depth) == 1:
        return 4 * points < columns * (axes.depth.size + 1)
    return points < columns


def read_ahead(task: PointTask | PlannedTask) -> tuple[list[tuple], int]:
    """Start reading the tile of a task to come, on this thread's open source, where its
    interpolator is not in the memory budget already (:meth:`TileSet.read_ahead`: an
    archive's chunks read and decoded on zarr's I/O loop while this thread evaluates); the
    keys of what was started and the largest tile's bytes so far (what reading ahead costs
    the budget). A snapshot replaced meanwhile is left to :func:`evaluate_points` to refuse."""
    src = _source(task.source)
    if task.tile is None or src.change_token(task.time) != task.token:
        return [], 0
    holder = _holder(task, src)
    assert isinstance(holder, TileSet)
    if holder.is_loaded(task.time, task.token, task.method, *task.tile,
                        on_demand=_on_demand(task, holder)):
        return [], holder.tile_bytes
    return holder.read_ahead(task.time, *task.tile), holder.tile_bytes


def evaluate_points(task: PointTask) -> PointResult:
    """Evaluate one :class:`PointTask`; every invalid point gets its reason (the bound the
    scalar query would name)."""
    src = _source(task.source)
    now = src.change_token(task.time)
    if now != task.token:
        raise DatabaseError(f"{task.source}: snapshot {task.time} was replaced during the batch;"
                            " nothing was written: run it again")
    holder = _holder(task, src)
    before = dict(holder.timings)
    interp = _interpolator(task, holder)
    fitted = interp.fits.fit_s if interp.fits is not None else 0.0
    t0 = time_module.perf_counter()
    a, b = interp.velocity(task.lat, task.lon, task.depth)
    t1 = time_module.perf_counter()
    # Fitting columns on demand is this task's precompute, not its evaluation.
    fit_s = interp.fits.fit_s - fitted if interp.fits is not None else 0.0
    bad = ~(np.isfinite(a) & np.isfinite(b))
    codes = np.full(a.size, -1, dtype=np.int16)
    texts: list[str] = []
    if bad.any():
        codes[bad], texts = interp.invalid_reasons(task.lat[bad], task.lon[bad],
                                                   task.depth[bad])
    if task.last and isinstance(holder, TileSet):
        assert task.tile is not None
        holder.demote(task.time, task.token, task.method, *task.tile,
                      on_demand=_on_demand(task, holder))
    return PointResult(task.index, task.weight * a, task.weight * b, codes, texts,
                       holder.timings["read_s"] - before["read_s"],
                       holder.timings["precompute_s"] - before["precompute_s"] + fit_s,
                       t1 - t0 - fit_s, time_module.perf_counter() - t1, os.getpid())


@dataclass(frozen=True)
class MemberTask:
    """One float of an ensemble: its start (perturbed) and everything its run needs."""

    source: str
    member: int
    origin: tuple[float, float]
    start: str
    start_epoch: float
    time_interpolation: str
    params: FloatParameters
    cycles: int
    method: Method
    dt: float
    geodesy: str


def run_member(task: MemberTask) -> dict:
    """Run one float; its rows, cycle ends and why it stopped (if it did)."""
    src = _source(task.source)
    current = _kept(_currents, (task.source, task.time_interpolation, task.start),
                    lambda: open_current(src, task.time_interpolation, task.start, _budget()))
    traj = simulate(current, task.params, task.origin, task.start_epoch, task.cycles,
                    task.method, dt=task.dt, geodesy=task.geodesy)
    return {"member": task.member, "rows": traj.rows, "cycle_ends": traj.cycle_ends,
            "stopped": traj.stopped, "deepest_target": traj.deepest_target,
            "pid": os.getpid()}
