"""The drive behind the emulated SLCAN adapter, and the drive using an SLCAN adapter, as separate processes.

1. ``pmsm-drive --interface slcan-pty --pty-link PATH``: one stable line on stdout, the symlink made and
   removed, usage errors exit 2 (a path it must not replace exits 1), never a traceback.
2. ``pmsm-host run case2_step --interface slcan --channel PATH --pacing lockstep`` (python-can's ``slcan``
   interface, in this process) against it: every frame bit-identical to the embedded run (but the
   wall-clock McuStatus and Heartbeat), the log decodes, the metrics are the embedded run's.
3. ``pmsm-drive --interface slcan --channel PTY``: the drive as the client of an SLCAN adapter (the
   emulated one, here, in front of a virtual bus the host sits on): the same run, the same frames.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import selectors
import signal
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from firmware_sim.can_node.database import Codec, FrameError
from firmware_sim.slcan import SlcanPtyAdapter
from host.cli.main import main as host_main

REPO = Path(__file__).resolve().parents[1]
PMSM_DRIVE = REPO / ".venv" / "bin" / "pmsm-drive"
CASE2 = REPO / "scenarios" / "case2_step.toml"
START_TIMEOUT_S = 60.0
NOT_REPEATED = {"McuStatus", "Heartbeat", "BenchSync", "BenchSyncDone"}
"""Wall-clock frames: McuStatus carries load figures, a lockstep drive also beats when its host is idle; and
the SYNCs: on the embedded link one SYNC covers several slices (``max_sync_slices``), elsewhere one."""
PTY_LINE = re.compile(r"^slcan-pty: (/dev/pts/\d+)\n$")


class DriveProc:
    """A ``pmsm-drive`` process; ``line`` is the first line of its stdout (or None if it wrote none)."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([str(PMSM_DRIVE), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.line: str | None = None

    def first_line(self, timeout: float = START_TIMEOUT_S) -> str:
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            if not sel.select(timeout):
                self.stop()
                pytest.fail(f"pmsm-drive printed nothing in {timeout} s: {self.proc.stderr.read()[-2000:]}")
        self.line = self.proc.stdout.readline()
        return self.line

    def stop(self) -> tuple[int, str, str]:
        """SIGTERM, then (rc, rest of stdout, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err


@contextlib.contextmanager
def drive_behind_adapter(link: Path, *extra: str) -> Iterator[DriveProc]:
    drive = DriveProc("--interface", "slcan-pty", "--pty-link", str(link), "--pacing", "lockstep", *extra)
    try:
        yield drive
    finally:
        drive.stop()


def run_case2(out: Path, *bus_args: str) -> dict:
    """``pmsm-host run case2_step --controller ptasmsc-v2 ... --json`` in this process → its JSON payload.

    One controller, so the log is ``<out>/run.log`` (the scenario lists several)."""
    buf, errors = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(errors):
        rc = host_main(["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(out), "--json", *bus_args])
    assert rc == 0, errors.getvalue()[-3000:]
    return json.loads(buf.getvalue().strip().splitlines()[-1])


def repeated(log: Path) -> tuple[list[tuple], int]:
    """(id, extended, data, direction) of every frame but the wall-clock ones; and the undecodable count."""
    codec = Codec(1)
    frames, undecodable = [], 0
    for m in can.LogReader(str(log)):
        try:
            decoded = codec.decode(m, e2e=False)
        except FrameError:
            undecodable += 1
            continue
        if decoded is None:
            undecodable += 1
        elif decoded.name not in NOT_REPEATED:
            frames.append((m.arbitration_id, m.is_extended_id, bytes(m.data), m.is_rx))
    return frames, undecodable


def assert_same_run(log: Path, reference: Path) -> int:
    got, bad = repeated(log)
    want, _ = repeated(reference)
    assert bad == 0, f"{bad} frames of {log} do not decode with the DBCs"
    assert len(want) > 2500
    for rx in (False, True):  # each direction in order; how they interleave depends on wall time
        assert [f for f in got if f[3] == rx] == [f for f in want if f[3] == rx], \
            "the drive's frames differ" if rx else "the host's frames differ"
    return len(got)


@pytest.fixture(scope="module")
def embedded(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("slcan-embedded")
    return {"payload": run_case2(out), "log": out / "run.log"}


# --- 1. the command line ------------------------------------------------------------------------------
def test_pmsm_drive_slcan_pty_prints_one_stable_line_and_cleans_its_link_up(tmp_path):
    link = tmp_path / "ttyDRIVE"
    with drive_behind_adapter(link) as drive:
        m = PTY_LINE.match(drive.first_line())
        assert m, f"unexpected stdout line {drive.line!r}"
        assert os.readlink(link) == m.group(1)
        rc, rest, err = drive.stop()
    assert rc == 0, err
    assert rest == "", "stdout carries the one line only"
    assert "Traceback" not in err and "slcan-pty adapter counters" in err
    assert not link.is_symlink(), "the link outlived the drive"


@pytest.mark.parametrize(("args", "rc", "message"), [
    (["--interface", "slcan-pty", "--channel", "vcan0"], 2, "takes no --channel"),
    (["--interface", "slcan-pty", "--bitrate", "83300"], 2, "--bitrate for slcan-pty"),
    (["--interface", "slcan-pty", "--pty-line-rate", "0"], 2, "--pty-line-rate must be > 0"),
    (["--interface", "virtual", "--channel", "x", "--pty-line-rate", "9600"], 2, "only for --interface slcan-pty"),
    (["--interface", "virtual"], 2, "--channel is required"),
    (["--interface", "virtual", "--channel", "x", "--pty-link", "/tmp/x"], 2, "--pty-link, --pty-line-rate are only"),
])
def test_pmsm_drive_slcan_pty_usage_errors(args, rc, message):
    proc = subprocess.run([str(PMSM_DRIVE), *args], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == rc and message in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_pmsm_drive_will_not_replace_a_file_with_its_link(tmp_path):
    keep = tmp_path / "data.txt"
    keep.write_text("mine")
    proc = subprocess.run([str(PMSM_DRIVE), "--interface", "slcan-pty", "--pty-link", str(keep)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 1 and "error: --pty-link" in proc.stderr and "Traceback" not in proc.stderr
    assert keep.read_text() == "mine"


# --- 2. the host through the emulated adapter ---------------------------------------------------
def test_lockstep_run_over_the_emulated_adapter_is_the_embedded_run(tmp_path, embedded):
    link = tmp_path / "ttyDRIVE"
    with drive_behind_adapter(link) as drive:
        assert PTY_LINE.match(drive.first_line())
        payload = run_case2(tmp_path / "out", "--interface", "slcan", "--channel", str(link), "--bitrate", "1000000",
                            "--bus-option", "sleep_after_open=0", "--pacing", "lockstep")
        rc, _, err = drive.stop()
    assert rc == 0 and "Traceback" not in err
    compared = assert_same_run(tmp_path / "out" / "run.log", embedded["log"])
    assert compared > 2500
    counters = json.loads(re.search(r"slcan-pty adapter counters (\{.*\})", err).group(1).replace("'", '"'))
    assert counters["malformed"] + counters["non_ascii"] + counters["overlong"] == 0
    assert counters["overruns"] == 0 and counters["frames_to_bus"] > 600
    # the metrics pmsm-host computed from the slcan log are the embedded run's
    emb = embedded["payload"]["metrics"]
    for key in ("overshoot_pct", "iq_peak_a", "rise_time_s", "settling_time_s"):
        assert payload["metrics"][key] == pytest.approx(emb[key], abs=5e-6), key


# --- 3. the drive as an SLCAN client ---------------------------------------------------------------
def test_pmsm_drive_on_an_slcan_adapter_runs_the_scenario(tmp_path, embedded):
    channel = f"slcan-host-{uuid.uuid4().hex}"
    with SlcanPtyAdapter(can.Bus(interface="virtual", channel=channel), owns_bus=True) as adapter:
        drive = DriveProc("--interface", "slcan", "--channel", adapter.path, "--bitrate", "1000000",
                          "--bus-option", "sleep_after_open=0", "--pacing", "lockstep")
        try:
            # the drive's first heartbeat on the host's bus says it is up
            probe = can.Bus(interface="virtual", channel=channel)
            try:
                beat = Codec(1).frame_id("Heartbeat")
                deadline = time.monotonic() + START_TIMEOUT_S
                while (m := probe.recv(0.5)) is None or m.arbitration_id != beat:
                    assert time.monotonic() < deadline and drive.proc.poll() is None, "no heartbeat from the drive"
            finally:
                probe.shutdown()
            run_case2(tmp_path / "out", "--interface", "virtual", "--channel", channel, "--pacing", "lockstep")
        finally:
            rc, _, err = drive.stop()
        assert rc == 0 and "Traceback" not in err
        assert adapter.engine.counters.bad_input == 0 and adapter.engine.counters.overruns == 0
    assert_same_run(tmp_path / "out" / "run.log", embedded["log"])


@pytest.mark.flaky(reruns=2)  # wall-clock real time or UDP on a shared machine: see pyproject.toml
def test_realtime_run_over_the_emulated_adapter(tmp_path, embedded):
    """Real time: the drive paces itself by the wall clock; the run completes through the adapter.

    The default telemetry (3220 frames/s) keeps python-can's slcan client, which reads the port a byte
    per system call, more than half a core busy; on a loaded machine its setpoints then leave late, so
    the watchdog is 2 s here (docs/slcan.md: lower the telemetry rates for real-time runs over SLCAN).
    Real-time step metrics depend on the machine's load, so only the transport is judged: a complete
    log, every frame decodable, nothing lost by the adapter, and the speed reaching the step's target.
    """
    link = tmp_path / "ttyDRIVE"
    drive = DriveProc("--interface", "slcan-pty", "--pty-link", str(link), "--pacing", "realtime",
                      "--watchdog-ms", "2000")
    try:
        assert PTY_LINE.match(drive.first_line())
        run_case2(tmp_path / "out", "--interface", "slcan", "--channel", str(link),
                  "--bus-option", "sleep_after_open=0", "--pacing", "realtime")
    finally:
        rc, _, err = drive.stop()
    assert rc == 0 and "Traceback" not in err
    meta = json.loads((tmp_path / "out" / "run.log.meta.json").read_text())
    assert meta["complete"] and meta["pacing"] == "realtime"
    frames, undecodable = repeated(tmp_path / "out" / "run.log")
    assert undecodable == 0
    counters = json.loads(re.search(r"slcan-pty adapter counters (\{.*\})", err).group(1).replace("'", '"'))
    assert counters["malformed"] + counters["non_ascii"] + counters["overlong"] == 0
    codec = Codec(1)
    speed_id = codec.frame_id("TelemetrySpeed")
    speeds = [codec.decode(can.Message(arbitration_id=i, data=d, is_extended_id=x), e2e=False).signals["Speed"]
              for i, x, d, rx in frames if rx and i == speed_id and not x]
    assert len(speeds) > 300 and max(speeds) > 195.0
