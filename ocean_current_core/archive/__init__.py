"""Chunked archives: the Zarr backend of the source protocol (read a region at a time)."""

from .zarr_archive import FORMAT_VERSION, ZarrArchive, is_archive

__all__ = ["FORMAT_VERSION", "ZarrArchive", "is_archive"]
