"""Parameters of the DBC face: telemetry periods (0 = off) and the access rules with SDO-like refusals.

Issue 8 item 11 and the telemetry-rate parameters (hosts lower rates for slow adapters, e.g. SLCAN).
"""

from __future__ import annotations

import pytest

from firmware_sim.can_node.node import TELEMETRY_PERIOD_PARAMS
from firmware_sim.core import PARAMETERS, Access, ParamStatus
from firmware_sim.core.cia402 import State

READ, WRITE = 1, 2


def _param(rig, op: int, index: int, value: float = 0.0) -> dict:
    since = rig.mark()
    rig.send("ParamRequest", Op=op, Index=index, Value=value)
    (resp,) = rig.named("ParamResponse", since)
    assert resp.signals["Index"] == index
    return resp.signals


def _count(rig, name: str, slices: int) -> int:
    since = rig.mark()
    rig.step(slices)
    return len(rig.named(name, since))


@pytest.mark.parametrize("name", sorted(TELEMETRY_PERIOD_PARAMS))
def test_each_cyclic_message_has_a_period_parameter_with_the_dbc_default(node_rig, name):
    rig = node_rig()
    index = TELEMETRY_PERIOD_PARAMS[name]
    assert _param(rig, READ, index)["Value"] == pytest.approx(rig.codec.message(name).cycle_time)


def test_a_lower_telemetry_rate_and_off(node_rig):
    rig = node_rig()
    assert _count(rig, "TelemetrySpeed", 100) == 100
    assert _param(rig, WRITE, 0x0051, 10.0)["Status"] == ParamStatus.OK
    assert _count(rig, "TelemetrySpeed", 100) == 10
    assert _param(rig, WRITE, 0x0052, 0.0)["Status"] == ParamStatus.OK  # TelemetryCurrent off
    assert _count(rig, "TelemetryCurrent", 100) == 0
    assert _param(rig, WRITE, 0x0056, 5.0)["Status"] == ParamStatus.OK  # BenchStatus every 5 ms
    assert _count(rig, "BenchStatus", 100) == 20
    # writable at any time: also with the bridge on
    rig.enable()
    assert _param(rig, WRITE, 0x0051, 2.0)["Status"] == ParamStatus.OK
    assert _count(rig, "TelemetrySpeed", 100) == 50
    assert rig.node.state == State.OPERATION_ENABLED


@pytest.mark.parametrize("value", [0.5, 2.5, -1.0, 60_001.0])
def test_a_period_that_is_not_whole_slices_or_out_of_range_is_refused(node_rig, value):
    rig = node_rig()
    resp = _param(rig, WRITE, 0x0051, value)
    assert resp["Status"] == ParamStatus.OUT_OF_RANGE and resp["Value"] == pytest.approx(1.0)
    assert _count(rig, "TelemetrySpeed", 10) == 10


# --- access rules (issue 8 item 11) ------------------------------------------------------------------
BRIDGE_OFF = [p for p in PARAMETERS if p.access is Access.BRIDGE_OFF]


@pytest.mark.parametrize("spec", BRIDGE_OFF, ids=[p.key for p in BRIDGE_OFF])
def test_bridge_off_parameters_are_refused_while_enabled_and_accepted_when_off(node_rig, spec):
    rig = node_rig()
    value = spec.minimum if spec.minimum > 0 else (spec.maximum if spec.maximum < 1e3 else 1.0)
    if spec.key == "current_limit_a":
        value = 10.0
    rig.enable()
    before = _param(rig, READ, spec.index)["Value"]
    resp = _param(rig, WRITE, spec.index, value)
    assert resp["Status"] == ParamStatus.WRONG_STATE and resp["Value"] == pytest.approx(before)
    rig.command(0x06)  # shutdown: bridge off
    assert _param(rig, WRITE, spec.index, value)["Status"] == ParamStatus.OK


def test_current_limit_stays_strictly_below_the_over_current_trip(node_rig):
    """Old main accepted 60 A = the trip, and while enabled."""
    rig = node_rig()
    trip = _param(rig, READ, 0x0014)["Value"]
    assert trip == pytest.approx(60.0)
    assert _param(rig, WRITE, 0x0001, trip)["Status"] == ParamStatus.OUT_OF_RANGE
    assert _param(rig, WRITE, 0x0001, trip - 0.5)["Status"] == ParamStatus.OK
    speed_trip = _param(rig, READ, 0x0015)["Value"]
    assert _param(rig, WRITE, 0x0004, speed_trip)["Status"] == ParamStatus.OUT_OF_RANGE


def test_watchdog_cannot_be_written_while_enabled(node_rig):
    rig = node_rig()
    rig.enable()
    resp = _param(rig, WRITE, 0x0002, 10_000.0)
    assert resp["Status"] == ParamStatus.WRONG_STATE and rig.node.watchdog_timeout_s == pytest.approx(0.1)


def test_core_refusals_carry_cia301_abort_codes(node_rig):
    from firmware_sim.core import ParamError, SdoAbort

    rig = node_rig()
    core = rig.node.core
    cases = [(lambda: core.read_param(0x7777), SdoAbort.NO_OBJECT),
             (lambda: core.write_param(0x0010, 1.0), SdoAbort.READ_ONLY),
             (lambda: core.write_param(0x0002, 5.0), SdoAbort.VALUE_TOO_LOW),
             (lambda: core.write_param(0x0002, 1e6), SdoAbort.VALUE_TOO_HIGH),
             (lambda: core.write_param(0x0001, 60.0), SdoAbort.VALUE_TOO_HIGH),
             (lambda: core.write_param(0x0051, 0.5), SdoAbort.VALUE_RANGE)]
    for call, abort in cases:
        with pytest.raises(ParamError) as info:
            call()
        assert info.value.abort == abort
    rig.enable()
    with pytest.raises(ParamError) as info:
        core.write_param(0x0001, 10.0)
    assert info.value.abort == SdoAbort.DEVICE_STATE == 0x08000022
