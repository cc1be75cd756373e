"""How drive time advances against the wall clock: lockstep with a host, or real time.

- ``lockstep``: the node runs only when the host's ``BenchSync`` arrives (``Ticks`` ticks, in
  slices), then answers ``BenchSyncDone``. Deterministic and as fast as the bus allows. If the host
  falls silent for ``stall_timeout_s`` of wall time while the bridge is on, the node opens the
  bridge with fault CommandTimeout: drive time cannot advance, so the watchdog (which runs on
  drive time) would never fire otherwise.
- ``realtime``: drive time is locked to the wall clock (scaled by ``time_scale``): each slice runs,
  then the node sleeps until the next slice's deadline, receiving frames meanwhile. A slice that
  starts more than half a slice late is counted as late; more than ``resync_slices`` behind, the
  schedule restarts from now instead of bursting to catch up.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from firmware_sim.can_node.cia402 import POWERED
from firmware_sim.can_node.node import DriveNode
from firmware_sim.mcu import layout

PACINGS = ("lockstep", "realtime")


@dataclass(frozen=True, slots=True)
class PacingCfg:
    """Pacing settings (wall-clock seconds)."""

    mode: str = "lockstep"
    time_scale: float = 1.0
    """realtime: drive seconds per wall second (0.1 runs ten times slower than real time)."""
    stall_timeout_s: float = 1.0
    idle_heartbeat_s: float = 0.1
    resync_slices: int = 10


def serve(node: DriveNode, pacing: PacingCfg, stop: threading.Event) -> None:
    """Run the node until ``stop`` is set (then open the bridge and announce it)."""
    try:
        if pacing.mode == "lockstep":
            _serve_lockstep(node, pacing, stop)
        else:
            _serve_realtime(node, pacing, stop)
    finally:
        node.shutdown()


def _serve_lockstep(node: DriveNode, pacing: PacingCfg, stop: threading.Event) -> None:
    last_sync = last_beat = time.monotonic()
    powered = False
    while not stop.is_set():
        msg = node.bus.recv(timeout=pacing.idle_heartbeat_s)
        now = time.monotonic()
        decoded = node.receive(msg) if msg is not None else None
        if node.state in POWERED and not powered:
            last_sync = now  # the stall timer starts when the bridge comes on, not at the last SYNC
        powered = node.state in POWERED
        if decoded is not None and decoded.name == "BenchSync":
            ticks = int(decoded.signals["Ticks"])
            while ticks >= node.cfg.slice_ticks:
                node.run_slice()
                ticks -= node.cfg.slice_ticks
            if ticks:
                node.drive.run(ticks, 0.0)
            node.send_sync_done(int(decoded.signals["Sequence"]))
            last_sync = last_beat = now
            continue
        if now - last_beat >= pacing.idle_heartbeat_s:
            if node.state in POWERED and now - last_sync > pacing.stall_timeout_s:
                node.trip(layout.FAULT_COMMAND_TIMEOUT)
            else:
                node.send_heartbeat()
            last_beat = now


def _serve_realtime(node: DriveNode, pacing: PacingCfg, stop: threading.Event) -> None:
    period = node.slice_s / pacing.time_scale
    start = time.monotonic()
    k = 0
    while not stop.is_set():
        deadline = start + k * period
        now = time.monotonic()
        while now < deadline:
            msg = node.bus.recv(timeout=deadline - now)
            if msg is not None:
                node.receive(msg)
            now = time.monotonic()
        if now - deadline > 0.5 * period:
            node.late_slices += 1
        if now - deadline > pacing.resync_slices * period:
            start, k = now, 0
        while (msg := node.bus.recv(timeout=0.0)) is not None:
            node.receive(msg)
        node.run_slice()
        k += 1
