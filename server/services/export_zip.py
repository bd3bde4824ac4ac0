"""A zip written while it is sent: each entry's compressed bytes are handed on as they appear.

``ZipSink`` is the stream a ``zipfile.ZipFile`` writes to; the writers below add an entry and yield
``sink.take()`` after every chunk, so the caller (``server/services/exports.py``) can pass the
bytes to the response and memory stays flat however large the entries are.
"""

from __future__ import annotations

import time
import zipfile
from collections.abc import Callable, Generator, Iterable, Sequence
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from server.artifacts import ArtifactStore, UnsafePathError


class ZipSink:
    """A write-only stream that collects what zipfile writes until the generator takes it."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []

    def write(self, data: bytes) -> int:
        self._chunks.append(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def take(self) -> bytes:
        data = b"".join(self._chunks)
        self._chunks.clear()
        return data


class _Counted:
    """A zip entry with the ``tell`` that Parquet's writer asks for."""

    def __init__(self, raw: Any) -> None:
        self._raw = raw
        self._position = 0
        self.closed = False

    def write(self, data: bytes) -> int:
        self._raw.write(data)
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def write_parquet(
    archive: zipfile.ZipFile,
    sink: ZipSink,
    name: str,
    schema: pa.Schema,
    chunks: Iterable[Sequence[Sequence[Any]]],
    to_record: Callable[[Sequence[Any]], dict[str, Any]],
) -> Generator[bytes, None, int]:
    """The entry ``name``: a Parquet file of ``schema`` with one row group per chunk of rows, each
    row made a record by ``to_record``; returns how many rows it wrote."""
    rows = 0
    with archive.open(name, "w", force_zip64=True) as raw:
        entry = _Counted(raw)
        with pq.ParquetWriter(entry, schema) as writer:
            for chunk in chunks:
                records = [to_record(row) for row in chunk]
                writer.write_batch(pa.RecordBatch.from_pylist(records, schema=schema))
                rows += len(records)
                yield sink.take()
    yield sink.take()
    return rows


def write_stored_files(
    archive: zipfile.ZipFile, sink: ZipSink, store: ArtifactStore, files: Iterable[tuple[str, str]]
) -> Generator[bytes, None, int]:
    """For each ``(entry_name, store_path)``, the stored file as that entry, copied in 1 MiB
    blocks; a file that is not in the store is left out. Returns how many were left out."""
    missing = 0
    for name, relative in files:
        try:
            source = store.path(relative)
        except UnsafePathError:
            source = None
        if source is None or not source.is_file():
            missing += 1
            continue
        # Stored, not deflated: float arrays hardly compress, and deflating them would cost most
        # of the export's time.
        entry = zipfile.ZipInfo(name, date_time=time.gmtime()[:6])
        entry.compress_type = zipfile.ZIP_STORED
        with open(source, "rb") as src, archive.open(entry, "w", force_zip64=True) as dst:
            while block := src.read(1 << 20):
                dst.write(block)
                yield sink.take()
    return missing
