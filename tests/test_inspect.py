"""``pmsm-host inspect`` on synthetic logs with known answers: every figure equals the constructed value."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cantools
import numpy as np
import pytest

from firmware_sim.can_node.busload import frame_bits_worst_case
from firmware_sim.can_node.database import Codec, load_drive_db
from host.cli.main import main
from host.inspect.busload import frame_bits_actual
from host.inspect.inspector import BitrateError, InspectOptions, inspect_log
from host.inspect.report import to_json
from host.inspect.signals import extract_signal
from host.inspect.stats import StreamStats
from host.inspect.timing import Tolerance

EPOCH = 1_797_000_000.0


def write_log(path: Path, frames: list[tuple[float, int, bytes]] | list, *, suffix_rt: bool = True) -> Path:
    """candump -L lines ``(epoch + t) vcan0 ID#DATA``; ``frames`` holds (t, id, data) or raw lines."""
    lines = []
    for f in frames:
        if isinstance(f, str):
            lines.append(f)
            continue
        t, fid, data = f
        ident = f"{fid:08X}" if fid > 0x7FF else f"{fid:03X}"
        lines.append(f"({EPOCH + t:.6f}) vcan0 {ident}#{bytes(data).hex().upper()}" + (" R" if suffix_rt else ""))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def report(path: Path, **options) -> dict:
    return to_json(inspect_log(path, InspectOptions(**options)))


def by_name(rep: dict, name: str) -> dict:
    rows = [m for m in rep["messages"] if m["name"] == name]
    assert len(rows) == 1, [m["name"] for m in rep["messages"]]
    return rows[0]


def e2e_row(rep: dict, name: str) -> dict:
    rows = [m for m in rep["e2e"]["messages"] if m["name"] == name]
    assert len(rows) == 1
    return rows[0]


def setpoints(n: int, period: float, node: int = 1, skip=lambda k: False, **forced) -> list:
    """``n`` SpeedSetpoint frames of ``node`` every ``period`` s (true E2E), minus those ``skip`` drops."""
    codec = Codec(node)
    out = []
    for k in range(n):
        extra = forced.get(k, {})
        msg = codec.encode("SpeedSetpoint", SpeedRef=10.0, AccelFeedForward=0, **extra)
        if not skip(k):
            out.append((k * period, msg.arbitration_id, bytes(msg.data)))
    return out


# --- timing ------------------------------------------------------------------------------------------
def test_missing_frame_every_100(tmp_path):
    frames = setpoints(1000, 0.010, skip=lambda k: k % 100 == 99)
    rep = report(write_log(tmp_path / "m.log", frames))
    m = by_name(rep, "SpeedSetpoint")
    assert m["count"] == 990
    assert m["cycle_ms"] == 10 and m["late"] == 9  # frame 999 is the last one dropped: no period after it
    assert [round(v["t"], 6) for v in m["violations"]] == [round(0.01 * (k + 1), 6) for k in range(99, 999, 100)][:9]
    assert all(v["period_ms"] == pytest.approx(20.0) for v in m["violations"])
    assert m["period_ms"]["max"] == pytest.approx(20.0)
    assert m["period_ms"]["mean"] == pytest.approx((frames[-1][0] - frames[0][0]) * 1e3 / 989)
    assert m["verdict"] == "late"
    e = e2e_row(rep, "SpeedSetpoint")  # the dropped frames took their counters with them
    assert (e["gaps"], e["lost_frames"], e["crc_errors"], e["repeated"]) == (9, 9, 0, 0)
    assert [round(ev["t"], 6) for ev in e["events"]] == [round(v["t"], 6) for v in m["violations"]]


def test_period_drift(tmp_path):
    periods = 0.010 + 0.00002 * np.arange(200)  # 10 ms growing by 20 µs a frame
    stamps = np.round(np.concatenate(([0.0], np.cumsum(periods))), 6)
    frames = [(float(t), 0x030, bytes(8)) for t in stamps]  # TelemetrySpeed@1, but every 10 ms
    tol = Tolerance(0.10, 0.0002)
    rep = report(write_log(tmp_path / "d.log", frames), tolerance=tol)
    m = by_name(rep, "TelemetrySpeed")
    exact = np.diff(stamps)
    # TelemetrySpeed's cycle is 1 ms: every period is late, the band is 0.2 ms
    assert m["cycle_ms"] == 1 and m["tolerance_ms"] == pytest.approx(0.2)
    assert m["late"] == 200
    assert m["period_ms"]["mean"] == pytest.approx(exact.mean() * 1e3, abs=1e-9)
    assert m["period_ms"]["std"] == pytest.approx(exact.std() * 1e3, abs=1e-9)
    rank = math.ceil(0.99 * exact.size) - 1
    assert m["period_ms"]["p99"] == pytest.approx(np.sort(exact)[rank] * 1e3, abs=1e-6)
    assert m["period_ms"]["max"] == pytest.approx(exact.max() * 1e3, abs=1e-9)
    # the same drift on a 10 ms message: late once the period passes 11 ms
    frames = [(float(t), 0x032, bytes(8)) for t in stamps]  # TelemetryVoltage, 10 ms
    m = by_name(report(write_log(tmp_path / "d10.log", frames), tolerance=tol), "TelemetryVoltage")
    late = exact > 0.011 + 5e-7
    assert m["late"] == int(late.sum()) == 149
    assert m["violations"][0]["t"] == pytest.approx(stamps[1:][late][0])
    assert m["violations"][0]["period_ms"] == pytest.approx(exact[late][0] * 1e3)


def test_early_frames_are_counted_not_violations(tmp_path):
    stamps = [0.0, 0.1, 0.2, 0.205, 0.3, 0.4]  # one extra heartbeat between two cyclic ones
    rep = report(write_log(tmp_path / "h.log", [(t, 0x021, bytes(8)) for t in stamps]))
    m = by_name(rep, "Heartbeat")
    assert (m["late"], m["early"], m["verdict"]) == (0, 1, "ok")  # 5 ms is early; 95 ms is within 10 %


# --- E2E ---------------------------------------------------------------------------------------------
def test_counter_jump_repeat_and_bad_crc(tmp_path):
    # frames 0..29 of one stream; frame 10 repeats the counter of frame 9, frame 20 jumps by 4 (3 lost),
    # frame 25 carries a wrong CRC
    codec = Codec(1)
    frames = []
    counter = 0
    for k in range(30):
        if k == 10:
            c = (counter - 1) % 15
        elif k == 20:
            counter = (counter + 3) % 15
            c = counter
        else:
            c = counter
        msg = codec.encode("SpeedSetpoint", SpeedRef=5.0, AccelFeedForward=0, Counter=c)
        data = bytearray(msg.data)
        if k == 25:
            data[0] ^= 0x5A
        frames.append((k * 0.01, msg.arbitration_id, bytes(data)))
        if k != 10:
            counter = (c + 1) % 15
    e = e2e_row(report(write_log(tmp_path / "e.log", frames)), "SpeedSetpoint")
    assert (e["frames"], e["crc_errors"], e["repeated"], e["gaps"], e["lost_frames"]) == (30, 1, 1, 1, 3)
    kinds = {ev["kind"]: ev for ev in e["events"]}
    assert kinds["repeated"]["t"] == pytest.approx(0.10)
    assert kinds["gap"]["t"] == pytest.approx(0.20) and kinds["gap"]["lost"] == 3
    assert kinds["crc"]["t"] == pytest.approx(0.25)
    assert e["verdict"] == "errors"


def test_counter_15_is_invalid_and_wrap_is_not_a_gap(tmp_path):
    frames = setpoints(40, 0.01)  # counters wrap 14 -> 0 twice
    e = e2e_row(report(write_log(tmp_path / "w.log", frames)), "SpeedSetpoint")
    assert (e["gaps"], e["repeated"], e["crc_errors"], e["invalid_counters"]) == (0, 0, 0, 0)
    t, fid, data = frames[5]
    bad = bytearray(data)
    bad[1] |= 0x0F
    frames[5] = (t, fid, bytes(bad))
    e = e2e_row(report(write_log(tmp_path / "w15.log", frames)), "SpeedSetpoint")
    assert e["invalid_counters"] == 1 and e["gaps"] == 1 and e["lost_frames"] == 1


# --- bus load ----------------------------------------------------------------------------------------
def _reference_bits(arb: int, ext: bool, rem: bool, dlc: int, data: list[int]) -> int:
    """Bit by bit, as a CAN controller sends it (ISO 11898-1): SOF..CRC, stuffing, then 13 fixed bits."""
    bits = [0]
    if ext:
        bits += [(arb >> (28 - i)) & 1 for i in range(11)] + [1, 1] + [(arb >> (17 - i)) & 1 for i in range(18)]
        bits += [int(rem), 0, 0]
    else:
        bits += [(arb >> (10 - i)) & 1 for i in range(11)] + [int(rem), 0, 0]
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    if not rem:
        for byte in data[:dlc]:
            bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = 0
    for b in bits:
        crc = ((crc << 1) & 0x7FFF) ^ (0x4599 if b ^ (crc >> 14) & 1 else 0)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    sent = [bits[0]]
    for b in bits[1:]:
        sent.append(b)
        if len(sent) >= 5 and len(set(sent[-5:])) == 1:
            sent.append(1 - b)
    return len(sent) + 13


def test_actual_stuffing_known_answers():
    # id 0, DLC 0, all dominant: 34 zero bits (CRC of zeros is 0) get a stuff bit after every fifth: 6
    one = np.zeros(1, np.uint32)
    no = np.zeros(1, bool)
    assert frame_bits_actual(one, no, no, np.zeros(1, np.uint8), np.zeros((1, 8), np.uint8))[0] == 34 + 6 + 13
    rng = np.random.default_rng(7)
    n = 2000
    ext = rng.random(n) < 0.3
    rem = rng.random(n) < 0.1
    dlc = rng.integers(0, 9, n).astype(np.uint8)
    arb = np.where(ext, rng.integers(0, 1 << 29, n), rng.integers(0, 2048, n)).astype(np.uint32)
    data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
    data[:300] = 0
    data[300:500] = 0xFF
    got = frame_bits_actual(arb, ext, rem, dlc, data)
    want = [_reference_bits(int(arb[i]), bool(ext[i]), bool(rem[i]), int(dlc[i]), data[i].tolist()) for i in range(n)]
    assert got.tolist() == want
    worst = [frame_bits_worst_case(0 if rem[i] else int(dlc[i]), bool(ext[i]), interframe_space=True)
             for i in range(n)]
    assert (got <= np.array(worst)).all()


def test_burst_loads_the_window(tmp_path):
    # 1000 empty frames of id 0, one every 100 µs from t = 1 s, one frame at 0 and at 2 s: 55 bits worst
    # case, 53 actual each; the 100 ms window holding the burst carries 55 % / 53 % of 1 Mbit/s
    burst = [(1.0 + k * 0.0001, 0x000, b"") for k in range(1000)]
    frames = [(0.0, 0x000, b""), *burst, (2.0, 0x000, b"")]
    rep = report(write_log(tmp_path / "b.log", frames), use_dbc=False, bitrate=1_000_000)
    bl = rep["bus_load"]
    assert bl["judged"] and bl["frames"] == 1002
    assert bl["peak"]["worst_case"] == pytest.approx(1000 * 55 / 1e5)
    assert bl["peak"]["actual"] == pytest.approx(1000 * 53 / 1e5)
    assert bl["peak"]["worst_case_t"] == pytest.approx(1.0)
    assert bl["mean"]["worst_case"] == pytest.approx(1002 * 55 / 2e6)
    assert bl["mean"]["actual"] == pytest.approx(1002 * 53 / 2e6)
    assert max(bl["series"]["worst_case"]) == pytest.approx(100 * 55 / 1e4)  # 10 ms bins of 100 frames
    assert rep["warnings"] == []
    # the same 1000 frames in 50 ms would need 1.1 Mbit/s: the report says the stamps or the bit rate are wrong
    squeezed = [(0.0, 0x000, b""), *[(1.0 + k * 0.00005, 0x000, b"") for k in range(1000)], (2.0, 0x000, b"")]
    rep = report(write_log(tmp_path / "b2.log", squeezed), use_dbc=False, bitrate=1_000_000, window_s=0.01)
    assert rep["bus_load"]["peak"]["worst_case"] == pytest.approx(1.1)
    assert any("not bus-accurate or the bit rate is wrong" in w for w in rep["warnings"])
    with pytest.raises(BitrateError, match="cannot carry"):
        inspect_log(tmp_path / "b.log", InspectOptions(use_dbc=False, bitrate=20_000))


def test_bitrate_from_dbc_and_missing(tmp_path):
    log = write_log(tmp_path / "x.log", [(0.0, 0x030, bytes(8)), (0.001, 0x030, bytes(8))])
    assert report(log)["bus_load"]["bitrate"] == 1_000_000  # drive.dbc: BA_ "Baudrate" 1000000
    nodbc = report(log, use_dbc=False)
    assert nodbc["bus_load"] == {"judged": False, "reason": nodbc["bus_load"]["reason"]}
    assert "--bitrate" in nodbc["bus_load"]["reason"]
    assert nodbc["e2e"]["judged"] is False and nodbc["timeline"]["judged"] is False
    assert nodbc["messages"][0]["period_ms"]["mean"] == pytest.approx(1.0)


# --- frame kinds -------------------------------------------------------------------------------------
def test_extended_fd_remote_and_error_frames(tmp_path):
    lines = [
        f"({EPOCH:.6f}) can0 030#0000000000000000",
        f"({EPOCH + 0.001:.6f}) can0 18FF0001#0102",
        f"({EPOCH + 0.002:.6f}) can0 123##1{'AB' * 12}",
        f"({EPOCH + 0.003:.6f}) can0 123#R",
        f"({EPOCH + 0.004:.6f}) can0 124#R4",
        f"({EPOCH + 0.005:.6f}) can0 20000080#0000000000000000",
        f"({EPOCH + 0.006:.6f}) can0 030#0000000000000000",
        f"({EPOCH + 0.007:.6f}) can0 18FF0001#0103",
    ]
    rep = report(write_log(tmp_path / "k.log", lines))
    log = rep["log"]
    assert (log["frames"], log["extended_frames"], log["fd_frames"], log["remote_frames"], log["error_frames"]) == \
        (8, 2, 1, 2, 1)
    ids = {m["id"]: m for m in rep["messages"]}
    assert ids["0x18FF0001x"]["count"] == 2 and ids["0x18FF0001x"]["extended"] is True
    assert ids["0x18FF0001x"]["period_ms"]["mean"] == pytest.approx(6.0)
    assert ids["0x123"]["count"] == 2  # the FD frame and the remote frame share the id
    assert rep["bus_load"]["frames"] == 6  # error frame and FD frame left out
    assert rep["bus_load"]["fd_frames_not_counted"] == 1


def test_big_endian_and_signed_signals_match_cantools():
    dbc = """VERSION ""
BS_:
BU_: A
BO_ 256 M: 8 A
 SG_ be16 : 7|16@0- (0.5,-3) [-1000|1000] "" A
 SG_ be12 : 23|12@0+ (1,0) [0|4095] "" A
 SG_ le5 : 37|5@1- (1,0) [-16|15] "" A
 SG_ be3 : 50|3@0+ (1,0) [0|7] "" A
"""
    db = cantools.database.load_string(dbc, database_format="dbc")
    message = db.get_message_by_name("M")
    data = np.random.default_rng(1).integers(0, 256, (300, 8)).astype(np.uint8)
    for signal in message.signals:
        want = [message.decode(bytes(row), decode_choices=False)[signal.name] for row in data]
        assert extract_signal(data, signal) == pytest.approx(np.array(want, float)), signal.name
    drive = load_drive_db()
    for m in drive.messages:
        for signal in m.signals:
            want = [m.decode(bytes(row), decode_choices=False)[signal.name] for row in data[:50]]
            got = extract_signal(data[:50], signal)
            assert np.allclose(got, want, equal_nan=True), (m.name, signal.name)


def test_stream_stats_merge_equals_numpy():
    values = np.random.default_rng(3).exponential(0.01, 5000)
    stats = StreamStats()
    for part in np.array_split(values, 7):
        stats.add(part)
    assert stats.count == 5000
    assert stats.mean == pytest.approx(values.mean())
    assert stats.std == pytest.approx(values.std())
    rounded = np.sort(np.rint(values * 1e6)) * 1e-6
    assert stats.quantile(0.99) == pytest.approx(rounded[math.ceil(0.99 * 5000) - 1])
    assert stats.quantile(0.5) == pytest.approx(rounded[2499])


# --- the command line: output and bad input ----------------------------------------------------------
def test_cli_json_has_the_documented_keys(tmp_path, capsys):
    log = write_log(tmp_path / "s.log", setpoints(50, 0.01))
    assert main(["inspect", str(log), "--json", "--out", str(tmp_path / "out")]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert {"messages", "e2e", "bus_load", "timeline", "latency"} <= set(rep)
    assert rep["schema"] == "pmsm-inspect/1"
    saved = json.loads((tmp_path / "out" / "inspect.json").read_text())
    assert saved["figures"]["bus_load.png"]["written"] is True
    assert saved["figures"]["periods.png"]["written"] is True
    assert saved["figures"]["timeline.png"] == {"written": False, "reason": "the log holds no Heartbeat frame"}
    assert rep["timeline"] == {"judged": False, "reason": "the log holds no Heartbeat frame", "events": [],
                               "counts": {}, "truncated": False, "final": {}}
    assert rep["latency"]["controlword"] is None and "Heartbeat" in rep["latency"]["reason"]
    assert rep["latency"]["setpoint"] == {"commands": 0, "matched": 0, "p50_ms": None, "p99_ms": None,
                                          "max_ms": None, "superseded": 0, "no_effect": 0}
    assert (tmp_path / "out" / "bus_load.png").stat().st_size > 1000
    assert not (tmp_path / "out" / "timeline.png").exists()


BAD_LOGS = {
    "garbage.log": ("this is not a CAN log\nat all\n", ["line 1"]),
    "empty.log": ("", ["no frames"]),
    "blank.log": ("\n\n", ["no frames"]),
    "midgarbage.log": (f"({EPOCH:.6f}) can0 030#00\n({EPOCH:.6f}) can0 030#0\n({EPOCH:.6f}) can0 030#00\n",
                       ["line 2", "odd number"]),
    "foreign.log": (f"({EPOCH:.6f}) can0 7E8#0102\n({EPOCH + 0.1:.6f}) can0 7E8#0102\n",
                    ["0x7E8", "--dbc", "--no-dbc"]),
    "nosuch.log": (None, ["no such log file"]),
    "garbage.blf": (bytes(range(256)) * 8, ["cannot read"]),
}


@pytest.mark.parametrize("name", sorted(BAD_LOGS))
def test_bad_logs_give_one_clear_error(tmp_path, capsys, name):
    content, words = BAD_LOGS[name]
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content, encoding="utf-8")
    assert main(["inspect", str(path)]) == 1
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("error: ") and out.err.count("\n") == 1, out.err
    for word in words:
        assert word in out.err, out.err


def test_truncated_last_line_is_reported_and_the_rest_inspected(tmp_path, capsys):
    frames = setpoints(20, 0.01)
    path = write_log(tmp_path / "cut.log", frames)
    whole = path.read_bytes()
    path.write_bytes(whole[:-12])  # cut inside the last line's data
    assert main(["inspect", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert by_name(rep, "SpeedSetpoint")["count"] == 19
    assert any("line 20 is cut off" in w for w in rep["warnings"])
    path.write_bytes(whole[:-3])  # cut before " R\n": the last line still parses
    assert main(["inspect", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert by_name(rep, "SpeedSetpoint")["count"] == 20
    assert any("does not end with a newline" in w and "(20)" in w for w in rep["warnings"])


def test_bad_dbc_and_bad_options(tmp_path, capsys):
    log = write_log(tmp_path / "s.log", setpoints(5, 0.01))
    broken = tmp_path / "broken.dbc"
    broken.write_text('VERSION ""\nBO_ 1 X: 8 A\n SG_ s : 0|99@1+ (1,0) [0|1] "" A\n', encoding="utf-8")
    assert main(["inspect", str(log), "--dbc", str(broken)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "broken.dbc" in err and "does not load" in err
    assert main(["inspect", str(log), "--dbc", str(tmp_path / "none.dbc")]) == 1
    assert "no such DBC" in capsys.readouterr().err
    for args in (["--bitrate", "0"], ["--bitrate", "fast"], ["--period-tol", "-1"], ["--window-ms", "0"],
                 ["--step-ms", "200"], ["--no-dbc", "--dbc", str(broken)]):
        with pytest.raises(SystemExit) as exc:
            main(["inspect", str(log), *args])
        assert exc.value.code == 2, args
        assert "Traceback" not in capsys.readouterr().err


# --- timeline and latency ----------------------------------------------------------------------------
def _drive_frame(codec: Codec, t: float, name: str, **signals) -> tuple[float, int, bytes]:
    msg = codec.encode(name, **signals)
    return (t, msg.arbitration_id, bytes(msg.data))


def _heartbeat(codec: Codec, t: float, state: int, fault: int = 0, controller: int = 4) -> tuple:
    """A heartbeat with these fields and every other signal the DBC gives it at 0."""
    others = {s.name: 0 for s in codec.message("Heartbeat").signals}
    return _drive_frame(codec, t, "Heartbeat", **{**others, "State": state, "FaultCode": fault,
                                                  "Controller": controller})


def test_timeline_and_latency_of_a_constructed_session(tmp_path):
    host, drive = Codec(2), Codec(2)
    f = [
        _heartbeat(drive, 0.000, 1),                                               # SwitchOnDisabled
        _drive_frame(host, 0.010, "ControllerSelect", Controller=1, GainSource=0),
        _heartbeat(drive, 0.012, 1, controller=1),                                 # controller PI after 2 ms
        _drive_frame(host, 0.020, "Command", Controlword=6),                       # Shutdown
        _heartbeat(drive, 0.023, 2, controller=1),                                 # 3 ms later
        _drive_frame(host, 0.030, "ParamRequest", Op=2, Index=0x0001, Value=20.0),  # write current limit
        _drive_frame(drive, 0.031, "ParamResponse", Status=0, Op=2, Index=0x0001, Value=20.0),
        _drive_frame(host, 0.035, "ParamRequest", Op=1, Index=0x0010, Value=0.0),   # a read: not a write
        _drive_frame(drive, 0.036, "ParamResponse", Status=0, Op=1, Index=0x0010, Value=10000.0),
        _drive_frame(host, 0.040, "Command", Controlword=7),
        _heartbeat(drive, 0.045, 3, controller=1),                                 # 5 ms
        _drive_frame(host, 0.050, "Command", Controlword=15),
        _heartbeat(drive, 0.051, 4, controller=1),                                 # 1 ms
        _drive_frame(host, 0.060, "SpeedSetpoint", SpeedRef=0.0, AccelFeedForward=0),
        _drive_frame(drive, 0.061, "TelemetrySpeed", Speed=0.0, SpeedRef=0.0),
        _drive_frame(host, 0.070, "SpeedSetpoint", SpeedRef=100.0, AccelFeedForward=0),
        _drive_frame(drive, 0.072, "TelemetrySpeed", Speed=1.0, SpeedRef=100.0),   # setpoint after 2 ms
        _drive_frame(host, 0.080, "SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0),
        _drive_frame(host, 0.081, "SpeedSetpoint", SpeedRef=60.0, AccelFeedForward=0),  # supersedes 50
        _drive_frame(drive, 0.085, "TelemetrySpeed", Speed=2.0, SpeedRef=60.0),    # 4 ms after 60
        _drive_frame(drive, 0.090, "Emergency", ErrorCode=0x2310, ErrorRegister=0x03, FaultCode=1, DriveTimeMs=90),
        _heartbeat(drive, 0.090, 6, fault=1, controller=1),
        _heartbeat(drive, 0.091, 7, fault=1, controller=1),
    ]
    rep = report(write_log(tmp_path / "session.log", f))
    events = [(round(e["t"], 6), e["kind"]) for e in rep["timeline"]["events"]]
    assert events == [
        (0.0, "state"), (0.0, "controller"),
        (0.01, "controller_select"), (0.012, "controller"), (0.02, "controlword"), (0.023, "state"),
        (0.03, "param_write"), (0.031, "param_write_response"), (0.04, "controlword"), (0.045, "state"),
        (0.05, "controlword"), (0.051, "state"), (0.09, "emergency"), (0.09, "state"), (0.09, "fault"),
        (0.091, "state")], events
    ev = {(round(e["t"], 6), e["kind"]): e for e in rep["timeline"]["events"]}
    assert ev[(0.012, "controller")]["controller"] == "PI" and ev[(0.012, "controller")]["previous"] == "PTASMSC_V2"
    assert ev[(0.01, "controller_select")]["controller"] == "PI"
    assert ev[(0.03, "param_write")] == {"t": 0.03, "node": 2, "kind": "param_write", "index": "0x0001",
                                         "value": 20.0}
    assert ev[(0.031, "param_write_response")]["status"] == "Ok"
    emergency = ev[(0.09, "emergency")]
    assert emergency["code_hex"] == "0x2310" and emergency["ErrorCodeName"] == "OverCurrent"
    assert emergency["register_bits"] == ["generic", "current"]
    assert ev[(0.09, "fault")]["fault"] == "OverCurrent"
    assert rep["timeline"]["final"] == {"2": {"state": "Fault", "fault": "OverCurrent"}}
    cw = rep["latency"]["controlword"]
    assert (cw["commands"], cw["matched"]) == (3, 3)
    assert cw["max_ms"] == pytest.approx(5.0) and cw["p50_ms"] == pytest.approx(3.0)
    sp = rep["latency"]["setpoint"]
    assert (sp["commands"], sp["matched"], sp["superseded"]) == (3, 2, 1)
    assert sp["p50_ms"] == pytest.approx(2.0) and sp["max_ms"] == pytest.approx(4.0)


def test_memory_does_not_grow_with_the_log(tmp_path):
    import tracemalloc

    def log(n: int) -> Path:
        # telemetry ids 0x030..0x033 of node 1 and a heartbeat whose state changes every frame: every
        # kept list (timeline, events, speed trace, load series) reaches its cap in the shorter log
        lines = [f"({EPOCH + k * 0.00025:.6f}) vcan0 0{0x30 + k % 4:02X}#{k % 251:02X}000000{k % 7:02X}000000"
                 for k in range(n)]
        lines[::5] = [f"({EPOCH + k * 0.00025:.6f}) vcan0 021#0{k % 8}00000000000000" for k in range(0, n, 5)]
        return write_log(tmp_path / f"{n}.log", lines)

    peaks = []
    for n in (55_000, 165_000):
        path = log(n)
        tracemalloc.start()
        rep = to_json(inspect_log(path, InspectOptions(chunk_frames=4096)))
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert rep["log"]["frames"] == n
    assert peaks[1] < 1.25 * peaks[0], peaks


def test_reader_agrees_with_python_can_on_every_kind_of_line(tmp_path):
    import can

    from host.canlog_reader import iter_chunks

    rng = np.random.default_rng(5)
    lines = []
    for k in range(3000):
        t = f"({EPOCH + k * 0.0001:.6f})"
        kind = k % 97
        if kind == 5:
            lines.append(f"{t} can0 123#R")
        elif kind == 6:
            lines.append(f"{t} can0 124#R3 T")
        elif kind == 7:
            lines.append(f"{t} can0 125##1{rng.integers(0, 256, 12).astype(np.uint8).tobytes().hex()}")
        elif kind == 8:
            lines.append("")
        else:
            n = int(rng.integers(0, 9))
            ident = f"{int(rng.integers(0, 1 << 29)):08X}" if kind % 3 == 0 else f"{int(rng.integers(0, 2048)):03X}"
            lines.append(f"{t} can0 {ident}#{rng.integers(0, 256, n).astype(np.uint8).tobytes().hex()}"
                         + (" R" if kind % 2 else ""))
    path = write_log(tmp_path / "kinds.log", lines)
    ours = []
    for chunk in iter_chunks(path, chunk_frames=512):  # several chunks, most of them with odd lines
        for i in range(len(chunk)):
            ours.append((round(float(chunk.t[i]), 6), int(chunk.arb_id[i]), bool(chunk.extended[i]),
                         bool(chunk.remote[i]), bool(chunk.fd[i]), int(chunk.dlc[i]), chunk.payload[i].lower()))
    theirs = []
    origin = None
    with can.LogReader(str(path)) as reader:
        for m in reader:
            origin = origin if origin is not None else math.floor(m.timestamp)
            theirs.append((round(m.timestamp - origin, 6), m.arbitration_id, m.is_extended_id, m.is_remote_frame,
                           m.is_fd, m.dlc, b"" if m.is_remote_frame else bytes(m.data).hex().encode()))
    assert len(ours) == len(theirs) == 3000 - len([k for k in range(3000) if k % 97 == 8])
    assert ours == theirs


def test_a_log_of_two_interfaces_is_inspected_one_at_a_time(tmp_path, capsys):
    lines = []
    for k in range(200):
        lines.append(f"({EPOCH + k * 0.001:.6f}) can0 030#0000000000000000")
        lines.append(f"({EPOCH + k * 0.001 + 0.0004:.6f}) can1 030#0000000000000000")
    path = write_log(tmp_path / "any.log", lines)
    assert main(["inspect", str(path)]) == 1
    err = capsys.readouterr().err
    assert "2 interfaces (can0, can1)" in err and "--channel" in err
    assert main(["inspect", str(path), "--channel", "can1", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    m = by_name(rep, "TelemetrySpeed")
    assert m["count"] == 200 and m["late"] == 0 and m["period_ms"]["max"] == pytest.approx(1.0)
    assert rep["log"]["channel"] == "can1" and rep["log"]["frames"] == 200
    assert main(["inspect", str(path), "--channel", "vcan9"]) == 1
    assert "no frame on interface 'vcan9'" in capsys.readouterr().err


def test_load_series_stays_short_and_keeps_the_load():
    from host.inspect.busload import LoadMeter

    meter = LoadMeter(1_000_000, window_s=0.1, step_s=0.01)
    # 60 s of one 100-bit frame per ms (10 % load), then 30 s of silence, then 10 s more frames
    for start in range(0, 60_000, 5_000):
        t = (start + np.arange(5_000)) * 1e-3
        meter.add(t, np.full(t.size, 100.0), np.full(t.size, 90.0))
    t = 90.0 + np.arange(10_000) * 1e-3
    meter.add(t, np.full(t.size, 100.0), np.full(t.size, 90.0))
    meter.finish()
    ts, worst, actual = meter.series_arrays()
    assert ts.size <= 2048
    busy = (ts < 59.9) | (ts >= 90.0) & (ts < 99.9)
    assert worst[busy] == pytest.approx(0.10) and actual[busy] == pytest.approx(0.09)
    assert worst[(ts > 60.5) & (ts < 89.5)] == pytest.approx(0.0)
    assert meter.peak_worst == pytest.approx(0.10)
    assert meter.mean(actual=False) == pytest.approx(70_000 * 100 / 99.999e6)  # span: first to last stamp


def test_a_foreign_dbc_and_exact_ids(tmp_path, capsys):
    head = 'VERSION ""\nBS_:\nBU_: ECU\n'
    cycle = 'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;\nBA_DEF_DEF_ "GenMsgCycleTime" 0;\n'
    ecu = tmp_path / "ecu.dbc"  # an ECU's database: ids as they are on the bus
    ecu.write_text(head + 'BO_ 2024 EcuStatus: 8 ECU\n SG_ Rpm : 0|16@1+ (0.25,0) [0|16383.75] "rpm" ECU\n'
                   'BO_ 1 Other: 8 ECU\n SG_ X : 0|8@1+ (1,0) [0|255] "" ECU\n'
                   + cycle + 'BA_ "GenMsgCycleTime" BO_ 2024 20;\n', encoding="utf-8")
    node0 = tmp_path / "node0.dbc"  # written the drive's way: messages at node 0
    node0.write_text(head + 'BO_ 1 Other: 8 ECU\n SG_ X : 0|8@1+ (1,0) [0|255] "" ECU\n', encoding="utf-8")
    lines = [f"({EPOCH + k * 0.02:.6f}) can0 7E8#{k % 256:02X}00000000000000" for k in range(50)]
    lines += [f"({EPOCH + 1.0:.6f}) can0 041#0000000000000000"]  # node 2 of id 0x001 under node addressing
    log = write_log(tmp_path / "ecu.log", lines)

    def names(*args: str) -> dict:
        assert main(["inspect", str(log), "--bitrate", "500000", "--json", *args]) == 0
        return json.loads(capsys.readouterr().out)

    rep = names("--dbc", str(ecu))
    m = by_name(rep, "EcuStatus")
    assert m["cycle_ms"] == 20 and m["late"] == 0 and m["count"] == 50 and m["node"] is None
    assert rep["log"]["databases"] == ["ecu.dbc"]
    assert rep["bus_load"]["bitrate"] == 500_000 and rep["bus_load"]["bitrate_source"] == "--bitrate"
    assert rep["e2e"]["judged"] is False and rep["timeline"]["judged"] is False
    # ecu.dbc has ids with node bits (0x7E8): it is matched exactly, 0x041 is not its 0x001
    assert {m["id"]: m["name"] for m in rep["messages"]}["0x041"] is None
    rep = names("--dbc", str(ecu), "--dbc", str(node0))
    row = next(m for m in rep["messages"] if m["id"] == "0x041")
    assert (row["name"], row["node"], row["database"]) == ("Other", 2, "node0.dbc")
    rep = names("--dbc", str(ecu), "--dbc", str(node0), "--exact-ids")
    assert {m["id"]: m["name"] for m in rep["messages"]}["0x041"] is None
    assert rep["log"]["unknown_frames"] == 1
