"""How drive time advances against the wall clock, for any face: lockstep with a host, or real time.

A *face* (:class:`Face`) turns frames into core calls. The pacing loop takes frames from the bus
through the face's acceptance filter into a bounded receive FIFO (:class:`RxFifo`, depth
``CoreCfg.rx_fifo_depth``), as a CAN controller does: a frame that finds the FIFO full is dropped and
counted as an ``overrun``. The FIFO is serviced at slice boundaries.

- ``lockstep``: the drive runs only when the face's lockstep clock arrives: ``face.receive`` returns a
  :class:`SyncRequest` (DBC face: ``BenchSync`` with ``Ticks`` and ``Sequence``; the CANopen face: a
  SYNC 0x080). The loop runs ``ticks // slice_ticks`` slices (the face refuses, and counts, a request
  that is not a whole number of slices) and calls ``face.answer_sync(request)``. Deterministic and as
  fast as the bus allows. If the host falls silent for ``stall_timeout_s`` of wall time while the
  bridge is on, the loop calls ``face.stall(CommandTimeout)``: drive time cannot advance, so the
  watchdog (which runs on drive time) would never fire otherwise. Idle heartbeats (``face.send_idle``,
  every ``idle_heartbeat_s`` of wall time) go out only while no host steps the drive: before the first
  SYNC and once ``stall_timeout_s`` has passed without one. A stepped drive's frames therefore depend
  on the host's frames only, not on how fast the machine is: lockstep logs are reproducible.
- ``realtime``: drive time is locked to the wall clock (scaled by ``time_scale``). Between two slice
  deadlines the loop only moves frames from the bus into the FIFO (cheap: an id filter); at the
  deadline it takes what is already waiting on the bus (at most one FIFO depth), services the FIFO
  (at most its depth of frames) and runs the slice, so a flood can cost frames but never a slice. A
  slice that starts more than half a slice late is counted as late; more than ``resync_slices``
  behind, the schedule restarts from now instead of bursting to catch up. The objects that exist
  when the loop starts are frozen out of the garbage collector (``gc.freeze``), so a collection
  inside a slice scans only what slices allocated.
"""

from __future__ import annotations

import gc
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import can

from firmware_sim.core import DriveCore
from firmware_sim.mcu import layout

PACINGS = ("lockstep", "realtime")


@dataclass(frozen=True, slots=True)
class SyncRequest:
    """A lockstep clock frame: run ``ticks`` control ticks, then answer with ``sequence``."""

    ticks: int
    sequence: int


class Face(Protocol):
    """What the pacing loop needs of a protocol face."""

    bus: can.BusABC
    core: DriveCore

    def accepts(self, msg: can.Message) -> bool:
        """Acceptance filter: may this frame be for the drive (cheap, by id)?"""

    def receive(self, msg: can.Message) -> SyncRequest | None:
        """Apply one frame; a lockstep clock frame returns its request."""

    def run_slice(self) -> None:
        """One slice of the core plus the face's cyclic frames."""

    def answer_sync(self, request: SyncRequest) -> None:
        """The request's ticks have run."""

    def send_idle(self) -> None:
        """Lockstep, no clock frame for a while: show the drive is alive (heartbeat)."""

    def stall(self, code: int) -> None:
        """Lockstep host silent with the bridge on: trip with fault ``code``."""

    def shutdown(self) -> None:
        """Open the bridge and announce it."""


@dataclass(frozen=True, slots=True)
class PacingCfg:
    """Pacing settings (wall-clock seconds)."""

    mode: str = "lockstep"
    time_scale: float = 1.0
    """realtime: drive seconds per wall second (0.1 runs ten times slower than real time)."""
    stall_timeout_s: float = 1.0
    idle_heartbeat_s: float = 0.1
    resync_slices: int = 10


class RxFifo:
    """A bounded receive FIFO: frames past ``depth`` are dropped and counted as ``overrun`` in the core."""

    def __init__(self, face: Face) -> None:
        self._face = face
        self._depth = face.core.cfg.rx_fifo_depth
        self._frames: deque[can.Message] = deque()

    def push(self, msg: can.Message) -> None:
        if not self._face.accepts(msg):
            return
        if len(self._frames) >= self._depth:
            self._face.core.counters.error("overrun")
            return
        self._frames.append(msg)

    def fill_from(self, bus: can.BusABC) -> None:
        """Take frames that are already waiting on ``bus`` (no waiting), as the controller would have
        received them meanwhile; at most one FIFO depth of frames read, so a flood cannot hold the slice."""
        for _ in range(self._depth):
            msg = bus.recv(timeout=0.0)
            if msg is None:
                return
            self.push(msg)

    def service(self) -> SyncRequest | None:
        """Hand every queued frame to the face; returns the last lockstep request among them."""
        request = None
        while self._frames:
            got = self._face.receive(self._frames.popleft())
            if got is not None:
                request = got
        return request

    def __len__(self) -> int:
        return len(self._frames)


def serve(face: Face, pacing: PacingCfg, stop: threading.Event) -> None:
    """Run the face until ``stop`` is set (then open the bridge and announce it)."""
    try:
        if pacing.mode == "lockstep":
            _serve_lockstep(face, pacing, stop)
        else:
            _serve_realtime(face, pacing, stop)
    finally:
        face.shutdown()


def run_request(face: Face, request: SyncRequest, after_slice: Callable[[], None] | None = None) -> None:
    """Run the whole slices of a lockstep request and answer it; ``after_slice()`` after each slice."""
    for _ in range(request.ticks // face.core.slice_ticks):
        _guarded_slice(face)
        if after_slice is not None:
            after_slice()
    face.answer_sync(request)


class LockstepStepper:
    """Lockstep pacing without a thread or a wall clock: the host's frames are handed in one by one
    (:meth:`deliver`, called in the host's thread by an in-process link such as
    :class:`~firmware_sim.can_node.lockstep_link.LockstepLink`).

    Each frame goes through the acceptance filter and the receive FIFO and is serviced at once, and a
    SYNC runs its slices before :meth:`deliver` returns: the same frames in the same order as the
    threaded loop of :func:`serve`, which services each frame as it arrives too.

    ``after_slice()``, if given, is called after each slice (the link marks there which slice the
    drive's frames so far belong to).
    """

    def __init__(self, face: Face, after_slice: Callable[[], None] | None = None) -> None:
        self.face = face
        self._fifo = RxFifo(face)
        self._after_slice = after_slice

    def deliver(self, msg: can.Message) -> None:
        self._fifo.push(msg)
        request = self._fifo.service()
        if request is not None:
            run_request(self.face, request, self._after_slice)


def _guarded_slice(face: Face) -> None:
    try:
        face.run_slice()
    except Exception as exc:
        face.core.internal_fault(f"slice: {type(exc).__name__}: {exc}")


def _serve_lockstep(face: Face, pacing: PacingCfg, stop: threading.Event) -> None:
    """Lockstep: drive time advances only by SYNC. Wall time decides two things only: while no host
    is stepping the drive (before the first SYNC, or ``stall_timeout_s`` after the last one) an idle
    heartbeat every ``idle_heartbeat_s`` announces the drive; a host silent for ``stall_timeout_s``
    with the bridge on trips it. While a host steps it, every frame comes from a SYNC or a host frame,
    so two runs of one host script give the same frames however slow the machine is."""
    core = face.core
    fifo = RxFifo(face)
    last_sync = last_beat = time.monotonic()
    powered = False
    stepping = False  # a host has sent a SYNC within stall_timeout_s
    while not stop.is_set():
        msg = face.bus.recv(timeout=pacing.idle_heartbeat_s)
        now = time.monotonic()
        request = None
        if msg is not None:
            fifo.push(msg)
            request = fifo.service()
        if core.powered and not powered:
            last_sync = now  # the stall timer starts when the bridge comes on, not at the last SYNC
        powered = core.powered
        if request is not None:
            run_request(face, request)
            last_sync = now
            stepping = True
            continue
        if now - last_sync > pacing.stall_timeout_s:
            if core.powered:
                face.stall(layout.FAULT_COMMAND_TIMEOUT)  # announces the fault (heartbeat, emergency)
                powered = core.powered
                last_beat = now
            stepping = False  # the host has gone: announce the drive again
        if not stepping and now - last_beat >= pacing.idle_heartbeat_s:
            face.send_idle()
            last_beat = now


def _serve_realtime(face: Face, pacing: PacingCfg, stop: threading.Event) -> None:
    # Everything built so far (the drive, compiled kernels, the databases) lives as long as the drive:
    # moved out of the collector's reach, a collection scans only what slices allocate since, so a
    # full collection cannot stall a slice for the whole heap's time.
    gc.collect()
    gc.freeze()
    core = face.core
    fifo = RxFifo(face)
    period = core.slice_s / pacing.time_scale
    start = time.monotonic()
    k = 0
    while not stop.is_set():
        deadline = start + k * period
        now = time.monotonic()
        while now < deadline:
            msg = face.bus.recv(timeout=deadline - now)
            if msg is not None:
                fifo.push(msg)
            now = time.monotonic()
        if now - deadline > 0.5 * period:
            core.late_slices += 1
        if now - deadline > pacing.resync_slices * period:
            start, k = now, 0
        fifo.fill_from(face.bus)  # a late slice had no time to wait: take what arrived meanwhile
        fifo.service()
        _guarded_slice(face)
        k += 1
