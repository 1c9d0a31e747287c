"""Chunked archives: the Zarr backend of the source protocol (read a region at a time).

Modules: ``layout`` (the project's format and its commit protocol), ``reader`` (reading it),
``writer`` (ingest, delete, compact), ``lock`` (the writer lock), ``zarr_archive``
(:class:`ZarrArchive`: the reader with the writer's entry points), ``arco`` (published ARCO
stores, read-only)."""

from .layout import FORMAT, FORMAT_VERSION, is_archive
from .reader import ArchiveReader
from .zarr_archive import ZarrArchive

__all__ = ["FORMAT", "FORMAT_VERSION", "ArchiveReader", "ZarrArchive", "is_archive"]
