"""An emulated microcontroller bridge: the nonlinear model behind a pseudo-terminal.

``BridgeEmulator`` speaks the ``serial_link`` protocol on the master side of a
pty and publishes the slave's path as a symlink at a fixed ``link`` path, so a
``SerialBackend`` talks to it through a real tty device file; ``unplug()`` and
``replug()`` make the link disappear and come back with a new pty.

It is host-clocked, deterministic and never sleeps. A new COMMAND(u_k) is
answered, like the firmware does (msg_docs/serial.md), with the counts latched
as it arrives: those of the model's current state, x(t_k), the state after all
previous steps; then the ``RigSimulator`` is stepped one sample period with u_k
(the hold that the next COMMAND ends), so the model is at x(t_{k+1}) when the
reply has been sent. ``SerialBackend.sample(u_k)`` therefore returns y(t_k),
one sample behind ``RigSimulator.step(u_k)``. PING replies with the current
counts and steps nothing. A frame that repeats the previous frame byte for byte
is a retry: the latched reply is sent again and nothing is applied twice.
Sessions (protocol 2) follow ``serial_link.BridgeSession`` as firmware must:
OPEN starts the host's session (u = 0) unless another is live (a frame of it
within ``watchdog`` s), CLOSE ends it, unplugging drops it; a frame that is not
of the session, out of sequence or a refused OPEN is ignored (no reply, nothing
applied, counted in ``foreign_frames``) and sets FOREIGN in the next STATE.
The bridge's watchdog (a firmware requirement) sets u = 0 and the WATCHDOG
status bit when no new COMMAND of the session (a retry does not count) came for
``watchdog`` wall seconds;
in the emulator, where the model only advances on a COMMAND, it shows as
``applied_u`` and the status bit.

Run alone: ``python -m pendulum_ros bridge_emulator --system rotary --link /tmp/ttyRIG``
(:mod:`pendulum_ros.cli.bridge_emulator`).
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections import deque
from pathlib import Path

from ..params import RigParams
from ..plant.sim import RigSimulator
from . import serial_link as link


class BridgeEmulator:
    """The bridge firmware over ``RigSimulator``, served on a pty linked at ``link_path``.

    Parameters
    ----------
    rig : the rig to simulate
    link_path : path of the symlink to the pty slave (what the driver opens)
    initial_angle : initial pendulum angle [rad]; the counters read it (zero is hanging down)
    noise : add the YAML's encoder noise before counting
    seed : noise seed
    watchdog : wall seconds without a COMMAND after which u = 0 [s]; a session without a frame
        for as long may be replaced by another host's OPEN
    """

    def __init__(
        self,
        rig: RigParams,
        link_path: str | os.PathLike[str],
        *,
        initial_angle: float = 0.0,
        noise: bool = False,
        seed: int = 0,
        watchdog: float = 0.1,
    ) -> None:
        if not watchdog > 0:
            raise ValueError(f"watchdog must be > 0 s, got {watchdog}")
        self.rig = rig
        self.link = Path(link_path)
        self.watchdog = float(watchdog)
        self.sim = RigSimulator(rig, [0.0, 0.0, 0.0, initial_angle], quantized=False, noise=noise, seed=seed)
        self.applied_u = 0.0
        self.commands = 0
        #: (wall time, u) of every COMMAND applied, the latest 100,000: what the motor got
        self.history: deque[tuple[float, float]] = deque(maxlen=100_000)
        self.watchdog_trips = 0
        #: monotonic time [s] of the first COMMAND applied with u != 0 (None: the motor never moved)
        self.first_move: float | None = None
        self.session = link.BridgeSession(self.watchdog)
        self.device = ""
        self._k = (rig.encoder.position_per_count, rig.encoder.angle_per_count)
        self._offset = [0, 0]
        self._status = link.STATUS_RESET
        self._reply = b""  # the latched reply to the latest admitted frame
        self._watchdog_deadline: float | None = None
        self._parser = link.FrameParser()
        self._drop = 0
        self._corrupt = 0
        self._lock = threading.Lock()
        self._master = self._slave = -1
        self._generation = 0
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> BridgeEmulator:
        """Create the pty, publish the link and serve in a background thread."""
        with self._lock:
            self._plug()
        self._thread = threading.Thread(target=self._serve, name="bridge_emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the pty and remove the link."""
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._lock:
            self._unplug()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def __enter__(self) -> BridgeEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ fault injection

    def drop_replies(self, n: int) -> None:
        """Do not send the next n replies (they stay latched for a retry)."""
        with self._lock:
            self._drop += n

    def corrupt_replies(self, n: int) -> None:
        """Flip one payload bit of each of the next n replies (their CRC fails)."""
        with self._lock:
            self._corrupt += n

    def send_garbage(self, data: bytes) -> None:
        """Write raw bytes to the host now (line noise)."""
        with self._lock:
            os.write(self._master, data)

    def unplug(self) -> None:
        """Pull the cable: close the pty (the host sees a hang-up) and remove the link."""
        with self._lock:
            self._unplug()
        os.write(self._wake_w, b"x")

    def replug(self, reset: bool = False) -> None:
        """Plug in again: a new pty at the same link; ``reset`` also restarts the firmware."""
        with self._lock:
            if reset:
                self._reset()
            self._plug()
        os.write(self._wake_w, b"x")

    def reset(self) -> None:
        """Restart the firmware with the port open (brown-out): counters 0, u = 0, RESET bit."""
        with self._lock:
            self._reset()

    @property
    def foreign_frames(self) -> int:
        """Valid frames ignored: not of the session, out of sequence, refused OPENs."""
        return self.session.foreign

    # ------------------------------------------------------------------ firmware

    def counts(self) -> tuple[int, int]:
        """The encoder counters now (after ZERO offsets)."""
        m = self.sim.measure()
        return round(m.position / self._k[0]) - self._offset[0], round(m.angle / self._k[1]) - self._offset[1]

    def _reset(self) -> None:
        raw = self.counts()
        self._offset = [self._offset[0] + raw[0], self._offset[1] + raw[1]]
        self._status = link.STATUS_RESET
        self.session.drop()
        self._watchdog_deadline = None
        self._stop_motor()

    def _stop_motor(self) -> None:
        self.applied_u = 0.0
        self.sim.last_u = 0.0

    def _handle(self, frame: link.Frame) -> None:
        now = time.monotonic()
        verdict = self.session.admit(frame, now)
        if verdict == link.FOREIGN:
            self._status |= link.STATUS_FOREIGN
            return
        if frame.type == link.COMMAND and verdict == link.APPLY:  # a retry does not feed the watchdog
            self._watchdog_deadline = now + self.watchdog
        if verdict == link.RETRY:
            self._send(self._reply)
            return
        if verdict == link.UNOPENED:  # no session: say so, apply nothing
            self._send(link.encode_state(frame.seq, *self.counts(), self._status))
            self._status = 0
            return
        latched = self.counts()  # COMMAND: y(t_k), the end of the previous hold; others: now
        if frame.type in (link.OPEN, link.CLOSE):
            self._stop_motor()
            self._watchdog_deadline = None
            if frame.type == link.OPEN:
                self._status &= link.STATUS_RESET  # the previous session's news are not this one's
        elif frame.type == link.COMMAND:
            self.sim.step(link.decode_command(frame.payload))  # the hold of u_k, up to t_{k+1}
            self.applied_u = self.sim.last_u
            self.commands += 1
            self.history.append((now, self.applied_u))
            if self.applied_u != 0.0 and self.first_move is None:
                self.first_move = now
        elif frame.type == link.ZERO:
            mask = link.decode_zero(frame.payload)
            pos, ang = latched
            if mask & link.ZERO_POSITION:
                self._offset[0] += pos
            if mask & link.ZERO_ANGLE:
                self._offset[1] += ang
            latched = self.counts()
        self._reply = link.encode_state(frame.seq, *latched, self._status, session=frame.session)
        self._status = 0
        self._send(self._reply)

    def _send(self, reply: bytes) -> None:
        if self._drop:
            self._drop -= 1
            return
        if self._corrupt:
            self._corrupt -= 1
            damaged = bytearray(reply)
            damaged[link.HEADER_SIZE] ^= 0x01
            reply = bytes(damaged)
        try:
            os.write(self._master, reply)
        except BlockingIOError:
            pass  # host not reading: a UART would overrun too

    def _check_watchdog(self) -> float | None:
        """Trip the watchdog if due; the seconds until it is due (None: not armed)."""
        if self._watchdog_deadline is None:
            return None
        left = self._watchdog_deadline - time.monotonic()
        if left > 0:
            return left
        self.applied_u = 0.0
        self.sim.last_u = 0.0
        self._status |= link.STATUS_WATCHDOG
        self.watchdog_trips += 1
        self._watchdog_deadline = None
        return None

    def _serve(self) -> None:
        poller = select.poll()
        poller.register(self._wake_r, select.POLLIN)
        registered = -1
        while not self._stop.is_set():
            with self._lock:
                wait = self._check_watchdog()
                generation, master = self._generation, self._master
                if master != registered:
                    if registered >= 0:
                        poller.unregister(registered)
                    if master >= 0:
                        poller.register(master, select.POLLIN)
                    registered = master
            events = poller.poll(None if wait is None else wait * 1e3 + 1.0)
            with self._lock:
                if generation != self._generation:
                    continue  # unplugged/replugged while waiting: the fd may be another one now
                for fd, _ev in events:
                    if fd == self._wake_r:
                        os.read(self._wake_r, 64)
                    elif fd == master:
                        self._receive()

    def _receive(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except OSError:
            return
        garbled = self._parser.garbled
        for frame in self._parser.feed(data):
            self._handle(frame)
        if self._parser.garbled != garbled:
            self._status |= link.STATUS_RX_ERROR

    # ------------------------------------------------------------------ pty

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.device = os.ttyname(slave)
        self._generation += 1
        self._parser.reset()
        tmp = self.link.with_name(self.link.name + ".tmp")
        tmp.unlink(missing_ok=True)
        os.symlink(self.device, tmp)
        os.replace(tmp, self.link)

    def _unplug(self) -> None:
        if self._master < 0:
            return
        if self.link.is_symlink() and os.readlink(self.link) == self.device:
            self.link.unlink()
        self.session.drop()  # the host's port went with the link (USB CDC: DTR drops)
        os.close(self._master)
        os.close(self._slave)
        self._master = self._slave = -1
        self._generation += 1
