"""``ocean-current report``: every figure, the validation table and the timing table of one
database and time, in one folder with an ``index.html`` that shows them with captions."""

from __future__ import annotations

import html
import json
import os
import time as _time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import figures
from .timing import run as run_bench
from ..floatsim import FloatParameters
from .float_run import run_float
from ..errors import InvalidQueryError, OutOfDomainError
from ..interpolation import EDGE_TOL_DEG, METHODS
from ..store import CurrentDatabase
from .positions import axes_label, position
from .validation import public, validate_snapshot

if TYPE_CHECKING:
    from ..snapshot import Snapshot
    from ..sources import Source


def _table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _f(x: object, p: int = 4) -> str:
    return f"{x:.{p}f}" if isinstance(x, float) else "-"


def write_report(db: Source, time: str | None, out: str, point: tuple[float, float] | None = None,
                 bench_points: int = 200_000, float_cycles: int = 2,
                 progress: Callable[[str], None] | None = None,
                 snapshot: Snapshot | None = None) -> dict:
    """Every figure and table of one snapshot (or of ``snapshot``, a region of it) in
    ``out``, with an index.html."""
    say = progress or (lambda m: None)
    t_start = _time.perf_counter()
    snap = snapshot if snapshot is not None else db.snapshot(time)
    attribution = figures.attribution_for(db)
    starts = figures.surface_valid(snap)  # where a float can start: the current at 0 m known
    lat, lon = point or figures.default_point(snap, starts)
    nz, ny, nx = snap.u.shape
    if snap.curvilinear:
        from ..curvilinear import grid_of
        try:
            grid_of(snap.lon, snap.lat).locate_scalar(lat, lon)
        except OutOfDomainError as exc:
            raise InvalidQueryError(f"--point {lat:.6g},{lon:.6g}: {exc} (snapshot "
                                    f"{snap.time})") from None
    else:
        inside_lon = (snap.lon[0] - EDGE_TOL_DEG <= snap.lon[0] + (lon - snap.lon[0]) % 360.0
                      <= snap.lon[-1] + EDGE_TOL_DEG)
        if not (snap.lat[0] - EDGE_TOL_DEG <= lat <= snap.lat[-1] + EDGE_TOL_DEG
                and inside_lon):
            raise InvalidQueryError(f"--point {lat:.6g},{lon:.6g} is outside the data of "
                                    f"snapshot {snap.time} (latitude {snap.lat[0]:g} .. "
                                    f"{snap.lat[-1]:g}, longitude {snap.lon[0]:g} .. "
                                    f"{snap.lon[-1]:g})")
    os.makedirs(out, exist_ok=True)
    made = []

    left_out: list[str] = []
    say("[1/6] vertical profiles")
    cols = figures.surrounding_columns(snap, lat, lon)
    dots = ("the data of the point's own column (dots)" if len(cols) == 1 else
            f"the data of the {len(cols)} surrounding columns the point's value comes from "
            "(dots, with their bilinear weights)")
    made.append(("profile.png", "Vertical profiles of speed and direction at "
                 f"{position(lat, lon, 3)}: {dots} and the five methods (the paper's Figures "
                 "12-13; line styles keep coinciding methods visible). Above the shallowest "
                 "level each method holds that level's value; below the seabed nothing is drawn.",
                 figures.profile_figure(snap, lat, lon, os.path.join(out, "profile.png"),
                                        attribution)))
    say("[2/6] quiver maps before and after interpolation")
    surface = (f"s-level 0 (the shallowest kept; median depth "
               f"{float(np.nanmedian(snap.depth[0])):.3g} m)" if snap.column_depths
               else f"{snap.depth[0]:g} m")
    if nx < 2 or ny < 2:
        left_out.append(f"quiver maps: the grid is {nx} x {ny} columns "
                        "(lon x lat), so there is no horizontal field to map")
    else:
        made.append(("quiver.png", f"Currents at {surface}: the data grid (left, the "
                     "red box is the zoom window) and the spline field resampled at 0.1 and 0.05 "
                     "deg (the paper's Figures 14-18, 21-22); white is water, grey land or below "
                     "the seabed, blue-grey outside the data grid.",
                     figures.quiver_figure(snap, 0, lat, lon, os.path.join(out, "quiver.png"),
                                           attribution)))
    say("[3/6] validation (node reproduction, hold-out)")
    val = validate_snapshot(snap, METHODS)
    with open(os.path.join(out, "validation.json"), "w") as fh:
        json.dump(public(val), fh, indent=2)
    made.append(("holdout.png", "Where the horizontal hold-out errors are: every other "
                 "longitude/latitude node dropped and predicted by the spline method from the "
                 "rest, at the shallowest level (the honest form of the paper's Figures 19-20, "
                 "23-24).",
                 figures.holdout_maps(val, os.path.join(out, "holdout.png"), attribution)))
    say(f"[4/6] benchmark ({bench_points} points)")
    bench = None
    if not isinstance(db, CurrentDatabase):  # the paper's way queries its row table
        left_out.append("timing: the benchmark compares with the paper's way, which queries "
                        "the SQLite row table; this is an archive")
    elif snap.curvilinear or snap.column_depths:
        left_out.append("timing: the benchmark compares with scipy's RegularGridInterpolator "
                        "and the paper's way, which need a regular z-level grid; model grids "
                        "are timed by `make bench-grids` (README)")
    else:
        bench = run_bench(db, snap.time, bench_points, single_points=300, batch_repeats=3)
        with open(os.path.join(out, "bench.json"), "w") as fh:
            json.dump(bench, fh, indent=2)
        made.append(("timing.png", "Query cost of each method on this snapshot (the paper's "
                     "Figures 25-26): one point (median, log scale) with scipy's "
                     "RegularGridInterpolator, the paper's way re-implemented (SQL range "
                     "retrieval + a spline fit per query) and the 22 ms the paper reports; and "
                     "batch throughput.",
                     figures.timing_figure(bench, os.path.join(out, "timing.png"))))
    # The float's dive rule is the float command's own: the lesser of Table 6's 100 m and 90 % of
    # the deepest level with data under the float, re-evaluated as it drifts.
    params = FloatParameters()
    fl: dict[str, Any] = {"separations": [], "effective_mass_kg": params.effective_mass(),
          "parameter_notes": params.check()}
    incomplete: list[tuple[str, str]] = []
    if nx < 2 or ny < 2:
        left_out.append("float: a single data column, which the float leaves with its first "
                        "step")
    elif not starts.any():
        left_out.append("float: no column of the snapshot has a current at the surface (0 m), "
                        "where a float starts (the shallowest level kept is not the model's "
                        "top level, so nothing is known above it)")
    else:
        say(f"[5/6] profiling float, {float_cycles} cycles x {len(METHODS)} methods")
        fl = run_float(db, snap.time, (lat, lon), float_cycles, METHODS, out, params,
                       time_interpolation="none", progress=say)
        for m, e in fl["methods"].items():
            if e["stopped"] or len(e["cycle_ends"]) < float_cycles:
                incomplete.append((m, e["stopped"] or f"{len(e['cycle_ends'])} of "
                                   f"{float_cycles} cycle(s) completed"))
                left_out.append(f"float ({m}): {incomplete[-1][1]}")
        if all(e["points"] == 0 for e in fl["methods"].values()):
            # Not one step: no trajectory to draw, and no dive depth to quote.
            left_out.append(f"float figures: no float started at {position(lat, lon, 3)}")
        else:
            deepest = max(e["deepest_target_m"] for e in fl["methods"].values())
            made.append(("float_3d.png", "Profiling-float trajectories in 3-D, one per method "
                         "(the paper's Figure 27): descent, drift at the dive depth ("
                         + fl["dive_depth_rule"] + f"; at most {deepest:.1f} m here), ascent, "
                         "surface.",
                         os.path.join(out, "float_3d.png")))
            made.append(("float_plan.png", "The same trajectories in plan view; dots mark the "
                         "surfacing at the end of each cycle.",
                         os.path.join(out, "float_plan.png")))
    say("[6/6] index.html")
    vrows = []
    for m, e in val["methods"].items():
        for kind in ("horizontal", "vertical"):
            h = e[kind]
            if "skipped" in h:
                vrows.append([m, f"{e['node_max_error']:.1e}", kind, "skipped", "", "", "", ""])
                continue
            vrows.append([m, f"{e['node_max_error']:.1e}", kind, h["n_points"],
                          _f(h["rmse_u"]), _f(h["rmse_v"]), _f(h["rmse_speed"]),
                          _f(h["rmse_direction_deg"], 1)])
    trows = [[m, f"{e['single_median_us']:.1f}", f"{e['single_p99_us']:.1f}",
              f"{e['batch_points_per_s']:.3g}", f"{e['precompute_ms']:.0f}"]
             for m, e in bench["methods"].items()] if bench else []
    timing = "<p>Left out (see above).</p>" if bench is None else (
        f"<p>{html.escape(bench['machine']['cpu'])}, {bench['machine']['cores']} cores; the "
        f"paper's way: {bench['paper_baseline']['median_ms']:.2f} ms a query (the paper "
        f"reports {bench['paper_baseline']['paper_reported_ms']} ms).</p>" + _table(
            ["method", "single median (us)", "single p99 (us)", "batch (points/s)",
             "precompute (ms)"], trows))
    srows = [[s["a"], s["b"], s["cycle"], f"{s['separation_m']:.1f}"] for s in fl["separations"]]
    figs = "".join(
        f"<figure><a href='{name}'><img src='{name}' alt='{html.escape(name)}'></a>"
        f"<figcaption>{html.escape(cap)}</figcaption></figure>" for name, cap, _ in made)
    grid_kind = {"layout": "curvilinear" if snap.curvilinear else "regular",
                 "vertical": "s-levels" if snap.column_depths else "z-levels"}
    point_note = "" if point else (" (the default: a water column inside the grid with the most "
                                   "valid levels, nearest its middle)")
    page = f"""<!doctype html><html><head><meta charset="utf-8">
<title>Ocean current report: {html.escape(snap.source)} {snap.time}</title>
<style>body{{font-family:sans-serif;max-width:1250px;margin:auto}}img{{max-width:100%}}
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:2px 8px;
text-align:right}}figcaption{{color:#333;margin-bottom:2em}}</style></head><body>
<h1>Ocean current report</h1>
<p>Database <code>{html.escape(db.path)}</code>, snapshot {snap.time} from
<code>{html.escape(snap.source)}</code>, grid {nx} x {ny} x
{nz} ({axes_label(grid_kind)}), point {position(lat, lon, 3)}{point_note}.</p>
<p><b>Attribution:</b> {html.escape(attribution)}</p>
{figs}
{"".join(f"<p><b>Left out or incomplete:</b> {html.escape(x)}</p>" for x in left_out)}
<h2>Validation</h2><p>Node reproduction (max error at every grid node, m/s) and hold-out errors
(every other node or level dropped and predicted; m/s, direction in degrees over points faster
than {val['direction_min_speed_m_s']} m/s).</p>
{_table(["method", "node max", "hold-out", "points", "RMSE u", "RMSE v", "RMSE speed",
         "RMSE direction"], vrows)}
<h2>Timing</h2>{timing}
<h2>Float: separation between methods at the end of each cycle</h2>
{_table(["method", "method", "cycle", "separation (m)"], srows)}
<p>Float mass used: {fl['effective_mass_kg']:.3f} kg ({html.escape('; '.join(fl['parameter_notes'])
    or 'Table 6 consistent')}).</p>
</body></html>"""
    with open(os.path.join(out, "index.html"), "w") as fh:
        fh.write(page)
    return {"out": out, "figures": [p for _, _, p in made], "index": os.path.join(out,
            "index.html"), "seconds": _time.perf_counter() - t_start, "left_out": left_out,
            "point": (lat, lon), "incomplete_floats": incomplete}
