"""``make bench``: query latency and throughput, side by side with scipy and the paper.

On a CORA-shaped snapshot (the embedded default data: 101 x 123 x 35), in one run, every side
measured with one protocol (see :mod:`ocean_current_core.apps.timing`, which the report's timing
section shares); a model grid (curvilinear or s-levels) gets the model-grid protocol of
:mod:`benchmarks.bench_grids` instead.

usage: python -m benchmarks.bench [--db DB] [--time T] [--points N] [--single-points N]
       [--batch-repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from ocean_current_core.archive import is_archive
from ocean_current_core.default_data import ensure_default_database
from ocean_current_core.errors import ConfigError
from ocean_current_core.store import CurrentDatabase
from ocean_current_core.apps.timing import run

from benchmarks.bench_grids import bench_snapshot, table
from benchmarks.common import count, run_main

PROG = "bench"


def format_result(r: dict) -> str:
    """The figures of :func:`ocean_current_core.apps.timing.run` as a table."""
    m = r["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy "
             f"{m['numpy']}, scipy {r['scipy']}",
             f"snapshot {r['time']} grid {r['grid'][2]} x {r['grid'][1]} x {r['grid'][0]} "
             f"(lon x lat x depth); load {r['snapshot_load_ms']:.1f} ms (page cache warm), "
             f"{r['snapshot_bytes'] / 1e6:.1f} MB",
             f"{'method':10s} {'single med':>11s} {'p99':>9s} {'batch pts/s':>12s} "
             f"{'precompute':>11s} {'tables':>8s}"]
    for name, e in r["methods"].items():
        lines.append(f"{name:10s} {e['single_median_us']:9.1f}us {e['single_p99_us']:7.1f}us "
                     f"{e['batch_points_per_s']:12.3g} {e['precompute_ms']:9.0f}ms "
                     f"{e['table_bytes'] / 1e6:6.1f}MB")
    for name, e in r["scipy_rgi"].items():
        if "skipped" in e:
            lines.append(f"scipy RGI {name:7s} skipped: {e['skipped']}")
            continue
        kind = "same method as" if e["like_for_like"] else "a different method from"
        lines.append(f"scipy RGI {name:7s} single {e['single_us']:.1f} us (p99 "
                     f"{e['single_p99_us']:.1f}), batch {e['points_per_s']:.3g} pts/s, u and v; "
                     f"{kind} {e['compared_with']}")
    p = r["paper_baseline"]
    lines.append(f"paper's way (SQL range + spline fit, {p['queries']} queries): median "
                 f"{p['median_ms']:.2f} ms/query (the paper reports {p['paper_reported_ms']} ms)")
    pr = r["protocol"]
    lines.insert(2, f"protocol: 1 warm-up call, then {pr['single_points']} single points and "
                    f"{pr['batch_repeats']} x {pr['batch_points']} batch points on every side; "
                    "median; u and v")
    for k, v in r["ratios"].items():
        lines.append(f"ratio, {k}: {v:.1f}x" if v < 10 else f"ratio, {k}: {v:.0f}x")
    lines.append(f"memory per loaded snapshot with all 5 methods: "
                 f"{r['memory_per_snapshot_bytes'] / 1e6:.0f} MB")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark on one snapshot and print its table (or JSON)."""
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--db", help="database with a CORA-shaped snapshot (default: the embedded)")
    p.add_argument("--time", help="snapshot; default: the first")
    p.add_argument("--points", type=count, default=1_000_000,
                   help="batch size (default: 1000000)")
    p.add_argument("--single-points", type=count, default=1000,
                   help="single-point calls per method (default: 1000)")
    p.add_argument("--batch-repeats", type=count, default=5,
                   help="timed batch calls per method (default: 5)")
    p.add_argument("--json", action="store_true",
                   help="print JSON instead of text (default: text)")
    a = p.parse_args(argv)
    path = a.db or ensure_default_database()
    if is_archive(path):
        raise ConfigError(f"{path}: bench runs on an SQLite database (the paper's way it "
                          "compares with queries the row table); ingest the files into one")
    with CurrentDatabase(path) as db:
        snap = db.snapshot(a.time)
        if snap.curvilinear or snap.column_depths:
            # scipy's RegularGridInterpolator and the paper's SQL way need a regular z-level
            # grid: a model grid gets the model-grid protocol (bench_grids) instead.
            g = bench_snapshot(snap, os.path.basename(path))
            print(json.dumps(g, indent=2) if a.json else table([g], None))
            return 0
        r = run(db, a.time, a.points, single_points=a.single_points,
                batch_repeats=a.batch_repeats,
                progress=None if a.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    print(json.dumps(r, indent=2) if a.json else format_result(r))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main))
