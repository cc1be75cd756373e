"""The ``pmsm_drive`` pytest plugin, exercised as a user would: through pytest's ``pytester``.

The inner sessions run in this process (``runpytest`` in-process), so after them this test can check that
no drive thread, tap thread or virtual bus channel is left behind.
"""

from __future__ import annotations

import importlib.metadata
import re
import threading
from pathlib import Path

import can.interfaces.virtual
import pytest

pytest_plugins = ("pytester",)

USER_TEST = '''
import can
from firmware_sim.can_node import Codec
from firmware_sim.can_node.cia402 import Controlword, State


def bring_up(drive, bus, codec):
    for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        bus.send(codec.encode("Command", Controlword=int(cw)))
        drive.advance(0.002)


def test_spins(pmsm_drive):
    drive = pmsm_drive(node_id=3)
    __import__("pathlib").Path(__import__("os").environ["PMSM_CHANNEL_FILE"]).write_text(drive.bus_kwargs["channel"])
    bus = can.Bus(**drive.bus_kwargs)
    codec = Codec(3)
    bring_up(drive, bus, codec)
    for _ in range(40):
        bus.send(codec.encode("SpeedSetpoint", SpeedRef=SPEED, AccelFeedForward=0.0))
        bus.send(codec.encode("Command", Controlword=int(Controlword.ENABLE_OPERATION)))
        drive.advance(0.010)
    bus.shutdown()
    assert drive.state == State.OPERATION_ENABLED
    assert drive.truth().speed == __import__("pytest").approx(EXPECT, abs=3.0)
'''


@pytest.fixture(autouse=True)
def _channel_file(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PMSM_CHANNEL_FILE", str(pytester.path / "channel.txt"))


def _user_test(pytester: pytest.Pytester, speed: float, expect: float) -> None:
    pytester.makepyfile(test_user=USER_TEST.replace("SPEED", repr(speed)).replace("EXPECT", repr(expect)))


def _leftovers(channel: str) -> list[str]:
    threads = [t.name for t in threading.enumerate() if t.name.startswith("pmsm-") or "Notifier" in t.name
               or t.name.startswith("can.notifier")]
    return threads + ([f"virtual channel {channel}"] if channel in can.interfaces.virtual.channels else [])


def test_entry_point_registers_the_plugin():
    points = importlib.metadata.entry_points(group="pytest11")
    assert any(p.name == "pmsm_drive" and p.value == "host.testing.plugin" for p in points)


def test_a_passing_user_test(pytester: pytest.Pytester):
    _user_test(pytester, speed=60.0, expect=60.0)
    result = pytester.runpytest("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
    assert "pmsm-drive frames" not in result.stdout.str()
    channel = (pytester.path / "channel.txt").read_text()
    assert _leftovers(channel) == []


def test_a_failing_user_test_reports_the_frame_tail_and_leaks_nothing(pytester: pytest.Pytester):
    _user_test(pytester, speed=60.0, expect=200.0)  # the drive reaches 60 rad/s, the test wants 200
    result = pytester.runpytest("-q", "-p", "no:cacheprovider", "--pmsm-tail", "25")
    result.assert_outcomes(failed=1)
    out = result.stdout.str()
    assert "pmsm-drive frames" in out
    tail = out[out.index("pmsm-drive frames"):]
    lines = re.findall(r"^\(\d+\.\d{6}\) pmsm-test-\S+ [0-9A-F]{3,8}#[0-9A-F]*  ; node 3 (\w+)", tail, re.M)
    assert len(lines) == 25
    assert {"TelemetrySpeed", "BenchSyncDone"} <= set(lines)
    assert re.search(r"last 25 of \d+ frames on the bus", tail)
    channel = (pytester.path / "channel.txt").read_text()
    assert _leftovers(channel) == []


def test_an_error_inside_the_test_still_stops_every_drive(pytester: pytest.Pytester):
    pytester.makepyfile(test_user='''
def test_three_then_crash(pmsm_drive):
    drives = [pmsm_drive(node_id=n, pacing=p) for n, p in ((1, "lockstep"), (2, "realtime"), (4, "lockstep"))]
    __import__("pathlib").Path(__import__("os").environ["PMSM_CHANNEL_FILE"]).write_text(drives[0].bus_kwargs["channel"])
    drives[0].advance(0.05)
    raise RuntimeError("the code under test crashed")
''')
    result = pytester.runpytest("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    assert "pmsm-drive frames" in result.stdout.str()
    channel = (pytester.path / "channel.txt").read_text()
    assert _leftovers(channel) == []


def test_usage_errors_are_clear(pytester: pytest.Pytester):
    pytester.makepyfile(test_user='''
import pytest
from host.testing import RigError


def test_usage(pmsm_drive):
    drive = pmsm_drive(node_id=1, pacing="realtime")
    with pytest.raises(RigError, match="lockstep"):
        drive.advance(0.01)
    with pytest.raises(RigError, match="already running"):
        pmsm_drive(node_id=1)
    lock = pmsm_drive(node_id=2)
    with pytest.raises(RigError, match="whole number of 1 ms slices"):
        lock.advance(0.0005)
''')
    pytester.runpytest("-q", "-p", "no:cacheprovider").assert_outcomes(passed=1)


def test_the_ten_line_test_of_docs_testing_md_passes_as_written(pytester: pytest.Pytester):
    text = (Path(__file__).resolve().parents[1] / "docs" / "testing.md").read_text()
    block = re.search(r"## The 10-line test\s+```python\n(.*?)```", text, re.S).group(1)
    assert len([line for line in block.splitlines() if line.strip()]) <= 11  # imports + a 10-line test
    pytester.makepyfile(test_readme=block)
    pytester.runpytest("-q", "-p", "no:cacheprovider").assert_outcomes(passed=1)
