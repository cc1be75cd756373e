"""Drive and host as separate OS processes on a real SocketCAN interface (vcan), with can-utils.

Skipped (with the reason) unless ``vcan0`` exists; see conftest.py. Run it as CI does::

    docker/with-vcan.sh /work/main/.venv/bin/python -m pytest -q tests/vcan

What is checked
---------------
1. ``pmsm-drive --pacing lockstep`` + ``pmsm-host run scenarios/case2_step.toml --interface socketcan
   --pacing lockstep``: every frame (but the wall-clock ones) is bit-identical to those of the embedded
   default run (``pmsm-host run scenarios/case2_step.toml --json``, run in the same session), and so
   are the metrics.
2. Watchdog, realtime pacing: a host process (a bash script of ``cansend`` calls) enables the drive and
   feeds setpoints and is SIGKILLed; the trip is measured in drive time, to the slice. Lockstep: the
   stall trip (host silent for 1 s of wall time while powered), in wall time.
3. can-utils: ``candump -L`` records the run and ``python -m cantools decode -m 0x1FFFFC1F dbc/drive.dbc``
   decodes that file; ``cansend`` frames built with the DBC codec (E2E CRC, advancing counter) walk
   the CiA 402 states and set a speed that the telemetry shows; ``canplayer`` replays the host-sent
   frames of the run's log into a fresh lockstep drive, which answers with the same telemetry.

The slow parts run in the background from the start of the session (the VM runs Python ~16x and
imports ~60x slower than the host): the drives' imports, the embedded run and the whole vcan run.
The realtime tests come last, when nothing else of the suite runs, on their own vcan lane.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
from vcan_support import (
    IN_VM,
    MARKER_ID,
    PMSM_HOST,
    PYTHON,
    REPO,
    SLOW,
    START_TIMEOUT_S,
    VCAN_CHANNEL,
    WATCHDOG_MS,
    WATCHDOG_TIME_SCALE,
    BusFrame,
    Capture,
    DrivePool,
    Proc,
    ProcRegistry,
    node_filters,
    read_candump,
    record,
)

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import LOG_FRAME_ID_MASK, Codec
from firmware_sim.can_node.e2e import next_counter
from firmware_sim.core import CoreCfg
from firmware_sim.mcu import layout

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(not Path("/sys/class/net", VCAN_CHANNEL).exists(),
                       reason=f"no {VCAN_CHANNEL} interface (/sys/class/net/{VCAN_CHANNEL} missing): "
                       "run through docker/with-vcan.sh or docker/vcan-vm.sh to get one"),
]

CASE2 = REPO / "scenarios" / "case2_step.toml"
RUN_TIMEOUT_S = 900.0 if IN_VM else 300.0

NOT_REPEATED = {"McuStatus", "Heartbeat"}
"""A lockstep run repeats all its frames exactly but these two: McuStatus (wall-clock load figures) and
Heartbeat (a node also beats when its host is idle for 0.1 s of wall time)."""
TELEMETRY = ("TelemetrySpeed", "TelemetryCurrent", "BenchStatus")
RX_COUNTERS = ("RxCrcErrors", "RxCounterErrors", "RxLengthErrors", "RxRangeErrors", "RxUnknownFrames")


# --- helpers -------------------------------------------------------------------------------------
def host_sent_ids(node_id: int) -> set[int]:
    """Frame ids that the DBCs give the Host as sender (at ``node_id``)."""
    codec = Codec(node_id)
    return {codec.frame_id(m.name) for db in (codec.drive_db, codec.bench_db) for m in db.messages
            if "Host" in m.senders}


def id_text(can_id: int) -> str:
    """candump/cansend spelling of an id: 3 hex digits for 11-bit drive ids, 8 for the 29-bit bench ids."""
    return f"{can_id:08X}" if can_id > 0x7FF else f"{can_id:03X}"


def decode(codec: Codec, f: BusFrame):
    msg = can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.can_id > 0x7FF, dlc=len(f.data))
    return codec.decode(msg, e2e=False)


def named(codec: Codec, frames: list[BusFrame]) -> list[tuple[BusFrame, str, dict]]:
    """(frame, message name, signals) of the frames of the codec's node."""
    out = []
    for f in frames:
        d = decode(codec, f)
        if d is not None:
            out.append((f, d.name, d.signals))
    return out


def log_frames(path: Path, node_id: int = 1) -> list[tuple[str, can.Message, dict]]:
    """(name, message, signals) of the frames of one node in a log python-can can read."""
    codec = Codec(node_id)
    out = []
    for m in can.LogReader(str(path)):
        d = codec.decode(m, e2e=False)
        if d is not None:
            out.append((d.name, m, d.signals))
    return out


def snapped_metrics(log_path: Path, sc: object, t0: float) -> dict:
    """The scenario's metrics from a lockstep log, on the exact 1 ms drive-time grid.

    Lockstep stamps are epoch + drive time; python-can's candump writer keeps 6 decimals, so a stamp
    is off its grid by up to 0.5 µs plus float rounding at 1.8e9 s. Snapping (stamp - t0) to whole
    milliseconds removes exactly that and nothing else: the drive sends its telemetry at slice ends.
    """
    from host.analysis.canlog import read_log, series_from_log
    from host.analysis.evaluate import evaluate

    log = read_log(log_path, 1)
    for name, ts in log.times.items():
        log.times[name] = np.round((ts - t0) * 1e3) * 1e-3
    return evaluate(sc, series_from_log(log, 0.0, sc.duration_s))  # type: ignore[attr-defined]


def slice_times(frames: list[tuple[BusFrame, str, dict]]) -> dict[int, float]:
    """Drive time (s, end of its slice) of every TelemetrySpeed frame, keyed by its index in ``frames``.

    After each slice the node sends its cyclic frames in name order, so TelemetrySpeed precedes the
    TelemetryTime of the same slice (every 10th slice); the slices in between are counted, and the
    counts are checked against the stamps (no frame lost).
    """
    speed_idx = [i for i, (_, n, _) in enumerate(frames) if n == "TelemetrySpeed"]
    anchors: dict[int, float] = {}  # position in speed_idx -> drive time
    pos = -1
    for _, n, s in frames:
        if n == "TelemetrySpeed":
            pos += 1
        elif n == "TelemetryTime" and pos >= 0:
            anchors[pos] = s["DriveTimeUs"] * 1e-6
    assert anchors, "no TelemetryTime frame"
    keys = sorted(anchors)
    for a, b in itertools.pairwise(keys):
        assert round((anchors[b] - anchors[a]) * 1e3) == b - a, (
            f"TelemetrySpeed frames lost between drive times {anchors[a]} and {anchors[b]} s")
    out = {}
    for p, i in enumerate(speed_idx):
        ref = min(keys, key=lambda k: abs(k - p))
        out[i] = round(anchors[ref] + (p - ref) * 1e-3, 6)
    return out


class Sender:
    """Frames for one node with E2E counters that continue where a previous host left off."""

    def __init__(self, node_id: int, counters: dict[str, int] | None = None) -> None:
        self.codec = Codec(node_id)
        self.counters = dict(counters or {})

    def encode(self, name: str, **signals: float) -> can.Message:
        if not self.codec.is_protected(name):
            return self.codec.encode(name, **signals)
        c = self.counters.get(name, 0)
        self.counters[name] = next_counter(c)
        return self.codec.encode(name, Counter=c, **signals)  # the codec computes the CRC

    @staticmethod
    def cansend_text(msg: can.Message) -> str:
        return f"{id_text(msg.arbitration_id)}#{bytes(msg.data).hex().upper()}"


def counters_after(log: Path, node_id: int) -> dict[str, int]:
    """Next E2E counter of each protected message after the last one a host sent in ``log``."""
    codec = Codec(node_id)
    last: dict[str, int] = {}
    for name, m, s in log_frames(log, node_id):
        if not m.is_rx and codec.is_protected(name):
            last[name] = int(s["Counter"])
    return {name: next_counter(c) for name, c in last.items()}


# --- the vcan run, in the background from the start ----------------------------------------------
@dataclass
class RunResult:
    host_rc: int
    host_out: str
    host_err: str
    host_wall_s: float
    vcan_log: Path
    capture: Path
    capture_rc: int | None
    emb_payload: dict
    emb_log: Path
    emb_wall_s: float


class RunJob:
    """The embedded default run, and drive (lockstep, vcan0) + candump + ``pmsm-host run`` over vcan.

    Scheduling for the VM's two slow CPUs: the embedded run's process starts with the drives;
    ``pmsm-host`` starts as soon as its drive is ready; once it is on the bus (its imports done, the run
    under way: lockstep keeps about one CPU busy) cantools' decoder starts, and once the host has
    finished, on lanes of their own, the replay and realtime drives (not earlier: their imports would
    starve the lockstep pair past the drive's 1 s wall-time stall window). The run's drive stays up for
    the stall tests.
    """

    def __init__(self, pool: DrivePool, registry: ProcRegistry, work: Path) -> None:
        self.pool, self.registry, self.work = pool, registry, work
        self.decoder: Proc | None = None
        self._result: RunResult | None = None
        self._error: BaseException | None = None
        emb = work / "emb"
        emb.mkdir(exist_ok=True)
        self.emb_log = emb / "run.log"
        self.embedded = registry.add(Proc("host-embedded", [
            PMSM_HOST, "run", CASE2, "--controller", "ptasmsc-v2",
            "--json", "--log", self.emb_log, "--out", emb], work))
        self._thread = threading.Thread(target=self._catch, daemon=True, name="vcan-run-job")
        self._thread.start()

    def result(self) -> RunResult:
        self._thread.join(timeout=RUN_TIMEOUT_S + START_TIMEOUT_S)
        if self._thread.is_alive():
            pytest.fail("the background vcan run did not finish")
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result

    def join(self, timeout: float) -> None:
        self._thread.join(timeout=timeout)

    def _catch(self) -> None:
        try:
            self._result = self._run()
        except BaseException as exc:  # re-raised in the test thread
            self._error = exc

    def _run(self) -> RunResult:
        t0 = time.monotonic()
        drive = self.pool.get("run")
        record("drive 'run': process start to banner (imports, numba tick)", float(drive.ready_s or 0.0))
        channel = drive.spec.channel
        vout = self.work / "vcan"
        vout.mkdir(exist_ok=True)
        capture = Capture(self.registry, channel, self.work / "run_capture.log", filters=node_filters(1)).start()
        host = self.registry.add(Proc("host-run", [
            PMSM_HOST, "run", CASE2, "--controller", "ptasmsc-v2",
            "--interface", "socketcan", "--channel", channel, "--pacing", "lockstep",
            "--log", vout / "run.log", "--out", vout, "--json"], self.work))
        try:
            param_request = Codec(1).frame_id("ParamRequest")
            first = capture.wait_for(lambda f: f.can_id == param_request or not host.running(), RUN_TIMEOUT_S,
                                     raise_on_timeout=False)
            record("pmsm-host run (vcan): process start to its first frame (imports)", host.elapsed())
            if first is not None:
                self.decoder = self.registry.add(Proc("cantools-decode", [
                    PYTHON, "-m", "cantools", "decode", "-m", hex(LOG_FRAME_ID_MASK), REPO / "dbc" / "drive.dbc"],
                    self.work,
                    stdin=subprocess.PIPE))
            host_rc = host.wait(timeout=RUN_TIMEOUT_S)
        finally:
            if host.running():
                host.stop(signal.SIGTERM)
            time.sleep(0.2)
            capture.stop()
            # Only now the drives needed later: started while the vcan host ran, their imports (the realtime
            # one at nice -10) could hold both VM CPUs for more than the run's drive's 1 s wall-time stall
            # window, and the drive tripped on CommandTimeout before the first SYNC (seen with a warm cache).
            if self.pool.lanes.separate:
                self.pool.start("replay")
                self.pool.start("watchdog")
        record("pmsm-host run (vcan): the whole process", host.elapsed())
        emb_rc = self.embedded.wait(timeout=RUN_TIMEOUT_S)
        record("pmsm-host run (embedded default): the whole process", self.embedded.elapsed())
        assert emb_rc == 0, f"the embedded pmsm-host run failed ({emb_rc}): {self.embedded.stderr()[-3000:]}"
        record("vcan run job: drive start to host exit", time.monotonic() - t0)
        return RunResult(host_rc, host.stdout(), host.stderr(), host.elapsed(), vout / "run.log", capture.path,
                         capture.rc, json.loads(self.embedded.stdout().strip().splitlines()[-1]), self.emb_log,
                         self.embedded.elapsed())


@dataclass
class Integration:
    pool: DrivePool
    registry: ProcRegistry
    work: Path
    run: RunJob


@pytest.fixture(scope="session")
def integration(drive_pool: DrivePool, proc_registry: ProcRegistry, vcan_workdir: Path) -> Iterator[Integration]:
    """Starts the vcan run in the background (the drives started with the pool)."""
    job = RunJob(drive_pool, proc_registry, vcan_workdir)
    yield Integration(drive_pool, proc_registry, vcan_workdir, job)
    job.join(timeout=5)


# =================================================================================================
# 1. the scenario over vcan against the embedded default
# =================================================================================================
def test_lockstep_run_over_vcan_matches_the_embedded_default(integration: Integration) -> None:
    from host.analysis.metrics import METRIC_KEYS
    from host.scenario import load_scenario

    res = integration.run.result()
    assert res.host_rc == 0, f"pmsm-host run failed ({res.host_rc}):\n{res.host_err[-3000:]}"
    assert "Traceback" not in res.host_err
    vcan = json.loads(res.host_out.strip().splitlines()[-1])
    emb = res.emb_payload
    assert (vcan["scenario"], vcan["controller"]) == (emb["scenario"], emb["controller"]) == (
        "case2_step", "ptasmsc-v2")
    v_meta = json.loads(Path(f"{res.vcan_log}.meta.json").read_text())
    e_meta = json.loads(Path(f"{res.emb_log}.meta.json").read_text())
    assert v_meta["complete"] and e_meta["complete"] and v_meta["pacing"] == "lockstep"

    # (a) lockstep is deterministic: the very same frames, bit for bit, both directions
    v_frames, e_frames = log_frames(res.vcan_log), log_frames(res.emb_log)

    def repeated(frames: list) -> list[tuple[int, bytes, bool]]:  # SYNCs aside: embedded, one covers several slices
        return [(m.arbitration_id, bytes(m.data), m.is_rx) for n, m, _ in frames
                if n not in NOT_REPEATED and n not in ("BenchSync", "BenchSyncDone")]

    v_rep, e_rep = repeated(v_frames), repeated(e_frames)
    assert len(e_rep) > 2500
    # each direction in order (how the two directions interleave in a log depends on wall time)
    for rx in (False, True):
        assert [x for x in v_rep if x[2] == rx] == [x for x in e_rep if x[2] == rx], \
            "the drive's frames differ" if rx else "the host's frames differ"
    # (the drive-time stamps included: both drives started at drive time 0)
    assert sum(1 for n, _, _ in v_frames if n == "TelemetryTime") > 50
    record("lockstep run: frames compared bit for bit (vcan = embedded)", f"{len(v_rep)}", "")

    # (b) metrics on the drive-time grid: the same arrays, hence the same numbers (tolerance 1e-12
    # relative is only for form; the arrays are identical)
    sc = load_scenario(CASE2)
    v_m = snapped_metrics(res.vcan_log, sc, v_meta["t0"])
    e_m = snapped_metrics(res.emb_log, sc, e_meta["t0"])
    for key in METRIC_KEYS:
        assert (v_m[key] is None) == (e_m[key] is None), key
        if e_m[key] is not None:
            assert v_m[key] == pytest.approx(e_m[key], rel=1e-12, abs=1e-15), key
    # (c) the numbers pmsm-host printed. Amplitudes exact; edge times within 5 µs: the .log keeps
    # 1 µs stamps and t0 full precision, so an interpolated edge moves by a few µs. The window sums
    # (iae, tracking_std, ripples) are not compared here: in HEAD, pmsm-host's analysis takes the t = 0
    # sample and the window-edge samples or not depending on the sub-µs part of the run's epoch
    # (host/analysis/canlog.py series_from_log, see the report), which moves iae by up to 0.1 rad.
    tol = {"overshoot_pct": 1e-9, "iq_peak_a": 1e-9, "rise_time_s": 5e-6, "settling_time_s": 5e-6}
    for key, abs_tol in tol.items():
        assert vcan["metrics"][key] == pytest.approx(emb["metrics"][key], abs=abs_tol), key
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "iq_peak_a", "iae", "tracking_std_rad_s"):
        record(f"metric {key}: printed vcan / printed embedded / drive-time grid",
               f"{vcan['metrics'][key]:.9g} / {emb['metrics'][key]:.9g} / {e_m[key]:.9g}")


# =================================================================================================
# 3a. candump captured the run; cantools decodes the capture
# =================================================================================================
def _cantools_blocks(text: str) -> list[tuple[str, str, dict[str, str]]]:
    """(candump line, message name, {signal: value text}) of cantools decode's multi-line output."""
    blocks = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("(") and line.endswith(" ::") and i + 1 < len(lines) and lines[i + 1].endswith("("):
            name = lines[i + 1][:-1]
            signals = {}
            i += 2
            while i < len(lines) and lines[i] != ")":
                key, _, value = lines[i].strip().rstrip(",").partition(": ")
                signals[key] = value
                i += 1
            blocks.append((line[:-3], name, signals))
        i += 1
    return blocks


def test_candump_capture_inspects_as_the_host_log(integration: Integration) -> None:
    """Issue 16: a can-utils log (``candump -L``) and python-can's log of the same run inspect alike.

    The capture is the bus (with real wall-clock stamps, and the drive's frames from before the host
    started), the host's log what the host saw (stamped with drive time): every message the host logged
    is in the capture at least as often, E2E is clean in both, and both end in the same drive state.
    """
    from host.inspect.inspector import inspect_log
    from host.inspect.report import to_json

    res = integration.run.result()
    captured, logged = to_json(inspect_log(res.capture)), to_json(inspect_log(res.vcan_log))

    def counts(report: dict) -> dict[str, int]:
        return {m["name"]: m["count"] for m in report["messages"] if m["name"]}

    on_bus, in_log = counts(captured), counts(logged)
    assert in_log and all(on_bus.get(name, 0) >= n for name, n in in_log.items()), (on_bus, in_log)
    for report in (captured, logged):
        assert report["e2e"]["judged"] and all(m["verdict"] == "ok" for m in report["e2e"]["messages"])
    assert captured["timeline"]["final"] == logged["timeline"]["final"]


def test_candump_capture_of_the_run_decodes_with_cantools(integration: Integration) -> None:
    res = integration.run.result()
    assert res.capture_rc == 0, "candump did not exit cleanly on SIGINT"
    captured = [f for f in read_candump(res.capture) if f.can_id != MARKER_ID]
    assert captured and {f.channel for f in captured} == {VCAN_CHANNEL}
    # the capture is the bus: the host's frames of its own log are all in it, in the same order
    codec = Codec(1)
    host_ids = host_sent_ids(1)
    logged = [(m.arbitration_id, bytes(m.data)) for _, m, _ in log_frames(res.vcan_log)]
    bus = [(f.can_id, f.data) for f in captured]
    it = iter(bus)
    assert all(x in it for x in [x for x in logged if x[0] in host_ids]), "host frames missing in the capture"
    assert len([x for x in bus if x[0] not in host_ids]) >= len([x for x in logged if x[0] not in host_ids]) > 2500
    record("candump -L capture of the run (node 1 frames)", f"{len(captured)} frames")

    t = time.monotonic()
    dec = integration.run.decoder
    assert dec is not None
    try:
        dec.popen.communicate(input=Path(res.capture).read_bytes(), timeout=600 if IN_VM else 120)
    finally:
        rc = dec.stop()
    assert rc == 0, dec.stderr()
    record("cantools decode of the capture (its import overlapped the run)", time.monotonic() - t)
    by_name: dict[str, list[dict[str, str]]] = {}
    for _, name, signals in _cantools_blocks(dec.stdout()):
        by_name.setdefault(name, []).append(signals)
    n_speed = sum(1 for f in captured if f.can_id == codec.frame_id("TelemetrySpeed"))
    n_beat = sum(1 for f in captured if f.can_id == codec.frame_id("Heartbeat"))
    assert len(by_name.get("TelemetrySpeed", [])) == n_speed > 600
    assert len(by_name.get("Heartbeat", [])) == n_beat > 3

    def value(text: str, unit: str) -> float:
        assert text.endswith(f" {unit}"), text
        return float(text[: -len(unit) - 1])

    speeds = np.array([value(s["Speed"], "rad/s") for s in by_name["TelemetrySpeed"]])
    refs = np.array([value(s["SpeedRef"], "rad/s") for s in by_name["TelemetrySpeed"]])
    assert refs.max() == pytest.approx(200.0, abs=1e-9)
    assert 200.0 < speeds.max() < 203.0, speeds.max()  # this case overshoots by 0.63 %
    held = speeds[refs == 200.0]
    assert held.size >= 590 and np.median(held[-200:]) == pytest.approx(200.0, abs=0.05)
    states = {s["State"] for s in by_name["Heartbeat"]}
    assert {"OperationEnabled", "SwitchOnDisabled"} <= states, states
    assert {s["FaultCode"] for s in by_name["Heartbeat"]} == {"None"}
    assert {s["Controller"] for s in by_name["Heartbeat"]} == {"PTASMSC_V2"}
    iq = np.array([value(s["Iq"], "A") for s in by_name["TelemetryCurrent"]])
    assert 34.0 < iq.max() < 36.0  # the 35 A current limit during the step
    record("cantools: decoded TelemetrySpeed, Heartbeat; peak speed",
           f"{len(by_name['TelemetrySpeed'])}, {len(by_name['Heartbeat'])}; {speeds.max():.3f} rad/s")


# =================================================================================================
# 2b. lockstep stall: the run's drive, a python-can host in this process that falls silent
# =================================================================================================
STALL_S = 1.0  # PacingCfg.stall_timeout_s
IDLE_BEAT_S = 0.1  # PacingCfg.idle_heartbeat_s: a lockstep node checks for a stall this often


@dataclass
class StallRun:
    frames: list[tuple[BusFrame, str, dict]]
    t_enable2: float
    drive_rc: int


@pytest.fixture(scope="session")
def stall_run(integration: Integration) -> StallRun:
    """On the run's lockstep drive after the run: bring-up, 50 slices at 100 rad/s, silence (trip);
    then a fault reset and the bring-up again without SYNC (documents the stall-timer bug)."""
    res = integration.run.result()
    drive = integration.pool.drives["run"]
    assert drive.proc.running(), drive.proc.stderr()
    ch, node = drive.spec.channel, drive.spec.node_id
    sender = Sender(node, counters_after(res.vcan_log, node))  # continue the host's E2E counters
    codec = sender.codec
    done_id, emcy_id = codec.frame_id("BenchSyncDone"), codec.frame_id("Emergency")
    cap = Capture(integration.registry, ch, integration.work / "stall_capture.log", filters=node_filters(node))
    t_enable2 = float("nan")
    try:
        cap.start()
        with can.Bus(interface="socketcan", channel=ch,
                     can_filters=[{"can_id": done_id, "can_mask": 0x1FFFFFFF, "extended": True}]) as bus:
            seq = itertools.count(1)

            def sync(ticks: int = 10) -> None:
                n = next(seq)
                bus.send(sender.encode("BenchSync", Ticks=ticks, Sequence=n))
                deadline = time.monotonic() + 30 * SLOW
                while time.monotonic() < deadline:
                    m = bus.recv(timeout=1.0)
                    if m is not None and codec.decode(m, e2e=False).signals["Sequence"] == n:
                        return
                raise TimeoutError(f"no BenchSyncDone {n}")

            def command(cw: Controlword) -> None:
                bus.send(sender.encode("Command", Controlword=int(cw)))

            command(Controlword.SHUTDOWN)
            command(Controlword.SWITCH_ON)
            sync()
            command(Controlword.ENABLE_OPERATION)
            for _ in range(50):
                bus.send(sender.encode("SpeedSetpoint", SpeedRef=100.0, AccelFeedForward=0))
                sync()
            # silence: the stall trip after 1 s
            cap.wait_for(lambda f: f.can_id == emcy_id, timeout=STALL_S + 30 * SLOW)
            time.sleep(0.3)
            # fault reset, bring-up again without any SYNC; idle for > 1 s by now
            command(Controlword.FAULT_RESET)
            command(Controlword.SHUTDOWN)
            command(Controlword.SWITCH_ON)
            t_enable2 = time.time()
            command(Controlword.ENABLE_OPERATION)
            cap.wait_for(lambda f: f.can_id == emcy_id and f.t > t_enable2 - 0.05
                         and decode(codec, f).signals["FaultCode"] == layout.FAULT_COMMAND_TIMEOUT,
                         timeout=3.0 * SLOW, raise_on_timeout=False)
    finally:
        frames = cap.stop() if cap.proc is not None else []
        rc = drive.stop()  # the replay may need node 1 on a shared vcan0
    return StallRun(named(codec, frames), t_enable2, rc)


def test_lockstep_drive_trips_when_its_host_falls_silent_for_1_s_wall(stall_run: StallRun) -> None:
    frames = stall_run.frames
    assert stall_run.drive_rc == 0
    i_trip = next(i for i, (_, n, _) in enumerate(frames) if n == "Emergency")
    emcy_f, _, emcy = frames[i_trip]
    assert (int(emcy["FaultCode"]), int(emcy["ErrorCode"])) == (layout.FAULT_COMMAND_TIMEOUT, 0x8130)
    beat = next(s for _, n, s in frames[i_trip:] if n == "Heartbeat")
    assert (int(beat["State"]), int(beat["FaultCode"])) == (State.FAULT, layout.FAULT_COMMAND_TIMEOUT)
    assert {k: beat[k] for k in RX_COUNTERS} == dict.fromkeys(RX_COUNTERS, 0)  # counters continued fine
    before = frames[:i_trip]
    speed = [s["Speed"] for _, n, s in before if n == "TelemetrySpeed"]
    assert len(speed) == 51 and abs(speed[-1] - 100.0) < 0.5  # it was running at speed
    # the bridge opened at once and no slice ran after the trip: lockstep time stands still
    assert not [n for _, n, _ in frames[i_trip:] if n == "TelemetrySpeed"]
    last_sync = [f for f, n, _ in before if n == "BenchSync"][-1]
    last_done = [f for f, n, _ in before if n == "BenchSyncDone"][-1]
    from_sync, from_done = emcy_f.t - last_sync.t, emcy_f.t - last_done.t
    margin = 0.5 if IN_VM else 0.25
    record("lockstep stall: last BenchSync on the bus -> Emergency (wall)", from_sync)
    record("lockstep stall: last BenchSyncDone -> Emergency (wall)", from_done)
    # the node cannot have taken the SYNC before it was on the bus: at least the 1 s stall timeout
    assert from_sync >= STALL_S, from_sync
    # it checks every 0.1 s once idle; plus a margin for the scheduler (in the VM: TCG)
    assert from_done <= STALL_S + IDLE_BEAT_S + margin, from_done


def test_lockstep_stall_timer_gives_the_host_1_s_from_power_on(stall_run: StallRun) -> None:
    enables = [f for f, n, s in stall_run.frames if n == "Command"
               and int(s["Controlword"]) == int(Controlword.ENABLE_OPERATION)]
    assert len(enables) == 2
    trips = [f for f, n, s in stall_run.frames if n == "Emergency" and f.t > enables[1].t
             and int(s["FaultCode"]) == layout.FAULT_COMMAND_TIMEOUT]
    if trips:
        record("lockstep: EnableOperation after > 1 s idle -> CommandTimeout (wall)", trips[0].t - enables[1].t)
    assert not trips or trips[0].t - enables[1].t >= STALL_S


# =================================================================================================
# 3b. canplayer replays the host side of the run's log into a fresh lockstep drive
# =================================================================================================
REPLAY_STRETCH = 12.0 if IN_VM else 4.0
"""The log's inter-frame times are scaled by this before canplayer replays it by its time stamps: the
lockstep log runs at 1 ms of drive time per SYNC, faster than a drive slice runs in the VM (~6-10 ms
with its telemetry), and canplayer does not wait for answers. (canplayer -t sends everything at once;
-g is only its polling gap when it follows the stamps, see canplayer -h.)"""


def test_canplayer_replays_the_host_frames_into_a_fresh_drive(integration: Integration) -> None:
    res = integration.run.result()
    pool = integration.pool
    if not pool.lanes.separate and (run := pool.drives.get("run")) is not None and run.proc.running():
        run.stop()  # a shared vcan0: the fresh drive takes node 1 over
    drive = pool.get("replay")
    record("drive 'replay': process start to banner (imports, numba tick)", float(drive.ready_s or 0.0))
    work = integration.work
    original = read_candump(res.vcan_log)
    channels = {f.channel for f in original}
    assert channels == {VCAN_CHANNEL}, channels  # the log-side name of canplayer's assignment
    codec = Codec(1)
    ids = host_sent_ids(1)
    host_frames = [f for f in original if f.can_id in ids]
    assert host_frames and {f.flag for f in host_frames} == {"T"}  # python-can marked them as sent
    t_first = host_frames[0].t
    filtered = work / "host_only.log"
    with open(filtered, "w") as fh:
        for f in host_frames:
            fh.write(f"({t_first + (f.t - t_first) * REPLAY_STRETCH:.6f}) {f.channel} "
                     f"{id_text(f.can_id)}#{f.data.hex().upper()}\n")
    syncs = [decode(codec, f).signals["Sequence"] for f in host_frames if f.can_id == codec.frame_id("BenchSync")]
    span = (host_frames[-1].t - t_first) * REPLAY_STRETCH
    record("canplayer: host frames, SYNCs, stretched span", f"{len(host_frames)}, {len(syncs)}, {span:.1f} s")

    done_id = codec.frame_id("BenchSyncDone")
    cap = Capture(integration.registry, drive.spec.channel, work / "replay_capture.log",
                  filters=node_filters(1)).start()
    t = time.monotonic()
    try:
        player = integration.registry.add(Proc("canplayer", [
            "canplayer", "-I", filtered, f"{drive.spec.channel}={VCAN_CHANNEL}"], work))
        assert player.wait(timeout=span * 3 + 60 * SLOW) == 0, player.stderr()
        cap.wait_for(lambda f: f.can_id == done_id and decode(codec, f).signals["Sequence"] == syncs[-1],
                     timeout=60 * SLOW)
        time.sleep(0.2)
    finally:
        frames = cap.stop()
        drive.stop()
    record("canplayer replay until the drive answered the last SYNC (wall)", time.monotonic() - t)
    replayed = named(codec, frames)
    # no host frame lost on the way: an answer to every replayed SYNC, no receive error
    done = [int(s["Sequence"]) for _, n, s in replayed if n == "BenchSyncDone"]
    assert done == syncs
    beat = [s for _, n, s in replayed if n == "Heartbeat"][-1]
    assert {k: beat[k] for k in RX_COUNTERS} == dict.fromkeys(RX_COUNTERS, 0)
    # the fresh drive answered as the original one did, bit for bit: every frame but the wall-clock ones
    orig = [(f.can_id, f.data) for f in original if f.flag == "R" and (d := decode(codec, f)) is not None
            and d.name not in NOT_REPEATED]
    again = [(f.can_id, f.data) for f, n, _ in replayed if n not in NOT_REPEATED and f.can_id not in ids]
    assert len(orig) > 2500
    assert again == orig
    speed_o = [decode(codec, f).signals for f in original
               if f.can_id == codec.frame_id("TelemetrySpeed") and f.flag == "R"]
    speed_r = [s for _, n, s in replayed if n == "TelemetrySpeed"]
    final = [s["Speed"] for s in speed_r if s["SpeedRef"] == 200.0][-1]
    os_r = (max(s["Speed"] for s in speed_r) - 200.0) / 2.0
    os_o = (max(s["Speed"] for s in speed_o) - 200.0) / 2.0
    assert final == pytest.approx(200.0, abs=0.05)
    assert os_r == pytest.approx(os_o, abs=1e-9)
    record("canplayer replay: final speed; overshoot replay / original",
           f"{final:.3f} rad/s; {os_r:.3f} % / {os_o:.3f} %")


# =================================================================================================
# realtime drive: cansend bring-up and setpoints from a host script, which is then killed (watchdog)
# =================================================================================================
WD_SPEED = 100.0
WD_FEED_SLEEP_S = 0.1
"""Wall seconds between the host script's cansend setpoints (plus the cansend process itself, 0.05-0.5 s
in the VM): well inside the watchdog's 100 ms of drive time = 5 s of wall time at the VM's time scale."""

HOST_SCRIPT = r"""#!/bin/bash
# A minimal host made of can-utils: CiA 402 bring-up, then a SpeedSetpoint every ~0.1 s, forever.
# The frames were built with the DBC codec (E2E CRC, counter 0..14 advancing, so the 15 setpoints
# cycle seamlessly).
set -u
CH=$1
cansend "$CH" "$2"; echo "Shutdown"; sleep 0.05
cansend "$CH" "$3"; echo "SwitchOn"; sleep 0.05
cansend "$CH" "$4"; echo "EnableOperation"
shift 4
SP=("$@")
i=0
while :; do
    cansend "$CH" "${SP[$((i % ${#SP[@]}))]}"
    echo "fed $i"
    i=$((i + 1))
    sleep @SLEEP@
done
"""


@dataclass
class RealtimeRun:
    channel: str
    node: int
    bring_up: list[tuple[str, str]]
    feeds: list[str]
    frames: list[tuple[BusFrame, str, dict]]
    t_kill: float
    t_host: float
    t_enabled: float
    t_stopped: float
    host_rc: int


@pytest.fixture(scope="session")
def realtime_run(integration: Integration) -> RealtimeRun:
    """The realtime drive under a cansend host script: enabled, at speed, then the script is killed."""
    # last in the session: the realtime drive has the CPUs to itself (the others are done and stopped)
    drive = integration.pool.get("watchdog")  # realtime, running slices
    record("drive 'watchdog' (realtime): process start to banner", float(drive.ready_s or 0.0))
    ch, node = drive.spec.channel, drive.spec.node_id
    codec = Codec(node)
    work = integration.work
    ids = {name: codec.frame_id(name) for name in ("Heartbeat", "TelemetrySpeed", "Emergency", "McuStatus")}
    sender = Sender(node)
    bring_up = [(what, Sender.cansend_text(sender.encode("Command", Controlword=int(cw)))) for what, cw in
                (("Shutdown", Controlword.SHUTDOWN), ("SwitchOn", Controlword.SWITCH_ON),
                 ("EnableOperation", Controlword.ENABLE_OPERATION))]
    feeds = [Sender.cansend_text(sender.encode("SpeedSetpoint", SpeedRef=WD_SPEED, AccelFeedForward=0))
             for _ in range(15)]
    script = work / "cansend_host.sh"
    script.write_text(HOST_SCRIPT.replace("@SLEEP@", f"{WD_FEED_SLEEP_S:g}"))
    script.chmod(0o755)

    def beat_state(st: int) -> Callable[[BusFrame], bool]:
        return lambda f: f.can_id == ids["Heartbeat"] and decode(codec, f).signals["State"] == st

    cap = Capture(integration.registry, ch, work / "realtime_capture.log", filters=node_filters(node)).start()
    # a McuStatus (every 100 slices) before the host starts: the LateSlices baseline
    cap.wait_for(lambda f: f.can_id == ids["McuStatus"], timeout=0.1 / WATCHDOG_TIME_SCALE * 2 + 30 * SLOW)
    t_host = time.time()
    host = integration.registry.add(Proc("host-cansend", ["bash", script, ch, *(t for _, t in bring_up), *feeds],
                                         work))
    try:
        enabled = cap.wait_for(beat_state(State.OPERATION_ENABLED), timeout=60 * SLOW)
        at_speed = cap.wait_for(lambda f: f.t > enabled.t and f.can_id == ids["TelemetrySpeed"]
                                and decode(codec, f).signals["Speed"] >= WD_SPEED - 0.5, timeout=60 * SLOW)
        # feed a while at speed (20 ms of drive time and at least 5 more setpoints), then kill the host
        settle = at_speed.t + 0.02 / WATCHDOG_TIME_SCALE
        fed = host.stdout().count("fed ")
        deadline = time.monotonic() + 60 * SLOW
        while (time.time() < settle or host.stdout().count("fed ") < fed + 5) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert host.running(), f"the cansend host script stopped: {host.stderr()}"
        assert not [f for f in cap.poll() + cap.frames if f.can_id == ids["Emergency"]], \
            "the drive tripped while its host was still feeding it"
        t_kill = time.time()
        os.killpg(host.pid, signal.SIGKILL)  # the script and a cansend it may be running: its own group
        host_rc = host.wait(timeout=30)
        cap.wait_for(lambda f: f.can_id == ids["Emergency"], timeout=3 * WATCHDOG_MS / 1e3 / WATCHDOG_TIME_SCALE
                     + 30 * SLOW)
        stopped = cap.wait_for(beat_state(State.FAULT), timeout=60 * SLOW)
        # one McuStatus after the stop, for the LateSlices count over the whole window
        cap.wait_for(lambda f: f.can_id == ids["McuStatus"] and f.t > stopped.t,
                     timeout=0.1 / WATCHDOG_TIME_SCALE * 2 + 30 * SLOW)
    finally:
        if host.running():
            os.killpg(host.pid, signal.SIGKILL)
            host.wait(timeout=30)
        frames = cap.stop()
        drive.stop()
    return RealtimeRun(ch, node, bring_up, feeds, named(codec, frames), t_kill, t_host, enabled.t, stopped.t,
                       host_rc)


def test_cansend_frames_from_the_dbc_enable_a_realtime_drive_and_set_its_speed(realtime_run: RealtimeRun) -> None:
    r = realtime_run
    frames = r.frames
    i_trip = next(i for i, (_, n, _) in enumerate(frames) if n == "Emergency")
    before = frames[:i_trip]
    # the frames on the bus are the ones cansend was given (built with the DBC codec: CRC, counter)
    on_bus = [Sender.cansend_text(can.Message(arbitration_id=f.can_id, data=f.data))
              for f, n, _ in before if n in ("Command", "SpeedSetpoint")]
    assert on_bus[:3] == [t for _, t in r.bring_up]
    assert on_bus[3:18] == r.feeds[: len(on_bus[3:18])] and len(on_bus) >= 3 + 5
    # the drive walked the CiA 402 states on the three commands (a heartbeat on each change)
    states = [int(s["State"]) for _, n, s in before if n == "Heartbeat"]
    walk = [st for i, st in enumerate(states) if i == 0 or st != states[i - 1]]
    assert walk == [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                    State.OPERATION_ENABLED], walk
    # and found nothing wrong in any frame: the heartbeat sent at the trip counts them all
    trip_beat = next(s for _, n, s in frames[i_trip:] if n == "Heartbeat")
    assert {k: trip_beat[k] for k in RX_COUNTERS} == dict.fromkeys(RX_COUNTERS, 0)
    # telemetry: the reference as sent, the speed there and settled while the host fed it
    speed = [s for f, n, s in before if n == "TelemetrySpeed" and f.t > r.t_enabled]
    assert speed[-1]["SpeedRef"] == pytest.approx(WD_SPEED, abs=1e-6)
    tail = np.array([s["Speed"] for s in speed[-20:]])
    assert np.all(np.abs(tail - WD_SPEED) < 0.5), tail
    record("cansend host: speed before the kill (last 20 slices)",
           f"{tail.min():.3f}..{tail.max():.3f} rad/s (ref {WD_SPEED:g})", "")


def test_watchdog_stops_the_drive_after_its_host_is_killed(realtime_run: RealtimeRun) -> None:
    r = realtime_run
    nf = r.frames
    assert r.host_rc == -signal.SIGKILL
    times = slice_times(nf)
    # the last frame that fed the watchdog (SpeedSetpoint or Command) on the bus
    i_feed = max(i for i, (_, n, _) in enumerate(nf) if n in ("SpeedSetpoint", "Command"))
    feed_f = nf[i_feed][0]
    assert feed_f.t <= r.t_kill + 0.05
    # drive time of the last slice whose telemetry was on the bus before it: the node took the frame
    # at the end of that slice or (it arrived while the next slice ran) at the end of the next one
    t_before = max(times[i] for i in times if i < i_feed)
    i_emcy = next(i for i, (_, n, _) in enumerate(nf) if n == "Emergency")
    emcy_f, _, emcy = nf[i_emcy]
    assert (int(emcy["FaultCode"]), int(emcy["ErrorCode"])) == (layout.FAULT_COMMAND_TIMEOUT, 0x8130)
    # the trip is raised in the supervision after a slice, before that slice's telemetry goes out
    t_trip = times[min(i for i in times if i > i_emcy)]
    beat = next(s for _, n, s in nf[i_emcy:] if n == "Heartbeat")
    assert (int(beat["State"]), int(beat["FaultCode"])) == (State.FAULT_REACTION_ACTIVE,
                                                            layout.FAULT_COMMAND_TIMEOUT)
    i_stop = next(i for i, (_, n, s) in enumerate(nf) if i > i_emcy and n == "Heartbeat"
                  and int(s["State"]) == State.FAULT)
    t_stop = times[min(i for i in times if i > i_stop)]  # as the trip: that slice's telemetry follows
    speed_at_feed = [s["Speed"] for i, (_, n, s) in enumerate(nf) if n == "TelemetrySpeed" and i < i_feed][-1]
    speed_at_stop = next(s["Speed"] for i, (_, n, s) in enumerate(nf) if n == "TelemetrySpeed" and i > i_stop)

    expiry_ms = (t_trip - t_before) * 1e3
    stop_ms = (t_stop - t_trip) * 1e3
    wall_feed_to_trip = emcy_f.t - feed_f.t
    record("watchdog: configured timeout, time scale", f"{WATCHDOG_MS:g} ms of drive time, {WATCHDOG_TIME_SCALE:g}")
    record("watchdog: last feed -> CommandTimeout trip (drive time)", f"{expiry_ms:.1f} ms")
    record("watchdog: Emergency.DriveTimeMs - trip slice", f"{emcy['DriveTimeMs'] - t_trip * 1e3:+.0f} ms")
    record("watchdog: trip -> standstill, bridge open (drive time)",
           f"{stop_ms:.1f} ms from {speed_at_feed:.2f} rad/s (then {speed_at_stop:.3f} rad/s)")
    record("watchdog: last feed -> Emergency / kill -> Emergency (wall)",
           f"{wall_feed_to_trip:.3f} s / {emcy_f.t - r.t_kill:.3f} s")

    # expiry: more than the timeout (the check is strict), at most two slices more: one because it is
    # checked after each slice, one for a frame taken at the end of the slice running when it came
    assert WATCHDOG_MS < expiry_ms <= WATCHDOG_MS + 2.0 + 1e-6, expiry_ms
    # the Emergency's own stamp: the trip slice (HEAD's int() truncation may give 1 ms less)
    assert -1 <= emcy["DriveTimeMs"] - round(t_trip * 1e3) <= 0
    # the watchdog counts drive time, not wall time: the trip took (timeout / time scale) of wall time
    assert wall_feed_to_trip >= 0.9 * (WATCHDOG_MS - 1.0) / 1e3 / WATCHDOG_TIME_SCALE, wall_feed_to_trip
    # fault reaction (docs/protocol.md): the quick-stop ramp (2000 rad/s^2) with its soft landing to zero,
    # the standstill dwell (0x0007), then the bridge opens
    ramp_ms = abs(speed_at_feed) / 2000.0 * 1e3
    landing_ms, dwell_ms = CoreCfg().landing_s * 1e3, CoreCfg().quick_stop_dwell_s * 1e3
    # (+30 ms: "standstill" is a measured |speed| < 1 rad/s, from the encoder, after the ramp's end)
    assert ramp_ms + dwell_ms - 1.0 <= stop_ms <= ramp_ms + landing_ms + dwell_ms + 30.0, (stop_ms, ramp_ms)
    assert abs(speed_at_stop) < 1.0
    # the drive kept up with the wall clock over the whole window (realtime pacing)
    mcu = [(f.t, s) for f, n, s in nf if n == "McuStatus"]
    before = [s for t, s in mcu if t < r.t_enabled]
    after = [s for t, s in mcu if t > r.t_stopped]
    assert before and after
    late = after[0]["LateSlices"] - before[-1]["LateSlices"]
    slices = round((t_stop - min(times.values())) * 1e3)
    # ... and over the window as a whole: drive time / wall time from the TelemetryTime stamps
    tt = [(f.t, s["DriveTimeUs"] * 1e-6) for f, n, s in nf if n == "TelemetryTime"]
    rate = (tt[-1][1] - tt[0][1]) / (tt[-1][0] - tt[0][0])
    # slice to slice: the telemetry of each slice on the bus, against the 1 ms / time-scale schedule
    period = 1e-3 / WATCHDOG_TIME_SCALE
    record("realtime drive: late slices in the window (McuStatus.LateSlices)", f"{late} of {slices}")
    record("realtime drive: drive time / wall time over the window",
           f"{rate:.5f} (time scale {WATCHDOG_TIME_SCALE:g})")
    for label, t_a, t_b in (("idle, before the host", 0.0, r.t_host), ("host feeding", r.t_enabled, r.t_kill)):
        sent = np.array([f.t for f, n, _ in nf if n == "TelemetrySpeed" and t_a <= f.t <= t_b])
        gaps = np.diff(sent)
        if gaps.size:
            record(f"realtime drive, {label}: slice gaps median / max / > 1.5 periods",
                   f"{np.median(gaps) * 1e3:.1f} / {gaps.max() * 1e3:.1f} ms / {(gaps > 1.5 * period).sum()}"
                   f" of {gaps.size}")
    # It kept up: over the window, drive time advanced at the time scale (a resync, after falling more
    # than 10 slices behind, would lose drive time; a drive too slow for its time scale shows most
    # slices late and a lower rate: 420 of 505 late at 0.05 in the VM). Single slices do start more
    # than half a period late, 2-10 % of them in the VM even when nothing else of the suite runs:
    # stalls of 80-260 ms of the whole guest (not the drive's GC: as many with gc disabled), after
    # which the node catches up. Hence the loose bound on LateSlices and the tight one on the rate.
    assert rate == pytest.approx(WATCHDOG_TIME_SCALE, rel=0.01)
    assert late <= max(2, 0.25 * slices), late
