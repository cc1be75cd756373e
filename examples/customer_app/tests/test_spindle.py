"""A user's test suite for the spindle application, against the emulated drive (the ``pmsm_drive`` fixture).

Run it like any pytest suite once the package is installed: ``pytest examples/customer_app/tests``.
"""

from __future__ import annotations

import can
import pytest

from examples.customer_app.spindle import Spindle
from firmware_sim.can_node.cia402 import State

CYCLE = 0.010


@pytest.fixture
def rig(pmsm_drive):
    drive = pmsm_drive(node_id=1)
    bus = can.Bus(**drive.bus_kwargs)
    yield drive, Spindle(bus, node_id=1)
    bus.shutdown()


def run(drive, app, seconds):
    for _ in range(round(seconds / CYCLE)):
        app.step()
        drive.advance(CYCLE)


def test_reaches_speed(rig):
    drive, app = rig
    app.start()
    app.speed_rad_s = 100.0
    run(drive, app, 1.0)
    assert app.state == State.OPERATION_ENABLED
    assert drive.truth().speed == pytest.approx(100.0, abs=2.0)
    assert app.measured_speed == pytest.approx(100.0, abs=2.0)


def test_holds_speed_under_load(rig):
    drive, app = rig
    app.start()
    app.speed_rad_s = 100.0
    run(drive, app, 0.6)
    drive.load(2.0)
    run(drive, app, 0.6)
    assert drive.truth().load == pytest.approx(2.0, abs=1e-3)
    assert drive.truth().speed == pytest.approx(100.0, abs=2.0)


def test_host_silent_trips_the_watchdog_and_the_app_alarms(rig):
    drive, app = rig
    app.start()
    app.speed_rad_s = 50.0
    run(drive, app, 0.5)
    drive.advance(0.2)  # the application hangs for 200 ms: no setpoint, no controlword
    assert drive.state == State.FAULT
    assert drive.fault_code == 5  # CommandTimeout
    run(drive, app, 0.05)
    assert app.alarm == "drive fault 5"


def test_dc_link_dip_faults_and_the_app_stops(rig):
    drive, app = rig
    app.start()
    app.speed_rad_s = 80.0
    run(drive, app, 0.5)
    drive.dc_link(100.0)  # below the 150 V under-voltage trip
    run(drive, app, 0.05)
    assert app.alarm == "drive fault 4"  # DcLinkUnderVoltage
    assert app.speed_rad_s == 0.0
