"""Drive and host as two OS processes on python-can's ``udp_multicast`` interface.

udp_multicast is real IP multicast: outside a private network namespace it would leave the machine.
Everything that opens a udp_multicast bus therefore runs inside ``unshare -n`` (``-rn`` when not root),
in a namespace that has only ``lo``, with multicast on and 224.0.0.0/4 routed to it. The test skips
(with the reason) where unshare is missing or not permitted.

Checked: the lockstep run over udp_multicast gives the frames and the metrics of the embedded run (the
interface hands each bus its own frames back; node and supervisor must ignore them), and
``python -m can.player`` replays the host side of that log to a second drive process, which answers with
the same telemetry (recorded by ``python -m can.logger``).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import can
import pytest

from firmware_sim.can_node.database import Codec
from firmware_sim.testing import netns

pytestmark = pytest.mark.netns

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
CASE2 = REPO / "scenarios" / "case2_step.toml"
GROUP = "239.74.163.2"

NETNS_SETUP = netns.PROLOGUE + r"""
PIDS=""
trap 'for p in $PIDS; do kill -TERM "$p" 2>/dev/null; done' EXIT

start_drive() {  # $1: stderr file; returns once the node has opened its bus
    # no --duration: with it pmsm-drive outlives SIGTERM until the duration is over (see test_run_cli)
    timeout -s TERM 120 "$BIN/pmsm-drive" --interface udp_multicast --channel "$GROUP" --pacing lockstep \
        2> "$1" &
    DRIVE_PID=$!
    PIDS="$PIDS $DRIVE_PID"
    for _ in $(seq 1 600); do
        grep -q "pmsm-drive: node" "$1" && return 0
        kill -0 "$DRIVE_PID" 2>/dev/null || return 1
        sleep 0.05
    done
    return 1
}

stop_drive() {  # $1: file for its exit status
    kill -TERM "$DRIVE_PID" 2>/dev/null
    wait "$DRIVE_PID"
    echo $? > "$1"
}
"""

# 1. a drive process and a host process
RUN_SCRIPT = NETNS_SETUP + r"""
start_drive "$WORK/drive.err" || { echo "drive did not start" >&2; cat "$WORK/drive.err" >&2; exit 98; }
timeout -s INT 240 "$BIN/pmsm-host" run "$SCENARIO" --controller ptasmsc-v2 --interface udp_multicast \
    --channel "$GROUP" --json \
    --out "$WORK/udp" > "$WORK/host.out" 2> "$WORK/host.err"
echo $? > "$WORK/host.rc"
stop_drive "$WORK/drive.rc"
"""

# 2. python -m can.player replays host frames to a fresh drive process; python -m can.logger records.
# A background job of a script ignores SIGINT, which can.logger needs to close its file: the wrapper
# gives it the default handler back.
LOGGER = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "sys.argv = ['can.logger', *sys.argv[1:]]; runpy.run_module('can.logger', run_name='__main__')")
REPLAY_SCRIPT = NETNS_SETUP + r"""
timeout -s INT 120 "$BIN/python" -c "$LOGGER" -i udp_multicast -c "$GROUP" -f "$WORK/replay.log" \
    > /dev/null 2> "$WORK/logger.err" &
LOGGER_PID=$!
PIDS="$PIDS $LOGGER_PID"
# the logger prints nothing to wait for; it imports only python-can and is listening long before the
# drive (numba, cantools) reports ready
start_drive "$WORK/drive2.err" || { echo "second drive did not start" >&2; cat "$WORK/drive2.err" >&2; exit 98; }
kill -0 "$LOGGER_PID" || { echo "logger died" >&2; cat "$WORK/logger.err" >&2; exit 99; }
timeout -s TERM 120 "$BIN/python" -m can.player -i udp_multicast -c "$GROUP" --ignore-timestamps -g 0.003 \
    "$WORK/host_only.log" > /dev/null 2> "$WORK/player.err"
echo $? > "$WORK/player.rc"
sleep 0.5
kill -INT "$LOGGER_PID"
wait "$LOGGER_PID"
echo $? > "$WORK/logger.rc"
stop_drive "$WORK/drive2.rc"
"""


def _deterministic(path: Path) -> list[tuple]:
    """Frames a lockstep run repeats exactly (not McuStatus's wall-clock load, not the idle heartbeats)."""
    codec = Codec(1)
    out = []
    for m in can.LogReader(str(path)):
        name = codec.decode(m, e2e=False).name
        # and not the SYNCs: on the embedded link one covers several slices (max_sync_slices), here one
        if name not in ("McuStatus", "Heartbeat", "BenchSync", "BenchSyncDone"):
            out.append((m.arbitration_id, bytes(m.data), m.is_rx))
    return out


def _analyze(log: Path, t0: float) -> dict:
    """``pmsm-host analyze`` with the time origin moved half a slice earlier.

    With the meta file's t0 the analysis keeps or drops the samples at t0 and t0 + duration depending on
    the sub-µs part of the run's wall-clock epoch (the bug test_supervisor shows), so two runs with the
    same frames can get different metrics. Half a slice away from the samples the selection is the
    same for every run: slice ends k = 1..n, at t = k·1 ms - 0.5 ms.
    """
    proc = subprocess.run([str(BIN / "pmsm-host"), "analyze", str(log), "--t0", repr(t0 - 0.0005), "--json",
                           "--out", str(log.parent / "analyzed")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _in_netns(script: str, env: dict, cwd: Path, timeout: float = 300) -> None:
    try:
        proc = netns.run_script(script, env, cwd, timeout)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"network-namespace script timed out: {exc.stdout}\n{exc.stderr}") from None
    assert proc.returncode == 0, f"network-namespace script failed ({proc.returncode}): {proc.stdout}\n{proc.stderr}"


def _by_slice(path: Path, rx_only: bool) -> dict[int, list[tuple]]:
    """The drive's telemetry of each lockstep slice, keyed by the BenchSyncDone sequence that closes it.

    A slice is kept only if the frames around it are all there (the SyncDone before and after), so a
    recorder that drops frames loses whole slices, never mixes two.
    """
    codec = Codec(1)
    telemetry = {codec.frame_id(n) for n in ("TelemetrySpeed", "TelemetryCurrent", "BenchStatus")}
    done_id = codec.frame_id("BenchSyncDone")
    out: dict[int, list[tuple]] = {}
    current: list[tuple] = []
    previous: int | None = None
    for m in can.LogReader(str(path)):
        if rx_only and not m.is_rx:
            continue
        if m.arbitration_id == done_id:
            seq = int(codec.decode(m, e2e=False).signals["Sequence"])
            if previous is not None and seq == previous + 1:
                out[seq] = current
            previous, current = seq, []
        elif m.arbitration_id in telemetry:
            current.append((m.arbitration_id, bytes(m.data)))
    return out


def test_drive_and_host_processes_over_udp_multicast(private_netns, tmp_path):
    env = {**os.environ, "BIN": str(BIN), "GROUP": GROUP, "SCENARIO": str(CASE2), "WORK": str(tmp_path),
           "LOGGER": LOGGER}
    # the embedded run to compare with (virtual bus, in this namespace) while the processes run in theirs
    embedded = subprocess.Popen([str(BIN / "pmsm-host"), "run", str(CASE2), "--controller", "ptasmsc-v2", "--json",
                                 "--out", str(tmp_path / "emb")],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _in_netns(RUN_SCRIPT, env, tmp_path)
    finally:
        emb_out, emb_err = embedded.communicate(timeout=300)
    assert embedded.returncode == 0, emb_err
    host_err = (tmp_path / "host.err").read_text()
    assert (tmp_path / "host.rc").read_text().strip() == "0", host_err
    assert "Traceback" not in host_err
    assert (tmp_path / "drive.rc").read_text().strip() == "0", (tmp_path / "drive.err").read_text()

    udp = json.loads((tmp_path / "host.out").read_text().strip().splitlines()[-1])
    emb = json.loads(emb_out.strip().splitlines()[-1])
    assert list(udp) == ["scenario", "controller", "metrics"] and list(udp["metrics"]) == list(emb["metrics"])

    udp_log, emb_log = tmp_path / "udp" / "run.log", tmp_path / "emb" / "run.log"
    # lockstep over UDP: the very frames of the embedded run, none lost, none doubled by the echo
    assert _deterministic(udp_log) == _deterministic(emb_log)
    # and therefore the same metrics (analysed on the same time origin)
    udp_meta = json.loads((udp_log.parent / "run.log.meta.json").read_text())
    emb_meta = json.loads((emb_log.parent / "run.log.meta.json").read_text())
    assert udp_meta["complete"] and emb_meta["complete"]
    got, want = _analyze(udp_log, udp_meta["t0"]), _analyze(emb_log, emb_meta["t0"])
    # same frames, so the same metrics, up to the 1 µs jitter of the log's own stamps (a run whose epoch
    # ends in half a µs stamps its slices 1 µs apart at random: see test_supervisor's epoch tests)
    for key, value in want["metrics"].items():
        if value is None:
            assert got["metrics"][key] is None, key
        else:
            assert got["metrics"][key] == pytest.approx(value, rel=1e-4, abs=2e-6), key
    # the numbers the two hosts printed; iae is left out, it depends on the sub-µs part of each run's
    # wall-clock epoch (the t0 bug shown by test_supervisor)
    for key, value in emb["metrics"].items():
        if key != "iae":
            assert (udp["metrics"][key] is None) == (value is None), key
            if value is not None:
                assert udp["metrics"][key] == pytest.approx(value, rel=1e-3, abs=1e-5), key

    # 2. replay the host side of the run, up to its quick stop, to a fresh drive
    codec = Codec(1)
    host_only = tmp_path / "host_only.log"
    writer = can.Logger(str(host_only), channel="udp")
    for m in list(can.LogReader(str(udp_log))):
        if m.is_rx:
            continue
        d = codec.decode(m, e2e=False)
        if d.name == "Command" and d.signals["Controlword"] == 0x02:
            break
        writer.on_message_received(m)
    writer.stop()
    _in_netns(REPLAY_SCRIPT, env, tmp_path)
    assert (tmp_path / "player.rc").read_text().strip() == "0", (tmp_path / "player.err").read_text()
    # 130: timeout(1) hands on the SIGINT and reports it; the logger itself closed its file (checked below)
    assert (tmp_path / "logger.rc").read_text().strip() in ("0", "130"), (tmp_path / "logger.err").read_text()
    replay_lines = (tmp_path / "replay.log").read_text().splitlines()
    assert len(list(can.LogReader(str(tmp_path / "replay.log")))) == len(replay_lines) > 1000
    # can.player has no flow control and UDP drops datagrams when a process falls behind (this machine
    # may be busy), so a replay over udp_multicast is not guaranteed to be frame-exact; that is proven
    # in-process in test_interop. Here: the replay really drives the second process, it answers (almost)
    # every SYNC, the slices up to the first loss equal the original ones exactly, and it follows the
    # setpoint to 200 rad/s.
    original = _by_slice(udp_log, rx_only=True)
    replayed = _by_slice(tmp_path / "replay.log", rx_only=False)
    syncs = sum(1 for m in can.LogReader(str(host_only)) if m.arbitration_id == codec.frame_id("BenchSync"))
    answered = sum(1 for m in can.LogReader(str(tmp_path / "replay.log"))
                   if m.arbitration_id == codec.frame_id("BenchSyncDone"))
    exact = sum(replayed[s] == original.get(s) for s in replayed)
    first_loss = min((s for s in range(min(replayed), max(replayed) + 1) if s not in replayed),
                     default=max(replayed) + 1)
    print(f"replay: {answered} of {syncs} SYNCs answered, {exact} of {len(replayed)} recorded slices identical, "
          f"first loss at slice {first_loss}")
    assert syncs > 550 and answered >= 0.8 * syncs
    before = [s for s in replayed if s < first_loss]
    assert before and all(replayed[s] == original[s] for s in before)
    speeds = [codec.decode(m, e2e=False).signals["Speed"] for m in can.LogReader(str(tmp_path / "replay.log"))
              if m.arbitration_id == codec.frame_id("TelemetrySpeed")]
    assert max(speeds) > 199.0 and abs(speeds[-1] - 200.0) < 1.0
