"""``ocean-current batch`` and ``ocean-current float --ensemble``: the batch layer from the
command line."""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, cast

import numpy as np

from ..errors import InvalidQueryError

if TYPE_CHECKING:
    from ..batch import Engine
    from ..interpolation import Method
    from ..batch.points import Points
    from ..sources import Source

PROG = "ocean-current"


def _engine(a: argparse.Namespace) -> Engine:
    from ..batch import Engine
    return Engine(workers=a.workers, scheduler=a.scheduler)


def _same_file(a: str, b: str) -> bool:
    return os.path.abspath(a) == os.path.abspath(b) or (
        os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b))


def cmd_batch(a: argparse.Namespace) -> int:
    """Read the points, run the batch, write the results; exit 3 when no point is valid (the
    invalid points counted on stderr when some are)."""
    from ..batch import Progress, read_points, run_batch, write_results
    from ..batch.points import table_format
    from ..sources import open_source

    table_format(a.out, "--out")
    if _same_file(a.points, a.out):
        raise InvalidQueryError(f"--out {a.out} is the --points file: it would be overwritten")
    if (a.origin_lat is None) != (a.origin_lon is None):
        raise InvalidQueryError("give both --origin-lat and --origin-lon")
    if a.task_points < 1:
        raise InvalidQueryError(f"--task-points must be at least 1 (got {a.task_points})")
    origin = (a.origin_lat, a.origin_lon) if a.origin_lat is not None else None
    points = read_points(a.points, origin, a.geodesy)
    dbs = getattr(a, "dbs", [a.db])
    if len(dbs) > 1:
        return _batch_layered(a, dbs, points)
    engine = _engine(a)  # checks --workers/--scheduler before any work
    bar = Progress("batch", points.size, quiet=a.quiet)
    with open_source(a.db) as src, engine:
        result = run_batch(src, points, a.method, a.time, a.time_interpolation, engine=engine,
                           task_points=a.task_points, progress=bar, where=a.points)
        bar.close()
        if points.times is None or points.size == 0:
            # The snapshot used (the first, when --time is left out), or the instant blended
            # and its two snapshots: what the answers are for, never ''.
            from ..field import field_parts
            parts, used = field_parts(src, a.time, a.time_interpolation)
            snapshots = ",".join(t for _, t in parts)
        else:
            used = snapshots = "per point (the points' time column)"
        meta = {"source": src.name, "method": a.method, "time": used, "snapshots": snapshots,
                "time_interpolation": a.time_interpolation, "tasks": result.stats["tasks"],
                "engine": "dask.distributed" if engine.distributed else "single process"}
    write_results(a.out, points, result.u, result.v, result.reason_code, result.reason_texts,
                  meta)
    n, bad = points.size, result.stats["invalid"]
    where = f"{engine.workers} local worker(s)" if engine.workers else \
        (f"the cluster at {a.scheduler}" if a.scheduler else "this process")
    print(f"wrote {a.out}: {n} point(s), {n - bad} valid, {bad} invalid; "
          f"{result.stats['tasks']} task(s) on {where}")
    if n == 0:
        print(f"{PROG}: note: {a.points} has no points; the output has none", file=sys.stderr)
        return 0
    from .status import invalid_points_status  # query's: 3 only when no point was answered
    first = result.reason(int(np.argmax(~result.valid))) if bad else None
    return invalid_points_status(n, bad, first)


def _batch_layered(a: argparse.Namespace, dbs: list[str], points: Points) -> int:
    """``batch --db A --db B ...``: the first source with a value at a point answers; the
    output's ``source`` column says which."""
    from contextlib import ExitStack

    from ..batch import Progress, write_results
    from ..batch.layered import run_layered_batch
    from ..layered import check_distinct
    from ..sources import open_source

    check_distinct(dbs)
    if "source" in points.table.column_names:
        raise InvalidQueryError(f"{a.points}: has a column 'source', which the output of "
                                "several --db writes: rename it")
    engine = _engine(a)
    bar = Progress("batch", points.size, quiet=a.quiet)
    with ExitStack() as stack:
        sources = [cast("Source", stack.enter_context(open_source(p))) for p in dbs]
        stack.enter_context(engine)
        result, index = run_layered_batch(sources, points, a.method, a.time,
                                          a.time_interpolation, engine=engine,
                                          task_points=a.task_points, progress=bar,
                                          where=a.points)
        bar.close()
        names = [s.name for s in sources]
    meta = {"source": " | ".join(names), "method": a.method, "time": a.time or "",
            "time_interpolation": a.time_interpolation, "tasks": result.stats["tasks"],
            "engine": "dask.distributed" if engine.distributed else "single process"}
    write_results(a.out, points, result.u, result.v, result.reason_code, result.reason_texts,
                  meta, source=(index, names))
    n, bad = points.size, result.stats["invalid"]
    per = ", ".join(f"{s['answered']} from {s['source']}" for s in result.stats["per_source"])
    print(f"wrote {a.out}: {n} point(s), {n - bad} valid ({per}), {bad} invalid; "
          f"{result.stats['tasks']} task(s)")
    if n and bad == n:
        print(f"{PROG}: every point is invalid; first: {result.reason(0)}", file=sys.stderr)
        return 3
    if n == 0:
        print(f"{PROG}: note: {a.points} has no points; the output has none", file=sys.stderr)
    return 0


def cmd_ensemble(a: argparse.Namespace, methods: list[Method]) -> int:
    """``float --ensemble N``: N floats from perturbed starts; exit 3 when any did not finish.
    """
    from ..batch import Progress, run_ensemble
    from ..floatsim import check_dt, load_parameters
    from ..sources import open_source
    from .positions import position

    if len(methods) != 1:
        raise InvalidQueryError(f"--ensemble runs one method: --methods names {len(methods)} "
                                f"({','.join(methods)})")
    if a.spread_m is None:
        raise InvalidQueryError("--ensemble needs --spread-m (metres, the 1-sigma spread of the "
                                "starts per axis)")
    check_dt(a.dt)
    seed = 0 if a.seed is None else a.seed
    params = load_parameters(a.config)
    engine = _engine(a)
    bar = Progress("ensemble", a.ensemble)
    from .float_run import float_start
    from .outputs import staged_dir
    with open_source(a.db) as src:
        float_start(src, a.time, a.time_interpolation)  # a start outside the data: refused
        with engine, staged_dir(a.out) as stage:  # written aside, renamed
            s = run_ensemble(src, a.time, (a.origin_lat, a.origin_lon), a.ensemble,
                             a.spread_m, a.cycles, methods[0], stage, params, dt=a.dt,
                             time_interpolation=a.time_interpolation, geodesy=a.geodesy,
                             seed=seed, engine=engine, progress=bar)
    bar.close()
    print(f"ensemble of {a.ensemble} ({methods[0]}, spread {a.spread_m:g} m, seed {seed}) on "
          f"{s['engine']} with {s['workers']} worker(s)")
    st = s["start_spread"]
    print(f"  start:   {st['members']:5d} members, rms {st['rms_distance_m']:10.1f} m, "
          f"max {st['max_distance_m']:10.1f} m from the centroid")
    for c in s["cycles_spread"]:
        if c["members"]:
            print(f"  cycle {c['cycle']}: {c['members']:5d} members, rms "
                  f"{c['rms_distance_m']:10.1f} m, max {c['max_distance_m']:10.1f} m from the "
                  f"centroid {position(c['centroid_lat'], c['centroid_lon'])}")
        else:
            print(f"  cycle {c['cycle']}: no member completed it")
    print(f"wrote {a.out}: ensemble.parquet, ensemble_summary.json")
    if s["incomplete"]:
        k = s["incomplete"][0]
        why = s["stopped"].get(str(k), "fewer cycles than asked")
        print(f"{PROG}: {len(s['incomplete'])} of {a.ensemble} member(s) did not complete "
              f"{a.cycles} cycle(s); first: member {k}: {why}", file=sys.stderr)
        return 3
    return 0
