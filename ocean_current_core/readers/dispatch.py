"""The dispatcher: the formats in the order they are asked (:data:`FORMATS`; each answers
"mine / not mine" for an opened file, the regular reader last, taking what no other claims),
and the readers' entry points: one file, two files holding one component each, and every
file of an ingest (:func:`open_current_files`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from collections.abc import Set as AbstractSet
from dataclasses import replace
from typing import Any

from ..errors import InputFileError
from . import cf_grids, regular, roms
from .base import Format, open_netcdf
from .hycom import check_dates
from .options import ReaderOptions
from .pairs import PairedDataset, PairedFile, components, pair_difference, plan_sources
from .regular import CurrentFile

# Asked in this order; the first that claims a file reads it. A new format adds its
# ``FORMAT`` here (before the regular reader, which claims every file).
FORMATS: list[Format] = [roms.FORMAT, cf_grids.FORMAT, regular.FORMAT]
NO_OPTIONS = ReaderOptions()


def read_dataset(ds: Any, path: str, size: int, options: ReaderOptions) -> Any:
    """The validated file of the first format in :data:`FORMATS` that claims the open
    dataset; a format passed over first refuses the options only it takes."""
    for fmt in FORMATS:
        if fmt.claims(ds, options):
            return fmt.open(ds, path, size, options)
        if fmt.refuse_unclaimed is not None:
            fmt.refuse_unclaimed(path, options)
    raise InputFileError(f"{path}: no reader claims the file (readers: "
                         f"{', '.join(f.name for f in FORMATS)})")


def open_current_file(path: str, options: ReaderOptions = NO_OPTIONS) -> Any:
    """Open and validate a gridded u/v NetCDF file: a regular grid (:mod:`.regular`), a
    projected or curvilinear CF grid (:mod:`.cf_grids`) or ROMS/CROCO native output
    (:mod:`.roms`: a :class:`~.roms.ModelFile`), whichever claims it.

    ``options.time`` sets the snapshot time of a file with no time coordinate (or overrides the
    time of a single-step file); ``units`` overrides the velocity variables' ``units``
    attribute. ``grid`` (a model's grid file) and ``time_origin`` (the date a model's time
    counts from, where its units name none) are for ROMS/CROCO files only. ``crs`` (any pyproj
    input) is the CRS of a projected grid, over what the file says. ``time_source`` (``axis``
    or ``date``) chooses between a time axis and a HYCOM ``Date`` variable that disagree.
    """
    ds = open_netcdf(path)
    size = os.path.getsize(path)
    try:
        return check_dates(read_dataset(ds, path, size, options), path, options.time_source)
    except InputFileError:
        ds.close()
        raise
    except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
        ds.close()
        raise InputFileError(f"{path}: cannot read the file's layout ({exc})") from None


def open_paired_files(u_path: str, v_path: str,
                      options: ReaderOptions = NO_OPTIONS) -> PairedFile:
    """Open the eastward component from ``u_path`` and the northward from ``v_path`` as one
    source: each file must hold that one component only, and both must share dimensions,
    grid, levels, times (and HYCOM ``Date``) exactly; refused naming what differs. The
    options are :func:`open_current_file`'s."""
    u_var, v_var = options.u_var, options.v_var
    label = f"{u_path} + {v_path}"
    u_ds = open_netcdf(u_path)
    try:
        v_ds = open_netcdf(v_path)
    except InputFileError:
        u_ds.close()
        raise
    try:
        east, u_north = components(u_ds, u_var, v_var)
        v_east, north = components(v_ds, u_var, v_var)
        for path, have, lack, what in ((u_path, east, u_north, "eastward"),
                                       (v_path, north, v_east, "northward")):
            if have is None:
                raise InputFileError(f"{path}: no {what} velocity component to pair (no "
                                     f"standard_name or product name for it"
                                     f"{', nor --u-var/--v-var' if u_var or v_var else ''})")
            if lack is not None:
                raise InputFileError(f"{path}: holds both components ({have!r} and {lack!r}); "
                                     "only files holding one component each are paired: give "
                                     "it as an ordinary FILE")
        assert east is not None and north is not None
        if north in u_ds.variables:
            raise InputFileError(f"{label}: both files have a variable {north!r}; cannot add "
                                 f"{v_path}'s to {u_path}")
        differs = pair_difference(u_path, u_ds, east, v_path, v_ds, north)
        if differs is not None:
            raise InputFileError(f"{label}: cannot pair {east!r} with {north!r}: {differs}")
        view: Any = PairedDataset(u_ds, v_ds, north)  # a Dataset to the readers
        named = replace(options, u_var=east, v_var=north)
        for fmt in FORMATS:
            if fmt.unpaired is not None and fmt.claims(view, named):
                raise InputFileError(f"{label}: {fmt.unpaired}")
        size = os.path.getsize(u_path) + os.path.getsize(v_path)
        inner = check_dates(read_dataset(view, label, size, named), label, options.time_source)
        return PairedFile(inner, u_path, v_path)
    except BaseException as exc:
        for ds in (u_ds, v_ds):
            try:
                ds.close()
            except (RuntimeError, OSError):
                pass
        if isinstance(exc, (OSError, RuntimeError, ValueError, KeyError, IndexError)):
            raise InputFileError(f"{label}: cannot read the files' layout ({exc})") from None
        raise


def open_source_files(group: Sequence[str], alone: AbstractSet[str] = frozenset(),
                      options: ReaderOptions = NO_OPTIONS) -> Any:
    """Open and validate one source of :func:`plan_sources`: a file alone
    (:func:`open_current_file`) or a pair (:func:`open_paired_files`). A file in ``alone``
    refused for lacking a component is told that its partner could be given with it."""
    try:
        return open_current_file(group[0], options) if len(group) == 1 else \
            open_paired_files(group[0], group[1], options)
    except InputFileError as exc:
        if group[0] in alone and "velocity component" in str(exc):
            raise InputFileError(f"{exc}; or give the file holding the other component "
                                 "with it (or as --u-file F --v-file G)") from None
        raise


def open_current_files(paths: Sequence[str], options: ReaderOptions = NO_OPTIONS
                       ) -> list[CurrentFile]:
    """Open and validate every file (see :func:`open_current_file`), refusing a snapshot time
    that two of them hold. Files that hold one velocity component each are paired
    (:func:`open_paired_files`) when they share grid, levels and times; ``u_file`` and
    ``v_file`` (equal lists) name pairs explicitly. On any error every file opened so far is
    closed again."""
    groups, alone = plan_sources(paths, options.u_var, options.v_var, options.u_file,
                                 options.v_file)
    files: list[Any] = []  # CurrentFile, GridFile, ModelFile, PairedFile: one interface
    try:
        seen: dict[str, str] = {}
        for group in groups:
            f = open_source_files(group, alone, options)
            files.append(f)
            label = " + ".join(group)
            for t in f.times:
                if t in seen:
                    raise InputFileError(f"{label}: snapshot {t} is also in {seen[t]}")
                seen[t] = label
    except BaseException:
        for f in files:
            f.close()
        raise
    return files
