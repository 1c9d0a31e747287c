"""Readers: gridded current files as users download them, turned into validated arrays. Only
NetCDF today; nothing here knows about the database.

Modules: ``base`` (the opened file, units, times, the shared checks, :class:`~.base.Format`),
one per format (``regular``: regular CF longitude/latitude grids; ``cf_grids``: projected and
curvilinear CF grids; ``roms``: ROMS/CROCO native output), ``classic`` (NetCDF-3 headers and
the length they require), ``hycom`` (HYCOM's ``Date`` beside the time axis), ``pairs`` (u and
v from two files), ``options`` (:class:`ReaderOptions`) and ``dispatch`` (the formats in the
order they are asked, and the entry points).
"""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from .base import AxisInfo, Format, sha256_of, velocity_factor
    from .dispatch import (FORMATS, open_current_file, open_current_files, open_paired_files,
                           open_source_files, read_dataset)
    from .options import ReaderOptions
    from .pairs import PairedFile, plan_sources
    from .regular import CurrentFile

__all__ = ["FORMATS", "AxisInfo", "CurrentFile", "Format", "PairedFile", "ReaderOptions",
           "open_current_file", "open_current_files", "open_paired_files", "open_source_files",
           "plan_sources", "read_dataset", "sha256_of", "velocity_factor"]

# Each name imported from its module when first used (ocean_current_core.lazy).
__getattr__, __dir__ = lazy_names(__name__, {
    "AxisInfo": ".base",
    "Format": ".base",
    "sha256_of": ".base",
    "velocity_factor": ".base",
    "FORMATS": ".dispatch",
    "open_current_file": ".dispatch",
    "open_current_files": ".dispatch",
    "open_paired_files": ".dispatch",
    "open_source_files": ".dispatch",
    "read_dataset": ".dispatch",
    "ReaderOptions": ".options",
    "PairedFile": ".pairs",
    "plan_sources": ".pairs",
    "CurrentFile": ".regular",
})
