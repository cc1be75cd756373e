"""A SYNC that covers several slices (the default on the embedded link) logs exactly the frames of one SYNC per
slice, minus SYNCs: every drive frame and every host frame, in the same order, with the same time stamp and data."""

from __future__ import annotations

from pathlib import Path

import pytest
from lockstep_support import play_logged

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.lockstep_link import LockstepLink
from firmware_sim.can_node.node import DriveNode
from firmware_sim.drive import Drive
from host.embedded import EmbeddedDrive
from host.errors import HostError
from host.scenario import load_scenario
from host.simulate import drive_cfg_for
from host.supervisor import Supervisor, SupervisorCfg

REPO = Path(__file__).resolve().parents[1]
CODEC = Codec(1)
SYNC_IDS = {f"{CODEC.frame_id(name):08X}" for name in ("BenchSync", "BenchSyncDone")}
MCU_STATUS = f"{CODEC.frame_id('McuStatus'):03X}"  # tick execution times of this machine: compared by id only


def _run(tmp: Path, scenario: str, controller: str, sync_slices: int) -> tuple[list[tuple[str, ...]], int, Supervisor]:
    """(frames without SYNCs: (stamp, id, data, direction), SYNC frames, supervisor) of one run."""
    sc = load_scenario(REPO / "scenarios" / f"{scenario}.toml")
    log = tmp / f"{scenario}-{sync_slices}.log"
    with EmbeddedDrive(drive_cfg_for(sc), controller=controller) as emb:
        sup = play_logged(emb.host_bus, log, sc, controller, SupervisorCfg(max_sync_slices=sync_slices))
    frames, syncs = [], 0
    for line in log.read_text().splitlines():
        stamp, _, frame, *rest = line.split()
        fid, data = frame.split("#", 1)
        if fid in SYNC_IDS:
            syncs += 1
            continue
        frames.append((stamp, fid, "" if fid == MCU_STATUS else data, *rest))
    return frames, syncs, sup


@pytest.mark.parametrize(("scenario", "controller"), [
    ("case3_reversal", "ptasmsc-v2"),   # ramps: a setpoint every slice
    ("case4_load_step", "pi-paper"),    # a load step
    ("case6b_sine_load", "ptasmsc-v1"),  # a sinusoidal load starting inside the run
    ("case6d_noise_shift", "ptsmc"),    # noise and a plant shift
])
def test_several_slices_per_sync_log_the_same_frames_as_one(tmp_path, scenario, controller):
    one, syncs_one, sup_one = _run(tmp_path, scenario, controller, 1)
    many, syncs_many, sup_many = _run(tmp_path, scenario, controller, 50)
    assert sup_one.sync_slices == 1 and sup_many.sync_slices == 50
    assert len(one) > 1000
    assert syncs_many < syncs_one  # fewer SYNCs ...
    for k, (a, b) in enumerate(zip(one, many, strict=True)):  # ... and nothing else changed, frame by frame
        assert a == b, f"frame {k}"
    assert sup_many.drive_time_s == sup_one.drive_time_s
    assert sup_many.refused_frames() == sup_one.refused_frames() == {}


def test_a_long_quiet_stretch_takes_one_sync_per_setpoint_period(tmp_path):
    """The 10 s benchmark scenario: the host sends a setpoint every 10 ms, so a SYNC covers up to 10 slices."""
    sc = load_scenario(REPO / "benchmarks" / "lockstep_10s.toml")
    with EmbeddedDrive(drive_cfg_for(sc)) as emb:
        sup = Supervisor(emb.host_bus, tmp_path / "run.log", SupervisorCfg())
        try:
            sup.bring_up("ptasmsc-v2")
            seq = sup._seq
            sup.play(sc)
            assert 1000 <= sup._seq - seq <= 1100  # 10 000 slices in about 1000 SYNCs
        finally:
            sup.bring_down()
            sup.close()


def test_link_marks_each_drive_frame_with_the_end_of_its_slice():
    link = LockstepLink("t")
    node = DriveNode(link.drive, Drive())
    link.attach(node)
    codec = Codec(1)
    link.host.send(codec.encode("ParamRequest", Op=1, Index=0x0010, Value=0.0))  # answered before any slice
    link.host.send(codec.encode("BenchSync", Ticks=30, Sequence=1))  # three slices of 1 ms
    got = []
    while (msg := link.host.recv(timeout=0.0)) is not None:
        got.append((codec.decode(msg, e2e=False).name, link.host.last_slice_end_us))
    assert got[0] == ("ParamResponse", 1000)  # belongs to the slice that follows it
    assert [t for name, t in got if name == "TelemetrySpeed"] == [1000, 2000, 3000]
    assert got[-1] == ("BenchSyncDone", None)  # sent after the last slice: no slice of its own yet
    link.shutdown()


def test_other_buses_keep_one_slice_per_sync_and_bad_settings_are_refused(tmp_path):
    import can

    bus = can.Bus(interface="virtual", channel="test-lockstep-sync", rx_queue_size=0)
    try:
        sup = Supervisor(bus, tmp_path / "x.log", SupervisorCfg(max_sync_slices=50))
        assert sup.sync_slices == 1  # its frames do not say their slice: the SYNC stamps them
        sup.close()
    finally:
        bus.shutdown()
    for bad in (0, 6554):
        with pytest.raises(HostError, match="max_sync_slices"):
            SupervisorCfg(max_sync_slices=bad)
