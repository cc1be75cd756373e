"""Torque mode of the firmware (speed controller bypassed, i_q* = T*/K̂_t) and of the drive core.

Checked against the equations: the produced torque T_e = K_t·i_q follows clip(T*, ±T_max, ±K_t·i_max),
and the speed follows J·dω/dt = T_e − B·ω − T_L, i.e. from rest with a constant torque T and no load
ω(t) = (T/B)·(1 − exp(−B·t/J)).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.core import CoreCfg, DriveCore, LimitChanged, State
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import FAULT_NONE, LOG_COLUMNS
from firmware_sim.mcu.tick import torque_current

COL = {name: i for i, name in enumerate(LOG_COLUMNS)}


def _torque_run(drive: Drive, torque_nm: float, seconds: float, load_nm: float = 0.0) -> np.ndarray:
    drive.enable()
    drive.set_torque_mode(True)
    drive.set_torque_ref(torque_nm)
    return drive.run(int(round(seconds / drive.cfg.T_s)), 0.0, load_nm=load_nm, log=True)


@pytest.mark.parametrize(("T_ref", "T_max", "expected"), [
    (0.5, 10.0, 0.5 / 1.1),   # inside both limits
    (-0.5, 10.0, -0.5 / 1.1),
    (5.0, 2.0, 2.0 / 1.1),    # the torque limit
    (-5.0, 2.0, -2.0 / 1.1),
    (50.0, 100.0, 30.0),      # then the current limit
    (-50.0, 100.0, -30.0),
])
def test_torque_current_clips_torque_then_current(T_ref, T_max, expected):
    assert torque_current(T_ref, T_max, 1.1, 30.0) == pytest.approx(expected, rel=1e-12)


def test_steady_torque_and_speed_follow_the_equations():
    drive = Drive()
    m = drive.motor
    T = 0.8
    log = _torque_run(drive, T, 0.3)
    t, omega, T_e = log[:, COL["t"]], log[:, COL["omega"]], log[:, COL["T_e"]]
    settled = t > 0.005  # a few current-loop time constants
    assert abs(np.mean(T_e[settled]) - T) < 0.005 * T
    assert np.max(np.abs(T_e[settled] - T)) < 0.03 * T  # ripple of ADC and encoder quantisation
    assert np.allclose(log[settled, COL["i_q_ref"]], T / m.K_t, rtol=1e-6)
    expected = T / m.B * (1.0 - np.exp(-m.B * t / m.J))
    assert np.max(np.abs(omega - expected)) < 0.01 * expected[-1]
    # J·dω/dt = T_e − B·ω − T_L on the log (central differences)
    dw = np.gradient(omega, t)
    rhs = (T_e - m.B * omega - log[:, COL["T_L"]]) / m.J
    assert np.max(np.abs(dw[settled][1:-1] - rhs[settled][1:-1])) < 0.02 * T / m.J
    assert drive.fault == FAULT_NONE


def test_torque_against_a_load_holds_speed_where_torque_balances():
    drive = Drive()
    m = drive.motor
    log = _torque_run(drive, 0.6, 0.3, load_nm=0.6)  # T* = T_L: the rotor stays at rest
    # (but for the first ~ms, while i_q rises: |Δω| ≲ T_L·1 ms/J = 0.2 rad/s)
    assert np.max(np.abs(log[:, COL["omega"]])) < 0.5
    assert abs(log[-1, COL["omega"]]) < 0.5
    assert log[-1, COL["T_e"]] == pytest.approx(0.6, rel=0.01)
    assert m.B > 0


def test_torque_limit_and_current_limit():
    drive = Drive(cfg=replace(DriveCfg(), current_limit_a=10.0))
    K_t = drive.motor.K_t
    drive.set_torque_limit(0.5)
    log = _torque_run(drive, 3.0, 0.02)
    assert np.mean(log[-100:, COL["T_e"]]) == pytest.approx(0.5, rel=0.01)
    drive.set_torque_limit(float("inf"))
    drive.set_torque_ref(-100.0)
    log = drive.run(400, 0.0, log=True)
    assert log[-1, COL["i_q_ref"]] == pytest.approx(-10.0, rel=1e-6)
    assert np.mean(log[-100:, COL["T_e"]]) == pytest.approx(-10.0 * K_t, rel=0.02)
    with pytest.raises(ConfigError, match="torque limit must be > 0"):
        drive.set_torque_limit(0.0)


def test_float32_and_float64_firmware_agree():
    logs = {}
    for precision in ("float32", "float64"):
        drive = Drive(cfg=replace(DriveCfg(), precision=precision))
        logs[precision] = _torque_run(drive, 0.7, 0.1)
    w32, w64 = logs["float32"][:, COL["omega"]], logs["float64"][:, COL["omega"]]
    assert np.max(np.abs(w32 - w64)) < 1e-3 * np.max(np.abs(w64))
    T32, T64 = logs["float32"][500:, COL["T_e"]], logs["float64"][500:, COL["T_e"]]
    assert abs(np.mean(T32) - np.mean(T64)) < 1e-3 and np.max(np.abs(T32 - T64)) < 0.03 * 0.7


def _core(controller: str = "ptasmsc-v2") -> DriveCore:
    core = DriveCore(Drive(controller=controller), CoreCfg())
    for cw in (0x06, 0x07, 0x0F):
        core.controlword(cw)
    assert core.state == State.OPERATION_ENABLED
    return core


def _run(core: DriveCore, seconds: float) -> list[float]:
    """Slices of ``seconds``, keeping the watchdog fed; returns the plant torque after each slice."""
    torques = []
    for _ in range(int(round(seconds / core.slice_s))):
        core.feed("controlword")
        core.run_slice()
        torques.append(core.drive.plant_value("T_e"))
    return torques


@pytest.mark.parametrize("controller", ["pi-paper", "ptasmsc-v2", "pi-dob"])
def test_core_switches_velocity_torque_velocity_without_a_fault(controller):
    core = _core(controller)
    core.velocity_target(100.0, 0.0)
    _run(core, 0.3)
    speed_before = core.drive.plant_value("omega")
    assert speed_before == pytest.approx(100.0, abs=2.0)
    core.select_torque_mode(True)
    core.torque_target(1.0)  # more than the ~0.8 N·m of friction at 100 rad/s: it speeds up
    torques = _run(core, 0.05)
    assert torques[-1] == pytest.approx(1.0, rel=0.02)
    assert core.drive.plant_value("omega") > speed_before
    assert core.fault_code == FAULT_NONE and core.state == State.OPERATION_ENABLED
    core.select_torque_mode(False)  # back to the velocity setpoint: a ramp from the actual speed
    torques = _run(core, 0.4)
    assert core.fault_code == FAULT_NONE and core.state == State.OPERATION_ENABLED
    assert core.drive.plant_value("omega") == pytest.approx(100.0, abs=2.0)
    assert max(abs(x) for x in torques) < 0.9 * 35.0 * core.drive.motor.K_t  # no slam into the current limit


def test_core_torque_mode_watchdog_limit_bit_and_quick_stop():
    core = _core()
    events = []
    core.subscribe(events.append)
    core.select_torque_mode(True)
    core.set_torque_limit(0.5)
    assert not core.torque_target(0.4)
    assert not core.internal_limit
    assert core.torque_target(0.9)  # beyond the limit: limited, bit 11
    assert core.internal_limit and core.statusword & (1 << 11)
    assert LimitChanged(True) in events
    for _ in range(50):  # the torque target alone feeds the watchdog
        core.torque_target(0.9)
        core.run_slice()
    assert core.state == State.OPERATION_ENABLED
    assert core.drive.plant_value("T_e") == pytest.approx(0.5, rel=0.02)
    core.controlword(0x02)  # quick stop: ramps down from the actual speed
    assert core.state == State.QUICK_STOP_ACTIVE
    for _ in range(400):
        core.run_slice()
        if core.state != State.QUICK_STOP_ACTIVE:
            break
    assert core.state == State.SWITCH_ON_DISABLED and core.fault_code == FAULT_NONE
    assert not core.drive.torque_mode
    assert abs(core.drive.plant_value("omega")) < 2.0


def test_core_torque_mode_watchdog_expires_without_targets():
    core = _core()
    core.select_torque_mode(True)
    core.torque_target(0.2)
    for _ in range(200):
        core.run_slice()
    assert core.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
