"""Wire protocol between the driver and the rig's microcontroller bridge (no I/O here).

Every frame is ``SYNC(2) TYPE(1) SEQ(2) LEN(1) PAYLOAD(LEN) CRC(2)``, multi-byte
fields little-endian; the CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF,
no reflection, no final xor) over TYPE..PAYLOAD. The full specification, with
the firmware's obligations, is ``msg_docs/serial.md``.

| type | dir | payload |
|---|---|---|
| COMMAND 0x01 | host -> bridge | int16 u * 32767 (latch the counts, apply u until the next COMMAND, |
| | | reply the latched counts) |
| ZERO 0x02 | host -> bridge | uint8 mask (bit0 position, bit1 angle counter := 0) |
| PING 0x03 | host -> bridge | none (report the counts, change nothing) |
| STATE 0x81 | bridge -> host | int32 position counts, int32 angle counts, uint8 status |
"""

from __future__ import annotations

import math
import struct
from binascii import crc_hqx
from typing import NamedTuple

SYNC = b"\xaa\x55"
COMMAND = 0x01
ZERO = 0x02
PING = 0x03
STATE = 0x81

#: payload length of every known frame type; anything else is garbled
PAYLOAD_LENGTH = {COMMAND: 2, ZERO: 1, PING: 0, STATE: 9}

#: STATE status bits
STATUS_WATCHDOG = 0x01  # the bridge's watchdog set u = 0 since the last STATE
STATUS_RESET = 0x02  # the bridge (re)started: counters were zeroed by power-up
STATUS_RX_ERROR = 0x04  # the bridge discarded a garbled frame since the last STATE

#: ZERO mask bits
ZERO_POSITION = 0x01
ZERO_ANGLE = 0x02

U_SCALE = 32767
SEQ_MODULO = 1 << 16

_HEADER = struct.Struct("<BHB")  # type, seq, len (after the SYNC)
_CRC = struct.Struct("<H")
_U = struct.Struct("<h")
_MASK = struct.Struct("<B")
_STATE = struct.Struct("<iiB")
HEADER_SIZE = len(SYNC) + _HEADER.size
OVERHEAD = HEADER_SIZE + _CRC.size


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value: crc16(b"123456789") == 0x29B1)."""
    return crc_hqx(data, 0xFFFF)


class Frame(NamedTuple):
    """One decoded frame: its type, sequence number and payload bytes."""

    type: int
    seq: int
    payload: bytes


class State(NamedTuple):
    """A STATE payload: raw encoder counts and the status bits."""

    position_counts: int
    angle_counts: int
    status: int


def encode(frame_type: int, seq: int, payload: bytes = b"") -> bytes:
    """The bytes of one frame (``seq`` taken modulo 2^16)."""
    if PAYLOAD_LENGTH.get(frame_type) != len(payload):
        raise ValueError(f"frame type {frame_type:#04x} does not take a {len(payload)}-byte payload")
    body = _HEADER.pack(frame_type, seq % SEQ_MODULO, len(payload)) + payload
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


def encode_command(seq: int, u: float) -> bytes:
    return encode(COMMAND, seq, command_payload(u))


def encode_zero(seq: int, mask: int = ZERO_POSITION) -> bytes:
    return encode(ZERO, seq, zero_payload(mask))


def encode_ping(seq: int) -> bytes:
    return encode(PING, seq)


def encode_state(seq: int, position_counts: int, angle_counts: int, status: int = 0) -> bytes:
    return encode(STATE, seq, _STATE.pack(position_counts, angle_counts, status))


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
            frame_type, seq, length = _HEADER.unpack_from(buf, len(SYNC))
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
            frames.append(Frame(frame_type, seq, bytes(buf[HEADER_SIZE:end])))
            del buf[: end + _CRC.size]

    def _reject(self) -> None:
        self.garbled += 1
        self.skipped_bytes += 1
        del self._buf[:1]
