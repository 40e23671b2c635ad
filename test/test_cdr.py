"""The CDR codec (``pendulum_ros.cdr``) against rclpy's own serialization: the general parser reads
whatever rclpy writes (any names, frame_id, array sizes, stamps, non-finite values), every encoding
is rclpy's byte for byte (padding aside: rmw leaves whatever was in the buffer there), the fixed
layouts of the graph take the fast path, and every truncated, malformed or big-endian input is a
CdrError, never anything else."""

from __future__ import annotations

import math
import random
import struct
import time

import pytest

from pendulum_ros import cdr
from pendulum_ros.cdr import CdrError, JointStateTemplate
from pendulum_ros.params import SYSTEMS, load_system

S = 1_000_000_000
#: name characters: ASCII, 2-, 3- and 4-byte UTF-8
CHARS = "abcxyz_/0éπ日🙂"
NON_FINITE = (math.nan, math.inf, -math.inf, -0.0, 5e-324, -1e308)


def _value(rng: random.Random) -> float:
    return rng.choice(NON_FINITE) if rng.random() < 0.2 else rng.uniform(-1e3, 1e3)


def _random_fields(rng: random.Random) -> dict:
    sec = rng.choice([0, 1, -1, -5, 2**31 - 1, -(2**31), rng.randrange(-(2**31), 2**31)])
    return {
        "stamp": sec * S + rng.randrange(0, S),
        "frame_id": "f" * rng.randrange(0, 10),  # every alignment of what follows
        "names": tuple("".join(rng.choice(CHARS) for _ in range(rng.randrange(0, 6))) for _ in range(rng.randrange(6))),
        "position": tuple(_value(rng) for _ in range(rng.randrange(6))),
        "velocity": tuple(_value(rng) for _ in range(rng.randrange(6))),
        "effort": tuple(_value(rng) for _ in range(rng.randrange(6))),
    }


def _message(f: dict):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(f["stamp"], S)
    m.header.frame_id = f["frame_id"]
    m.name = list(f["names"])
    m.position, m.velocity, m.effort = list(f["position"]), list(f["velocity"]), list(f["effort"])
    return m


def _fields_of(m) -> dict:
    return {
        "stamp": m.header.stamp.sec * S + m.header.stamp.nanosec,
        "frame_id": m.header.frame_id,
        "names": tuple(m.name),
        "position": tuple(m.position),
        "velocity": tuple(m.velocity),
        "effort": tuple(m.effort),
    }


def _bits(values) -> bytes:
    """Floats compared bit for bit (NaN == NaN, -0.0 != 0.0)."""
    return struct.pack(f"<{len(values)}d", *values)


def _same(a: dict, b: dict) -> bool:
    keys = ("stamp", "frame_id", "names")
    return all(a[k] == b[k] for k in keys) and all(
        _bits(a[k]) == _bits(b[k]) for k in ("position", "velocity", "effort")
    )


def _layout(f: dict) -> tuple[int, set[int]]:
    """(length, padding offsets) of a JointState, from the format spec (independent of the codec)."""
    o, pad = 12, set()

    def align(n: int) -> None:
        nonlocal o
        while (o - 4) % n:
            pad.add(o)
            o += 1

    o += 4 + len(f["frame_id"].encode()) + 1
    align(4)
    o += 4  # name count
    for s in f["names"]:
        align(4)
        o += 4 + len(s.encode()) + 1
    for k in ("position", "velocity", "effort"):
        align(4)
        o += 4
        if f[k]:
            align(8)
            o += 8 * len(f[k])
    return o, pad


def _assert_is_rclpys(encoded: bytes, f: dict) -> None:
    """``encoded`` is what rclpy serializes for ``f``, byte for byte apart from the padding (zero
    in ``encoded``, left as found in rclpy's buffer) and the bytes rclpy's buffer has after the end."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    length, pad = _layout(f)
    ref = serialize_message(_message(f))
    assert type(encoded) is bytes  # rclpy's publish takes bytes only
    assert len(encoded) == length <= len(ref)
    diff = [i for i in range(length) if encoded[i] != (0 if i in pad else ref[i])]
    assert diff == [], (f, encoded.hex(), ref.hex())
    assert _same(_fields_of(deserialize_message(encoded, JointState)), f)


def _graph_templates(rig) -> dict[str, tuple[JointStateTemplate, tuple[int, int, int]]]:
    """The layouts the graph publishes (driver, estimator, controllers/supervisor)."""
    j = list(rig.joints)
    layouts = {"joint_states": (j, 2, 0, 2), "ground_truth": (j, 2, 2, 0), "state_estimate": (j, 2, 2, 2)}
    layouts["command_stamped"] = ([j[0]], 0, 0, 1)
    return {k: JointStateTemplate(*v) for k, v in layouts.items()}


# ----------------------------------------------------------------------------------------------


def test_the_general_parser_reads_what_rclpy_serializes() -> None:
    from rclpy.serialization import serialize_message

    rng = random.Random(11)
    for _ in range(3000):
        f = _random_fields(rng)
        raw = serialize_message(_message(f))  # with rmw's padding garbage and trailing bytes
        got = cdr.decode_joint_state(raw)
        assert _same({**got._asdict(), "frame_id": f["frame_id"]}, f)
        assert cdr.decode_header(raw) == (f["stamp"], f["frame_id"])
        assert cdr.stamp_ns(raw) == f["stamp"]
        if len(f["effort"]) == 1:
            stamp, u = cdr.decode_command(raw)
            assert stamp == f["stamp"] and _bits([u]) == _bits(f["effort"])  # non-finite as sent
        else:
            with pytest.raises(CdrError, match="1 effort"):
                cdr.decode_command(raw)


def test_every_encoding_is_rclpys_serialization() -> None:
    rng = random.Random(12)
    for _ in range(2000):
        f = _random_fields(rng)
        names, pos, vel, eff = f["names"], f["position"], f["velocity"], f["effort"]
        t = JointStateTemplate(names, len(pos), len(vel), len(eff), f["frame_id"])
        raw = t.encode(f["stamp"], pos, vel, eff)
        _assert_is_rclpys(raw, f)
        assert raw == cdr.encode_joint_state(f["stamp"], names, pos, vel, eff, f["frame_id"])
        assert t.size == len(raw) and t.matches(raw)
        stamp, values = t.decode(raw)
        assert stamp == f["stamp"] and _bits(values) == _bits(pos + vel + eff)
        assert _same({**cdr.decode_joint_state(raw)._asdict(), "frame_id": f["frame_id"]}, f)


@pytest.mark.parametrize("system", SYSTEMS)
def test_the_graph_layouts_take_the_fast_path(system: str) -> None:
    from rclpy.serialization import serialize_message

    rng = random.Random(13)
    for topic, t in _graph_templates(load_system(system)).items():
        for _ in range(300):
            stamp = rng.randrange(-(2**31), 2**31) * S + rng.randrange(S)
            pos = tuple(_value(rng) for _ in range(t.n_position))
            vel = tuple(_value(rng) for _ in range(t.n_velocity))
            eff = tuple(_value(rng) for _ in range(t.n_effort))
            f = {"stamp": stamp, "frame_id": "", "names": t.names, "position": pos, "velocity": vel, "effort": eff}
            raw = t.encode(stamp, pos, vel, eff)
            _assert_is_rclpys(raw, f)
            assert t.matches(raw), topic
            stamp_read, values = t.decode(raw)
            assert stamp_read == stamp and _bits(values) == _bits(pos + vel + eff)
            sec, nsec, *flat = t.read(raw)  # the fast path alone: what the nodes' readers take
            assert sec * S + nsec == stamp and _bits(flat) == _bits(pos + vel + eff)
            # rclpy's serialization (trailing bytes, padding garbage) reads the same, by the general parser
            stamp_read, values = t.decode(serialize_message(_message(f)))
            assert stamp_read == stamp and _bits(values) == _bits(pos + vel + eff)
            if topic == "command_stamped":
                assert cdr.decode_command(raw)[0] == stamp and _bits([cdr.decode_command(raw)[1]]) == _bits(eff)


def test_padding_is_not_part_of_the_layout() -> None:
    """Fast DDS reuses its buffers: the padding of a message on the wire holds old bytes."""
    t = JointStateTemplate(["cart", "pendulum_x"], 2, 2, 2, frame_id="a")
    raw = bytearray(t.encode(7 * S + 3, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0)))
    f = {"frame_id": "a", "names": t.names, "position": (0.0,) * 2, "velocity": (0.0,) * 2, "effort": (0.0,) * 2}
    length, pad = _layout(f)
    assert len(raw) == length and pad
    for i in pad:
        raw[i] = 0xA5
    raw[2:4] = b"\x12\x34"  # encapsulation options: not part of it either
    assert t.matches(bytes(raw))
    assert t.decode(bytes(raw)) == (7 * S + 3, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))


def test_other_names_or_frame_id_fall_back_and_other_sizes_are_refused() -> None:
    t = JointStateTemplate(["cart", "pend"], 2, 0, 2)
    values = ((1.0, 2.0), (), (3.0, math.nan))
    for names, frame_id in ((["cart", "pent"], ""), (["x"], ""), ([], "map"), (["cart", "pend"], "abcdefg")):
        raw = cdr.encode_joint_state(5, names, *values, frame_id=frame_id)
        assert not t.matches(raw) and t.read(raw) is None
        stamp, got = t.decode(raw)
        assert stamp == 5 and _bits(got) == _bits((1.0, 2.0, 3.0, math.nan))
    for sizes in ((2, 0, 1), (2, 2, 2), (0, 2, 2), (2, 0, 3), (4, 0, 0)):
        raw = cdr.encode_joint_state(5, ["cart", "pend"], *([0.5] * n for n in sizes))
        with pytest.raises(CdrError, match="expected"):
            t.decode(raw)
    for pos, vel, eff in (((1.0,), (), (3.0, 4.0)), ((1.0, 2.0), (0.0,), (3.0,)), ((1.0, 2.0, 3.0), (), (4.0,))):
        with pytest.raises(CdrError):
            t.encode(0, pos, vel, eff)
    with pytest.raises(CdrError):
        t.encode(0, (1.0, "x"), (), (3.0, 4.0))
    with pytest.raises(CdrError):
        t.encode(2**31 * S, (1.0, 2.0), (), (3.0, 4.0))  # sec past int32
    with pytest.raises(CdrError):
        t.encode(0.5, (1.0, 2.0), (), (3.0, 4.0))  # a stamp is an integer of ns
    with pytest.raises(ValueError):
        JointStateTemplate(["a"], -1)


def test_float64_and_string_both_ways() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64, String

    rng = random.Random(14)
    for _ in range(1000):
        x = _value(rng)
        raw = cdr.encode_float64(x)
        assert type(raw) is bytes and raw == serialize_message(Float64(data=x))
        assert _bits([cdr.decode_float64(raw)]) == _bits([x])
        assert _bits([deserialize_message(raw, Float64).data]) == _bits([x])
        s = "".join(rng.choice(CHARS + " ") for _ in range(rng.randrange(0, 20)))
        raw = cdr.encode_string(s)
        assert type(raw) is bytes and raw == serialize_message(String(data=s))
        assert cdr.decode_string(raw) == s == deserialize_message(raw, String).data
    assert cdr.decode_string(b"\x00\x01\x00\x00" + bytes(4)) == ""  # length 0: "" (as Fast CDR reads it)
    assert cdr.decode_string(b"\x00\x01\x00\x00\x04\x00\x00\x00a\x00b\x00") == "a"  # a C string, as rclpy
    for bad in ("a\0b", "\ud800"):
        with pytest.raises(CdrError):
            cdr.encode_string(bad)
    with pytest.raises(CdrError):
        cdr.decode_string(b"\x00\x01\x00\x00\x03\x00\x00\x00\xff\xfe\x00")  # not UTF-8
    with pytest.raises(CdrError):
        cdr.decode_string(b"\x00\x01\x00\x00\x02\x00\x00\x00ab")  # no NUL
    with pytest.raises(CdrError):
        cdr.encode_float64("1.0")


def test_time_and_clock_are_rclpys_serialization() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock

    rng = random.Random(15)
    for _ in range(1000):
        stamp = rng.choice([0, 1, -1, 2**31 - 1, -(2**31), rng.randrange(-(2**31), 2**31)]) * S + rng.randrange(S)
        m = Clock()
        m.clock.sec, m.clock.nanosec = divmod(stamp, S)
        raw = cdr.encode_time(stamp)
        assert type(raw) is bytes and raw == serialize_message(m) == serialize_message(m.clock)
        back = deserialize_message(raw, Clock).clock
        assert back.sec * S + back.nanosec == stamp
    for bad in (2**31 * S, -(2**31) * S - 1, 0.5, "0"):
        with pytest.raises(CdrError):
            cdr.encode_time(bad)


def _decoders(rig):
    templates = list(_graph_templates(rig).values())
    return [
        cdr.stamp_ns,
        cdr.decode_header,
        cdr.decode_joint_state,
        cdr.decode_command,
        cdr.decode_float64,
        cdr.decode_string,
        *(t.decode for t in templates),
    ]


def test_every_truncation_is_a_cdr_error() -> None:
    rng = random.Random(15)
    rig = load_system("linear")
    cases = [(t.decode, t.encode(S, *([1.0] * n for n in t.counts))) for t in _graph_templates(rig).values()]
    for _ in range(300):
        f = _random_fields(rng)
        raw = cdr.encode_joint_state(f["stamp"], f["names"], f["position"], f["velocity"], f["effort"], f["frame_id"])
        cases.append((cdr.decode_joint_state, raw))
        if len(f["effort"]) == 1:
            cases.append((cdr.decode_command, raw))
        cases.append((cdr.decode_string, cdr.encode_string(f["frame_id"] + "".join(f["names"]))))
    cases += [(cdr.decode_float64, cdr.encode_float64(1.5)), (cdr.stamp_ns, cdr.encode_joint_state(S))]
    for decode, raw in cases:
        decode(raw)
        for cut in range(len(raw) if decode is not cdr.stamp_ns else 12):
            with pytest.raises(CdrError):
                decode(raw[:cut])


def test_random_bytes_are_a_cdr_error_or_a_value_never_a_crash() -> None:
    rng = random.Random(16)
    decoders = _decoders(load_system("rotary"))
    valid = cdr.encode_joint_state(S, ["a", "b"], (1.0, 2.0), (3.0,), (4.0,))
    inputs = []
    for n in range(3000):
        raw = rng.randbytes(n % 120)
        if n % 3 == 1:
            raw = cdr.ENCAPSULATION + raw
        elif n % 3 == 2:  # a valid message with a few bytes changed: counts and lengths gone wrong
            b = bytearray(valid)
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(4, len(b))] = rng.choice([0, 1, 3, 0x7F, 0xFF, rng.randrange(256)])
            raw = bytes(b)
        inputs.append(raw)
    # counts near 2**32 must fail at once, not loop or allocate
    inputs += [cdr.ENCAPSULATION + bytes(8) + b"\xff\xff\xff\xff" + bytes(32)]
    inputs += [cdr.ENCAPSULATION + bytes(8) + b"\x01\x00\x00\x00\x00" + bytes(3) + b"\xff\xff\xff\xff" + bytes(40)]
    start = time.perf_counter()
    for raw in inputs:
        for decode in decoders:
            try:
                decode(raw)
            except CdrError:
                pass
    assert time.perf_counter() - start < 30.0


def test_big_endian_is_refused() -> None:
    rig = load_system("linear")
    little = _graph_templates(rig)["joint_states"].encode(S, (1.0, 2.0), (), (0.0, 0.0))
    for raw in (b"\x00\x00\x00\x00" + little[4:], b"\x00\x00\x00\x00" + cdr.encode_string("idle")[4:]):
        for decode in _decoders(rig):
            with pytest.raises(CdrError, match="little-endian"):
                decode(raw)


def test_a_raw_round_trip_through_rclpy() -> None:
    """Published as bytes, read as a message; published as a message, read as bytes (one process)."""
    import rclpy
    from graph_helpers import new_domain, release_domain
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String

    t = _graph_templates(load_system("rotary"))["state_estimate"]
    values = ((0.25, -3.0), (math.inf, 1e-9), (math.nan, 0.0))
    f = {"stamp": -3 * S + 7, "frame_id": "", "names": t.names}
    f.update(zip(("position", "velocity", "effort"), values))
    raw = t.encode(f["stamp"], *values)
    domain = new_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("cdr_round_trip", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        got: dict[str, list] = {"msg": [], "raw": [], "f": [], "s": []}
        node.create_subscription(JointState, "a", got["msg"].append, 10)
        node.create_subscription(JointState, "b", got["raw"].append, 10, raw=True)
        node.create_subscription(Float64, "c", got["f"].append, 10)
        node.create_subscription(String, "d", got["s"].append, 10, raw=True)
        pubs = [node.create_publisher(T, n, 10) for T, n in ((JointState, "a"), (JointState, "b"))]
        pub_f, pub_s = node.create_publisher(Float64, "c", 10), node.create_publisher(String, "d", 10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(p.get_subscription_count() for p in (*pubs, pub_f, pub_s)):
            ex.spin_once(timeout_sec=0.01)
        pubs[0].publish(raw)
        pubs[1].publish(_message(f))
        pub_f.publish(cdr.encode_float64(-2.5))
        pub_s.publish(String(data="balance π"))
        while time.monotonic() < deadline and not all(got.values()):
            ex.spin_once(timeout_sec=0.01)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        release_domain(domain)
    assert _same(_fields_of(got["msg"][0]), f)
    wire = got["raw"][0]
    assert type(wire) is bytes and len(wire) == len(raw) and t.matches(wire)
    stamp, read = t.decode(wire)
    assert stamp == f["stamp"] and _bits(read) == _bits(sum(values, ()))
    assert got["f"][0].data == -2.5 and cdr.decode_string(got["s"][0]) == "balance π"
