"""The two databases and the codec: structure, value tables, round trips, rejection kinds, interop."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from cantools.database.can import Database
from cantools.database.can import Signal as DbcSignal

from firmware_sim.can_node import database as dbmod
from firmware_sim.can_node.database import (
    BENCH_BASE,
    DBC_DIR,
    LOG_FRAME_ID_MASK,
    Codec,
    DbcNotFound,
    EncodeError,
    FrameError,
    UnknownMessageError,
    database_for_node,
    frame_id_for,
    load_bench_db,
    load_drive_db,
    split_frame_id,
    write_node_dbc,
)
from firmware_sim.can_node.e2e import E2EStatus, e2e_p01_crc, protect
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from firmware_sim.errors import ConfigError, DriveError

REPO = Path(__file__).resolve().parents[1]
DBC_FILES = {"drive": DBC_DIR / "drive.dbc", "bench": DBC_DIR / "bench.dbc"}

# Signals that are counts of nothing physical, identifiers or bit patterns: no unit required.
DIMENSIONLESS = {
    "Crc", "Counter", "AliveCounter", "Controlword", "Index", "Value", "Sequence", "Seed", "ErrorRegister",
    "RsFactor", "LFactor", "PsiFactor", "JFactor", "BFactor", "TargetReached", "InternalLimitActive",
}
EXPECTED_CYCLES_MS = {
    "Heartbeat": 100, "Command": 50, "SpeedSetpoint": 10, "TelemetrySpeed": 1, "TelemetryCurrent": 1,
    "TelemetryVoltage": 10, "TelemetryTime": 10, "McuStatus": 100, "BenchStatus": 1,
}
# Value tables that name common values of an open code space (bit patterns, CiA codes), not all of them.
OPEN_CHOICES = {"Controlword", "ErrorCode"}
HOST_TO_DRIVE = {"Command", "SpeedSetpoint", "ControllerSelect", "ParamRequest", "DiagRequest"}
HOST_TO_BENCH = {"BenchSync", "BenchLoad", "BenchCogging", "BenchPlantShift", "BenchNoise"}
"""Issue 8 item 8: the bench's host messages carry their own E2E protection."""
FLOAT32_MAX = float(np.finfo(np.float32).max)


@pytest.fixture(scope="module")
def drive_db() -> Database:
    return load_drive_db()


@pytest.fixture(scope="module")
def bench_db() -> Database:
    return load_bench_db()


def all_messages() -> list[tuple[str, cantools.database.can.Message]]:
    return [("drive", m) for m in load_drive_db().messages] + [("bench", m) for m in load_bench_db().messages]


MESSAGE_IDS = [m.name for _, m in all_messages()]


# --- structure -------------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["drive", "bench"])
def test_dbc_parses_strictly_and_is_ascii(which: str) -> None:
    path = DBC_FILES[which]
    db = cantools.database.load_file(path, strict=True)
    assert isinstance(db, Database) and db.messages
    path.read_bytes().decode("ascii")  # portable to every DBC tool, whatever its code page


def test_ids_unique_standard_dlc8(drive_db: Database, bench_db: Database) -> None:
    base_ids = [m.frame_id for m in drive_db.messages + bench_db.messages]
    names = [m.name for m in drive_db.messages + bench_db.messages]
    assert len(set(base_ids)) == len(base_ids)
    assert len(set(names)) == len(names)
    for message in drive_db.messages + bench_db.messages:
        assert message.length == 8, message.name
        assert not message.is_fd and not message.is_container
        assert not message.is_multiplexed()
    assert all(0 < m.frame_id <= 0x1F and not m.is_extended_frame for m in drive_db.messages)
    assert all(m.frame_id & ~0x1F == BENCH_BASE and m.is_extended_frame for m in bench_db.messages)
    # the highest node still fits an 11-bit identifier
    assert max(frame_id_for(m.frame_id, 31) for m in drive_db.messages) <= 0x7FF


def test_bench_ids_cannot_collide_with_canopen_or_drive_frames(bench_db: Database) -> None:
    """Issue 10/8: bench frames are 29-bit and above 0x7FF even with the IDE bit ignored (CiA 301 uses
    11-bit 0x000-0x7FF); their E2E Data IDs differ from every drive frame's."""
    drive_data_ids = {frame_id_for(m.frame_id, n) for m in load_drive_db().messages for n in range(1, 32)}
    for m in bench_db.messages:
        for node in range(1, 32):
            fid = frame_id_for(m.frame_id, node)
            assert m.is_extended_frame and 0x7FF < fid <= 0x1FFFFFFF
            assert fid & 0xFFFF not in drive_data_ids


def test_drive_dbc_knows_nothing_of_the_bench(drive_db: Database) -> None:
    assert "bench" not in DBC_FILES["drive"].read_text().lower()
    assert {n.name for n in drive_db.nodes} == {"Host", "Drive"}


def test_nodes_and_directions(drive_db: Database, bench_db: Database) -> None:
    assert {n.name for n in bench_db.nodes} == {"Host", "Drive", "Bench"}
    for message in drive_db.messages:
        assert message.senders == (["Host"] if message.name in HOST_TO_DRIVE else ["Drive"]), message.name
    assert bench_db.get_message_by_name("BenchStatus").senders == ["Bench"]


@pytest.mark.parametrize(("which", "message"), all_messages(), ids=MESSAGE_IDS)
def test_signals_have_scaling_range_and_unit(which: str, message: cantools.database.can.Message) -> None:
    for signal in message.signals:
        assert signal.byte_order == "little_endian", signal.name
        assert signal.minimum is not None and signal.maximum is not None, signal.name
        assert signal.minimum < signal.maximum, signal.name
        low, high = _raw_limits(signal)
        assert low - 1e-9 <= signal.minimum and signal.maximum <= high + 1e-9, (signal.name, low, high)
        if signal.choices and signal.name not in OPEN_CHOICES:
            assert signal.maximum == max(signal.choices), signal.name  # a range check implies a valid choice
            assert signal.minimum == min(signal.choices), signal.name
        elif not signal.choices and signal.name not in DIMENSIONLESS:
            assert signal.unit, f"{message.name}.{signal.name} has no unit"


def _raw_limits(signal: DbcSignal) -> tuple[float, float]:
    if signal.is_float:
        return -FLOAT32_MAX, FLOAT32_MAX
    raw = (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed else (
        0, (1 << signal.length) - 1)
    a, b = (signal.conversion.raw_to_scaled(r, decode_choices=False) for r in raw)
    return min(a, b), max(a, b)  # type: ignore[type-var,return-value]


def test_cycle_times(drive_db: Database, bench_db: Database) -> None:
    cycles = {m.name: m.cycle_time for m in drive_db.messages + bench_db.messages if m.cycle_time}
    assert cycles == EXPECTED_CYCLES_MS
    assert drive_db.get_message_by_name("Command").send_type == "CyclicAndSpontaneous"
    # the drive also sends a Heartbeat at once on every state change (and on a controller or limit change)
    assert drive_db.get_message_by_name("Heartbeat").send_type == "CyclicAndSpontaneous"
    assert drive_db.get_message_by_name("Emergency").send_type == "Spontaneous"


def test_e2e_layout_on_every_host_command(drive_db: Database, bench_db: Database) -> None:
    codec = Codec(1, drive_db=drive_db, bench_db=bench_db)
    protected = {name for name in codec.message_names if codec.is_protected(name)}
    assert protected == HOST_TO_DRIVE | HOST_TO_BENCH
    for name in protected:
        message = codec.message(name)
        crc, counter = message.get_signal_by_name("Crc"), message.get_signal_by_name("Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)
        assert counter.maximum == 14


def test_value_tables(drive_db: Database) -> None:
    def names(message: str, signal: str) -> dict[int, str]:
        choices = drive_db.get_message_by_name(message).get_signal_by_name(signal).choices
        return {int(k): str(v) for k, v in choices.items()}

    assert names("Heartbeat", "State") == dict(enumerate([
        "NotReadyToSwitchOn", "SwitchOnDisabled", "ReadyToSwitchOn", "SwitchedOn", "OperationEnabled",
        "QuickStopActive", "FaultReactionActive", "Fault"]))
    faults = dict(enumerate(["None", "OverCurrent", "OverSpeed", "DcLinkOverVoltage", "DcLinkUnderVoltage",
                             "CommandTimeout", "InternalOverrun", "PlantDiverged", "InternalError"]))
    assert names("Heartbeat", "FaultCode") == faults == names("Emergency", "FaultCode")
    # every fault has a CiA emergency code of the same name
    assert set(names("Emergency", "ErrorCode").values()) == set(faults.values())
    assert names("Emergency", "ErrorCode")[0x2310] == "OverCurrent"
    # controller ids follow the firmware's names: "ptasmsc-v1" <-> PTASMSC_V1
    controllers = {i: n.upper().replace("-", "_") for i, n in enumerate(CONTROLLER_NAMES)}
    assert names("Heartbeat", "Controller") == controllers == names("ControllerSelect", "Controller")
    assert names("ControllerSelect", "GainSource") == {
        i: n.upper().replace("-", "_") for i, n in enumerate(GAIN_SOURCES)}
    assert names("Command", "Controlword") == {
        0x06: "Shutdown", 0x07: "SwitchOn", 0x0F: "EnableOperation", 0x00: "DisableVoltage",
        0x02: "QuickStop", 0x80: "FaultReset", 0x10F: "EnableOperationHalt"}
    assert names("ParamRequest", "Op") == {1: "Read", 2: "Write"} == names("ParamResponse", "Op")
    assert names("ParamResponse", "Status") == dict(enumerate(
        ["Ok", "UnknownIndex", "ReadOnly", "OutOfRange", "WrongState", "BadRequest"]))


def test_float_and_time_signals(drive_db: Database) -> None:
    for name in ("ParamRequest", "ParamResponse"):
        value = drive_db.get_message_by_name(name).get_signal_by_name("Value")
        assert value.is_float and value.length == 32
    drive_time = drive_db.get_message_by_name("TelemetryTime").get_signal_by_name("DriveTimeUs")
    assert drive_time.length == 48 and drive_time.maximum >= 600e6  # a 10-minute run does not wrap
    assert drive_time.maximum / 1e6 / 86400 / 365 > 8  # nor does a run of 8 years


# --- codec round trips -----------------------------------------------------------------------------

def _random_value(signal: DbcSignal, rng: random.Random) -> int | float:
    if signal.choices:
        return int(rng.choice(list(signal.choices)))
    if signal.is_float:
        return float(np.float32(rng.uniform(-1e6, 1e6)))
    scale, offset = signal.conversion.scale, signal.conversion.offset
    low = math.ceil((signal.minimum - offset) / scale - 1e-9)
    high = math.floor((signal.maximum - offset) / scale + 1e-9)
    raw = rng.choice((low, high, rng.randint(low, high), rng.randint(low, high)))
    return raw * scale + offset if (scale != 1 or offset != 0) else raw


@pytest.mark.parametrize(("which", "message"), all_messages(), ids=MESSAGE_IDS)
def test_round_trip_every_message(which: str, message: cantools.database.can.Message) -> None:
    rng = random.Random(message.frame_id)
    tx, rx = Codec(7), Codec(7)
    for i in range(60):
        values = {s.name: _random_value(s, rng) for s in message.signals if s.name not in ("Crc", "Counter")}
        frame = tx.encode(message.name, **values)
        assert frame.arbitration_id == frame_id_for(message.frame_id, 7)
        assert (frame.dlc, len(frame.data)) == (8, 8)
        assert frame.is_extended_id == (which == "bench") and not frame.is_remote_frame
        decoded = rx.decode(frame)
        assert decoded is not None and decoded.name == message.name and decoded.node_id == 7
        assert decoded.bus == which
        for key, value in values.items():
            signal = message.get_signal_by_name(key)
            assert decoded.signals[key] == pytest.approx(value, abs=abs(signal.conversion.scale) * 1e-6), key
        if tx.is_protected(message.name):
            assert decoded.signals["Counter"] == i % 15
            assert decoded.e2e is (E2EStatus.INITIAL if i == 0 else E2EStatus.OK)
        else:
            assert decoded.e2e is None


def test_choice_names_encode(drive_db: Database) -> None:
    codec = Codec(2, drive_db=drive_db)
    frame = codec.encode("ControllerSelect", Controller="PTASMSC_V2", GainSource="PAPER_TABLE")
    assert Codec(2).decode(frame).signals == {"Crc": frame.data[0], "Counter": 0, "Controller": 4,
                                              "GainSource": 1}


def test_counters_are_per_message_and_wrap() -> None:
    codec = Codec(1)
    counters = [_setpoint(codec).data[1] & 0xF for _ in range(16)]
    assert counters == [*range(15), 0]
    assert codec.encode("Command", Controlword="Shutdown").data[1] & 0xF == 0
    codec.reset_e2e()
    assert _setpoint(codec).data[1] & 0xF == 0


def test_e2e_data_id_is_the_frame_id_with_node() -> None:
    frame = Codec(3).encode("Command", Controlword=0x0F)
    assert frame.arbitration_id == 3 << 5 | 0x02
    assert frame.data[0] == e2e_p01_crc(frame.arbitration_id, frame.data)
    # replaying node 3's frame at node 4's id fails the CRC there
    replay = can.Message(arbitration_id=4 << 5 | 0x02, data=frame.data, is_extended_id=False)
    with pytest.raises(FrameError) as info:
        Codec(4).decode(replay)
    assert info.value.kind == "crc"


def test_fault_injection_overrides() -> None:
    codec = Codec(1)
    forced = codec.encode("Command", Controlword=6, Counter=9)
    assert forced.data[1] & 0xF == 9
    assert codec.encode("Command", Controlword=6).data[1] & 0xF == 0  # managed counter did not advance
    bad = codec.encode("Command", Controlword=6, Crc=0x00)
    assert bad.data[0] == 0x00 and bad.data[0] != e2e_p01_crc(bad.arbitration_id, bad.data)


def test_encode_errors() -> None:
    codec = Codec(1)
    with pytest.raises(UnknownMessageError) as info:
        codec.encode("SpeedSetPoint", SpeedRef=1.0)
    assert isinstance(info.value, DriveError) and isinstance(info.value, KeyError)
    assert "SpeedSetpoint" in str(info.value)  # the message lists the names that exist
    with pytest.raises(EncodeError, match="SpeedRef"):
        codec.encode("SpeedSetpoint", SpeedRef=1000.5, AccelFeedForward=0)
    with pytest.raises(EncodeError):
        codec.encode("SpeedSetpoint", SpeedRef=1.0)  # missing signal
    with pytest.raises(EncodeError):
        codec.encode("SpeedSetpoint", SpeedRef=1.0, AccelFeedForward=0, Bogus=1)
    with pytest.raises(EncodeError, match="finite"):
        codec.encode("ParamRequest", Op="Write", Index=1, Value=float("nan"))
    with pytest.raises(EncodeError, match="finite"):
        codec.encode("ParamRequest", Op="Write", Index=1, Value=np.float32("inf"))
    with pytest.raises(EncodeError):
        codec.encode("ControllerSelect", Controller="PTASMSC_V9", GainSource=0)
    with pytest.raises(ConfigError):
        Codec(0)
    with pytest.raises(ConfigError):
        Codec(32)


def test_encode_saturated_clamps_telemetry() -> None:
    codec = Codec(1)
    frame = codec.encode_saturated("TelemetrySpeed", Speed=5000.0, SpeedRef=-1e9)
    assert Codec(1).decode(frame).signals == {"Speed": 1000.0, "SpeedRef": -1000.0}
    with pytest.raises(EncodeError):
        codec.encode_saturated("TelemetrySpeed", Speed=math.nan, SpeedRef=0.0)


# --- codec rejections ------------------------------------------------------------------------------

def _setpoint(codec: Codec) -> can.Message:
    return codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0)


def _raw(frame_id: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def _kind(rx: Codec, msg: can.Message) -> str:
    with pytest.raises(FrameError) as info:
        rx.decode(msg)
    assert isinstance(info.value, DriveError)
    return info.value.kind


def test_reject_wrong_dlc() -> None:
    frame = _setpoint(Codec(1))
    short = can.Message(arbitration_id=frame.arbitration_id, data=frame.data[:7], is_extended_id=False)
    assert _kind(Codec(1), short) == "length"


def test_reject_remote_frame() -> None:
    rtr = can.Message(arbitration_id=0x21, is_remote_frame=True, dlc=8, is_extended_id=False)
    assert _kind(Codec(1), rtr) == "format"


def test_reject_can_fd_frame() -> None:
    """Issue 8 item 7: an FD frame with a valid classic payload is not taken as a classic frame."""
    frame = Codec(1).encode("Command", Controlword=6)
    fd = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_fd=True, is_extended_id=False)
    assert _kind(Codec(1), fd) == "format"


def test_reject_bad_crc() -> None:
    frame = _setpoint(Codec(1))
    data = bytearray(frame.data)
    data[4] ^= 0x10  # a bit error in SpeedRef
    corrupt = can.Message(arbitration_id=frame.arbitration_id, data=data, is_extended_id=False)
    rx = Codec(1)
    with pytest.raises(FrameError) as info:
        rx.decode(corrupt)
    assert info.value.kind == "crc" and info.value.e2e is E2EStatus.WRONGCRC
    assert info.value.name == "SpeedSetpoint" and info.value.node_id == 1


def test_reject_stale_and_jumping_counter() -> None:
    tx, rx = Codec(1), Codec(1, max_delta_counter=1)
    first = _setpoint(tx)
    assert rx.decode(first).e2e is E2EStatus.INITIAL
    assert _kind(rx, first) == "counter"  # the same frame again: REPEATED
    for _ in range(5):
        _setpoint(tx)  # lost
    with pytest.raises(FrameError) as info:
        rx.decode(_setpoint(tx))
    assert info.value.kind == "counter" and info.value.e2e is E2EStatus.WRONGSEQUENCE
    assert info.value.signals is not None and info.value.signals["SpeedRef"] == 150.0


def test_reject_counter_15() -> None:
    fid = frame_id_for(0x02, 1)
    data = bytearray(8)
    data[1] = 0x0F
    data[0] = e2e_p01_crc(fid, data)
    assert _kind(Codec(1), can.Message(arbitration_id=fid, data=data, is_extended_id=False)) == "counter"


def test_reject_out_of_range_value(drive_db: Database) -> None:
    fid = frame_id_for(0x03, 1)
    message = drive_db.get_message_by_name("SpeedSetpoint")
    raw = message.encode({"Crc": 0, "Counter": 0, "SpeedRef": 2000.0, "AccelFeedForward": 0}, strict=False)
    frame = can.Message(arbitration_id=fid, data=protect(fid, raw, 0), is_extended_id=False)
    with pytest.raises(FrameError) as info:
        Codec(1).decode(frame)
    assert info.value.kind == "range" and info.value.signals["SpeedRef"] == 2000.0
    assert info.value.e2e is E2EStatus.INITIAL  # E2E itself was fine


def test_reject_nan_parameter(drive_db: Database) -> None:
    fid = frame_id_for(0x05, 1)
    message = drive_db.get_message_by_name("ParamRequest")
    raw = message.encode({"Crc": 0, "Counter": 0, "Op": 2, "Index": 7, "Value": math.nan}, strict=False)
    frame = can.Message(arbitration_id=fid, data=protect(fid, raw, 0), is_extended_id=False)
    assert _kind(Codec(1), frame) == "range"


def test_reject_unknown_command_and_ignore_others() -> None:
    rx = Codec(1)
    assert _kind(rx, _raw(1 << 5 | 0x1E)) == "unknown"
    assert _kind(rx, can.Message(arbitration_id=BENCH_BASE | 1 << 5 | 0x1E, data=bytes(8))) == "unknown"
    other_node = Codec(2).encode("Command", Controlword=6)
    assert rx.decode(other_node) is None
    assert rx.decode(can.Message(arbitration_id=0x21, data=bytes(8), is_extended_id=True)) is None
    assert rx.decode(can.Message(arbitration_id=0x21, is_error_frame=True)) is None
    assert isinstance(rx.decode_or_error(_raw(0x3E)), FrameError)


def test_check_e2e_separately() -> None:
    tx, rx = Codec(1), Codec(1)
    frame = _setpoint(tx)
    decoded = rx.decode(frame, e2e=False)
    assert decoded.e2e is None
    assert rx.check_e2e(decoded) is E2EStatus.INITIAL
    assert rx.check_e2e(frame) is E2EStatus.REPEATED
    assert rx.check_e2e(_setpoint(tx)) is E2EStatus.OK
    with pytest.raises(ConfigError):
        rx.check_e2e(tx.encode("BenchSyncDone", Sequence=1, DriveTimeUs=0))  # drive-sent: not protected
    assert rx.check_e2e(tx.encode("BenchSync", Ticks=10, Sequence=1)) is E2EStatus.INITIAL


def test_missing_dbc_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(dbmod, "DRIVE_DBC", tmp_path / "drive.dbc")
    with pytest.raises(DbcNotFound, match=r"drive\.dbc") as info:
        load_drive_db()
    assert isinstance(info.value, DriveError) and isinstance(info.value, FileNotFoundError)


# --- ids, node copies and tools ---------------------------------------------------------------------

def test_frame_id_helpers() -> None:
    assert frame_id_for(0x03, 5) == 0xA3
    assert frame_id_for(BENCH_BASE | 0x10, 31) == 0x1BE083F0
    assert split_frame_id(0x1BE083F0) == (31, BENCH_BASE | 0x10)
    with pytest.raises(ConfigError):
        frame_id_for(0x03, 0)


def test_node_dbc_written_and_decodes_without_mask(tmp_path: Path) -> None:
    path = write_node_dbc(3, tmp_path / "drive_node3.dbc")
    node_db = cantools.database.load_file(path, strict=True)
    base = load_drive_db()
    assert {m.name: m.frame_id for m in node_db.messages} == {
        m.name: frame_id_for(m.frame_id, 3) for m in base.messages}
    assert {m.name: m.cycle_time for m in node_db.messages} == {m.name: m.cycle_time for m in base.messages}
    assert node_db.get_message_by_name("ParamRequest").get_signal_by_name("Value").is_float
    frame = Codec(3).encode("SpeedSetpoint", SpeedRef=-12.5, AccelFeedForward=100)
    assert node_db.decode_message(frame.arbitration_id, frame.data)["SpeedRef"] == -12.5
    bench = database_for_node(3, "bench")
    assert bench.get_message_by_name("BenchStatus").frame_id == BENCH_BASE | 3 << 5 | 0x10


def test_candump_log_decodes_with_cantools_cli(tmp_path: Path) -> None:
    codec = Codec(1)
    frames = [
        codec.encode("Heartbeat", State="OperationEnabled", FaultCode="None", Controller="PTASMSC_V2",
                     AliveCounter=5, TargetReached=0, InternalLimitActive=0,
                     RxCrcErrors=0, RxCounterErrors=1, RxLengthErrors=0, RxRangeErrors=0,
                     RxUnknownFrames=0),
        codec.encode("SpeedSetpoint", SpeedRef=200.0, AccelFeedForward=0),
        codec.encode("BenchLoad", LoadTorque=5.0, SineAmplitude=0.0, SineFrequency=0.0, SineEnable=0,
                     SinePhaseReset=0),
    ]
    log = tmp_path / "x.log"
    with can.Logger(log) as logger:
        for i, frame in enumerate(frames):
            frame.timestamp = 1_700_000_000.0 + i * 0.01
            logger.on_message_received(frame)
    text = log.read_text()
    assert "021#" in text and "1BE08023#" in text and "#R" not in text

    def decode(dbc: str, mask: int) -> str:
        result = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", "-m", hex(mask),
             str(DBC_DIR / dbc)],
            input=text, capture_output=True, text=True, check=True, cwd=REPO, timeout=60)
        return result.stdout

    drive_only = decode("drive.dbc", 0x1F).splitlines()[:2]
    assert "Heartbeat(State: OperationEnabled" in drive_only[0] and "Controller: PTASMSC_V2" in drive_only[0]
    assert "SpeedSetpoint(" in drive_only[1] and "SpeedRef: 200.0 rad/s" in drive_only[1]
    # 0x1FFFFC1F clears only the node bits: drive.dbc leaves bench frames alone, bench.dbc decodes them
    mixed = decode("drive.dbc", LOG_FRAME_ID_MASK).splitlines()
    assert "SpeedSetpoint(" in mixed[1] and "Unknown frame id" in mixed[2]
    bench_line = decode("bench.dbc", LOG_FRAME_ID_MASK).splitlines()[2]
    assert "BenchLoad(" in bench_line and "LoadTorque: 5.0 Nm" in bench_line


def test_cantools_monitor_has_a_frame_id_mask() -> None:
    result = subprocess.run([sys.executable, "-m", "cantools", "monitor", "--help"],
                            capture_output=True, text=True, check=True, timeout=60)
    assert "--frame-id-mask" in result.stdout
