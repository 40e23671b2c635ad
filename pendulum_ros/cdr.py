"""The graph's messages in serialized form: the one module that knows CDR (ROS-free).

rclpy publishes ``bytes`` as an already serialized message and a ``raw=True`` subscription hands
its callback the serialized ``bytes``; a JointState hop costs about a third that way (no Python
message object on either side), so the loop's hot path moves serialized messages and this module
writes and reads them. Only ``struct``: the core (recorder ledger, loop) uses it without rclpy.

Format, as rmw_fastrtps (Fast CDR) writes it, plain little-endian CDR (XCDR1):

============  ===================================================================================
bytes 0..3    encapsulation header ``00 01 00 00`` (``00 01``: CDR, little-endian; 2..3: options)
alignment     counted from the end of the encapsulation header (offset 4): a primitive of size n
              starts at a multiple of n (float64: 8, int32/uint32: 4); the padding holds whatever
              was in the buffer (Fast DDS reuses them), never read
string        uint32 length including the NUL, the UTF-8 bytes, NUL
sequence      uint32 count, then the items (an empty float64 sequence is not 8-aligned)
JointState    header.stamp.sec int32, header.stamp.nanosec uint32, header.frame_id string,
              name string[], position float64[], velocity float64[], effort float64[]
Float64       data float64 (at offset 4)
String        data string
Time, Clock   sec int32, nanosec uint32 (``rosgraph_msgs/Clock`` is one Time)
============  ===================================================================================

The loop's messages have a fixed layout per topic (names from the rig, fixed array sizes, empty
``frame_id``): :class:`JointStateTemplate` computes it at configure time, so encoding is one
``Struct.pack`` (the constant bytes passed as ``s`` items) and decoding a length check, one
``unpack_from`` of the constant bytes compared with the template's and one of the values. Anything else goes through
the general, defensive parser (:func:`decode_joint_state`). Every malformed or truncated input
raises :class:`CdrError`, never ``IndexError`` or ``struct.error``. Values are returned as sent,
finite or not: the callers judge them.
"""

from __future__ import annotations

import struct
from typing import NamedTuple, Sequence

__all__ = [
    "ENCAPSULATION",
    "CdrError",
    "JointStateFields",
    "JointStateTemplate",
    "decode_command",
    "decode_float64",
    "decode_header",
    "decode_joint_state",
    "decode_string",
    "encode_float64",
    "encode_joint_state",
    "encode_string",
    "encode_time",
    "stamp_ns",
]

#: Little-endian CDR, no options: what this module writes.
ENCAPSULATION = b"\x00\x01\x00\x00"
LITTLE_ENDIAN = b"\x00\x01"  # what it reads: the options bytes (2..3) are ignored
_ORIGIN = 4  # alignment is counted from the end of the encapsulation header
_NS = 1_000_000_000

_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_FLOAT64_MSG = struct.Struct("<4sd")


class CdrError(ValueError):
    """A serialized message that is truncated, malformed or not of the expected type or layout."""


def _pad(offset: int, size: int) -> int:
    """Padding [bytes] before a primitive of ``size`` bytes at absolute ``offset``."""
    return -(offset - _ORIGIN) % size


# --------------------------------------------------------------------------------------------
# encoding


def encode_float64(x: float) -> bytes:
    """A serialized ``std_msgs/msg/Float64`` holding ``x`` (any float, non-finite too).

    Raises
    ------
    CdrError
        If ``x`` is not a number.
    """
    try:
        return _FLOAT64_MSG.pack(ENCAPSULATION, x)
    except struct.error as exc:
        raise CdrError(f"cannot encode {x!r} as float64: {exc}") from None


def encode_time(stamp: int) -> bytes:
    """A serialized ``builtin_interfaces/msg/Time`` of ``stamp`` [ns], which is also a serialized
    ``rosgraph_msgs/msg/Clock`` (its one field is a Time).

    Raises
    ------
    CdrError
        If the stamp is not an integer or out of range (int32 seconds).
    """
    try:
        sec, nsec = divmod(stamp, _NS)
        return ENCAPSULATION + _STAMP.pack(sec, nsec)
    except (struct.error, TypeError) as exc:
        raise CdrError(f"cannot encode stamp {stamp!r} as a Time: {exc}") from None


def _string_bytes(s: str) -> bytes:
    """``s`` as a CDR string starting at a 4-aligned offset (length, UTF-8 bytes, NUL)."""
    if not isinstance(s, str):
        raise CdrError(f"a string field needs a str, got {type(s).__name__}")
    if "\0" in s:  # a ROS string is a C string: rclpy would cut it here
        raise CdrError(f"a string field cannot hold a NUL character: {s!r}")
    try:
        b = s.encode()
    except UnicodeEncodeError as exc:
        raise CdrError(f"not encodable as UTF-8: {exc}") from None
    return _U32.pack(len(b) + 1) + b + b"\0"


def encode_string(s: str) -> bytes:
    """A serialized ``std_msgs/msg/String`` holding ``s``.

    Raises
    ------
    CdrError
        If ``s`` is not a str, holds a NUL (rclpy would cut the string there) or a lone surrogate.
    """
    return ENCAPSULATION + _string_bytes(s)


def _layout(
    names: tuple[str, ...], counts: tuple[int, int, int], frame_id: str
) -> tuple[bytes, list[bool], tuple[bytes, bytes, bytes], str, str]:
    """A JointState layout: (the message with zero stamp and values, ``fixed``, segments, pack and
    unpack formats). ``fixed[i]``: byte i is neither padding, stamp nor a value, so every message of
    the layout holds the same byte there. Segments: the bytes before each array's values (its count
    and padding, and before the positions the frame_id and names), packed as ``s`` items."""
    msg = bytearray(ENCAPSULATION + bytes(8))
    fixed = [False] * 12

    def put(data: bytes, align: int) -> None:
        pad = _pad(len(msg), align)
        msg.extend(bytes(pad) + data)
        fixed.extend([False] * pad + [True] * len(data))

    put(_string_bytes(frame_id), 4)
    put(_U32.pack(len(names)), 4)
    for name in names:
        put(_string_bytes(name), 4)
    segments, start = [], 12
    pack_fmt, unpack_fmt = ["<4siI"], ["<4xiI"]
    for n in counts:
        put(_U32.pack(n), 4)
        if n:  # an empty float64 sequence is not aligned
            put(b"", 8)
        segments.append(bytes(msg[start:]))
        pack_fmt.append(f"{len(msg) - start}s{n}d")
        unpack_fmt.append(f"{len(msg) - start}x{n}d")
        msg.extend(bytes(8 * n))
        fixed.extend([False] * 8 * n)
        start = len(msg)
    return bytes(msg), fixed, (segments[0], segments[1], segments[2]), "".join(pack_fmt), "".join(unpack_fmt)


class JointStateTemplate:
    """One fixed ``sensor_msgs/msg/JointState`` layout, encoded and decoded at fixed offsets.

    The layout (frame_id, names, array sizes) is computed once; per message only the stamp and
    the float64 values change.

    Parameters
    ----------
    names
        ``name`` of every message (e.g. the rig's joints).
    n_position, n_velocity, n_effort
        Sizes of the ``position``, ``velocity`` and ``effort`` arrays.
    frame_id
        ``header.frame_id`` of every message (the graph's are empty).

    Attributes
    ----------
    size : int
        Length [bytes] of every encoded message.
    """

    def __init__(
        self, names: Sequence[str], n_position: int, n_velocity: int = 0, n_effort: int = 0, frame_id: str = ""
    ) -> None:
        counts = (n_position, n_velocity, n_effort)
        if not all(isinstance(n, int) and n >= 0 for n in counts):
            raise ValueError(f"array sizes must be integers >= 0, got {counts}")
        self.names = tuple(names)
        self.frame_id = frame_id
        self.n_position, self.n_velocity, self.n_effort = counts
        self.counts = counts
        msg, fixed, self._segments, pack_fmt, unpack_fmt = _layout(self.names, counts, frame_id)
        self.size = len(msg)
        self._pack = struct.Struct(pack_fmt).pack
        self._unpack = struct.Struct(unpack_fmt).unpack_from
        # the constant bytes, padding left out (Fast DDS does not clear it), read by one unpack_from
        # as `s` items and compared as a tuple: faster than a startswith per run
        runs, fmt, i, end = [], ["<"], 0, 0
        while i < self.size:
            j = i
            while j < self.size and fixed[j]:
                j += 1
            if j > i:
                runs.append(msg[i:j])
                fmt.append(f"{i - end}x{j - i}s")
                end = j
            i = j + 1
        self._fixed = tuple(runs)
        self._read_fixed = struct.Struct("".join(fmt)).unpack_from

    def encode(
        self, stamp: int, position: Sequence[float] = (), velocity: Sequence[float] = (), effort: Sequence[float] = ()
    ) -> bytes:
        """The serialized message with ``header.stamp`` = ``stamp`` [ns] and these values.

        Raises
        ------
        CdrError
            If an array's size is not the template's, a value is not a number or the stamp is
            out of range (int32 seconds).
        """
        sec, nsec = divmod(stamp, _NS)  # stamp < 0: sec < 0 and nanosec in [0, 1e9), as builtin_interfaces/Time
        a, b, c = self._segments
        try:
            # a wrong array size puts a float where a segment (bytes) belongs, or the reverse
            return self._pack(ENCAPSULATION, sec, nsec, a, *position, b, *velocity, c, *effort)
        except struct.error as exc:
            raise CdrError(
                f"cannot encode stamp {stamp!r}, {len(position)} positions, {len(velocity)} velocities, "
                f"{len(effort)} efforts as a JointState of {self.counts}: {exc}"
            ) from None

    def matches(self, raw: bytes) -> bool:
        """Whether ``raw`` is a message of exactly this layout (length and constant bytes)."""
        return len(raw) == self.size and raw.startswith(LITTLE_ENDIAN) and self._read_fixed(raw) == self._fixed

    def read(self, raw: bytes) -> tuple | None:
        """The fast path alone: ``(sec, nanosec, *values)`` if ``raw`` is a message of exactly this
        layout (:meth:`matches`), else None (the caller falls back to :func:`decode_joint_state`).

        ``values`` as in :meth:`decode`. One tuple, no stamp arithmetic: the loop's readers take
        the items they need (``sec * 1_000_000_000 + nanosec`` is the stamp [ns]).
        """
        if len(raw) == self.size and raw.startswith(LITTLE_ENDIAN) and self._read_fixed(raw) == self._fixed:
            return self._unpack(raw)
        return None

    def decode(self, raw: bytes) -> tuple[int, tuple[float, ...]]:
        """``(stamp [ns], values)`` of a serialized JointState with this template's array sizes.

        ``values``: position, then velocity, then effort, flat. A message of exactly this layout is
        read at fixed offsets; any other (other names or frame_id) by :func:`decode_joint_state`.

        Raises
        ------
        CdrError
            If ``raw`` is malformed or its array sizes are not the template's.
        """
        if self.matches(raw):
            v = self._unpack(raw)
            return v[0] * _NS + v[1], v[2:]
        stamp, _, position, velocity, effort = decode_joint_state(raw)
        if (len(position), len(velocity), len(effort)) != self.counts:
            raise CdrError(
                f"expected {self.counts} positions, velocities, efforts, "
                f"got {(len(position), len(velocity), len(effort))}"
            )
        return stamp, position + velocity + effort


def encode_joint_state(
    stamp: int,
    names: Sequence[str] = (),
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = "",
) -> bytes:
    """A serialized JointState of any layout (builds a :class:`JointStateTemplate`: not for a loop).

    Raises
    ------
    CdrError
        As :meth:`JointStateTemplate.encode`, or if a name or ``frame_id`` is not encodable.
    """
    return JointStateTemplate(names, len(position), len(velocity), len(effort), frame_id).encode(
        stamp, position, velocity, effort
    )


# --------------------------------------------------------------------------------------------
# decoding (general, defensive)


class JointStateFields(NamedTuple):
    """A decoded JointState (``frame_id`` left out: :func:`decode_header` reads it)."""

    stamp: int  #: header.stamp [ns]
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _check_encapsulation(raw: bytes) -> None:
    if len(raw) < 4:
        raise CdrError(f"{len(raw)} bytes: shorter than the encapsulation header")
    if not raw.startswith(LITTLE_ENDIAN):
        raise CdrError(f"not a little-endian CDR message (encapsulation {bytes(raw[:4]).hex()})")


def _count(raw: bytes, o: int, item_size: int, what: str) -> tuple[int, int]:
    """(count, offset after it) of a sequence or string at ``o``; CdrError unless its items fit."""
    o += _pad(o, 4)
    if o + 4 > len(raw):
        raise CdrError(f"truncated at the length of {what} (offset {o}, {len(raw)} bytes)")
    (n,) = _U32.unpack_from(raw, o)
    o += 4
    if n * item_size > len(raw) - o:
        raise CdrError(f"{what}: {n} items do not fit in the {len(raw) - o} bytes left")
    return n, o


def _string(raw: bytes, o: int, what: str) -> tuple[str, int]:
    """(string, offset after it) of the CDR string at ``o``."""
    n, o = _count(raw, o, 1, what)
    if n == 0:  # not what Fast CDR writes, but what it reads as ""
        return "", o
    if raw[o + n - 1] != 0:
        raise CdrError(f"{what} is not NUL-terminated")
    body = raw[o : o + n - 1]
    cut = body.find(0)
    if cut >= 0:  # a C string ends at its first NUL, as rclpy reads it
        body = body[:cut]
    try:
        return body.decode(), o + n
    except UnicodeDecodeError as exc:
        raise CdrError(f"{what} is not UTF-8: {exc}") from None


def _float64s(raw: bytes, o: int, what: str) -> tuple[tuple[float, ...], int]:
    """(values, offset after them) of the float64 sequence at ``o``."""
    n, o = _count(raw, o, 8, what)
    if not n:
        return (), o
    o += _pad(o, 8)
    if o + 8 * n > len(raw):
        raise CdrError(f"{what}: {n} float64 do not fit in the {len(raw) - o} bytes left")
    return struct.unpack_from(f"<{n}d", raw, o), o + 8 * n


def _header(raw: bytes) -> tuple[int, str, int]:
    """(stamp [ns], frame_id, offset after the Header)."""
    _check_encapsulation(raw)
    if len(raw) < 12:
        raise CdrError(f"{len(raw)} bytes: truncated in header.stamp")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    frame_id, o = _string(raw, 12, "header.frame_id")
    return sec * _NS + nsec, frame_id, o


def stamp_ns(raw: bytes) -> int:
    """``header.stamp`` [ns] of a serialized message that starts with a Header (JointState).

    Only the stamp is read (bytes 4..11, after the encapsulation header).

    Raises
    ------
    CdrError
        If ``raw`` is shorter than that or not little-endian CDR.
    """
    if len(raw) < 12 or not raw.startswith(LITTLE_ENDIAN):
        _check_encapsulation(raw)
        raise CdrError(f"{len(raw)} bytes: truncated in header.stamp")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * _NS + nsec


def decode_header(raw: bytes) -> tuple[int, str]:
    """``(stamp [ns], frame_id)`` of a serialized message that starts with a Header.

    Raises
    ------
    CdrError
        If ``raw`` is not little-endian CDR or its Header is truncated or malformed.
    """
    stamp, frame_id, _ = _header(raw)
    return stamp, frame_id


def decode_joint_state(raw: bytes) -> JointStateFields:
    """A serialized ``sensor_msgs/msg/JointState`` of any layout.

    Trailing bytes after ``effort`` are ignored (``serialize_message`` leaves some, as rclpy's
    reader does).

    Returns
    -------
    JointStateFields
        ``(stamp [ns], names, position, velocity, effort)``, tuples.

    Raises
    ------
    CdrError
        If ``raw`` is truncated or malformed (a count larger than the bytes left, a string
        without its NUL or not UTF-8) or not little-endian CDR.
    """
    try:
        stamp, _, o = _header(raw)
        n, o = _count(raw, o, 4, "name")
        names = []
        for i in range(n):
            name, o = _string(raw, o, f"name[{i}]")
            names.append(name)
        position, o = _float64s(raw, o, "position")
        velocity, o = _float64s(raw, o, "velocity")
        effort, o = _float64s(raw, o, "effort")
    except (struct.error, IndexError) as exc:  # the checks above should leave none: a last guard
        raise CdrError(f"malformed JointState: {exc}") from None
    return JointStateFields(stamp, tuple(names), position, velocity, effort)


def _skip_string(raw: bytes, o: int) -> int:
    n, o = _count(raw, o, 1, "a string")
    return o + n


def decode_command(raw: bytes) -> tuple[int, float]:
    """``(stamp [ns], u)`` of a serialized ``command_stamped``: a JointState with exactly one effort.

    Names and positions are skipped, not decoded. ``u`` is returned as sent, finite or not (the
    driver's safety layer judges the value). For a known layout,
    ``JointStateTemplate([joint], 0, 0, 1).decode`` is faster.

    Raises
    ------
    CdrError
        If ``raw`` is not little-endian CDR, truncated or malformed, or its ``effort`` does not
        hold exactly one value.
    """
    try:
        stamp, o = stamp_ns(raw), _skip_string(raw, 12)
        n, o = _count(raw, o, 4, "name")
        for _ in range(n):
            o = _skip_string(raw, o)
        for what in ("position", "velocity"):
            n, o = _count(raw, o, 8, what)
            if n:
                o += _pad(o, 8) + 8 * n
        n, o = _count(raw, o, 8, "effort")
        if n != 1:
            raise CdrError(f"command_stamped needs 1 effort, got {n}")
        o += _pad(o, 8)
        if o + 8 > len(raw):
            raise CdrError("truncated in effort")
        (u,) = _F64.unpack_from(raw, o)
    except (struct.error, IndexError) as exc:
        raise CdrError(f"malformed JointState: {exc}") from None
    return stamp, u


def decode_float64(raw: bytes) -> float:
    """``data`` of a serialized ``std_msgs/msg/Float64``, as sent (finite or not).

    Raises
    ------
    CdrError
        If ``raw`` is shorter than 12 bytes or not little-endian CDR.
    """
    if len(raw) < 12 or not raw.startswith(LITTLE_ENDIAN):
        _check_encapsulation(raw)
        raise CdrError(f"{len(raw)} bytes: a Float64 needs 12")
    return _F64.unpack_from(raw, 4)[0]


def decode_string(raw: bytes) -> str:
    """``data`` of a serialized ``std_msgs/msg/String``.

    A length of 0 reads as "" and an embedded NUL ends the string, as rclpy reads them.

    Raises
    ------
    CdrError
        If ``raw`` is not little-endian CDR, truncated, or its string lacks the NUL or is not UTF-8.
    """
    _check_encapsulation(raw)
    try:
        return _string(raw, 4, "data")[0]
    except (struct.error, IndexError) as exc:
        raise CdrError(f"malformed String: {exc}") from None


def decode_log_name(raw: bytes) -> str:
    """``name`` (the logger's: ``<namespace with dots>.<node>``) of a serialized
    ``rcl_interfaces/msg/Log`` (stamp, level, name, ...).

    Raises
    ------
    CdrError
        If ``raw`` is not little-endian CDR, truncated, or the name lacks the NUL or is not UTF-8.
    """
    _check_encapsulation(raw)
    try:
        return _string(raw, 13, "name")[0]  # after stamp (8 bytes) and level (1)
    except (struct.error, IndexError) as exc:
        raise CdrError(f"malformed Log: {exc}") from None
