"""The driver's serial backend: a microcontroller bridge behind a tty (``backend:=serial``).

The bridge is host-clocked and never blocks the host for a sample period:
``sample(u)`` sends one COMMAND frame (``serial_link``) at the sample instant;
the bridge latches both encoder counters, starts applying u (held until the
next COMMAND) and replies at once with a STATE carrying the latched counts and
the same sequence number. So ``sample(u_k)`` returns the measurement at t_k, the
end of the hold of the previous command u_{k-1}, within a fraction of a
millisecond plus the link's latency (``measurement_lag = 1``; the sim backend's
is 0). Counts are converted with the rig's encoder constants exactly like
``sim.quantize`` (position = counts * position_per_count, angle = counts *
angle_per_count).

The link is exclusive (protocol 2): the port is opened with ``flock`` and
``TIOCEXCL`` (a second open() fails with EBUSY, except for root), and every
frame carries this backend's random session nonce, agreed with the bridge by an
OPEN at connect; the bridge applies nothing else. Any valid frame this backend
did not ask for (a reply to a request it did not send, a STATE of another
session, a host frame coming back) and a STATE with the bridge's FOREIGN bit
raise ``ForeignWriter``: the driver latches the e-stop with that reason.

A reply that does not come within ``timeout`` is counted ``lost``, a damaged
one ``garbled``; either way the same frame (same seq) is sent again, which the
bridge answers without applying it twice. A request fails (``BackendError``)
once ``max_failures`` tries went unanswered and ``patience`` seconds passed
since it was first sent; so does an I/O error (unplugged cable). Spec:
msg_docs/serial.md.

The port is driven with termios/os directly (Linux/POSIX): one non-blocking fd,
poll() with the remaining deadline, no extra dependency.
"""

from __future__ import annotations

import errno
import fcntl
import math
import os
import select
import termios
import time

from ..params import RigParams
from . import serial_link as link
from .base import BackendError, ForeignWriter, Measurement

DEFAULT_BAUD = 1_000_000
#: Wall seconds a request is retried before it fails. Giving up sooner would stop the motor no
#: sooner: a retry does not feed the bridge's watchdog (msg_docs/serial.md, obligation 2), which
#: sets u = 0 at most 100 ms after the last new COMMAND however long the host retries; and a
#: loaded host stalls a reply for more than 100 ms now and then (measured: msg_docs/serial.md).
PATIENCE = 0.5
_POLL_DEAD = select.POLLHUP | select.POLLERR | select.POLLNVAL


def _configure(fd: int, baud: int) -> None:
    """Raw 8N1, no flow control, non-blocking reads (cfmakeraw), ``baud`` both ways."""
    speed = getattr(termios, f"B{baud}")
    iflag, oflag, cflag, lflag, _ispeed, _ospeed, cc = termios.tcgetattr(fd)
    iflag &= ~(
        termios.IGNBRK
        | termios.BRKINT
        | termios.PARMRK
        | termios.ISTRIP
        | termios.INLCR
        | termios.IGNCR
        | termios.ICRNL
        | termios.IXON
        | termios.IXOFF
        | termios.IXANY
    )
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | termios.CRTSCTS)
    cflag |= termios.CS8 | termios.CLOCAL | termios.CREAD
    cc[termios.VMIN] = 0
    cc[termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])
    termios.tcflush(fd, termios.TCIOFLUSH)


class SerialBackend:
    """Backend over a serial microcontroller bridge.

    Parameters
    ----------
    rig : the rig (sample period and encoder constants)
    device : tty path, e.g. ``/dev/ttyACM0`` or the emulator's link
    baud : line rate [bit/s]; must be a termios speed (ignored by USB-CDC and ptys)
    timeout : wait for one reply [s] before the request is sent again; default one sample period + 2 ms
    max_failures : unanswered tries of one request before ``BackendError`` (and ``patience`` passed)
    patience : wall time a request is retried before ``BackendError`` (and ``max_failures`` tries) [s]

    The port is opened by ``initial()`` (or ``reconnect()``), not here.
    """

    #: sample(u) returns the measurement taken when u started to be held (the
    #: end of the previous hold), not at the end of u's own hold
    measurement_lag = 1

    def __init__(
        self,
        rig: RigParams,
        device: str,
        baud: int = DEFAULT_BAUD,
        timeout: float | None = None,
        *,
        max_failures: int = 3,
        patience: float = PATIENCE,
    ) -> None:
        if not device:
            raise ValueError("the serial backend needs a device path")
        if not hasattr(termios, f"B{baud}"):
            raise ValueError(f"baud {baud} is not a termios speed on this system")
        timeout = rig.sample_period + 0.002 if timeout is None else float(timeout)
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout}")
        if max_failures < 1:
            raise ValueError(f"max_failures must be >= 1, got {max_failures}")
        if not (math.isfinite(patience) and patience >= 0):
            raise ValueError(f"patience must be a number of seconds >= 0, got {patience}")
        self.rig = rig
        self.device = device
        self.baud = int(baud)
        self.timeout = timeout
        self.max_failures = int(max_failures)
        self.patience = float(patience)
        self.session = link.new_session()  # this backend's nonce, kept across reconnects
        self._judge = link.ReplyJudge(self.session)
        self._k_position = rig.encoder.position_per_count
        self._k_angle = rig.encoder.angle_per_count
        self._fd = -1
        self._poll = select.poll()
        self._parser = link.FrameParser()
        self._seq = 0
        self.frames_sent = 0
        self.replies = 0
        self.lost = 0
        self.stale = 0
        self.retries = 0
        self.reconnects = 0
        self.bridge_watchdog_trips = 0
        self.bridge_resets = 0
        self.bridge_rx_errors = 0
        self.foreign = 0

    # ------------------------------------------------------------------ Backend

    def initial(self) -> Measurement:
        """Open the link if needed (OPEN: u = 0) and report the counts now, without moving the rig (PING)."""
        if self._fd < 0:
            return self._measurement(self._connect())
        return self._measurement(self._request(link.PING))

    def sample(self, u: float) -> Measurement:
        """Start holding u (|u| <= 1, else ValueError) until the next sample; the counts latched as it started.

        Does not wait for the hold: the reply is the measurement at this sample
        instant, i.e. at the end of the previous command's hold (for the first
        sample, the counts ``initial()`` saw if the rig was at rest).
        """
        state = self._request(link.COMMAND, link.command_payload(u))
        if state.status & link.STATUS_RESET:
            raise BackendError(f"serial bridge on {self.device} restarted: encoder counts began again at 0")
        return self._measurement(state)

    def home(self) -> Measurement:
        """ZERO the position counter: the cart (arm) reads 0 where it is now."""
        return self._measurement(self._request(link.ZERO, link.zero_payload(link.ZERO_POSITION)))

    def ground_truth(self) -> None:
        return None

    def reconnect(self) -> bool:
        """Close and reopen ``device``; True when the bridge accepts the session again (OPEN)."""
        self._close_fd()
        try:
            self._connect()
        except BackendError:
            return False
        self.reconnects += 1
        return True

    def counters(self) -> dict[str, int]:
        return {
            "frames_sent": self.frames_sent,
            "replies": self.replies,
            "lost": self.lost,
            "garbled": self._parser.garbled,
            "stale": self.stale,
            "retries": self.retries,
            "skipped_bytes": self._parser.skipped_bytes,
            "reconnects": self.reconnects,
            "bridge_watchdog_trips": self.bridge_watchdog_trips,
            "bridge_resets": self.bridge_resets,
            "bridge_rx_errors": self.bridge_rx_errors,
            "foreign": self.foreign,
        }

    def close(self) -> None:
        """Send u = 0 and CLOSE the session (best effort, one try each) and close the port."""
        for frame_type, payload in ((link.COMMAND, link.command_payload(0.0)), (link.CLOSE, b"")):
            if self._fd < 0:
                break
            try:
                self._request(frame_type, payload, tries=1)
            except BackendError:
                pass
        self._close_fd()

    # ------------------------------------------------------------------ I/O

    def _connect(self) -> link.State:
        """Open the port and agree the session with the bridge (OPEN); its STATE. Anything foreign
        meanwhile is a plain ``BackendError``: without a session the link is not ours."""
        self._open()
        try:
            return self._request(link.OPEN)
        except BackendError as exc:
            self._close_fd()
            if isinstance(exc, ForeignWriter):
                raise BackendError(str(exc)) from exc
            raise BackendError(
                f"{exc}: OPEN not answered (another host's session is live, or no protocol-{link.VERSION} bridge)"
            ) from exc

    def _open(self) -> None:
        try:
            fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            why = "held exclusively by another process (TIOCEXCL)" if exc.errno == errno.EBUSY else exc.strerror
            raise BackendError(f"cannot open serial device {self.device}: {why}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # one driver per rig
            fcntl.ioctl(fd, termios.TIOCEXCL)  # no second open() either, except by root
            _configure(fd, self.baud)
        except OSError as exc:
            os.close(fd)
            why = "in use by another process" if isinstance(exc, BlockingIOError) else exc.strerror
            raise BackendError(f"cannot use serial device {self.device}: {why}") from exc
        self._fd = fd
        self._poll.register(fd, select.POLLIN)
        self._parser.reset()

    def _close_fd(self) -> None:
        if self._fd >= 0:
            self._poll.unregister(self._fd)
            try:  # the flag outlives this fd while another is open (a pty's other side holds one)
                fcntl.ioctl(self._fd, termios.TIOCNXCL)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = -1

    def _request(self, frame_type: int, payload: bytes = b"", tries: int | None = None) -> link.State:
        """Send one request (a new seq), resend it on a lost/garbled reply until ``tries`` were
        unanswered and ``patience`` passed; the STATE reply (``ForeignWriter`` if it says the
        bridge ignored another writer's frames)."""
        tries, patience = (self.max_failures, self.patience) if tries is None else (tries, 0.0)
        if self._fd < 0:
            raise BackendError(f"serial device {self.device} is not open")
        self._seq = (self._seq + 1) % link.SEQ_MODULO
        try:
            self._drain()  # a STATE here before the request went out was asked for by someone else
        except OSError as exc:
            self._close_fd()
            raise BackendError(f"serial device {self.device} failed: {exc.strerror or exc}") from exc
        self._judge.sent(self._seq)
        frame = link.encode(frame_type, self._seq, payload, self.session)
        start = time.monotonic()
        give_up = start + patience
        attempt = 0
        try:
            while attempt < tries or time.monotonic() < give_up:
                if attempt:
                    self.retries += 1
                attempt += 1
                self._write(frame)
                state = self._await_reply(self._seq)
                if state is not None:
                    break
            else:
                raise BackendError(
                    f"no valid reply from the serial bridge on {self.device} to {attempt} tries of "
                    f"{self.timeout * 1e3:.1f} ms ({(time.monotonic() - start) * 1e3:.0f} ms)"
                )
        except OSError as exc:
            self._close_fd()
            raise BackendError(f"serial device {self.device} failed: {exc.strerror or exc}") from exc
        if state.status & link.STATUS_FOREIGN:
            self.foreign += 1
            raise ForeignWriter(f"the bridge on {self.device} ignored frames that were not of this driver's session")
        return state

    def _write(self, frame: bytes) -> None:
        view = memoryview(frame)
        while view:
            try:
                view = view[os.write(self._fd, view) :]
            except BlockingIOError:
                if not select.select([], [self._fd], [], self.timeout)[1]:
                    raise OSError("write timed out") from None
        self.frames_sent += 1

    def _drain(self) -> None:
        """Judge what came in since the last reply, before the next request goes out: late copies
        (stale) or foreign frames (``ForeignWriter``)."""
        while self._poll.poll(0):
            data = os.read(self._fd, 4096)
            if not data:
                return
            for frame in self._parser.feed(data):
                verdict, why = self._judge.judge(frame, None)
                if verdict == link.FOREIGN:
                    self.foreign += 1
                    raise ForeignWriter(f"{why} on {self.device}")
                self.stale += 1

    def _await_reply(self, seq: int) -> link.State | None:
        """The STATE with ``seq`` if it comes within the timeout; None if lost (counted) or garbled."""
        parser = self._parser
        garbled = parser.garbled
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            events = self._poll.poll(max(0.0, remaining) * 1e3)  # past the deadline: one last look
            if not events:
                if remaining <= 0:
                    self.lost += 1
                    return None
                continue
            data = os.read(self._fd, 4096)
            if not data:
                if events[0][1] & _POLL_DEAD:
                    raise OSError("device hung up (unplugged?)")
                continue
            for frame in parser.feed(data):
                verdict, why = self._judge.judge(frame, seq)
                if verdict == link.REPLY:
                    return self._accept(link.decode_state(frame.payload))
                if verdict == link.NOTICE:
                    if self._accept(link.decode_state(frame.payload)).status & link.STATUS_RESET:
                        why = "restarted: encoder counts began again at 0"
                    raise BackendError(f"serial bridge on {self.device}: {why}")
                if verdict == link.FOREIGN:
                    self.foreign += 1
                    raise ForeignWriter(f"{why} on {self.device}")
                self.stale += 1
            if parser.garbled != garbled:
                return None

    def _accept(self, state: link.State) -> link.State:
        self.replies += 1
        status = state.status
        if status & link.STATUS_WATCHDOG:
            self.bridge_watchdog_trips += 1
        if status & link.STATUS_RESET:
            self.bridge_resets += 1
        if status & link.STATUS_RX_ERROR:
            self.bridge_rx_errors += 1
        return state

    def _measurement(self, state: link.State) -> Measurement:
        return Measurement(position=state.position_counts * self._k_position, angle=state.angle_counts * self._k_angle)
