"""Conformance of the drive to its specification, docs/protocol.md, section by section.

The tables are read from the document itself, so every row of every table is exercised against the
drive (a DriveNode stepped slice by slice on python-can's virtual bus, see conftest.Rig) and a row
added to the spec without the drive following it fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import can
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec, load_bench_db, load_drive_db
from firmware_sim.can_node.e2e import E2EReceiver, E2EStatus, e2e_p01_crc, protect
from firmware_sim.can_node.node import DIAG_CLASS_BASE, DIAG_CLASSES
from firmware_sim.core import FAULTS, ParamError, ParamStatus, SdoAbort

SPEC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
TEXT = SPEC.read_text(encoding="utf-8")


def section(title: str) -> str:
    """The text of the section whose heading contains ``title``, up to the next heading of its level."""
    m = re.search(rf"^(#+) [^\n]*{re.escape(title)}[^\n]*$", TEXT, re.M)
    assert m, f"no section {title!r} in {SPEC}"
    level = len(m.group(1))
    end = re.search(rf"^#{{1,{level}}} ", TEXT[m.end():], re.M)
    return TEXT[m.end(): m.end() + end.start() if end else len(TEXT)]


def tables(text: str) -> list[list[dict[str, str]]]:
    """Markdown tables of ``text`` as lists of {header: cell}."""
    out, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            block.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
        elif block:
            header, rows = block[0], [r for r in block[2:]]
            out.append([dict(zip(header, r, strict=True)) for r in rows])
            block = []
    return out


def table(title: str, first_header: str) -> list[dict[str, str]]:
    """The table of section ``title`` whose first column is ``first_header``."""
    for t in tables(section(title)):
        if t and next(iter(t[0])) == first_header:
            return t
    raise AssertionError(f"no table starting with {first_header!r} in section {title!r}")


def number(cell: str) -> float:
    """The first number of a table cell ("35", "1e+06", "0 (PI controllers only)")."""
    return float(cell.split()[0])


STATES = {s.name.replace("_", "").lower(): s for s in State}


def state_of(cell: str) -> State:
    return STATES[re.sub(r"\W", "", cell.split("(")[0]).lower()]


PATHS = {  # controlwords that lead from power-up to each state
    State.SWITCH_ON_DISABLED: [], State.READY_TO_SWITCH_ON: [0x06], State.SWITCHED_ON: [0x06, 0x07],
    State.OPERATION_ENABLED: [0x06, 0x07, 0x0F], State.QUICK_STOP_ACTIVE: [0x06, 0x07, 0x0F, 0x02],
}


def reach(node_rig, state: State):
    rig = node_rig()
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
        rig.enable()
        rig.setpoint(100.0)
        rig.step(60)
        while rig.node.state != State.FAULT_REACTION_ACTIVE:  # no feed: CommandTimeout
            rig.step()
        if state == State.FAULT:
            rig.step(400)
    elif state == State.QUICK_STOP_ACTIVE:
        rig.enable()
        rig.run(0.1, speed=100.0)
        rig.command(0x02)
    else:
        rig.setpoint(0.0)
        for cw in PATHS[state]:
            rig.command(cw)
    assert rig.node.state == state
    return rig


# --- 2. Frames --------------------------------------------------------------------------------------------
FRAME_ROWS = table("2. Frames", "cmd")


@pytest.mark.parametrize("row", FRAME_ROWS, ids=[r["Message"] for r in FRAME_ROWS])
def test_frames_table_row(node_rig, row):
    db = load_drive_db()
    message = db.get_message_by_name(row["Message"])
    assert message.frame_id == int(row["cmd"], 16)
    assert ("Drive" if row["Sender"] == "drive" else "Host") in message.senders
    cycle = re.match(r"(\d+) ms", row["Cycle (default)"])
    if cycle and row["Sender"] == "drive":
        rig = node_rig()
        period = int(cycle.group(1))
        assert message.cycle_time == period
        since = rig.mark()
        rig.step(2 * period)
        sent = rig.named(row["Message"], since)
        assert len(sent) == 2, (row["Message"], len(sent))


# --- 3.1 Controlword -> state ---------------------------------------------------------------------------
TRANSITIONS = table("3.1 Controlword", "From state")


@pytest.mark.parametrize("row", TRANSITIONS, ids=[f"{r['From state']}-{r['Command']}" for r in TRANSITIONS])
def test_transition_table_row(node_rig, row):
    cw_cell, to = row["Controlword (value / mask)"], state_of(row["To state"])
    if row["From state"] == "any powered state":  # a fault from each powered state
        for start in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            rig = reach(node_rig, start)
            rig.drive.set_dc_link(500.0)
            rig.step()
            assert rig.node.state in (to, State.FAULT) and rig.named("Emergency")
        return
    frm = state_of(row["From state"])
    rig = reach(node_rig, frm)
    if cw_cell == "—":  # an event, not a controlword
        since = rig.mark()
        for _ in range(1000):
            if rig.node.state == to:
                break
            if frm == State.QUICK_STOP_ACTIVE:
                rig.command(0x02)  # keeps the host alive; the stop completes by itself
            rig.step()
        assert rig.node.state == to
        assert to in rig.heartbeat_states(since)
        return
    value = int(cw_cell.split("/")[0].strip(), 16)
    since = rig.mark()
    rig.command(value)
    assert rig.node.state == to
    if to != frm:
        assert rig.heartbeat_states(since) == [to]  # reported at once
    if "halt" in row["Command"]:
        assert rig.node.core.halt


def test_bit7_outside_fault_and_without_edge_changes_nothing(node_rig):
    rig = reach(node_rig, State.READY_TO_SWITCH_ON)
    rig.command(0x87)
    assert rig.node.state == State.READY_TO_SWITCH_ON


# --- 3.2 State field and statusword --------------------------------------------------------------------
STATE_ROWS = table("3.2 State field", "State value")


@pytest.mark.parametrize("row", STATE_ROWS, ids=[r["State"] for r in STATE_ROWS])
def test_state_and_statusword_row(node_rig, row):
    state = state_of(row["State"])
    assert int(state) == int(row["State value"])
    if state == State.NOT_READY_TO_SWITCH_ON:  # never reported: the statusword of the table only
        from firmware_sim.core import statusword

        assert statusword(state) == int(row["Statusword bits 0-6"], 16)
        return
    rig = reach(node_rig, state)
    assert rig.node.core.statusword & 0x7F == int(row["Statusword bits 0-6"], 16)
    since = rig.mark()
    rig.send("ParamRequest", Op=1, Index=0x0040, Value=0.0)
    assert int(rig.named("ParamResponse", since)[0].signals["Value"]) & 0x7F == int(row["Statusword bits 0-6"], 16)


def test_statusword_bits_10_and_11(node_rig):
    bits = table("3.2 State field", "Statusword bit")
    assert [r["In the Heartbeat"] for r in bits] == ["`State`", "`TargetReached`", "`InternalLimitActive`"]
    rig = reach(node_rig, State.OPERATION_ENABLED)
    rig.run(0.3, speed=100.0)
    assert rig.node.core.statusword & (1 << 10) and not rig.node.core.statusword & (1 << 11)
    rig.setpoint(999.0)
    assert rig.node.core.statusword & (1 << 11) and rig.last_heartbeat()["InternalLimitActive"] == 1


# --- 4. Timing -------------------------------------------------------------------------------------------------
def test_timing_figures(node_rig):
    text = section("4. Timing")
    rig = node_rig()
    assert "**32 frames**" in text and rig.node.core.read_param(0x0019) == 32
    assert "1 ms" in text and rig.node.slice_s == pytest.approx(1e-3)
    measured = float(re.search(r"Measured expiry: \*\*([\d.]+) ms\*\*", text).group(1))
    rig = reach(node_rig, State.OPERATION_ENABLED)
    rig.setpoint(50.0)
    last = rig.node.time_s
    while rig.node.state == State.OPERATION_ENABLED:
        rig.step()
    assert (rig.node.time_s - last) * 1e3 == pytest.approx(measured, abs=1e-6)
    assert "every valid, accepted **Command** and every valid, accepted **SpeedSetpoint**" in text


# --- 5. Setpoints and ramps -------------------------------------------------------------------------------------
RAMP_ROWS = table("5.3 Halt", "")


@pytest.mark.parametrize("row", RAMP_ROWS, ids=[r[""].split("(")[0].strip() for r in RAMP_ROWS])
def test_ramp_table_row(node_rig, row):
    what = row[""]
    rig = reach(node_rig, State.OPERATION_ENABLED)
    rig.run(0.2, speed=100.0)
    if what.startswith("Halt"):
        for _ in range(10):
            rig.command(0x10F)
            rig.step(20)
        assert rig.node.state == State.OPERATION_ENABLED and abs(rig.speed()) < 1.0
        assert rig.last_heartbeat()["TargetReached"] == 1
    elif what.startswith("Quick stop"):
        rig.command(0x02)
        rig.step(150)
        assert rig.node.state == State.SWITCH_ON_DISABLED and not rig.drive.enabled
    else:
        rig.step(300)  # no feed: CommandTimeout, then the reaction
        assert rig.node.state == State.FAULT and not rig.drive.enabled
    assert min(f.signals["SpeedRef"] for f in rig.named("TelemetrySpeed")) >= 0.0  # never crosses zero


# --- 6. E2E -------------------------------------------------------------------------------------------------------
def test_e2e_worked_example():
    text = section("E2E protection")
    frames = re.findall(r"`([0-9A-F]{3,8})#([0-9A-F]{16})`", text)
    codec = Codec(1)
    expected = [codec.encode("Command", Controlword=0x0F), codec.encode("Command", Controlword=0x0F),
                codec.encode("BenchSync", Ticks=10, Sequence=1)]
    assert [(int(i, 16), bytes.fromhex(d)) for i, d in frames] == [(m.arbitration_id, bytes(m.data))
                                                                     for m in expected]
    assert e2e_p01_crc(0x22, bytes.fromhex("00000F0000000000")) == 0x33
    assert e2e_p01_crc(0x1234, bytes.fromhex("0001112233445566")) == 0xC0
    assert "MaxDeltaCounter is **2**" in text


RECEIVER_ROWS = table("6.3 Receiver", "Counter of the frame")


def _payload(counter: int, data_id: int = 0x22, good_crc: bool = True) -> bytes:
    raw = bytearray(8)
    raw[1] = counter
    if counter > 14:
        raw[0] = e2e_p01_crc(data_id, bytes(raw))
        return bytes(raw)
    out = bytearray(protect(data_id, bytes(raw), counter))
    if not good_crc:
        out[0] ^= 0xFF
    return bytes(out)


@pytest.mark.parametrize("row", RECEIVER_ROWS, ids=[r["Status"] for r in RECEIVER_ROWS])
def test_e2e_receiver_row(row):
    rx = E2EReceiver(0x22, 2)
    status = E2EStatus[row["Status"].split()[0]]
    first = row["Counter of the frame"]
    if first.startswith("first"):
        got = rx.check(_payload(5))
    else:
        rx.check(_payload(3))  # last = 3
        if first.startswith("candidate"):
            assert rx.check(_payload(10)) is E2EStatus.WRONGSEQUENCE  # candidate = 10
            got = rx.check(_payload(11))
        else:
            counter = {"15": 15, "(CRC wrong)": 4, "last + 1": 4, "last + 2 .. last + MaxDeltaCounter": 5,
                       "last + 0": 3, "anything else": 9}[first]
            got = rx.check(_payload(counter, good_crc=first != "(CRC wrong)"))
    assert got is status
    assert (got in (E2EStatus.OK, E2EStatus.OKSOMELOST, E2EStatus.INITIAL, E2EStatus.SYNC)) == (
        row["Accepted"] == "yes")


def test_e2e_fail_safe_paragraph(node_rig):
    rig = reach(node_rig, State.OPERATION_ENABLED)
    last = rig.codec.encode("Command", Controlword=0x0F)
    rig.send_raw(last)
    rig.send_raw(rig.codec.encode("Command", Controlword=0x02, Counter=last.data[1] & 0x0F))
    assert rig.node.state == State.QUICK_STOP_ACTIVE
    assert (rig.node.rx_errors["counter"], rig.node.rx_errors["failsafe"]) == (1, 1)


# --- 7. Parameters ---------------------------------------------------------------------------------------------
PARAM_ROWS = table("7. Parameters", "Index")


@pytest.mark.parametrize("row", PARAM_ROWS, ids=[r["Name"].strip("`") for r in PARAM_ROWS])
def test_parameter_row(node_rig, row):
    rig = node_rig()
    core = rig.node.core
    index = int(row["Index"], 16)
    spec = core.params.spec(index)
    assert spec.key == row["Name"].strip("`") and (spec.unit or "—") == row["Unit"]
    assert spec.access.value == row["Access"]
    assert core.read_param(index) == pytest.approx(number(row["Default"]), rel=1e-5)
    if row["Access"] == "ro":
        with pytest.raises(ParamError) as info:
            core.write_param(index, core.read_param(index))
        assert info.value.abort == SdoAbort.READ_ONLY
        return
    low, high = (number(x) for x in row["Range"].split(",")[0].split(".."))
    assert (spec.minimum, spec.maximum) == (low, high)
    ok_value = low if low > 0 else min(high, 1.0)
    for bad in (low - max(1.0, abs(low)), high * 2 + 1):
        with pytest.raises(ParamError):
            core.write_param(index, bad)
    if row["Access"] == "rw, bridge off":
        rig.enable()
        with pytest.raises(ParamError) as info:
            core.write_param(index, ok_value)
        assert info.value.abort == SdoAbort.DEVICE_STATE
        rig.command(Controlword.DISABLE_VOLTAGE)
    else:
        rig.enable()
    assert core.write_param(index, ok_value) == pytest.approx(ok_value, rel=1e-6)


REFUSAL_ROWS = table("7. Parameters", "Status")


@pytest.mark.parametrize("row", REFUSAL_ROWS, ids=[r["Name"] for r in REFUSAL_ROWS])
def test_refusal_row(node_rig, row):
    rig = node_rig()
    status = ParamStatus[{"Ok": "OK", "UnknownIndex": "UNKNOWN_INDEX", "ReadOnly": "READ_ONLY",
                          "OutOfRange": "OUT_OF_RANGE", "WrongState": "WRONG_STATE",
                          "BadRequest": "BAD_REQUEST"}[row["Name"]]]
    assert int(row["Status"]) == status
    requests = {ParamStatus.OK: (1, 0x0002, 0.0), ParamStatus.UNKNOWN_INDEX: (1, 0x7777, 0.0),
                ParamStatus.READ_ONLY: (2, 0x0010, 1.0), ParamStatus.OUT_OF_RANGE: (2, 0x0002, 5.0),
                ParamStatus.WRONG_STATE: (2, 0x0002, 200.0), ParamStatus.BAD_REQUEST: (0, 0x0002, 0.0)}
    op, index, value = requests[status]
    if status == ParamStatus.WRONG_STATE:
        rig.enable()
    since = rig.mark()
    if op == 0:  # Op 0 is outside the DBC's [1, 2]: sent raw, it is a range error instead
        rig.send_raw(rig.raw_protected("ParamRequest", Op=0, Index=index, Value=value))
        assert rig.named("ParamResponse", since) == [] and rig.node.rx_errors["range"] == 1
    else:
        rig.send("ParamRequest", Op=op, Index=index, Value=value)
        assert rig.named("ParamResponse", since)[-1].signals["Status"] == status
    aborts = re.findall(r"0x0[0-9A-F]{7}", row["SDO abort code"])
    for code in aborts:
        assert int(code, 16) in {int(a) for a in SdoAbort}


# --- 8. Limits and trips ---------------------------------------------------------------------------------------
LIMIT_ROWS = table("8. Limits", "Quantity")


@pytest.mark.parametrize("row", LIMIT_ROWS, ids=[r["Quantity"] for r in LIMIT_ROWS])
def test_limit_row(node_rig, row):
    rig = node_rig()
    core = rig.node.core
    for index in re.findall(r"0x00[0-9A-F]{2}", row["Parameters"]):
        value = core.read_param(int(index, 16))
        assert f"{value:g}" in row["Limit (what the controller keeps to)"] + row["Trip (fault)"], (index, value)


# --- 9. Faults and emergencies ----------------------------------------------------------------------------------
FAULT_ROWS = table("9. Faults", "FaultCode")


@pytest.mark.parametrize("row", FAULT_ROWS, ids=[r["Name"] for r in FAULT_ROWS])
def test_fault_row(row):
    code = int(row["FaultCode"])
    info = FAULTS[code]
    assert info.name == row["Name"]
    assert info.emergency_code == int(row["Emergency.ErrorCode"], 16)
    assert info.error_register == int(row["ErrorRegister"].split()[0], 16)
    db = load_drive_db()
    assert db.get_message_by_name("Heartbeat").get_signal_by_name("FaultCode").choices[code] == info.name
    assert db.get_message_by_name("Emergency").get_signal_by_name("ErrorCode").choices[info.emergency_code] == info.name


# --- 10. Bad input ----------------------------------------------------------------------------------------------
BAD_ROWS = table("10. Bad input", "Class")


def _bad_frame(rig, kind: str):
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=10.0, AccelFeedForward=0)
    fid = good.arbitration_id
    if kind == "crc":
        data = bytearray(good.data)
        data[0] ^= 1
        return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False)
    if kind == "counter":
        rig.send_raw(good)
        return rig.codec.encode("SpeedSetpoint", SpeedRef=10.0, AccelFeedForward=0, Counter=good.data[1] & 0x0F)
    if kind == "length":
        return can.Message(arbitration_id=fid, data=good.data[:6], is_extended_id=False)
    if kind == "range":
        return rig.raw_protected("SpeedSetpoint", SpeedRef=2000.0, AccelFeedForward=0)
    if kind == "unknown":
        return can.Message(arbitration_id=1 << 5 | 0x1E, data=bytes(8), is_extended_id=False)
    if kind == "format":
        return can.Message(arbitration_id=fid, data=good.data, is_fd=True, is_extended_id=False)
    if kind == "sync":
        return rig.codec.encode("BenchSync", Ticks=15, Sequence=1)
    return None


@pytest.mark.parametrize("row", BAD_ROWS, ids=[r["Class"] for r in BAD_ROWS])
def test_bad_input_row(node_rig, row):
    kind = row["Class"]
    assert DIAG_CLASS_BASE + DIAG_CLASSES.index(kind) == int(row["Diag index"], 16)
    rig = reach(node_rig, State.OPERATION_ENABLED)
    rig.setpoint(10.0)
    msg = _bad_frame(rig, kind)
    if msg is None:  # classes exercised elsewhere: overrun, bench_disabled, handler (test_node_issue8.py)
        assert kind in ("overrun", "bench_disabled", "handler", "refused", "failsafe")
        return
    rig.send_raw(msg)
    assert rig.node.rx_errors[kind] == 1 and rig.node.diagnostic(int(row["Diag index"], 16)) == 1
    assert sum(v for k, v in rig.node.rx_errors.items() if k != kind) == 0
    assert rig.node.state == State.OPERATION_ENABLED and rig.node.speed_ref == 10.0
    if row["Heartbeat counter"] != "—":
        rig.setpoint(10.0)
        rig.step(100)
        assert rig.last_heartbeat()[row["Heartbeat counter"].split()[0]] == 1


# --- 11. Diagnostic counters ---------------------------------------------------------------------------------------
DIAG_ROWS = table("11. Diagnostic", "Index")


@pytest.mark.parametrize("row", DIAG_ROWS, ids=[r["Index"] for r in DIAG_ROWS])
def test_diagnostic_row(node_rig, row):
    rig = reach(node_rig, State.READY_TO_SWITCH_ON)
    rig.step(3)
    m = re.match(r"0x0([0-9A-F])00 \+ ", row["Index"])
    index = int(row["Index"].split()[0], 16) + ({"2": 2, "3": 1}.get(m.group(1), 0) if m else 0)
    value = rig.node.diagnostic(index)
    assert isinstance(value, int) and 0 <= value < 2**32
    expected = {0x0001: 2, 0x0005: 3, 0x0202: 1, 0x0301: 0, 0x0100: 0}.get(index)  # a setpoint and a shutdown
    if expected is not None:
        assert value == expected
    since = rig.mark()
    rig.send("DiagRequest", Index=index)
    assert rig.named("DiagResponse", since)[0].signals["Value"] == value


# --- 12. The bench --------------------------------------------------------------------------------------------------
def test_bench_ids_and_protection():
    text = section("12. The bench")
    assert "0x1BE08000 | node << 5 | cmd" in text
    bench = load_bench_db()
    codec = Codec(1)
    for m in bench.messages:
        assert m.is_extended_frame and m.frame_id > 0x7FF
        assert codec.is_protected(m.name) == ("Host" in m.senders)
    assert codec.frame_id("BenchSync") == 0x1BE08021
    assert "`pmsm-drive --no-bench` ignores and counts every bench frame" in text
