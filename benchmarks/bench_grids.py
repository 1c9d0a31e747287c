"""``make bench-grids``: the cost of model grids (curvilinear, s-levels) against regular ones,
and against OpenDrift's ROMS reader.

One protocol for every grid (:func:`bench_snapshot`), through ``CurrentField.velocity`` (the
node's and the library's path), the snapshot in memory, u and v both computed:

* precompute: building the method's table (per-column fits) for the whole snapshot;
* one point, a vehicle: 2000 consecutive points along a track that moves about 50 m per call
  (the curvilinear search starts from the last cell), median and p99 in microseconds;
* one point, random: 200 points anywhere in the water (the curvilinear search starts from
  its first-guess table each time), median;
* batch: 10 000 and 1 000 000 random water points per call (median of 25 and of 3),
  points/s;
* like for like: the synthetic regular and curvilinear grids' batches, their calls alternating
  (61 calls of 10 000 points and 5 of 1 000 000 each), the ratio of the medians.

Grids: the embedded default dataset (regular, 101 x 123 x 35 z-levels: the README's other
figures), a synthetic regular 500 x 500 x 35 z-level grid and a synthetic 500 x 500 x 35
curvilinear s-level grid (rotated 30 degrees, Vtransform 2 depths over a sloping seabed, some
land), both made in memory here and never written; the real Nordic-4km ROMS file (21 x 31 x 35)
when ../shared/data has it. OpenDrift's own figures come from ``scripts/opendrift_bench.py``
run by the python of a scratch venv (``--opendrift-python``), on the same Nordic file, with
its protocol (one point per call; 10 000 points per call).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from ocean_current_core.apps.timing import machine
from ocean_current_core.default_data import ensure_default_database
from ocean_current_core.field import current_field
from ocean_current_core.interpolation import Interpolator
from ocean_current_core.snapshot import Snapshot
from ocean_current_core.source import GridAxes
from ocean_current_core.store import CurrentDatabase

from benchmarks.common import SCRIPTS

METHODS_TIMED = ("trilinear", "spline")


class _InMemory:
    """A one-snapshot source held in memory (the synthetic grids are never written)."""

    def __init__(self, snap: Snapshot) -> None:
        self.snap = snap
        self.name = f"memory:{id(snap)}"

    def times(self) -> list[str]:
        return [self.snap.time]

    def resolve_time(self, time: str | None) -> str:
        return self.snap.time

    def bracket(self, instant: str):  # pragma: no cover - one snapshot, never bracketed
        raise NotImplementedError

    def change_token(self, time: str) -> int:
        return 0

    def snapshot(self, time: str | None = None) -> Snapshot:
        return self.snap

    def read_region(self, time: str, region):
        return self.snap.cut(region)

    def grid(self, time: str):
        return GridAxes(self.snap.lon, self.snap.lat, self.snap.depth)


def synthetic(n: int = 500, nz: int = 35, curvilinear: bool = True, seed: int = 0) -> Snapshot:
    """A 500 x 500 x 35 field: curvilinear (rotated 30 degrees, ~2 km cells) on s-levels, or
    regular (1/50 degree) on z-levels; smooth currents, land in one corner, seabed sloping."""
    rng = np.random.default_rng(seed)
    jj, ii = np.mgrid[0:n, 0:n].astype(float)
    h = 20.0 + 2980.0 * (ii + jj) / (2 * (n - 1))  # 20 .. 3000 m
    land = (ii < n * 0.15) & (jj > n * 0.8)
    if curvilinear:
        a = math.radians(30.0)
        x = (ii * math.cos(a) - jj * math.sin(a)) * 2.0  # km
        y = (ii * math.sin(a) + jj * math.cos(a)) * 2.0
        lat = 60.0 + y / 111.2
        lon = 5.0 + x / (111.2 * np.cos(np.radians(lat)))
        s = (np.arange(1, nz + 1) - nz - 0.5) / nz
        cs = -((np.cosh(4 * s) - 1) / (np.cosh(4.0) - 1))  # stretching curve, -1 .. 0
        hc, zeta = 30.0, 0.3 * np.sin(ii / 50.0)
        z = zeta + (zeta + h) * (hc * s[:, None, None] + h * cs[:, None, None]) / (hc + h)
        depth = np.ascontiguousarray((zeta - z)[::-1])
    else:
        lon = 5.0 + np.arange(n) / 50.0
        lat = 60.0 + np.arange(n) / 50.0
        depth = np.array([0.5 * k ** 2.2 + k for k in range(nz)])
    zz = depth if depth.ndim == 3 else depth[:, None, None] * np.ones((1, n, n))
    u = 0.5 * np.sin(ii / 40.0 + jj / 70.0)[None] * np.exp(-zz / 600.0) + \
        0.02 * rng.standard_normal((nz, n, n))
    v = 0.4 * np.cos(ii / 55.0 - jj / 35.0)[None] * np.exp(-zz / 900.0)
    u[:, land] = np.nan
    v[:, land] = np.nan
    if depth.ndim == 1:
        below = depth[:, None, None] > h[None]
        u[below] = np.nan
        v[below] = np.nan
    return Snapshot("2020-01-01T00:00:00Z", lon, lat, depth, u, v, source="synthetic")


def water_points(field, snap: Snapshot, n: int, seed: int, max_depth: float = 50.0):
    """Random points where the trilinear method has a value, depths 0..max_depth m."""
    rng = np.random.default_rng(seed)
    if snap.curvilinear:
        box = (snap.lat.min(), snap.lat.max(), snap.lon.min(), snap.lon.max())
    else:
        box = (snap.lat[0], snap.lat[-1], snap.lon[0], snap.lon[-1])
    got: list[tuple[np.ndarray, ...]] = []
    count = 0
    while count < n:
        la, lo = rng.uniform(box[0], box[1], 4 * n), rng.uniform(box[2], box[3], 4 * n)
        z = rng.uniform(0.0, max_depth, 4 * n)
        ok = np.isfinite(field.velocity(la, lo, z, "trilinear")[0])
        got.append((la[ok], lo[ok], z[ok]))
        count += int(ok.sum())
    la, lo, z = (np.concatenate([g[k] for g in got])[:n] for k in range(3))
    return la, lo, z


def track(field, snap: Snapshot, n: int, seed: int):
    """A vehicle's consecutive positions: ~50 m per call, turning slowly, kept in the water."""
    la, lo, z = water_points(field, snap, 1, seed)
    lat, lon, depth = float(la[0]), float(lo[0]), float(z[0])
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * math.pi)
    out = []
    while len(out) < n:
        heading += rng.normal(0, 0.05)
        nlat = lat + 50.0 * math.cos(heading) / 111_195.0
        nlon = lon + 50.0 * math.sin(heading) / (111_195.0 * math.cos(math.radians(lat)))
        if not np.isfinite(field.velocity(np.array([nlat]), np.array([nlon]),
                                          np.array([depth]), "trilinear")[0][0]):
            heading += math.pi / 2
            continue
        lat, lon = nlat, nlon
        out.append((lat, lon, depth))
    return out


def bench_snapshot(snap: Snapshot, name: str, batch_sizes=(10_000, 1_000_000)) -> dict:
    """The protocol of the module docstring on one snapshot."""
    source = _InMemory(snap)
    field = current_field(source, snap.time)
    result: dict = {"grid": name, "shape": list(snap.u.shape),
                    "layout": "curvilinear" if snap.curvilinear else "regular",
                    "levels": "s-levels" if snap.column_depths else "z-levels", "methods": {}}
    for m in METHODS_TIMED:
        t0 = time.perf_counter()
        Interpolator(snap, m)  # the precompute alone (the field builds its own, once)
        pre = time.perf_counter() - t0
        path = track(field, snap, 2000, 3)
        field.velocity(*path[0], m)
        times = []
        for p in path:
            t = time.perf_counter_ns()
            field.velocity(*p, m)
            times.append(time.perf_counter_ns() - t)
        la, lo, z = water_points(field, snap, 201, 4)
        rand = []
        for k in range(201):
            t = time.perf_counter_ns()
            field.velocity(float(la[k]), float(lo[k]), float(z[k]), m)
            rand.append(time.perf_counter_ns() - t)
        entry = {"precompute_s": pre, "vehicle_median_us": statistics.median(times) / 1e3,
                 "vehicle_p99_us": float(np.percentile(times, 99)) / 1e3,
                 "random_point_median_us": statistics.median(rand[1:]) / 1e3}
        for n in batch_sizes:
            pts = water_points(field, snap, n, 5)
            field.velocity(*pts, m)
            reps = 25 if n <= 100_000 else 3  # a 10^4 call lasts ms: many, against noise
            spent = []
            for _ in range(reps):
                t0 = time.perf_counter()
                field.velocity(*pts, m)
                spent.append(time.perf_counter() - t0)
            entry[f"batch_{n}_points_per_s"] = n / statistics.median(spent)
        result["methods"][m] = entry
    return result


def interleaved(regular: Snapshot, curvilinear: Snapshot, batch_sizes=(10_000, 1_000_000),
                reps=(61, 5)) -> list[dict]:
    """Like for like: the same batches on two grids, their calls alternating (so that the
    VM's slow spells fall on both), the ratio of the medians; per method and batch size."""
    fields = [current_field(_InMemory(s), s.time) for s in (regular, curvilinear)]
    out = []
    for m in METHODS_TIMED:
        for n, count in zip(batch_sizes, reps):
            pts = [water_points(f, s, n, 5) for f, s in zip(fields, (regular, curvilinear))]
            spent: list[list[float]] = [[], []]
            for f, q in zip(fields, pts):
                f.velocity(*q, m)
            for _ in range(count):
                for k in (0, 1):
                    t0 = time.perf_counter()
                    fields[k].velocity(*pts[k], m)
                    spent[k].append(time.perf_counter() - t0)
            a, b = statistics.median(spent[0]), statistics.median(spent[1])
            out.append({"method": m, "points": n, "calls": count, "regular_points_per_s": n / a,
                        "curvilinear_points_per_s": n / b, "ratio": b / a})
    return out


def interleaved_table(rows: list[dict]) -> str:
    lines = ["| method | batch | calls | regular M pts/s | curvilinear M pts/s | ratio |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['points']} | {r['calls']} | "
                     f"{r['regular_points_per_s'] / 1e6:.2f} | "
                     f"{r['curvilinear_points_per_s'] / 1e6:.2f} | {r['ratio']:.2f}x |")
    return "\n".join(lines)


def opendrift(python: str, path: str) -> dict | None:
    """OpenDrift's figures from its own venv (None where it is not given)."""
    script = os.path.join(SCRIPTS, "opendrift_bench.py")
    proc = subprocess.run([python, script, path], capture_output=True,
                          text=True, timeout=1200)
    if proc.returncode != 0:
        raise RuntimeError(f"opendrift bench failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def table(results: list[dict], od: dict | None) -> str:
    """The README's table."""
    lines = ["| grid | shape (levels, rows, cols) | method | precompute s | vehicle point us "
             "(median / p99) | random point us | 10^4 batch M pts/s | 10^6 batch M pts/s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for m, e in r["methods"].items():
            big = e.get("batch_1000000_points_per_s")
            small = e.get("batch_10000_points_per_s", float("nan"))
            lines.append(f"| {r['grid']} | {tuple(r['shape'])} | {m} | "
                         f"{e['precompute_s']:.2f} | "
                         f"{e['vehicle_median_us']:.1f} / {e['vehicle_p99_us']:.1f} | "
                         f"{e['random_point_median_us']:.1f} | "
                         f"{small / 1e6:.2f} | "
                         f"{big / 1e6 if big else float('nan'):.2f} |")
    if od:
        lines.append(f"| Nordic, OpenDrift {od['opendrift']} ROMS reader | (35, 21, 31) | its own "
                     f"| - | - | {od['single_median_us']:.1f} | "
                     f"{od['batch_10000_points_per_s'] / 1e6:.2f} | - |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out/bench_grids", help="output folder (default: "
                   "out/bench_grids)")
    p.add_argument("--real", default=os.path.join("..", "shared", "data"),
                   help="folder of the real files (default: ../shared/data)")
    p.add_argument("--opendrift-python", help="python of a venv with opendrift (default: none, "
                   "OpenDrift not measured)")
    p.add_argument("--size", type=int, default=500, help="synthetic grid size (default: 500)")
    a = p.parse_args(argv)
    results = []
    default = ensure_default_database("data")
    with CurrentDatabase(default) as db:
        results.append(bench_snapshot(db.snapshot(), "default dataset (regular)"))
    print(table(results, None), flush=True)
    nordic = os.path.join(a.real, "Nordic_subset_day1.nc")
    if os.path.exists(nordic):
        with tempfile.TemporaryDirectory() as tmp:
            with CurrentDatabase(os.path.join(tmp, "n.db"), create=True) as db:
                db.ingest([nordic])
                results.append(bench_snapshot(db.snapshot(), "Nordic-4km ROMS (curvilinear, "
                                              "s-levels)", batch_sizes=(10_000, 1_000_000)))
    pair = []
    for curvi in (False, True):
        snap = synthetic(a.size, curvilinear=curvi)
        kind = "curvilinear s-level" if curvi else "regular z-level"
        results.append(bench_snapshot(snap, f"synthetic {kind}"))
        pair.append(snap)
        print(table(results[-1:], None), flush=True)
    like = interleaved(*pair)
    del pair
    print(f"like for like ({a.size} x {a.size} x 35, calls alternating):", flush=True)
    print(interleaved_table(like), flush=True)
    od = opendrift(a.opendrift_python, nordic) if a.opendrift_python and \
        os.path.exists(nordic) else None
    os.makedirs(a.out, exist_ok=True)
    doc = {"machine": machine(), "results": results, "opendrift": od, "interleaved": like}
    with open(os.path.join(a.out, "bench_grids.json"), "w") as fh:
        json.dump(doc, fh, indent=2)
    print(table(results, od))
    print(f"machine: {doc['machine']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
