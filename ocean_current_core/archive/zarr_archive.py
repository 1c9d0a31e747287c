"""The archive as callers use it: :class:`ZarrArchive`, the reader (:mod:`.reader`) with the
writer's entry points (:mod:`.writer`) beside it, so that ``ZarrArchive(path)`` opens an
archive for reading and ``ZarrArchive.ingest(path, files)`` writes one. The layout and the
commit protocol are in :mod:`.layout`."""

from __future__ import annotations

from . import writer
from .layout import DEFAULT_TILE, FORMAT, FORMAT_VERSION, archive_grid, is_archive
from .reader import ArchiveReader

__all__ = ["DEFAULT_TILE", "FORMAT", "FORMAT_VERSION", "ZarrArchive", "archive_grid",
           "is_archive"]


class ZarrArchive(ArchiveReader):
    """A Zarr archive as a current source (:class:`~.reader.ArchiveReader`): ``ZarrArchive(path)``
    opens one for reading; :meth:`ingest` writes files into one (created if missing);
    :meth:`delete` and :meth:`compact` manage its snapshots (:mod:`.writer`)."""

    ingest = staticmethod(writer.ingest)
    delete = staticmethod(writer.delete)
    compact = staticmethod(writer.compact)
