"""The unmodified ``canopen`` package as the client of the CANopen face (in process, virtual bus).

The face runs as ``pmsm-drive --protocol canopen --pacing realtime`` runs it (``serve`` in a thread);
the test is a user script: ``RemoteNode``/``BaseNode402`` with the shipped EDS, nothing else.
"""

from __future__ import annotations

import threading
import time
import uuid

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.canopen_face.face import CanopenFace
from firmware_sim.canopen_face.objects import eds_path
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

NODE = 7


class Bench:
    """A drive thread and a canopen master on one virtual channel."""

    def __init__(self) -> None:
        channel = f"pmsm-co-client-{uuid.uuid4().hex}"
        self.net = canopen.Network()
        self.net.connect(interface="virtual", channel=channel, receive_own_messages=False)
        self.boot: list[int] = []
        self.net.subscribe(0x700 + NODE, lambda _id, data, _t: self.boot.append(data[0]))
        self.node = BaseNode402(NODE, str(eds_path()))
        self.net.add_node(self.node)
        import can

        self._bus = can.Bus(interface="virtual", channel=channel)
        self.face = CanopenFace.for_drive(self._bus, Drive(cfg=DriveCfg(), controller="ptasmsc-v2"), NODE)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=serve, args=(self.face, PacingCfg(mode="realtime"), self._stop),
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.net.sync.stop()
        self._stop.set()
        self._thread.join(timeout=5)
        self.net.disconnect()
        self._bus.shutdown()

    def until(self, predicate, timeout: float = 3.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.01)
        return predicate()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def _enable(b: Bench, mode: str) -> BaseNode402:
    node = b.node
    node.nmt.state = "OPERATIONAL"
    node.setup_402_state_machine()
    node.state = "OPERATION ENABLED"
    node.op_mode = mode
    assert node.op_mode == mode
    return node


def test_boot_up_heartbeat_and_identity(bench):
    assert bench.until(lambda: 0x00 in bench.boot), "no boot-up message"
    assert bench.node.nmt.wait_for_heartbeat(timeout=1.0) == "PRE-OPERATIONAL"
    assert bench.node.sdo[0x1000].raw == 0x00020192
    assert bench.node.sdo[0x1008].raw == "pmsm-drive-emu emulated PMSM drive (CiA 402)"
    assert bench.node.sdo[0x1018][2].raw == 0x402
    bench.node.nmt.state = "OPERATIONAL"
    assert bench.until(lambda: bench.boot[-1] == 0x05)


def test_profile_velocity_by_sdo_and_tpdo_following_the_plant(bench):
    node = _enable(bench, "PROFILED VELOCITY")
    assert node.state == "OPERATION ENABLED"
    bench.net.sync.start(0.005)
    node.sdo["Target velocity"].raw = 100_000  # 100 rad/s
    samples: list[int] = []
    node.tpdo[2].add_callback(lambda m: samples.append(m["Velocity actual value"].raw))
    assert bench.until(lambda: samples and abs(samples[-1] - 100_000) < 1_000, timeout=5.0), samples[-5:]
    rising = [s for s in samples if s < 90_000]
    assert len(rising) >= 3 and rising == sorted(rising), "TPDO velocity does not follow the ramp"
    true_speed = bench.face.core.bench.status()[1]
    assert abs(node.tpdo[2]["Velocity actual value"].raw * 1e-3 - true_speed) < 2.0
    assert bench.until(lambda: node.statusword & 0x0400, timeout=1.0)  # target reached


def test_cyclic_synchronous_velocity_by_rpdo(bench):
    node = _enable(bench, "CYCLIC SYNCHRONOUS VELOCITY")
    bench.net.sync.start(0.005)
    node.rpdo[2]["Target velocity"].raw = -50_000
    node.rpdo[2].transmit()
    assert bench.until(lambda: abs(node.tpdo[2]["Velocity actual value"].raw + 50_000) < 1_000, timeout=5.0)
    assert node.sdo["Velocity demand value"].raw == -50_000


def test_quick_stop_ends_in_switch_on_disabled_at_standstill(bench):
    node = _enable(bench, "CYCLIC SYNCHRONOUS VELOCITY")
    node.sdo["Target velocity"].raw = 80_000
    assert bench.until(lambda: node.sdo["Velocity actual value"].raw > 75_000)
    node.state = "QUICK STOP ACTIVE"
    assert bench.until(lambda: node.state == "SWITCH ON DISABLED", timeout=3.0), node.state
    assert abs(node.sdo["Velocity actual value"].raw) < 1_000


def test_fault_emcy_and_reset(bench):
    node = _enable(bench, "PROFILED VELOCITY")
    node.sdo[0x1016][1].raw = 0x7F << 16 | 50  # watch node 127's heartbeat, 50 ms
    bench.net.send_message(0x77F, b"\x05")  # one heartbeat of the "master" starts the monitoring
    emcy = node.emcy.wait(0x8130, timeout=3.0)
    assert emcy is not None and emcy.register & 0x11 == 0x11  # generic + communication
    assert bench.until(lambda: node.state == "FAULT", timeout=3.0), node.state
    assert node.sdo[0x603F].raw == 0x8130
    assert node.sdo[0x1003][1].raw & 0xFFFF == 0x8130
    node.sdo[0x1016][1].raw = 0
    node.reset_from_fault()
    assert node.state == "OPERATION ENABLED"
    assert node.emcy.active == [] or node.emcy.log[-1].code == 0x0000


def test_pdo_remapping_by_sdo_takes_effect(bench):
    node = bench.node
    node.nmt.state = "PRE-OPERATIONAL"
    node.tpdo.read()
    tpdo = node.tpdo[4]
    tpdo.clear()
    tpdo.add_variable("Statusword")
    tpdo.add_variable("Position actual value")
    tpdo.trans_type = 255
    tpdo.event_timer = 10
    tpdo.enabled = True
    tpdo.save()
    assert node.sdo[0x1A03][0].raw == 2
    assert node.sdo[0x1A03][2].raw == 0x60640020
    node.nmt.state = "OPERATIONAL"
    assert tpdo.wait_for_reception(timeout=1.0) is not None
    assert len(tpdo.data) == 6
    assert tpdo["Statusword"].raw & 0x4F == 0x40  # switch on disabled
