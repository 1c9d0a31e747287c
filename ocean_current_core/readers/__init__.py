"""Readers: gridded current files as users download them, turned into validated arrays. Only
NetCDF today (``netcdf``); nothing here knows about the database."""

from .netcdf import (AxisInfo, CurrentFile, PairedFile, open_current_file, open_current_files,
                     open_source_files, plan_sources, sha256_of, velocity_factor)

__all__ = ["AxisInfo", "CurrentFile", "PairedFile", "open_current_file", "open_current_files",
           "open_source_files", "plan_sources", "sha256_of", "velocity_factor"]
