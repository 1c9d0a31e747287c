"""Chunked archives: the Zarr backend of the source protocol (read a region at a time).

Modules: ``layout`` (the project's format and its commit protocol), ``reader`` (reading it),
``writer`` (ingest, delete, compact), ``lock`` (the writer lock), ``zarr_archive``
(:class:`ZarrArchive`: the reader with the writer's entry points), ``arco`` (published ARCO
stores, read-only)."""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from .layout import FORMAT, FORMAT_VERSION, is_archive
    from .reader import ArchiveReader
    from .zarr_archive import ZarrArchive

__all__ = ["FORMAT", "FORMAT_VERSION", "ArchiveReader", "ZarrArchive", "is_archive"]

# Each name imported from its module when first used (ocean_current_core.lazy).
__getattr__, __dir__ = lazy_names(__name__, {
    "FORMAT": ".layout",
    "FORMAT_VERSION": ".layout",
    "is_archive": ".layout",
    "ArchiveReader": ".reader",
    "ZarrArchive": ".zarr_archive",
})
