"""The serial bridge protocol, and the serial backend end-to-end through a real pty."""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pendulum_ros.params import load_system
from pendulum_ros.plant.sim import RigSimulator
from pendulum_ros.rig_io import serial_link as link
from pendulum_ros.rig_io.backends import make_backend
from pendulum_ros.rig_io.base import BackendError
from pendulum_ros.rig_io.bridge_emulator import BridgeEmulator
from pendulum_ros.rig_io.serial_backend import SerialBackend
from pendulum_ros.rig_io.sim_backend import SimBackend

REPO = Path(__file__).resolve().parent.parent
TIMEOUT = 0.2  # s per reply; generous: the machines are shared and noisy


# --------------------------------------------------------------------------- framing


def test_crc_is_ccitt_false() -> None:
    assert link.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize(
    "frame, decoded",
    [
        (link.encode_command(7, -0.25), (link.COMMAND, 7, link.command_counts(-0.25))),
        (link.encode_zero(65535, link.ZERO_POSITION | link.ZERO_ANGLE), (link.ZERO, 65535, 3)),
        (link.encode_ping(0), (link.PING, 0, None)),
        (link.encode_state(65536 + 3, -(2**31), 2**31 - 1, link.STATUS_WATCHDOG), (link.STATE, 3, None)),
    ],
)
def test_frame_round_trip(frame: bytes, decoded: tuple) -> None:
    parser = link.FrameParser()
    (out,) = parser.feed(frame)
    assert (out.type, out.seq) == decoded[:2]
    if out.type == link.COMMAND:
        assert link.decode_command(out.payload) == link.command_u(decoded[2])
    elif out.type == link.ZERO:
        assert link.decode_zero(out.payload) == decoded[2]
    elif out.type == link.STATE:
        assert link.decode_state(out.payload) == (-(2**31), 2**31 - 1, link.STATUS_WATCHDOG)
    assert parser.garbled == 0 and parser.skipped_bytes == 0


def test_command_scaling_is_exact_at_the_limits() -> None:
    assert link.command_u(link.command_counts(1.0)) == 1.0
    assert link.command_u(link.command_counts(-1.0)) == -1.0
    assert link.command_counts(0.0) == 0


def test_crc_rejects_every_flipped_bit() -> None:
    frame = link.encode_state(42, 123456, -789, 0)
    for i in range(len(link.SYNC), len(frame)):
        for bit in range(8):
            damaged = bytearray(frame)
            damaged[i] ^= 1 << bit
            parser = link.FrameParser()
            assert parser.feed(bytes(damaged)) == [], (i, bit)
            assert parser.garbled == 1, (i, bit)


def test_parser_resyncs_after_garbage_and_counts_garbled() -> None:
    good = [link.encode_state(s, s * 10, -s, 0) for s in range(5)]
    damaged = bytearray(link.encode_state(99, 1, 2, 0))
    damaged[-1] ^= 0xFF
    stream = b"\x00\xaa\x13\x55garbage" + good[0] + good[1] + bytes(damaged) + b"\xaa\xaa" + good[2] + good[3] + good[4]
    parser = link.FrameParser()
    rng = random.Random(1)
    frames = []
    i = 0
    while i < len(stream):  # arbitrary chunking, including a SYNC split across chunks
        n = rng.randint(1, 7)
        frames += parser.feed(stream[i : i + n])
        i += n
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    assert [link.decode_state(f.payload).position_counts for f in frames] == [0, 10, 20, 30, 40]
    assert parser.garbled == 1
    assert parser.skipped_bytes == len(stream) - 5 * len(good[0])


def test_parser_rejects_a_wrong_length_without_waiting_for_it() -> None:
    bad = bytearray(link.encode_command(1, 0.5))
    bad[link.LEN_OFFSET] = 200  # LEN of a COMMAND must be 2
    parser = link.FrameParser()
    frames = parser.feed(bytes(bad) + link.encode_ping(2))
    assert [f.seq for f in frames] == [2]
    assert parser.garbled == 1


def test_the_documented_frames_are_the_encoders_bytes() -> None:
    """msg_docs/serial.md's table of example frames, row by row, against serial_link."""
    s = 0x89ABCDEF
    rows = {
        "OPEN seq 0x0001": link.encode_open(1, s),
        "COMMAND seq 0x1234": link.encode_command(0x1234, 0.5, s),
        "STATE seq 0x1234": link.encode_state(0x1234, 1000, -2, link.STATUS_WATCHDOG, s),
        "ZERO seq 0x1235": link.encode_zero(0x1235, link.ZERO_POSITION, s),
        "PING seq 0x0001": link.encode_ping(1, s),
        "CLOSE seq 0x0002": link.encode_close(2, s),
        "STATE of session 0": link.encode_state(7, 0, 0, link.STATUS_RESET),
    }
    doc = (REPO / "msg_docs" / "serial.md").read_text()
    for label, frame in rows.items():
        line = next(x for x in doc.splitlines() if x.startswith(f"| {label}"))
        assert line.split("`")[-2] == " ".join(f"{b:02X}" for b in frame), label


@pytest.mark.parametrize("u", [math.nan, math.inf, -math.inf, 1.0000001, -1.5, 2.0])
def test_encoder_refuses_bad_u(u: float) -> None:
    with pytest.raises(ValueError):
        link.encode_command(1, u)


# --------------------------------------------------------------------------- through a pty


@pytest.fixture
def bridge(tmp_path, request):
    """A rotary (or ``request.param``) bridge emulator on ``tmp_path/ttyRIG``, stopped afterwards."""
    system = getattr(request, "param", "rotary")
    em = BridgeEmulator(load_system(system), tmp_path / "ttyRIG", watchdog=5.0).start()
    try:
        yield em
    finally:
        em.stop()


def _backend(em: BridgeEmulator, **kw) -> SerialBackend:
    kw.setdefault("timeout", TIMEOUT)
    return SerialBackend(em.rig, str(em.link), **kw)


def _step(ref: RigSimulator, u: float) -> tuple[float, float]:
    """The reference's measurement at this sample instant, then its hold of u (as sent: 16-bit)."""
    m = ref.measure()
    ref.step(link.command_u(link.command_counts(u)))
    return m.position, m.angle


def test_measurement_lag_is_declared() -> None:
    assert SerialBackend.measurement_lag == 1
    assert SimBackend.measurement_lag == 0


@pytest.mark.timeout(30)
@pytest.mark.parametrize("bridge", ["linear", "rotary"], indirect=True)
def test_serial_backend_matches_the_simulator_one_sample_behind(bridge: BridgeEmulator) -> None:
    rig = bridge.rig
    backend = make_backend("serial", rig, device=str(bridge.link), timeout=TIMEOUT)
    ref = RigSimulator(rig, noise=False)
    rng = random.Random(3)
    try:
        first = backend.initial()
        assert (first.position, first.angle) == (0.0, 0.0)
        most = [0.0, 0.0]
        for k in range(200):
            # a square wave of two periods plus noise: both joints move by many counts
            u = max(-1.0, min(1.0, math.copysign(0.8, math.sin(2 * math.pi * k / 100)) + rng.uniform(-0.2, 0.2)))
            m = backend.sample(u)
            # exactly y(t_k), the measurement before u_k's hold (quantized counts times the same constants)
            assert (m.position, m.angle) == _step(ref, u), k
            most = [max(most[0], abs(m.position)), max(most[1], abs(m.angle))]
        assert most[0] > 100 * rig.encoder.position_per_count and most[1] > 20 * abs(rig.encoder.angle_per_count)
        last = backend.initial()  # PING: the end of the last hold, nothing stepped
        assert (last.position, last.angle) == (ref.measure().position, ref.measure().angle)
        assert bridge.sim.steps == 200 and bridge.sim.state == pytest.approx(ref.state, abs=1e-12)
        c = backend.counters()
        assert (c["frames_sent"], c["replies"], c["lost"], c["garbled"], c["stale"]) == (202, 202, 0, 0, 0)
        assert backend.ground_truth() is None
    finally:
        backend.close()
    assert bridge.commands == 201 and bridge.applied_u == 0.0  # close() left the motor at u = 0


@pytest.mark.timeout(30)
def test_reply_is_latched_before_the_hold_and_ping_does_not_step(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge)
    try:
        start = backend.initial()
        assert backend.sample(1.0) == start  # the first sample reports t_0: nothing was held yet
        assert bridge.sim.steps == 1 and bridge.applied_u == bridge.rig.input_limit
        moved = backend.initial()
        assert moved != start  # the model is at t_1 once sample() returned
        assert backend.initial() == moved and bridge.sim.steps == 1  # PINGs step nothing
        assert backend.sample(0.0) == moved  # the next sample reports the end of the u = 1 hold
        assert bridge.sim.steps == 2 and bridge.applied_u == 0.0
    finally:
        backend.close()


@pytest.mark.timeout(30)
def test_dropped_replies_are_lost_then_recovered_without_double_steps(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge, max_failures=3)
    ref = RigSimulator(bridge.rig, noise=False)
    try:
        backend.initial()
        for k in range(30):
            if k == 10:
                bridge.drop_replies(2)
            m = backend.sample(0.5)
            assert (m.position, m.angle) == _step(ref, 0.5), k  # a retry neither re-latches nor steps twice
        c = backend.counters()
        assert c["lost"] == 2 and c["retries"] == 2 and c["garbled"] == 0
        assert bridge.commands == 30 and bridge.sim.steps == 30  # the retries were not applied again
        bridge.drop_replies(3)
        with pytest.raises(BackendError):
            backend.sample(0.0)
        assert backend.counters()["lost"] == 5
        assert backend.sample(0.0) is not None  # the next request works again
    finally:
        backend.close()


@pytest.mark.timeout(30)
def test_corrupted_replies_are_garbled_and_retried(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge)
    ref = RigSimulator(bridge.rig, noise=False)
    try:
        backend.initial()
        bridge.corrupt_replies(2)
        for k in range(5):
            m = backend.sample(-0.3)
            assert (m.position, m.angle) == _step(ref, -0.3), k
        bridge.send_garbage(b"\x00\xff" + link.SYNC + b"\x81junkjunk")  # a STATE header with a wrong LEN
        m = backend.sample(0.0)
        assert (m.position, m.angle) == _step(ref, 0.0)
        c = backend.counters()
        assert c["garbled"] == 3 and c["retries"] >= 2 and c["lost"] == 0
        assert bridge.commands == 6 and bridge.sim.steps == 6
    finally:
        backend.close()


@pytest.mark.timeout(30)
def test_unplug_raises_and_reconnect_succeeds_after_replug(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge)
    ref = RigSimulator(bridge.rig, noise=False)
    try:
        backend.initial()
        for _ in range(10):
            backend.sample(0.4)
            _step(ref, 0.4)
        bridge.unplug()
        t0 = time.monotonic()
        with pytest.raises(BackendError):
            backend.sample(0.4)  # never reaches the bridge: nothing is held or stepped
        assert time.monotonic() - t0 < backend.max_failures * backend.timeout + 0.5
        assert not os.path.exists(bridge.link)
        assert backend.reconnect() is False
        bridge.replug()
        assert backend.reconnect() is True
        after = backend.sample(0.0)  # the end of the 10th hold: the counts survived the unplug
        assert after.position != 0.0 and (after.position, after.angle) == _step(ref, 0.0)
        assert bridge.sim.steps == 11
        assert backend.counters()["reconnects"] == 1
    finally:
        backend.close()


@pytest.mark.timeout(30)
def test_bridge_reset_is_counted_and_fails_a_sample(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge)
    try:
        backend.initial()
        for _ in range(20):
            backend.sample(0.5)
        bridge.unplug()
        bridge.replug(reset=True)
        assert backend.reconnect() is True
        assert backend.initial().position == 0.0  # the firmware started counting again
        assert backend.counters()["bridge_resets"] == 2  # power-up and the reset
        backend.sample(0.5)
        bridge.reset()  # firmware restart with the cable in: positions are no longer valid
        with pytest.raises(BackendError):
            backend.sample(0.5)
        assert backend.counters()["bridge_resets"] == 3
    finally:
        backend.close()


@pytest.mark.timeout(30)
def test_bridge_watchdog_sets_u_to_zero_when_the_host_stops(tmp_path: Path) -> None:
    rig = load_system("rotary")
    with BridgeEmulator(rig, tmp_path / "ttyRIG", watchdog=0.05) as em:
        backend = SerialBackend(rig, str(em.link), timeout=TIMEOUT)
        try:
            backend.initial()
            backend.sample(0.7)
            deadline = time.monotonic() + 5.0
            while em.watchdog_trips == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert em.watchdog_trips == 1 and em.applied_u == 0.0
            backend.initial()  # the next reply carries the watchdog bit
            assert backend.counters()["bridge_watchdog_trips"] == 1
        finally:
            backend.close()


@pytest.mark.timeout(30)
@pytest.mark.parametrize("bridge", ["linear"], indirect=True)
def test_home_zeroes_the_position(bridge: BridgeEmulator) -> None:
    backend = _backend(bridge)
    try:
        backend.initial()
        for _ in range(100):
            backend.sample(0.8)
        m = backend.initial()  # the end of the 100th hold
        assert m.position > 100 * bridge.rig.encoder.position_per_count
        homed = backend.home()
        assert homed.position == 0.0 and homed.angle == m.angle
        assert backend.initial().position == 0.0
        assert backend.sample(0.0).position == 0.0  # latched before the hold: still where it was homed
        assert backend.sample(0.0).position > 0.0  # still moving right, now from 0
        assert bridge.sim.steps == 102
    finally:
        backend.close()


def test_bad_arguments_are_refused(rotary_rig) -> None:
    with pytest.raises(ValueError):
        SerialBackend(rotary_rig, "/dev/null", baud=12345)
    with pytest.raises(ValueError):
        SerialBackend(rotary_rig, "/dev/null", timeout=0.0)
    with pytest.raises(ValueError):
        SerialBackend(rotary_rig, "")
    for patience in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError):
            SerialBackend(rotary_rig, "/dev/null", patience=patience)


@pytest.mark.timeout(30)
def test_missing_device_is_a_backend_error(rotary_rig, tmp_path: Path) -> None:
    backend = SerialBackend(rotary_rig, str(tmp_path / "nothing"), timeout=TIMEOUT)
    with pytest.raises(BackendError):
        backend.initial()
    assert backend.reconnect() is False
    backend.close()


@pytest.mark.timeout(30)
def test_bridge_emulator_executable(tmp_path: Path) -> None:
    dev = tmp_path / "ttyRIG"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pendulum_ros", "bridge_emulator", "--system", "rotary", "--link", str(dev)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        banner = proc.stdout.readline()
        assert str(dev) in banner and dev.is_symlink()
        backend = SerialBackend(load_system("rotary"), str(dev), timeout=1.0)
        backend.initial()
        backend.sample(0.2)
        backend.close()
        proc.terminate()
        _out, _err = proc.communicate(timeout=10)
        assert proc.returncode == 0, _err
        assert not dev.exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.timeout(30)
def test_a_second_backend_cannot_take_the_port(bridge: BridgeEmulator) -> None:
    first, second = _backend(bridge), _backend(bridge)
    try:
        first.initial()
        with pytest.raises(BackendError, match="in use"):
            second.initial()
    finally:
        first.close()
        second.close()
