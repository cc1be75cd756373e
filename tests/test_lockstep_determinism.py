"""Lockstep logs are reproducible: while a host steps the drive with SYNCs, no frame depends on wall time.

Old behaviour (pacing.py before k-lockstep): an idle heartbeat every 0.1 s of *wall* time without a
received frame, also between SYNCs, so a slow host got extra heartbeats (and shifted AliveCounters) at
places that differ from run to run. Here the host is deliberately slower than the idle period between
SYNCs (but faster than the stall timeout): the drive's frames must be the same in two runs and exactly
the ones drive time asks for.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import can

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.node import DriveNode
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.drive import Drive

PACING = PacingCfg(mode="lockstep", stall_timeout_s=0.6, idle_heartbeat_s=0.05)
GAP_S = 0.2
"""Host pause between SYNCs: four idle periods, a third of the stall timeout."""
SLICES_PER_SYNC = 40


@contextmanager
def _served_drive() -> Iterator[tuple[DriveNode, can.BusABC, Codec]]:
    """(node, host bus, codec): a drive served with PACING in a thread on a private virtual channel,
    stopped and closed on exit."""
    channel = f"det-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    host = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(node_bus, Drive())
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(node, PACING, stop), daemon=True)
    thread.start()
    try:
        yield node, host, Codec(1)
    finally:
        stop.set()
        thread.join(5)
        host.shutdown()
        node_bus.shutdown()


def _frames_after_first_sync(syncs: int, gap_s: float = GAP_S) -> list[tuple[str, bytes]]:
    """(name, data) of every drive frame from the first SYNC on; McuStatus data blanked (wall-time figures)."""
    got: list[tuple[str, bytes]] = []
    with _served_drive() as (node, host, codec):
        def sync(seq: int) -> None:
            host.send(codec.encode("BenchSync", Ticks=SLICES_PER_SYNC * node.core.slice_ticks, Sequence=seq))
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                msg = host.recv(timeout=0.5)
                if msg is None:
                    continue
                d = codec.decode(msg, e2e=False)
                if d is None:
                    continue
                got.append((d.name, bytes(8) if d.name == "McuStatus" else d.data))
                if d.name == "BenchSyncDone" and d.signals["Sequence"] == seq:
                    return
            raise AssertionError(f"SYNC {seq} not answered")

        # Before the first SYNC the drive announces itself every idle period of wall time (by design), and
        # each beat advances the Heartbeat's alive counter. Start right after the second beat, so that both
        # runs enter lockstep with two beats sent (a fixed sleep raced the third on a loaded machine).
        beats, deadline = 0, time.monotonic() + 5
        while beats < 2:
            msg = host.recv(timeout=max(0.0, deadline - time.monotonic()))
            assert msg is not None, "the drive did not announce itself"
            d = codec.decode(msg, e2e=False)
            beats += d is not None and d.name == "Heartbeat"
        host.send(codec.encode("SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0))
        steps = (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION)
        for seq in range(1, syncs + 1):
            cw = steps[seq - 1] if seq <= len(steps) else Controlword.ENABLE_OPERATION  # feeds the watchdog
            host.send(codec.encode("Command", Controlword=int(cw)))
            sync(seq)
            if seq < syncs:
                time.sleep(gap_s)
        assert node.state == State.OPERATION_ENABLED
    return got


def test_two_lockstep_runs_on_a_slow_host_give_the_same_frames():
    a = _frames_after_first_sync(8)
    b = _frames_after_first_sync(8, gap_s=GAP_S * 1.5)
    assert a == b
    slices = 8 * SLICES_PER_SYNC
    beats = [name for name, _ in a].count("Heartbeat")
    # cyclic every 100 slices + one per state change (3 transitions); no idle beat between SYNCs
    assert beats == slices // 100 + 3, beats


def test_idle_heartbeats_before_the_first_sync_and_after_the_host_has_gone():
    with _served_drive() as (node, host, codec):
        def heartbeats(for_s: float) -> int:
            n, end = 0, time.monotonic() + for_s
            while (left := end - time.monotonic()) > 0:
                msg = host.recv(timeout=left)
                if msg is not None and (d := codec.decode(msg, e2e=False)) is not None and d.name == "Heartbeat":
                    n += 1
            return n

        assert heartbeats(0.3) >= 2  # announced before any SYNC
        host.send(codec.encode("BenchSync", Ticks=node.core.slice_ticks, Sequence=1))
        assert heartbeats(0.4) == 0  # stepped (below the 0.6 s stall timeout): silent
        assert heartbeats(0.8) >= 2  # the host has gone for > 0.6 s: announced again
