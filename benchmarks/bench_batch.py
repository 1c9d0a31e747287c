"""``make bench-big`` (batch part): ``ocean-current batch`` on 10^6 and 10^7 scattered points,
over the regional default data (SQLite) and the SYNTHETIC global 1/12 degree archive (made by
scripts/make_big_archive.py), in one process and on a LocalCluster of 2 workers (this machine
has 2 cores). Each run is a fresh process (so that peak memory is its own), reading the points
from Parquet and writing the results to Parquet, as the command does. The scaling to N workers
is an ESTIMATE from the measured task breakdown, labelled so.

usage: python -m benchmarks.bench_batch OUT_DIR [--sizes 1000000,10000000]
       [--method trilinear] [--stores regional,global] [--workers 0,2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from ocean_current_core.batch import Engine, read_points, run_batch, write_results
from ocean_current_core.batch.engine import peak_rss_mb
from ocean_current_core.sources import open_source

from benchmarks.common import ROOT


def make_points(path: str, source: str, n: int, seed: int = 0) -> str:
    """n points scattered uniformly over the source's grid, depth 0..2000 m (a Parquet)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if os.path.exists(path):
        return path
    with open_source(source) as src:
        a = src.grid(src.times()[0])
    rng = np.random.default_rng(seed)
    table = pa.table({"lat": rng.uniform(a.lat[0], a.lat[-1], n),
                      "lon": rng.uniform(a.lon[0], a.lon[-1], n),
                      "depth": rng.uniform(0.0, 2000.0, n)})
    pq.write_table(table, path + ".tmp")
    os.replace(path + ".tmp", path)
    return path


def one(source: str, points: str, out: str, method: str, workers: int | None) -> dict:
    """One run in this process (called in a fresh one by :func:`run`)."""
    t0 = time.perf_counter()
    pts = read_points(points)
    t_read = time.perf_counter() - t0
    with Engine(workers=workers) as eng, open_source(source) as src:
        t1, c1 = time.perf_counter(), time.process_time()
        res = run_batch(src, pts, method, engine=eng)
        t_run, c_run = time.perf_counter() - t1, time.process_time() - c1
        worker_rss = eng.worker_peak_rss_mb()
    t2 = time.perf_counter()
    write_results(out, pts, res.u, res.v, res.reason_code, res.reason_texts,
                  {"method": method})
    t_write = time.perf_counter() - t2
    os.remove(out)
    return {"points": pts.size, "workers": workers or 0, "method": method,
            "read_points_s": t_read, "batch_s": t_run, "batch_cpu_s": c_run, "write_s": t_write,
            "points_per_s": pts.size / t_run, "driver_peak_rss_mb": peak_rss_mb(),
            "worker_peak_rss_mb": sorted(worker_rss.values()) if workers else [],
            **{k: res.stats[k] for k in ("tasks", "invalid", "read_s", "precompute_s",
                                         "evaluate_s", "reasons_s")}}


def run(source: str, points: str, out: str, method: str, workers: int | None) -> dict:
    """:func:`one` in a fresh process."""
    code = ("import json, sys; from benchmarks.bench_batch import one; "
            "print(json.dumps(one(*sys.argv[1:5], int(sys.argv[5]) or None)))")
    path = os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p)
    r = subprocess.run([sys.executable, "-c", code, source, points, out, method,
                        str(workers or 0)], capture_output=True, text=True, timeout=3600,
                       env={**os.environ, "PYTHONPATH": path})
    if r.returncode:
        raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else
                           f"exit {r.returncode}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def read_floor(source: str, points: str) -> dict:
    """The read-only floor of a batch (in this process; :func:`run` style in a fresh one via
    ``--floor``): the tiles the points fall in, each read and decoded once with its halo by the
    batch's own read (``TileSet.read``), nothing fitted or evaluated."""
    from ocean_current_core.tiles import TileSet

    pts = read_points(points)
    with open_source(source) as src:
        t = src.times()[0]
        tiles = TileSet(src, t, src.tile or (1 << 30, 1 << 30))
        i, j, _, _, ok = tiles.grid.locate(pts.lat, pts.lon)
        keys = np.unique(TileSet.keys(*tiles.tile_of(i[ok], j[ok])))
        t0, c0 = time.perf_counter(), time.process_time()
        for k in keys:
            tiles.read(t, *TileSet.from_key(int(k)))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"points": pts.size, "tiles": int(keys.size), "floor_s": wall, "floor_cpu_s": cpu}


def estimate(single: dict, ns: tuple[int, ...] = (2, 4, 8, 16, 32)) -> dict:
    """ESTIMATED wall time on N workers: the parallel part (the tasks' read + precompute +
    evaluate, and the invalid points' reasons, which run in the tasks) divided by N, plus the
    serial rest of the one-process run (planning and gathering in the driver)."""
    parallel = single["read_s"] + single["precompute_s"] + single["evaluate_s"] + \
        single["reasons_s"]
    serial = max(single["batch_s"] - parallel, 0.0)
    return {str(n): {"batch_s": serial + parallel / n,
                     "points_per_s": single["points"] / (serial + parallel / n)} for n in ns}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="the bench-big directory (holds own.zarr)")
    p.add_argument("--sizes", default="1000000,10000000", help="point counts (default: 1e6,1e7)")
    p.add_argument("--method", default="trilinear", help="method (default: trilinear)")
    p.add_argument("--stores", default="regional,global",
                   help="which stores: regional (SQLite), global (own.zarr) (default: both)")
    p.add_argument("--workers", default="0,2",
                   help="engines: 0 = one process, N = a LocalCluster of N (default: 0,2)")
    p.add_argument("--floor", action="store_true",
                   help="also the read-only floor: the tiles the points touch, read only")
    p.add_argument("--json", action="store_true", help="print JSON (default: a table)")
    a = p.parse_args()
    sizes = [int(x) for x in a.sizes.split(",")]
    engines = [int(x) or None for x in a.workers.split(",")]
    stores = {"regional (SQLite, default data)": os.path.join(ROOT, "data",
                                                              "default_cora_synthetic.db"),
              "global 1/12 deg archive (own.zarr)": os.path.join(a.out, "own.zarr")}
    chosen = a.stores.split(",")
    stores = {k: v for k, v in stores.items() if k.split()[0] in chosen}
    results = []
    for label, source in stores.items():
        if not os.path.exists(source):
            print(f"bench_batch: {source} missing: run scripts/make_big_archive.py first",
                  file=sys.stderr)
            return 2
        for n in sizes:
            pts = make_points(os.path.join(a.out, f"points_{os.path.basename(source)}_{n}"
                                           ".parquet"), source, n)
            if a.floor:
                code = ("import json, sys; from benchmarks.bench_batch import read_floor; "
                        "print(json.dumps(read_floor(*sys.argv[1:3])))")
                path = os.pathsep.join(x for x in (ROOT, os.environ.get("PYTHONPATH")) if x)
                r = json.loads(subprocess.run(
                    [sys.executable, "-c", code, source, pts], capture_output=True, text=True,
                    check=True, timeout=3600, env={**os.environ, "PYTHONPATH": path}
                ).stdout.strip().splitlines()[-1])
                r["store"] = label
                results.append(r)
                print(f"{label:36s} {n:>9d} pts  read-only floor {r['floor_s']:7.1f} s (cpu "
                      f"{r['floor_cpu_s']:6.1f} s), {r['tiles']} tiles", flush=True)
            for workers in engines:
                r = run(source, pts, os.path.join(a.out, "result.parquet"), a.method, workers)
                r["store"] = label
                if workers is None:
                    r["estimate_N_workers"] = estimate(r)
                results.append(r)
                print(f"{label:36s} {n:>9d} pts  {'1 process' if not workers else '2 workers':9s}"
                      f" {r['batch_s']:7.1f} s (cpu {r['batch_cpu_s']:6.1f} s) "
                      f"{r['points_per_s']:10.3g} pts/s  tasks "
                      f"{r['tasks']:5d}  read {r['read_s']:6.1f} s  precompute "
                      f"{r['precompute_s']:6.1f} s  evaluate {r['evaluate_s']:5.1f} s  reasons "
                      f"{r['reasons_s']:5.1f} s  peak "
                      f"{r['driver_peak_rss_mb']:.0f} MB"
                      + (f" (workers {', '.join(f'{m:.0f}' for m in r['worker_peak_rss_mb'])}"
                         " MB)" if workers else ""), flush=True)
    print("ESTIMATE (not measured): wall time on N workers from the one-process task breakdown")
    for r in results:
        if "estimate_N_workers" in r:
            est = ", ".join(f"N={k}: {v['batch_s']:.1f} s" for k, v in
                            r["estimate_N_workers"].items())
            print(f"  {r['store']:36s} {r['points']:>9d} pts  {est}")
    if a.json:
        print(json.dumps(results, indent=2))
    with open(os.path.join(a.out, "bench_batch.json"), "w") as fh:
        json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
