"""The messages of some topics of one MCAP file, read in one pass over its records.

rosbags opens every bag and checks it (connections, types, summary). Its message
generator then yields one message at a time through Python: 0.60 s for a 136 s session at
1 kHz (182 242 messages), where one pass over the file's records takes 0.23 s (the same
messages, in the same order, on every MCAP bag of the repository). :func:`read_topics` is
that pass over the file rosbags has just opened: records in chunks (uncompressed, or
decompressed by rosbags' own function) and outside them; each topic's messages in
log-time order, ties in file order, as rosbags yields them. Anything else (a chunk of the
wrong size or checksum, a record cut short) raises :class:`UnreadError`, and the caller
reads the file with rosbags, whose errors name what is wrong.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

MAGIC = b'\x89MCAP0\r\n'
OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER = 0x04, 0x05, 0x06, 0x02
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MESSAGE = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct('<QQQI')  # start, end, uncompressed size, uncompressed crc


class UnreadError(Exception):
    """The file is not one this pass reads (rosbags reads it instead)."""


def _chunk(data: bytes, compression: str, size: int, crc: int) -> bytes:
    """A chunk's records, decompressed and checked as rosbags does it."""
    if compression:
        try:
            from rosbags.rosbag2.storage_mcap import decompress
        except ImportError as err:  # pragma: no cover - rosbags moved it: rosbags reads
            raise UnreadError(f'{compression} chunk') from err
        try:
            return bytes(decompress(data, compression, size, crc))
        except Exception as err:  # rosbags' ReaderError, or the decompressor's own
            raise UnreadError(f'chunk: {err}') from err
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise UnreadError('chunk size or checksum')
    return data


def read_topics(path: Path, topics: set[str]) -> dict[str, list[tuple[int, bytes]]]:
    """{topic: [(log time [ns], message bytes)]} of ``topics`` in the MCAP file ``path``."""
    buf = path.read_bytes()
    if buf[:8] != MAGIC:
        raise UnreadError('magic')
    channels: dict[int, str] = {}
    seen: set[int] = set()
    found: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}

    def records(data: bytes | memoryview, pos: int, end: int) -> None:
        while pos < end:
            op = data[pos]
            (length,) = _U64.unpack_from(data, pos + 1)
            body, pos = pos + 9, pos + 9 + length
            if pos > end:
                raise UnreadError('record past the end')
            if op == OP_MESSAGE:
                cid, _, log_time, _ = _MESSAGE.unpack_from(data, body)
                topic = channels.get(cid)
                if topic is None:
                    if cid not in seen:
                        raise UnreadError('message before its channel')
                    continue
                found[topic].append((log_time, bytes(data[body + 22 : pos])))
            elif op == OP_CHANNEL:
                (cid,) = _U16.unpack_from(data, body)
                (n,) = _U32.unpack_from(data, body + 4)
                topic = bytes(data[body + 8 : body + 8 + n]).decode()
                seen.add(cid)
                if topic in found:
                    channels[cid] = topic
            elif op == OP_CHUNK:
                _, _, size, crc = _CHUNK.unpack_from(data, body)
                (n,) = _U32.unpack_from(data, body + 28)
                compression = bytes(data[body + 32 : body + 32 + n]).decode()
                (rec_len,) = _U64.unpack_from(data, body + 32 + n)
                start = body + 40 + n
                if start + rec_len > pos:
                    raise UnreadError('chunk past its record')
                raw = _chunk(bytes(data[start : start + rec_len]), compression, size, crc)
                records(memoryview(raw), 0, len(raw))
            elif op == OP_FOOTER:
                return

    try:
        records(memoryview(buf), 8, len(buf) - 8)
    except (struct.error, IndexError, UnicodeDecodeError) as err:
        raise UnreadError(str(err)) from err
    for items in found.values():
        items.sort(key=lambda m: m[0])  # stable: ties stay in file order
    return found
