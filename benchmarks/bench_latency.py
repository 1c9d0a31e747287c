"""Reads that hide latency (issue 23, part 2): a cold tile of a store in the CMEMS geoChunked
layout (Zarr v2, float32, chunks time 3 x elevation 2 x lat 32 x lon 64, 50 levels: the layout
of ``make bench-big``'s geo.zarr, SYNTHETIC data from scripts/make_big_archive.py) over a
loopback file server that answers every request a fixed delay late (0, 50, 100 ms), at several
request concurrencies: its time against its request count and the delay, and the goal's bound
``3 x (requests / concurrency) x delay + its decode time`` (the decode time: the same tile at
delay 0). Concurrency 10 with the arrays read one after the other is what reading did before
(zarr's default per ``array[...]``, ``uo`` then ``vo``); 1 is every request in turn.

The server runs in a process of its own (127.0.0.1, an ephemeral port; started and stopped
here, once per delay). The store is written once into OUT_DIR (4 x 4 chunks across, 3 days).

usage: python -m benchmarks.bench_latency OUT_DIR [--delays 0,50,100] [--concurrency 1,10,32,64]
       [--tiles 3] [--method spline] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from contextlib import contextmanager
from collections.abc import Iterator

import numpy as np

from benchmarks.common import SCRIPTS

ROWS, COLS = 128, 256  # 4 x 4 chunks across

DELAY_SERVE = r"""
import functools, http.server, sys, time
DELAY = float(sys.argv[2]) / 1000.0
class Delaying(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass
    def do_GET(self):
        time.sleep(DELAY)
        super().do_GET()
class Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 128
    def handle_error(self, request, client_address):
        pass
server = Server(("127.0.0.1", 0), functools.partial(Delaying, directory=sys.argv[1]))
print(server.server_address[1], flush=True)
server.serve_forever()
"""


@contextmanager
def delaying_server(directory: str, delay_ms: float) -> Iterator[str]:
    """A file server in a process of its own answering every GET ``delay_ms`` late; yields its
    base URL and stops it at the end."""
    proc = subprocess.Popen([sys.executable, "-c", DELAY_SERVE, directory, str(delay_ms)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        yield f"http://127.0.0.1:{int(proc.stdout.readline())}"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def write_store(path: str) -> str:
    """The geoChunked store (SYNTHETIC), written once: ROWS x COLS columns of the bench-big
    field from 5 N, 125 W (the route's start), 50 levels, 3 days."""
    if os.path.exists(os.path.join(path, ".zmetadata")):
        return path
    import zarr
    sys.path.insert(0, SCRIPTS)
    import make_big_archive as big
    j0 = int(np.searchsorted(big.LAT, 5.0)) - ROWS // 2
    i0 = int(np.searchsorted(big.LON, -125.0))
    lat, lon = big.LAT[j0:j0 + ROWS], big.LON[i0:i0 + COLS]
    g = zarr.open_group(path, mode="w", zarr_format=2)
    g.attrs.update({"title": "SYNTHETIC currents in the CMEMS geoChunked layout",
                    "synthetic": "true"})
    hours = 650_000.0 + 24.0 * np.arange(3)
    for name, values, attrs in (
            ("time", hours, {"units": "hours since 1950-01-01", "calendar": "gregorian"}),
            ("elevation", -big.DEPTH[::-1], {"units": "m", "positive": "up"}),
            ("latitude", lat, {"units": "degrees_north"}),
            ("longitude", lon, {"units": "degrees_east"})):
        a = g.create_array(name, shape=values.shape, dtype="f8", chunks=values.shape,
                           attributes={**attrs, "_ARRAY_DIMENSIONS": [name]})
        a[:] = values
    for k, (name, std) in enumerate((("uo", "eastward_sea_water_velocity"),
                                     ("vo", "northward_sea_water_velocity"))):
        arr = g.create_array(name, shape=(3, big.NZ, ROWS, COLS), dtype="f4",
                             chunks=(3, 2, 32, 64), fill_value=big.FILL, attributes={
                                 "_ARRAY_DIMENSIONS": ["time", "elevation", "latitude",
                                                       "longitude"],
                                 "standard_name": std, "units": "m s-1"})
        block = np.stack([big.field(d, lat, lon, big.DEPTH)[k] for d in range(3)])[:, ::-1]
        arr[:] = np.where(np.isfinite(block), block, big.FILL)
    zarr.consolidate_metadata(path)
    return path


def cold_tiles(url: str, concurrency: int, tiles: int, method: str,
               serial_arrays: bool = False) -> dict:
    """Cold tiles (a fresh store and budget each) of the store at ``url``: the median time,
    read and precompute apart, and the requests a tile made."""
    from ocean_current_core import MemoryBudget
    from ocean_current_core.archive import fetch
    from ocean_current_core.archive.arco import ArcoArchive
    from ocean_current_core.tiles import TileSet

    total, read, requests = [], [], []
    for k in range(tiles):
        arc = ArcoArchive(url, budget=MemoryBudget(2 ** 28), concurrency=concurrency)
        if serial_arrays:  # as before: one array after the other
            arc._read_regions = lambda reads, budget, key: [  # noqa: SLF001
                fetch.read_regions([r], budget, key)[0] for r in reads]
        t = arc.times()[0]
        ts = TileSet(arc, t, arc.tile, arc.budget)
        store = arc._group.store  # noqa: SLF001 - the benchmark counts its requests
        before = store.requests
        t0 = time.perf_counter()
        ts.interpolator(t, arc.change_token(t), method, 1 + k % 2, 1 + k // 2 % 2)
        total.append(time.perf_counter() - t0)
        read.append(ts.timings["read_s"])
        requests.append(store.requests - before)
    return {"tile_s": statistics.median(total), "read_s": statistics.median(read),
            "precompute_s": statistics.median(total) - statistics.median(read),
            "requests": int(statistics.median(requests))}


def run(out: str, delays: list[float], concurrencies: list[int], tiles: int,
        method: str) -> dict:
    """Every (delay, concurrency), plus 'before' (10, the arrays one after the other)."""
    store = write_store(os.path.join(out, "geo_small.zarr"))
    rows = []
    for delay in delays:
        with delaying_server(os.path.dirname(store), delay) as base:
            url = f"{base}/{os.path.basename(store)}"
            cases = [("before (10, uo then vo)", 10, True)] + \
                [(f"{c}", c, False) for c in concurrencies]
            for label, c, serial in cases:
                r = cold_tiles(url, c, tiles, method, serial)
                r.update(delay_ms=delay, concurrency=label)
                rows.append(r)
                print(f"  delay {delay:g} ms, concurrency {label}: {r['tile_s']:.3f} s",
                      file=sys.stderr, flush=True)
    decode = {r["concurrency"]: r["read_s"] for r in rows if r["delay_ms"] == 0}
    for r in rows:
        # 'before': 10, the bound of each array's read (two reads in turn)
        c = 10 if r["concurrency"].startswith("before") else int(r["concurrency"])
        rounds = r["requests"] / c
        r["goal_read_s"] = 3 * rounds * r["delay_ms"] / 1e3 + decode.get(r["concurrency"], 0.0)
        r["ideal_read_s"] = rounds * r["delay_ms"] / 1e3
    return {"store": store, "method": method, "tiles": tiles, "rows": rows}


def _count(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be at least 1")
    return n


def _counts(text: str) -> list[int]:
    return [_count(x) for x in text.split(",")]


def _delays(text: str) -> list[float]:
    out = [float(x) for x in text.split(",")]
    if any(not 0 <= d <= 10_000 for d in out):
        raise argparse.ArgumentTypeError(f"{text}: delays are 0..10000 ms")
    return out


def main() -> int:
    p = argparse.ArgumentParser(prog="bench-latency", description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("--delays", type=_delays, default=[0.0, 50.0, 100.0])
    p.add_argument("--concurrency", type=_counts, default=[1, 10, 32, 64])
    p.add_argument("--tiles", type=_count, default=3)
    p.add_argument("--method", default="spline")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    res = run(a.out, a.delays, a.concurrency, a.tiles, a.method)
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"cold tile, geoChunked over loopback HTTP, {a.method}, median of {a.tiles}:")
    print(f"{'delay':>6s} {'concurrency':>24s} {'requests':>8s} {'read s':>8s} "
          f"{'goal s':>8s} {'(r/c)xd':>8s} {'precompute':>10s} {'tile s':>8s}")
    for r in res["rows"]:
        print(f"{r['delay_ms']:5.0f}ms {r['concurrency']:>24s} {r['requests']:8d} "
              f"{r['read_s']:8.3f} {r['goal_read_s']:8.3f} {r['ideal_read_s']:8.3f} "
              f"{r['precompute_s']:10.3f} {r['tile_s']:8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
