"""rosbag2 bags of runs, written and read with the ``rosbags`` library (no ROS needed).

:func:`write_run` stores a core :class:`~pendulum_ros.loop.closed_loop.Run` with the
graph's topic layout (``pendulum_ros.topics``) under a namespace, so the same
tools read simulated runs and recorded graph runs. :func:`read_bag` returns
the messages of a bag per topic as arrays. :class:`RecordingBag` is the recorder's bag: a
failed write (disk full, read-only, I/O) leaves it closed valid up to its last flushed chunk.
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import sqlite3
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from .. import topics
from ..loop.supervision import ModeRepeat


class BagError(ValueError):
    """A bag cannot be written or read (exists already, empty, missing topics ...)."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_KILTED)


class _Serializer:
    """CDR bytes of the graph's message types (rosbags typestore, no ROS needed)."""

    def __init__(self) -> None:
        self.ts = _typestore()
        t = self.ts.types
        self._js, self._header, self._time = (
            t["sensor_msgs/msg/JointState"],
            t["std_msgs/msg/Header"],
            t["builtin_interfaces/msg/Time"],
        )
        self._f64, self._str, self._u8 = t["std_msgs/msg/Float64"], t["std_msgs/msg/String"], t["std_msgs/msg/UInt8"]
        self._empty = np.array([], dtype=np.float64)

    def _array(self, values) -> np.ndarray:
        return np.asarray(values, dtype=np.float64) if len(values) else self._empty

    def joint_state(self, t_ns: int, names: list[str], position=(), velocity=(), effort=()) -> bytes:
        h = self._header(stamp=self._time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id="")
        msg = self._js(
            header=h,
            name=names,
            position=self._array(position),
            velocity=self._array(velocity),
            effort=self._array(effort),
        )
        return self.ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")

    def float64(self, value: float) -> bytes:
        return self.ts.serialize_cdr(self._f64(data=float(value)), "std_msgs/msg/Float64")

    def string(self, value: str) -> bytes:
        return self.ts.serialize_cdr(self._str(data=value), "std_msgs/msg/String")

    def uint8(self, value: int) -> bytes:
        return self.ts.serialize_cdr(self._u8(data=int(value)), "std_msgs/msg/UInt8")


#: The ROS distribution a bag says it was written for (``ros_distro`` of metadata.yaml and of the
#: MCAP file's ``rosbag2`` metadata record; rosbags writes ``rosbags``): the message definitions
#: and type hashes are those of its typestore, ``Stores.ROS2_KILTED``
ROS_DISTRO = "kilted"


def _ros_conventions(writer: Any) -> Any:
    """``writer`` (a rosbags Writer, not open yet) made to write what rosbag2 of ``ROS_DISTRO``
    writes where rosbags differs: ``ros_distro: kilted`` instead of ``rosbags``, and in MCAP each
    channel's ``topic_type_hash`` (RIHS01, rosbag2's channel metadata since Jazzy) beside its
    ``offered_qos_profiles``. metadata.yaml's ``type_description_hash`` rosbags writes itself."""
    open_, add, close = writer.open, writer.add_connection, writer.close
    distro = (f"ros_distro: {ROS_DISTRO}\n", "ros_distro: rosbags\n")

    def open_with_hooks() -> None:
        open_()
        storage = writer.storage
        if hasattr(storage, "channels"):  # MCAP: the rosbag2 metadata record too
            store_close = storage.close
            storage.close = lambda version, text: store_close(version, _kilted(text + "\n").rstrip("\n"))

    def _kilted(text: str) -> str:
        return text.replace(distro[1], distro[0])

    def add_connection(*args: Any, **kwargs: Any) -> Any:
        conn = add(*args, **kwargs)
        _add_type_hash(writer.storage, conn.digest)
        return conn

    def close_then_fix() -> None:
        close()
        meta = writer.metapath
        meta.write_text(_kilted(meta.read_text()))

    writer.open, writer.add_connection, writer.close = open_with_hooks, add_connection, close_then_fix
    return writer


def _add_type_hash(storage: Any, digest: str) -> None:
    """The MCAP channel just added, with ``topic_type_hash`` in its metadata: in the summary (the
    storage's channel list) and in the open chunk, where the record just written is replaced."""
    from rosbags.rosbag2.storage_mcap import write_channel, write_string

    channels = getattr(storage, "channels", None)
    if not channels or not digest:
        return
    old = channels[-1]
    extra = BytesIO()
    write_string(extra, "topic_type_hash")
    write_string(extra, digest)
    new = old._replace(metadata=old.metadata + extra.getvalue())
    was = BytesIO()
    write_channel(was, old, storage.schemas)
    bio = storage.chunk.bio
    bio.seek(bio.tell() - len(was.getvalue()))
    bio.truncate()
    write_channel(bio, new, storage.schemas)
    channels[-1] = new


def new_writer(path: str | Path, storage: str = "mcap"):
    """An unopened rosbags Writer for a new bag at ``path`` that writes what rosbag2 of kilted writes
    (:func:`_ros_conventions`); BagError if it exists or storage is unknown."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = Path(path)
    if path.exists():
        raise BagError(f"{path}: exists already; refusing to overwrite a recording")
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}.get(storage)
    if plugin is None:
        raise BagError(f"unknown storage {storage!r}; expected 'mcap' or 'sqlite3'")
    return _ros_conventions(Writer(path, version=9, storage_plugin=plugin))


#: An MCAP Message record's head: opcode 0x05, record length, channel id, sequence, log time, publish time
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
#: Its content after the opcode and the length, without the data: channel, sequence, two times
_MCAP_MESSAGE_FIXED = 2 + 4 + 8 + 8
#: rosbags' chunk size: a chunk is closed once its buffer passes this
_MCAP_CHUNK_BYTES = 1 << 20


def message_writer(
    writer: Any, connection: Any, close_chunk: Callable[[], None] | None = None
) -> Callable[[int, bytes], None]:
    """``write(t_ns, raw)``: appends one serialized message of ``connection`` to an open rosbags
    ``writer``, what ``writer.write(connection, t_ns, raw)`` does, at about a fifth of its cost.

    With MCAP storage (uncompressed) it writes the Message record (MCAP spec) straight into the
    open chunk of rosbags' storage and keeps the bookkeeping rosbags closes the bag with (the
    chunk's and the bag's time range, its message index, the per-topic counts of metadata.yaml)
    in step; ``writer.write`` checks the connection against every connection of the bag and
    builds each record in a fresh buffer from single-integer writes (7.5 us per message here).
    Any other storage or compression: ``writer.write`` itself. ``close_chunk`` closes a full
    chunk (default: the storage's own).
    """
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter

    storage = writer.storage
    if not isinstance(storage, McapWriter) or writer.compression_mode != CompressionMode.NONE:
        return lambda t, raw: writer.write(connection, t, raw)
    cid, counts, stats, pack = connection.id, writer.counts, storage.channel_stats, _MCAP_MESSAGE.pack
    close_chunk = close_chunk or storage.close_chunk

    def write(t: int, raw: bytes) -> None:
        chunk = storage.chunk
        if t < chunk.message_start_time:
            chunk.message_start_time = t
        if t > chunk.message_end_time:
            chunk.message_end_time = t
        if t < writer.min_timestamp:
            writer.min_timestamp = storage.message_start_time = t
        if t > writer.max_timestamp:
            writer.max_timestamp = storage.message_end_time = t
        bio = chunk.bio
        chunk.msgs[cid].append((t, bio.tell()))
        bio.write(pack(0x05, _MCAP_MESSAGE_FIXED + len(raw), cid, 0, t, t))
        bio.write(raw)
        stats[cid] += 1
        counts[cid] += 1
        if bio.tell() > _MCAP_CHUNK_BYTES:
            close_chunk()

    return write


def flush_chunk(writer: Any) -> bool:
    """Close the open MCAP chunk of ``writer`` (if it holds messages) and flush the file, so a
    killed recorder loses only what came after (``recover``); False for other storage."""
    storage = getattr(writer, "storage", None)
    close_chunk, bio = getattr(storage, "close_chunk", None), getattr(storage, "bio", None)
    chunk = getattr(storage, "chunk", None)
    if close_chunk is None or bio is None or chunk is None:
        return False
    if chunk.msgs:
        close_chunk()
        bio.flush()
    return True


#: What a bag write may raise: the file system's errors (ENOSPC, EROFS, EIO ...) and sqlite3's
WRITE_ERRORS = (OSError, sqlite3.Error)
#: The file the recorder keeps in the bag folder while recording, deleted to make room for the
#: bag's index and metadata.yaml when the disk is full
RESERVE_FILE = ".pendulum_ros_close_reserve"
#: Its size at the start [bytes]; it grows by as much whenever the index it stands for would not
#: fit (summary estimate: ``RESERVE_BASE`` plus an MCAP chunk index per closed chunk)
CLOSE_RESERVE = 1 << 20
RESERVE_BASE = 256 << 10
#: The default free space a recording needs at its start [MB]: about a minute of a linear run at
#: 1 kHz (its bag grew 0.95 MB per second of run here; msg_docs/recorder.md)
MIN_FREE_MB = 64.0


class BagWriteError(BagError):
    """A bag cannot be created where asked (read-only, not writable, no space)."""


def describe_write_error(exc: BaseException) -> str:
    """``No space left on device (ENOSPC)``: one line for a failed write."""
    if isinstance(exc, OSError) and exc.errno:
        return f"{exc.strerror or os.strerror(exc.errno)} ({errno.errorcode.get(exc.errno, exc.errno)})"
    return f"{type(exc).__name__}: {exc}"


def start_problem(path: str | Path, min_free_mb: float) -> str:
    """Why a new bag cannot be started at ``path`` ("" when it can): it exists, its file
    system is read-only or not writable, or has less than ``min_free_mb`` MB free."""
    path = Path(path).absolute()
    if path.exists():
        return f"{path}: exists already; refusing to overwrite a recording"
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    st = os.statvfs(parent)
    if st.f_flag & os.ST_RDONLY:
        return f"{path}: cannot record there: {parent} is on a read-only file system"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{path}: cannot record there: {parent} is not writable"
    free_mb = st.f_bavail * st.f_frsize / 1e6
    if free_mb < min_free_mb:
        return (
            f"{path}: cannot record there: {free_mb:.1f} MB free on its file system, "
            f"below the {min_free_mb:g} MB a recording needs to start (min_free_mb)"
        )
    return ""


@dataclass
class _Good:
    """An MCAP bag's state after its last flushed chunk: what a failed write rolls back to."""

    offset: int  # bytes of the file that are on disk and complete
    chunks: int  # chunk index records
    start: int
    end: int  # the bag's time range [ns]
    stats: dict[int, int] = field(default_factory=dict)  # messages per connection id
    counts: dict[int, int] = field(default_factory=dict)


class RecordingBag:
    """The recorder's bag: a rosbags ``Writer`` opened at once, whose MCAP file can always be
    closed valid up to its last flushed chunk.

    :meth:`flush` closes the open chunk, flushes the file and remembers that point; a write
    error (``WRITE_ERRORS``) is raised to the caller, which calls :meth:`fail`: the file is
    truncated back to that point, the counts and time range rolled back with it. :meth:`close`
    deletes the reserve file (``RESERVE_FILE``), which holds room for the index and
    metadata.yaml, and closes the bag. Other storage (sqlite3): no rollback; :meth:`close` tries.

    Raises BagError when the bag exists, the storage is unknown or :func:`start_problem` has
    one (``min_free_mb``), BagWriteError when it cannot be created (the folder it made is removed).
    """

    def __init__(
        self, path: str | Path, storage: str = "mcap", min_free_mb: float = 0.0, reserve: int = CLOSE_RESERVE
    ) -> None:
        from rosbags.rosbag2.enums import CompressionMode
        from rosbags.rosbag2.storage_mcap import McapWriter

        self.path = Path(path)
        problem = start_problem(self.path, min_free_mb)
        if problem:
            raise BagWriteError(problem)
        self.writer = new_writer(self.path, storage)
        self.keys: dict[str, int] = {}  # the caller's topic key -> connection id
        self.writes: dict[str, Callable[[int, bytes], None]] = {}
        self.reserve_path = self.path / RESERVE_FILE
        self.reserve_size = 0
        try:
            self.writer.open()
            self.mcap = isinstance(self.writer.storage, McapWriter)
            self.mcap = self.mcap and self.writer.compression_mode == CompressionMode.NONE
            self._grow_reserve(reserve)
            self._good = self._flushed() if self.mcap else None
        except WRITE_ERRORS as exc:
            storage, self.writer.storage = self.writer.storage, None
            try:
                if storage is not None:
                    storage.abort()
            except WRITE_ERRORS:
                pass
            shutil.rmtree(self.path, ignore_errors=True)
            raise BagWriteError(f"{self.path}: cannot create the bag: {describe_write_error(exc)}") from None

    def add_topic(self, key: str, topic: str, msgtype: str, **kwargs: Any) -> Callable[[int, bytes], None]:
        """A connection (``Writer.add_connection`` arguments); ``write(t_ns, raw)`` for it."""
        conn = self.writer.add_connection(topic, msgtype, **kwargs)
        self.keys[key] = conn.id
        self.writes[key] = message_writer(self.writer, conn, self._close_chunk if self.mcap else None)
        return self.writes[key]

    def write(self, key: str, t_ns: int, raw: bytes) -> None:
        """One message of ``key``'s connection at bag time ``t_ns``."""
        self.writes[key](t_ns, raw)

    def counts(self) -> dict[str, int]:
        """Messages per key in the bag (after :meth:`fail`: those it keeps)."""
        return {key: self.writer.counts[cid] for key, cid in self.keys.items()}

    @property
    def time_range(self) -> tuple[int, int]:
        """(first, last) message time in the bag [ns]; (0, 0) when empty."""
        w = self.writer
        return (w.min_timestamp, w.max_timestamp) if sum(w.counts.values()) else (0, 0)

    def flush(self) -> None:
        """Close the open MCAP chunk (if it holds messages) and flush the file: a killed recorder
        loses only what came after (``recover``), a failed write only what came after."""
        if self.mcap and self.writer.storage.chunk.msgs:
            self._close_chunk()

    def fail(self) -> None:
        """After a write error: back to the last flushed chunk (MCAP), so the bag can close valid."""
        if not self.mcap or self.writer.storage is None:
            return
        from rosbags.rosbag2.storage_mcap import PendingChunk

        storage, good, w = self.writer.storage, self._good, self.writer
        try:
            storage.bio.close()  # what it still buffers goes (or fails) now: truncated below
        except OSError:
            pass
        storage.bio = open(storage.path, "r+b")  # noqa: SIM115 - the storage closes it
        storage.bio.truncate(good.offset)
        storage.bio.seek(good.offset)
        del storage.chunks[good.chunks :]
        storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        for cid in storage.channel_stats:  # in place: message_writer holds these dicts
            storage.channel_stats[cid] = good.stats.get(cid, 0)
            w.counts[cid] = good.counts.get(cid, 0)
        w.min_timestamp, w.max_timestamp = good.start, good.end
        storage.message_start_time, storage.message_end_time = good.start, good.end

    def close(self, custom_data: dict[str, str]) -> str:
        """Write ``custom_data``, free the reserve, close (index, metadata.yaml): "" when the bag
        is valid, else one line saying what is left and how to rebuild it."""
        for key, value in custom_data.items():
            self.writer.set_custom_data(key, value)
        try:
            self.reserve_path.unlink(missing_ok=True)
            self.writer.close()
            return ""
        except WRITE_ERRORS as exc:
            try:
                self.writer.abort()
            except WRITE_ERRORS:
                pass
            return (
                f"the bag could not be closed ({describe_write_error(exc)}): its index and metadata.yaml "
                f"are missing; rebuild it with python -m pendulum_ros recover {self.path}"
            )

    def _close_chunk(self) -> None:
        storage = self.writer.storage
        storage.close_chunk()
        storage.bio.flush()
        self._good = self._flushed()
        need = RESERVE_BASE + len(storage.chunks) * (64 + 10 * len(storage.channels))
        if need > self.reserve_size:
            self._grow_reserve(CLOSE_RESERVE)

    def _flushed(self) -> _Good:
        w, storage = self.writer, self.writer.storage
        storage.bio.flush()
        return _Good(
            storage.bio.tell(),
            len(storage.chunks),
            w.min_timestamp,
            w.max_timestamp,
            dict(storage.channel_stats),
            dict(w.counts),
        )

    def _grow_reserve(self, size: int) -> None:
        with open(self.reserve_path, "ab") as fh:
            fh.write(b"\0" * size)
        self.reserve_size += size


def offered_qos(latched: bool, depth: int) -> Any:
    """The QoS a graph publisher offers, as a bag records it (for ``ros2 bag play``): reliable,
    keep last ``depth``; transient local with depth 1 for the latched state topics."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else depth,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=never,
        lifespan=never,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never,
        avoid_ros_namespace_conventions=False,
    )


def ns_prefix(namespace: str) -> str:
    """``"/rig_a"`` for the namespace ``rig_a`` or ``/rig_a/``; ``""`` for the root."""
    return "/" + namespace.strip("/") if namespace.strip("/") else ""


def full_name(namespace: str, topic: str) -> str:
    return f"{ns_prefix(namespace)}/{topic}"


def rig_prefix(topic_names: Iterable[str], namespace: str | None, path: str | Path) -> str:
    """The namespace prefix of the rig's topics in a bag: the one given; else the root if the
    bag has ``/joint_states``, else the one namespace that has ``joint_states`` (a graph recorded
    under ``-r __ns:=/rig_a``). Several: BagError naming them (``--namespace`` chooses)."""
    if namespace is not None:
        return ns_prefix(namespace)
    names = set(topic_names)
    suffix = "/" + topics.JOINT_STATES
    if suffix in names:
        return ""
    found = sorted(t[: -len(suffix)] for t in names if t.endswith(suffix))
    if len(found) > 1:
        raise BagError(f"{path}: the bag holds the rigs of {', '.join(found)}: choose one with --namespace")
    return found[0] if found else ""


def write_run(run: Any, path: str | Path, namespace: str = "", storage: str = "mcap") -> Path:
    """Write every signal of ``run`` as a rosbag2 bag at ``path`` (refuses to overwrite).

    Topics: joint_states (measured, every sample), state_estimate, command,
    reference, supervisor/mode and supervisor/mode_id (on change and every MODE_REPEAT_PERIOD),
    sim/ground_truth. Time stamps are the simulation time.
    """
    path = Path(path)
    writer = new_writer(path, storage)
    m = _Serializer()
    names = list(run.rig.joints)
    with writer as w:
        conns = {
            topic: w.add_connection(full_name(namespace, topic), topics.TYPES[topic], typestore=m.ts)
            for topic in (
                topics.JOINT_STATES,
                topics.STATE_ESTIMATE,
                topics.COMMAND,
                topics.REFERENCE,
                topics.MODE,
                topics.MODE_ID,
                topics.GROUND_TRUTH,
            )
        }
        repeat = ModeRepeat(topics.MODE_REPEAT_PERIOD)
        for k in range(len(run.t)):
            t_ns = int(round(run.t[k] * 1e9))
            y, xh, x = run.y[k], run.x_hat[k], run.x[k]
            w.write(conns[topics.GROUND_TRUTH], t_ns, m.joint_state(t_ns, names, (x[1], x[3]), (x[0], x[2])))
            w.write(conns[topics.JOINT_STATES], t_ns, m.joint_state(t_ns, names, (y[1], y[0])))
            w.write(conns[topics.STATE_ESTIMATE], t_ns, m.joint_state(t_ns, names, (xh[1], xh[3]), (xh[0], xh[2])))
            mode = f"{run.mode[k].value} {run.active[k]}"
            if repeat.due(mode, run.t[k]):
                w.write(conns[topics.MODE], t_ns, m.string(mode))
                w.write(conns[topics.MODE_ID], t_ns, m.uint8(topics.mode_id(mode)))
            w.write(conns[topics.REFERENCE], t_ns, m.float64(run.r[k]))
            w.write(conns[topics.COMMAND], t_ns, m.float64(run.u[k]))
    return path


@dataclass
class TopicData:
    """One topic of a bag: receive times [s] and the decoded messages' fields as arrays."""

    msgtype: str
    t: np.ndarray
    fields: dict[str, Any]

    def __len__(self) -> int:
        return len(self.t)


def read_bag(path: str | Path, topic_names: Iterable[str] | None = None) -> dict[str, TopicData]:
    """Read a rosbag2 bag (mcap or sqlite3). Keys are the full topic names.

    JointState topics give fields ``position``, ``velocity`` and ``effort`` (n x 2
    arrays, NaN where absent), ``stamp`` (header stamps [s]) and ``frame_id`` (list of str),
    Float64 ``data`` (n), String ``data`` (list of str),
    DiagnosticArray ``status`` (per message a list of dicts: name, level, message,
    values) and ``stamp`` (header stamps [s]), rcl_interfaces/Log (``/rosout``) ``stamp`` [s],
    ``name``, ``msg``, ``level``, builtin_interfaces/Time (``driver/epoch``) ``data`` [ns].
    Real-time bags carry the ROS clock (``t`` from 1970); the figures (``summarize_bag``,
    ``plot``, ``identify``) show run time from the first joint_states.
    """
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    ts = _typestore()
    wanted = set(topic_names) if topic_names is not None else None
    try:
        reader = Reader(path)
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own, unrelated error types for broken bags
        raise BagError(f"{path}: not a readable rosbag2 bag: {exc}") from None
    out: dict[str, dict[str, list]] = {}
    types: dict[str, str] = {}
    with reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for c in conns:
            types[c.topic] = c.msgtype
            out.setdefault(c.topic, {"t": []})
        for conn, t_ns, raw in reader.messages(connections=conns):
            rec = out[conn.topic]
            rec["t"].append(t_ns * 1e-9)
            _append_fields(rec, conn.msgtype, ts.deserialize_cdr(raw, conn.msgtype))
    return {topic: _topic_data(types[topic], rec) for topic, rec in out.items()}


def _append_fields(rec: dict[str, list], msgtype: str, msg: Any) -> None:
    """Add one decoded message's fields to the lists of its topic (see :func:`read_bag`)."""
    if msgtype == "sensor_msgs/msg/JointState":
        rec.setdefault("position", []).append(_pad(msg.position))
        rec.setdefault("velocity", []).append(_pad(msg.velocity))
        rec.setdefault("effort", []).append(_pad(msg.effort))
        rec.setdefault("frame_id", []).append(msg.header.frame_id)
        rec.setdefault("stamp", []).append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        rec.setdefault("name", msg.name)
    elif msgtype == "diagnostic_msgs/msg/DiagnosticArray":
        rec.setdefault("status", []).append([_status(st) for st in msg.status])
        rec.setdefault("stamp", []).append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    elif msgtype == topics.ROSOUT_TYPE:
        rec.setdefault("stamp", []).append(msg.stamp.sec + msg.stamp.nanosec * 1e-9)
        for key in ("name", "msg", "level"):
            rec.setdefault(key, []).append(getattr(msg, key))
    elif msgtype == "builtin_interfaces/msg/Time":
        rec.setdefault("data", []).append(msg.sec * 1_000_000_000 + msg.nanosec)
    else:
        rec.setdefault("data", []).append(msg.data)


def _status(st: Any) -> dict[str, Any]:
    return {
        "name": st.name,
        "level": int(st.level[0]) if isinstance(st.level, (bytes, bytearray)) else int(st.level),
        "message": st.message,
        "values": {kv.key: kv.value for kv in st.values},
    }


def _topic_data(msgtype: str, rec: dict[str, list]) -> TopicData:
    """The lists of one topic as a TopicData: numeric fields as arrays, the rest as lists."""
    fields = {
        k: (np.array(v) if k in ("position", "velocity", "effort", "stamp") or msgtype == "std_msgs/msg/Float64" else v)
        for k, v in rec.items()
        if k != "t"
    }
    return TopicData(msgtype, np.array(rec["t"]), fields)


def _pad(values: Any) -> list[float]:
    vals = [float(v) for v in values][:2]
    return vals + [math.nan] * (2 - len(vals))


def run_epoch(bag: dict[str, TopicData], namespace: str | None = None) -> float:
    """The driver's run start [s] as the bag has it (its first ``driver/epoch``): a sample's run
    time is its stamp less this (lockstep, or a bag without the topic: 0). ``namespace``: see
    :func:`rig_prefix` (None: found from the bag)."""
    ns = rig_prefix(bag, namespace, "bag")
    epoch = bag.get(f"{ns}/{topics.DRIVER_EPOCH}")
    return epoch.fields["data"][0] * 1e-9 if epoch is not None and len(epoch) else 0.0


def summarize_bag(path: str | Path, namespace: str | None = None) -> dict[str, Any]:
    """What happened in a recorded (or simulated) run, from its topics alone.

    Keys: ``samples``, ``duration`` [s], ``modes`` (the sequence of distinct modes),
    ``catch_time``/``balance_time`` [s from the first sample] (NaN if never),
    ``max_excursion`` (max |p|), ``final_upright_error`` (max |phi - pi| over the last
    second, ground truth where recorded, else the measurement), ``final_position`` and
    ``final_reference`` (means over the last second).
    """
    bag = read_bag(path)
    ns = rig_prefix(bag, namespace, path)
    need = [f"{ns}/{topics.JOINT_STATES}", f"{ns}/{topics.MODE}"]
    missing = [t for t in need if t not in bag or len(bag[t]) == 0]
    if missing:
        raise BagError(f"{path}: no messages on {', '.join(missing)}")
    js = bag.get(f"{ns}/{topics.GROUND_TRUTH}") or bag[f"{ns}/{topics.JOINT_STATES}"]
    t0 = bag[f"{ns}/{topics.JOINT_STATES}"].t[0]
    t = js.t - t0
    pos = js.fields["position"]
    mode_t = bag[f"{ns}/{topics.MODE}"].t - t0
    modes = [(m.split() or [""])[0] for m in bag[f"{ns}/{topics.MODE}"].fields["data"]]
    distinct = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]

    def first(mode: str) -> float:
        return next((float(mt) for mt, m in zip(mode_t, modes) if m == mode), math.nan)

    last = t >= t[-1] - 1.0
    err = np.abs(np.remainder(pos[last, 1], 2 * math.pi) - math.pi)
    ref = bag.get(f"{ns}/{topics.REFERENCE}")
    return {
        "samples": len(t),
        "duration": float(t[-1]),
        "modes": distinct,
        "catch_time": first("catch"),
        "balance_time": first("balance"),
        "max_excursion": float(np.max(np.abs(pos[:, 0]))),
        "final_upright_error": float(np.max(err)),
        "final_position": float(np.mean(pos[last, 0])),
        "final_reference": float(np.mean(ref.fields["data"][ref.t - t0 >= t[-1] - 1.0]))
        if ref is not None and len(ref)
        else math.nan,
    }


def write_record(
    record: Any,
    rig: Any,
    path: str | Path,
    truth: np.ndarray | None = None,
    storage: str = "mcap",
    namespace: str = "",
) -> Path:
    """Write an identification record as the driver would publish it: joint_states
    (positions, ``effort[0]`` = u held), command, and sim/ground_truth where known."""
    path = Path(path)
    writer = new_writer(path, storage)
    m = _Serializer()
    names = list(rig.joints)
    with writer as w:
        c_js = w.add_connection(
            full_name(namespace, topics.JOINT_STATES), topics.TYPES[topics.JOINT_STATES], typestore=m.ts
        )
        c_cmd = w.add_connection(full_name(namespace, topics.COMMAND), topics.TYPES[topics.COMMAND], typestore=m.ts)
        c_gt = (
            w.add_connection(
                full_name(namespace, topics.GROUND_TRUTH), topics.TYPES[topics.GROUND_TRUTH], typestore=m.ts
            )
            if truth is not None
            else None
        )
        u_prev = 0.0
        for k in range(len(record.t)):
            t_ns = int(round(record.t[k] * 1e9))
            w.write(c_js, t_ns, m.joint_state(t_ns, names, (record.p[k], record.phi[k]), (), (u_prev, 0.0)))
            if c_gt is not None:
                x = truth[k]
                w.write(c_gt, t_ns, m.joint_state(t_ns, names, (x[1], x[3]), (x[0], x[2])))
            w.write(c_cmd, t_ns, m.float64(record.u[k]))
            u_prev = float(record.u[k])
    return path


def read_record(path: str | Path, namespace: str | None = None) -> Any:
    """The identification record of a bag: the driver's ``joint_states`` positions and the
    input, re-aligned so ``u[k]`` is the u held after sample k (``effort[0]`` of sample k+1).

    Raises IdentificationError naming what is missing.
    """
    from rosbags.rosbag2 import Reader

    from ..plant.identify import IdentificationError, Record

    path = Path(path)
    if not path.exists():
        raise IdentificationError(f"{path}: no such bag")
    ts = _typestore()
    t, p, phi, u = [], [], [], []
    try:
        reader = Reader(path)
    except Exception as exc:  # noqa: BLE001 - rosbags' own error types
        raise IdentificationError(f"{path}: not a readable rosbag2 bag: {exc}") from None
    with reader:
        try:
            ns = rig_prefix((c.topic for c in reader.connections), namespace, path)
        except BagError as exc:
            raise IdentificationError(str(exc)) from None
        topic = f"{ns}/{topics.JOINT_STATES}"
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            have = ", ".join(sorted(c.topic for c in reader.connections)) or "none"
            raise IdentificationError(
                f"{path}: no topic {topic} (the driver's measurements); topics in the bag: {have}"
            )
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            if len(msg.position) != 2:
                raise IdentificationError(f"{path}: a {topic} message has {len(msg.position)} positions, expected 2")
            if len(msg.effort) < 1:
                raise IdentificationError(
                    f"{path}: {topic} carries no input (effort[0]); record the driver's joint_states"
                )
            t.append(t_ns * 1e-9)
            p.append(float(msg.position[0]))
            phi.append(float(msg.position[1]))
            u.append(float(msg.effort[0]))
    if not t:
        raise IdentificationError(f"{path}: {topic} is empty")
    u_after = np.append(np.array(u[1:]), u[-1] if u else 0.0)
    t_arr = np.array(t)
    return Record(t=t_arr - t_arr[0], u=u_after, p=np.array(p), phi=np.array(phi), label=path.name)
