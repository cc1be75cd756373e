"""The emulated SLCAN adapter against the kernel's slcan driver, and can-utils' slcanpty as a second SLCAN.

Skipped (with the reason) without the kernel pieces: run inside the VM of ``docker/vcan-vm.sh``, which
loads the ``slcan`` module and has ``vcan0``::

    docker/vcan-vm.sh "$PWD/.venv/bin/python" -m pytest -q tests/vcan/test_slcan_vm.py

1. ``pmsm-drive --interface slcan-pty`` (lockstep) + ``slcand -o -s8 -F PTY slcan0``: the drive behind
   the emulated adapter becomes a kernel CAN interface. ``candump slcan0`` sees its heartbeat, then the
   telemetry that ``cansend slcan0`` SYNC frames make it run; a ``cansend`` parameter read is answered.
2. ``slcanpty /dev/ptmx vcan0`` serves SLCAN for a lockstep drive on vcan0. python-can's ``slcan``
   interface plays the same SYNC sequence through slcanpty and through the emulated adapter: the drive's
   frames arrive the same, byte for byte, through either SLCAN implementation.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import can
import pytest
from vcan_support import (
    PMSM_DRIVE,
    SLOW,
    START_TIMEOUT_S,
    VCAN_CHANNEL,
    Capture,
    Proc,
    ProcRegistry,
    record,
)

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.e2e import next_counter

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(not Path("/sys/class/net", VCAN_CHANNEL).exists(),
                       reason=f"no {VCAN_CHANNEL} interface: run through docker/vcan-vm.sh (kernel CAN)"),
]

SLCAN_IF = "slcan0"
NODE = 5
"""Node id of this file's drives: apart from the integration suite's nodes 1 and 2 on a shared vcan0."""
NOT_REPEATED = {"McuStatus", "Heartbeat"}
SYNCS = 12


def _slcan_driver_loaded() -> bool:
    if Path("/sys/module/slcan").exists():
        return True
    if os.geteuid() == 0 and shutil.which("modprobe"):
        subprocess.run(["modprobe", "slcan"], capture_output=True, timeout=60, check=False)
    return Path("/sys/module/slcan").exists()


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"can-utils' {name} is not installed")
    return path


@pytest.fixture
def registry():
    reg = ProcRegistry()
    yield reg
    reg.stop_all()


def wait_line(proc: Proc, pattern: str, timeout: float, stream: str = "stdout") -> re.Match:
    deadline = time.monotonic() + timeout
    while True:
        text = proc.stdout() if stream == "stdout" else proc.stderr()
        if m := re.search(pattern, text, re.MULTILINE):
            return m
        if not proc.running():
            raise RuntimeError(f"{proc.name} exited ({proc.popen.returncode}): {proc.stderr()[-2000:]}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"{proc.name}: no {pattern!r} in {timeout:.0f} s: {proc.stderr()[-2000:]}")
        time.sleep(0.1)


def drive_behind_adapter(registry: ProcRegistry, workdir: Path, name: str) -> tuple[Proc, str]:
    proc = registry.add(Proc(name, [PMSM_DRIVE, "--interface", "slcan-pty", "--node-id", str(NODE),
                                    "--pacing", "lockstep"], workdir))
    return proc, wait_line(proc, r"^slcan-pty: (/dev/pts/\d+)$", START_TIMEOUT_S).group(1)


class Host:
    """Frames a host sends to node NODE, E2E counters included."""

    def __init__(self) -> None:
        self.codec = Codec(NODE)
        self.counters: dict[str, int] = {}

    def encode(self, name: str, **signals: float) -> can.Message:
        if not self.codec.is_protected(name):
            return self.codec.encode(name, **signals)
        c = self.counters.get(name, 0)
        self.counters[name] = next_counter(c)
        return self.codec.encode(name, Counter=c, **signals)

    @staticmethod
    def cansend_text(msg: can.Message) -> str:
        can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        return f"{can_id}#{bytes(msg.data).hex().upper()}"


def _name(codec: Codec, can_id: int, data: bytes, extended: bool) -> str | None:
    try:
        d = codec.decode(can.Message(arbitration_id=can_id, data=data, is_extended_id=extended), e2e=False)
    except Exception:
        return None
    return None if d is None else d.name


def _sequence(codec: Codec, can_id: int, data: bytes, extended: bool | None = None) -> int:
    """``Sequence`` of a BenchSyncDone frame."""
    ext = can_id > 0x7FF if extended is None else extended
    msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=ext)
    return int(codec.decode(msg, e2e=False).signals["Sequence"])


# =================================================================================================
# 1. the kernel's slcan driver attaches the emulated adapter
# =================================================================================================
def test_slcand_attaches_the_emulated_adapter_as_a_kernel_can_interface(registry, tmp_path):
    if os.geteuid() != 0:
        pytest.skip("slcand needs root (TIOCSETD N_SLCAN, interface rename)")
    if not _slcan_driver_loaded():
        pytest.skip("the kernel's slcan driver (module slcan) is not available")
    slcand = _tool("slcand")
    _tool("candump")
    _tool("cansend")
    if Path("/sys/class/net", SLCAN_IF).exists():
        pytest.skip(f"{SLCAN_IF} exists already")
    t0 = time.monotonic()
    drive, pty = drive_behind_adapter(registry, tmp_path, "drive-slcand")
    record("slcan VM: pmsm-drive slcan-pty ready", time.monotonic() - t0)
    attach = registry.add(Proc("slcand", [slcand, "-o", "-s8", "-F", pty, SLCAN_IF], tmp_path))
    deadline = time.monotonic() + 60 * SLOW
    while not Path("/sys/class/net", SLCAN_IF).exists():
        assert attach.running(), f"slcand exited: {attach.stderr()}"
        assert time.monotonic() < deadline, f"slcand made no {SLCAN_IF}: {attach.stderr()}"
        time.sleep(0.1)
    subprocess.run(["ip", "link", "set", "dev", SLCAN_IF, "up"], check=True, timeout=60)
    host = Host()
    codec = host.codec
    try:
        with Capture(registry, SLCAN_IF, tmp_path / "slcan0.log") as cap:
            # the marker frame of Capture.start went out through the adapter: cansend reaches the bus
            beat = codec.frame_id("Heartbeat")
            cap.wait_for(lambda f: f.can_id == beat, 30 * SLOW)  # a lockstep drive beats while idle
            req = host.encode("ParamRequest", Op=1, Index=0x0013, Value=0.0)
            subprocess.run(["cansend", SLCAN_IF, host.cansend_text(req)], check=True, timeout=60)
            resp = codec.frame_id("ParamResponse")
            answer = cap.wait_for(lambda f: f.can_id == resp, 30 * SLOW)
            value = codec.decode(can.Message(arbitration_id=resp, data=answer.data, is_extended_id=resp > 0x7FF),
                                 e2e=False).signals["Value"]
            assert value == NODE
            for seq in range(3):
                sync = host.encode("BenchSync", Ticks=10, Sequence=seq)
                subprocess.run(["cansend", SLCAN_IF, host.cansend_text(sync)], check=True, timeout=60)
            done = codec.frame_id("BenchSyncDone")
            cap.wait_for(lambda f: f.can_id == done and _sequence(codec, f.can_id, f.data) == 2, 30 * SLOW)
            frames = cap.bus_frames()
    finally:
        attach.stop(signal.SIGTERM, timeout=30)
        drive_rc = drive.stop(signal.SIGINT, timeout=60 * SLOW / 4)
    names = [_name(codec, f.can_id, f.data, f.can_id > 0x7FF) for f in frames]
    for name in ("Heartbeat", "TelemetrySpeed", "TelemetryCurrent", "ParamResponse", "BenchSyncDone"):
        assert name in names, f"{name} not seen on {SLCAN_IF}: {sorted(set(map(str, names)))}"
    assert names.count("TelemetrySpeed") == 3  # one slice per SYNC
    assert drive_rc == 0
    counters = re.search(r"slcan-pty adapter counters (\{.*\})", drive.stderr())
    assert counters and "'malformed': 0" in counters.group(1) and "'non_ascii': 0" in counters.group(1)
    record("slcan VM: slcand + candump/cansend, frames on slcan0", f"{len(frames)}", "")


# =================================================================================================
# 2. can-utils' slcanpty, a second SLCAN implementation, against the emulated adapter
# =================================================================================================
def _sync_sequence(bus: can.BusABC, codec: Codec) -> list[tuple[int, bool, bytes]]:
    """A parameter read and SYNCS lockstep SYNCs through ``bus``; the drive's frames, in order."""
    host = Host()
    got: list[tuple[int, bool, bytes]] = []
    done_id = codec.frame_id("BenchSyncDone")

    def until(pred, timeout=30 * SLOW) -> None:
        deadline = time.monotonic() + timeout
        while True:
            m = bus.recv(0.5)
            if m is not None:
                name = _name(codec, m.arbitration_id, bytes(m.data), m.is_extended_id)
                if name is not None and name not in NOT_REPEATED:
                    got.append((m.arbitration_id, m.is_extended_id, bytes(m.data)))
                if pred(m):
                    return
            assert time.monotonic() < deadline, f"timed out; got {len(got)} frames"

    bus.send(host.encode("ParamRequest", Op=1, Index=0x0013, Value=0.0))
    until(lambda m: m.arbitration_id == codec.frame_id("ParamResponse"))
    for seq in range(SYNCS):
        bus.send(host.encode("BenchSync", Ticks=10, Sequence=seq))
        until(lambda m, s=seq: m.arbitration_id == done_id
              and _sequence(codec, m.arbitration_id, bytes(m.data), m.is_extended_id) == s)
    return got


def test_slcanpty_and_the_emulated_adapter_deliver_the_same_frames(registry, tmp_path):
    slcanpty = _tool("slcanpty")
    if not shutil.which("stdbuf"):
        pytest.skip("stdbuf (coreutils) is needed to read slcanpty's pty name unbuffered")
    codec = Codec(NODE)

    # (a) the drive on vcan0, slcanpty in front of it
    drive_a = registry.add(Proc("drive-vcan-slcanpty", [PMSM_DRIVE, "--interface", "socketcan", "--channel",
                                                        VCAN_CHANNEL, "--node-id", str(NODE), "--pacing",
                                                        "lockstep"], tmp_path))
    bridge = registry.add(Proc("slcanpty", ["stdbuf", "-oL", slcanpty, "/dev/ptmx", VCAN_CHANNEL], tmp_path))
    pty_a = wait_line(bridge, r"slave pseudo-terminal is (/dev/pts/\d+)", 60 * SLOW).group(1)
    wait_line(drive_a, r"pmsm-drive: node", START_TIMEOUT_S, stream="stderr")
    bus = can.Bus(interface="slcan", channel=pty_a, bitrate=1_000_000, sleep_after_open=0)
    try:
        via_slcanpty = _sync_sequence(bus, codec)
    finally:
        bus.shutdown()
        bridge.stop(signal.SIGTERM)
        assert drive_a.stop(signal.SIGINT, timeout=60 * SLOW / 4) == 0

    # (b) a fresh drive behind the emulated adapter
    drive_b, pty_b = drive_behind_adapter(registry, tmp_path, "drive-slcan-pty")
    bus = can.Bus(interface="slcan", channel=pty_b, bitrate=1_000_000, sleep_after_open=0)
    try:
        via_adapter = _sync_sequence(bus, codec)
    finally:
        bus.shutdown()
        assert drive_b.stop(signal.SIGINT, timeout=60 * SLOW / 4) == 0

    speed = codec.frame_id("TelemetrySpeed")
    assert sum(1 for f in via_adapter if f[0] == speed) == SYNCS
    assert via_slcanpty == via_adapter
    record("slcan VM: frames compared, slcanpty = emulated adapter", f"{len(via_adapter)}", "")
