"""``ocean-current bench``: query latency and throughput, side by side with scipy and the paper.

On a CORA-shaped snapshot (the embedded default data: 101 x 123 x 35), in one run:

* single-point latency per method (median, p99) through ``CurrentField.velocity``, hot snapshot;
* batch throughput per method on random *ocean* points (valid for every method);
* ``scipy.interpolate.RegularGridInterpolator`` linear and cubic on the same points (land and
  seabed cells set to 0, as scipy cannot skip them; cubic on a subset, it is slow);
* the paper's way, reimplemented as the baseline: an SQL range retrieval of the rows within
  delta l = 0.5 deg of the point from the row table, then a cubic spline fit per corner column
  and bilinear weights, per query;
* cold snapshot load and per-method precompute time, and memory per loaded snapshot.

One core: numpy here runs these kernels single-threaded.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time

import numpy as np

from ..interpolation import METHODS, Interpolator
from ..field import current_field

PAPER_MS = 22.0  # the paper's spline query time


def ocean_points(field, n: int, seed: int = 0):
    snap = field.snapshots[0]
    rng = np.random.default_rng(seed)
    it = Interpolator(snap, "trilinear")
    lat, lon, z = [], [], []
    while sum(a.size for a in lat) < n:
        la = rng.uniform(snap.lat[0], snap.lat[-1], 2 * n)
        lo = rng.uniform(snap.lon[0], snap.lon[-1], 2 * n)
        zz = rng.uniform(0.0, snap.depth[-1], 2 * n)
        # Half of them in the upper 1000 m, where vehicles are.
        zz[:n] = rng.uniform(0.0, min(1000.0, snap.depth[-1]), n)
        ok = np.isfinite(it.velocity(la, lo, zz)[0])
        lat.append(la[ok])
        lon.append(lo[ok])
        z.append(zz[ok])
    perm = np.random.default_rng(seed + 1).permutation(n)
    return (np.concatenate(lat)[:n][perm], np.concatenate(lon)[:n][perm],
            np.concatenate(z)[:n][perm])


def paper_query(conn, snapshot_id: int, lat: float, lon: float, depth: float,
                dl: float = 0.5):
    """The paper's retrieval + fit for one query, as a baseline (not used by the service)."""
    from scipy.interpolate import CubicSpline
    rows = conn.execute(
        "SELECT lon, lat, depth, u, v FROM current WHERE snapshot_id = ? AND lon BETWEEN ? AND ? "
        "AND lat BETWEEN ? AND ? ORDER BY lon, lat, depth",
        (snapshot_id, lon - dl, lon + dl, lat - dl, lat + dl)).fetchall()
    cols: dict = {}
    for x, y, z, u, v in rows:
        cols.setdefault((x, y), []).append((z, u, v))
    xs = sorted({k[0] for k in cols})
    ys = sorted({k[1] for k in cols})
    x0 = max([x for x in xs if x <= lon], default=None)
    x1 = min([x for x in xs if x >= lon], default=None)
    y0 = max([y for y in ys if y <= lat], default=None)
    y1 = min([y for y in ys if y >= lat], default=None)
    if None in (x0, x1, y0, y1):
        return float("nan"), float("nan")
    fx = 0.0 if x1 == x0 else (lon - x0) / (x1 - x0)
    fy = 0.0 if y1 == y0 else (lat - y0) / (y1 - y0)
    num_u = num_v = den = 0.0
    for x, y, w in ((x0, y0, (1 - fx) * (1 - fy)), (x1, y0, fx * (1 - fy)),
                    (x0, y1, (1 - fx) * fy), (x1, y1, fx * fy)):
        prof = cols.get((x, y))
        if not prof or len(prof) < 2 or depth > prof[-1][0]:
            continue
        z = np.array([p[0] for p in prof])
        s = CubicSpline(z, np.array([[p[1], p[2]] for p in prof]), axis=0)(max(depth, z[0]))
        num_u += w * s[0]
        num_v += w * s[1]
        den += w
    return (num_u / den, num_v / den) if den else (float("nan"), float("nan"))


def _machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__}


def run(db, time_arg=None, n_points: int = 1_000_000, progress=None) -> dict:
    import scipy
    from scipy.interpolate import RegularGridInterpolator

    from ..store import CurrentDatabase

    say = progress or (lambda m: None)
    key = db.resolve_time(time_arg)
    t0 = time.perf_counter()
    cold = CurrentDatabase(db.path)
    snap = cold.snapshot(key)
    load_ms = 1e3 * (time.perf_counter() - t0)
    cold.close()
    field = current_field(db, key)
    result = {"machine": _machine(), "scipy": scipy.__version__, "time": key,
              "grid": list(snap.u.shape), "snapshot_load_ms": load_ms,
              "snapshot_bytes": snap.nbytes, "methods": {}}
    say(f"sampling {n_points} ocean points")
    lat, lon, z = ocean_points(field, n_points)
    for m in METHODS:
        t0 = time.perf_counter()
        field.prepare(m)
        prep = time.perf_counter() - t0
        interp = field.interpolators(m)[0][1]
        say(f"{m}: single-point latency")
        lat_s, lon_s, z_s = lat[:20000].tolist(), lon[:20000].tolist(), z[:20000].tolist()
        field.velocity(lat_s[0], lon_s[0], z_s[0], m)
        times = []
        pc = time.perf_counter_ns
        for a, b, c in zip(lat_s, lon_s, z_s):
            s = pc()
            field.velocity(a, b, c, m)
            times.append(pc() - s)
        say(f"{m}: batch of {n_points}")
        best = float("inf")
        for _ in range(3):
            s = time.perf_counter()
            field.velocity(lat, lon, z, m)
            best = min(best, time.perf_counter() - s)
        result["methods"][m] = {
            "precompute_ms": 1e3 * prep, "table_bytes": interp.nbytes,
            "single_median_us": statistics.median(times) / 1e3,
            "single_p99_us": float(np.percentile(times, 99)) / 1e3,
            "batch_points_per_s": n_points / best, "batch_s": best,
        }
    # scipy's RegularGridInterpolator on the same points (NaN cells set to 0).
    grid = (snap.depth, snap.lat, snap.lon)
    u0 = np.nan_to_num(snap.u)
    pts = np.column_stack([z, lat, lon])
    sc = {}
    for method, n in (("linear", n_points), ("cubic", min(n_points, 20000))):
        need = 2 if method == "linear" else 4
        short = [f"{name} {a.size}" for name, a in zip(("depth", "lat", "lon"), grid)
                 if a.size < need]
        if short:
            sc[method] = {"skipped": f"scipy's {method} needs {need} points per axis; the grid "
                                     f"has {', '.join(short)}"}
            continue
        say(f"scipy RegularGridInterpolator {method} on {n} points")
        rgi = RegularGridInterpolator(grid, u0, method=method, bounds_error=False)
        s = time.perf_counter()
        rgi(pts[:n])
        dt = time.perf_counter() - s
        sc[method] = {"points": n, "points_per_s": n / dt, "batch_s": dt}
        s = time.perf_counter()
        for k in range(200):
            rgi(pts[k:k + 1])
        sc[method]["single_us"] = (time.perf_counter() - s) / 200 * 1e6
    result["scipy_rgi"] = sc
    say("the paper's way: SQL range retrieval + spline fit per query")
    conn = db.connection
    sid = db.snapshot_id(key)
    ts = []
    for k in range(200):
        s = time.perf_counter()
        paper_query(conn, sid, lat[k], lon[k], z[k])
        ts.append(time.perf_counter() - s)
    result["paper_baseline"] = {"queries": 200, "median_ms": 1e3 * statistics.median(ts),
                                "paper_reported_ms": PAPER_MS}
    ours = result["methods"]
    ratios = {
        "spline_single_vs_paper_baseline":
            result["paper_baseline"]["median_ms"] * 1e3 / ours["spline"]["single_median_us"],
        "spline_single_vs_paper_reported_22ms": PAPER_MS * 1e3 / ours["spline"]["single_median_us"],
    }
    if "skipped" not in sc["linear"]:
        ratios["trilinear_batch_vs_scipy_linear"] = \
            ours["trilinear"]["batch_points_per_s"] / sc["linear"]["points_per_s"]
        ratios["trilinear_single_vs_scipy_linear_single"] = \
            sc["linear"]["single_us"] / ours["trilinear"]["single_median_us"]
    if "skipped" not in sc["cubic"]:
        ratios["spline_batch_vs_scipy_cubic"] = \
            ours["spline"]["batch_points_per_s"] / sc["cubic"]["points_per_s"]
    result["ratios"] = ratios
    result["memory_per_snapshot_bytes"] = snap.nbytes + sum(
        v["table_bytes"] for v in ours.values())
    return result


def format_result(r: dict) -> str:
    m = r["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy "
             f"{m['numpy']}, scipy {r['scipy']}",
             f"snapshot {r['time']} grid {r['grid'][2]} x {r['grid'][1]} x {r['grid'][0]} "
             f"(lon x lat x depth); cold load {r['snapshot_load_ms']:.1f} ms, "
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
        lines.append(f"scipy RGI {name:7s} batch {e['points_per_s']:.3g} pts/s "
                     f"({e['points']} points), single {e['single_us']:.0f} us")
    p = r["paper_baseline"]
    lines.append(f"paper's way (SQL range + spline fit): median {p['median_ms']:.2f} ms/query "
                 f"(the paper reports {p['paper_reported_ms']} ms)")
    for k, v in r["ratios"].items():
        lines.append(f"ratio {k}: {v:.1f}x" if v < 10 else f"ratio {k}: {v:.0f}x")
    lines.append(f"memory per loaded snapshot with all 5 methods: "
                 f"{r['memory_per_snapshot_bytes'] / 1e6:.0f} MB")
    return "\n".join(lines)


def main(a) -> int:
    import sys

    from .default_data import ensure_default_database
    from ..store import CurrentDatabase

    path = a.db or ensure_default_database()
    with CurrentDatabase(path) as db:
        r = run(db, a.time, a.points,
                progress=None if a.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    print(json.dumps(r, indent=2) if a.json else format_result(r))
    return 0
