"""Validation against the data (the paper's Section 3.2, made honest).

* node reproduction: at every valid grid node each method must return the data (max error);
* hold-out: drop every other longitude/latitude node (horizontal) or every other level
  (vertical), predict the dropped values from the rest, and report RMSE and max absolute error
  of u, v, speed and direction, with the number of points predicted (and of those the reduced
  grid cannot predict, e.g. next to a coast or below the new deepest level).

On a curvilinear grid the dropped nodes are every other row and column of its index space
(the reduced grid is a coarser curvilinear grid); on s-levels every other level of each column.

Direction errors are wrapped into -180..180 degrees and counted only where the data's speed is
at least ``DIRECTION_MIN_SPEED`` (a direction of a near-zero current means nothing).
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..interpolation import METHODS, Interpolator, Method
from ..snapshot import Snapshot

DIRECTION_MIN_SPEED = 0.01  # m/s


def direction_deg(u: ArrayLike, v: ArrayLike) -> Any:
    """Direction the current flows towards, degrees clockwise from north, 0..360."""
    return np.mod(np.degrees(np.arctan2(u, v)), 360.0)


def positions(snap: Snapshot, k: np.ndarray, j: np.ndarray, i: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat, lon, depth) of the nodes (k, j, i) of a snapshot of any layout."""
    lat, lon = (snap.lat[j, i], snap.lon[j, i]) if snap.curvilinear else (snap.lat[j],
                                                                           snap.lon[i])
    return lat, lon, (snap.depth[k, j, i] if snap.column_depths else snap.depth[k])


def _reduced(snap: Snapshot, keep_lon: np.ndarray, keep_lat: np.ndarray,
             keep_depth: np.ndarray) -> Snapshot:
    if snap.curvilinear:
        lon = snap.lon[np.ix_(keep_lat, keep_lon)]
        lat = snap.lat[np.ix_(keep_lat, keep_lon)]
    else:
        lon, lat = snap.lon[keep_lon], snap.lat[keep_lat]
    depth = snap.depth[np.ix_(keep_depth, keep_lat, keep_lon)] if snap.column_depths else \
        snap.depth[keep_depth]
    return Snapshot(snap.time, lon, lat, np.ascontiguousarray(depth),
                    np.ascontiguousarray(snap.u[np.ix_(keep_depth, keep_lat, keep_lon)]),
                    np.ascontiguousarray(snap.v[np.ix_(keep_depth, keep_lat, keep_lon)]),
                    snap.source, snapshot_id=-1, held_above=snap.held_above)


def _errors(u: np.ndarray, v: np.ndarray, tu: np.ndarray, tv: np.ndarray) -> dict:
    du, dv = u - tu, v - tv
    speed, tspeed = np.hypot(u, v), np.hypot(tu, tv)
    ds = speed - tspeed
    dd = (direction_deg(u, v) - direction_deg(tu, tv) + 180.0) % 360.0 - 180.0
    dd = dd[tspeed >= DIRECTION_MIN_SPEED]

    def stats(e: np.ndarray) -> tuple[float | None, float | None]:
        return (float(np.sqrt(np.mean(e ** 2))) if e.size else None,
                float(np.max(np.abs(e))) if e.size else None)
    out: dict[str, Any] = {}
    for name, e in (("u", du), ("v", dv), ("speed", ds), ("direction_deg", dd)):
        out[f"rmse_{name}"], out[f"max_{name}"] = stats(e)
    out["n_direction"] = int(dd.size)
    return out


def holdout_points(snap: Snapshot, kind: str
                   ) -> tuple[Snapshot, tuple[np.ndarray, ...]] | tuple[None, None]:
    """The reduced snapshot and the (depth, lat, lon) indices of the dropped valid cells."""
    nz, ny, nx = snap.u.shape
    valid = np.isfinite(snap.u)
    if kind == "horizontal":
        if nx < 3 or ny < 3:
            return None, None
        kx, ky, kz = np.arange(0, nx, 2), np.arange(0, ny, 2), np.arange(nz)
        dropped = valid.copy()
        dropped[:, ::2, ::2] = False
        # Only points inside the reduced grid can be predicted without extrapolation.
        dropped[:, :, kx[-1] + 1:] = False
        dropped[:, ky[-1] + 1:, :] = False
    else:
        if nz < 3:
            return None, None
        kx, ky, kz = np.arange(nx), np.arange(ny), np.arange(0, nz, 2)
        dropped = valid.copy()
        dropped[::2] = False
        dropped[kz[-1] + 1:] = False
    return _reduced(snap, kx, ky, kz), np.nonzero(dropped)


def validate_snapshot(snap: Snapshot, methods: Sequence[Method] = METHODS,
                      progress: Callable[[str], None] | None = None) -> dict:
    """Node reproduction and hold-out errors of every method on one snapshot."""
    nz, ny, nx = snap.u.shape
    result: dict[str, Any] = {"time": snap.time, "source": snap.source,
              "grid": {"n_lon": int(nx), "n_lat": int(ny), "n_depth": int(nz),
                       "layout": "curvilinear" if snap.curvilinear else "regular",
                       "levels": "s-levels (per column)" if snap.column_depths else
                       "z-levels"},
              "valid_cells": int(np.isfinite(snap.u).sum()), "methods": {},
              "direction_min_speed_m_s": DIRECTION_MIN_SPEED, "points": {}}
    z, y, x = np.nonzero(np.isfinite(snap.u))
    holdouts = {k: holdout_points(snap, k) for k in ("horizontal", "vertical")}
    for m in methods:
        if progress:
            progress(f"validating {m}")
        it = Interpolator(snap, m)
        u, v = it.velocity(*positions(snap, z, y, x))
        node_err = float(np.nanmax(np.abs(np.concatenate([u - snap.u[z, y, x],
                                                          v - snap.v[z, y, x]]))))
        entry: dict[str, Any] = {"node_max_error": node_err, "node_points": int(z.size),
                 "node_invalid": int(np.isnan(u).sum())}
        for kind, (reduced, idx) in holdouts.items():
            if reduced is None or idx is None:
                entry[kind] = {"skipped": "the grid is too small for this hold-out"}
                continue
            k, j, i = idx
            plat, plon, pdep = positions(snap, k, j, i)
            pu, pv = Interpolator(reduced, m).velocity(plat, plon, pdep)
            ok = np.isfinite(pu)
            tu, tv = snap.u[k, j, i], snap.v[k, j, i]
            e = _errors(pu[ok], pv[ok], tu[ok], tv[ok])
            e["n_points"] = int(ok.sum())
            e["n_not_predicted"] = int((~ok).sum())
            entry[kind] = e
            result["points"][(m, kind)] = (plon[ok], plat[ok], pdep[ok],
                                           pu[ok], pv[ok], tu[ok], tv[ok])
        result["methods"][m] = entry
    return result


def write_outputs(result: dict, out: str) -> None:
    """validation.json and one CSV of hold-out point errors per method and kind."""
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "validation.json"), "w") as fh:
        json.dump(public(result), fh, indent=2)
    for (m, kind), cols in result["points"].items():
        path = os.path.join(out, f"holdout_{kind}_{m}.csv")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["lon", "lat", "depth", "u_pred", "v_pred", "u_data", "v_data"])
            w.writerows(np.column_stack(cols).tolist())


def public(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "points"}


def format_table(result: dict) -> str:
    """A fixed-width text table of the validation result."""
    lines = [f"validation of {result['source']} {result['time']} "
             f"({result['grid']['n_lon']} x {result['grid']['n_lat']} x "
             f"{result['grid']['n_depth']}, {result['valid_cells']} valid cells)",
             f"{'method':10s} {'node max':>9s} | {'hold-out':10s} {'n':>7s} {'rmse u':>8s} "
             f"{'rmse v':>8s} {'max |u|':>8s} {'max |v|':>8s} {'rmse spd':>8s} "
             f"{'rmse dir':>8s} {'max dir':>8s}"]

    def f(x: object, p: int = 4) -> str:
        return f"{x:8.{p}f}" if isinstance(x, float) else f"{'-':>8s}"
    for m, e in result["methods"].items():
        for n, kind in enumerate(("horizontal", "vertical")):
            h = e[kind]
            head = f"{m:10s} {e['node_max_error']:9.1e}" if n == 0 else " " * 20
            if "skipped" in h:
                lines.append(f"{head} | {kind:10s} skipped: {h['skipped']}")
                continue
            lines.append(f"{head} | {kind:10s} {h['n_points']:7d} {f(h['rmse_u'])} "
                         f"{f(h['rmse_v'])} {f(h['max_u'])} {f(h['max_v'])} "
                         f"{f(h['rmse_speed'])} {f(h['rmse_direction_deg'], 1)} "
                         f"{f(h['max_direction_deg'], 1)}")
    lines.append("(m/s; direction in degrees, over points where the data's speed >= "
                 f"{DIRECTION_MIN_SPEED} m/s)")
    return "\n".join(lines)
