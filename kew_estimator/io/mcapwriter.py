# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
A chunked MCAP writer whose per-message cost is a few list operations.

:class:`McapWriter` writes the same bytes as ``mcap.writer.Writer`` with its default
options (chunked, every index, schemas and channels repeated in the summary, statistics,
summary offsets, summary CRC, no data-section CRC), which the tests check byte for byte.
The ``mcap`` library's record classes write every record except the two that occur once
per message (Message, and its MessageIndex entry), which are packed here directly.

Besides :meth:`McapWriter.add_message` it accepts messages already framed as MCAP
Message records (:meth:`McapWriter.add_framed`): the reducer's template serialiser
(:mod:`kew_estimator.io.cdrtemplate`) produces all the estimate messages of one record as
one block of bytes, which is appended to the chunk in one go.
"""
from __future__ import annotations

import struct
from collections import defaultdict
from typing import Any, Mapping, Sequence
from zlib import crc32

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics, \
    SummaryOffset


MAGIC = b'\x89MCAP0\r\n'
#: opcode, record length, channel id, sequence, log time, publish time
MESSAGE_HEADER = struct.Struct('<BQHIQQ')
_OP_MESSAGE = int(Opcode.MESSAGE)
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
#: opcode, record length, channel id, length of the entries
_MESSAGE_INDEX_HEADER = struct.Struct('<BQHI')
#: opcode, record length, start and end time, uncompressed size and CRC, compression length
_CHUNK_HEAD = struct.Struct('<BQQQQII')


def frame_message(channel_id: int, sequence: int, log_time: int, publish_time: int,
                  data: bytes) -> bytes:
    """
    Return one MCAP Message record.

    Parameters
    ----------
    channel_id, sequence, log_time, publish_time : int
        The record's fields (times in ns).
    data : bytes
        The serialised message.

    Returns
    -------
    bytes
        Opcode, length, fields and data, as ``mcap.records.Message.write`` writes them.
    """
    return MESSAGE_HEADER.pack(_OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                               publish_time) + data


#: LZ4 frame settings of lz4 chunks: independent blocks and acceleration 3 compress the
#: estimates' records ~1.6x faster than the library's defaults; on twelve 1-MB chunks of
#: a reduction, 1.91 GB/s against 1.69 at acceleration 1, for a ratio of 2.53 against
#: 2.54. Any LZ4 frame reader reads them
LZ4_OPTIONS = {'block_linked': False, 'compression_level': -3}


def _compressor(compression: str) -> Any:
    if compression == 'zstd':
        import zstandard

        return zstandard.compress
    if compression == 'lz4':
        import functools

        import lz4.frame

        return functools.partial(lz4.frame.compress, **LZ4_OPTIONS)
    if compression in ('', 'none'):
        return None
    raise ValueError(f'unknown MCAP chunk compression {compression!r}')


class McapWriter:
    """
    Write one MCAP file to a binary stream.

    Parameters
    ----------
    stream : binary file
        Destination; must support ``write`` and ``tell``.
    chunk_size : int
        A chunk is closed as soon as its uncompressed size exceeds this (bytes).
    compression : str
        ``zstd``, ``lz4`` or ``none``.
    """

    def __init__(self, stream: Any, chunk_size: int = 1 << 20,
                 compression: str = 'zstd') -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compress = _compressor(compression)
        self._compression = '' if self._compress is None else compression
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._chunk_count = 0
        self._layouts: dict[tuple, tuple[np.ndarray, list[tuple[int, list[int]]]]] = {}
        # the chunk in progress is assembled in one buffer that is kept from chunk to
        # chunk (fresh megabyte buffers cost a page fault every 4 kB)
        self._buf = bytearray(chunk_size + (1 << 16))
        self._view = memoryview(self._buf)
        self._new_chunk()

    # --- chunk in progress ---------------------------------------------------------------
    def _put(self, data: Any) -> None:
        """Copy bytes (or a C-contiguous uint8 array) to the end of the chunk's records."""
        n = data.nbytes if isinstance(data, np.ndarray) else len(data)
        end = self._size + n
        if end > len(self._buf):
            self._view.release()
            self._buf = self._buf + bytes(max(end, 2 * len(self._buf)) - len(self._buf))
            self._view = memoryview(self._buf)
        self._view[self._size:end] = data.reshape(-1) if isinstance(data, np.ndarray) else data
        self._size = end

    def _new_chunk(self) -> None:
        self._size = 0
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        # channel id -> pieces of flat [log_time, offset, log_time, offset, ...] (lists
        # from single messages, int64 arrays from batches), channels first seen first
        self._index: dict[int, list[Any]] = {}

    def _append_record(self, data: bytes) -> None:
        self._put(data)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._chunk_messages:
            return
        self._chunk_count += 1
        data = self._view[:self._size]
        packed = data if self._compress is None else self._compress(data)
        # the Chunk record as mcap.records.Chunk.write lays it out, written without
        # copying the (compressed) records into a record builder first
        comp = self._compression.encode()
        head = _CHUNK_HEAD.pack(int(Opcode.CHUNK), 32 + len(comp) + 8 + len(packed),
                                self._chunk_start, self._chunk_end, len(data),
                                crc32(data), len(comp))
        head += comp + struct.pack('<Q', len(packed))
        start = self._stream.tell()
        self._stream.write(head)
        self._stream.write(packed)
        chunk_length = len(head) + len(packed)
        index = ChunkIndex(message_start_time=self._chunk_start,
                           message_end_time=self._chunk_end, chunk_start_offset=start,
                           chunk_length=chunk_length, message_index_offsets={},
                           message_index_length=0, compression=self._compression,
                           compressed_size=len(packed), uncompressed_size=len(data))
        index_start = self._stream.tell()
        records = []
        length = 0
        for cid, pieces in self._index.items():
            index.message_index_offsets[cid] = index_start + length
            entries = np.concatenate([np.asarray(p, np.int64) for p in pieces]).astype('<u8')
            size = 8 * len(entries)
            records.append(_MESSAGE_INDEX_HEADER.pack(_OP_MESSAGE_INDEX, 6 + size, cid, size))
            records.append(entries.tobytes())
            length += _MESSAGE_INDEX_HEADER.size + size
        index.message_index_length = length
        self._stream.write(b''.join(records))
        self._chunk_indexes.append(index)
        self._new_chunk()

    # --- file structure ------------------------------------------------------------------
    def start(self, profile: str = '', library: str = '') -> None:
        """Write the magic and the Header record."""
        rb = RecordBuilder()
        Header(profile, library).write(rb)
        self._stream.write(MAGIC + rb.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record; return its id (1, 2, ...)."""
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schemas[sid] = schema
        rb = RecordBuilder()
        schema.write(rb)
        self._append_record(rb.end())
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] = {}) -> int:
        """Add a Channel record; return its id (1, 2, ...)."""
        cid = len(self._channels) + 1
        channel = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels[cid] = channel
        rb = RecordBuilder()
        channel.write(rb)
        self._append_record(rb.end())
        return cid

    # --- messages ------------------------------------------------------------------------
    def _note(self, channel_id: int, log_time: int, offset: int) -> None:
        """Account for one message at ``offset`` in the chunk (indexes, statistics)."""
        if self._message_count == 0 or log_time < self._start_time:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._message_count += 1
        self._counts[channel_id] += 1
        if self._chunk_messages == 0 or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        self._chunk_messages += 1
        pieces = self._index.get(channel_id)
        if pieces is None:
            pieces = self._index[channel_id] = [[]]
        entries = pieces[-1]
        if type(entries) is not list:
            entries = []
            pieces.append(entries)
        entries.append(log_time)
        entries.append(offset)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Append one message (same arguments as ``mcap.writer.Writer.add_message``)."""
        self._note(channel_id, log_time, self._size)
        self._append_record(frame_message(channel_id, sequence, log_time, publish_time, data))

    def add_framed(self, block: bytes, layout: Sequence[tuple[int, int, int]],
                   log_time: int) -> None:
        """
        Append consecutive, already framed Message records, all logged at ``log_time``.

        Parameters
        ----------
        block : bytes
            The records, back to back (see :func:`frame_message`).
        layout : sequence of (channel id, start, end)
            Where each record lies in ``block``, in order.
        log_time : int
            ns; the log time written in every record.
        """
        base = self._size
        if base + len(block) <= self._chunk_size:
            # the chunk cannot fill up inside the block: one append, same bytes
            for cid, start, _ in layout:
                self._note(cid, log_time, base + start)
            self._put(block)
            return
        view = memoryview(block)
        for cid, start, end in layout:     # the chunk closes somewhere in the block
            self._note(cid, log_time, self._size)
            self._append_record(bytes(view[start:end]))

    def add_framed_many(self, blocks: Any, layout: Sequence[tuple[int, int, int]],
                        log_times: Any) -> None:
        """
        Append ``k`` blocks of framed Message records that share one layout.

        The same bytes as :meth:`add_framed` called on each block in turn, with the index
        and statistics bookkeeping done for all of them at once.

        Parameters
        ----------
        blocks : ndarray of uint8, shape (k, size)
            One block per row (see :meth:`add_framed`), C-contiguous; copied here.
        layout : sequence of (channel id, start, end)
            Where each record lies in every block.
        log_times : ndarray of int, shape (k,)
            ns; the log time written in the records of each block.
        """
        k, size = blocks.shape
        lt = np.asarray(log_times, dtype=np.int64)
        done = 0
        while done < k:
            room = self._chunk_size - self._size
            # blocks that fit whole before the chunk could fill up
            fit = min(k - done, max(room, -1) // size) if size else k - done
            if fit > 0:
                self._note_many(layout, size, lt[done:done + fit])
                self._put(blocks[done:done + fit])
                done += fit
            if done < k:        # the chunk closes inside this block: record by record
                self.add_framed(blocks[done].tobytes(), layout, int(lt[done]))
                done += 1

    def _note_many(self, layout: Sequence[tuple[int, int, int]], size: int,
                   log_times: np.ndarray) -> None:
        """:meth:`_note` for every record of ``len(log_times)`` blocks at the chunk's end."""
        k = len(log_times)
        lo, hi = int(log_times.min()), int(log_times.max())
        if self._message_count == 0 or lo < self._start_time:
            self._start_time = lo
        if hi > self._end_time:
            self._end_time = hi
        if self._chunk_messages == 0 or lo < self._chunk_start:
            self._chunk_start = lo
        if hi > self._chunk_end:
            self._chunk_end = hi
        self._message_count += k * len(layout)
        self._chunk_messages += k * len(layout)
        starts, groups = self._layout_index(layout)
        # (log time, offset) of every record of every block, record-major: one record's
        # entries over the blocks are one contiguous run
        pairs = np.empty((len(starts), k, 2), np.int64)
        pairs[:, :, 0] = log_times
        pairs[:, :, 1] = starts[:, None] + (self._size + size * np.arange(k, dtype=np.int64))
        index = self._index
        for cid, cols in groups:
            self._counts[cid] += k * len(cols)
            if len(cols) == 1:
                piece = pairs[cols[0]].reshape(-1)
            else:               # a channel with several records per block: block-major
                piece = pairs[cols].transpose(1, 0, 2).reshape(-1)
            pieces = index.get(cid)
            if pieces is None:
                pieces = index[cid] = []
            pieces.append(piece)

    def _layout_index(self, layout: Sequence[tuple[int, int, int]]
                      ) -> tuple[np.ndarray, list[tuple[int, list[int]]]]:
        """Return a block layout's record starts and its records per channel (kept)."""
        key = tuple(layout)
        got = self._layouts.get(key)
        if got is None:
            groups: dict[int, list[int]] = {}
            for j, (cid, _, _) in enumerate(key):
                groups.setdefault(cid, []).append(j)
            got = (np.array([start for _, start, _ in key], dtype=np.int64),
                   list(groups.items()))
            self._layouts[key] = got
        return got

    def finish(self) -> None:
        """Close the last chunk, write the summary section and the footer."""
        self._finish_chunk()
        stream = self._stream
        rb = RecordBuilder()
        DataEnd(0).write(rb)
        stream.write(rb.end())
        summary_start = stream.tell()
        sb = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records: Sequence[Any]) -> None:
            begin = sb.count
            for r in records:
                r.write(sb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=sb.count - begin))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self._counts, chunk_count=self._chunk_count,
            message_count=self._message_count, metadata_count=0,
            message_start_time=self._start_time, message_end_time=self._end_time,
            schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, [])
        offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = crc32(summary)
        crc = crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start, offset_start), crc)
        stream.write(summary)
        rb = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(rb)
        stream.write(rb.end() + MAGIC)
