"""Cyclic synchronous torque (CST, 0x6060 = 10) with the unmodified ``canopen`` client (in process).

The drive runs as ``pmsm-drive --protocol canopen --pacing realtime`` runs it (``serve`` in a thread,
the Bench of test_canopen_client.py); the test is a user script: ``BaseNode402`` with the shipped EDS,
an RPDO remapped to 0x6071 target torque, a TPDO to drive time 0x200C + velocity 0x606C.

Checked against J·dω/dt = T − B·ω − T_L (no load): from (t0, ω0) with a constant torque T,
ω(t) = T/B + (ω0 − T/B)·exp(−B·(t − t0)/J).
"""

from __future__ import annotations

import math

import pytest
from test_canopen_client import Bench

SW_TARGET_REACHED, SW_INTERNAL_LIMIT = 1 << 10, 1 << 11


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def _cst_node(b: Bench):
    """Remap RPDO4 → 0x6071 and TPDO4 → (0x200C drive time, 0x606C velocity), TPDO3 synchronous;
    then operation enabled in CST."""
    node = b.node
    assert node.nmt.wait_for_heartbeat(timeout=2.0) == "PRE-OPERATIONAL"
    node.rpdo.read()
    node.tpdo.read()
    rpdo = node.rpdo[4]
    rpdo.clear()
    rpdo.add_variable("Target torque")
    rpdo.trans_type = 1
    rpdo.enabled = True
    rpdo.save()
    tpdo = node.tpdo[4]
    tpdo.clear()
    tpdo.add_variable(0x200C)
    tpdo.add_variable("Velocity actual value")
    tpdo.trans_type = 1
    tpdo.enabled = True
    tpdo.save()
    node.tpdo[3].trans_type = 1
    node.tpdo[3].enabled = True
    node.tpdo[3].save()
    node.nmt.state = "OPERATIONAL"
    node.setup_402_state_machine()
    node.state = "OPERATION ENABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
    assert node.sdo[0x6061].raw == 10
    return node


def _samples(node) -> list[tuple[float, float]]:
    """(drive time s, velocity rad/s) of every TPDO4 from now on."""
    out: list[tuple[float, float]] = []
    node.tpdo[4].add_callback(lambda m: out.append((m[0].raw * 1e-6, m[1].raw * 1e-3)))
    return out


def test_cst_torque_follows_the_target_and_speed_the_equation(bench):
    node = _cst_node(bench)
    motor = bench.face.core.drive.motor
    rated = node.sdo[0x6076].raw * 1e-3  # N·m
    assert rated == pytest.approx(35.0 * motor.K_t, rel=1e-3)
    samples = _samples(node)
    bench.net.sync.start(0.005)
    per_mille = 13  # 0.5 N·m
    torque = per_mille * rated / 1000.0
    node.rpdo[4]["Target torque"].raw = per_mille
    node.rpdo[4].transmit()
    assert bench.until(lambda: abs(node.tpdo[3]["Torque actual value"].raw - per_mille) <= 1, timeout=3.0), \
        node.tpdo[3]["Torque actual value"].raw
    assert bench.until(lambda: samples and samples[-1][1] > 20.0, timeout=5.0)
    assert node.statusword & SW_TARGET_REACHED and not node.statusword & SW_INTERNAL_LIMIT
    # the speed rises as J·dω/dt = T − B·ω: compare 0.2 s of samples with the solution from the first
    assert bench.until(lambda: samples[-1][0] - samples[0][0] > 0.3, timeout=10.0)
    t_start = samples[0][0] + 0.05  # past the first SYNC cycles and the current rise
    window = [s for s in samples if t_start <= s[0] <= t_start + 0.2]
    assert len(window) > 10
    (t0, w0), J, B = window[0], motor.J, motor.B
    for t, w in window[1:]:
        expected = torque / B + (w0 - torque / B) * math.exp(-B * (t - t0) / J)
        assert w == pytest.approx(expected, abs=0.02 * (expected - w0) + 0.2), (t - t0, w, expected)
    # the plant's own torque is the target's
    assert bench.face.core.drive.plant_value("T_e") == pytest.approx(torque, rel=0.03)
    assert node.state == "OPERATION ENABLED"


def test_cst_max_torque_limits_and_sets_bit_11(bench):
    node = bench.node
    assert node.nmt.wait_for_heartbeat(timeout=2.0) == "PRE-OPERATIONAL"
    node.sdo["Max torque"].raw = 20  # per mille of the rated torque; bridge off
    node = _cst_node(bench)
    rated = node.sdo[0x6076].raw * 1e-3
    bench.net.sync.start(0.005)
    node.rpdo[4]["Target torque"].raw = 50
    node.rpdo[4].transmit()
    assert bench.until(lambda: node.statusword & SW_INTERNAL_LIMIT, timeout=3.0)
    assert bench.until(lambda: abs(node.tpdo[3]["Torque actual value"].raw - 20) <= 1, timeout=3.0)
    assert bench.face.core.drive.plant_value("T_e") == pytest.approx(0.020 * rated, rel=0.05)
    node.rpdo[4]["Target torque"].raw = -10  # inside the limit: applied, bit 11 clear
    node.rpdo[4].transmit()
    assert bench.until(lambda: not node.statusword & SW_INTERNAL_LIMIT, timeout=3.0)
    assert bench.until(lambda: abs(node.tpdo[3]["Torque actual value"].raw + 10) <= 1, timeout=3.0)
    assert node.state == "OPERATION ENABLED"


def test_cst_to_csv_and_quick_stop_without_a_fault(bench):
    node = _cst_node(bench)
    bench.net.sync.start(0.005)
    node.sdo["Target torque"].raw = 20
    assert bench.until(lambda: node.sdo["Velocity actual value"].raw > 30_000, timeout=5.0)
    node.sdo["Target velocity"].raw = 30_000
    node.op_mode = "CYCLIC SYNCHRONOUS VELOCITY"  # the velocity loop takes over from the actual speed
    assert bench.until(lambda: abs(node.sdo["Velocity actual value"].raw - 30_000) < 1_000, timeout=5.0)
    assert node.state == "OPERATION ENABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    node.state = "QUICK STOP ACTIVE"  # in CST the quick stop ramps the speed down from the actual one
    assert bench.until(lambda: node.state == "SWITCH ON DISABLED", timeout=3.0), node.state
    assert abs(node.sdo["Velocity actual value"].raw) < 1_000
    assert bench.face.core.fault_code == 0


def test_cst_by_sdo_on_the_stepped_rig_and_reset_node_leaves_torque_mode():
    from canopen_rig import CanopenRig

    rig = CanopenRig()
    try:
        rig.operational_enabled()
        assert rig.download(0x6060, 0, 10, 1, signed=True) is None
        assert rig.read_int(0x6061, signed=True) == 10 and rig.core.torque_mode
        rated = rig.read_int(0x6076) * 1e-3
        assert rig.download(0x6071, 0, 26, 2, signed=True) is None  # 1 N·m
        rig.step(30)
        assert rig.core.drive.plant_value("T_e") == pytest.approx(0.026 * rated, rel=0.03)
        assert rig.read_int(0x6077, signed=True) == pytest.approx(26, abs=1)
        assert rig.download(0x6060, 0, 4, 1, signed=True) is not None  # torque profile mode is not offered
        rig.nmt(0x81)  # reset node: every object back to its default, PV, torque mode off
        assert not rig.core.torque_mode and rig.core.torque_target_nm == 0.0
        assert rig.read_int(0x6060, signed=True) == 3
    finally:
        rig.close()
