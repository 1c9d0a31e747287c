"""Query latency and throughput, side by side with scipy and the paper: the timing section of
``ocean-current report`` and the figures of ``make bench`` (``benchmarks/bench.py``).

On a CORA-shaped snapshot (the embedded default data: 101 x 123 x 35), in one run, every side
measured with one protocol (:func:`measure`): one warm-up call, then the same number of timed
calls, the median (and p99) reported, u and v both computed:

* single-point latency per method through ``CurrentField.velocity``, hot snapshot;
* batch throughput per method on random *ocean* points (valid for every method);
* ``scipy.interpolate.RegularGridInterpolator`` on the same points, u and v in one call
  (values stacked on a last axis; land and seabed cells set to 0, as scipy cannot skip them).
  ``linear`` is the same method as ``trilinear`` (like for like, but for the renormalisation
  over valid corners); ``cubic`` is a tensor-product cubic in all three axes, a different method
  from ``spline`` (cubic in depth, bilinear across), shown for scale only;
* the paper's way, reimplemented as the baseline: an SQL range retrieval of the rows within
  delta l = 0.5 deg of the point from the row table, then a cubic spline fit per corner column
  and bilinear weights, per query: the same answer as ``spline`` (tested);
* snapshot load (a new connection, the file in the page cache: warm), per-method precompute
  time, and memory per loaded snapshot.

One core: numpy here runs these kernels single-threaded.
"""

from __future__ import annotations

import os
import platform
import sqlite3
import statistics
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import TimeSelectionError
from ..interpolation import METHODS, Interpolator, Method
from ..field import CurrentField, current_field
from ..memory import MemoryBudget

if TYPE_CHECKING:
    from ..store import CurrentDatabase

Point = tuple[float, float, float]  # lat, lon, depth

PAPER_MS = 22.0  # the paper's spline query time


def ocean_points(field: CurrentField, n: int, seed: int = 0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random points in the water of ``field``'s first snapshot (where trilinear has a
    value, so every method does), half of them in the upper 1000 m: lat, lon, depth."""
    snap = field.snapshots[0]
    rng = np.random.default_rng(seed)
    it = Interpolator(snap, Method.TRILINEAR)
    lat: list[np.ndarray] = []
    lon: list[np.ndarray] = []
    z: list[np.ndarray] = []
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


def paper_query(conn: sqlite3.Connection, snapshot_id: int, lat: float, lon: float,
                depth: float, dl: float = 0.5) -> tuple[float, float]:
    """The paper's retrieval + fit for one query, as a baseline (not used by the service)."""
    from scipy.interpolate import CubicSpline
    rows = conn.execute(
        "SELECT lon, lat, depth, u, v FROM current WHERE snapshot_id = ? AND lon BETWEEN ? AND ? "
        "AND lat BETWEEN ? AND ? ORDER BY lon, lat, depth",
        (snapshot_id, lon - dl, lon + dl, lat - dl, lat + dl)).fetchall()
    cols: dict[tuple[float, float], list[tuple[float, float, float]]] = {}
    for x, y, z, u, v in rows:
        cols.setdefault((x, y), []).append((z, u, v))
    xs = sorted({k[0] for k in cols})
    ys = sorted({k[1] for k in cols})
    x0 = max([x for x in xs if x <= lon], default=None)
    x1 = min([x for x in xs if x >= lon], default=None)
    y0 = max([y for y in ys if y <= lat], default=None)
    y1 = min([y for y in ys if y >= lat], default=None)
    if x0 is None or x1 is None or y0 is None or y1 is None:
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


def measure(call: Callable[[], object], repeats: int) -> dict[str, float]:
    """One protocol for every side: one warm-up call, then ``repeats`` timed calls; the
    median, p99 and minimum in seconds."""
    call()
    times: list[float] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "p99_s": float(np.percentile(times, 99)),
            "min_s": min(times), "repeats": repeats}


def _singles(call: Callable[[float, float, float], object], points: Sequence[Point]
             ) -> dict[str, float]:
    """Single-point latency: one warm-up call, then one timed call per point (the same points
    for every side); median and p99 in microseconds."""
    call(*points[0])
    times: list[int] = []
    pc = time.perf_counter_ns
    for p in points:
        t0 = pc()
        call(*p)
        times.append(pc() - t0)
    return {"median_us": statistics.median(times) / 1e3,
            "p99_us": float(np.percentile(times, 99)) / 1e3, "calls": len(points)}


def machine() -> dict[str, str | int | None]:
    """The machine the figures were measured on: CPU model, cores, Python and numpy versions."""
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


def run(db: CurrentDatabase, time_arg: str | None = None, n_points: int = 1_000_000,
        progress: Callable[[str], None] | None = None, single_points: int = 1000,
        batch_repeats: int = 5) -> dict[str, Any]:
    """The benchmark on one snapshot of ``db`` (see the module docstring)."""
    import scipy
    from scipy.interpolate import RegularGridInterpolator

    from ..store import CurrentDatabase

    say = progress or (lambda m: None)
    key = db.resolve_time(time_arg)
    t0 = time.perf_counter()
    cold = CurrentDatabase(db.path, budget=MemoryBudget(2 ** 30))  # its own: a real decode
    snap = cold.snapshot(key)
    load_ms = 1e3 * (time.perf_counter() - t0)
    cold.close()
    field = current_field(db, key)
    result: dict[str, Any] = {"machine": machine(), "scipy": scipy.__version__, "time": key,
              "grid": list(snap.u.shape), "snapshot_load_ms": load_ms,
              "snapshot_load_cache": "page cache warm (the file was read before)",
              "snapshot_bytes": snap.nbytes, "methods": {},
              "protocol": {"single_points": single_points, "batch_points": n_points,
                           "batch_repeats": batch_repeats, "warm_up": 1,
                           "statistic": "median", "components": "u and v"}}
    say(f"sampling {n_points} ocean points")
    lat, lon, z = ocean_points(field, n_points)
    singles: list[Point] = list(zip(lat[:single_points].tolist(), lon[:single_points].tolist(),
                       z[:single_points].tolist()))
    for m in METHODS:
        t0 = time.perf_counter()
        field.prepare(m)
        prep = time.perf_counter() - t0
        interp = field.interpolators(m)[0][1]
        say(f"{m}: {single_points} single points, then {batch_repeats} x {n_points}")

        def single(a: float, b: float, c: float, m: Method = m) -> tuple[Any, Any]:
            return field.velocity(a, b, c, m)

        def whole(m: Method = m) -> tuple[Any, Any]:
            return field.velocity(lat, lon, z, m)

        one = _singles(single, singles)
        batch = measure(whole, batch_repeats)
        result["methods"][m] = {
            "precompute_ms": 1e3 * prep, "table_bytes": interp.nbytes,
            "single_median_us": one["median_us"], "single_p99_us": one["p99_us"],
            "batch_points_per_s": n_points / batch["median_s"], "batch_s": batch["median_s"],
        }
    # scipy's RegularGridInterpolator on the same points, u and v in one call.
    grid = (snap.depth, snap.lat, snap.lon)
    uv0 = np.nan_to_num(np.stack([snap.u, snap.v], axis=-1))
    pts = np.column_stack([z, lat, lon])
    sc: dict[str, dict[str, Any]] = {}  # per scipy method: its figures, or why skipped
    for method, like in (("linear", "trilinear"), ("cubic", "spline")):
        need = 2 if method == "linear" else 4
        short = [f"{name} {a.size}" for name, a in zip(("depth", "lat", "lon"), grid)
                 if a.size < need]
        if short:
            sc[method] = {"skipped": f"scipy's {method} needs {need} points per axis; the grid "
                                     f"has {', '.join(short)}"}
            continue
        say(f"scipy RegularGridInterpolator {method}: {single_points} single points, then "
            f"{batch_repeats} x {n_points}")
        rgi = RegularGridInterpolator(grid, uv0, method=method, bounds_error=False)

        def rgi_single(a: float, b: float, c: float,
                       rgi: RegularGridInterpolator = rgi) -> np.ndarray:
            return rgi((c, a, b))

        def rgi_whole(rgi: RegularGridInterpolator = rgi) -> np.ndarray:
            return rgi(pts)

        one = _singles(rgi_single, singles)
        batch = measure(rgi_whole, batch_repeats)
        sc[method] = {"points": n_points, "points_per_s": n_points / batch["median_s"],
                      "batch_s": batch["median_s"], "single_us": one["median_us"],
                      "single_p99_us": one["p99_us"], "compared_with": like,
                      "like_for_like": method == "linear"}
    result["scipy_rgi"] = sc
    say("the paper's way: SQL range retrieval + spline fit per query")
    conn = db.connection
    sid = db.snapshot_id(key)
    if sid is None:  # replaced or removed under the benchmark since it was loaded
        raise TimeSelectionError(f"{db.path}: snapshot {key} vanished during the benchmark")
    paper_n = min(single_points, 300)
    one = _singles(lambda a, b, c: paper_query(conn, sid, a, b, c), singles[:paper_n])
    result["paper_baseline"] = {"queries": paper_n, "median_ms": one["median_us"] / 1e3,
                                "p99_ms": one["p99_us"] / 1e3, "paper_reported_ms": PAPER_MS}
    ours = result["methods"]
    ratios = {
        "spline single point vs the paper's way (same answer), here":
            result["paper_baseline"]["median_ms"] * 1e3 / ours["spline"]["single_median_us"],
        "spline single point vs the paper's reported 22 ms (another machine)":
            PAPER_MS * 1e3 / ours["spline"]["single_median_us"],
    }
    if "skipped" not in sc["linear"]:
        ratios["trilinear vs scipy linear, batch (same method)"] = \
            ours["trilinear"]["batch_points_per_s"] / sc["linear"]["points_per_s"]
        ratios["trilinear vs scipy linear, single point (same method)"] = \
            sc["linear"]["single_us"] / ours["trilinear"]["single_median_us"]
    if "skipped" not in sc["cubic"]:
        ratios["spline vs scipy tensor cubic, batch (different methods: for scale)"] = \
            ours["spline"]["batch_points_per_s"] / sc["cubic"]["points_per_s"]
    result["ratios"] = ratios
    result["memory_per_snapshot_bytes"] = snap.nbytes + sum(
        v["table_bytes"] for v in ours.values())
    return result
