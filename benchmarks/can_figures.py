"""Figures of the drive on a CAN bus, in real time: slice load, command latency, memory.

    python benchmarks/can_figures.py [--seconds 60] [--memory-minutes 10] [--transport thread|udp-netns|socketcan]
        [--channel vcan0] [--json]

One session per call: the drive node starts (in a thread, or as a second process), a host
``Supervisor`` in real-time pacing brings it to operation enabled and logs every frame to a candump
file in a temporary folder, then

1. **real-time margin** (``--seconds``): a steady 200 rad/s scenario is played for that long; every
   ``DriveNode.run_slice()`` (drive ticks + supervision + telemetry encode and send) is timed in the
   drive and reported as a share of the 1 ms slice (mean, p50, p99, max), with the node's late
   slices and overruns counted over the phase;
2. **command latency** (``--changes``): the host sends a new ``SpeedSetpoint`` at a random slice
   phase and waits for the first ``TelemetrySpeed`` whose ``SpeedRef`` shows it (wall clock,
   ``perf_counter``, host side);
3. **memory** (``--memory-minutes``): the steady scenario again for that long while VmRSS/VmHWM of
   the drive and the host are sampled every ``--sample-s`` seconds (start, 1 min, end, slope).

Transports:

- ``thread``: the node runs ``pacing.serve`` in a thread of this process on python-can's
  ``virtual`` bus. Host and drive share one interpreter and its GIL (the compiled tick does not
  release it), so they use at most one core between them, and memory is one figure for both.
- ``udp-netns``: this script re-executes itself under ``unshare -n`` (a private network namespace:
  only ``lo``, with multicast routed to it), and starts the drive as a second process on
  ``udp_multicast``. The drive process runs ``firmware_sim.cli:main`` (what the ``pmsm-drive``
  console script runs) with ``DriveNode.run_slice`` wrapped by the timer below; ``--plain-drive``
  starts ``.venv/bin/pmsm-drive`` itself instead (then the slice figures are the node's own
  ``McuStatus`` ones, which time the ticks only).
- ``socketcan``: the same two processes on a SocketCAN interface (``--channel``, default ``vcan0``),
  no namespace: for the qemu VM lane, ``make vcan-figures``, where the kernel has vcan.

Progress goes to stderr every 10 s. This is a measuring script, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

CHILD_FLAG = "--_drive-child"
PROBE_FLAG = "--_jitter-probe"
NETNS_FLAG = "--_in-netns"
OUTER_NETNS_ENV = "PMSM_FIGURES_OUTER_NETNS"
STATS_ENV = "PMSM_FIGURES_STATS"
UDP_GROUP = "239.74.163.2"  # python-can's default IPv4 group; only ever used inside the private namespace
SLICE_S = 1e-3
PROGRESS_S = 10.0
STEADY_RAD_S = 200.0
CHUNK_S = 60.0


# --- timing inside the drive ------------------------------------------------------------------------
class SliceTiming:
    """Constant-memory statistics of ``run_slice`` durations and of the intervals between slice starts.

    Histograms with 1 µs bins up to 20 ms (the last bin collects everything longer), exact sum and
    max. ``snapshot`` stores the cumulative state plus the max since the previous snapshot, so the
    figures of a phase are the difference of two snapshots. Memory does not grow with run length.
    """

    NBINS = 20_000

    def __init__(self) -> None:
        self.hist = array("q", bytes(8 * (self.NBINS + 1)))
        self.iv_hist = array("q", bytes(8 * (self.NBINS + 1)))
        self.count = 0
        self.sum_s = 0.0
        self.max_s = 0.0
        self.iv_max_s = 0.0
        self.last_start: float | None = None
        self.target = 0
        """Snapshots asked for so far; ``run_slice`` takes the missing ones at the next slice boundary."""
        self.snapshots: list[dict] = []
        self.slow = array("d", bytes(16 * self.SLOW_MAX))
        """(wall time, µs) pairs of the first SLOW_MAX slices that took longer than a whole slice
        (preallocated, so that the record does not show up as memory growth)."""
        self.n_slow = 0

    SLOW_MAX = 20_000

    def slow_list(self) -> list[tuple[float, float]]:
        return [(self.slow[2 * i], self.slow[2 * i + 1]) for i in range(self.n_slow)]

    def record(self, start: float, used: float) -> None:
        self.count += 1
        self.sum_s += used
        if used > self.max_s:
            self.max_s = used
        self.hist[min(int(used * 1e6), self.NBINS)] += 1
        if used >= SLICE_S and self.n_slow < self.SLOW_MAX:
            self.slow[2 * self.n_slow] = time.time()
            self.slow[2 * self.n_slow + 1] = used * 1e6
            self.n_slow += 1
        if self.last_start is not None:
            iv = start - self.last_start
            if iv > self.iv_max_s:
                self.iv_max_s = iv
            self.iv_hist[min(int(iv * 1e6), self.NBINS)] += 1
        self.last_start = start

    def snapshot(self, node: object) -> None:
        self.snapshots.append({
            "index": len(self.snapshots), "wall": time.time(), "count": self.count, "sum_s": self.sum_s,
            "max_s": self.max_s,
            "iv_max_s": self.iv_max_s, "hist": _sparse(self.hist), "iv_hist": _sparse(self.iv_hist),
            "late_slices": int(getattr(node, "late_slices", 0)), "overruns": int(getattr(node, "overruns", 0)),
            "tx_errors": int(getattr(node, "tx_errors", 0)), "drive_time_s": float(getattr(node, "time_s", 0.0)),
        })
        self.max_s = 0.0
        self.iv_max_s = 0.0


def _sparse(hist: array) -> dict[str, int]:
    return {str(i): c for i, c in enumerate(hist) if c}


class GcMonitor:
    """Counts garbage collections per generation and how long they stop the interpreter."""

    LIST_MAX = 5000

    def __init__(self) -> None:
        import gc

        self.count = [0, 0, 0]
        self.total_ms = [0.0, 0.0, 0.0]
        self.max_ms = [0.0, 0.0, 0.0]
        self.full: list[tuple[float, float, str]] = []
        """(wall time, ms, thread) of each generation-2 collection."""
        self._t0 = 0.0
        gc.callbacks.append(self._cb)

    def _cb(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        ms = (time.perf_counter() - self._t0) * 1e3
        g = info["generation"]
        self.count[g] += 1
        self.total_ms[g] += ms
        if ms > self.max_ms[g]:
            self.max_ms[g] = ms
        if g == 2 and len(self.full) < self.LIST_MAX:
            self.full.append((time.time(), ms, threading.current_thread().name))

    def as_dict(self) -> dict:
        return {"count": self.count, "total_ms": self.total_ms, "max_ms": self.max_ms, "full": self.full}


def timed_node_class(timing: SliceTiming) -> type:
    """A ``DriveNode`` whose ``run_slice`` (ticks, supervision, telemetry encode + send) is timed."""
    from firmware_sim.can_node.node import DriveNode

    clock = time.perf_counter

    class TimedDriveNode(DriveNode):
        def run_slice(self) -> None:
            while len(timing.snapshots) < timing.target:
                timing.snapshot(self)
            started = clock()
            super().run_slice()
            timing.record(started, clock() - started)

    TimedDriveNode.timing = timing  # type: ignore[attr-defined]
    return TimedDriveNode


def drive_child_main(argv: list[str]) -> int:
    """The drive process of ``udp-netns``: ``firmware_sim.cli.main`` with the timed node.

    SIGUSR1 means "the number of marks in ``$PMSM_FIGURES_STATS.marks`` has changed": the missing
    snapshots are taken at the next slice boundary (a file, because signals that arrive together
    are delivered once). All snapshots (and a final one) are written as JSON to
    ``$PMSM_FIGURES_STATS`` when the node stops.
    """
    timing = SliceTiming()
    gcmon = GcMonitor()
    marks_file = Path(os.environ.get(STATS_ENV, "/nonexistent") + ".marks")

    def on_usr1(*_: object) -> None:
        with contextlib.suppress(OSError, ValueError):
            timing.target = max(timing.target, int(marks_file.read_text()))

    signal.signal(signal.SIGUSR1, on_usr1)
    import firmware_sim.testing.axes as axes
    from firmware_sim.cli import main

    created: list[object] = []
    base = timed_node_class(timing)

    class Node(base):  # type: ignore[misc, valid-type]
        def __init__(self, *a: object, **k: object) -> None:
            super().__init__(*a, **k)
            created.append(self)

    axes.DriveNode = Node  # make_face (what node_main builds each axis with) looks it up at call time
    rc = main(argv)
    if created:
        while len(timing.snapshots) <= timing.target:  # missing marks, then the final snapshot
            timing.snapshot(created[0])
    path = os.environ.get(STATS_ENV)
    if path:
        tmp = path + ".tmp"
        Path(tmp).write_text(json.dumps({"rc": rc, "snapshots": timing.snapshots, "slow": timing.slow_list(),
                                                "gc": gcmon.as_dict()}), encoding="utf-8")
        os.replace(tmp, path)
    return rc


def probe_main(argv: list[str]) -> int:
    """A control process: sleeps 1 ms in a loop and notes every wake-up more than 2 ms late.

    Its stalls are the machine's (scheduler, hypervisor), not the drive's or the host's: it does no
    work. Writes ``{"wakeups", "late": [[wall, ms], ...]}`` to argv[0] on SIGTERM.
    """
    out = Path(argv[0])
    stop = False

    def on_term(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    late: list[tuple[float, float]] = []
    n = 0
    clock = time.perf_counter
    while not stop:
        t0 = clock()
        time.sleep(0.001)
        over = (clock() - t0 - 0.001) * 1e3
        n += 1
        if over > 2.0 and len(late) < 100_000:
            late.append((time.time(), over))
    tmp = Path(str(out) + ".tmp")
    tmp.write_text(json.dumps({"wakeups": n, "late": late}))
    os.replace(tmp, out)
    return 0


def probe_figures(late: list[list[float]], lo: float, hi: float,
                  slow_slices: list[list[float]] | None = None) -> dict:
    """Stalls of the idle probe between wall times lo and hi, and how many slow slices (>= 5 ms) overlap one."""
    ev = [(w, ms) for w, ms in late if lo <= w <= hi]
    out = {"over_5ms": sum(1 for _, ms in ev if ms > 5), "over_20ms": sum(1 for _, ms in ev if ms > 20),
           "over_50ms": sum(1 for _, ms in ev if ms > 50), "max_ms": max((ms for _, ms in ev), default=0.0)}
    if slow_slices is not None:
        spans = sorted((w - ms / 1e3, w) for w, ms in ev if ms > 2)
        big = [(w - us / 1e6, w) for w, us in slow_slices if lo <= w <= hi and us >= 5000]
        starts = [a for a, _ in spans]
        hit = 0
        import bisect

        for a, b in big:
            i = bisect.bisect_right(starts, b)  # probe stalls starting before the slice ended
            if any(spans[j][1] >= a for j in range(max(0, i - 50), i)):
                hit += 1
        out["slow_slices_5ms"] = len(big)
        out["slow_slices_5ms_during_probe_stall"] = hit
    return out


# --- statistics helpers ---------------------------------------------------------------------------------
def _dense(sparse: dict[str, int]) -> dict[int, int]:
    return {int(k): v for k, v in sparse.items()}


def _hist_diff(a: dict[str, int], b: dict[str, int]) -> dict[int, int]:
    da, db = _dense(a), _dense(b)
    out = {k: db.get(k, 0) - da.get(k, 0) for k in set(da) | set(db)}
    return {k: v for k, v in out.items() if v}


def _hist_percentile(hist: dict[int, int], q: float) -> float | None:
    """q-th percentile (0..100) in µs of a 1 µs-bin histogram (bin centre)."""
    total = sum(hist.values())
    if not total:
        return None
    need = q / 100.0 * total
    acc = 0
    for k in sorted(hist):
        acc += hist[k]
        if acc >= need:
            return k + 0.5
    return max(hist) + 0.5


def phase_slice_figures(a: dict, b: dict) -> dict:
    """Slice figures between snapshots a and b (b's max is the max since a)."""
    n = b["count"] - a["count"]
    hist = _hist_diff(a["hist"], b["hist"])
    iv = _hist_diff(a["iv_hist"], b["iv_hist"])
    us = 1e6
    pct = 100.0 / (SLICE_S * us)  # µs → % of the slice
    mean_us = (b["sum_s"] - a["sum_s"]) / n * us if n else None
    p50, p99, p999 = (_hist_percentile(hist, q) for q in (50, 99, 99.9))
    over_budget = sum(v for k, v in hist.items() if k >= SLICE_S * us)
    return {
        "slices": n,
        "wall_s": b["wall"] - a["wall"],
        "drive_time_s": b["drive_time_s"] - a["drive_time_s"],
        "slice_us": {"mean": mean_us, "p50": p50, "p99": p99, "p99.9": p999, "max": b["max_s"] * us},
        "slice_share_pct": {"mean": mean_us * pct if mean_us is not None else None,
                            "p50": p50 * pct if p50 is not None else None,
                            "p99": p99 * pct if p99 is not None else None,
                            "p99.9": p999 * pct if p999 is not None else None,
                            "max": b["max_s"] * us * pct},
        "slices_over_budget": over_budget,
        "start_interval_us": {"p50": _hist_percentile(iv, 50), "p99": _hist_percentile(iv, 99),
                              "p99.9": _hist_percentile(iv, 99.9), "max": b["iv_max_s"] * us,
                              "over_1.5ms": sum(v for k, v in iv.items() if k >= 1500)},
        "late_slices": b["late_slices"] - a["late_slices"],
        "overruns": b["overruns"] - a["overruns"],
        "tx_errors": b["tx_errors"] - a["tx_errors"],
    }


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    pos = (len(s) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def _slope_per_min(points: list[tuple[float, float]]) -> float | None:
    """Least-squares slope of (seconds, value) points, per minute."""
    if len(points) < 2:
        return None
    n = len(points)
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    if sxx == 0:
        return None
    return sum((p[0] - mx) * (p[1] - my) for p in points) / sxx * 60.0


def proc_status(pid: int | str = "self") -> dict[str, int] | None:
    """VmRSS and VmHWM (KiB) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(rest.split()[0])
    return out


def machine_cpu() -> list[int]:
    """The aggregate ``cpu`` line of /proc/stat (clock ticks): user nice system idle iowait irq softirq steal."""
    return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]


def proc_cpu_s(pid: int | str = "self", tid: int | None = None) -> float | None:
    """user + system CPU seconds of a process (or one of its threads)."""
    path = f"/proc/{pid}/task/{tid}/stat" if tid is not None else f"/proc/{pid}/stat"
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# --- the drive under test -------------------------------------------------------------------------------
class ThreadDrive:
    """The node in a thread of this process, on python-can's virtual bus."""

    kind = "thread"

    def __init__(self) -> None:
        import can

        from firmware_sim.can_node.node import NodeCfg
        from firmware_sim.can_node.pacing import PacingCfg, serve
        from firmware_sim.drive import Drive

        channel = f"can-figures-{os.getpid()}"
        self._node_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
        self.host_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
        self.timing = SliceTiming()
        self.node = timed_node_class(self.timing)(self._node_bus, Drive(), NodeCfg())
        self._stop = threading.Event()
        self._error: list[BaseException] = []

        def run() -> None:
            try:
                serve(self.node, PacingCfg(mode="realtime", time_scale=1.0), self._stop)
            except BaseException as exc:  # reported at the end
                self._error.append(exc)

        self._thread = threading.Thread(target=run, name="pmsm-drive-node", daemon=True)
        self._thread.start()
        self.pid = os.getpid()
        self.notes: list[str] = []

    def mark(self, n: int) -> None:
        self.timing.target = n

    def memory(self) -> dict[str, int] | None:
        return None  # same process as the host

    def cpu_s(self) -> float | None:
        return proc_cpu_s("self", self._thread.native_id)

    def alive(self) -> bool:
        return self._thread.is_alive()

    def finish(self) -> dict:
        self._stop.set()
        self._thread.join(timeout=5.0)
        while len(self.timing.snapshots) <= self.timing.target:  # missing marks, then the final snapshot
            self.timing.snapshot(self.node)
        self.host_bus.shutdown()
        self._node_bus.shutdown()
        if self._error:
            self.notes.append(f"drive thread raised {self._error[0]!r}")
        return {"snapshots": self.timing.snapshots, "slow": self.timing.slow_list(), "gc": None}


class ProcessDrive:
    """The drive as a second process: on udp_multicast (inside the private network namespace) or on a
    SocketCAN interface."""

    def __init__(self, tmp: Path, max_wall_s: float, plain: bool, interface: str = "udp_multicast",
                 channel: str = UDP_GROUP, watchdog_ms: float = 100.0) -> None:
        import can

        self.kind = "udp-netns" if interface == "udp_multicast" else interface
        self.host_bus = can.Bus(interface=interface, channel=channel)
        self.stats_path = tmp / "drive_stats.json"
        self.stderr_path = tmp / "drive_stderr.txt"
        node_args = ["--interface", interface, "--channel", channel, "--pacing", "realtime",
                     "--duration", f"{max_wall_s:.0f}", "--watchdog-ms", f"{watchdog_ms:g}"]
        exe = Path(sys.executable).parent / "pmsm-drive"
        if plain:
            if not exe.exists():
                raise SystemExit(f"error: {exe} not found (is the project installed in this venv?)")
            cmd = [str(exe), *node_args]
        else:
            cmd = [sys.executable, str(Path(__file__).resolve()), CHILD_FLAG, *node_args]
        env = dict(os.environ, **{STATS_ENV: str(self.stats_path)})
        self._stderr = open(self.stderr_path, "wb")  # noqa: SIM115 - closed in finish()
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._stderr, stderr=self._stderr, env=env)
        self.pid = self.proc.pid
        self.plain = plain
        self.cmd = cmd
        self.notes: list[str] = []

    def mark(self, n: int) -> None:
        if not self.plain and self.proc.poll() is None:
            marks = Path(str(self.stats_path) + ".marks")
            tmp = Path(str(marks) + ".new")
            tmp.write_text(str(n))
            os.replace(tmp, marks)
            os.kill(self.proc.pid, signal.SIGUSR1)

    def memory(self) -> dict[str, int] | None:
        return proc_status(self.proc.pid)

    def cpu_s(self) -> float | None:
        return proc_cpu_s(self.proc.pid)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stderr_tail(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")[-2000:]
        except OSError:
            return ""

    def finish(self) -> dict:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        while self.proc.poll() is None and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        if self.proc.poll() is None:
            written = "plain pmsm-drive" if self.plain else f"node stopped: {self.stats_path.exists()}"
            self.notes.append(
                f"the drive process did not exit within 5 s of SIGTERM ({written}); killed it. "
                "node_cli.py starts a non-daemon threading.Timer for --duration, which keeps the interpreter "
                "alive until the duration has passed")
            self.proc.kill()
            self.proc.wait()
        self._stderr.close()
        self.host_bus.shutdown()
        if self.plain or not self.stats_path.exists():
            if not self.plain:
                self.notes.append("the drive process wrote no statistics: " + self.stderr_tail())
            return {"snapshots": [], "slow": [], "gc": None}
        return json.loads(self.stats_path.read_text())


# --- host side ------------------------------------------------------------------------------------------
def make_supervisor_class() -> type:
    from host.supervisor import Supervisor

    clock = time.perf_counter

    class FigureSupervisor(Supervisor):
        """Supervisor that also counts frames, keeps McuStatus and spots the SpeedRef it waits for."""

        def __init__(self, *a: object, **k: object) -> None:
            super().__init__(*a, **k)
            self.rx_counts: dict[str, int] = {}
            self.watch_ref: float | None = None
            self.seen_at: float | None = None
            self.mcu = {"n": 0, "load_sum": 0.0, "load_max": 0.0, "p99_max": 0.0, "late": None, "over": None}
            """McuStatus running aggregate (no list: the host's memory must not grow with the run)."""

        def _take(self, msg, timestamp, decoded):  # type: ignore[no-untyped-def]
            arrived = clock()
            name = super()._take(msg, timestamp, decoded)
            if name is None:
                return name
            self.rx_counts[name] = self.rx_counts.get(name, 0) + 1
            if name == "TelemetrySpeed" and self.watch_ref is not None:
                if abs(float(decoded[1]["SpeedRef"]) - self.watch_ref) < 0.0015:
                    self.seen_at = arrived
                    self.watch_ref = None
            elif name == "McuStatus":
                s = decoded[1]  # (name, signals): a frame with a name was decoded by _take's caller
                m = self.mcu
                m["n"] += 1
                m["load_sum"] += float(s["TickLoadPct"])
                m["load_max"] = max(m["load_max"], float(s["TickLoadPct"]))
                m["p99_max"] = max(m["p99_max"], float(s["TickUsP99"]))
                m["late"], m["over"] = int(s["LateSlices"]), int(s["Overruns"])
            return name

    return FigureSupervisor


class Ticker:
    """Progress every 10 s (stderr) and memory samples every ``sample_s`` during the long loops."""

    def __init__(self, session: Session, phase: str, total_s: float | None) -> None:
        self.s = session
        self.phase = phase
        self.total_s = total_s
        self.t0 = time.monotonic()
        self.next_print = self.t0 + PROGRESS_S
        self.last = self.t0
        self.gaps = session.host_gaps.setdefault(phase, {"max_ms": 0.0, "over_20ms": 0, "over_50ms": 0})

    def update(self, _n: int = 1) -> None:
        now = time.monotonic()
        gap = (now - self.last) * 1e3  # one host slice: should be 1 ms
        self.last = now
        if gap > self.gaps["max_ms"]:
            self.gaps["max_ms"] = gap
        self.gaps["over_20ms"] += gap > 20.0
        self.gaps["over_50ms"] += gap > 50.0
        self.s.maybe_sample(self.phase, now)
        if now >= self.next_print:
            self.next_print += PROGRESS_S
            self.s.progress(self.phase, now - self.t0, self.total_s)


class Session:
    def __init__(self, args: argparse.Namespace, tmp: Path) -> None:
        self.args = args
        self.tmp = tmp
        self.samples: list[dict] = []
        self.next_sample = 0.0
        self.t_session = time.monotonic()
        self.drive: ThreadDrive | ProcessDrive | None = None
        self.sup = None
        self.marks: dict[str, int] = {}
        self.cpu: dict[str, dict] = {}
        self.gc = GcMonitor()
        self.host_gaps: dict[str, dict] = {}
        self.trips: list[dict] = []
        self.probe: subprocess.Popen | None = None
        self.probe_late: list | None = None

    # --- sampling and progress ---
    def maybe_sample(self, phase: str, now: float | None = None, force: bool = False) -> None:
        now = time.monotonic() if now is None else now
        if not force and now < self.next_sample:
            return
        self.next_sample = now + self.args.sample_s
        host = proc_status("self") or {}
        drive = self.drive.memory() if self.drive is not None else None
        self.samples.append({"t": now - self.t_session, "phase": phase, "host_rss": host.get("VmRSS"),
                             "host_hwm": host.get("VmHWM"),
                             "drive_rss": (drive or {}).get("VmRSS"), "drive_hwm": (drive or {}).get("VmHWM")})

    def progress(self, phase: str, elapsed: float, total: float | None) -> None:
        d = self.drive
        node = getattr(d, "node", None)
        sup = self.sup
        mcu = sup.mcu if sup is not None else {}
        late = node.late_slices if node is not None else mcu.get("late")
        overruns = node.overruns if node is not None else mcu.get("over")
        mem = self.samples[-1] if self.samples else {}
        mem_txt = f"host RSS {_mib(mem.get('host_rss'))}"
        if mem.get("drive_rss") is not None:
            mem_txt += f", drive RSS {_mib(mem.get('drive_rss'))}"
        total_txt = f"/{total:.0f}" if total else ""
        print(f"[{self.args.transport}] {phase}: {elapsed:.0f}{total_txt} s, frames logged "
              f"{sup.frames_logged if sup else 0}, late slices {late}, overruns {overruns}, {mem_txt}",
              file=sys.stderr, flush=True)

    def mark(self, name: str) -> None:
        self.marks[name] = len(self.marks)
        self.drive.mark(len(self.marks))  # type: ignore[union-attr]
        host_cpu = sum(os.times()[:2])
        self.cpu[name] = {"mono": time.monotonic(), "host": host_cpu, "drive": self.drive.cpu_s(),  # type: ignore
                          "frames": self.sup.frames_logged, "rx": dict(self.sup.rx_counts),  # type: ignore
                          "probe": proc_cpu_s(self.probe.pid) if self.probe is not None else None,
                          "mcu": dict(self.sup.mcu), "stat": machine_cpu(),  # type: ignore[union-attr]
                          "loadavg": Path("/proc/loadavg").read_text().split()[0]}
        self.sup.mcu["load_max"] = self.sup.mcu["p99_max"] = 0.0  # type: ignore[union-attr]  # maxima per phase

    def cpu_between(self, a: str, b: str) -> dict:
        ca, cb = self.cpu[a], self.cpu[b]
        wall = cb["mono"] - ca["mono"]
        out = {"wall_s": wall}
        host = cb["host"] - ca["host"]
        if ca["drive"] is not None and cb["drive"] is not None:
            drive = cb["drive"] - ca["drive"]
            if self.args.transport == "thread":
                host -= drive  # process time includes the drive thread
            out["drive_cpu_pct"] = drive / wall * 100.0
        out["host_cpu_pct"] = host / wall * 100.0
        d = [y - x for x, y in zip(ca["stat"], cb["stat"], strict=True)]
        hz = os.sysconf("SC_CLK_TCK")
        busy = (d[0] + d[1] + d[2] + d[5] + d[6]) / hz / wall * 100.0
        out["machine_busy_pct"] = busy  # sum over all cores (200 % = both cores busy)
        out["machine_steal_pct"] = d[7] / hz / wall * 100.0
        probe = 0.0
        if ca["probe"] is not None and cb["probe"] is not None:
            probe = (cb["probe"] - ca["probe"]) / wall * 100.0
        out["probe_cpu_pct"] = probe
        out["other_processes_cpu_pct"] = max(0.0, busy - out["host_cpu_pct"] - out.get("drive_cpu_pct", 0.0) - probe)
        out["loadavg_1min"] = [ca["loadavg"], cb["loadavg"]]
        out["frames_logged"] = cb["frames"] - ca["frames"]
        out["rx_per_s"] = {k: (v - ca["rx"].get(k, 0)) / wall for k, v in cb["rx"].items()}
        return out

    # --- the run ---
    def run(self) -> dict:
        from firmware_sim.can_node.cia402 import Controlword
        from host.supervisor import SupervisorCfg

        a = self.args
        long_s = a.seconds + a.memory_minutes * 60.0 + a.changes * 0.05
        if a.transport == "thread":
            self.drive = ThreadDrive()
        elif a.transport == "socketcan":
            self.drive = ProcessDrive(self.tmp, max_wall_s=long_s + 300.0 + a.ready_timeout, plain=a.plain_drive,
                                      interface="socketcan", channel=a.channel, watchdog_ms=a.watchdog_ms)
        else:
            self.drive = ProcessDrive(self.tmp, max_wall_s=long_s + 300.0 + a.ready_timeout, plain=a.plain_drive,
                                      watchdog_ms=a.watchdog_ms)
        self.probe_path = self.tmp / "probe.json"
        log_path = self.tmp / "host.log"
        result: dict = {"transport": a.transport}
        sup = None
        try:
            self.probe = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), PROBE_FLAG,
                                           str(self.probe_path)]) if a.probe else None
            sup = self.sup = make_supervisor_class()(self.drive.host_bus, log_path,
                                                     SupervisorCfg(pacing="realtime"))
            self._wait_ready(sup)
            self.maybe_sample("ready", force=True)
            sup.bring_up("ptasmsc-v2")
            self.mark("up")
            if a.seconds > 0:
                self.mark("rt_start")
                self._play_steady(a.seconds, "real-time run")
                self.mark("rt_end")
            if a.changes > 0:
                result["latency"] = self._latency(sup, Controlword)
            if a.memory_minutes > 0:
                self.mark("mem_start")
                self.maybe_sample("memory run", force=True)
                self._play_steady(a.memory_minutes * 60.0, "memory run")
                self.maybe_sample("memory run", force=True)
                self.mark("mem_end")
            sup.bring_down()
        finally:
            if sup is not None:
                with contextlib.suppress(Exception):
                    sup.close()
            try:
                final_mem = self.drive.memory()
                stats = self.drive.finish()
            finally:
                self.probe_late = self._stop_probe()
        latency = result.pop("latency", None)
        result.update(self._figures(stats, final_mem, log_path))
        if latency is not None:
            result["latency"] = {**latency, **result.get("latency", {})}
        result["trips"] = self.trips
        result["host_loop_gaps"] = self.host_gaps
        result["notes"] = self.drive.notes
        return result

    def _stop_probe(self) -> list | None:
        if self.probe is None:
            return None
        self.probe.send_signal(signal.SIGTERM)
        try:
            self.probe.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.probe.kill()
            self.probe.wait()
            return None
        with contextlib.suppress(OSError, ValueError):
            return json.loads(self.probe_path.read_text())["late"]
        return None

    def _recover(self, phase: str, error: str) -> None:
        """The drive left operation enabled (watchdog, most likely): note it, reset the fault, bring it up."""
        from firmware_sim.can_node.cia402 import State

        sup = self.sup
        trip = {"phase": phase, "session_s": round(time.monotonic() - self.t_session, 3), "error": error}
        sup.wait_for_state(State.FAULT, max_slices=2000)  # type: ignore[union-attr]
        trip["fault_code"] = sup.fault_code  # type: ignore[union-attr]
        self.trips.append(trip)
        print(f"[{self.args.transport}] {phase}: {error}; resetting and bringing the drive up again",
              file=sys.stderr, flush=True)
        sup.bring_up("ptasmsc-v2")  # type: ignore[union-attr]

    def _play_steady(self, duration_s: float, phase: str) -> None:
        """Play the steady scenario for ``duration_s`` wall seconds (a trip is noted and the rest played)."""
        from host.errors import HostError
        from host.scenario import load_scenario

        sup = self.sup
        ticker = Ticker(self, phase, duration_s)
        t_end = time.monotonic() + duration_s
        # Supervisor.play precomputes the whole profile (a few arrays of one float per slice), so long runs
        # are played as chunks of at most CHUNK_S: the host's memory then does not depend on the run length.
        chunk = load_scenario(self._scenario(min(CHUNK_S, duration_s)))
        while (left := t_end - time.monotonic()) > 0.05:
            sc = chunk if left >= chunk.duration_s else load_scenario(self._scenario(round(left, 3)))
            sup.send("SpeedSetpoint", SpeedRef=STEADY_RAD_S, AccelFeedForward=0)  # type: ignore[union-attr]
            try:
                sup.play(sc, progress=ticker)  # type: ignore[union-attr]
            except HostError as exc:
                self._recover(phase, str(exc))

    def _wait_ready(self, sup) -> None:  # type: ignore[no-untyped-def]
        t0 = time.monotonic()
        while sup.state is None:
            if not self.drive.alive():  # type: ignore[union-attr]
                raise SystemExit("error: the drive stopped before sending a heartbeat:\n"
                                 + getattr(self.drive, "stderr_tail", lambda: "")())
            if time.monotonic() - t0 > self.args.ready_timeout:
                raise SystemExit(f"error: no heartbeat from the drive within {self.args.ready_timeout:g} s "
                                 "(--ready-timeout)")
            sup.poll(0.05)
        self.ready_after_s = time.monotonic() - t0

    def _scenario(self, duration_s: float) -> Path:
        path = self.tmp / f"steady_{duration_s:.0f}s.toml"
        path.write_text(
            f'name = "steady_{STEADY_RAD_S:.0f}_rad_s_{duration_s:.0f}s"\n'
            f'description = "benchmarks/can_figures.py: {STEADY_RAD_S:g} rad/s for {duration_s:g} s, no load"\n'
            f"duration_s = {duration_s!r}\n"
            'controllers = ["ptasmsc-v2"]\n\n'
            f"[[speed]]\nt_s = 0.0\ntarget_rad_s = {STEADY_RAD_S!r}\n", encoding="utf-8")
        return path

    def _latency(self, sup, Controlword) -> dict:  # type: ignore[no-untyped-def]
        """SpeedSetpoint change → first TelemetrySpeed with the new SpeedRef, at the host (wall clock)."""
        from firmware_sim.can_node.cia402 import State

        rng = random.Random(1)
        ticker = Ticker(self, "latency", None)
        lat: list[float] = []
        lost = 0
        value = STEADY_RAD_S
        k = 0
        self.mark("lat_start")

        def slice_with_keepalive() -> None:
            nonlocal k
            if k % 10 == 0:
                sup.send("SpeedSetpoint", SpeedRef=value, AccelFeedForward=0)
            if k % 50 == 0:
                sup.send("Command", Controlword=int(Controlword.ENABLE_OPERATION))
            sup.advance(1)
            ticker.update()
            k += 1

        for i in range(self.args.changes):
            for _ in range(rng.randint(5, 25)):
                slice_with_keepalive()
            # a random phase within the slice, so the change does not lock to the drive's schedule
            deadline = time.perf_counter() + rng.random() * SLICE_S
            while (left := deadline - time.perf_counter()) > 0:
                sup.poll(left)
            value = STEADY_RAD_S + (5.0 if i % 2 == 0 else -5.0) + 0.001 * (i % 7)
            sup.watch_ref, sup.seen_at = round(value, 3), None
            sent = time.perf_counter()
            sup.send("SpeedSetpoint", SpeedRef=value, AccelFeedForward=0)
            while sup.seen_at is None and time.perf_counter() - sent < 0.25:
                sup.poll(0.002)
            if sup.seen_at is None:
                lost += 1
                sup.watch_ref = None
            else:
                lat.append(sup.seen_at - sent)
            if sup.state is not None and sup.state != State.OPERATION_ENABLED:
                self._recover("latency", f"the drive left operation enabled: {sup._state_text()}")
            k = 1  # the change was a setpoint; next keep-alive in 10 slices
        self.mark("lat_end")
        ms = [x * 1e3 for x in lat]
        slow = sorted(ms)[-5:]
        return {"changes": self.args.changes, "answered": len(lat), "lost": lost,
                "ms": {"min": min(ms) if ms else None, "p50": _percentile(ms, 50), "p90": _percentile(ms, 90),
                       "p99": _percentile(ms, 99), "max": max(ms) if ms else None,
                       "mean": sum(ms) / len(ms) if ms else None},
                "over_2ms": sum(1 for x in ms if x > 2.0), "slowest_ms": slow}

    def _figures(self, stats: dict, final_mem: dict | None, log_path: Path) -> dict:
        out: dict = {"drive_ready_s": round(getattr(self, "ready_after_s", float("nan")), 2)}
        snapshots = stats["snapshots"]
        marks = self.marks
        sup = self.sup
        drive_gc = stats.get("gc")
        host_gc = self.gc.as_dict()

        def between(name_a: str, name_b: str) -> dict:
            """Slow slices and full collections between two marks (by wall time)."""
            a, b = snap(name_a), snap(name_b)
            if not (a and b):
                return {}
            lo, hi = a["wall"], b["wall"]
            slow = [ms for w, ms in stats.get("slow", []) if lo <= w <= hi]
            out_b: dict = {"slow_slices": len(slow), "slow_slices_us_top": sorted(slow)[-5:]}
            if self.probe_late is not None:
                out_b["probe"] = probe_figures(self.probe_late, lo, hi, stats.get("slow"))
            host_label = "process" if self.args.transport == "thread" else "host"
            for who, g in (("drive", drive_gc), (host_label, host_gc)):
                if g is None:
                    continue
                full = [ms for w, ms, _ in g["full"] if lo <= w <= hi]
                out_b[f"{who}_gc_gen2"] = {"count": len(full), "max_ms": max(full) if full else None,
                                           "mean_ms": sum(full) / len(full) if full else None}
            return out_b

        def snap(name: str) -> dict | None:
            i = marks.get(name)
            return snapshots[i] if i is not None and i < len(snapshots) else None

        if "rt_end" in marks:
            rt: dict = {"seconds": self.args.seconds}
            a, b = snap("rt_start"), snap("rt_end")
            if a and b:
                rt.update(phase_slice_figures(a, b))
            rt.update(self.cpu_between("rt_start", "rt_end"))
            rt["mcu_status"] = self._mcu_between("rt_start", "rt_end")
            rt["stalls"] = between("rt_start", "rt_end")
            out["realtime"] = rt
        if "lat_end" in marks:
            a, b = snap("lat_start"), snap("lat_end")
            if a and b:
                f = phase_slice_figures(a, b)
                out["latency"] = {"late_slices": f["late_slices"], "overruns": f["overruns"],
                                  "slice_share_pct": f["slice_share_pct"], "stalls": between("lat_start", "lat_end")}
            c = self.cpu_between("lat_start", "lat_end")
            out.setdefault("latency", {})["machine"] = {k: c[k] for k in (
                "other_processes_cpu_pct", "machine_steal_pct", "host_cpu_pct") if k in c} | (
                {"drive_cpu_pct": c["drive_cpu_pct"]} if "drive_cpu_pct" in c else {})
        if "mem_end" in marks:
            out["memory"] = self._memory_figures()
            a, b = snap("mem_start"), snap("mem_end")
            if a and b:
                f = phase_slice_figures(a, b)
                out["memory"]["slices"] = {k: f[k] for k in ("late_slices", "overruns", "slice_share_pct",
                                                              "start_interval_us")}
            out["memory"].update(self.cpu_between("mem_start", "mem_end"))
            out["memory"]["mcu_status"] = self._mcu_between("mem_start", "mem_end")
            out["memory"]["stalls"] = between("mem_start", "mem_end")
        if snapshots:
            last = snapshots[-1]
            out["whole_run"] = {"slices": last["count"], "late_slices": last["late_slices"],
                                "overruns": last["overruns"], "tx_errors": last["tx_errors"],
                                "max_slice_us_since_last_mark": last["max_s"] * 1e6}
        out["host"] = {"frames_logged": sup.frames_logged, "rx_undecodable": sup.rx_undecodable,
                       "log_bytes": log_path.stat().st_size if log_path.exists() else None,
                       "last_heartbeat_rx_errors": {k: v for k, v in sup.heartbeat.items() if k.startswith("Rx")},
                       "memory_end_kib": proc_status("self")}
        if final_mem is not None:
            out["drive_memory_end_kib"] = final_mem
        out["gc"] = {"drive": {k: v for k, v in drive_gc.items() if k != "full"} if drive_gc else None,
                     "host" if self.args.transport != "thread" else "process":
                         {k: v for k, v in host_gc.items() if k != "full"}}
        out["samples"] = self.samples
        return out

    def _mcu_between(self, a: str, b: str) -> dict:
        """McuStatus over consecutive marks a → b (the maxima restart at every mark)."""
        ma, mb = self.cpu[a]["mcu"], self.cpu[b]["mcu"]
        n = mb["n"] - ma["n"]
        if not n:
            return {}
        return {"frames": n, "TickLoadPct_mean": (mb["load_sum"] - ma["load_sum"]) / n,
                "TickLoadPct_max": mb["load_max"], "TickUsP99_max": mb["p99_max"],
                "LateSlices_first": ma["late"], "LateSlices_last": mb["late"],
                "Overruns_first": ma["over"], "Overruns_last": mb["over"]}

    def _memory_figures(self) -> dict:
        t_start = next(s["t"] for s in self.samples if s["phase"] == "memory run")
        rows = [s for s in self.samples if s["phase"] == "memory run"]
        t_end = rows[-1]["t"]
        at_1min = min(rows, key=lambda s: abs(s["t"] - t_start - 60.0))
        out: dict = {"minutes": self.args.memory_minutes, "samples": len(rows), "sample_s": self.args.sample_s,
                     "ready": {k: v for k, v in self.samples[0].items() if k != "phase"}}
        for who in ("host", "drive"):
            if rows[0][f"{who}_rss"] is None:
                continue
            fig = {}
            for label, row in (("start", rows[0]), ("1min", at_1min), ("end", rows[-1])):
                fig[label] = {"t_s": round(row["t"] - t_start, 1), "rss_kib": row[f"{who}_rss"],
                              "hwm_kib": row[f"{who}_hwm"]}
            after = [(s["t"], s[f"{who}_rss"]) for s in rows if s["t"] - t_start >= 60.0]
            after_hwm = [(s["t"], s[f"{who}_hwm"]) for s in rows if s["t"] - t_start >= 60.0]
            fig["rss_slope_kib_per_min_after_1min"] = _slope_per_min(after)
            fig["hwm_slope_kib_per_min_after_1min"] = _slope_per_min(after_hwm)
            fig["rss_slope_kib_per_min_whole"] = _slope_per_min([(s["t"], s[f"{who}_rss"]) for s in rows])
            fig["hwm_growth_kib_1min_to_end"] = rows[-1][f"{who}_hwm"] - at_1min[f"{who}_hwm"]
            out[who] = fig
        out["duration_s"] = t_end - t_start
        return out


def _mib(kib: int | None) -> str:
    return "n/a" if kib is None else f"{kib / 1024:.1f} MiB"


# --- output -------------------------------------------------------------------------------------------
def _f(x: float | None, fmt: str = ".1f") -> str:
    return "n/a" if x is None else format(x, fmt)


def _us(x: float | None) -> str:
    """A histogram percentile in µs; the last bin holds everything from 20 ms on."""
    return ">= 20000" if x is not None and x >= SliceTiming.NBINS else _f(x)


def _stall_text(st: dict | None) -> str | None:
    if not st:
        return None
    parts = [f"slices >= 1 ms: {st['slow_slices']}"
             + (f" (longest {', '.join(f'{x / 1e3:.1f}' for x in st['slow_slices_us_top'])} ms)"
                if st["slow_slices_us_top"] else "")]
    for key, label in (("drive_gc_gen2", "drive"), ("host_gc_gen2", "host"), ("process_gc_gen2", "process")):
        g = st.get(key)
        if g is not None:
            parts.append(f"{label} full GCs (gen 2) {g['count']}"
                         + (f", max {g['max_ms']:.1f} ms, mean {g['mean_ms']:.1f} ms" if g["count"] else ""))
    pr = st.get("probe")
    txt = "; ".join(parts)
    if pr:
        txt += (f"\n     idle probe process (sleeps 1 ms, does nothing) woke late > 5 ms {pr['over_5ms']}x, > 20 ms "
                f"{pr['over_20ms']}x, > 50 ms {pr['over_50ms']}x, max {pr['max_ms']:.1f} ms")
        if pr.get("slow_slices_5ms"):
            txt += (f"; {pr['slow_slices_5ms_during_probe_stall']} of the {pr['slow_slices_5ms']} slices >= 5 ms "
                    "overlap a probe stall")
    return txt


def print_text(res: dict) -> None:
    m = res["machine"]
    print(f"pmsm-drive-emu CAN figures, {res['date']}, transport {res['transport']}")
    print(f"  machine: {m['cpus']} cores ({m['cpu']}), Linux {m['kernel']}, Python {m['python']}, "
          f"python-can {m['python_can']}, commit {m.get('commit', '?')}")
    if res["transport"] == "thread":
        print("  note: thread transport: drive and host share one interpreter; the GIL lets only one of them run\n"
              "        Python (or the compiled tick, which holds the GIL) at a time, i.e. one core between them.")
    else:
        print(f"  drive process: {' '.join(res['drive_cmd'])}")
    print(f"  drive ready (first heartbeat) after {res.get('drive_ready_s')} s")
    rt = res.get("realtime")
    if rt:
        print(f"\n1. Real-time margin, {rt['seconds']:g} s at 10 kHz, 1 ms slices, default telemetry, host logging "
              "every frame")
        if "slice_share_pct" in rt:
            s, u = rt["slice_share_pct"], rt["slice_us"]
            print(f"   run_slice() (ticks + supervision + telemetry encode/send), {rt['slices']} slices "
                  f"in {rt['wall_s']:.1f} s wall / {rt['drive_time_s']:.1f} s drive time:")
            print(f"     share of the 1 ms slice: mean {_f(s['mean'])} %, p50 {_f(s['p50'])} %, "
                  f"p99 {_f(s['p99'])} %, p99.9 {_f(s['p99.9'])} %, max {_f(s['max'])} %")
            print(f"     (µs: mean {_f(u['mean'])}, p50 {_us(u['p50'])}, p99 {_us(u['p99'])}, p99.9 {_us(u['p99.9'])}, "
                  f"max {_f(u['max'])}); "
                  f"slices over 1 ms: {rt['slices_over_budget']}")
            iv = rt["start_interval_us"]
            print(f"     slice start interval: p50 {_us(iv['p50'])} µs, p99 {_us(iv['p99'])} µs, "
                  f"p99.9 {_us(iv['p99.9'])} µs, max {_f(iv['max'])} µs; intervals >= 1.5 ms: {iv['over_1.5ms']}")
            print(f"   late slices {rt['late_slices']}, overruns {rt['overruns']}, tx errors {rt['tx_errors']} "
                  "(node counters, this phase)")
        if (txt := _stall_text(rt.get("stalls"))) is not None:
            print(f"   {txt}")
        mcu = rt.get("mcu_status") or {}
        if mcu:
            print(f"   node's own McuStatus (ticks only, 100-slice windows): TickLoadPct mean "
                  f"{mcu['TickLoadPct_mean']:.2f} %, max {mcu['TickLoadPct_max']:.2f} %; TickUsP99 max "
                  f"{mcu['TickUsP99_max']:.2f} µs; LateSlices {mcu['LateSlices_first']:.0f} → "
                  f"{mcu['LateSlices_last']:.0f}, Overruns {mcu['Overruns_first']:.0f} → {mcu['Overruns_last']:.0f}")
        cpu = f"drive {_f(rt.get('drive_cpu_pct'))} %, host {_f(rt.get('host_cpu_pct'))} %"
        print(f"   machine: other processes {rt['other_processes_cpu_pct']:.0f} % CPU "
              f"(probe {rt['probe_cpu_pct']:.1f} %), steal {rt['machine_steal_pct']:.1f} %, "
              f"load average {rt['loadavg_1min'][0]} → {rt['loadavg_1min'][1]}")
        print(f"   CPU (of one core): {cpu}; frames logged {rt['frames_logged']}, "
              f"received/s: " + ", ".join(f"{k} {v:.0f}" for k, v in sorted(rt["rx_per_s"].items())))
    lat = res.get("latency")
    if lat and "ms" in lat:
        ms = lat["ms"]
        print(f"\n2. Command latency (SpeedSetpoint sent → first TelemetrySpeed with the new SpeedRef at the host), "
              f"{lat['answered']}/{lat['changes']} changes answered, {lat['lost']} lost:")
        print(f"     p50 {_f(ms['p50'], '.3f')} ms, p90 {_f(ms['p90'], '.3f')} ms, p99 {_f(ms['p99'], '.3f')} ms, "
              f"min {_f(ms['min'], '.3f')} ms, max {_f(ms['max'], '.3f')} ms, mean {_f(ms['mean'], '.3f')} ms; "
              f"> 2 ms: {lat['over_2ms']}; slowest: {', '.join(f'{x:.2f}' for x in lat['slowest_ms'])} ms")
        if "late_slices" in lat:
            print(f"     during this phase: late slices {lat['late_slices']}, overruns {lat['overruns']}")
        if (txt := _stall_text(lat.get("stalls"))) is not None:
            print(f"     {txt}")
        mc = lat.get("machine")
        if mc:
            print(f"     CPU (of one core): drive {_f(mc.get('drive_cpu_pct'))} %, "
                  f"host {_f(mc.get('host_cpu_pct'))} %; other processes {mc['other_processes_cpu_pct']:.0f} %, "
                  f"steal {mc['machine_steal_pct']:.1f} %")
    mem = res.get("memory")
    if mem:
        print(f"\n3. Memory over a {mem['duration_s'] / 60:.1f} min steady run, {mem['samples']} samples every "
              f"{mem['sample_s']:g} s (candump log streamed to disk)")
        rd = mem["ready"]
        print(f"   at drive ready ({rd['t']:.0f} s into the session): host RSS {_mib(rd['host_rss'])}"
              + (f", drive RSS {_mib(rd['drive_rss'])}" if rd.get("drive_rss") is not None else ""))
        for who in ("drive", "host"):
            if who not in mem:
                continue
            f = mem[who]
            label = "host + drive (one process)" if res["transport"] == "thread" and who == "host" else who
            print(f"   {label}: RSS start {_mib(f['start']['rss_kib'])}, 1 min {_mib(f['1min']['rss_kib'])}, "
                  f"end {_mib(f['end']['rss_kib'])}; HWM start {_mib(f['start']['hwm_kib'])}, "
                  f"1 min {_mib(f['1min']['hwm_kib'])}, end {_mib(f['end']['hwm_kib'])}")
            print(f"     RSS slope after 1 min {_f(f['rss_slope_kib_per_min_after_1min'], '.1f')} KiB/min "
                  f"(whole run {_f(f['rss_slope_kib_per_min_whole'], '.1f')} KiB/min); HWM growth 1 min → end "
                  f"{f['hwm_growth_kib_1min_to_end']} KiB")
        sl = mem.get("slices")
        if sl:
            s = sl["slice_share_pct"]
            print(f"   slices in this phase: share mean {_f(s['mean'])} %, p99 {_f(s['p99'])} %, max {_f(s['max'])} %; "
                  f"late slices {sl['late_slices']}, overruns {sl['overruns']}")
        if (txt := _stall_text(mem.get("stalls"))) is not None:
            print(f"   {txt}")
        print(f"   CPU (of one core): drive {_f(mem.get('drive_cpu_pct'))} %, host {_f(mem.get('host_cpu_pct'))} %; "
              f"other processes {mem['other_processes_cpu_pct']:.0f} %, steal {mem['machine_steal_pct']:.1f} %")
    w = res.get("whole_run")
    h = res["host"]
    print("\nWhole session")
    if w:
        print(f"   drive: {w['slices']} slices, late slices {w['late_slices']}, overruns {w['overruns']}, "
              f"tx errors {w['tx_errors']}")
    print(f"   host: {h['frames_logged']} frames logged ({_f((h['log_bytes'] or 0) / 2**20)} MiB candump), "
          f"undecodable {h['rx_undecodable']}; drive's rx error counters at the end: {h['last_heartbeat_rx_errors']}")
    gaps = res.get("host_loop_gaps") or {}
    if gaps:
        print("   host loop (one advance() per 1 ms slice) gaps: " + "; ".join(
            f"{ph} max {g['max_ms']:.1f} ms, > 20 ms {g['over_20ms']}, > 50 ms {g['over_50ms']}"
            for ph, g in gaps.items()))
    for trip in res.get("trips", []):
        print(f"   TRIP in {trip['phase']} at {trip['session_s']:.1f} s into the session: {trip['error']}")
    for who, g in (res.get("gc") or {}).items():
        if g:
            print(f"   {who} garbage collections (gen 0/1/2): {g['count'][0]}/{g['count'][1]}/{g['count'][2]}, "
                  f"longest {g['max_ms'][0]:.2f}/{g['max_ms'][1]:.2f}/{g['max_ms'][2]:.1f} ms")
    for note in res.get("notes", []):
        print(f"   NOTE: {note}")


# --- entry ----------------------------------------------------------------------------------------------
def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0, help="real-time run (s); 0 skips it (default 60)")
    p.add_argument("--memory-minutes", type=float, default=10.0,
                   help="memory run (min); 0 skips it (default 10)")
    p.add_argument("--changes", type=int, default=500, help="setpoint changes for the latency (0 skips; default 500)")
    p.add_argument("--sample-s", type=float, default=5.0, help="memory sampling period (s, default 5)")
    p.add_argument("--transport", choices=("thread", "udp-netns", "socketcan"), default="thread")
    p.add_argument("-c", "--channel", default="vcan0", help="socketcan: the interface (default vcan0)")
    p.add_argument("--plain-drive", action="store_true",
                   help="udp-netns, socketcan: start .venv/bin/pmsm-drive unchanged (no run_slice timing; "
                   "McuStatus only)")
    p.add_argument("--ready-timeout", type=float, default=60.0, metavar="S",
                   help="wait this long for the drive's first heartbeat (default 60; the VM needs more)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, metavar="MS",
                   help="udp-netns, socketcan: the drive's command watchdog (default 100; the VM's slow host "
                   "needs more)")
    p.add_argument("--no-probe", dest="probe", action="store_false",
                   help="do not run the idle jitter probe process (a control for machine stalls)")
    p.add_argument("--wait-quiet", type=float, default=0.0, metavar="MINUTES",
                   help="first wait up to this long for the machine to be idle (< 15 %% CPU over 5 s)")
    p.add_argument("--keep", type=Path, default=None, help="copy the candump log and drive stderr into this folder")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument(NETNS_FLAG, dest="in_netns", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.seconds < 0 or args.memory_minutes < 0 or args.changes < 0 or not args.sample_s > 0:
        p.error("durations and counts must be >= 0, --sample-s > 0")
    if not args.ready_timeout > 0:
        p.error("--ready-timeout must be > 0")
    if args.transport == "thread" and args.watchdog_ms != 100.0:
        p.error("--watchdog-ms is for the process transports (udp-netns, socketcan)")
    return args


def enter_netns(argv: list[str]) -> int:
    """Re-run this script under ``unshare -n`` (root) and return its exit status."""
    unshare = shutil.which("unshare")
    if unshare is None:
        raise SystemExit("error: udp-netns needs util-linux `unshare`")
    outer = os.readlink("/proc/self/ns/net")
    opts = ["-n"] if os.geteuid() == 0 else ["-r", "-n"]  # unprivileged: a user namespace too
    cmd = [unshare, *opts, "--", sys.executable, str(Path(__file__).resolve()), *argv, NETNS_FLAG]
    env = dict(os.environ, **{OUTER_NETNS_ENV: outer})
    return subprocess.call(cmd, env=env)


def setup_netns() -> None:
    """Inside the namespace: refuse to run on the real network, then route multicast to lo."""
    outer = os.environ.get(OUTER_NETNS_ENV)
    inner = os.readlink("/proc/self/ns/net")
    if not outer or inner == outer:
        raise SystemExit(f"error: not inside a private network namespace ({inner}); refusing to use udp_multicast")
    # /sys/class/net still shows the outer namespace (sysfs was mounted there); ask the kernel via ip
    links = subprocess.run(["ip", "-o", "link", "show"], check=True, capture_output=True, text=True).stdout
    ifaces = sorted(line.split(":")[1].strip().split("@")[0] for line in links.splitlines() if line.strip())
    if ifaces != ["lo"]:
        raise SystemExit(f"error: unexpected interfaces in the namespace: {ifaces}")
    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "link", "set", "lo", "multicast", "on"],
                ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
        subprocess.run(cmd, check=True)


def wait_quiet(max_minutes: float, threshold_pct: float = 15.0, window_s: float = 5.0) -> str:
    """Wait until the machine's CPU use (all cores, in % of one core) stays below threshold for a window."""
    t_end = time.monotonic() + max_minutes * 60.0
    hz = os.sysconf("SC_CLK_TCK")
    next_print = time.monotonic()
    while True:
        a = machine_cpu()
        time.sleep(window_s)
        b = machine_cpu()
        d = [y - x for x, y in zip(a, b, strict=True)]
        busy = (d[0] + d[1] + d[2] + d[5] + d[6]) / hz / window_s * 100.0
        if busy < threshold_pct:
            return f"machine quiet ({busy:.0f} % CPU over {window_s:g} s) before the start"
        if time.monotonic() > t_end:
            return f"machine still busy ({busy:.0f} % CPU) after waiting {max_minutes:g} min; started anyway"
        if time.monotonic() >= next_print:
            next_print += 30.0
            print(f"waiting for a quiet machine: {busy:.0f} % CPU in use by other processes", file=sys.stderr,
                  flush=True)


def machine_info() -> dict:
    import can

    cpu = "?"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    rev = subprocess.run(["git", "-C", str(REPO), "describe", "--always", "--dirty"], capture_output=True,
                         text=True, check=False).stdout.strip() or "?"
    return {"cpus": os.cpu_count(), "cpu": cpu, "kernel": platform.release(), "python": platform.python_version(),
            "python_can": can.__version__, "commit": rev}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == CHILD_FLAG:
        return drive_child_main(argv[1:])
    if argv and argv[0] == PROBE_FLAG:
        return probe_main(argv[1:])
    args = parse_args(argv)
    if args.transport == "udp-netns" and not args.in_netns:
        return enter_netns(argv)
    if args.in_netns:
        setup_netns()
    quiet = wait_quiet(args.wait_quiet) if args.wait_quiet > 0 else None
    machine = machine_info()  # before the run: the commit the figures belong to
    tmp = Path(tempfile.mkdtemp(prefix="can_figures-"))
    try:
        session = Session(args, tmp)
        res = session.run()
        res["date"] = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
        res["machine"] = machine
        if quiet:
            res["notes"].insert(0, quiet)
        res["args"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        if isinstance(session.drive, ProcessDrive):
            res["drive_cmd"] = [Path(c).name if i == 0 else c for i, c in enumerate(session.drive.cmd)]
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for f in tmp.iterdir():
                shutil.copy2(f, args.keep / f.name)
        if args.json:
            print(json.dumps(res))
        else:
            print_text(res)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
