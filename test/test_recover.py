"""``recover`` is never silent (issue 13, item 5): a damaged region is skipped to the next intact
chunk and named (byte offsets, bytes, the missing time range), the exit code says so, QoS and
the recorder's counters are carried over and the bag is marked recovered; a killed recording
recovers as before; a missing path or a non-bag is one line, exit 2, creating nothing.

The bags are written in-process the way the recorder writes them (rosbags Writer, our
``message_writer``, a chunk closed and flushed every ``CHUNK_PERIOD`` of bag time, QoS per
topic, counters in custom_data) from a short core simulation; ``recover``'s ``main(argv)`` runs
in-process. The reference is the undamaged bag: its chunks, read with the mcap library.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pendulum_ros import topics
from pendulum_ros.analysis.bag import flush_chunk, message_writer, new_writer, offered_qos, write_run
from pendulum_ros.cli.recover import main
from pendulum_ros.nodes.common import PUBLISH_DEPTH

CHUNK_PERIOD = 50_000_000  # ns of bag time per chunk (the recorder: flush_period, 1 s wall)
DAMAGE = 64  # bytes flipped, as in the finding
COUNTERS = {
    "pendulum_ros.received": "5003",
    "pendulum_ros.lost": "2",
    "pendulum_ros.lost_per_topic": json.dumps({"command": 2}),
    "pendulum_ros.superseded": "0",
    "pendulum_ros.per_topic": json.dumps({"joint_states": 1001}),
}


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> list[tuple[str, str, int, bytes]]:
    """(topic, type, t_ns, raw) of a 1 s linear run (1 kHz: ~5000 messages) in bag order."""
    from rosbags.rosbag2 import Reader

    from pendulum_ros.loop.closed_loop import Experiment, run_experiment
    from pendulum_ros.params import load_system

    path = write_run(
        run_experiment(load_system("linear"), Experiment(duration=1.0)), tmp_path_factory.mktemp("src") / "run"
    )
    with Reader(path) as r:
        return [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in r.messages()]


@pytest.fixture(scope="module")
def recorded(source, tmp_path_factory) -> Path:
    """The run as the recorder writes it: small chunks, QoS, counters; closed."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_KILTED)
    path = tmp_path_factory.mktemp("rec") / "bag"
    writes: dict[str, object] = {}
    with new_writer(path) as w:
        next_flush = source[0][2] + CHUNK_PERIOD
        for topic, msgtype, t, raw in source:
            if topic not in writes:
                latched = topic.lstrip("/") in topics.LATCHED
                qos = [offered_qos(latched, PUBLISH_DEPTH)]
                conn = w.add_connection(topic, msgtype, typestore=ts, offered_qos_profiles=qos)
                writes[topic] = message_writer(w, conn)
            if t >= next_flush:
                flush_chunk(w)
                next_flush += CHUNK_PERIOD
            writes[topic](t, raw)
        for k, v in COUNTERS.items():
            w.set_custom_data(k, v)
    return path


def _chunks(mcap: Path) -> list[tuple[int, int, list[tuple[str, int, bytes]]]]:
    """(start, end) byte offsets of each chunk record of an intact file (its summary's chunk
    indexes) and the (topic, t_ns, raw) of its messages (the mcap library's reader)."""
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    raw = mcap.read_bytes()
    summary = make_reader(BytesIO(raw)).get_summary()
    topic_of = {c.id: c.topic for c in summary.channels.values()}
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        a, b = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        chunk = Chunk.read(ReadDataStream(BytesIO(raw[a + 9 : b])))
        msgs = [(topic_of[m.channel_id], m.log_time, m.data) for m in breakup_chunk(chunk) if isinstance(m, Message)]
        out.append((a, b, msgs))
    return out


def _record_starts(raw: bytes, a: int) -> list[int]:
    """Byte offsets of the records inside the uncompressed chunk record at ``a`` (MCAP spec: opcode,
    length, then start, end, size, crc, compression string, records length, records)."""
    import struct

    (clen,) = struct.unpack_from("<I", raw, a + 9 + 28)
    p = a + 9 + 28 + 4 + clen
    (rlen,) = struct.unpack_from("<Q", raw, p)
    p, end, starts = p + 8, p + 8 + rlen, []
    while p < end:
        starts.append(p)
        p += 9 + struct.unpack_from("<Q", raw, p + 1)[0]
    return starts


def _bag_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


def _meta(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _qos_of(meta: dict) -> dict[str, list]:
    return {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("where", ["first chunk", "a third", "last chunk"])
def test_damage_skips_only_its_chunk_and_says_so(recorded, tmp_path, capsys, figure, where) -> None:
    mcap = recorded / "bag.mcap"
    chunks = _chunks(mcap)
    assert len(chunks) >= 15, "the bag needs several chunks"
    size = mcap.stat().st_size
    at = {
        "first chunk": (chunks[0][0] + chunks[0][1]) // 2,
        "a third": size // 3,
        "last chunk": chunks[-1][1] - 2 * DAMAGE,
    }[where]
    # on the head of the record there (a flipped payload alone costs only its message, which
    # recover names by its stamp): the chunk's records no longer tile it, whatever the layout
    at = max(r for r in _record_starts(mcap.read_bytes(), next(a for a, b, _ in chunks if a <= at < b)) if r <= at)
    bag = _copy(recorded, tmp_path / "bag")
    data = bytearray((bag / "bag.mcap").read_bytes())
    for k in range(DAMAGE):
        data[at + k] ^= 0xFF
    (bag / "bag.mcap").write_bytes(bytes(data))
    hit = [i for i, (a, b, _) in enumerate(chunks) if a < at + DAMAGE and at < b]
    assert len(hit) == 1
    k = hit[0]
    intact = [m for i, (_, _, msgs) in enumerate(chunks) if i != k for m in msgs]

    rc, out, err = _run([str(bag)], capsys)
    got = _bag_messages(tmp_path / "bag_recovered")
    print(out, err)
    assert rc == 1
    assert got == intact, "every message of every intact chunk, in order, and nothing else"
    # the region named: from the damaged chunk to the next one, with the times around it
    end = chunks[k + 1][0] if k + 1 < len(chunks) else None
    meta = _meta(tmp_path / "bag_recovered")
    custom = meta["custom_data"]
    (region,) = json.loads(custom["pendulum_ros.recovered_skipped"])
    assert region["start"] == chunks[k][0] and (end is None or region["end"] == end)
    t_before = chunks[k - 1][2][-1][1] * 1e-9 if k else None  # the last message before it, in file order
    t_after = chunks[k + 1][2][0][1] * 1e-9 if end else None
    assert region["t_before"] == pytest.approx(t_before) if k else region["t_before"] is None
    assert region["t_after"] == pytest.approx(t_after) if end else region["t_after"] is None
    assert f"skipped bytes {region['start']}..{region['end']}" in err and "DAMAGED" in out
    lost = len(chunks[k][2])
    assert f"lost {lost} of the {sum(len(c[2]) for c in chunks)} messages" in err
    # QoS and counters carried, marked recovered
    assert _qos_of(meta) == _qos_of(_meta(recorded))
    assert {k: custom[k] for k in COUNTERS} == COUNTERS and custom["pendulum_ros.recovered"] == "true"
    assert sum(json.loads(custom["pendulum_ros.recovered_lost_per_topic"]).values()) == lost
    figure(
        f"{DAMAGE} bytes flipped at byte {at} of {size} ({where}): kept {len(got)} of {len(got) + lost} messages, "
        f"dropped {lost} (one chunk), skipped {region['bytes']} bytes, exit {rc}"
    )


@pytest.mark.parametrize("where", ["type definition", "message index"])
def test_damage_beside_the_messages_is_named_and_loses_none(recorded, tmp_path, capsys, where) -> None:
    """Flipped bytes inside a type definition (the first chunk's Schema record) or a message index
    (after the first chunk): named as skipped, exit 1, every message kept."""
    mcap = recorded / "bag.mcap"
    raw = mcap.read_bytes()
    first_end = _chunks(mcap)[0][1]
    at = {
        "type definition": raw.index(b"builtin_interfaces/Time", 0, first_end),
        "message index": first_end + 9 + 2 + 4,  # the first entry's time of the first index record
    }[where]
    bag = _copy(recorded, tmp_path / "bag")
    data = bytearray(raw)
    for k in range(8):
        data[at + k] ^= 0xFF
    (bag / "bag.mcap").write_bytes(bytes(data))
    rc, out, err = _run([str(bag)], capsys)
    assert rc == 1 and "skipped bytes" in err, err
    assert ("is not text" if where == "type definition" else "no message missing") in err
    assert _bag_messages(tmp_path / "bag_recovered") == _bag_messages(recorded)


def test_an_intact_bag_recovers_whole_with_exit_0(recorded, tmp_path, capsys) -> None:
    rc, out, err = _run([str(recorded), "--out", str(tmp_path / "copy")], capsys)
    assert rc == 0 and err == "", err
    assert _bag_messages(tmp_path / "copy") == _bag_messages(recorded)
    meta = _meta(tmp_path / "copy")
    assert _qos_of(meta) == _qos_of(_meta(recorded)) and "QoS per topic from metadata.yaml" in out
    custom = meta["custom_data"]
    assert custom["pendulum_ros.recovered"] == "true" and json.loads(custom["pendulum_ros.recovered_skipped"]) == []
    assert "pendulum_ros.lost=2" in out


def test_a_killed_recording_recovers_every_complete_chunk(recorded, tmp_path, capsys, figure) -> None:
    """A killed recorder leaves a prefix of the file and no metadata.yaml: exit 0 as before, the
    unfinished tail named, QoS from the MCAP channel records."""
    chunks = _chunks(recorded / "bag.mcap")
    k = len(chunks) * 2 // 3
    cut = (chunks[k][0] + chunks[k][1]) // 2  # inside chunk k
    bag = tmp_path / "killed"
    bag.mkdir()
    (bag / "killed.mcap").write_bytes((recorded / "bag.mcap").read_bytes()[:cut])

    rc, out, err = _run([str(bag)], capsys)
    assert rc == 0 and err == "", err
    got = _bag_messages(tmp_path / "killed_recovered")
    assert got == [m for c in chunks[:k] for m in c[2]]
    assert f"ends {cut - chunks[k][0]} bytes into a record at byte {chunks[k][0]}" in out
    meta = _meta(tmp_path / "killed_recovered")
    assert _qos_of(meta) == _qos_of(_meta(recorded)) and "from the MCAP channel records" in out
    assert "no counters survived" in out and meta["custom_data"]["pendulum_ros.recovered"] == "true"
    total = sum(len(c[2]) for c in chunks)
    figure(f"file cut at byte {cut} (inside chunk {k} of {len(chunks)}): kept {len(got)} of {total}, exit {rc}")


def _not_bags(tmp_path: Path, recorded: Path) -> dict[str, list[str]]:
    (tmp_path / "notes.txt").write_text("not a bag\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"\x00" * 5000)
    (tmp_path / "taken").mkdir()
    return {
        "missing path": [str(tmp_path / "nope")],
        "a text file": [str(tmp_path / "notes.txt")],
        "an empty folder": [str(tmp_path / "empty")],
        "an .mcap of zeros": [str(tmp_path / "junk")],
        "output exists": [str(recorded), "--out", str(tmp_path / "taken")],
    }


def test_a_missing_path_or_non_bag_is_one_line_exit_2_creating_nothing(recorded, tmp_path, capsys, figure) -> None:
    cases = _not_bags(tmp_path, recorded)
    before = sorted(tmp_path.rglob("*"))
    results = {name: _run(argv, capsys) for name, argv in cases.items()}
    for name, (rc, out, err) in results.items():
        assert rc == 2 and out == "", name
        assert len(err.splitlines()) == 1 and err.startswith("error: "), (name, err)
    assert sorted(tmp_path.rglob("*")) == before, "nothing created"
    figure(f"{len(cases)} non-bags refused with one line, exit 2, nothing created")
