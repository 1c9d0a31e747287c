"""``make bench-ingest``: ingest and cold-load figures on CORA-shaped snapshots.

Writes N monthly NetCDF files of the default dataset's grid (101 x 123 x 35 cells), ingests them
one by one into a fresh database, and times each ingest and a cold ``snapshot()`` load (a new
``CurrentDatabase`` each time, so the in-process cache is empty; the OS page cache is warm).

usage: python -m benchmarks.bench_ingest [--snapshots N] [--json] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

from ocean_current_core import default_data
from ocean_current_core.store import CurrentDatabase

from benchmarks.common import count, run_main

PROG = "bench-ingest"

PAPER_MONTHS = 780  # 1958..2022


def main(argv: list[str] | None = None) -> int:
    """Write, ingest and load the snapshots; print the figures (or JSON)."""
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--snapshots", type=count, default=24,
                   help="CORA-shaped snapshots to ingest (default: 24)")
    p.add_argument("--json", action="store_true",
                   help="print JSON instead of text (default: text)")
    p.add_argument("--workdir", help="where to write the benchmark files (default: a temp dir)")
    a = p.parse_args(argv)
    n = a.snapshots
    work = a.workdir or tempfile.mkdtemp(prefix="ocean-current-bench-")
    os.makedirs(work, exist_ok=True)
    files = []
    for i in range(n):
        path = os.path.join(work, f"bench_{i:03d}.nc")
        # One of the default months' fields, dated a month of its own (2000-01, 2000-02, ...).
        default_data.write_month(path, i % len(default_data.MONTHS),
                                 f"{2000 + i // 12:04d}-{i % 12 + 1:02d}")
        files.append(path)
    db_path = os.path.join(work, "bench.db")
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(db_path + suffix):
            os.remove(db_path + suffix)
    ingest_s, load_s, rows = [], [], []
    with CurrentDatabase(db_path, create=True) as db:
        for path in files:
            t0 = time.perf_counter()
            r = db.ingest([path])
            ingest_s.append(time.perf_counter() - t0)
            rows.append(r[0].rows)
    for i in range(n):
        year, month = 2000 + i // 12, i % 12 + 1
        with CurrentDatabase(db_path) as db:
            t0 = time.perf_counter()
            db.snapshot(f"{year:04d}-{month:02d}")
            load_s.append(time.perf_counter() - t0)
    size = os.path.getsize(db_path)
    per_snapshot_bytes = size / n
    per_snapshot_rows = statistics.mean(rows)
    result = {
        "grid": "101 x 123 x 35 (lon x lat x depth)",
        "snapshots": n,
        "ingest_s_per_snapshot_median": statistics.median(ingest_s),
        "ingest_s_per_snapshot_max": max(ingest_s),
        "ingest_s_total": sum(ingest_s),
        "cold_snapshot_load_ms_median": 1e3 * statistics.median(load_s),
        "cold_snapshot_load_ms_max": 1e3 * max(load_s),
        "rows_per_snapshot": per_snapshot_rows,
        "bytes_on_disk_total": size,
        "bytes_per_snapshot": per_snapshot_bytes,
        "extrapolated_780_months": {
            "rows": per_snapshot_rows * PAPER_MONTHS,
            "bytes": per_snapshot_bytes * PAPER_MONTHS,
            "ingest_s": statistics.median(ingest_s) * PAPER_MONTHS,
        },
        "workdir": work,
    }
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"CORA-shaped snapshots ({result['grid']}), {n} ingested one by one")
        print(f"  ingest per snapshot   median {result['ingest_s_per_snapshot_median']:.3f} s, "
              f"max {result['ingest_s_per_snapshot_max']:.3f} s (goal <= 2 s)")
        print(f"  cold snapshot() load  median {result['cold_snapshot_load_ms_median']:.1f} ms, "
              f"max {result['cold_snapshot_load_ms_max']:.1f} ms (goal <= 100 ms)")
        print(f"  rows per snapshot     {per_snapshot_rows:.0f}")
        print(f"  bytes per snapshot    {per_snapshot_bytes / 1e6:.1f} MB "
              f"({size / 1e6:.1f} MB for {n})")
        e = result["extrapolated_780_months"]
        print(f"  780 months (1958..2022): {e['rows']:.3g} rows, {e['bytes'] / 1e9:.1f} GB, "
              f"ingest {e['ingest_s'] / 60:.0f} min")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main))
