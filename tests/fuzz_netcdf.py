"""Fuzzed NetCDF (issue 14): cases as JSON-able dicts, files built from them, ingested into a
copy of a database in a worker subprocess, checked against netCDF4's own reading.

A case says what to write (grid sizes, axis values, dimension order, time units and calendar,
velocity units, dtype, special values) and how to mutate it (descending, duplicate or NaN axis
values, zero-length dimensions, missing attributes, truncated bytes, bit flips). The worker
(``python tests/fuzz_netcdf.py``) reads one case a line on stdin and answers one line on
stdout, so that a crash inside libnetcdf/HDF5 kills the worker, not the campaign; the parent
(``Campaign``) restarts it, with a timeout per case, and keeps the reproducer of every case
that fails.

The property, for every case: either the ingest succeeds and the new snapshots equal the
reference (netCDF4's reading of the file, units converted, axes sorted, cells with a
non-finite component removed, to float32 precision), or it raises an ``OceanCurrentError``
whose message is one line and the database is byte for byte what it was. Anything else
(another exception, a crash, a hang, a mismatch) is a failure.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

UNITS = {"m s-1": 1.0, "m/s": 1.0, "cm/s": 0.01, "cm s-1": 0.01, "mm s-1": 0.001}
TIME_UNITS = ["days since 2000-01-01", "hours since 1950-01-01 00:00:00",
              "seconds since 2020-01-01T00:00:00Z", "days since 0001-01-01",
              "months since 2000-01-01", "fortnights", "days since 2000-13-45"]
CALENDARS = ["standard", "gregorian", "proleptic_gregorian", "noleap", "365_day", "360_day",
             "julian", "all_leap", "martian", None]
VEL_UNITS = list(UNITS) + ["knots", "furlongs/fortnight", "", None]


# --------------------------------------------------------------------------------- building
def build(case: dict, path: str) -> str:
    """Write the case's file at ``path`` (then its byte mutations)."""
    import netCDF4

    rng = np.random.default_rng(case["seed"])
    n = dict(zip(("time", "depth", "lat", "lon"), case["shape"]))
    axes = {
        "lon": case["lon0"] + case["dlon"] * np.arange(n["lon"]),
        "lat": case["lat0"] + case["dlat"] * np.arange(n["lat"]),
        "depth": np.cumsum(np.r_[0.0, rng.uniform(1, 50, max(n["depth"] - 1, 0))])[:n["depth"]],
        "time": case["t0"] + case["dt"] * np.arange(n["time"]),
    }
    for name, how in case.get("axis_mutations", {}).items():
        a = axes[name]
        if a.size == 0:
            continue
        if how == "descending":
            axes[name] = a[::-1].copy()
        elif how == "duplicate" and a.size > 1:
            a[1] = a[0]
        elif how == "nan":
            a[rng.integers(a.size)] = np.nan
    shape = tuple(n[d] for d in ("time", "depth", "lat", "lon"))
    data = {c: rng.normal(0, 0.5, shape) for c in ("u", "v")}
    for special in case.get("specials", []):
        if data["u"].size:
            c = special["component"]
            flat = data[c].reshape(-1)
            flat[rng.integers(flat.size)] = special["value"]
    order = case["order"]
    perm = [("time", "depth", "lat", "lon").index(d) for d in order]
    with netCDF4.Dataset(path, "w") as ds:
        for d in order:
            ds.createDimension(d, None if (d == "time" and case.get("unlimited")) else n[d])
        attrs = {"lon": {"units": "degrees_east", "standard_name": "longitude"},
                 "lat": {"units": "degrees_north", "standard_name": "latitude"},
                 "depth": {"units": "m", "positive": "down", "standard_name": "depth"},
                 "time": {"units": case["time_units"], "standard_name": "time"}}
        if case["calendar"] is not None:
            attrs["time"]["calendar"] = case["calendar"]
        for name in case.get("drop_attrs", []):
            var, _, attr = name.partition(".")
            attrs.get(var, {}).pop(attr, None)
        for d in order:
            var = ds.createVariable(d, "f8", (d,))
            for k, v in attrs[d].items():
                var.setncattr(k, v)
            var[:] = axes[d]
        dtype = case["dtype"]
        for c, std in (("u", "eastward_sea_water_velocity"),
                       ("v", "northward_sea_water_velocity")):
            kw = {"fill_value": case["fill"]} if case.get("fill") is not None else {}
            var = ds.createVariable(c, dtype, tuple(order), **kw)
            if case["vel_units"] is not None and f"{c}.units" not in case.get("drop_attrs", []):
                var.units = case["vel_units"]
            if f"{c}.standard_name" not in case.get("drop_attrs", []):
                var.standard_name = std
            if dtype == "i2":
                var.scale_factor = 0.001
                var.add_offset = 0.0
            arr = np.transpose(data[c], perm)
            if dtype == "i2":
                arr = np.clip(arr, -30.0, 30.0)
            var[:] = np.ma.masked_invalid(arr) if dtype == "i2" else arr
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        for offset in case.get("flips", []):
            fh.seek(int(offset * size) % max(size, 1))
            b = fh.read(1)
            if b:
                fh.seek(-1, 1)
                fh.write(bytes([b[0] ^ (1 << (int(offset * 1e6) % 8))]))
        if case.get("truncate") is not None:
            fh.truncate(int(case["truncate"] * size))
    return path


# -------------------------------------------------------------------------------- reference
def _velocity(ds, standard_name: str, name: str):
    for var in ds.variables.values():
        if getattr(var, "standard_name", None) == standard_name:
            return var
    return ds[name]


def reference(path: str, order: list[str]) -> list[tuple]:
    """netCDF4's reading of the file, per time step (in ascending time): lon, lat, depth
    ascending, u and v (depth, lat, lon) in m/s with NaN where either is not finite, the time
    as ISO 8601 (None where cftime cannot give a Gregorian one). Written without the project's
    reader: the roles of the dimensions are those the case wrote, by position."""
    import cftime
    import netCDF4

    out = []
    with netCDF4.Dataset(path) as ds:
        u_var = _velocity(ds, "eastward_sea_water_velocity", "u")
        v_var = _velocity(ds, "northward_sea_water_velocity", "v")
        dims = u_var.dimensions
        fu, fv = UNITS[u_var.units.strip()], UNITS[v_var.units.strip()]
        u = np.ma.filled(np.ma.asarray(u_var[:]).astype(np.float64), np.nan) * fu
        v = np.ma.filled(np.ma.asarray(v_var[:]).astype(np.float64), np.nan) * fv
        perm = [order.index(d) for d in ("time", "depth", "lat", "lon")]
        u, v = np.transpose(u, perm), np.transpose(v, perm)
        ax = {d: np.asarray(ds[dims[order.index(d)]][:], dtype=np.float64)
              for d in ("time", "depth", "lat", "lon")}
        tvar = ds[dims[order.index("time")]]
        raw = ax["lon"]  # as written: kept when monotonic, else unwrapped across 180/360
        if raw.size > 1 and not (np.all(np.diff(raw) > 0) or np.all(np.diff(raw) < 0)):
            ax["lon"] = np.unwrap(raw, period=360.0)
        for k, d in enumerate(("time", "depth", "lat", "lon")):
            idx = np.argsort(ax[d], kind="stable")
            ax[d] = ax[d][idx]
            u, v = np.take(u, idx, axis=k), np.take(v, idx, axis=k)
        bad = ~(np.isfinite(u) & np.isfinite(v))
        u[bad] = np.nan
        v[bad] = np.nan
        lon = ax["lon"]
        lon = lon - lon[0] + ((lon[0] + 180.0) % 360.0 - 180.0)
        try:
            dates = cftime.num2date(ax["time"], tvar.units, getattr(tvar, "calendar",
                                                                    "standard"),
                                    only_use_cftime_datetimes=True)
            iso = [f"{d.year:04d}-{d.month:02d}-{d.day:02d}T{d.hour:02d}:{d.minute:02d}:"
                   f"{d.second:02d}Z" if d.microsecond == 0 else None
                   for d in np.atleast_1d(dates)]
        except Exception:
            iso = [None] * u.shape[0]
        for t in range(u.shape[0]):
            out.append((lon, ax["lat"], ax["depth"], u[t], v[t], iso[t]))
    return out


# ------------------------------------------------------------------------------- one case
def digest(path: str) -> str:
    """The database's bytes after folding any committed WAL content into it: equal digests
    mean the same database byte for byte (a rolled-back write leaves nothing to fold)."""
    import sqlite3
    conn = sqlite3.connect(path)
    try:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        conn.close()
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def check_case(case: dict, template: str, work: str) -> dict:
    """Build, ingest into a copy of ``template``, check the property (module docstring)."""
    from ocean_current_core import CurrentDatabase
    from ocean_current_core.errors import OceanCurrentError

    os.makedirs(work, exist_ok=True)
    nc = os.path.join(work, "case.nc")
    db = os.path.join(work, "case.db")
    for p in (nc, db, db + "-wal", db + "-shm"):
        if os.path.exists(p):
            os.remove(p)
    try:
        build(case, nc)
    except Exception as exc:  # the builder could not write it: not a case of ours
        return {"result": "unbuildable", "message": f"{type(exc).__name__}: {exc}"[:200]}
    shutil.copyfile(template, db)
    with CurrentDatabase(db) as d:
        known = set(d.times())
    before = digest(db)
    try:
        with CurrentDatabase(db) as d:
            d.ingest([nc])
            new = sorted(set(d.times()) - known)
            snaps = [d.snapshot(t) for t in new]
    except OceanCurrentError as exc:
        msg = str(exc)
        after = digest(db)
        if "\n" in msg or not msg.strip():
            return {"result": "fail", "message": f"not one line: {msg!r}"}
        if after != before:
            return {"result": "fail", "message": f"database changed by a refused ingest: {msg}"}
        return {"result": "refused", "message": msg}
    except Exception as exc:
        return {"result": "fail", "message": f"{type(exc).__name__} escaped: {exc}"}
    try:
        ref = reference(nc, case["order"])
    except Exception as exc:
        return {"result": "fail", "message": f"ingested, but netCDF4 reads it differently: "
                f"{type(exc).__name__}: {exc}"}
    if any(np.nanmax(np.abs(np.r_[r[3].ravel(), r[4].ravel(), 0.0])) > 100.0 for r in ref):
        return {"result": "fail", "message": "ingested a file with speeds above 100 m/s"}
    if len(ref) != len(snaps):
        return {"result": "fail", "message": f"ingested {len(snaps)} new snapshot(s), the file "
                f"has {len(ref)} time step(s)"}
    gregorian = case["calendar"] in (None, "standard", "gregorian", "proleptic_gregorian")
    for k, (t, (_, _, _, _, _, iso)) in enumerate(zip(new, ref)):
        if gregorian and iso is not None and t != iso:
            return {"result": "fail", "message": f"step {k}: time {t}, netCDF4/cftime {iso}"}
    for k, (s, (lon, lat, depth, u, v, _)) in enumerate(zip(snaps, ref)):
        for name, a, b in (("lon", s.lon, lon), ("lat", s.lat, lat), ("depth", s.depth, depth)):
            if a.shape != b.shape or not np.allclose(a, b, rtol=0, atol=1e-6):
                return {"result": "fail", "message": f"step {k}: {name} axis differs"}
        for name, a, b in (("u", s.u, u), ("v", s.v, v)):
            if not np.array_equal(np.isnan(a), np.isnan(b)):
                return {"result": "fail", "message": f"step {k}: invalid cells of {name} differ"}
            f = ~np.isnan(b)
            if not np.allclose(a[f], b[f], rtol=2e-7, atol=1e-30):
                return {"result": "fail", "message": f"step {k}: values of {name} differ"}
    return {"result": "ok", "message": f"{len(snaps)} snapshot(s)"}


# ---------------------------------------------------------------------------- the campaign
class Campaign:
    """Runs cases in a worker subprocess (restarted after a crash or a hang), counts results,
    keeps reproducers of failures under ``keep``."""

    def __init__(self, template: str, work: str, keep: str, timeout_s: float = 30.0) -> None:
        self.template, self.work, self.keep, self.timeout_s = template, work, keep, timeout_s
        self.counts: dict[str, int] = {}
        self.messages: dict[str, int] = {}
        self.failures: list[dict] = []
        self.proc: subprocess.Popen | None = None
        self.started = time.monotonic()

    def _start(self) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, os.path.abspath(__file__), self.template,
                                 self.work], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True, bufsize=1)

    def run(self, case: dict) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self.proc = self._start()
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(case) + "\n")
        self.proc.stdin.flush()
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        ready = sel.select(self.timeout_s)
        sel.close()
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            hung = self.proc.poll() is None
            self.proc.kill()
            self.proc.wait()
            rc = self.proc.returncode
            self.proc = None
            res = {"result": "fail", "message": f"hang (> {self.timeout_s:g} s)" if hung
                   else f"worker crashed (exit {rc})"}
        else:
            res = json.loads(line)
        self.counts[res["result"]] = self.counts.get(res["result"], 0) + 1
        if res["result"] == "refused":
            key = normalise(res["message"])
            self.messages[key] = self.messages.get(key, 0) + 1
        if res["result"] == "fail":
            self._keep(case, res)
        return res

    def _keep(self, case: dict, res: dict) -> None:
        os.makedirs(self.keep, exist_ok=True)
        k = len(self.failures)
        with open(os.path.join(self.keep, f"case_{k}.json"), "w") as fh:
            json.dump({"case": case, "result": res}, fh, indent=1)
        try:
            build(case, os.path.join(self.keep, f"case_{k}.nc"))
        except Exception:
            pass
        self.failures.append({"case": case, **res})

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def summary(self) -> dict:
        return {"cases": sum(self.counts.values()), "counts": self.counts,
                "distinct_messages": len(self.messages),
                "messages": dict(sorted(self.messages.items(), key=lambda kv: -kv[1])),
                "failures": len(self.failures), "seconds": time.monotonic() - self.started}


def normalise(message: str) -> str:
    """A refusal's message with the file's path and numbers taken out: its kind."""
    import re
    message = re.sub(r"/\S+\.nc", "FILE", message)
    message = re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "N", message)
    return message[:160]


def worker(template: str, work: str) -> int:
    for line in sys.stdin:
        case = json.loads(line)
        res = check_case(case, template, work)
        sys.stdout.write(json.dumps(res) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(worker(sys.argv[1], sys.argv[2]))
