"""Wire protocol between the driver and the rig's microcontroller bridge (no I/O here).

Protocol version 2. Every frame is ``SYNC(2) TYPE(1) SESSION(4) SEQ(2) LEN(1)
PAYLOAD(LEN) CRC(2)``, multi-byte fields little-endian; the CRC is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over
TYPE..PAYLOAD. SESSION is the nonce the host chose at OPEN; the bridge applies
only frames of the session it accepted, in sequence (:class:`BridgeSession`, the
firmware's admission rules), and the host treats any valid frame it did not ask
for as a foreign writer (:class:`ReplyJudge`). The full specification, with the
firmware's obligations and version 1, is ``msg_docs/serial.md``.

| type | dir | payload |
|---|---|---|
| COMMAND 0x01 | host -> bridge | int16 u * 32767 (latch the counts, apply u until the next COMMAND, |
| | | reply the latched counts) |
| ZERO 0x02 | host -> bridge | uint8 mask (bit0 position, bit1 angle counter := 0) |
| PING 0x03 | host -> bridge | none (report the counts, change nothing) |
| OPEN 0x04 | host -> bridge | none (begin the session SESSION: u = 0; refused while another is live) |
| CLOSE 0x05 | host -> bridge | none (end the session: u = 0) |
| STATE 0x81 | bridge -> host | int32 position counts, int32 angle counts, uint8 status |
"""

from __future__ import annotations

import math
import secrets
import struct
from binascii import crc_hqx
from collections import deque
from typing import NamedTuple

#: protocol version of this module (msg_docs/serial.md, "Versions")
VERSION = 2
SYNC = b"\xaa\x56"  # version 1 framed with AA 55 and had no SESSION: the two never decode each other
SYNC_V1 = b"\xaa\x55"
COMMAND = 0x01
ZERO = 0x02
PING = 0x03
OPEN = 0x04
CLOSE = 0x05
STATE = 0x81

#: payload length of every known frame type; anything else is garbled
PAYLOAD_LENGTH = {COMMAND: 2, ZERO: 1, PING: 0, OPEN: 0, CLOSE: 0, STATE: 9}
#: the frames a host sends (a bridge never does)
HOST_TYPES = frozenset((COMMAND, ZERO, PING, OPEN, CLOSE))
TYPE_NAMES = {COMMAND: "COMMAND", ZERO: "ZERO", PING: "PING", OPEN: "OPEN", CLOSE: "CLOSE", STATE: "STATE"}

#: STATE status bits
STATUS_WATCHDOG = 0x01  # the bridge's watchdog set u = 0 since the last STATE
STATUS_RESET = 0x02  # the bridge (re)started: counters were zeroed by power-up
STATUS_RX_ERROR = 0x04  # the bridge discarded a garbled frame since the last STATE
STATUS_FOREIGN = 0x08  # the bridge ignored a valid frame not of this session, out of sequence, or a refused OPEN

#: ZERO mask bits
ZERO_POSITION = 0x01
ZERO_ANGLE = 0x02

U_SCALE = 32767
SEQ_MODULO = 1 << 16
SESSION_MODULO = 1 << 32
#: a new request's SEQ may be ahead of the last applied one by 1 .. SEQ_WINDOW (frames lost on the way)
SEQ_WINDOW = 255

_HEADER = struct.Struct("<BIHB")  # type, session, seq, len (after the SYNC)
_CRC = struct.Struct("<H")
_U = struct.Struct("<h")
_MASK = struct.Struct("<B")
_STATE = struct.Struct("<iiB")
HEADER_SIZE = len(SYNC) + _HEADER.size
LEN_OFFSET = HEADER_SIZE - 1
OVERHEAD = HEADER_SIZE + _CRC.size


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value: crc16(b"123456789") == 0x29B1)."""
    return crc_hqx(data, 0xFFFF)


def new_session() -> int:
    """A random session nonce in 1 .. 2^32 - 1 (0 means "no session")."""
    return secrets.randbelow(SESSION_MODULO - 1) + 1


class Frame(NamedTuple):
    """One decoded frame: its type, sequence number, payload bytes and session."""

    type: int
    seq: int
    payload: bytes
    session: int = 0


class State(NamedTuple):
    """A STATE payload: raw encoder counts and the status bits."""

    position_counts: int
    angle_counts: int
    status: int


def encode(frame_type: int, seq: int, payload: bytes = b"", session: int = 0) -> bytes:
    """The bytes of one frame (``seq`` taken modulo 2^16, ``session`` modulo 2^32)."""
    if PAYLOAD_LENGTH.get(frame_type) != len(payload):
        raise ValueError(f"frame type {frame_type:#04x} does not take a {len(payload)}-byte payload")
    body = _HEADER.pack(frame_type, session % SESSION_MODULO, seq % SEQ_MODULO, len(payload)) + payload
    return SYNC + body + _CRC.pack(crc16(body))


def command_counts(u: float) -> int:
    """u in [-1, 1] as the COMMAND's int16; a non-finite or larger |u| is refused (ValueError)."""
    if not (math.isfinite(u) and -1.0 <= u <= 1.0):
        raise ValueError(f"u must be finite with |u| <= 1, got {u!r}")
    return round(u * U_SCALE)


def command_u(counts: int) -> float:
    """The u a COMMAND's int16 stands for (what the bridge applies)."""
    return counts / U_SCALE


def command_payload(u: float) -> bytes:
    """The COMMAND payload of u (ValueError for a non-finite u or |u| > 1)."""
    return _U.pack(command_counts(u))


def zero_payload(mask: int = ZERO_POSITION) -> bytes:
    return _MASK.pack(mask)


def encode_command(seq: int, u: float, session: int = 0) -> bytes:
    return encode(COMMAND, seq, command_payload(u), session)


def encode_zero(seq: int, mask: int = ZERO_POSITION, session: int = 0) -> bytes:
    return encode(ZERO, seq, zero_payload(mask), session)


def encode_ping(seq: int, session: int = 0) -> bytes:
    return encode(PING, seq, b"", session)


def encode_open(seq: int, session: int) -> bytes:
    return encode(OPEN, seq, b"", session)


def encode_close(seq: int, session: int) -> bytes:
    return encode(CLOSE, seq, b"", session)


def encode_state(seq: int, position_counts: int, angle_counts: int, status: int = 0, session: int = 0) -> bytes:
    return encode(STATE, seq, _STATE.pack(position_counts, angle_counts, status), session)


def decode_command(payload: bytes) -> float:
    return command_u(_U.unpack(payload)[0])


def decode_zero(payload: bytes) -> int:
    return _MASK.unpack(payload)[0]


def decode_state(payload: bytes) -> State:
    return State(*_STATE.unpack(payload))


class FrameParser:
    """Streaming decoder: feed arbitrary byte chunks, get the valid frames out.

    Bytes before a SYNC are skipped (``skipped_bytes``). A frame whose type or
    length is unknown, or whose CRC fails, counts as ``garbled``; the parser then
    resynchronizes one byte after that frame's SYNC, so a good frame hidden in
    the damaged bytes is still found.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.garbled = 0
        self.skipped_bytes = 0

    def reset(self) -> None:
        """Forget buffered bytes (a reopened port); the counts are kept."""
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        """Append ``data``; return every complete valid frame now in the buffer, in order."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        while True:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0  # a SYNC may be split across chunks
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return frames
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < HEADER_SIZE:
                return frames
            frame_type, session, seq, length = _HEADER.unpack_from(buf, len(SYNC))
            if PAYLOAD_LENGTH.get(frame_type) != length:
                self._reject()
                continue
            end = HEADER_SIZE + length
            if len(buf) < end + _CRC.size:
                return frames
            (crc,) = _CRC.unpack_from(buf, end)
            if crc != crc16(bytes(buf[len(SYNC) : end])):
                self._reject()
                continue
            frames.append(Frame(frame_type, seq, bytes(buf[HEADER_SIZE:end]), session))
            del buf[: end + _CRC.size]

    def _reject(self) -> None:
        self.garbled += 1
        self.skipped_bytes += 1
        del self._buf[:1]


# ---------------------------------------------------------------------------- sessions (protocol 2)

#: :meth:`BridgeSession.admit` verdicts
APPLY = "apply"  # a new request of the session: act on it, reply
RETRY = "retry"  # the previous frame again, byte for byte: resend the latched reply, act on nothing
FOREIGN = "foreign"  # not the session's, out of sequence, or a refused OPEN: ignore, no reply, set STATUS_FOREIGN
UNOPENED = "unopened"  # no session at all: apply nothing, answer with a STATE of session 0 (the counts, the status)

#: :meth:`ReplyJudge.judge` verdicts (FOREIGN as above)
REPLY = "reply"  # the STATE awaited
STALE = "stale"  # a late STATE of one of the host's recent requests (a retried one's second answer)
NOTICE = "notice"  # the bridge answered the awaited request with session 0: it has no session (restarted, closed)


class BridgeSession:
    """The firmware's admission rules (protocol 2): which valid host frames a bridge acts on.

    - ``OPEN`` with a session S != 0 starts session S (the bridge sets u = 0 and forgets its
      latched reply) when no other session is live: there is none (power-up, ``CLOSE``, the
      link dropped: :meth:`drop`), the live one is S itself (its host reconnecting), or no frame
      of it came for ``idle_after`` seconds. Otherwise the OPEN is refused.
    - Every other frame must carry the live session's nonce. While there is no session at all,
      a host frame is answered with a STATE of session 0 (the counts, the status: RESET after
      a restart) and nothing is applied, so a host that lost its session learns it at once.
    - A frame equal, byte for byte, to the previous admitted one is a retry. The same TYPE and
      SEQ with other bytes is not (two writers used one SEQ).
    - A new request's SEQ must be 1 .. :data:`SEQ_WINDOW` ahead of the previous one's (frames
      lost on the way are fine; a replayed or interleaved stream is not).
    - A STATE sent to the bridge is never admitted.

    Refused frames are counted (``foreign``); the bridge ignores them (no reply) and sets
    ``STATUS_FOREIGN`` in the session's next STATE. Clocks are arguments (the bridge's own, s).
    """

    def __init__(self, idle_after: float) -> None:
        if not idle_after > 0:
            raise ValueError(f"idle_after must be > 0 s, got {idle_after}")
        self.idle_after = float(idle_after)
        self.session = 0  # 0: none
        self.foreign = 0
        self._last: Frame | None = None
        self._seen = -math.inf

    def drop(self) -> None:
        """No session any more: power-up, the link dropped (USB CDC: the host closed the port)."""
        self.session = 0
        self._last = None

    def live(self, now: float) -> bool:
        """Whether a session holds the bridge at ``now`` (a frame of it came within ``idle_after``)."""
        return bool(self.session) and now - self._seen < self.idle_after

    def admit(self, frame: Frame, now: float) -> str:
        """APPLY, RETRY or FOREIGN for a CRC-valid frame received at ``now``."""
        if frame == self._last:
            self._seen = now
            return RETRY
        if not self.session and frame.type in HOST_TYPES and frame.type != OPEN:
            return UNOPENED
        if not self._admissible(frame, now):
            self.foreign += 1
            return FOREIGN
        self._seen, self._last = now, frame
        if frame.type == OPEN:
            self.session = frame.session
        elif frame.type == CLOSE:
            self.session = 0
        return APPLY

    def _admissible(self, frame: Frame, now: float) -> bool:
        if frame.type not in HOST_TYPES:
            return False
        if frame.type == OPEN:
            return frame.session != 0 and (frame.session == self.session or not self.live(now))
        if not self.session or frame.session != self.session:
            return False
        last = self._last
        if last is None or last.session != self.session:
            return True
        return 1 <= (frame.seq - last.seq) % SEQ_MODULO <= SEQ_WINDOW


class ReplyJudge:
    """The host's rule for every valid frame it reads (protocol 2): the awaited reply, a late copy
    of a recent one, or the mark of a foreign writer on the link.

    ``session`` is the host's nonce; :meth:`sent` records each new request's SEQ (the latest
    ``recent`` are remembered). A STATE of session 0 answering the awaited SEQ is the bridge's
    notice that it has no session (it restarted, or the session was closed). Foreign: a host
    frame coming back (someone writes on the bridge's side, or the link echoes), a STATE of
    another session, or a STATE for a SEQ this host did not send lately.
    """

    def __init__(self, session: int, recent: int = 8) -> None:
        self.session = session
        self._recent: deque[int] = deque(maxlen=recent)

    def sent(self, seq: int) -> None:
        self._recent.append(seq % SEQ_MODULO)

    def judge(self, frame: Frame, seq: int | None) -> tuple[str, str]:
        """(REPLY, STALE, NOTICE or FOREIGN, why) for ``frame`` read while awaiting the reply to
        ``seq`` (None: between requests)."""
        name = TYPE_NAMES.get(frame.type, f"{frame.type:#04x}")
        if frame.type != STATE:
            return FOREIGN, f"a {name} frame (seq {frame.seq}) came from the bridge's side of the link"
        if frame.session == 0 and frame.seq == seq:
            return NOTICE, "the bridge has no session (it restarted, or the session was closed)"
        if frame.session != self.session:
            return FOREIGN, f"a STATE of another session ({frame.session:#010x}, ours {self.session:#010x})"
        if frame.seq == seq:
            return REPLY, ""
        if frame.seq in self._recent:
            return STALE, ""
        awaited = "nothing awaited" if seq is None else f"awaiting {seq}"
        return FOREIGN, f"a STATE answering seq {frame.seq}, which this driver did not send ({awaited})"
