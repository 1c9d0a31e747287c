"""The header of a NetCDF-3 file (classic CDF-1, 64-bit offset CDF-2, 64-bit data CDF-5), read
from its bytes, and the length the file must have for every value it declares to be there.

netCDF-C reads the values of a classic-format file that ends early as zeros, without an error
(the file is read as if it were still being written), so a truncated file would be taken with
invented zeros. The header says exactly where each variable's data lie, so the length it needs
is known before any data is read; :func:`check_length` refuses a file shorter than that.

The layout (the NetCDF classic format specification, "File Format Specification" of the
netCDF-C documentation, version 5 for CDF-5)::

    header    = magic numrecs dim_list gatt_list var_list
    magic     = 'C' 'D' 'F' (1 | 2 | 5)
    numrecs   = NON_NEG | STREAMING (all bits set: as many records as the length holds)
    dim_list  = ABSENT | NC_DIMENSION nelems [name dim_length ...]   (length 0: the record dim)
    gatt_list = ABSENT | NC_ATTRIBUTE nelems [name nc_type nelems values(padded to 4) ...]
    var_list  = ABSENT | NC_VARIABLE nelems [name nelems [dimid ...] vatt_list nc_type vsize
                                             begin ...]

Sizes: NON_NEG (numrecs, nelems, dim_length, dimid, vsize) is 4 bytes in CDF-1/2 and 8 in
CDF-5; ``begin`` is 4 bytes in CDF-1, 8 in CDF-2/5; tags and ``nc_type`` are 4; big-endian.

A fixed-size variable's values are ``begin .. begin + product(shape) * size``. The record
variables' values are interleaved record by record: record ``r`` of a variable starts at
``begin + r * recsize``, where ``recsize`` is the sum of the record variables' per-record sizes,
each padded to 4 bytes, except when there is exactly one record variable: then its record is
not padded (netCDF-C's ``NC_computeshapes``). ``vsize`` is not used: it is redundant, and wrong
in CDF-1/2 for a variable larger than 4 GiB.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

MAGIC = b"CDF"
VERSIONS = {1: "classic (CDF-1)", 2: "64-bit offset (CDF-2)", 5: "64-bit data (CDF-5)"}
NC_DIMENSION, NC_VARIABLE, NC_ATTRIBUTE = 0x0A, 0x0B, 0x0C
# nc_type -> bytes per value: byte, char, short, int, float, double, ubyte, ushort, uint,
# int64, uint64 (the last five CDF-5 only)
TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 4, 6: 8, 7: 1, 8: 2, 9: 4, 10: 8, 11: 8}
STREAMING = {4: 0xFFFFFFFF, 8: 0xFFFFFFFFFFFFFFFF}


class HeaderError(ValueError):
    """A NetCDF-3 header that cannot be read: it ends early (``cut``) or is malformed."""

    def __init__(self, message: str, cut: bool = False, needed: int = 0) -> None:
        super().__init__(message)
        self.cut = cut
        self.needed = needed  # for a cut header: the bytes it needs at least


@dataclass(frozen=True)
class Variable:
    """One variable of the header: where its values are and how many bytes they take."""

    name: str
    shape: tuple[int, ...]  # the record dimension counted as 1
    nc_type: int
    begin: int  # byte offset of its first value
    is_record: bool

    @property
    def data_bytes(self) -> int:
        """Bytes of its values (of one record, for a record variable), without padding."""
        n = TYPE_SIZES[self.nc_type]
        for d in self.shape:
            n *= d
        return n

    @property
    def padded_bytes(self) -> int:
        """:attr:`data_bytes` rounded up to a multiple of 4 (what a record slot takes)."""
        return (self.data_bytes + 3) // 4 * 4


@dataclass(frozen=True)
class Header:
    """What the header of a NetCDF-3 file says about where its values are."""

    version: int
    numrecs: int | None  # None: STREAMING (indeterminate; the length decides)
    header_bytes: int
    variables: tuple[Variable, ...]

    @property
    def record_variables(self) -> tuple[Variable, ...]:
        """The variables along the record (unlimited) dimension, in file order."""
        return tuple(v for v in self.variables if v.is_record)

    @property
    def recsize(self) -> int:
        """Bytes of one record (every record variable's slot; one variable: unpadded)."""
        rec = self.record_variables
        if len(rec) == 1:
            return rec[0].data_bytes
        return sum(v.padded_bytes for v in rec)

    @property
    def begin_records(self) -> int:
        """Byte offset of the first record (the smallest record variable ``begin``)."""
        rec = self.record_variables
        return min(v.begin for v in rec) if rec else 0

    def end_of(self, var: Variable, records: int) -> int:
        """One past the last byte of ``var``'s values, with ``records`` records."""
        if not var.is_record:
            return var.begin + var.data_bytes
        if records == 0 or var.data_bytes == 0:
            return 0
        return var.begin + (records - 1) * self.recsize + var.data_bytes

    def records_held(self, length: int) -> int:
        """How many whole records a file of ``length`` bytes holds (every record variable's
        values of the record there)."""
        rec = [v for v in self.record_variables if v.data_bytes]
        if not rec or self.recsize == 0:
            return 0
        last = max(rec, key=lambda v: v.begin + v.data_bytes)
        n = (length - last.begin - last.data_bytes) // self.recsize + 1
        return max(0, n)

    def required_length(self, records: int | None = None) -> int:
        """Bytes the file needs for every value it declares (``records`` records; default
        the header's count): the end of the variable whose values end last."""
        n = self.numrecs if records is None else records
        ends = [self.end_of(v, n or 0) for v in self.variables]
        return max([self.header_bytes, *ends])


class _Cursor:
    """Big-endian reads from the header's bytes, refusing to read past their end."""

    def __init__(self, data: bytes, version: int) -> None:
        self.data = data
        self.pos = 0
        self.nonneg = 8 if version == 5 else 4
        self.offset = 4 if version == 1 else 8

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise HeaderError(f"the header ends inside {what} (it needs bytes {self.pos}.."
                              f"{self.pos + n})", cut=True, needed=self.pos + max(n, 0))
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def uint(self, size: int, what: str) -> int:
        return int.from_bytes(self.take(size, what), "big")

    def int32(self, what: str) -> int:
        return int(struct.unpack(">i", self.take(4, what))[0])

    def non_neg(self, what: str) -> int:
        value = self.uint(self.nonneg, what)
        if self.nonneg == 4 and value >= 1 << 31:
            raise HeaderError(f"{what} {value} is negative as a 32-bit count")
        return value

    def name(self, what: str) -> str:
        n = self.non_neg(f"the length of {what}'s name")
        raw = self.take(n, f"{what}'s name")
        self.take(-n % 4, f"{what}'s name padding")
        return raw.decode("utf-8", errors="replace")

    def list_header(self, tag: int, what: str) -> int:
        """The number of elements of a dim/att/var list (0 for ABSENT)."""
        got = self.uint(4, f"the {what} list tag")
        count = self.non_neg(f"the {what} count")
        if got == 0 and count == 0:
            return 0
        if got != tag:
            raise HeaderError(f"the {what} list has tag {got:#x}, expected {tag:#x}")
        return count

    def skip_attributes(self, where: str) -> None:
        for _ in range(self.list_header(NC_ATTRIBUTE, f"{where} attribute")):
            name = self.name(f"an attribute of {where}")
            nc_type = self.uint(4, f"the type of attribute {name!r}")
            if nc_type not in TYPE_SIZES:
                raise HeaderError(f"attribute {name!r} of {where} has unknown type {nc_type}")
            n = self.non_neg(f"the length of attribute {name!r}") * TYPE_SIZES[nc_type]
            self.take(n + (-n % 4), f"the values of attribute {name!r}")


def is_classic(path: str) -> bool:
    """Whether the file starts with a NetCDF-3 magic number (CDF-1, CDF-2 or CDF-5)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError:
        return False
    return len(head) == 4 and head[:3] == MAGIC and head[3] in VERSIONS


def read_header(path: str) -> Header:
    """Parse the header of a NetCDF-3 file; :class:`HeaderError` when it cannot be read."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        data = fh.read(1 << 16)
        while True:  # headers are usually small; read on while a large one is cut by the block
            try:
                return parse_header(data)
            except HeaderError as exc:
                if not exc.cut or len(data) >= size or exc.needed > size:
                    raise  # malformed, or what it needs is past the file's end
                data += fh.read(max(exc.needed - len(data), len(data)))


def parse_header(data: bytes) -> Header:
    """Parse a NetCDF-3 header from the file's first bytes (see the module docstring)."""
    if len(data) < 4 or data[:3] != MAGIC or data[3] not in VERSIONS:
        raise HeaderError("no NetCDF-3 magic number ('CDF' and version 1, 2 or 5)",
                          cut=len(data) < 4)
    version = data[3]
    c = _Cursor(data, version)
    c.pos = 4
    raw = c.uint(c.nonneg, "the record count")
    numrecs = None if raw == STREAMING[c.nonneg] else raw
    if numrecs is not None and c.nonneg == 4 and numrecs >= 1 << 31:
        raise HeaderError(f"the record count {numrecs} is negative as a 32-bit count")
    dims: list[tuple[str, int]] = []
    for _ in range(c.list_header(NC_DIMENSION, "dimension")):
        name = c.name("a dimension")
        dims.append((name, c.non_neg(f"the length of dimension {name!r}")))
    c.skip_attributes("the file (global)")
    variables = []
    for _ in range(c.list_header(NC_VARIABLE, "variable")):
        name = c.name("a variable")
        ndims = c.non_neg(f"the number of dimensions of {name!r}")
        ids = [c.non_neg(f"a dimension id of {name!r}") for _ in range(ndims)]
        bad = [i for i in ids if i >= len(dims)]
        if bad:
            raise HeaderError(f"variable {name!r} names dimension id {bad[0]}; the file has "
                              f"{len(dims)}")
        c.skip_attributes(f"variable {name!r}")
        nc_type = c.uint(4, f"the type of {name!r}")
        if nc_type not in TYPE_SIZES or (version != 5 and nc_type > 6):
            raise HeaderError(f"variable {name!r} has type {nc_type}, not one of the "
                              f"{VERSIONS[version]} format")
        c.non_neg(f"the size (vsize) of {name!r}")
        begin = c.uint(c.offset, f"the offset (begin) of {name!r}")
        lengths = [dims[i][1] for i in ids]
        is_record = bool(lengths) and lengths[0] == 0
        if 0 in lengths[1:]:
            raise HeaderError(f"variable {name!r}: the record dimension "
                              f"{dims[ids[lengths[1:].index(0) + 1]][0]!r} is not its first")
        shape = tuple(1 if (k == 0 and is_record) else n for k, n in enumerate(lengths))
        variables.append(Variable(name, shape, nc_type, begin, is_record))
    return Header(version, numrecs, c.pos, tuple(variables))


def check_length(path: str) -> str | None:
    """Why a NetCDF-3 file cannot be read whole, as one line naming the file: shorter than its
    header requires (the bytes present and required, the variable that is cut and the records
    complete), a header that ends early or is malformed, or a STREAMING record count (which
    netCDF-C reads as 2**32 - 1 records). ``None`` when the file holds every value it
    declares, or is not a NetCDF-3 file (HDF5 checks its own length)."""
    if not is_classic(path):
        return None
    length = os.path.getsize(path)
    try:
        header = read_header(path)
    except HeaderError as exc:
        if exc.cut:
            return (f"{path}: truncated NetCDF-3 file ({length} bytes): {exc}; the file is "
                    "incomplete: download or copy it again")
        return f"{path}: not a readable NetCDF-3 header ({exc})"
    kind = VERSIONS[header.version]
    again = "the file is incomplete: download or copy it again"
    if header.numrecs is None:
        held = header.records_held(length)
        partial = bool(header.record_variables) and \
            length > header.begin_records + held * header.recsize and \
            length > header.required_length(held)
        return (f"{path}: the {kind} header's record count is STREAMING (indeterminate: a "
                f"file still being written, or never closed), which netCDF reads as "
                f"{STREAMING[4 if header.version != 5 else 8]} records; its {length} bytes hold "
                f"{held} complete record(s) of {header.recsize} bytes"
                f"{' and part of another' if partial else ''}; {again}")
    numrecs = header.numrecs
    required = header.required_length(numrecs)
    if length >= required:
        return None
    held = min(header.records_held(length), numrecs)
    fixed_cut = [v for v in header.variables if not v.is_record and
                 header.end_of(v, numrecs) > length]
    if fixed_cut:
        v = min(fixed_cut, key=lambda x: x.begin)
        where = (f"variable {v.name!r} (bytes {v.begin}..{v.begin + v.data_bytes}) is cut"
                 + (f", and none of the {numrecs} record(s) is there" if numrecs else ""))
    else:
        v = _cut_variable(header, held, length)
        where = (f"variable {v.name!r} is cut in record {held + 1} of {numrecs} "
                 f"({held} complete)")
    return (f"{path}: truncated: {length} bytes, but its {kind} header requires {required}; "
            f"{where}; {again}")


def _cut_variable(header: Header, record: int, length: int) -> Variable:
    """The first record variable whose values of ``record`` the file does not hold."""
    rec = sorted((v for v in header.record_variables if v.data_bytes), key=lambda v: v.begin)
    for v in rec:
        if v.begin + record * header.recsize + v.data_bytes > length:
            return v
    return rec[-1]
