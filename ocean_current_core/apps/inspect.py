"""``ocean-current inspect FILE...``: what ingest would take from each file, or why it would
refuse it, without writing anything.

The files are planned into sources as ingest plans them (:func:`plan_sources`: files holding
one velocity component each are paired by grid, levels and times, ``--u-file F --v-file G``
pairs by hand), and each source goes through the readers' own open-and-validate path
(:func:`open_source_files`, the one ingest uses: the same reader choice, the same checks, the
same one-line refusals); then every time step is read as ingest reads it (``read_step``: units
converted, invalid cells NaN, the speed check), so a source that inspect reports as taken is
one that ingest takes, and a refusal is the one ingest would print. A pair is one record
naming both files (which holds which component). Sources that are fine alone are then opened
together (:func:`open_current_files`), which refuses a snapshot time that two of them hold, as
ingest does. Nothing is written: the files are opened read-only and no store is touched.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import netCDF4
import numpy as np

from ..errors import InputFileError, OceanCurrentError
from ..readers import (PairedFile, ReaderOptions, open_current_files, open_source_files,
                       plan_sources, velocity_factor)

READERS = {
    "CurrentFile": "regular CF (1-D longitude/latitude axes)",
    "GridFile": "projected or curvilinear CF (2-D positions)",
    "ModelFile": "ROMS/CROCO native (C-grid, s-levels)",
}
FILL_ATTRIBUTES = ("_FillValue", "missing_value", "valid_min", "valid_max", "valid_range",
                   "scale_factor", "add_offset")


def _plain(value: Any) -> Any:
    """An attribute's value as JSON can hold it."""
    a = np.asarray(value)
    if a.dtype.kind in "SU":
        return str(value)
    if a.size == 1:
        x = a.ravel()[0].item()
        if a.dtype == np.float32:  # as the file writes it (-1e34, not -9.999999790214768e33)
            x = float(f"{x:.7g}")
        return x if not isinstance(x, float) or np.isfinite(x) else str(x)
    return [_plain(x) for x in a.ravel()]


def _range(a: np.ndarray) -> dict[str, Any]:
    finite = a[np.isfinite(a)]
    return {"min": float(finite.min()) if finite.size else None,
            "max": float(finite.max()) if finite.size else None}


def _variable_facts(path: str, names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Dimensions, shape, type and fill/packing attributes of the named variables (the header
    only; read-only)."""
    out: dict[str, dict[str, Any]] = {}
    with netCDF4.Dataset(path, "r") as ds:
        for name in names:
            var = ds.variables[name]
            out[name] = {"dimensions": list(var.dimensions), "shape": list(var.shape),
                         "dtype": str(var.dtype),
                         **{k: _plain(var.getncattr(k)) for k in FILL_ATTRIBUTES
                            if k in var.ncattrs()}}
    return out


def _axes(f: Any, kind: str, facts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Names, sizes and ranges of the horizontal and vertical axes as the reader took them."""
    if kind == "CurrentFile":
        return {role: {"variable": a.variable, "dimension": a.dim, "units": a.units,
                       "descending_in_file": a.flip, "size": int(np.size(a.values)),
                       **_range(np.asarray(a.values))}
                for role, a in f.axes.items() if role != "time"}
    dims = facts[f.u_name]["dimensions"]
    shape = dict(zip(dims, facts[f.u_name]["shape"]))
    ny, nx = f.lon.shape
    x, y = ("xi_rho", "eta_rho") if kind == "ModelFile" else (dims[-1], dims[-2])
    out = {"lon": {"dimension": x, "size": int(nx), **_range(f.lon)},
           "lat": {"dimension": y, "size": int(ny), **_range(f.lat)},
           "u_dimensions": {d: int(n) for d, n in shape.items()}}
    if kind == "ModelFile":  # positions at rho points; u and v are brought there
        out["lon"]["variable"], out["lat"]["variable"] = "lon_rho", "lat_rho"
    return out


def _levels(f: Any, kind: str) -> dict[str, Any]:
    if kind == "ModelFile":
        depth = f.step_depth(0)
        return {"kind": "s-levels", "count": int(f.s_rho.size), "Vtransform": f.vtransform,
                "hc_m": f.hc, "s_rho": [float(x) for x in f.s_rho],
                "depth_m_first_step": _range(depth), "held_above": f.held_above}
    return {"kind": "depths", "count": int(f.depth.size),
            "depths_m": [float(x) for x in f.depth]}


def _grid(f: Any, kind: str) -> dict[str, Any]:
    if kind == "CurrentFile":
        return {"type": "regular longitude/latitude", "crs": "geographic (degrees)"}
    if kind == "GridFile":
        return {"type": "projected" if f.crs_record else "curvilinear",
                "crs": f.mapping, "components": "grid-relative (rotated to east/north)"
                if f.grid_relative else "eastward/northward"}
    return {"type": "curvilinear C-grid", "crs": "none (lon_rho/lat_rho positions)",
            "components": "along xi/eta (rotated to east/north by angle)",
            "grid_file": f.grid_path,
            "water_fraction_mask_rho": float(np.mean(f.mask_rho))}


def describe(f: Any, u_path: str | None = None, v_path: str | None = None) -> dict[str, Any]:
    """What ingest takes from an opened, validated file, from its layout (nothing of the
    velocity data read yet). For a :class:`PairedFile` each component also names its file
    (``u_path``/``v_path`` as given, else the pair's own)."""
    paired = isinstance(f, PairedFile)
    kind = type(f.inner if paired else f).__name__
    if paired:
        files = {"east": u_path or f.u_path, "north": v_path or f.v_path}
        facts = {**_variable_facts(files["east"], [f.u_name]),
                 **_variable_facts(files["north"], [f.v_name])}
    else:
        facts = _variable_facts(f.path, [f.u_name, f.v_name])
    components = {}
    for role, name, units in (("east", f.u_name, f.u_units), ("north", f.v_name, f.v_units)):
        components[role] = {"variable": name, **({"file": files[role]} if paired else {}),
                            "units": units,
                            "factor_to_m_s": velocity_factor(units, f"{f.path}: {name!r}"),
                            **facts[name]}
    return {
        "reader": READERS.get(kind, kind), "reader_class": kind,
        "components": components, "axes": _axes(f, kind, facts), "grid": _grid(f, kind),
        "levels": _levels(f, kind),
        "times": {"count": len(f.times), "first": f.times[0], "last": f.times[-1],
                  "snapshots": list(f.times)},
        "catalog_grid": f.grid_description(),
        "size_bytes": f.size_bytes, "synthetic": f.synthetic,
    }


def validity(f: Any) -> dict[str, Any]:
    """Every time step read as ingest reads it, and the fraction of valid cells in each (a
    step that ingest would refuse raises its :class:`InputFileError`)."""
    steps = []
    for i, time in enumerate(f.times):
        u, _ = f.read_step(i)
        valid = int(np.isfinite(u).sum())
        if valid == 0:  # ingest's own rule (store and archive): a snapshot with no valid cell
            raise InputFileError(f"{f.path}: every velocity of snapshot {time} is invalid "
                                 f"(fill value, NaN or land) in {f.u_name!r}/{f.v_name!r}")
        steps.append({"time": time, "valid_cells": valid, "cells": int(u.size),
                      "valid_fraction": valid / u.size})
    fractions = [s["valid_fraction"] for s in steps]
    return {"min_fraction": min(fractions), "max_fraction": max(fractions),
            "per_snapshot": steps}


def inspect_files(paths: Sequence[str], options: ReaderOptions | None = None
                  ) -> list[dict[str, Any]]:
    """One record per source ingest would make of ``paths`` and the pairs ``u_file``/``v_file``
    (a file, or two files holding one component each): ``taken`` with what ingest would take,
    or ``refused`` with the line ingest would print. Nothing is written."""
    options = options or ReaderOptions()
    u_file, v_file = options.u_file, options.v_file
    planned: tuple[tuple[str, ...], str] | None = None
    try:
        groups, alone = plan_sources(paths, options.u_var, options.v_var, u_file, v_file)
    except InputFileError as exc:
        # ingest refuses the whole command here; inspect describes each file alone and
        # reports the refusal on the file it names (a refusal naming none is the command's)
        groups, alone = [(p,) for p in paths] + list(zip(u_file or [], v_file or [])), set()
        message = str(exc)
        named = [g for g in groups if message.startswith((f"{g[0]}:", f"{g[0]} + "))]
        if not named:
            raise
        planned = (named[0], message)
    records: list[dict[str, Any]] = []
    for group in groups:
        record: dict[str, Any] = {"file": " + ".join(group)}
        if len(group) == 2:
            record["files"] = {"east": group[0], "north": group[1]}
        record["taken"] = False
        try:
            with open_source_files(group, alone, options) as f:
                record.update(describe(f, *group) if len(group) == 2 else describe(f))
                record["validity"] = validity(f)
            record["taken"] = True
        except OceanCurrentError as exc:
            record["refused"] = str(exc)
        if planned is not None and group == planned[0]:
            record["taken"], record["refused"] = False, planned[1]
        records.append(record)
    taken = [(g, r) for g, r in zip(groups, records) if r["taken"]]
    if len(taken) > 1:  # together, as ingest opens them: a time two sources hold is refused
        explicit = list(zip(u_file or [], v_file or []))
        together = [p for g, _ in taken if g not in explicit for p in g]
        mine = [g for g, _ in taken if g in explicit]
        try:
            pairs = replace(options, u_file=tuple(g[0] for g in mine),
                            v_file=tuple(g[1] for g in mine))
            for f in open_current_files(together, pairs):
                f.close()
        except OceanCurrentError as exc:
            message = str(exc)
            culprit = next((r for _, r in taken if message.startswith(f"{r['file']}:")),
                           taken[-1][1])
            culprit["taken"] = False
            culprit["refused"] = message
    return records


def _fmt(x: Any) -> str:
    return "?" if x is None else f"{x:.6g}"


def format_text(records: list[dict[str, Any]]) -> str:
    """The records for a person: a block per source (a file, or a pair of files)."""
    lines: list[str] = []
    for r in records:
        lines.append(f"{r['file']}: would be {'taken' if r['taken'] else 'REFUSED'}")
        if "files" in r:
            lines.append(f"  files       east from {r['files']['east']}; north from "
                         f"{r['files']['north']}")
        if not r["taken"]:
            lines.append(f"  refused     {r['refused']}")
            if "reader" not in r:
                lines.append("")
                continue
        lines.append(f"  reader      {r['reader']}")
        for role, c in r["components"].items():
            fill = ", ".join(f"{k} {v}" for k, v in c.items() if k in FILL_ATTRIBUTES)
            lines.append(f"  {role:<11} {c['variable']} {c['dtype']} {tuple(c['dimensions'])} "
                         f"[{c['units']}] x {c['factor_to_m_s']:g} -> m/s"
                         f"{'; ' + fill if fill else ''}")
        for role, a in r["axes"].items():
            if role == "u_dimensions":
                continue
            name = a.get("variable") or "-"
            lines.append(f"  {role:<11} {name} (dim {a['dimension']}): {a['size']}, "
                         f"{_fmt(a['min'])} .. {_fmt(a['max'])}"
                         f"{' ' + a['units'] if a.get('units') else ''}"
                         f"{' (descending in the file)' if a.get('descending_in_file') else ''}")
        g = r["grid"]
        lines.append(f"  grid        {g['type']}; CRS {g['crs']}"
                     f"{'; components ' + g['components'] if 'components' in g else ''}"
                     f"{'; grid file ' + str(g['grid_file']) if g.get('grid_file') else ''}")
        lv = r["levels"]
        if lv["kind"] == "s-levels":
            d = lv["depth_m_first_step"]
            lines.append(f"  levels      {lv['count']} s-levels (Vtransform {lv['Vtransform']}, "
                         f"hc {lv['hc_m']:g} m), {_fmt(d['min'])} .. {_fmt(d['max'])} m at the "
                         f"first step{'' if lv['held_above'] else '; not the model top level'}")
        else:
            shown = ", ".join(f"{x:g}" for x in lv["depths_m"][:12])
            more = " ..." if lv["count"] > 12 else ""
            lines.append(f"  levels      {lv['count']} depth(s), m: {shown}{more}")
        t = r["times"]
        lines.append(f"  times       {t['count']} snapshots, {t['first']} .. {t['last']}"
                     if t["count"] > 1 else f"  times       1 snapshot, {t['first']}")
        if 1 < t["count"] <= 12:
            lines.append(f"              {', '.join(t['snapshots'])}")
        v = r.get("validity")
        if v is not None:
            cells = v["per_snapshot"][0]["cells"]
            water = r["grid"].get("water_fraction_mask_rho")
            lines.append(f"  valid cells {100 * v['min_fraction']:.1f}% .. "
                         f"{100 * v['max_fraction']:.1f}% of {cells} per snapshot"
                         f"{f' (mask_rho water {100 * water:.1f}%)' if water is not None else ''}")
        lines.append("")
    return "\n".join(lines).rstrip("\n")
