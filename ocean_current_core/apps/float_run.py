"""``ocean-current float``: the profiling float (``ocean_current_core.floatsim``) run against a
database, one trajectory per method, written as CSVs, plots and a summary."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from ..errors import TimeSelectionError
from ..field import iso_from_epoch
from ..entry import open_current
from ..floatsim import (BOTTOM_FRACTION, FloatParameters, Trajectory, check_dt,
                        pairwise_separation, simulate)
from ..times import epoch_seconds, resolve_instant
from .figures import attribution_for, float_plots

if TYPE_CHECKING:
    from ..interpolation import Method
    from ..sources import Source


def write_csv(traj: Trajectory, path: str, start_epoch: float) -> None:
    """One trajectory as CSV: time, t_s, lat, lon, east_m, north_m, depth_m, u_m_s, v_m_s,
    phase."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "t_s", "lat", "lon", "east_m", "north_m", "depth_m", "u_m_s",
                    "v_m_s", "phase"])
        for r in traj.rows:
            w.writerow([iso_from_epoch(start_epoch + r[0]), f"{r[0]:.1f}",
                        f"{r[1]:.7f}", f"{r[2]:.7f}", f"{r[3]:.3f}", f"{r[4]:.3f}",
                        f"{r[5]:.3f}", f"{r[6]:.6f}", f"{r[7]:.6f}", r[8]])


def float_start(db: Source, time: str | None, time_interpolation: str) -> str:
    """The instant a float starts at: a snapshot (``time_interpolation`` "none"), or any
    instant between the first and the last snapshot ("linear"). A start outside the snapshots
    is refused in one line, before anything runs (nothing is extrapolated in time); a source
    of one snapshot is a steady field, held at any instant."""
    if time_interpolation == "none":
        return db.resolve_time(time)
    times = db.times()
    start = resolve_instant(times, time)  # any instant between the snapshots
    if len(times) > 1:
        epoch = epoch_seconds(start)
        if not epoch_seconds(times[0]) <= epoch <= epoch_seconds(times[-1]):
            where = getattr(db, "path", "the data")
            raise TimeSelectionError(f"--time {time}: the float would start at {start}, "
                                     f"outside the snapshots of {where} ({times[0]} .. "
                                     f"{times[-1]}); give a start within them (nothing is "
                                     "extrapolated in time)")
    return start


def run_float(db: Source, time: str | None, origin: tuple[float, float], cycles: int,
              methods: Sequence[Method], out: str,
              params: FloatParameters, dt: float = 2.0, time_interpolation: str = "linear",
              geodesy: str = "spherical", progress: Callable[[str], None] | None = None
              ) -> dict[str, Any]:
    """The ``ocean-current float`` job: one trajectory per method, CSVs, plots, separations."""

    check_dt(dt)
    start = float_start(db, time, time_interpolation)
    os.makedirs(out, exist_ok=True)
    current = open_current(db, time_interpolation, start)
    start_epoch = epoch_seconds(start)
    trajectories: dict[str, Trajectory] = {}  # by method name
    for m in methods:
        traj = simulate(current, params, origin, start_epoch, cycles, m, dt=dt, geodesy=geodesy,
                        progress=progress)
        write_csv(traj, os.path.join(out, f"float_{m}.csv"), start_epoch)
        trajectories[m] = traj
    seps = pairwise_separation(trajectories)
    summary = {
        "start": start, "origin": list(origin), "cycles": cycles, "dt_s": dt,
        "time_interpolation": time_interpolation,
        "parameters": asdict(params), "effective_mass_kg": params.effective_mass(),
        "mass_window_kg": list(params.mass_window()), "parameter_notes": params.check(),
        "dive_depth_rule": f"the lesser of {params.dive_depth_m:g} m and "
                           f"{BOTTOM_FRACTION:.0%} of the deepest level with data under the "
                           "float, re-evaluated as it drifts",
        "steady_field": current.steady,
        "methods": {m: {"cycle_ends": t.cycle_ends, "stopped": t.stopped,
                        "points": len(t.rows), "deepest_target_m": t.deepest_target}
                    for m, t in trajectories.items()},
        "separations": seps,
    }
    with open(os.path.join(out, "float_summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    summary["figures"] = float_plots(trajectories, out, attribution=attribution_for(db))
    return summary
