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
A reply that does not come within ``timeout`` is counted ``lost``, a damaged
one ``garbled``; either way the same frame (same seq) is sent again, which the
bridge answers without applying it twice. ``max_failures`` consecutive failures,
or an I/O error (unplugged cable), raise ``BackendError``. Spec: msg_docs/serial.md.

The port is driven with termios/os directly (Linux/POSIX): one non-blocking fd,
poll() with the remaining deadline, no extra dependency.
"""

from __future__ import annotations

import fcntl
import math
import os
import select
import termios
import time

from ..params import RigParams
from . import serial_link as link
from .base import BackendError, Measurement

DEFAULT_BAUD = 1_000_000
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
    timeout : wait for one reply [s]; default one sample period + 2 ms
    max_failures : consecutive lost/garbled replies of one request before ``BackendError``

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
        self.rig = rig
        self.device = device
        self.baud = int(baud)
        self.timeout = timeout
        self.max_failures = int(max_failures)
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

    # ------------------------------------------------------------------ Backend

    def initial(self) -> Measurement:
        """Open the port if needed and report the counts now, without moving the rig (PING)."""
        if self._fd < 0:
            self._open()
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
        """Close and reopen ``device``; True when the bridge answers a PING."""
        self._close_fd()
        try:
            self._open()
            self._request(link.PING)
        except BackendError:
            self._close_fd()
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
        }

    def close(self) -> None:
        """Send u = 0 (best effort, one try) and close the port."""
        if self._fd >= 0:
            try:
                self._request(link.COMMAND, link.command_payload(0.0), tries=1)
            except BackendError:
                pass
        self._close_fd()

    # ------------------------------------------------------------------ I/O

    def _open(self) -> None:
        try:
            fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise BackendError(f"cannot open serial device {self.device}: {exc.strerror}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # one driver per rig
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
            os.close(self._fd)
            self._fd = -1

    def _request(self, frame_type: int, payload: bytes = b"", tries: int | None = None) -> link.State:
        """Send one request (a new seq), resend it on a lost/garbled reply; the STATE reply."""
        tries = self.max_failures if tries is None else tries
        if self._fd < 0:
            raise BackendError(f"serial device {self.device} is not open")
        self._seq = (self._seq + 1) % link.SEQ_MODULO
        frame = link.encode(frame_type, self._seq, payload)
        try:
            for attempt in range(tries):
                if attempt:
                    self.retries += 1
                self._write(frame)
                state = self._await_reply(self._seq)
                if state is not None:
                    return state
        except OSError as exc:
            self._close_fd()
            raise BackendError(f"serial device {self.device} failed: {exc.strerror or exc}") from exc
        raise BackendError(
            f"no valid reply from the serial bridge on {self.device} to {tries} tries of {self.timeout * 1e3:.1f} ms"
        )

    def _write(self, frame: bytes) -> None:
        view = memoryview(frame)
        while view:
            try:
                view = view[os.write(self._fd, view) :]
            except BlockingIOError:
                if not select.select([], [self._fd], [], self.timeout)[1]:
                    raise OSError("write timed out") from None
        self.frames_sent += 1

    def _await_reply(self, seq: int) -> link.State | None:
        """The STATE with ``seq`` if it comes within the timeout; None if lost (counted) or garbled."""
        parser = self._parser
        garbled = parser.garbled
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.lost += 1
                return None
            events = self._poll.poll(remaining * 1e3)
            if not events:
                continue
            data = os.read(self._fd, 4096)
            if not data:
                if events[0][1] & _POLL_DEAD:
                    raise OSError("device hung up (unplugged?)")
                continue
            for frame in parser.feed(data):
                if frame.type == link.STATE and frame.seq == seq:
                    return self._accept(link.decode_state(frame.payload))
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
