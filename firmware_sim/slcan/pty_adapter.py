"""An emulated USB-CAN adapter: the SLCAN protocol engine on a pseudo-terminal, bridged to a python-can bus.

The client (python-can's ``slcan`` interface, ``slcand``, a terminal) opens the pty's slave side as it
would open ``/dev/ttyACM0``, typically with pyserial; the adapter holds the master side, which is a
plain file descriptor (``os.openpty``; pyserial opens ports, it has no master side). Three threads move
the data:

- serial → engine: bytes the client writes are fed to :class:`~firmware_sim.slcan.protocol.SlcanEngine`;
  the frames it accepts go to the bus, its replies back to the client;
- bus → engine: frames on the bus become ``t``/``T`` lines (only while the channel is open);
- writer: the only thread that writes the pty, in order, optionally paced to a serial line rate.

The adapter knows nothing of the drive: it only moves CAN frames. The adapter keeps its state when the
client closes the port (like a USB adapter that stays powered): the channel stays open, and frames
that arrive while no client has the port open are lost and reported as overruns (``F``). A client
that closes the port in the middle of a line leaves no half line behind for the next one: the adapter
sees the hang-up (the master polls POLLHUP while no client has the slave open) or, when the next
client opens the port before that is seen, its open (the master is in packet mode, ``TIOCPKT``:
pyserial's open flushes the port's input, which the master reads as a ``TIOCPKT_FLUSHREAD`` packet).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import queue
import select
import struct
import termios
import threading
import time
import tty
from pathlib import Path

import can

from firmware_sim.errors import DriveError
from firmware_sim.slcan.protocol import SlcanEngine

__all__ = ["PtyLinkError", "SlcanPtyAdapter"]

_POLL_S = 0.05
_TIOCPKT_FLUSHREAD = getattr(termios, "TIOCPKT_FLUSHREAD", 0x01)
_BITS_PER_CHAR = 10
"""8N1: a start bit, 8 data bits and a stop bit per character on a UART line."""


class PtyLinkError(DriveError):
    """The ``--pty-link`` path cannot be made a symlink to the pty.

    Example scenarios:
    - the path exists and is not a symlink (a file the user would lose);
    - its folder does not exist or is not writable.
    """


class SlcanPtyAdapter:
    """A Lawicel SLCAN adapter on a new pseudo-terminal, in front of ``bus``.

    Parameters
    ----------
    bus : can.BusABC
        The CAN bus behind the adapter (e.g. a python-can ``virtual`` channel the drive node shares).
        The adapter sends the client's frames on it and passes on what it receives.
    engine : SlcanEngine
        The protocol engine (default: a 1 Mbit/s bus).
    link : Path or None
        Also make a symlink to the pty at this path; removed by :meth:`close`.
    line_rate_baud : int or None
        Pace the adapter → client direction to this UART rate (8N1, 10 bits a character), as an adapter
        behind a real serial line; None: as fast as the pty takes it.
    rx_fifo_lines : int
        Lines the adapter holds for a slow client; a frame that finds the FIFO full is lost (overrun).
    owns_bus : bool
        :meth:`close` also shuts ``bus`` down.

    Use as a context manager, or call :meth:`start` and :meth:`close`.
    """

    def __init__(self, bus: can.BusABC, engine: SlcanEngine | None = None, link: Path | None = None,
                 line_rate_baud: int | None = None, rx_fifo_lines: int = 1024, owns_bus: bool = False) -> None:
        if line_rate_baud is not None and line_rate_baud <= 0:
            raise ValueError(f"line rate must be > 0 baud, got {line_rate_baud}")
        self.bus = bus
        self._owns_bus = owns_bus
        self.engine = engine or SlcanEngine()
        self.line_rate_baud = line_rate_baud
        self.bus_send_errors = 0
        """Frames the client sent that the bus refused (python-can CanError)."""
        master, slave = os.openpty()
        try:
            tty.setraw(slave)  # no echo and no CR → LF: the client sees exactly the adapter's bytes
            self.path = os.ttyname(slave)
        finally:
            os.close(slave)
        os.set_blocking(master, False)
        self._packet_mode = hasattr(termios, "TIOCPKT")
        if self._packet_mode:
            fcntl.ioctl(master, termios.TIOCPKT, struct.pack("i", 1))
        self._master = master
        self._lock = threading.Lock()  # the engine is shared by the serial and bus threads
        self._out: queue.Queue[tuple[bytes, bool]] = queue.Queue(maxsize=rx_fifo_lines)
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.link: Path | None = None
        if link is not None:
            try:
                self._make_link(Path(link))
            except BaseException:
                os.close(master)
                raise

    # --- life cycle -----------------------------------------------------------------------------
    def _make_link(self, link: Path) -> None:
        if link.exists() and not link.is_symlink():
            raise PtyLinkError(f"--pty-link {link}: exists and is not a symlink; not replacing it")
        tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
        try:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.path, tmp)
            os.replace(tmp, link)
        except OSError as exc:
            raise PtyLinkError(f"--pty-link {link}: cannot make the symlink: {exc.strerror}") from None
        self.link = link

    def start(self) -> SlcanPtyAdapter:
        """Start the bridge threads (idempotent)."""
        if not self._threads:
            for target in (self._serial_loop, self._bus_loop, self._writer_loop):
                t = threading.Thread(target=target, name=f"slcan-pty {target.__name__}", daemon=True)
                t.start()
                self._threads.append(t)
        return self

    def close(self) -> None:
        """Stop the threads, remove the symlink and close the pty (the client then sees a hang-up)."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                if self.link.is_symlink() and os.readlink(self.link) == self.path:
                    self.link.unlink()
            self.link = None
        if self._master >= 0:
            os.close(self._master)
            self._master = -1
            if self._owns_bus:
                self.bus.shutdown()

    def __enter__(self) -> SlcanPtyAdapter:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def counters(self) -> dict[str, int]:
        """The engine's counters and the bus's refusals, by name."""
        with self._lock:
            return {**self.engine.counters.as_dict(), "bus_send_errors": self.bus_send_errors}

    @property
    def client_connected(self) -> bool:
        """Whether a client has the pty open (as far as the last poll saw)."""
        return self._connected.is_set()

    # --- threads --------------------------------------------------------------------------------
    def _serial_loop(self) -> None:
        poller = select.poll()
        poller.register(self._master, select.POLLIN | select.POLLPRI)
        while not self._stop.is_set():
            events = poller.poll(_POLL_S * 1000)
            mask = events[0][1] if events else 0
            if mask & (select.POLLIN | select.POLLPRI):
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    continue
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise
                    data = b""
                if data and self._packet_mode:
                    if data[0] & _TIOCPKT_FLUSHREAD:
                        self._new_client()
                    data = data[1:] if data[0] == 0 else b""  # a status packet carries no data
                if data:
                    self._connected.set()
                    self._take(data)
                    continue
                if not mask & (select.POLLHUP | select.POLLERR):
                    continue
            if mask & (select.POLLHUP | select.POLLERR):
                if self._connected.is_set():
                    self._hang_up()
                self._stop.wait(_POLL_S / 2)  # a hung-up master polls ready at once: do not spin
            else:
                self._connected.set()  # no hang-up: a client has the slave side open

    def _take(self, data: bytes) -> None:
        with self._lock:
            replies, frames = self.engine.feed(data)
        for frame in frames:
            try:
                self.bus.send(frame)
            except can.CanError:
                self.bus_send_errors += 1
        if replies:
            self._put(replies, is_frame=False)

    def _new_client(self) -> None:
        """A client opened the port (its open flushed the port's input): a line left unfinished is not its."""
        self._connected.set()
        with self._lock:
            self.engine.hang_up()

    def _hang_up(self) -> None:
        self._connected.clear()
        with self._lock:
            self.engine.hang_up()
        # what the adapter wrote and nobody read must not reach the next client as stale lines
        with contextlib.suppress(termios.error, OSError):
            termios.tcflush(self._master, termios.TCIOFLUSH)

    def _put(self, data: bytes, is_frame: bool) -> None:
        if is_frame:
            try:
                self._out.put_nowait((data, True))
            except queue.Full:
                with self._lock:
                    self.engine.overrun()
            return
        while not self._stop.is_set():  # a reply waits for room: the client is throttled, not lied to
            try:
                self._out.put((data, False), timeout=_POLL_S)
                return
            except queue.Full:
                continue

    def _bus_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=_POLL_S)
            except can.CanError:
                continue
            if msg is None:
                continue
            with self._lock:
                line = self.engine.deliver(msg)
                if line is not None and not self._connected.is_set():
                    self.engine.overrun()  # nobody reads the port: the adapter's FIFO overflows
                    line = None
            if line is not None:
                self._put(line, is_frame=True)

    def _writer_loop(self) -> None:
        free_at = time.monotonic()
        while not self._stop.is_set():
            try:
                data, is_frame = self._out.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if self.line_rate_baud is not None:
                now = time.monotonic()
                if free_at > now:
                    self._stop.wait(free_at - now)
                free_at = max(free_at, now) + len(data) * _BITS_PER_CHAR / self.line_rate_baud
            if not self._write_all(data) and is_frame:
                with self._lock:
                    self.engine.overrun()

    def _write_all(self, data: bytes) -> bool:
        view = memoryview(data)
        while view and not self._stop.is_set():
            if not self._connected.is_set():
                return False
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                select.select([], [self._master], [], _POLL_S)
            except OSError:
                return False
        return not view
