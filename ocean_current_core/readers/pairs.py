"""Components from two files: the eastward component in one file and the northward in
another, paired when they share grid, levels and times exactly (checked, not assumed).
HYCOM (water_u/water_v downloads, archv _3zu/_3zv files) and per-variable CMEMS downloads
(uo, vo) hold one component a file."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import netCDF4
import numpy as np

from ..errors import InputFileError
from .base import (EAST_NAMES, EAST_STANDARD_NAMES, NORTH_NAMES, NORTH_STANDARD_NAMES,
                   TIME_NAMES, X_STANDARD_NAMES, Y_STANDARD_NAMES, attr, classify, decode_times,
                   sha256_of)
from .classic import check_length


# -- components from two files -------------------------------------------------------------
# HYCOM (water_u/water_v downloads, archv _3zu/_3zv files) and per-variable CMEMS downloads
# (uo, vo) hold one component a file. Two such files are one snapshot source when they share
# their grid, levels and times exactly (checked, not assumed).
ROLE_WORDS = {"time": "times", "depth": "depth levels", "lon": "longitudes",
              "lat": "latitudes"}


def components(ds: netCDF4.Dataset, u_var: str | None, v_var: str | None
                ) -> tuple[str | None, str | None]:
    """The eastward (or grid-x) and northward (or grid-y) components a file holds, by the
    readers' rules: the names given, then standard names, then product names."""
    def find(explicit: str | None, stds: tuple[str, ...], names: tuple[str, ...]) -> str | None:
        if explicit:
            return explicit if explicit in ds.variables else None
        for std in stds:
            for n, v in ds.variables.items():
                if attr(v, "standard_name").strip().lower() == std and v.ndim >= 2:
                    return n
        return next((n for n in names if n in ds.variables and ds.variables[n].ndim >= 2),
                    None)
    return (find(u_var, EAST_STANDARD_NAMES + X_STANDARD_NAMES, EAST_NAMES),
            find(v_var, NORTH_STANDARD_NAMES + Y_STANDARD_NAMES, NORTH_NAMES))


def _values(var: Any) -> np.ndarray:
    a = np.ma.asarray(var[...])
    return np.ma.filled(a.astype(np.float64), np.nan) if a.dtype.kind in "fiu" else \
        np.asarray(np.ma.filled(a))


def _shown(var: Any, values: np.ndarray, k: int, path: str) -> str:
    """Value ``k`` of a coordinate for a message: a time decoded, else the number."""
    x = values.ravel()[k]
    text = f"{x:.10g}" if values.dtype.kind == "f" else repr(x)
    if " since " in attr(var, "units"):
        try:
            return f"{decode_times(var, np.array([x]), path)[0]} ({text})"
        except InputFileError:
            pass
    return text


def pair_difference(u_path: str, u_ds: netCDF4.Dataset, east: str, v_path: str,
                     v_ds: netCDF4.Dataset, north: str) -> str | None:
    """What keeps two one-component files from being one source (their dimensions, grid,
    levels, times, grid mapping), or None when they share them exactly."""
    uvar, vvar = u_ds.variables[east], v_ds.variables[north]
    un, vn = os.path.basename(u_path), os.path.basename(v_path)
    if uvar.dimensions != vvar.dimensions:
        return f"they are on different dimensions ({uvar.dimensions} and {vvar.dimensions})"
    dims = uvar.dimensions
    for d in dims:
        nu, nv = len(u_ds.dimensions[d]), len(v_ds.dimensions[d])
        if nu != nv:
            role = classify(u_ds, d) if d in u_ds.variables else None
            return (f"their {ROLE_WORDS.get(role or '', 'dimension')} {d!r} differ in "
                    f"number: {nu} in {un}, {nv} in {vn}")
    names = set(dims)
    mappings: set[str] = set()
    for var in (uvar, vvar):
        names |= set(attr(var, "coordinates").split())
        mappings |= set(attr(var, "grid_mapping").split(":")[0].split()[:1])
    names |= mappings
    for ds in (u_ds, v_ds):
        names |= {n for n, v in ds.variables.items() if v.ndim == 0 and n in TIME_NAMES}
        # coordinates by their attributes (HYCOM's Latitude(Y), Longitude(X)), and Date
        names |= {n for n, v in ds.variables.items() if n not in (east, north) and
                  0 < v.ndim <= 2 and set(v.dimensions) <= set(dims) and
                  classify(ds, n) is not None}
        tdims = [d for d in dims if d in ds.variables and classify(ds, d) == "time"]
        names |= {n for n, v in ds.variables.items() if n == "Date" and
                  (v.ndim == 0 or v.dimensions == tuple(tdims[:1]))}
    for n in [d for d in dims if d in names] + sorted(names - set(dims)):
        a, b = u_ds.variables.get(n), v_ds.variables.get(n)
        if a is None and b is None:
            continue
        if a is None or b is None:
            return f"{n!r} is in {un if b is None else vn} only"
        role = classify(u_ds, n)
        what = f"their {ROLE_WORDS[role]} {n!r}" if role in ROLE_WORDS else \
            f"their {n!r} {'attributes' if n in mappings else 'values'}"
        if a.dimensions != b.dimensions:
            return f"{what} are on {a.dimensions} in {un} and {b.dimensions} in {vn}"
        for key in sorted(set(a.ncattrs()) | set(b.ncattrs())):
            if key in ("units", "calendar", "positive") or n in mappings:
                x, y = attr(a, key), attr(b, key)
                if x != y:
                    return f"{what} differ: {key} {x!r} in {un}, {y!r} in {vn}"
        va, vb = _values(a), _values(b)
        if va.shape != vb.shape:
            return f"{what} differ: shape {va.shape} in {un}, {vb.shape} in {vn}"
        same = va == vb if va.dtype.kind != "f" else (va == vb) | (np.isnan(va) & np.isnan(vb))
        if not np.all(same):
            k = int(np.argmin(np.ravel(same)))
            return (f"{what} differ: at index {k} {_shown(a, va, k, u_path)} in {un}, "
                    f"{_shown(b, vb, k, v_path)} in {vn}")
    return None


class PairedDataset:
    """What a reader sees of two files holding one component each: the first file's dataset
    (its coordinates, attributes, the eastward component) with the second file's component
    added, read from the second file when it is read."""

    def __init__(self, first: netCDF4.Dataset, second: netCDF4.Dataset, name: str) -> None:
        self._first, self._second = first, second
        self.variables = {**first.variables, name: second.variables[name]}
        self.dimensions = first.dimensions

    def ncattrs(self) -> list[str]:
        """The first file's global attribute names."""
        return list(self._first.ncattrs())

    def getncattr(self, key: str) -> Any:
        """The first file's global attribute ``key``."""
        return self._first.getncattr(key)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._first, name)

    def close(self) -> None:
        """Close both files (errors on close are ignored: they were only read)."""
        for ds in (self._first, self._second):
            try:
                ds.close()
            except (RuntimeError, OSError):
                pass


class PairedFile:
    """A validated source whose eastward component is in one file and northward in another:
    to the stores an ordinary file (its snapshots ordinary snapshots); its catalog entry names
    both files (``name``, ``path``, ``sha256`` joined with "+", ``component_files``)."""

    def __init__(self, inner: Any, u_path: str, v_path: str) -> None:
        self._inner = inner
        self.u_path, self.v_path = os.path.abspath(u_path), os.path.abspath(v_path)
        inner.path = f"{self.u_path} + {self.v_path}"
        self.size_bytes = os.path.getsize(self.u_path) + os.path.getsize(self.v_path)
        self._digests: tuple[str, str] | None = None

    @property
    def inner(self) -> Any:
        """The reader's own validated file (a CurrentFile or GridFile) the pair reads through."""
        return self._inner

    @property
    def name(self) -> str:
        """Both files' base names."""
        return f"{os.path.basename(self.u_path)} + {os.path.basename(self.v_path)}"

    def _sha(self) -> tuple[str, str]:
        if self._digests is None:
            self._digests = (sha256_of(self.u_path), sha256_of(self.v_path))
        return self._digests

    def sha256(self) -> str:
        """Both files' SHA-256, joined with "+"."""
        return "+".join(self._sha())

    def grid_description(self) -> dict:
        """The reader's grid description, with the two files and their digests."""
        su, sv = self._sha()
        return {**self._inner.grid_description(), "component_files": {
            "u": {"path": self.u_path, "variable": self._inner.u_name, "sha256": su},
            "v": {"path": self.v_path, "variable": self._inner.v_name, "sha256": sv}}}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def close(self) -> None:
        """Close both files."""
        self._inner.close()

    def __enter__(self) -> PairedFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _one_component(path: str, u_var: str | None, v_var: str | None
                   ) -> tuple[str, str] | None:
    """("u" or "v", the variable) for a file holding exactly one component; None otherwise
    (both, none, or not readable: the single-file reader says why)."""
    try:
        with netCDF4.Dataset(path, "r") as ds:
            east, north = components(ds, u_var, v_var)
    except (OSError, RuntimeError, ValueError):
        return None
    if (east is None) == (north is None):
        return None
    return ("u", str(east)) if east is not None else ("v", str(north))


def _pair_by_content(paths: Sequence[str], u_var: str | None, v_var: str | None
                     ) -> tuple[list[tuple[str, ...]], set[str]]:
    """The sources the files make: each file alone, and each file holding only the eastward
    component with the one file holding only the northward that shares its grid, levels
    and times (refused when that is not one file). Also the one-component files left alone
    (no file of the other kind was given)."""
    kinds = {p: k for p in paths if (k := _one_component(p, u_var, v_var)) is not None}
    east = [p for p in paths if p in kinds and kinds[p][0] == "u"]
    north = [p for p in paths if p in kinds and kinds[p][0] == "v"]
    if not east or not north:
        return [(p,) for p in paths], set(kinds)
    var = {p: kinds[p][1] for p in kinds}
    opened: dict[str, netCDF4.Dataset] = {}
    fits: dict[str, list[str]] = {e: [] for e in east}
    differences: dict[tuple[str, str], str] = {}
    try:
        for p in east + north:
            opened[p] = netCDF4.Dataset(p, "r")
        for e in east:
            for n in north:
                d = pair_difference(e, opened[e], var[e], n, opened[n], var[n])
                if d is None:
                    fits[e].append(n)
                else:
                    differences[(e, n)] = d
    finally:
        for ds in opened.values():
            ds.close()
    by_hand = "name the pairs with --u-file F --v-file G"
    partner: dict[str, str] = {}
    for e in east:
        if len(fits[e]) > 1:
            raise InputFileError(f"{e}: holds only the eastward component and could pair with "
                                 f"{', '.join(fits[e])} (same grid, levels and times); "
                                 f"{by_hand}")
        if not fits[e] and len(north) == 1:
            n = north[0]
            raise InputFileError(f"{e} + {n}: cannot pair {var[e]!r} with {var[n]!r}: "
                                 f"{differences[(e, n)]}")
        if not fits[e]:
            raise InputFileError(
                f"{e}: holds only the eastward component {var[e]!r} and none of the files "
                "holding a northward one shares its grid, levels and times ("
                + "; ".join(f"{os.path.basename(n)}: {differences[(e, n)]}" for n in north)
                + f"); {by_hand}")
        partner[e] = fits[e][0]
    for n in north:
        takers = [e for e in east if partner.get(e) == n]
        if len(takers) > 1:
            raise InputFileError(f"{n}: holds only the northward component and could pair with "
                                 f"{', '.join(takers)} (same grid, levels and times); "
                                 f"{by_hand}")
        if not takers:
            raise InputFileError(f"{n}: holds only the northward component {var[n]!r} and no "
                                 "file holding an eastward one is left that shares its grid, "
                                 f"levels and times; {by_hand}")
    groups: list[tuple[str, ...]] = [(p, partner[p]) if p in partner else (p,) for p in paths
                                     if p not in north]
    return groups, set()


def plan_sources(paths: Sequence[str], u_var: str | None = None, v_var: str | None = None,
                 u_file: Sequence[str] | None = None, v_file: Sequence[str] | None = None
                 ) -> tuple[list[tuple[str, ...]], set[str]]:
    """The sources ingest makes of ``paths`` and the explicit pairs ``u_file``/``v_file``
    (equal lists, none of them also in ``paths``), in that order: a 1-tuple for a file read
    alone, ``(eastward file, northward file)`` for a pair (files holding one component each
    are paired when they share grid, levels and times exactly; refused when that is not one
    file). Also the one-component files left alone (no file of the other kind was given).
    Only the files' headers are read; nothing is validated beyond what pairing needs."""
    u_files, v_files = list(u_file or []), list(v_file or [])
    if len(u_files) != len(v_files):
        raise InputFileError(f"--u-file given {len(u_files)} time(s) but --v-file "
                             f"{len(v_files)}: give them in pairs (--u-file F --v-file G)")
    twice = [p for p in u_files + v_files if p in paths]
    if twice:
        raise InputFileError(f"{twice[0]}: given both as a FILE and with --u-file/--v-file")
    for path in [*paths, *u_files, *v_files]:  # a cut file is named as cut, not as unpaired
        short = check_length(path) if os.path.isfile(path) else None
        if short is not None:
            raise InputFileError(short)
    groups, alone = _pair_by_content(paths, u_var, v_var)
    return groups + list(zip(u_files, v_files)), alone
