"""Rebuilding a bag from what is intact in its MCAP file(s) (``python -m pendulum_ros recover``).

An MCAP file is a sequence of self-delimiting records (opcode, content length, content; MCAP
spec); the recorder's messages sit in Chunk records, one closed and flushed every
``flush_period``. :func:`recover` walks the records in file order and keeps every chunk whose
structure checks out: the chunk's fields add up to its record length, it decompresses to its
stated size (and CRC, where the writer stored one: rosbags writes 0, none), the records inside
tile it exactly, each message names a channel the file defines, lies within the chunk's time
range and decodes as its type (CDR). A record that fails is damage: the scan resumes at the
next chunk that checks out, and the bytes in between are reported (:class:`Skipped`: offsets,
bytes, the log times of the last kept message before and the first after). A file that ends
inside a record (the recorder was killed while writing it) is :class:`Unfinished`, the expected
end of a killed recording, not damage.

The new bag carries the topics' QoS (``offered_qos_profiles``) and the recorder's counters
(``custom_data``: ``pendulum_ros.lost`` ...) over from the bag's ``metadata.yaml``, else from
the MCAP file's own ``rosbag2`` metadata record and channel records, and is marked
``pendulum_ros.recovered``. Damage that keeps every record's structure (a changed number
inside a message) cannot be seen without a CRC and is copied as it is.
"""

from __future__ import annotations

import json
import shutil
import struct
from bisect import bisect_left
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from .bag import BagError, message_writer, new_writer

MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")  # opcode, content length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE_FIXED = _MESSAGE.size
_COMPRESSIONS = (b"", b"zstd", b"lz4")
_FOOTER_RECORD = 9 + 20  # opcode, length, summary start, summary offset start, crc
_DATA_END_RECORD = 9 + 4
#: The keys this module adds to the recovered bag's custom_data
RECOVERED, RECOVERED_FROM, RECOVERED_SKIPPED = (
    "pendulum_ros.recovered",
    "pendulum_ros.recovered_from",
    "pendulum_ros.recovered_skipped",
)
RECOVERED_UNFINISHED, RECOVERED_LOST = "pendulum_ros.recovered_unfinished", "pendulum_ros.recovered_lost_per_topic"


class _Damaged(Exception):
    """A record at hand does not check out (the message says why)."""


@dataclass(frozen=True)
class Skipped:
    """Bytes ``[start, end)`` of an MCAP file that were not recovered, and why."""

    file: str
    start: int
    end: int
    reason: str
    t_before: float | None = None  # log time [s] of the last message kept before it, in file order (None: none)
    t_after: float | None = None  # ... of the first kept after it (None: none)
    missing: bool = True  # messages may be missing there (False: an index record, rebuilt)
    t_message: float | None = None  # log time [s] of the one message skipped (a message that does not decode)

    @property
    def bytes(self) -> int:
        return self.end - self.start

    def describe(self) -> str:
        before = "the start" if self.t_before is None else f"the last message kept before it ({self.t_before:.3f} s)"
        after = "the end" if self.t_after is None else f"the first after it ({self.t_after:.3f} s)"
        what = f"missing: what was recorded between {before} and {after}"
        if self.t_message is not None:
            what = f"missing: that message, stamped {self.t_message:.3f} s"
        elif not self.missing:
            what = "no message missing"
        return f"skipped bytes {self.start}..{self.end} ({self.bytes} bytes) of {self.file}: {self.reason}; {what}"

    def as_dict(self) -> dict[str, Any]:
        keys = ("file", "start", "end", "bytes", "reason", "t_before", "t_after", "missing", "t_message")
        return {k: getattr(self, k) for k in keys}


@dataclass(frozen=True)
class Unfinished:
    """The record a killed recorder was writing: from ``start`` to the end of the file."""

    file: str
    start: int
    bytes: int
    t_before: float | None = None  # log time [s] of the last message kept

    def describe(self) -> str:
        last = "" if self.t_before is None else f"; nothing after {self.t_before:.3f} s"
        return (
            f"{self.file} ends {self.bytes} bytes into a record at byte {self.start} "
            f"(the recorder was killed while writing it): not recoverable{last}"
        )


@dataclass
class Recovery:
    """What :func:`recover` wrote and what it could not."""

    out: Path
    messages: int
    first: float  # log time [s] of the first message kept
    last: float
    per_topic: dict[str, int]  # messages kept
    skipped: list[Skipped] = field(default_factory=list)
    unfinished: list[Unfinished] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)  # messages read but not kept, per reason
    expected: dict[str, int] | None = None  # per topic, as the original bag counted them
    qos_from: dict[str, str] = field(default_factory=dict)  # topic -> where its QoS came from
    custom_data: dict[str, str] = field(default_factory=dict)  # as written into the new bag

    @property
    def damaged(self) -> bool:
        """Anything beyond a killed recorder's unfinished tail was not recovered."""
        return bool(self.skipped or self.dropped)

    @property
    def lost_per_topic(self) -> dict[str, int] | None:
        if self.expected is None:
            return None
        return {t: n - self.per_topic.get(t, 0) for t, n in self.expected.items() if n > self.per_topic.get(t, 0)}

    def summary(self) -> str:
        damage = [f"{len(self.skipped)} region(s) skipped"] if self.skipped else []
        damage += [f"{sum(self.dropped.values())} message(s) dropped"] if self.dropped else []
        line = f"recovered {self.messages} messages ({self.first:.3f} s to {self.last:.3f} s) into {self.out}"
        return line + (f"; DAMAGED: {', '.join(damage)}" if damage else "")

    def details(self) -> list[str]:
        """Lines after the summary: unfinished tails, what was carried over."""
        lines = [u.describe() for u in self.unfinished]
        sources = sorted(set(self.qos_from.values()))
        lines.append("QoS per topic from " + (", ".join(sources) if sources else "nowhere (no topic)"))
        counters = {k: v for k, v in self.custom_data.items() if not k.startswith("pendulum_ros.recovered")}
        lines.append(
            "counters carried: " + ", ".join(f"{k}={v}" for k, v in counters.items())
            if counters
            else "no counters survived (a killed recorder writes them only when it closes the bag)"
        )
        return lines

    def damage(self, limit: int = 10) -> list[str]:
        """One line per region skipped (at most ``limit``), the messages dropped and lost."""
        lines = [s.describe() for s in self.skipped[:limit]]
        if len(self.skipped) > limit:
            lines.append(f"... and {len(self.skipped) - limit} more skipped regions ({RECOVERED_SKIPPED} lists all)")
        lines += [f"dropped {n} messages: {why}" for why, n in self.dropped.items()]
        lost = self.lost_per_topic
        if lost:
            total = sum(self.expected.values()) if self.expected else 0
            lines.append(
                f"lost {sum(lost.values())} of the {total} messages the bag counted: "
                + ", ".join(f"{t} {n}" for t, n in lost.items())
            )
        return lines


@dataclass
class _Msg:
    channel: int
    t: int  # log time [ns]
    data: memoryview
    offset: int  # byte offset of the message's record (its chunk's, if compressed)
    end: int
    rel: int  # offset of its record among its chunk's records (the message index's offset)


@dataclass
class _ChunkContent:
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    messages: list[_Msg] = field(default_factory=list)
    bad: list[tuple[int, int, str]] = field(default_factory=list)  # start, end, why: definitions skipped
    start: int = 0  # the chunk's time range [ns]
    end: int = 0


class _Scanner:
    """One MCAP file, walked record by record (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.raw = path.read_bytes()
        except OSError as exc:
            raise BagError(f"{path}: cannot read: {exc.strerror}") from None
        self.n = len(self.raw)
        self.closed = self.n >= 16 and self.raw[-8:] == MAGIC  # a closed file ends with the magic
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.messages: list[_Msg] = []
        self.skips: list[tuple[int, int, str, int, bool]] = []  # start, end, why, messages before, missing
        self.unfinished: tuple[int, int] | None = None
        self.metadata: dict[str, str] = {}
        self.stats: dict[int, int] | None = None
        self.chunks = 0
        self.tail_start: int | None = None  # the DataEnd record, when the file's end is intact
        self._index: dict[int, list[tuple[int, int]]] = {}  # the last chunk's (t, rel) per channel
        self._chunk_at: dict[int, tuple[int, int, int]] = {}  # chunk offset -> length, start, end time

    def run(self) -> _Scanner:
        self._read_summary()
        pos: int | None = 8
        if self.raw[:8] != MAGIC:
            pos = self._resync(0, "the file does not start with the MCAP magic")
        while pos is not None and pos < self.n:
            pos = self._step(pos)
        return self

    def _step(self, pos: int) -> int | None:
        """Read the record at ``pos``; the offset of the next one to read (None: done)."""
        if pos + 9 > self.n:
            return self._resync(pos, "the file ends inside a record's head", cut=True)
        op, length = _RECORD.unpack_from(self.raw, pos)
        end = pos + 9 + length
        if end > self.n:
            return self._resync(pos, f"a record at byte {pos} claims {length} bytes, past the end", cut=True)
        try:
            if op == 0x06:
                self._commit(pos, end, self._chunk(pos, end))
            elif op == 0x05:
                self.messages.append(self._top_message(pos, end))
            else:
                rec = _parse(op, self.raw[pos + 9 : end])
                self._note(rec)
                why = self._index_mismatch(rec)
                if why:
                    self.skips.append((pos, end, why, len(self.messages), False))
        except _Damaged as exc:
            return self._resync(pos, str(exc))
        if op == 0x02:  # the footer: the magic must follow and end the file
            return None if end + 8 == self.n and self.closed else self._resync(end, "bytes after the footer")
        return end

    def _commit(self, pos: int, end: int, got: _ChunkContent) -> None:
        self.schemas.update(got.schemas)
        self.channels.update(got.channels)
        self.skips += [(a, b, why, len(self.messages), True) for a, b, why in got.bad]
        self.messages += got.messages
        self.chunks += 1
        self._index = {}
        for m in got.messages:
            self._index.setdefault(m.channel, []).append((m.t, m.rel))
        self._chunk_at[pos] = (end - pos, got.start, got.end)

    def _index_mismatch(self, rec: Any) -> str:
        """Why an index record disagrees with the chunks read ("" if it agrees or is no index)."""
        kind = type(rec).__name__
        if kind == "MessageIndex" and self._index.get(rec.channel_id) != list(rec.records):
            return f"a message index of channel {rec.channel_id} does not match its chunk (rebuilt)"
        if kind == "ChunkIndex":
            at = rec.chunk_start_offset
            if at in self._chunk_at:
                if self._chunk_at[at] != (rec.chunk_length, rec.message_start_time, rec.message_end_time):
                    return f"the chunk index of the chunk at byte {at} does not match it (rebuilt)"
            elif not any(s[0] == at for s in self.skips):
                return f"a chunk index names no chunk (byte {at}; rebuilt)"
        return ""

    def _resync(self, pos: int, reason: str, cut: bool = False) -> int | None:
        """Damage at ``pos``: resume at the next chunk that checks out (or the intact tail)."""
        nxt = self._next_chunk(pos + 1)
        if nxt is None and self.tail_start is not None and self.tail_start > pos:
            nxt = self.tail_start
        if nxt is None and cut and not self.closed:
            self.unfinished = (pos, self.n - pos)
            return None
        self.skips.append((pos, self.n if nxt is None else nxt, reason, len(self.messages), True))
        return nxt

    def _next_chunk(self, start: int) -> int | None:
        raw, i = self.raw, start
        limit = self.tail_start if self.tail_start is not None and self.tail_start > start else self.n
        while True:
            i = raw.find(b"\x06", i, limit)
            if i < 0:
                return None
            if self._looks_like_chunk(i):
                try:
                    self._chunk(i, i + 9 + _RECORD.unpack_from(raw, i)[1])
                    return i
                except _Damaged:
                    pass
            i += 1

    def _looks_like_chunk(self, i: int) -> bool:
        """The cheap checks of a chunk record's head at ``i`` (before parsing it whole)."""
        raw = self.raw
        if i + 9 + _CHUNK_HEAD.size + 8 > self.n:
            return False
        length = _RECORD.unpack_from(raw, i)[1]
        if i + 9 + length > self.n:
            return False
        _, _, usize, _, clen = _CHUNK_HEAD.unpack_from(raw, i + 9)
        at = i + 9 + _CHUNK_HEAD.size
        if clen > 4 or raw[at : at + clen] not in _COMPRESSIONS or at + clen + 8 > self.n:
            return False
        (dlen,) = struct.unpack_from("<Q", raw, at + clen)
        return _CHUNK_HEAD.size + clen + 8 + dlen == length and (clen > 0 or dlen == usize)

    def _chunk(self, pos: int, end: int) -> _ChunkContent:
        """The schemas, channels and messages of the chunk record ``[pos, end)``; _Damaged if it
        does not check out (the module docstring lists the checks)."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk
        from mcap.stream_reader import CRCValidationError, get_chunk_data_stream

        payload = self.raw[pos + 9 : end]
        stream = ReadDataStream(BytesIO(payload))
        try:
            chunk = Chunk.read(stream)
        except Exception as exc:  # noqa: BLE001 - mcap raises struct/Unicode/EndOfFile errors on bad bytes
            raise _Damaged(f"the chunk at byte {pos} does not parse ({type(exc).__name__})") from None
        if stream.count != len(payload) or chunk.compression.encode() not in _COMPRESSIONS:
            raise _Damaged(f"the chunk at byte {pos} has inconsistent lengths or compression")
        try:
            body_stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            body = body_stream.read(size) if size else b""
        except CRCValidationError:
            raise _Damaged(f"the chunk at byte {pos} fails its CRC") from None
        except Exception as exc:  # noqa: BLE001 - the decompressors' own error types
            raise _Damaged(f"the chunk at byte {pos} does not decompress ({type(exc).__name__})") from None
        if len(body) != chunk.uncompressed_size:
            raise _Damaged(f"the chunk at byte {pos} holds {len(body)} bytes, not {chunk.uncompressed_size}")
        base = end - len(body) if not chunk.compression else None  # the records' offset in the file
        return self._chunk_records(pos, body, chunk, base)

    def _chunk_records(self, pos: int, body: bytes, chunk: Any, base: int | None) -> _ChunkContent:
        """The records inside a chunk: they must tile it and every message check out (else
        _Damaged); a type or channel definition that does not parse is skipped alone."""
        t0, t1 = chunk.message_start_time, chunk.message_end_time
        got = _ChunkContent(start=t0, end=t1)
        view, p, size = memoryview(body), 0, len(body)
        while p < size:
            if p + 9 > size:
                raise _Damaged(f"the records inside the chunk at byte {pos} do not add up to its size")
            op, length = _RECORD.unpack_from(body, p)
            q = p + 9 + length
            if q > size:
                raise _Damaged(f"a record inside the chunk at byte {pos} runs past the chunk's end")
            at, to = (pos, pos + 9 + len(body)) if base is None else (base + p, base + q)
            if op == 0x05:
                if length < _MESSAGE_FIXED:
                    raise _Damaged(f"a message inside the chunk at byte {pos} is too short")
                cid, _, t, _ = _MESSAGE.unpack_from(body, p + 9)
                if not t0 <= t <= t1:
                    raise _Damaged(f"a message's log time lies outside the range of its chunk at byte {pos}")
                got.messages.append(_Msg(cid, t, view[p + 9 + _MESSAGE_FIXED : q], at, to, p))
            elif op in (0x03, 0x04):
                try:
                    rec = _parse(op, body[p + 9 : q])
                    (got.schemas if op == 0x03 else got.channels)[rec.id] = rec
                except _Damaged as exc:
                    got.bad.append((at, to, f"{exc} (inside the chunk at byte {pos})"))
            else:
                raise _Damaged(f"a record of type 0x{op:02x} inside the chunk at byte {pos}")
            p = q
        return got

    def _top_message(self, pos: int, end: int) -> _Msg:
        """A message record outside any chunk (an unchunked file)."""
        if end - pos - 9 < _MESSAGE_FIXED:
            raise _Damaged(f"the message at byte {pos} is too short")
        cid, _, t, _ = _MESSAGE.unpack_from(self.raw, pos + 9)
        return _Msg(cid, t, memoryview(self.raw)[pos + 9 + _MESSAGE_FIXED : end], pos, end, pos)

    def _note(self, rec: Any) -> None:
        """Keep what a record outside the chunks tells: definitions, the rosbag2 metadata, counts."""
        kind = type(rec).__name__
        if kind in ("Schema", "Channel"):
            (self.schemas if kind == "Schema" else self.channels)[rec.id] = rec
        elif kind == "Metadata" and rec.name == "rosbag2":
            self.metadata = rec.metadata
        elif kind == "Statistics":
            self.stats = dict(rec.channel_message_counts)

    def _read_summary(self) -> None:
        """Definitions, counts and the rosbag2 metadata from the summary section, when the end of
        the file (footer, magic) is intact: what a damaged data section then still leaves."""
        fpos = self.n - 8 - _FOOTER_RECORD
        if not self.closed or fpos < 8 or _RECORD.unpack_from(self.raw, fpos) != (0x02, 20):
            return
        summary_start = struct.unpack_from("<Q", self.raw, fpos + 9)[0]
        data_end = (summary_start or fpos) - _DATA_END_RECORD
        if 8 <= data_end <= self.n - _DATA_END_RECORD and _RECORD.unpack_from(self.raw, data_end) == (0x0F, 4):
            self.tail_start = data_end
        pos = summary_start if 8 <= summary_start < fpos else fpos
        while pos < fpos:
            op, length = _RECORD.unpack_from(self.raw, pos)
            try:
                rec = _parse(op, self.raw[pos + 9 : pos + 9 + length])
            except _Damaged:
                return
            self._note(rec)
            if type(rec).__name__ == "MetadataIndex" and rec.name == "rosbag2":
                self._read_metadata(rec.offset, rec.length)
            pos += 9 + length

    def _read_metadata(self, offset: int, length: int) -> None:
        if offset + length <= self.n and length >= 9 and _RECORD.unpack_from(self.raw, offset)[0] == 0x0C:
            try:
                self._note(_parse(0x0C, self.raw[offset + 9 : offset + length]))
            except _Damaged:
                pass


def _parse(op: int, payload: bytes) -> Any:
    """The mcap library's record of type ``op`` from its content; _Damaged unless it parses and
    uses its content exactly."""
    from mcap import records as r
    from mcap.data_stream import ReadDataStream

    kinds = {
        0x01: r.Header,
        0x02: r.Footer,
        0x03: r.Schema,
        0x04: r.Channel,
        0x07: r.MessageIndex,
        0x08: r.ChunkIndex,
        0x09: r.Attachment,
        0x0A: r.AttachmentIndex,
        0x0B: r.Statistics,
        0x0C: r.Metadata,
        0x0D: r.MetadataIndex,
        0x0E: r.SummaryOffset,
        0x0F: r.DataEnd,
    }
    kind = kinds.get(op)
    if kind is None:
        raise _Damaged(f"a record of unknown type 0x{op:02x}")
    stream = ReadDataStream(BytesIO(payload))
    try:
        rec = kind.read(stream)
    except Exception as exc:  # noqa: BLE001 - mcap raises struct/Unicode/EndOfFile errors on bad bytes
        raise _Damaged(f"a {kind.__name__} record does not parse ({type(exc).__name__})") from None
    if stream.count != len(payload):
        raise _Damaged(f"a {kind.__name__} record does not fill its length")
    if op == 0x03 and rec.encoding in ("ros2msg", "ros2idl"):
        try:
            rec.data.decode("utf-8")
        except UnicodeDecodeError:
            raise _Damaged(f"the definition of {rec.name} is not text") from None
    return rec


def mcap_files(bag: Path) -> list[Path]:
    """The MCAP files of ``bag`` (a bag folder or one .mcap file); BagError naming what is wrong."""
    if not bag.exists():
        raise BagError(f"{bag}: no such bag")
    if bag.is_dir():
        files = sorted(bag.glob("*.mcap"))
        if not files:
            raise BagError(f"{bag}: no .mcap file to recover (recover rebuilds MCAP bags)")
        return files
    try:
        with open(bag, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise BagError(f"{bag}: cannot read: {exc.strerror}") from None
    if head != MAGIC and bag.suffix != ".mcap":
        raise BagError(f"{bag}: not a bag folder or an MCAP file")
    return [bag]


def original_metadata(bag: Path, scans: list[_Scanner]) -> tuple[dict[str, Any], str]:
    """The bag's rosbag2 metadata (``rosbag2_bagfile_information``) and where it came from:
    metadata.yaml when it reads, else the first MCAP file's rosbag2 record, else empty."""
    import yaml

    meta_file = (bag if bag.is_dir() else bag.parent) / "metadata.yaml"
    try:
        info = yaml.safe_load(meta_file.read_text())["rosbag2_bagfile_information"]
        if isinstance(info, dict):
            return info, "metadata.yaml"
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        pass
    for scan in scans:
        text = scan.metadata.get("serialized_metadata")
        try:
            info = yaml.safe_load(text) if text else None
        except yaml.YAMLError:
            info = None
        if isinstance(info, dict):
            return info, "the MCAP metadata record"
    return {}, ""


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list
    qos_from: str


def _topics(scan: _Scanner, meta: dict[str, Any], meta_from: str) -> dict[int, _Topic]:
    """Channel id -> topic, type and QoS (metadata first, then the channel record's own)."""
    from rosbags.rosbag2.metadata import parse_qos

    listed = {
        t["topic_metadata"]["name"]: t["topic_metadata"]
        for t in meta.get("topics_with_message_count") or []
        if isinstance(t, dict) and isinstance(t.get("topic_metadata"), dict)
    }
    out = {}
    for cid, ch in scan.channels.items():
        entry = listed.get(ch.topic, {})
        schema = scan.schemas.get(ch.schema_id)
        msgtype = schema.name if schema is not None else entry.get("type")
        if not msgtype:
            continue
        qos, src = [], ""
        for profiles, where in (
            (entry.get("offered_qos_profiles"), meta_from),
            (ch.metadata.get("offered_qos_profiles"), "the MCAP channel records"),
        ):
            try:
                qos = parse_qos(profiles) if profiles else []
            except Exception:  # noqa: BLE001 - rosbags' ReaderError on a damaged profile
                qos = []
            if qos:
                src = where
                break
        out[cid] = _Topic(ch.topic, msgtype, qos, src)
    return out


def _expected(meta: dict[str, Any], scans: list[_Scanner], topics: list[dict[int, _Topic]]) -> dict[str, int] | None:
    """Messages per topic the original bag counted: its metadata, else the MCAP statistics."""
    listed = meta.get("topics_with_message_count")
    if listed:
        try:
            return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in listed}
        except (KeyError, TypeError, ValueError):
            pass
    if all(s.stats is not None for s in scans):
        counts: dict[str, int] = {}
        for scan, tops in zip(scans, topics):
            for cid, n in (scan.stats or {}).items():
                if cid in tops:
                    counts[tops[cid].name] = counts.get(tops[cid].name, 0) + n
        return counts
    return None


def _keep(
    scan: _Scanner, tops: dict[int, _Topic], ts: Any, dropped: dict[str, int]
) -> tuple[list[int], list[tuple[int, str]]]:
    """Indices of ``scan``'s messages that decode as their topic's type, and (index, why) of each
    one that does not; messages whose channel or type is unknown are counted in ``dropped``."""
    from rosbags.serde import SerdeError

    kept: list[int] = []
    bad: list[tuple[int, str]] = []
    for i, m in enumerate(scan.messages):
        top = tops.get(m.channel)
        if top is None or top.msgtype not in ts.fielddefs:
            why = (
                f"on channel {m.channel} of {scan.path.name}, whose definition did not survive"
                if top is None
                else f"of type {top.msgtype} on {top.name}, unknown to the typestore"
            )
            dropped[why] = dropped.get(why, 0) + 1
            continue
        try:
            ts.deserialize_cdr(m.data, top.msgtype)
        except (SerdeError, KeyError, IndexError, ValueError):
            bad.append((i, f"a {top.name} message does not decode as {top.msgtype}"))
            continue
        kept.append(i)
    return kept, bad


def _timed(scan: _Scanner, kept: list[int], bad: list[tuple[int, str]]) -> tuple[list[Skipped], Unfinished | None]:
    """The scan's skipped regions (and messages) and unfinished tail, with the log times of the
    kept messages around them."""
    times = [scan.messages[i].t * 1e-9 for i in kept]

    def region(start: int, end: int, reason: str, pos: int, missing: bool = True, t: float | None = None) -> Skipped:
        k = bisect_left(kept, pos)  # kept messages read before the region
        t0, t1 = times[k - 1] if k else None, times[k] if k < len(times) else None
        return Skipped(scan.path.name, start, end, reason, t0, t1, missing, t)

    regions = [region(*skip) for skip in scan.skips]
    for i, why in bad:
        m = scan.messages[i]
        regions.append(region(m.offset, m.end, why, i, True, m.t * 1e-9))
    regions.sort(key=lambda s: s.start)
    cut = scan.unfinished
    unfinished = Unfinished(scan.path.name, cut[0], cut[1], max(times) if times else None) if cut else None
    return regions, unfinished


def recover(bag: str | Path, out: str | Path) -> Recovery:
    """Rebuild ``bag`` (a bag folder or an .mcap file) as a new bag ``out`` from every record of it
    that checks out (module docstring). BagError (nothing created) when ``bag`` is missing or is
    not a bag, ``out`` exists, or no message survives."""
    from rosbags.typesys import Stores, get_typestore

    bag, out = Path(bag), Path(out)
    files = mcap_files(bag)
    if out.exists():
        raise BagError(f"{out}: exists already; refusing to overwrite a recording")
    scans = [_Scanner(f).run() for f in files]
    for scan in scans:
        if scan.n == 0:
            raise BagError(f"{scan.path}: empty (the recorder stopped before it wrote anything)")
        if scan.raw[:8] != MAGIC and scan.chunks == 0 and not scan.messages:
            raise BagError(f"{scan.path}: not an MCAP file (no MCAP magic, no readable chunk)")
    meta, meta_from = original_metadata(bag, scans)
    ts = get_typestore(Stores.ROS2_KILTED)
    topics = [_topics(s, meta, meta_from) for s in scans]
    rec = Recovery(out, 0, 0.0, 0.0, {}, expected=_expected(meta, scans, topics))
    kept = []
    for scan, tops in zip(scans, topics):
        idx, bad = _keep(scan, tops, ts, rec.dropped)
        regions, unfinished = _timed(scan, idx, bad)
        rec.skipped += regions
        rec.unfinished += [unfinished] if unfinished else []
        kept.append(idx)
    if not any(kept):
        reasons = "; ".join(s.reason for s in rec.skipped[:3]) or "it holds no message"
        raise BagError(f"{bag}: no intact message found, nothing recovered ({reasons})")
    rec.custom_data = _custom_data(meta, bag, rec)
    _write(out, scans, topics, kept, ts, rec)
    return rec


def _custom_data(meta: dict[str, Any], bag: Path, rec: Recovery) -> dict[str, str]:
    """The original custom_data (the recorder's counters), and what recovery adds to it."""
    custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    custom[RECOVERED] = "true"
    custom[RECOVERED_FROM] = str(bag)
    custom[RECOVERED_SKIPPED] = json.dumps([s.as_dict() for s in rec.skipped])
    custom[RECOVERED_UNFINISHED] = json.dumps(
        [{"file": u.file, "start": u.start, "bytes": u.bytes} for u in rec.unfinished]
    )
    return custom


def _write(
    out: Path, scans: list[_Scanner], topics: list[dict[int, _Topic]], kept: list[list[int]], ts: Any, rec: Recovery
) -> None:
    """Write the kept messages in file order as a new MCAP bag; remove it again if that fails."""
    writer = new_writer(out, "mcap")
    first, last = None, None
    try:
        with writer as w:
            writes: dict[tuple[str, str], Any] = {}
            for tops in topics:  # every topic whose definition survived, messages or none
                for _, top in sorted(tops.items()):
                    key = (top.name, top.msgtype)
                    if key not in writes and top.msgtype in ts.fielddefs:
                        conn = w.add_connection(top.name, top.msgtype, typestore=ts, offered_qos_profiles=top.qos)
                        writes[key] = message_writer(w, conn)
                        rec.qos_from[top.name] = top.qos_from or "nowhere (none survived)"
            for scan, tops, idx in zip(scans, topics, kept):
                for i in idx:
                    m = scan.messages[i]
                    top = tops[m.channel]
                    writes[(top.name, top.msgtype)](m.t, m.data)
                    rec.per_topic[top.name] = rec.per_topic.get(top.name, 0) + 1
                    first = m.t if first is None else min(first, m.t)
                    last = m.t if last is None else max(last, m.t)
            lost = rec.lost_per_topic
            if lost is not None:
                rec.custom_data[RECOVERED_LOST] = json.dumps(lost)
            for k, v in rec.custom_data.items():
                w.set_custom_data(k, v)
    except Exception as exc:  # noqa: BLE001 - rosbags' WriterError, OSError: leave no half bag behind
        shutil.rmtree(out, ignore_errors=True)
        raise BagError(f"{out}: writing the recovered bag failed: {exc}") from None
    rec.messages = sum(rec.per_topic.values())
    rec.first, rec.last = (first or 0) * 1e-9, (last or 0) * 1e-9
