"""An ensemble of profiling floats: N floats from perturbed starts, one task each.

The starts follow OpenDrift's seeding convention: east and north offsets from the deployment
point drawn independently from a normal distribution of standard deviation ``spread_m`` (so
``spread_m`` is the 1-sigma radius per axis), from a seeded generator, so that a run is the same
every time and member k's start does not depend on how many members there are. The float's
dynamics are the library's, unchanged: member k's trajectory is exactly
``simulate(...)`` from its start.

Outputs: one Parquet of every member's trajectory (positions also as metres east/north of the
deployment point), and a summary: per cycle, how many members completed it and the spread of
their end positions about their centroid (mean, RMS and largest distance, standard deviation
east and north), with the same figures for the starts.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from ..errors import InvalidQueryError
from ..floatsim import FloatParameters, check_dt
from ..source import CurrentSource, location
from ..geodesy import geographic_to_offset, offset_to_geographic
from ..times import epoch_seconds, iso_from_epoch, resolve_instant
from ..interpolation import Method
from .engine import Engine, using
from .tasks import MemberTask, run_member

COLUMNS = ("member", "time", "t_s", "lat", "lon", "east_m", "north_m", "depth_m", "u_m_s",
           "v_m_s", "phase")


def starts(origin: tuple[float, float], n: int, spread_m: float, seed: int,
           geodesy: str = "spherical") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Members' start offsets (east, north, m) and positions (lat, lon)."""
    if n < 1:
        raise InvalidQueryError(f"--ensemble must be at least 1 (got {n})")
    if not (np.isfinite(spread_m) and spread_m >= 0):
        raise InvalidQueryError(f"--spread-m must be a finite number of metres >= 0 "
                                f"(got {spread_m})")
    rng = np.random.default_rng(seed)
    offsets = rng.normal(0.0, 1.0, size=(n, 2)) * spread_m
    east, north = offsets[:, 0].copy(), offsets[:, 1].copy()
    lat, lon = offset_to_geographic(origin[0], origin[1], east, north, geodesy)
    return east, north, np.atleast_1d(lat), np.atleast_1d(lon)


def spread(lat: np.ndarray, lon: np.ndarray, origin: tuple[float, float],
           geodesy: str) -> dict:
    """The spread of positions about their centroid (metres, in the deployment point's
    tangent plane)."""
    if lat.size == 0:
        return {"members": 0}
    e, n = geographic_to_offset(origin[0], origin[1], lat, lon, geodesy)
    e, n = np.atleast_1d(e), np.atleast_1d(n)
    ce, cn = float(e.mean()), float(n.mean())
    d = np.hypot(e - ce, n - cn)
    clat, clon = offset_to_geographic(origin[0], origin[1], ce, cn, geodesy)
    return {"members": int(lat.size), "centroid_lat": float(clat), "centroid_lon": float(clon),
            "mean_distance_m": float(d.mean()), "rms_distance_m": float(np.sqrt((d ** 2).mean())),
            "max_distance_m": float(d.max()), "std_east_m": float(e.std()),
            "std_north_m": float(n.std())}


def run_ensemble(source: CurrentSource, time: str | None, origin: tuple[float, float], n: int,
                 spread_m: float, cycles: int, method: Method, out: str, params: FloatParameters,
                 *, dt: float = 2.0, time_interpolation: str = "linear",
                 geodesy: str = "spherical", seed: int = 0, engine: Engine | None = None,
                 progress: Callable[[int], None] | None = None) -> dict:
    """Run the ensemble (see the module docstring); writes ``ensemble.parquet`` and
    ``ensemble_summary.json`` under ``out``; returns the summary."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    check_dt(dt)
    east, north, lat, lon = starts(origin, n, spread_m, seed, geodesy)
    start = resolve_instant(source.times(), time) if time_interpolation != "none" else \
        source.resolve_time(time)
    start_epoch = epoch_seconds(start)
    name = location(source)
    tasks = [MemberTask(name, k, (float(lat[k]), float(lon[k])), start, start_epoch,
                        time_interpolation, params, cycles, method, dt, geodesy)
             for k in range(n)]
    members: dict[int, dict] = {}
    with using(engine) as eng:
        for res in eng.map(run_member, tasks):
            members[res["member"]] = res
            if progress is not None:
                progress(len(members))
        pids = eng.worker_pids()
    os.makedirs(out, exist_ok=True)
    cols: dict[str, list] = {c: [] for c in COLUMNS}
    for k in range(n):
        for r in members[k]["rows"]:
            cols["member"].append(k)
            cols["time"].append(iso_from_epoch(start_epoch + r[0]))
            cols["t_s"].append(r[0])
            cols["lat"].append(r[1])
            cols["lon"].append(r[2])
            cols["depth_m"].append(r[5])
            cols["u_m_s"].append(r[6])
            cols["v_m_s"].append(r[7])
            cols["phase"].append(r[8])
    la, lo = np.array(cols["lat"]), np.array(cols["lon"])
    e, nn = geographic_to_offset(origin[0], origin[1], la, lo, geodesy) if la.size else ([], [])
    cols["east_m"], cols["north_m"] = list(np.atleast_1d(e)), list(np.atleast_1d(nn))
    table = pa.table({"member": pa.array(cols["member"], pa.int32()),
                      "time": pa.array(cols["time"], pa.string()),
                      **{c: pa.array(cols[c], pa.float64()) for c in COLUMNS[2:10]},
                      "phase": pa.array(cols["phase"], pa.string())})
    pq.write_table(table, os.path.join(out, "ensemble.parquet"))
    per_cycle = []
    for c in range(1, cycles + 1):
        ends = [m["cycle_ends"][c - 1] for m in (members[k] for k in range(n))
                if len(m["cycle_ends"]) >= c]
        per_cycle.append({"cycle": c, **spread(np.array([x[2] for x in ends]),
                                               np.array([x[3] for x in ends]), origin,
                                               geodesy)})
    summary = {
        "start": start, "origin": list(origin), "members": n, "spread_m": spread_m,
        "seed": seed, "method": method, "cycles": cycles, "dt_s": dt,
        "time_interpolation": time_interpolation, "geodesy": geodesy,
        "perturbation": "east and north offsets each ~ N(0, spread_m^2) (OpenDrift's "
                        "seeding convention)",
        "parameters": asdict(params),
        "engine": "dask.distributed" if eng.distributed else "single process",
        "workers": len(pids),
        "start_spread": spread(lat, lon, origin, geodesy),
        "cycles_spread": per_cycle,
        "stopped": {str(k): members[k]["stopped"] for k in range(n) if members[k]["stopped"]},
        "incomplete": [k for k in range(n) if members[k]["stopped"] or
                       len(members[k]["cycle_ends"]) < cycles],
        "member_starts": [{"member": k, "east_m": float(east[k]), "north_m": float(north[k]),
                           "lat": float(lat[k]), "lon": float(lon[k])} for k in range(n)],
    }
    with open(os.path.join(out, "ensemble_summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    return summary
