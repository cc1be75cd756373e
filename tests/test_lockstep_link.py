"""The embedded drive on a LockstepLink (no thread, no deep copy) logs the same frames as a node thread on
python-can's virtual bus, the path ``pmsm-host run`` took before; both ends are python-can buses."""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import can
import pytest
from lockstep_support import play_logged

from firmware_sim.can_node.lockstep_link import LockstepLink
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.drive import Drive
from host.embedded import EmbeddedDrive
from host.scenario import load_scenario
from host.simulate import drive_cfg_for
from host.supervisor import SupervisorCfg

REPO = Path(__file__).resolve().parents[1]
MCU_STATUS = "034"  # node 1's McuStatus: tick execution times of this machine, compared by id only


def _play(bus: can.BusABC, log: Path, scenario: str, controller: str, cfg: SupervisorCfg | None = None) -> None:
    play_logged(bus, log, load_scenario(REPO / "scenarios" / f"{scenario}.toml"), controller, cfg)


def _threaded_virtual_run(log: Path, scenario: str, controller: str) -> None:
    """The old embedded path: a node thread running pacing.serve on a python-can virtual channel."""
    sc = load_scenario(REPO / "scenarios" / f"{scenario}.toml")
    channel = f"old-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
    host_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
    node = DriveNode(node_bus, Drive(cfg=drive_cfg_for(sc), controller=controller),
                     NodeCfg(node_id=1, watchdog_timeout_s=0.1))
    stop = threading.Event()
    # no pre-SYNC announcement: on wall time, it may or may not fall before the host's first SYNC
    pacing = PacingCfg(mode="lockstep", idle_heartbeat_s=30.0, stall_timeout_s=60.0)
    thread = threading.Thread(target=serve, args=(node, pacing, stop), daemon=True)
    thread.start()
    try:
        _play(host_bus, log, scenario, controller)
    finally:
        stop.set()
        thread.join(5)
        host_bus.shutdown()
        node_bus.shutdown()


SYNC_IDS = ("1BE08021", "1BE08022")  # node 1's BenchSync and BenchSyncDone


def _frames(log: Path, syncs: bool = True) -> list[tuple[str, str, str]]:
    out = []
    for line in log.read_text().splitlines():
        stamp, _, frame = line.split()[:3]
        fid, data = frame.split("#", 1)
        if syncs or fid not in SYNC_IDS:
            out.append((stamp, fid, "" if fid == MCU_STATUS else data))
    return out


@pytest.mark.parametrize(("scenario", "controller"), [("case2_step", "ptasmsc-v2"), ("case4_load_step", "pi-paper")])
def test_link_logs_the_same_frames_as_the_threaded_virtual_bus(tmp_path, scenario, controller):
    _threaded_virtual_run(tmp_path / "old.log", scenario, controller)
    sc = load_scenario(REPO / "scenarios" / f"{scenario}.toml")
    with EmbeddedDrive(drive_cfg_for(sc), controller=controller) as emb:  # one SYNC per slice, as the old path
        _play(emb.host_bus, tmp_path / "new.log", scenario, controller, SupervisorCfg(max_sync_slices=1))
    old, new = _frames(tmp_path / "old.log"), _frames(tmp_path / "new.log")
    assert len(old) > 3000
    assert new == old  # time stamp, id and data of every frame (McuStatus data aside)
    with EmbeddedDrive(drive_cfg_for(sc), controller=controller) as emb:  # the default: several slices per SYNC
        _play(emb.host_bus, tmp_path / "many.log", scenario, controller)
    assert _frames(tmp_path / "many.log", syncs=False) == _frames(tmp_path / "old.log", syncs=False)


def test_both_ends_are_python_can_buses_and_every_frame_passes_send_and_recv():
    link = LockstepLink("t")
    assert isinstance(link.host, can.BusABC) and isinstance(link.drive, can.BusABC)
    node = DriveNode(link.drive, Drive())
    link.attach(node)
    from firmware_sim.can_node.database import Codec

    codec = Codec(1)
    link.host.send(codec.encode("BenchSync", Ticks=100, Sequence=7))  # ten slices, run before send returns
    got = []
    while (msg := link.host.recv(timeout=0.0)) is not None:
        assert msg.is_rx and msg.channel == "t"
        got.append(codec.decode(msg, e2e=False).name)
    assert got[-1] == "BenchSyncDone" and got.count("TelemetrySpeed") == 10
    assert node.drive_time_us == 10_000
    t0 = time.perf_counter()
    assert link.host.recv(timeout=0.2) is None  # waits its timeout, as any bus
    assert 0.15 < time.perf_counter() - t0 < 2.0
    reader = can.BufferedReader()
    notifier = can.Notifier(link.host, [reader], timeout=0.05)  # another thread reads the host end
    try:
        link.host.send(codec.encode("BenchSync", Ticks=10, Sequence=9))
        names = []
        while (msg := reader.get_message(timeout=2.0)) is not None:
            names.append(codec.decode(msg, e2e=False).name)
            if names[-1] == "BenchSyncDone":
                break
        assert names[-1] == "BenchSyncDone" and "TelemetrySpeed" in names
    finally:
        notifier.stop()
    link.shutdown()
    with pytest.raises(can.CanOperationError):
        link.host.send(codec.encode("BenchSync", Ticks=10, Sequence=8))
