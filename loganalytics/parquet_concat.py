"""One parquet file from separately encoded parts: row groups copied as bytes, footers merged.

Encoding a row group (pyarrow, single-threaded) is the dominant cost of writing a scored file.
Encoding chunks independently, each into a small standalone parquet file (:func:`encode`),
lets that work run on several threads or on dask workers; :class:`Concatenator` then builds
the output by copying each part's column chunks verbatim and writing one footer that lists
their row groups with shifted file offsets. Pages, their CRCs and statistics are untouched, so
the result is exactly the file a reader would get from the parts' rows, in one pass of byte
copies.

A parquet file is ``PAR1 | column chunks | footer | len(footer) as u32 | PAR1`` and the footer
is a Thrift compact-protocol ``FileMetaData``. The small codec here reads it into a tree of
``(field id, type, value)`` entries and writes it back unchanged except for: the row groups
(all parts', in order), ``num_rows``, the byte offsets inside them (``RowGroup.file_offset``,
``ColumnChunk.file_offset`` and the page / index / bloom-filter offsets of
``ColumnMetaData``), the row groups' ordinals, and extra key-value metadata. Every part must
have the same schema (compared as encoded bytes); parts with page indexes are refused (their
offsets live outside the footer).

Given a ``chunk_digest`` function, a :class:`Concatenator` also digests every column chunk's
bytes as it copies them (:attr:`Concatenator.chunk_digests`), so a writer can record what a
reader must find without reading the output again.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Callable, Mapping
from typing import Any, BinaryIO

MAGIC = b"PAR1"

# Thrift compact protocol type codes.
_TRUE, _FALSE, _BYTE, _I16, _I32, _I64, _DOUBLE, _BINARY, _LIST, _SET, _MAP, _STRUCT = range(1, 13)

# Field ids (parquet.thrift).
_FMD_SCHEMA, _FMD_NUM_ROWS, _FMD_ROW_GROUPS, _FMD_KV = 2, 3, 4, 5
_RG_COLUMNS, _RG_FILE_OFFSET, _RG_ORDINAL = 1, 5, 7
_RG_NUM_ROWS = 3
_CC_FILE_OFFSET, _CC_META, _CC_OFFSET_INDEX, _CC_COLUMN_INDEX = 2, 3, 4, 6
_CMD_PATH, _CMD_COMPRESSED_SIZE, _CMD_DATA_PAGE, _CMD_DICTIONARY_PAGE = 3, 7, 9, 11
_CMD_OFFSETS = (9, 10, 11, 14)  # data_page, index_page, dictionary_page, bloom_filter offsets
_FMD_KV_KEY, _FMD_KV_VALUE = 1, 2


class ParquetPartError(ValueError):
    """A part is not a parquet file this module can merge (truncated, other schema, page index)."""


# -- Thrift compact protocol -------------------------------------------------------------------
class _Reader:
    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def byte(self) -> int:
        b = self.data[self.pos]
        self.pos += 1
        return b

    def varint(self) -> int:
        shift = result = 0
        while True:
            b = self.byte()
            result |= (b & 0x7F) << shift
            if not b & 0x80:
                return result
            shift += 7

    def zigzag(self) -> int:
        n = self.varint()
        return (n >> 1) ^ -(n & 1)

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise ParquetPartError("footer ends inside a field")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def value(self, kind: int) -> Any:
        if kind in (_TRUE, _FALSE):  # only inside containers: one byte
            return self.byte()
        if kind == _BYTE:
            return self.byte()
        if kind in (_I16, _I32, _I64):
            return self.zigzag()
        if kind == _DOUBLE:
            return self.take(8)
        if kind == _BINARY:
            return self.take(self.varint())
        if kind in (_LIST, _SET):
            head = self.byte()
            size, elem = head >> 4, head & 0x0F
            if size == 15:
                size = self.varint()
            return elem, [self.value(elem) for _ in range(size)]
        if kind == _MAP:
            size = self.varint()
            if size == 0:
                return 0, 0, []
            types = self.byte()
            kt, vt = types >> 4, types & 0x0F
            return kt, vt, [(self.value(kt), self.value(vt)) for _ in range(size)]
        if kind == _STRUCT:
            return self.struct()
        raise ParquetPartError(f"unknown thrift type {kind} in the footer")

    def struct(self) -> list[list]:
        fields, last = [], 0
        while True:
            head = self.byte()
            if head == 0:
                return fields
            kind, delta = head & 0x0F, head >> 4
            fid = last + delta if delta else self.zigzag()
            value = None if kind in (_TRUE, _FALSE) else self.value(kind)
            fields.append([fid, kind, value])
            last = fid


class _Writer:
    def __init__(self):
        self.out = bytearray()

    def varint(self, n: int) -> None:
        while True:
            if n < 0x80:
                self.out.append(n)
                return
            self.out.append((n & 0x7F) | 0x80)
            n >>= 7

    def zigzag(self, n: int) -> None:
        self.varint((n << 1) ^ (n >> 63))

    def value(self, kind: int, v: Any) -> None:
        if kind in (_TRUE, _FALSE, _BYTE):
            self.out.append(v)
        elif kind in (_I16, _I32, _I64):
            self.zigzag(v)
        elif kind == _DOUBLE:
            self.out += v
        elif kind == _BINARY:
            self.varint(len(v))
            self.out += v
        elif kind in (_LIST, _SET):
            elem, items = v
            if len(items) < 15:
                self.out.append((len(items) << 4) | elem)
            else:
                self.out.append(0xF0 | elem)
                self.varint(len(items))
            for item in items:
                self.value(elem, item)
        elif kind == _MAP:
            kt, vt, items = v
            self.varint(len(items))
            if items:
                self.out.append((kt << 4) | vt)
                for key, val in items:
                    self.value(kt, key)
                    self.value(vt, val)
        elif kind == _STRUCT:
            self.struct(v)
        else:  # pragma: no cover - the reader refuses unknown types
            raise ParquetPartError(f"unknown thrift type {kind}")

    def struct(self, fields: list[list]) -> None:
        last = 0
        for fid, kind, value in fields:
            delta = fid - last
            if 0 < delta <= 15:
                self.out.append((delta << 4) | kind)
            else:
                self.out.append(kind)
                self.zigzag(fid)
            if kind not in (_TRUE, _FALSE):
                self.value(kind, value)
            last = fid
        self.out.append(0)


def decode_footer(footer: bytes) -> list[list]:
    """The ``FileMetaData`` struct as ``[field id, type, value]`` entries (values nested likewise)."""
    reader = _Reader(footer)
    try:
        fields = reader.struct()
    except IndexError:
        raise ParquetPartError("footer ends inside a field") from None
    if reader.pos != len(footer):
        raise ParquetPartError("footer has trailing bytes")
    return fields


def encode_footer(fields: list[list]) -> bytes:
    writer = _Writer()
    writer.struct(fields)
    return bytes(writer.out)


def _field(fields: list[list], fid: int) -> list | None:
    return next((f for f in fields if f[0] == fid), None)


def _set_field(fields: list[list], fid: int, kind: int, value: Any) -> None:
    entry = _field(fields, fid)
    if entry is not None:
        entry[1], entry[2] = kind, value
    else:
        fields.append([fid, kind, value])
        fields.sort(key=lambda f: f[0])


# -- parts -------------------------------------------------------------------------------------
def split(part: bytes) -> tuple[memoryview, list[list], bytes]:
    """``(column-chunk bytes (a view, not a copy), decoded footer, raw footer)`` of a standalone
    parquet file held in memory."""
    view = memoryview(part)
    if len(view) < 12 or view[:4] != MAGIC or view[-4:] != MAGIC:
        raise ParquetPartError("not a parquet file (no PAR1 magic at both ends)")
    (length,) = struct.unpack("<I", view[-8:-4])
    if length + 12 > len(view):
        raise ParquetPartError("footer length exceeds the file")
    raw = bytes(view[-8 - length:-8])
    return view[4:-8 - length], decode_footer(raw), raw


def _shift_row_group(group: list[list], delta: int, ordinal: int) -> None:
    for entry in group:
        if entry[0] == _RG_FILE_OFFSET:
            entry[2] += delta
    if _field(group, _RG_ORDINAL) is not None:
        _set_field(group, _RG_ORDINAL, _I16, ordinal)
    for chunk in _field(group, _RG_COLUMNS)[2][1]:
        for entry in chunk:
            if entry[0] == _CC_FILE_OFFSET:
                entry[2] += delta
            elif entry[0] in (_CC_OFFSET_INDEX, _CC_COLUMN_INDEX):
                raise ParquetPartError("parts with a page index cannot be merged (its offsets are outside the footer)")
        meta = _field(chunk, _CC_META)
        if meta is not None:
            for entry in meta[2]:
                if entry[0] in _CMD_OFFSETS:
                    entry[2] += delta


def column_chunk_ranges(group: list[list]) -> list[tuple[str, int, int]]:
    """``(column path, first byte, length)`` of each column chunk of a decoded ``RowGroup``, in schema
    order: the chunk's pages from its dictionary page (if any) on, as a reader finds them."""
    out = []
    for chunk in _field(group, _RG_COLUMNS)[2][1]:
        meta = _field(chunk, _CC_META)
        if meta is None:
            raise ParquetPartError("a column chunk has no metadata")
        fields = {f[0]: f[2] for f in meta[2]}
        start = fields.get(_CMD_DICTIONARY_PAGE) or fields[_CMD_DATA_PAGE]  # the dictionary page comes first
        path = ".".join(bytes(p).decode("utf-8") for p in fields[_CMD_PATH][1])
        out.append((path, start, fields[_CMD_COMPRESSED_SIZE]))
    return out


class Concatenator:
    """Write ``PAR1``, then each appended part's column chunks, then one merged footer.

    ``out`` is a binary file object opened for writing at position 0. Parts are appended in
    the order of the rows they hold; :meth:`finish` adds key-value metadata and the footer.
    With ``chunk_digest`` (bytes -> str), :attr:`chunk_digests` holds, per output row group,
    its row count and the digest of each column chunk's bytes (schema order), and
    :attr:`columns` the column paths.
    """

    def __init__(self, out: BinaryIO, chunk_digest: Callable[[Any], str] | None = None):
        self._out = out
        self._chunk_digest = chunk_digest
        self.chunk_digests: list[tuple[int, list[str]]] = []
        self.columns: list[str] = []
        self._out.write(MAGIC)
        self._pos = len(MAGIC)
        self._head: list[list] | None = None
        self._schema: bytes | None = None
        self._groups: list[list[list]] = []
        self._rows = 0
        self.layout: list[tuple[int, int, bytes]] = []  # per part: body offset, body length, original footer

    @property
    def n_row_groups(self) -> int:
        return len(self._groups)

    def append(self, part: bytes, digests: list[tuple[int, list[str]]] | None = None) -> None:
        """Copy the row groups of ``part`` (a standalone parquet file's bytes) to the output.

        ``digests``: the part's :attr:`chunk_digests`, when they were computed elsewhere (e.g. on
        the thread that encoded it), instead of hashing here.
        """
        self._append(*split(part), digests=digests)

    def _append(self, body, footer: list[list], raw_footer: bytes, digests=None) -> None:
        schema = _field(footer, _FMD_SCHEMA)
        schema_bytes = encode_footer([schema]) if schema else b""
        if self._head is None:
            self._head, self._schema = footer, schema_bytes
        elif schema_bytes != self._schema:
            raise ParquetPartError("parts have different schemas")
        self.layout.append((self._pos, len(body), raw_footer))
        delta = self._pos - len(MAGIC)  # the part's offsets count from its own PAR1
        groups = _field(footer, _FMD_ROW_GROUPS)
        groups = groups[2][1] if groups else []
        if digests is not None and len(digests) != len(groups):
            raise ParquetPartError("digests given for another number of row groups than the part has")
        for k, group in enumerate(groups):
            if digests is not None:
                self._record_digests(group, *digests[k])
            elif self._chunk_digest is not None:
                self._digest_group(body, group)
            _shift_row_group(group, delta, len(self._groups))
            self._groups.append(group)
        rows = _field(footer, _FMD_NUM_ROWS)
        self._rows += rows[2] if rows else 0
        self._out.write(body)
        self._pos += len(body)

    def _digest_group(self, body, group: list[list]) -> None:
        """Digest the column chunks of one of a part's row groups (offsets still the part's own)."""
        ranges = column_chunk_ranges(group)
        digests = []
        for _, start, length in ranges:
            lo = start - len(MAGIC) if length else 0  # an empty chunk (no rows) has no pages, offset 0
            if lo < 0 or lo + length > len(body):
                raise ParquetPartError("a column chunk lies outside its part")
            digests.append(self._chunk_digest(body[lo:lo + length]))
        rows = _field(group, _RG_NUM_ROWS)
        self._record_digests(group, rows[2] if rows else 0, digests)

    def _record_digests(self, group: list[list], rows: int, digests: list[str]) -> None:
        if not self.columns:
            self.columns = [path for path, _, _ in column_chunk_ranges(group)]
        if len(digests) != len(self.columns):
            raise ParquetPartError("a row group's digests do not match its columns")
        self.chunk_digests.append((rows, list(digests)))

    def key_value(self) -> dict[bytes, bytes]:
        """The key-value metadata of the first part (e.g. pyarrow's ``ARROW:schema``)."""
        kv = _field(self._head or [], _FMD_KV)
        return {} if kv is None else {bytes(_field(item, _FMD_KV_KEY)[2]): bytes(_field(item, _FMD_KV_VALUE)[2])
                                      for item in kv[2][1]}

    def copy_parts(self, source: BinaryIO, layout: list[tuple[int, int, bytes]]) -> None:
        """Append parts already written by another Concatenator to ``source`` (its :attr:`layout` entries)."""
        for start, length, raw_footer in layout:
            source.seek(start)
            body = source.read(length)
            if len(body) != length:
                raise ParquetPartError("source file is shorter than its recorded parts")
            self._append(body, decode_footer(raw_footer), raw_footer)

    def finish(self, key_value: Mapping[bytes, bytes] | None = None) -> None:
        """Write the merged footer (the first part's, with every part's row groups and ``key_value`` added)."""
        if self._head is None:
            raise ParquetPartError("no parts to concatenate")
        footer = [list(f) for f in self._head]
        _set_field(footer, _FMD_NUM_ROWS, _I64, self._rows)
        _set_field(footer, _FMD_ROW_GROUPS, _LIST, (_STRUCT, self._groups))
        if key_value:
            kv = _field(footer, _FMD_KV)
            items = [] if kv is None else [item for item in kv[2][1]
                                            if _field(item, _FMD_KV_KEY)[2] not in set(key_value)]
            items += [[[_FMD_KV_KEY, _BINARY, bytes(k)], [_FMD_KV_VALUE, _BINARY, bytes(v)]]
                      for k, v in key_value.items()]
            _set_field(footer, _FMD_KV, _LIST, (_STRUCT, items))
        raw = encode_footer(footer)
        self._out.write(raw)
        self._out.write(struct.pack("<I", len(raw)))
        self._out.write(MAGIC)


def encode(table, **options) -> bytes:
    """``table`` (a pyarrow Table) as one standalone parquet file of one row group, in memory.

    ``options`` go to :class:`pyarrow.parquet.ParquetWriter` (a page index is not allowed).
    """
    import pyarrow.parquet as pq

    if options.get("write_page_index"):
        raise ValueError("parts cannot carry a page index")
    sink = io.BytesIO()
    with pq.ParquetWriter(sink, table.schema, **options) as writer:
        writer.write_table(table, row_group_size=max(1, table.num_rows))
    return sink.getvalue()


def concatenate(parts, path: str | os.PathLike, key_value: Mapping[bytes, bytes] | None = None) -> None:
    """Write the parts (bytes, in order) as one parquet file at ``path`` (not atomically: see loganalytics.atomic)."""
    with open(path, "wb") as fh:
        cat = Concatenator(fh)
        for part in parts:
            cat.append(part)
        cat.finish(key_value)


__all__ = ["Concatenator", "ParquetPartError", "column_chunk_ranges", "concatenate", "decode_footer", "encode",
           "encode_footer", "split"]
