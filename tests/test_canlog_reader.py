"""The one candump reader (host/canlog_reader.py) as ``pmsm-host analyze`` sees it (host/analysis/canlog.py)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.can_node.database import Codec
from host.analysis.canlog import read_log
from host.canlog_reader import LogError, LogSummary, iter_chunks

NODE = 1
EPOCH = 1_700_000_000


def _speed_line(codec: Codec, t: float, speed: float) -> str:
    data = codec.message("TelemetrySpeed").encode({"Speed": speed, "SpeedRef": 100.0})
    return f"({EPOCH + t:.6f}) vcan0 {codec.frame_id('TelemetrySpeed'):03X}#{data.hex().upper()}\n"


def test_analyze_decodes_data_frames_only_and_skips_comments_remote_error_and_fd_frames(tmp_path):
    codec = Codec(NODE)
    sid = codec.frame_id("TelemetrySpeed")
    lines = ["# recorded by a test\n", _speed_line(codec, 0.001, 10.0), "\n",
             f"({EPOCH + 0.0015:.6f}) vcan0 {sid:03X}#R8\n",  # remote frame of our id: no signals
             f"({EPOCH + 0.0016:.6f}) vcan0 20000004#0000000000000000\n",  # error frame
             f"({EPOCH + 0.0017:.6f}) vcan0 {sid:03X}##10011223344556677\n",  # CAN FD: not the drive's frame
             _speed_line(codec, 0.002, 20.5)]
    log = tmp_path / "mixed.log"
    log.write_text("".join(lines))
    decoded = read_log(log, NODE)
    assert decoded.frames == 3  # two telemetry frames and the FD frame; remote and error frames dropped
    assert decoded.other_nodes == 1 and decoded.undecodable == 0
    assert decoded.first_timestamp == pytest.approx(EPOCH + 0.001, abs=1e-7)
    assert decoded.times["TelemetrySpeed"] - EPOCH == pytest.approx([0.001, 0.002], abs=1e-7)
    assert decoded.values["TelemetrySpeed"]["Speed"] == pytest.approx([10.0, 20.5])


def test_a_bad_line_past_the_first_chunk_is_named_by_its_number(tmp_path):
    codec = Codec(NODE)
    good = [_speed_line(codec, 0.001 * (k + 1), 1.0) for k in range(1000)]
    log = tmp_path / "late.log"
    log.write_text("".join(good[:700]) + "(0.8) vcan0 030\n" + "".join(good[700:]))
    with pytest.raises(LogError, match=r"line 701: .*'\(0\.8\) vcan0 030'"):
        for _ in iter_chunks(log, LogSummary(log, ".log"), chunk_frames=128):
            pass
    with pytest.raises(LogError, match=r"line 701: "):
        read_log(log, NODE)


def test_analyze_stamps_are_the_logs_own_to_the_microsecond(tmp_path):
    codec = Codec(NODE)
    log = tmp_path / "stamps.log"
    log.write_text("".join(_speed_line(codec, 0.000123 + 0.001 * k, 1.0) for k in range(50)))
    decoded = read_log(log, NODE)
    want = EPOCH + 0.000123 + 0.001 * np.arange(50)
    assert np.abs(decoded.times["TelemetrySpeed"] - want).max() < 1e-6 / 4
