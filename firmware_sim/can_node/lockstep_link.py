"""A private two-ended python-can bus on which a host steps an in-process drive in lockstep, in one thread.

:class:`LockstepLink` joins a host end and a drive end, both :class:`can.BusABC`: every frame goes
through ``send`` on one end and ``recv`` (or the drive face's receive path) on the other, so loggers,
``Notifier``\\ s and wrappers of either end see every frame as on any python-can interface. What it
saves over python-can's ``virtual`` bus between two threads:

- **No thread hand-off per slice.** A frame the host sends is delivered to the drive *synchronously*
  (:class:`~firmware_sim.can_node.pacing.LockstepStepper`: acceptance filter, receive FIFO, the face's
  receive; a ``BenchSync`` runs its slices before ``send`` returns). The drive's frames wait in the
  host end's queue until the host reads them. The frame order is exactly that of the threaded lockstep
  loop (:func:`~firmware_sim.can_node.pacing.serve`), which also services each frame as it arrives.
- **Signals wait for the frame.** SIGINT, SIGTERM and SIGHUP are blocked while a host frame is
  handled (a SYNC's slices run to their answer, as in a drive thread), then raised in the host.
- **No deep copy.** The ``Message`` object is handed over (``virtual`` deep-copies it for every
  receiver). Both senders build a fresh ``Message`` per frame and never touch it after ``send``; the
  receiving end stamps it as ``virtual`` does (``timestamp`` = wall time, ``channel``, ``is_rx``).

- **Each drive frame names its slice.** After each slice the link marks the frames the drive has
  sent since the previous mark (during the slice, or while it handled host frames before it) with
  the drive time at the slice's end; reading a frame on the host end sets
  :attr:`_HostEnd.last_slice_end_us`. A host can therefore let one ``BenchSync`` cover several slices
  and still stamp every frame as a one-slice-per-SYNC host does (:class:`~host.supervisor.Supervisor`).

No wall-clock work: no idle heartbeat and no stall trip (the host is this process: when it stops,
the drive stops with it). Drive time advances only by the host's SYNCs, as in any lockstep run.
"""

from __future__ import annotations

import signal
import threading
import time
from collections import deque
from typing import Any

import can

from firmware_sim.can_node.pacing import Face, LockstepStepper


class _End(can.BusABC):
    """One end of a :class:`LockstepLink`."""

    def __init__(self, link: LockstepLink, name: str, **kwargs: Any) -> None:
        super().__init__(channel=link.channel, **kwargs)
        self._link = link
        self.channel_info = f"lockstep link {link.channel} ({name} end)"
        self.inbox: deque[can.Message] = deque()
        self._arrived = threading.Condition()
        self._waiting = 0
        self._open = True

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        return (self._pop() if self.inbox else None), False

    def _pop(self) -> can.Message:
        return self.inbox.popleft()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next waiting frame that passes the filters. The other end sends only when some thread
        calls it, so the thread that steps the drive finds its answers waiting; another thread (a
        ``can.Notifier``) waits up to ``timeout`` for a frame, as on any bus."""
        self._check_open()
        while self.inbox:  # the common case: the answer is waiting
            msg = self._pop()
            if self._filters is None or self._matches_filters(msg):
                return msg
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while self.inbox:
                msg = self._pop()
                if self._filters is None or self._matches_filters(msg):
                    return msg
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            with self._arrived:
                self._waiting += 1
                try:
                    self._arrived.wait_for(lambda: self.inbox or not self._open, left)
                finally:
                    self._waiting -= 1
            self._check_open()

    def _deliver(self, msg: can.Message) -> None:
        """Queue a frame from the other end and wake a waiting reader."""
        self.inbox.append(msg)
        if self._waiting:
            with self._arrived:
                self._arrived.notify_all()

    def _hand_over(self, msg: can.Message) -> can.Message:
        msg.timestamp = time.time()
        msg.channel = self._link.channel
        msg.is_rx = True
        return msg

    def shutdown(self) -> None:
        super().shutdown()
        self._open = False
        with self._arrived:
            self._arrived.notify_all()


_DEFERRED_SIGNALS = frozenset(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                              if hasattr(signal, name))


class _HostEnd(_End):
    """The host's end; besides the frames, it knows the slice each of the drive's frames belongs to."""

    slice_stamps = True
    """Frames read here name their slice (:attr:`last_slice_end_us`); a host may SYNC several slices at once."""

    def __init__(self, link: LockstepLink, name: str, **kwargs: Any) -> None:
        super().__init__(link, name, **kwargs)
        self._arrived_total = 0  # frames ever queued here
        self._read_total = 0  # frames ever taken out
        self._marks: deque[tuple[int, int]] = deque()
        """(n, t): the queued frames before the n-th not covered by an earlier mark ended at drive time t (µs)."""
        self.last_slice_end_us: int | None = None
        """Drive time (µs) at the end of the slice of the frame read last; None: its slice has not ended yet
        (a frame the drive sent after its last slice, such as ``BenchSyncDone``)."""

    def _deliver(self, msg: can.Message) -> None:
        self._arrived_total += 1
        self.inbox.append(msg)
        if self._waiting:
            with self._arrived:
                self._arrived.notify_all()

    def _pop(self) -> can.Message:
        index = self._read_total
        self._read_total = index + 1
        marks = self._marks
        while marks and marks[0][0] <= index:
            marks.popleft()
        self.last_slice_end_us = marks[0][1] if marks else None
        return self.inbox.popleft()

    def mark_slice_end(self, time_us: int) -> None:
        """A slice of the drive ended at ``time_us``: the frames queued since the last mark belong to it."""
        n = self._arrived_total
        if n > (self._marks[-1][0] if self._marks else self._read_total):
            self._marks.append((n, time_us))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_open()
        stepper = self._link.stepper
        if stepper is None:
            return
        # A drive in its own thread or process finishes its slices whatever the host's thread is told;
        # here they run in the host's thread, so a signal waits until the frame (a SYNC: its slices and
        # answer) has been handled, and is then raised in the host as before.
        if not hasattr(signal, "pthread_sigmask"):
            stepper.deliver(self._hand_over(msg))
            return
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _DEFERRED_SIGNALS)
        try:
            stepper.deliver(self._hand_over(msg))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class _DriveEnd(_End):
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            self._check_open()
        host = self._link.host
        if host._open:
            msg.timestamp = time.time()  # _hand_over, inline: every frame of the drive passes here
            msg.channel = self._link.channel
            msg.is_rx = True
            host._deliver(msg)


class LockstepLink:
    """The host end (:attr:`host`) and the drive end (:attr:`drive`) of a private in-process bus.

    Build the drive's face on :attr:`drive`, then :meth:`attach` it; from then on every frame sent on
    :attr:`host` is delivered to the face at once.
    """

    def __init__(self, channel: str = "lockstep0") -> None:
        self.channel = channel
        self.stepper: LockstepStepper | None = None
        self.host: _HostEnd = _HostEnd(self, "host")
        self.drive: _DriveEnd = _DriveEnd(self, "drive")

    def attach(self, face: Face) -> None:
        """Deliver the host's frames to ``face`` (whose ``bus`` must be :attr:`drive`)."""
        if face.bus is not self.drive:
            raise ValueError("the face must send on the link's drive end")
        host, core = self.host, face.core
        self.stepper = LockstepStepper(face, after_slice=lambda: host.mark_slice_end(core.time_us))

    def shutdown(self) -> None:
        self.stepper = None
        self.host.shutdown()
        self.drive.shutdown()
