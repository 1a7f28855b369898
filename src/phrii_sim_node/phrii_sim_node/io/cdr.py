"""Bulk decoding of ROS 2 CDR messages whose layout repeats, with numpy.

A session bag holds ~10^5 messages of a few types whose layout (string contents, sequence
lengths) is the same message after message; only numbers change. Decoding each one with
rosbags costs ~80 us; here one message of each layout is walked (from the typestore's
field definitions, so a bag's own definitions are honoured) and every message with the
same bytes at the layout-deciding positions (string lengths and contents, sequence
counts) and the same length is decoded at once by gathering its numbers at the walked
offsets. Little-endian CDR only; anything else raises :class:`Unsupported` and the caller
decodes message by message.

Values are keyed by path: ``header.stamp.sec``, ``name`` (a string sequence, a tuple),
``effort`` (a float64 sequence), ``translation[1].x`` (an element of a sequence of messages).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.intp]
Text = str | tuple[str, ...]

# CDR primitive -> numpy dtype (little-endian)
PRIMITIVES = {
    'bool': '?',
    'byte': 'u1',
    'char': 'u1',
    'int8': 'i1',
    'uint8': 'u1',
    'int16': '<i2',
    'uint16': '<u2',
    'int32': '<i4',
    'uint32': '<u4',
    'int64': '<i8',
    'uint64': '<u8',
    'float32': '<f4',
    'float64': '<f8',
}
MAX_LAYOUTS = 64  # more layouts than this on one topic: per-message decoding is as fast

BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4  # rosbags Nodetype values


class Unsupported(Exception):  # noqa: N818 - a signal to the caller, not an error
    """This message cannot be decoded here (encoding, type or truncation)."""


@dataclass
class Group:
    """Messages of one layout: ``index`` (m,) their numbers on the topic; ``text`` their
    strings (the same for all of them: strings decide the layout); ``num`` path -> (m,)
    for a scalar, (m, count) for a sequence or fixed array of numbers."""

    index: IntArray
    text: dict[str, Text]
    num: dict[str, NDArray[Any]]


@dataclass
class _Layout:
    leaves: list[tuple[str, str, int, int | None]]  # path, dtype, offset, count (None: scalar)
    text: dict[str, Text]
    structural: IntArray  # byte positions whose values decide the layout
    text_span: dict[str, tuple[int, int]]  # a string sequence's bytes: [start, end)


class _Walker:
    """Walks one message's bytes by its field definitions (alignment from the payload
    start after the 4-byte encapsulation header, as rosbags does)."""

    def __init__(self, data: bytes, fielddefs: Any) -> None:
        if len(data) < 4 or data[0] != 0 or data[1] != 1:
            msg = 'not little-endian CDR'
            raise Unsupported(msg)
        self.data, self.defs, self.pos = data, fielddefs, 4
        self.leaves: list[tuple[str, str, int, int | None]] = []
        self.text: dict[str, Text] = {}
        self.text_span: dict[str, tuple[int, int]] = {}  # a string sequence's bytes
        self.structural: list[int] = []

    def _align(self, n: int) -> None:
        self.pos = 4 + -(-(self.pos - 4) // n) * n

    def _take(self, n: int) -> int:
        start = self.pos
        if start + n > len(self.data):
            msg = 'truncated'
            raise Unsupported(msg)
        self.pos += n
        return start

    def _count(self) -> int:
        self._align(4)
        at = self._take(4)
        self.structural.extend(range(at, at + 4))
        return int.from_bytes(self.data[at : at + 4], 'little')

    def _string(self) -> str:
        n = self._count()
        if n < 1:
            msg = 'string without terminator'
            raise Unsupported(msg)
        at = self._take(n)
        self.structural.extend(range(at, at + n))
        return self.data[at : at + n - 1].decode()

    def _numbers(self, path: str, prim: str, count: int | None) -> None:
        dt = np.dtype(PRIMITIVES[prim])
        self._align(min(dt.itemsize, 8))
        at = self._take(dt.itemsize * (1 if count is None else count))
        self.leaves.append((path, dt.str, at, count))

    def message(self, msgtype: str, prefix: str) -> None:
        for name, desc in self.defs[msgtype][1]:
            self.field(desc, prefix + name)

    def field(self, desc: Any, path: str) -> None:
        kind, rest = int(desc[0]), desc[1]
        if kind == NAME:
            self.message(rest, path + '.')
        elif kind == BASE:
            prim = rest[0]
            if prim == 'string':
                self.text[path] = self._string()
            elif prim in PRIMITIVES:
                self._numbers(path, prim, None)
            else:
                raise Unsupported(prim)
        elif kind in (ARRAY, SEQUENCE):
            sub, length = rest
            start = self.pos
            count = self._count() if kind == SEQUENCE else int(length)
            if int(sub[0]) == BASE and sub[1][0] == 'string':
                self.text[path] = tuple(self._string() for _ in range(count))
                self.text_span[path] = (start, self.pos)
            elif int(sub[0]) == BASE and sub[1][0] in PRIMITIVES:
                if count == 0:
                    self.leaves.append((path, np.dtype(PRIMITIVES[sub[1][0]]).str, 0, 0))
                else:
                    self._numbers(path, sub[1][0], count)
            else:
                for k in range(count):
                    self.field(sub, f'{path}[{k}]')
        else:
            raise Unsupported(str(kind))


def _layout(data: bytes, msgtype: str, fielddefs: Any) -> _Layout:
    w = _Walker(data, fielddefs)
    w.message(msgtype, '')
    return _Layout(w.leaves, w.text, np.asarray(w.structural, dtype=np.intp), w.text_span)


def string_sequence(strings: tuple[str, ...], at: int) -> bytes:
    """A CDR ``string[]`` of ``strings`` starting at byte ``at`` of a message (its
    alignment padding included, counted from the payload start as :class:`_Walker`)."""
    out = bytearray(-(at - 4) % 4) + len(strings).to_bytes(4, 'little')
    for text in strings:
        raw = text.encode()
        out += bytes(-(at + len(out) - 4) % 4) + (len(raw) + 1).to_bytes(4, 'little')
        out += raw + b'\0'
    return bytes(out)


def decode_bulk(datas: list[bytes], msgtype: str, fielddefs: Any) -> list[Group]:
    """Decode all ``datas`` (serialized messages of ``msgtype``) into layout groups.

    Raises Unsupported (the caller then decodes message by message) for big-endian or
    non-CDR data, types with wide strings, truncated messages, or too many layouts."""
    n = len(datas)
    if n == 0:
        return []
    lengths = np.fromiter((len(d) for d in datas), dtype=np.intp, count=n)
    starts = np.r_[0, np.cumsum(lengths)[:-1]].astype(np.intp)
    buf = np.frombuffer(b''.join(datas), dtype=np.uint8)
    remaining = np.arange(n, dtype=np.intp)
    groups: list[Group] = []
    while remaining.size:
        if len(groups) == MAX_LAYOUTS:
            msg = 'too many layouts'
            raise Unsupported(msg)
        r = int(remaining[0])
        lay = _layout(datas[r], msgtype, fielddefs)
        cand = remaining[lengths[remaining] == lengths[r]]
        s = lay.structural
        if s.size:
            same = buf[starts[cand][:, None] + s] == buf[starts[r] + s]
            cand = cand[same.all(axis=1)]
        num: dict[str, NDArray[Any]] = {}
        for path, dt, off, count in lay.leaves:
            size = np.dtype(dt).itemsize * (1 if count is None else count)
            raw = buf[starts[cand][:, None] + off + np.arange(size)]
            vals = raw.view(dt)  # (m, count); a C-ordered copy, so the view is valid
            num[path] = vals[:, 0] if count is None else vals
        groups.append(Group(cand, lay.text, num))
        remaining = np.setdiff1d(remaining, cand, assume_unique=True)
    return groups


def group_of(msg: Any, index: int, msgtype: str, fielddefs: Any) -> Group:
    """One message decoded by rosbags, as a group of one (the same paths as decode_bulk)."""
    text: dict[str, Text] = {}
    num: dict[str, NDArray[Any]] = {}

    def walk(obj: Any, mtype: str, prefix: str) -> None:
        for name, desc in fielddefs[mtype][1]:
            field(getattr(obj, name), desc, prefix + name)

    def field(val: Any, desc: Any, path: str) -> None:
        kind, rest = int(desc[0]), desc[1]
        if kind == NAME:
            walk(val, rest, path + '.')
        elif kind == BASE:
            if rest[0] == 'string':
                text[path] = str(val)
            else:
                num[path] = np.asarray([val], dtype=PRIMITIVES.get(rest[0]))
        else:
            sub = rest[0]
            if int(sub[0]) == BASE and sub[1][0] == 'string':
                text[path] = tuple(str(v) for v in val)
            elif int(sub[0]) == BASE:
                num[path] = np.asarray(val, dtype=PRIMITIVES.get(sub[1][0])).reshape(1, -1)
            else:
                for k, v in enumerate(val):
                    field(v, sub, f'{path}[{k}]')

    walk(msg, msgtype, '')
    return Group(np.asarray([index], dtype=np.intp), text, num)


class Template:
    """A serialized message whose numbers are rewritten in place: for publishing one
    layout (the same strings and sequence lengths) at a high rate without building a
    message object per publish. ``view(path, n)`` is a writable numpy view of ``n``
    numbers stored contiguously from the leaf ``path`` on (e.g. ``translation[0].x``
    with ``n = 3 * len(translation)``); :meth:`data` is the message to publish, and
    :meth:`data_with` the message with other strings in its last field."""

    #: encoded last fields kept per template (data_with)
    MAX_TAILS = 256

    def __init__(self, data: bytes, msgtype: str, fielddefs: Any) -> None:
        lay = _layout(data, msgtype, fielddefs)
        self.buf = bytearray(data)
        self._leaves = {path: (dt, off, count) for path, dt, off, count in lay.leaves}
        self._order = sorted((off, path, dt, count) for path, dt, off, count in lay.leaves)
        self._spans = lay.text_span
        self._tails: dict[tuple[str, tuple[str, ...]], tuple[int, bytes]] = {}

    def view(self, path: str, n: int | None = None) -> NDArray[Any]:
        """Writable view of the numbers at ``path`` (a scalar: shape (1,); a sequence of
        numbers: its count) or, with ``n``, of ``n`` numbers of one type stored back to
        back from ``path`` on (checked: no other field lies between them)."""
        dt, off, count = self._leaves[path]
        size = np.dtype(dt).itemsize
        k = (1 if count is None else count) if n is None else n
        if n is not None:
            end = off + k * size
            inside = [(o, p, d) for o, p, d, _ in self._order if off <= o < end]
            if (
                any(d != dt for _, _, d in inside)
                or sum((1 if c is None else c) for o, _, _, c in self._order if off <= o < end) != k
            ):
                msg = f'{path}: {n} numbers of {dt} are not stored back to back'
                raise Unsupported(msg)
        return np.frombuffer(self.buf, dtype=dt, count=k, offset=off)

    def data(self) -> bytes:
        """The message as it is now (a copy: the template can be written again at once)."""
        return bytes(self.buf)

    def data_with(self, path: str, strings: tuple[str, ...]) -> bytes:
        """The message as it is now with the string sequence ``path``, its last field, set
        to ``strings`` (the template itself is left as it is). Raises Unsupported where
        ``path`` is not a string sequence ending the message."""
        got = self._tails.get((path, strings))
        if got is None:
            start, end = self._spans.get(path, (0, -1))
            if end != len(self.buf):
                msg = f'{path}: not a string sequence ending the message'
                raise Unsupported(msg)
            if len(self._tails) >= self.MAX_TAILS:
                self._tails.clear()
            got = self._tails[path, strings] = (start, string_sequence(strings, start))
        start, tail = got
        return b''.join((memoryview(self.buf)[:start], tail))


class Reader:
    """Reads the numbers of messages laid out as a reference message (the same strings
    and sequence lengths: :meth:`same`) at the reference's offsets, without decoding
    the rest; ``text`` holds the strings they share."""

    def __init__(self, data: bytes, msgtype: str, fielddefs: Any) -> None:
        lay = _layout(data, msgtype, fielddefs)
        self.size = len(data)
        self.text = lay.text
        # the structural bytes as runs of consecutive positions, each with the reference's
        # bytes there: a few slice comparisons per message (a JointState of one joint: 3)
        runs: list[list[int]] = []
        for at in lay.structural.tolist():
            if runs and runs[-1][1] == at:
                runs[-1][1] = at + 1
            else:
                runs.append([at, at + 1])
        self._runs = tuple(slice(a, b) for a, b in runs)
        self._run_bytes = tuple(data[r] for r in self._runs)
        self._structural_positions = lay.structural
        self._leaves = {path: (dt, off, count) for path, dt, off, count in lay.leaves}

    def same(self, data: bytes) -> bool:
        """``data`` has the reference's layout (length, strings, sequence counts)."""
        if len(data) != self.size:
            return False
        return tuple(map(data.__getitem__, self._runs)) == self._run_bytes

    def offset(self, path: str, index: int = 0) -> tuple[str, int]:
        """(struct format, byte offset) of the number at ``path`` (``index``: in a sequence),
        for ``struct.unpack_from`` on a message that is :meth:`same`."""
        dt, off, count = self._leaves[path]
        if count is not None and not 0 <= index < count:
            msg = f'{path}[{index}] beyond its {count} numbers'
            raise IndexError(msg)
        d = np.dtype(dt)
        return '<' + d.char, off + index * d.itemsize
