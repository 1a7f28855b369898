"""Recovering an MCAP recording that was never closed (the recorder killed, the machine
off): no summary, no footer, no ``metadata.yaml``, so rosbags cannot open it. The file's
complete records are read in order (a record cut short at the end is dropped) and written
into a new, complete bag that rosbags and ``ros2 bag`` open.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BagError

MAGIC = b'\x89MCAP0\r\n'
SCHEMA, CHANNEL, MESSAGE, CHUNK, FOOTER = 0x03, 0x04, 0x05, 0x06, 0x02


@dataclass
class Salvaged:
    """What an unclosed MCAP file holds: channels {id: (topic, msgtype)} and messages
    (channel id, log time [ns], CDR bytes) in file order."""

    channels: dict[int, tuple[str, str]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    schemas: dict[int, str] = field(default_factory=dict)
    dropped_bytes: int = 0  # a record cut short at the end (not recoverable)


def _string(b: bytes, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', b, at)
    return b[at + 4 : at + 4 + n].decode(), at + 4 + n


def _records(data: bytes, out: Salvaged, path: Path, top: bool) -> int:
    """Handle the complete records of ``data``; returns the bytes used."""
    pos = 0
    while pos + 9 <= len(data):
        op = data[pos]
        (n,) = struct.unpack_from('<Q', data, pos + 1)
        if pos + 9 + n > len(data):
            break
        rec = data[pos + 9 : pos + 9 + n]
        if op == FOOTER and top:
            return len(data)
        if op == SCHEMA:
            (sid,) = struct.unpack_from('<H', rec, 0)
            out.schemas[sid], _ = _string(rec, 2)
        elif op == CHANNEL:
            cid, sid = struct.unpack_from('<HH', rec, 0)
            topic, _ = _string(rec, 4)
            out.channels[cid] = (topic, out.schemas.get(sid, ''))
        elif op == MESSAGE:
            cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', rec, 0)
            out.messages.append((cid, log_time, bytes(rec[22:])))
        elif op == CHUNK and top:
            compression, at = _string(rec, 28)
            (size,) = struct.unpack_from('<Q', rec, at)
            body = rec[at + 8 : at + 8 + size]
            if compression:  # the replay records uncompressed
                msg = f'{path}: chunk compression {compression!r} is not supported'
                raise BagError(msg)
            _records(body, out, path, top=False)
        pos += 9 + n
    return pos


def salvage_mcap(path: Path) -> Salvaged:
    """The complete records of the MCAP file ``path`` (see the module docstring)."""
    try:
        data = path.read_bytes()
    except OSError as err:
        msg = f'Could not read {path}: {err.strerror or err}'
        raise BagError(msg) from err
    if not data.startswith(MAGIC):
        msg = f'{path} is not an MCAP file (no MCAP magic at its start)'
        raise BagError(msg)
    out = Salvaged()
    try:
        used = _records(data[len(MAGIC) :], out, path, top=True)
    except (struct.error, UnicodeDecodeError) as err:
        msg = f'{path}: a damaged record ({err})'
        raise BagError(msg) from err
    out.dropped_bytes = len(data) - len(MAGIC) - used
    return out


def recover_mcap(src: Path, dest: Path) -> tuple[int, int]:
    """Write the messages the unclosed MCAP file ``src`` holds into a new bag ``dest``
    (mcap, with metadata.yaml); returns (messages, bytes of a last record dropped)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from .bags import typestore

    got = salvage_mcap(src)
    ts = typestore()
    with Writer(dest, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {
            cid: w.add_connection(topic, msgtype, typestore=ts)
            for cid, (topic, msgtype) in sorted(got.channels.items())
        }
        n = 0
        for cid, t_ns, data in got.messages:
            if cid in conns:
                w.write(conns[cid], t_ns, data)
                n += 1
    return n, got.dropped_bytes
