"""Readers: gridded current files as users download them, turned into validated arrays. Only
NetCDF today (``netcdf``); nothing here knows about the database."""

from .netcdf import (AxisInfo, CurrentFile, open_current_file, open_current_files, sha256_of,
                     velocity_factor)

__all__ = ["AxisInfo", "CurrentFile", "open_current_file", "open_current_files", "sha256_of",
           "velocity_factor"]
