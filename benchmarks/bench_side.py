"""``make bench-big`` (side by side, issue 23 part 4): on the SYNTHETIC global 1/12 degree
archive in the project's layout (scripts/make_big_archive.py), uniformly random points, in one
run and one table:

* **ours**: ``ocean-current batch``'s code (``benchmarks.bench_batch.run``: Parquet in and out,
  one process, a fresh one per run) for each method and size;
* **the floor**: a read-only pass, in a fresh process too, that reads and decodes with zarr
  exactly the chunks of u and v the same points' batch reads (the tiles its plan holds, with
  their halo: one row north, one column east, so a tile's region crosses up to 4 chunks), each
  chunk once, and interpolates nothing; timed on its second pass, with the chunks in the page
  cache as the batch runs after it find them; and the same chunks again through the library's
  own decoder of a local chunk (``archive.chunks``, which the batch uses), the decode alone;
* **xarray**: ``xarray.open_zarr`` on the same store (dask-backed, its chunks the store's) and
  ``Dataset.interp(..., method="linear")`` with vectorised points (scripts/xarray_interp.py, run
  by the python of a scratch venv that has xarray: ``--xarray-python``), at sizes growing from
  10^2 by tens until one does not finish within ``--xarray-bound-s`` (its process is then
  killed and the row says so); ours (trilinear) and the floor are run at those sizes too, and
  xarray's answers are compared with ours at a sample of points;
* **command start**: ``benchmarks.bench_start``'s measurement (``--version``, ``--help``, a
  point on SQLite and on an archive, against ``python -c "import numpy"``), in the same run.

The project's own layout is Zarr v3 and ``scripts/make_big_archive.py`` writes its arrays
without ``dimension_names`` (the library's ingest writes them), which xarray needs; for such a
store, xarray opens an overlay (:func:`xarray_overlay`): a temporary directory of the store's
metadata with the dimension names added (u, v: slot, depth, lat, lon; lon, lat, depth: their
own), whose chunk folders are symbolic links to the store's: the same chunks on disk, nothing
copied or written beside the archive.

usage: python -m benchmarks.bench_side ARCHIVE [--work DIR] [--sizes 1000000,10000000]
       [--methods nearest,trilinear,newton,spline,pchip] [--big-methods trilinear,spline]
       [--xarray-python PY] [--xarray-bound-s 300] [--start-repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Iterable

import numpy as np

from ocean_current_core.apps.timing import machine
from ocean_current_core.batch import Points, plan, read_points, run_batch
from ocean_current_core.interpolation import Method
from ocean_current_core.snapshot import Region
from ocean_current_core.sources import open_source
from ocean_current_core.tiles import SEAM, TileSet

from benchmarks import bench_batch, bench_start
from benchmarks.common import ROOT, SCRIPTS, count, run_main

PROG = "bench-side"
METHODS = ("nearest", "trilinear", "newton", "spline", "pchip")
DIMENSIONS = {"u": ["slot", "depth", "lat", "lon"], "v": ["slot", "depth", "lat", "lon"],
              "lon": ["lon"], "lat": ["lat"], "depth": ["depth"]}


# ---------------------------------------------------------------------------------- the floor
def _open_group(path: str) -> object:
    import zarr
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zarr's note on consolidated metadata in Zarr v3
        return zarr.open_group(path, mode="r")


def region_chunks(region: Region, chunk: tuple[int, int]) -> set[tuple[int, int]]:
    """The (chunk row, chunk column) of every chunk the columns of ``region`` lie in."""
    cy, cx = chunk
    return {(cj, ci) for cj in range(region.j0 // cy, (region.j1 - 1) // cy + 1)
            for ci in range(region.i0 // cx, (region.i1 - 1) // cx + 1)}


def tile_regions(tiles: TileSet, tj: int, ti: int) -> list[Region]:
    """The regions the batch reads for tile (tj, ti): the tile with its halo, or for the seam
    cell of a global grid its last and its first column (``TileSet.read``)."""
    if ti == SEAM:
        rows = tiles.region(tj, 0)
        return [Region(rows.j0, rows.j1, tiles.nx - 1, tiles.nx), Region(rows.j0, rows.j1, 0, 1)]
    return [tiles.region(tj, ti)]


def planned_chunks(archive: str, points: Points) -> dict:
    """What the batch of ``points`` on ``archive`` reads, from its plan (no data read): per
    snapshot, its slot and the distinct chunks (chunk row, chunk column) of u and v its tasks'
    regions lie in; the tiles; and how many chunks of one variable the regions cross, counted
    region by region (``chunk_reads``: what the batch would decode if a chunk that regions
    share were not decoded once for all of them)."""
    group = _open_group(archive)
    chunk = tuple(int(c) for c in group["u"].chunks[2:4])
    slots = {t: int(s) for t, s in group.attrs["snapshots"].items()}
    out: dict = {"snapshots": {}, "tiles": 0, "chunk_reads": 0}
    with open_source(archive) as src:
        tasks, _ = plan(src, points, Method.TRILINEAR)
        per_time: dict[str, set[tuple[int, int]]] = {}
        for task in tasks:
            assert task.tile is not None, f"{archive}: not served by tiles"
            per_time.setdefault(task.time, set()).add(task.tile)
        for t, tile_set in per_time.items():
            tiles = TileSet(src, t, src.tile)
            found: set[tuple[int, int]] = set()
            for tj, ti in tile_set:
                for region in tile_regions(tiles, tj, ti):
                    cs = region_chunks(region, chunk)
                    out["chunk_reads"] += len(cs)
                    found |= cs
            out["tiles"] += len(tile_set)
            out["snapshots"][t] = {"slot": slots[t], "chunks": sorted(found)}
    out["chunk"] = list(chunk)
    return out


def read_chunks(archive: str, chunks: dict, direct: bool = False) -> dict:
    """Read and decode, with zarr, every chunk of u and v that :func:`planned_chunks` names,
    each once (one selection a chunk, float32 as stored; nothing interpolated); ``direct``:
    with the library's own decoder of a local chunk instead (``archive.chunks``: the file read
    and decompressed by numcodecs, in this thread; what the batch uses), zarr reading only
    what it leaves (a chunk never written). Seconds and bytes decoded."""
    from ocean_current_core.archive.chunks import chunk_files
    group = _open_group(archive)
    cy, cx = chunks["chunk"]
    arrays = [group[name] for name in ("u", "v")]
    files = [chunk_files(a) if direct else None for a in arrays]
    n = nbytes = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for snap in chunks["snapshots"].values():
        slot = snap["slot"]
        for cj, ci in snap["chunks"]:
            for a, f in zip(arrays, files):
                sel = (slot, slice(None), slice(cj * cy, min((cj + 1) * cy, a.shape[2])),
                       slice(ci * cx, min((ci + 1) * cx, a.shape[3])))
                block = f.decode(sel) if f is not None else None
                if block is None:
                    block = a[sel]
                nbytes += block.nbytes
                n += 1
    return {"floor_s": time.perf_counter() - t0, "floor_cpu_s": time.process_time() - c0,
            "chunks_decoded": n, "bytes_decoded": nbytes}


def floor_one(archive: str, points_path: str) -> dict:
    """The floor in this process (called in a fresh one by :func:`floor`): the plan's chunks
    (not timed), then their read and decode, twice (the second timed: ``floor_s``; the first,
    which may read from disk, as ``floor_cold_s``)."""
    pts = read_points(points_path)
    chunks = planned_chunks(archive, pts)
    # Timed the second time: the first pass brings the chunks into the page cache, where the
    # batch run after it finds them (a first pass read from disk took up to 1.5x as long).
    cold = read_chunks(archive, chunks)
    r = read_chunks(archive, chunks)
    r["floor_cold_s"] = cold["floor_s"]
    # The same chunks through the library's own decoder (the batch's): the decode alone.
    d = read_chunks(archive, chunks, direct=True)
    r["decode_floor_s"], r["decode_floor_cpu_s"] = d["floor_s"], d["floor_cpu_s"]
    return {"points": pts.size, "tiles": chunks["tiles"],
            "distinct_chunks": sum(len(s["chunks"]) for s in chunks["snapshots"].values()),
            "region_chunk_crossings_per_variable": chunks["chunk_reads"], **r}


def floor(archive: str, points_path: str) -> dict:
    """:func:`floor_one` in a fresh process, as the batch runs are."""
    code = ("import json, sys; from benchmarks.bench_side import floor_one; "
            "print(json.dumps(floor_one(sys.argv[1], sys.argv[2])))")
    return _fresh(code, [archive, points_path])


def _fresh(code: str, args: list[str]) -> dict:
    path = os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p)
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                       timeout=3600, env={**os.environ, "PYTHONPATH": path})
    if r.returncode:
        raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else
                           f"exit {r.returncode}")
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


# --------------------------------------------------------------------------------- xarray
def xarray_overlay(archive: str, where: str) -> str:
    """A store xarray can open on the chunks of ``archive`` (see the module docstring): the
    archive itself when its arrays carry ``dimension_names``; otherwise a copy of its metadata
    under ``where`` with them added, the chunk folders (``c``) linked to the archive's."""
    with open(os.path.join(archive, "u", "zarr.json")) as fh:
        if json.load(fh).get("dimension_names"):
            return archive
    out = os.path.join(where, os.path.basename(archive.rstrip("/")))
    os.makedirs(out)
    with open(os.path.join(archive, "zarr.json")) as fh:
        root = json.load(fh)
    consolidated = (root.get("consolidated_metadata") or {}).get("metadata", {})
    for name, dims in DIMENSIONS.items():
        if name in consolidated:
            consolidated[name]["dimension_names"] = dims
    with open(os.path.join(out, "zarr.json"), "w") as fh:
        json.dump(root, fh)
    for name in sorted(os.listdir(archive)):
        src = os.path.join(archive, name)
        meta = os.path.join(src, "zarr.json")
        if not os.path.isfile(meta):
            continue
        with open(meta) as fh:
            doc = json.load(fh)
        if name in DIMENSIONS:
            doc["dimension_names"] = DIMENSIONS[name]
        os.makedirs(os.path.join(out, name))
        with open(os.path.join(out, name, "zarr.json"), "w") as fh:
            json.dump(doc, fh)
        if os.path.isdir(os.path.join(src, "c")):
            os.symlink(os.path.abspath(os.path.join(src, "c")), os.path.join(out, name, "c"))
    return out


def _limit_memory(gb: float) -> None:
    limit = int(gb * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def xarray_run(python: str, store: str, points: Points, slot: int, out: str, bound_s: float,
               memory_gb: float) -> dict:
    """scripts/xarray_interp.py on ``points`` in a process of its own, killed after
    ``bound_s`` seconds (then ``{"finished": False}``, with why)."""
    pts_file = out + ".points.npy"
    np.save(pts_file, np.stack([points.lat, points.lon, points.depth]))
    argv = [python, os.path.join(SCRIPTS, "xarray_interp.py"), store, pts_file, out,
            "--isel", f"slot={slot}"]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=bound_s,
                           preexec_fn=lambda: _limit_memory(memory_gb))
    except subprocess.TimeoutExpired:
        return {"points": points.size, "finished": False,
                "why": f"did not finish in {bound_s:g} s (killed)"}
    finally:
        os.remove(pts_file)
    wall = time.perf_counter() - t0
    if r.returncode:
        last = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"
        if "MemoryError" in r.stderr or "Unable to allocate" in r.stderr:
            last = f"ran out of its {memory_gb:g} GB address-space limit ({last})"
        return {"points": points.size, "finished": False, "why": last, "wall_s": wall}
    res = dict(json.loads(r.stdout.strip().splitlines()[-1]))
    res.update(finished=True, wall_s=wall)
    return res


def agreement(ours_u: np.ndarray, ours_v: np.ndarray, theirs: np.ndarray) -> dict:
    """Where both have an answer, the largest difference of u and v (m/s); and how many
    points only one of them answers."""
    a = np.isfinite(ours_u) & np.isfinite(ours_v)
    b = np.isfinite(theirs[0]) & np.isfinite(theirs[1])
    both = a & b
    diff = max(float(np.max(np.abs(ours_u[both] - theirs[0][both]), initial=0.0)),
               float(np.max(np.abs(ours_v[both] - theirs[1][both]), initial=0.0)))
    return {"sample": int(a.size), "both_valid": int(both.sum()), "only_ours": int((a & ~b).sum()),
            "only_xarray": int((b & ~a).sum()), "max_abs_diff_m_s": diff}


def compare(archive: str, points: Points, theirs: np.ndarray, sample: int,
            seed: int = 1) -> dict:
    """Our trilinear batch (in this process) at ``sample`` of ``points``, against xarray's
    answers there."""
    rng = np.random.default_rng(seed)
    k = np.sort(rng.choice(points.size, min(sample, points.size), replace=False))
    sub = Points(None, points.lat[k], points.lon[k], points.depth[k], None, False)
    with open_source(archive) as src:
        res = run_batch(src, sub, Method.TRILINEAR)
        axes = src.grid(src.times()[0])
    g = agreement(res.u, res.v, theirs[:, k])
    # Where only ours answers, why: above the first level (ours holds the first level's value
    # up to the surface), in the seam cell between the last longitude and the first (ours
    # joins them on a global grid), xarray answering neither (NaN outside its axes); or else a
    # cell with an invalid corner at the coast or the seabed, where ours renormalises the
    # bilinear weights over the valid corners and scipy's interpn, under xarray, gives NaN
    # (checked corner by corner on a small archive: all of them).
    only = np.isfinite(res.u) & ~np.isfinite(theirs[0, k])
    g["only_ours_above_first_level"] = int((only & (sub.depth < axes.depth[0])).sum())
    g["only_ours_in_seam_cell"] = int((only & (sub.lon > axes.lon[-1])).sum())
    return g


# ------------------------------------------------------------------------------- the run
def _sizes(text: str) -> list[int]:
    return [count(x) for x in text.split(",") if x]


def _methods(text: str) -> list[str]:
    names = [m for m in text.split(",") if m]
    bad = [m for m in names if m not in METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown method {bad[0]!r}: one of "
                                         f"{', '.join(METHODS)}")
    return names


def xarray_sizes(largest: int) -> Iterable[int]:
    """10^2, 10^3, ... up to ``largest``."""
    n = 100
    while n <= largest:
        yield n
        n *= 10


def _fmt(s: float | None) -> str:
    return "-" if s is None else f"{s:.1f} s"


def table(doc: dict) -> list[str]:
    """The side-by-side table (text) of a run's results."""
    rows = ["global archive (own layout), uniformly random points; ours = the batch in one "
            "process; floor = reading and decoding the chunks it reads, once each, with "
            "zarr; decode = the same chunks through the library's own decoder (one thread)",
            f"{'points':>9} {'method':9} {'ours':>9} {'pts/s':>9} {'read':>7} {'precomp':>8} "
            f"{'eval':>7} {'floor':>8} {'ours/floor':>10} {'decode':>8} {'ours/decode':>11} "
            f"{'xarray interp':>22} {'xarray/ours':>11}"]
    floors = {f["points"]: f for f in doc["floor"]}
    xr = {x["points"]: x for x in doc["xarray"]}
    for b in doc["batch"]:
        f = floors.get(b["points"])
        x = xr.get(b["points"]) if b["method"] == "trilinear" else None
        xs = "" if x is None else (f"{x['interp_s'] + x['open_s']:.1f} s" if x["finished"]
                                   else x["why"].split(" (")[0])
        ratio = "" if not (x and x["finished"]) else \
            f"{(x['interp_s'] + x['open_s']) / b['batch_s']:.1f}x"
        rows.append(f"{b['points']:>9d} {b['method']:9} {b['batch_s']:7.1f} s "
                    f"{b['points_per_s']:9.3g} {b['read_s']:5.1f} s {b['precompute_s']:6.1f} s "
                    f"{b['evaluate_s']:5.1f} s {_fmt(f and f['floor_s']):>8} "
                    f"{(b['batch_s'] / f['floor_s']) if f else float('nan'):9.2f}x "
                    f"{_fmt(f and f.get('decode_floor_s')):>8} "
                    f"{(b['batch_s'] / f['decode_floor_s']) if f else float('nan'):10.2f}x "
                    f"{xs:>22} {ratio:>11}")
    for n, f in sorted(floors.items()):
        rows.append(f"floor at {n}: {f['tiles']} tiles, {f['distinct_chunks']} chunks of each "
                    f"of u and v read once ({f['bytes_decoded'] / 1e9:.2f} GB decoded), as "
                    "the batch reads them; its tiles' regions (with their halo) cross "
                    f"{f['region_chunk_crossings_per_variable']} a variable")
    for x in doc["xarray"]:
        if x.get("agreement"):
            g = x["agreement"]
            rows.append(f"xarray at {x['points']}: ours and xarray at {g['sample']} points: "
                        f"{g['both_valid']} valid in both, max |diff| "
                        f"{g['max_abs_diff_m_s']:.3g} m/s; only ours {g['only_ours']} "
                        f"({g['only_ours_above_first_level']} above the first level, "
                        f"{g['only_ours_in_seam_cell']} in the seam cell, the rest at an "
                        "invalid corner), only xarray "
                        f"{g['only_xarray']}")
    if doc.get("start"):
        rows.append(f"command start, median of {doc['start']['repeats']} runs each, "
                    "interleaved")
        for name, m in doc["start"]["commands"].items():
            rows.append(f"  {name:<22} {m['median_s']:6.3f} s  {m['x_numpy']:5.2f} x import "
                        "numpy")
    load = " / ".join(f"{x:.1f}" for x in doc["load_before"])
    after = " / ".join(f"{x:.1f}" for x in doc.get("load_after") or ())
    rows.append(f"load average (1 / 5 / 15 min) {load} before, {after} after")
    return rows


def main(argv: list[str] | None = None) -> int:
    """The run (see the module docstring); the results also go to WORK/bench_side.json, after
    each step."""
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("archive", help="the bench-big directory holding own.zarr, or the archive")
    p.add_argument("--work", help="where points and results go (default: the archive's "
                   "directory)")
    p.add_argument("--sizes", type=_sizes, default=[1_000_000, 10_000_000],
                   help="point counts of the batch (default: 1000000,10000000)")
    p.add_argument("--methods", type=_methods, default=list(METHODS),
                   help="methods at the smallest size (default: all five)")
    p.add_argument("--big-methods", type=_methods, default=["trilinear", "spline"],
                   help="methods at the other sizes (default: trilinear,spline)")
    p.add_argument("--xarray-python", help="python of a venv with xarray and dask (default: "
                   "none, xarray not run)")
    p.add_argument("--xarray-bound-s", type=float, default=300.0,
                   help="seconds an xarray run may take before it is killed (default: 300)")
    p.add_argument("--xarray-memory-gb", type=float, default=12.0,
                   help="address space an xarray run may take (default: 12 GB)")
    p.add_argument("--compare-sample", type=count, default=200,
                   help="points where xarray's answers are checked against ours (default: 200)")
    p.add_argument("--start-repeats", type=int, default=5,
                   help="timed runs of each command's start, 0 for none (default: 5)")
    p.add_argument("--json", action="store_true", help="print JSON (default: the table)")
    a = p.parse_args(argv)
    archive = a.archive if os.path.exists(os.path.join(a.archive, "u")) else \
        os.path.join(a.archive, "own.zarr")
    if not os.path.isdir(os.path.join(archive, "u")):
        raise SystemExit(f"{PROG}: {archive}: no archive there: run "
                         "scripts/make_big_archive.py first")
    work = a.work or os.path.dirname(os.path.abspath(archive))
    os.makedirs(work, exist_ok=True)
    sizes, methods, big = a.sizes, a.methods, a.big_methods
    doc: dict = {"machine": machine(), "archive": archive, "load_before": os.getloadavg(),
                 "batch": [], "floor": [], "xarray": [], "start": None}
    out_json = os.path.join(work, "bench_side.json")

    def save() -> None:
        with open(out_json, "w") as fh:
            json.dump(doc, fh, indent=1)

    def say(text: str) -> None:
        print(f"{PROG}: {text}", file=sys.stderr, flush=True)

    def points(n: int) -> str:
        return bench_batch.make_points(os.path.join(work, f"points_own_{n}.parquet"), archive, n)

    def ours(n: int, method: str) -> None:
        b = bench_batch.run(archive, points(n), os.path.join(work, "result.parquet"), method,
                            None)
        doc["batch"].append(b)
        say(f"ours {method} {n}: {b['batch_s']:.1f} s")
        save()

    def the_floor(n: int) -> None:
        f = floor(archive, points(n))
        doc["floor"].append(f)
        say(f"floor {n}: {f['floor_s']:.1f} s (first pass {f['floor_cold_s']:.1f} s; the "
            f"library's decoder {f['decode_floor_s']:.1f} s), {f['distinct_chunks']} chunks")
        save()

    if a.start_repeats > 0:
        with tempfile.TemporaryDirectory(prefix="ocean-current-start-") as tmp:
            doc["start"] = bench_start.run(os.path.join(ROOT, "data",
                                                        "default_cora_synthetic.db"),
                                           a.start_repeats, tmp)
        say("command start measured")
        save()
    def batch_at(k: int, n: int) -> None:
        the_floor(n)
        for method in methods if k == 0 else big:
            ours(n, method)

    # The smallest size first (every method), then xarray, then the larger sizes: a run cut
    # short keeps what matters most (each step is saved as it ends).
    batch_at(0, sizes[0])
    if a.xarray_python:
        with tempfile.TemporaryDirectory(prefix="bench-side-xarray-", dir=work) as tmp:
            store = xarray_overlay(archive, tmp)
            group = _open_group(archive)
            first = sorted(group.attrs["snapshots"])[0]
            slot = int(group.attrs["snapshots"][first])
            for n in xarray_sizes(max(sizes)):
                pts = read_points(points(n))
                say(f"xarray {n} (bound {a.xarray_bound_s:g} s)")
                x = xarray_run(a.xarray_python, store, pts, slot, os.path.join(tmp, "x.npy"),
                               a.xarray_bound_s, a.xarray_memory_gb)
                if x["finished"]:
                    x["agreement"] = compare(archive, pts, np.load(os.path.join(tmp, "x.npy")),
                                             a.compare_sample)
                doc["xarray"].append(x)
                say(f"xarray {n}: " + (f"{x['total_s']:.1f} s" if x["finished"] else x["why"]))
                save()
                if n not in sizes:
                    the_floor(n)
                    ours(n, "trilinear")
                if not x["finished"]:
                    break
    for k, n in enumerate(sizes[1:], 1):
        batch_at(k, n)
    doc["batch"].sort(key=lambda b: (b["points"], METHODS.index(b["method"])))
    doc["load_after"] = os.getloadavg()
    save()
    if a.json:
        print(json.dumps(doc, indent=1))
    else:
        print("\n".join(table(doc)))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main))
