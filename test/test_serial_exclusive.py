"""The serial link is the driver's alone (issue 13): TIOCEXCL, and the session of protocol 2.

Probe of the finding: a process that opened the bridge's tty without the driver's ``flock``
wrote 1,000 CRC-valid COMMAND frames (u = +1) in 1 s while the driver was e-stopped and sending
u = 0, and the emulated arm turned 20 times. Here the same writer moves nothing, the bridge
ignores and reports its frames, and the driver e-stops naming it. Everything runs in this process
(the bridge emulator on a pty, the backend, the driver's core rules): no ROS.
"""

from __future__ import annotations

import errno
import logging
import os
import threading
import time
from pathlib import Path

import pytest

from pendulum_ros.loop.driver import DriverSafety, GuardedRig, status_text
from pendulum_ros.params import load_system
from pendulum_ros.rig_io import serial_link as link
from pendulum_ros.rig_io.base import BackendError, ForeignWriter
from pendulum_ros.rig_io.bridge_emulator import BridgeEmulator
from pendulum_ros.rig_io.serial_backend import SerialBackend

ROTARY = load_system("rotary")
TIMEOUT = 0.2  # s per reply: the machines are shared and noisy
NOBODY = 65534


class Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def _logger(name: str) -> tuple[logging.Logger, Lines]:
    log, lines = logging.getLogger(name), Lines()
    log.addHandler(lines)
    log.propagate = False
    return log, lines


class DriverLoop:
    """The driver's per-sample core at the rig's period in a thread: u = 0 offered each sample
    (the supervisor idling), the safety layer's output applied through the serial backend."""

    def __init__(self, bridge: BridgeEmulator, log: logging.Logger) -> None:
        self.backend = SerialBackend(bridge.rig, str(bridge.link), timeout=TIMEOUT)
        self.safety = DriverSafety(bridge.rig)
        self.io = GuardedRig(self.backend, self.safety, bridge.rig.sample_period, log, lambda: None)
        assert self.io.read_initial()
        self.statuses: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        dt = self.backend.rig.sample_period
        while not self._stop.wait(dt):
            self.safety.accept(0.0)
            self.io.step(self.safety.output())
            text = status_text(self.io)
            if not self.statuses or self.statuses[-1][1] != text:
                self.statuses.append((time.monotonic(), text))

    def __enter__(self) -> DriverLoop:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.backend.close()


def _forge(device: Path, n: int, period: float, session: int, seq0: int = 1) -> int:
    """A writer that ignores the driver's lock: ``n`` CRC-valid COMMANDs u = +1 (every 100th an
    OPEN of its own session), one per ``period`` s; the frames written."""
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY)  # root: TIOCEXCL does not stop it; blocking writes
    try:
        t_next = time.monotonic()
        for i in range(n):
            frame = link.encode_open(seq0 + i, session) if i % 100 == 0 else link.encode_command(seq0 + i, 1.0, session)
            os.write(fd, frame)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
    finally:
        os.close(fd)
    return n


def _wait(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


@pytest.mark.timeout(60)
def test_forged_frames_move_nothing_and_the_driver_names_the_writer(tmp_path: Path, figure) -> None:
    log, lines = _logger("test_forged_frames")
    with BridgeEmulator(ROTARY, tmp_path / "ttyRIG") as bridge, DriverLoop(bridge, log) as drv:
        # the finding: the driver e-stopped, sending u = 0; the writer does not know the session
        drv.safety.estop("driver/estop service")
        theta0 = bridge.sim.state[1]
        written = _forge(bridge.link, 1000, 0.001, session=0x5EED5EED)
        assert _wait(lambda: drv.io.foreign_writers > 0, 5.0)
        # the emulator reads the link on a thread of its own: its last frames may still be in
        # the tty (999 of 1000 counted once, read right after the writes ended)
        _wait(lambda: bridge.foreign_frames >= written, 5.0)
        theta1 = bridge.sim.state[1]
        moved = [u for _t, u in list(bridge.history) if u != 0.0]
        ignored = bridge.foreign_frames
        # the driver running (not e-stopped): the writer's frames latch the e-stop with their reason
        time.sleep(0.05)  # the bridge's last FOREIGN bit has reached the driver
        assert drv.io.reset()[0]
        assert _wait(lambda: drv.statuses[-1][1] == "ok", 5.0)
        t_forge = time.monotonic()
        _forge(bridge.link, 20, 0.001, session=0, seq0=7)
        assert _wait(lambda: drv.statuses[-1][1].startswith("estop: foreign writer on the link"), 5.0)
        t_estop = next(t for t, s in drv.statuses if s.startswith("estop: foreign"))
        reason = drv.safety.estop_reason
        moved += [u for _t, u in list(bridge.history) if u != 0.0]
    assert theta1 == theta0 and moved == []  # before: the arm turned from -0.03 to 125.5 rad
    assert ignored >= written  # every forged frame (COMMAND or OPEN) refused, none answered
    assert reason.startswith("foreign writer on the link: the bridge on") and "session" in reason, reason
    assert any("foreign writer on the link" in line for line in lines.lines), lines.lines
    figure(
        f"forged frames: {written} CRC-valid COMMAND/OPEN frames (u = +1, a guessed session) in 1 s: "
        f"arm {theta0:+.4f} -> {theta1:+.4f} rad (protocol 1: 0 -> 152 rad re-run here, the finding's -0.03 -> 125.5), "
        f"0 applied, "
        f"{ignored} ignored by the bridge; a running driver e-stopped "
        f"{(t_estop - t_forge) * 1e3:.0f} ms after the writer started: '{reason}'"
    )


@pytest.mark.timeout(30)
def test_a_writer_that_knows_the_session_gets_one_frame_in_and_is_named(tmp_path: Path, figure) -> None:
    """A root process reading the link may learn the session and the next SEQ: the bridge cannot
    tell its frame from the driver's, but the driver sees a reply it did not ask for."""
    with BridgeEmulator(ROTARY, tmp_path / "ttyRIG", watchdog=5.0) as bridge:
        backend = SerialBackend(ROTARY, str(bridge.link), timeout=TIMEOUT)
        try:
            backend.initial()
            backend.sample(0.0)
            before = bridge.commands
            fd = os.open(bridge.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            os.write(fd, link.encode_command(backend._seq + 1, 1.0, backend.session))
            os.close(fd)
            assert _wait(lambda: bridge.commands == before + 1, 5.0)
            time.sleep(0.05)  # its reply is on the way to the driver
            raised = []
            for _ in range(2):
                try:
                    backend.sample(0.0)
                except ForeignWriter as exc:
                    raised.append(str(exc))
                    break
            forged = sum(1 for _t, u in list(bridge.history) if u != 0.0)
        finally:
            backend.close()
    assert raised and "which this driver did not send" in raised[0], raised
    assert forged == 1
    figure(f"a writer with the session and the next SEQ: {forged} frame applied, then the driver: '{raised[0]}'")


def _open_as(device: str, uid: int) -> int:
    """0 if a child process running as ``uid`` can open ``device``, else the errno."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            if uid:
                os.setgid(uid)
                os.setuid(uid)
            os.close(os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK))
            os._exit(0)
        except OSError as exc:
            os._exit(exc.errno or 1)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


@pytest.mark.timeout(30)
@pytest.mark.skipif(os.geteuid() != 0, reason="measures what root and another user may open")
def test_tiocexcl_stops_a_second_open_except_by_roots(tmp_path: Path, figure) -> None:
    with BridgeEmulator(ROTARY, tmp_path / "ttyRIG", watchdog=5.0) as bridge:
        os.chmod(bridge.device, 0o666)  # so that only TIOCEXCL can refuse the other user
        free = _open_as(bridge.device, NOBODY)
        backend = SerialBackend(ROTARY, str(bridge.link), timeout=TIMEOUT)
        backend.initial()
        held_nobody, held_root = _open_as(bridge.device, NOBODY), _open_as(bridge.device, 0)
        backend.close()
        after = _open_as(bridge.device, NOBODY)
    assert free == 0 and held_nobody == errno.EBUSY and after == 0  # closed: TIOCNXCL cleared it
    assert held_root == 0  # root (CAP_SYS_ADMIN) opens it all the same: the session is what stops its frames
    figure(
        f"TIOCEXCL on the driver's tty: uid {NOBODY} open() -> {errno.errorcode[held_nobody]}, "
        f"root open() -> {'succeeds' if held_root == 0 else errno.errorcode[held_root]}; "
        f"after the driver closed: uid {NOBODY} opens it again"
    )


@pytest.mark.timeout(30)
def test_a_new_host_gets_the_bridge_after_close_or_once_the_old_session_idles(tmp_path: Path) -> None:
    with BridgeEmulator(ROTARY, tmp_path / "ttyRIG", watchdog=0.1) as bridge:
        first = SerialBackend(ROTARY, str(bridge.link), timeout=TIMEOUT)
        first.initial()
        first.sample(0.2)
        first.close()  # u = 0, CLOSE: the next host is accepted at once
        second = SerialBackend(ROTARY, str(bridge.link), timeout=TIMEOUT, patience=0.0)
        second.initial()
        second.sample(0.2)
        second._close_fd()  # dies without CLOSE: its session stays live until it idles
        third = SerialBackend(ROTARY, str(bridge.link), timeout=0.02, max_failures=1, patience=0.0)
        with pytest.raises(BackendError, match="OPEN not answered"):
            third.initial()
        time.sleep(0.15)  # > watchdog without a frame of the old session
        third.initial()
        assert third.sample(0.0) is not None
        third.close()
        assert bridge.applied_u == 0.0 and bridge.foreign_frames == 1  # the one refused OPEN


# --------------------------------------------------------------------------- the rules, without I/O

S, OTHER = 0x1234_5678, 0x0BAD_F00D


def _f(frame_type: int, seq: int, session: int = S, payload: bytes | None = None) -> link.Frame:
    if payload is None:
        payload = link.command_payload(0.0) if frame_type == link.COMMAND else b"\0" * link.PAYLOAD_LENGTH[frame_type]
    return link.Frame(frame_type, seq, payload, session)


def test_bridge_session_admits_only_its_host_in_sequence() -> None:
    b = link.BridgeSession(idle_after=0.1)
    assert b.admit(_f(link.COMMAND, 1), 0.0) == link.UNOPENED  # no session: answered, nothing applied
    assert b.admit(_f(link.OPEN, 1, session=0), 0.0) == link.FOREIGN  # session 0 is "none"
    assert b.admit(_f(link.OPEN, 1), 0.0) == link.APPLY and b.session == S
    assert b.admit(_f(link.OPEN, 1), 0.001) == link.RETRY  # the same bytes again
    assert b.admit(_f(link.COMMAND, 2), 0.002) == link.APPLY
    assert b.admit(_f(link.COMMAND, 2), 0.003) == link.RETRY
    assert (
        b.admit(_f(link.COMMAND, 2, payload=link.command_payload(1.0)), 0.004) == link.FOREIGN
    )  # one SEQ, two writers
    assert b.admit(_f(link.COMMAND, 3, session=OTHER), 0.005) == link.FOREIGN  # not the session
    assert b.admit(_f(link.OPEN, 9, session=OTHER), 0.006) == link.FOREIGN  # the live session holds the bridge
    assert b.admit(_f(link.COMMAND, 1), 0.007) == link.FOREIGN  # behind: a replay
    assert b.admit(_f(link.COMMAND, 2 + link.SEQ_WINDOW + 1), 0.008) == link.FOREIGN  # too far ahead
    assert b.admit(_f(link.STATE, 3), 0.009) == link.FOREIGN  # a bridge's frame sent to the bridge
    assert b.admit(_f(link.COMMAND, 5), 0.010) == link.APPLY  # frames 3, 4 lost on the way: fine
    assert b.admit(_f(link.OPEN, 6), 0.011) == link.APPLY  # its own host reconnecting
    assert b.foreign == 7
    assert b.admit(_f(link.OPEN, 1, session=OTHER), 0.2) == link.APPLY and b.session == OTHER  # S idled
    assert b.admit(_f(link.CLOSE, 2, session=OTHER), 0.21) == link.APPLY and b.session == 0
    assert b.admit(_f(link.OPEN, 40), 0.22) == link.APPLY  # after CLOSE: at once
    b.drop()  # the link dropped (USB CDC: the host closed the port)
    assert b.session == 0 and b.admit(_f(link.COMMAND, 41), 0.23) == link.UNOPENED


def test_seq_window_wraps() -> None:
    b = link.BridgeSession(idle_after=0.1)
    b.admit(_f(link.OPEN, 65535), 0.0)
    assert b.admit(_f(link.COMMAND, 0), 0.0) == link.APPLY


def test_reply_judge_names_what_the_driver_did_not_ask_for() -> None:
    j = link.ReplyJudge(S)
    j.sent(10)
    j.sent(11)
    assert j.judge(_f(link.STATE, 11), 11) == (link.REPLY, "")
    assert j.judge(_f(link.STATE, 10), 11)[0] == link.STALE  # a retried request's late copy
    assert j.judge(_f(link.STATE, 11, session=0), 11)[0] == link.NOTICE  # the bridge has no session
    cases = {
        "another session": _f(link.STATE, 11, session=OTHER),
        "did not send": _f(link.STATE, 12),
        "came from the bridge's side": _f(link.COMMAND, 12),
    }
    for words, frame in cases.items():
        verdict, why = j.judge(frame, 11)
        assert verdict == link.FOREIGN and words in why, (words, why)
    assert "nothing awaited" in j.judge(_f(link.STATE, 12), None)[1]


def test_frames_of_protocol_1_are_not_frames_of_protocol_2() -> None:
    v1 = bytearray(link.SYNC_V1 + bytes([link.COMMAND, 1, 0, 2, 0xFF, 0x7F]))
    v1 += link.crc16(bytes(v1[2:])).to_bytes(2, "little")
    parser = link.FrameParser()
    assert parser.feed(bytes(v1) * 10) == [] and parser.skipped_bytes >= 9 * len(v1)


def test_session_nonces_are_never_zero() -> None:
    assert all(0 < link.new_session() < link.SESSION_MODULO for _ in range(1000))
