"""Process plumbing of the vcan integration suite (imported by conftest.py and the tests).

* :class:`Proc`: a background OS process whose stdout/stderr go to files, stopped by its own pid
  (signal, wait, then SIGKILL) and always reaped;
* :class:`Capture`: ``candump -L`` of one interface into a file, started only once a marker frame
  shows it has bound its socket, stopped with SIGINT;
* :class:`Lanes`: extra vcan interfaces (root only, e.g. inside the VM) so that the drives of
  different tests can start together without hearing each other;
* :class:`DrivePool`: ``pmsm-drive`` processes, started early so that their slow imports (a minute
  under the VM's TCG emulation) overlap.

Timings of the steps are collected in :data:`TIMINGS`; conftest.py prints them at the end of the
session (pytest shows no output of passing tests with ``-q``).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from firmware_sim.can_node.database import BENCH_BASE

VCAN_CHANNEL = os.environ.get("PMSM_VCAN_CHANNEL", "vcan0")

REPO = Path(__file__).resolve().parents[2]
BIN = REPO / ".venv" / "bin"
PYTHON = BIN / "python" if (BIN / "python").exists() else Path(sys.executable)
PMSM_DRIVE = BIN / "pmsm-drive"
PMSM_HOST = BIN / "pmsm-host"

IN_VM = os.environ.get("PMSM_IN_VCAN_VM") == "1"
SLOW = 16.0 if IN_VM else 1.0
"""Factor on wall-clock waits for things whose speed is the emulated CPU's."""
START_TIMEOUT_S = 600.0 if IN_VM else 120.0
"""Wall seconds for a Python process to import and get ready (a cold numba cache compiles ~1 min in the VM)."""

MARKER_ID = 0x7FF
"""Frame id of the capture-ready marker: node 31, bench command 0x1F, which no database defines."""

# --- timings --------------------------------------------------------------------------------------
TIMINGS: list[tuple[str, str]] = []
SESSION_T0 = time.monotonic()


def record(label: str, value: float | str, unit: str = "s") -> None:
    """Keep one figure for the end-of-session table.

    Nothing is printed: inside the VM any output of a test breaks pytest's capture (see conftest.py).
    """
    text = f"{value:.3f} {unit}" if isinstance(value, float) else str(value)
    TIMINGS.append((label, text))


# --- processes ------------------------------------------------------------------------------------
class Proc:
    """A background process with stdout/stderr in files under ``workdir``; stop() always reaps it."""

    def __init__(self, name: str, argv: Sequence[str | os.PathLike], workdir: Path, *,
                 stdin: int | None = subprocess.DEVNULL, stdout: Path | None = None) -> None:
        self.name = name
        self.argv = [str(a) for a in argv]
        self.out_path = stdout or workdir / f"{name}.out"
        self.err_path = workdir / f"{name}.err"
        self._out = open(self.out_path, "wb")  # noqa: SIM115 - closed in stop()
        self._err = open(self.err_path, "wb")  # noqa: SIM115
        self.t_start = time.monotonic()
        self.popen = subprocess.Popen(self.argv, stdin=stdin, stdout=self._out, stderr=self._err, cwd=REPO,
                                      start_new_session=True)
        self.t_end: float | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; returns its status (raises TimeoutExpired)."""
        rc = self.popen.wait(timeout=timeout)
        self._finish()
        return rc

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Send ``sig`` to this process only, wait, SIGKILL if it does not go; returns its status."""
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    self.popen.kill()
                self.popen.wait(timeout=30)
        self._finish()
        return self.popen.returncode

    def kill(self) -> int:
        return self.stop(signal.SIGKILL, timeout=30)

    def _finish(self) -> None:
        if self.t_end is None:
            self.t_end = time.monotonic()
        for f in (self._out, self._err):
            if not f.closed:
                f.close()
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            with contextlib.suppress(OSError):
                self.popen.stdin.close()

    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def elapsed(self) -> float:
        return (self.t_end or time.monotonic()) - self.t_start


class ProcRegistry:
    """Every process the suite starts; whatever is still running at the end is stopped, then killed."""

    def __init__(self) -> None:
        self._procs: list[Proc] = []
        self._lock = threading.Lock()

    def add(self, proc: Proc) -> Proc:
        with self._lock:
            self._procs.append(proc)
        return proc

    def stop_all(self) -> None:
        with self._lock:
            procs = list(self._procs)
        for p in procs:
            if p.running():
                p.stop(signal.SIGTERM, timeout=15)
            else:
                p._finish()


# --- candump captures ----------------------------------------------------------------------------
_CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)(?: ([RT]))?$")


@dataclass(frozen=True)
class BusFrame:
    """One line of a candump-format log."""

    t: float
    channel: str
    can_id: int
    data: bytes
    flag: str | None = None
    """``R``/``T`` as python-can's writer marks received/sent frames; None in candump's own output."""


def parse_candump_line(line: str) -> BusFrame | None:
    m = _CANDUMP_LINE.match(line.strip())
    if m is None:
        return None
    return BusFrame(float(m[1]), m[2], int(m[3], 16), bytes.fromhex(m[4]), m[5])


def read_candump(path: Path) -> list[BusFrame]:
    frames = []
    for line in Path(path).read_text().splitlines():
        f = parse_candump_line(line)
        if f is not None:
            frames.append(f)
    return frames


class Capture:
    """``candump -L CHANNEL[,id:mask...]`` into a file, for the duration of a ``with`` block."""

    def __init__(self, registry: ProcRegistry, channel: str, path: Path,
                 filters: Sequence[tuple[int, int]] = ()) -> None:
        self.channel = channel
        self.path = path
        spec = channel
        if filters:
            spec += "".join(f",{i:03X}:{m:03X}" for i, m in [*filters, (MARKER_ID, 0x7FF)])
        self._registry = registry
        self._argv = ["candump", "-L", spec]
        self.proc: Proc | None = None
        self._pos = 0
        self._buf = ""
        self.frames: list[BusFrame] = []
        self.rc: int | None = None

    def start(self, timeout: float = 60.0) -> Capture:
        """Start candump and return once it records (a marker frame sent with cansend shows up)."""
        self.proc = self._registry.add(Proc(f"candump-{self.path.stem}", self._argv, self.path.parent,
                                            stdout=self.path))
        deadline = time.monotonic() + timeout
        token = os.urandom(4).hex().upper()
        while True:
            subprocess.run(["cansend", self.channel, f"{MARKER_ID:03X}#{token}"], check=True, timeout=60)
            if self.wait_for(lambda f: f.can_id == MARKER_ID and f.data.hex().upper() == token, 0.3,
                             raise_on_timeout=False):
                return self
            if not self.proc.running():
                raise RuntimeError(f"candump exited early: {self.proc.stderr()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"candump on {self.channel} recorded nothing in {timeout} s")

    def poll(self) -> list[BusFrame]:
        """Read the lines written since the last call; returns the new frames."""
        with open(self.path, "rb") as f:
            f.seek(self._pos)
            chunk = f.read()
        self._pos += len(chunk)
        self._buf += chunk.decode(errors="replace")
        *lines, self._buf = self._buf.split("\n")
        new = [fr for fr in (parse_candump_line(line) for line in lines) if fr is not None]
        self.frames.extend(new)
        return new

    def wait_for(self, pred: Callable[[BusFrame], bool], timeout: float,
                 raise_on_timeout: bool = True) -> BusFrame | None:
        """First frame (already captured or new) matching ``pred`` within ``timeout`` wall seconds."""
        deadline = time.monotonic() + timeout
        checked = 0
        while True:
            self.poll()
            for fr in self.frames[checked:]:
                if pred(fr):
                    return fr
            checked = len(self.frames)
            if time.monotonic() > deadline:
                if raise_on_timeout:
                    raise TimeoutError(f"no matching frame on {self.channel} within {timeout:.0f} s "
                                       f"({len(self.frames)} frames captured)")
                return None
            time.sleep(0.05)

    def stop(self) -> list[BusFrame]:
        """Stop candump with SIGINT (as a person would with ^C); returns all frames, marker frames excluded."""
        if self.proc is not None:
            self.rc = self.proc.stop(signal.SIGINT, timeout=30)
        self.poll()
        return self.bus_frames()

    def bus_frames(self) -> list[BusFrame]:
        return [f for f in self.frames if f.can_id != MARKER_ID]

    def __enter__(self) -> Capture:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def node_filters(node_id: int) -> list[tuple[int, int]]:
    """candump filters (id, mask) passing the drive (11-bit) and bench (29-bit) frames of one node.

    candump takes an id written with 8 hex digits as a 29-bit filter.
    """
    return [(node_id << 5, 0x1F << 5), (BENCH_BASE | node_id << 5, 0x1FFFFFE0)]


def cansend(channel: str, can_id: int, data: bytes) -> str:
    """Send one frame with can-utils' cansend; returns the ``ID#HEX`` string it was given."""
    width = 8 if can_id > 0x7FF else 3  # 29-bit bench ids are written with 8 digits
    text = f"{can_id:0{width}X}#{bytes(data).hex().upper()}"
    subprocess.run(["cansend", channel, text], check=True, timeout=60)
    return text


# --- extra vcan interfaces -----------------------------------------------------------------------
@dataclass
class Lanes:
    """Interface per role; all the base channel when extra interfaces could not be made."""

    run: str
    replay: str
    watchdog: str
    cansend: str
    created: tuple[str, ...] = ()

    @property
    def separate(self) -> bool:
        return bool(self.created)


_LANE_NAMES = {"replay": "pmsmt-replay", "watchdog": "pmsmt-wdog", "cansend": "pmsmt-cansend"}


def _ip(*args: str) -> bool:
    return subprocess.run(["ip", *args], capture_output=True, timeout=30).returncode == 0


def make_lanes(base: str) -> Lanes:
    """One temporary vcan per role (all or nothing); the shared ``base`` when that is not possible.

    Only as root with iproute2 (always inside the VM); ``PMSM_VCAN_LANES=0`` forces the shared mode.
    """
    created: list[str] = []
    names = dict.fromkeys(_LANE_NAMES, base)
    if os.environ.get("PMSM_VCAN_LANES", "1") != "0" and os.geteuid() == 0 and shutil.which("ip"):
        for role, name in _LANE_NAMES.items():
            if Path("/sys/class/net", name).exists():
                _ip("link", "del", "dev", name)  # left over by a killed session
            if not (_ip("link", "add", "dev", name, "type", "vcan") and _ip("link", "set", "dev", name, "up")):
                break
            created.append(name)
            names[role] = name
        if len(created) != len(_LANE_NAMES):
            remove_lanes(created)
            created, names = [], dict.fromkeys(_LANE_NAMES, base)
    return Lanes(run=base, created=tuple(created), **names)


def remove_lanes(names: Sequence[str]) -> None:
    for name in names:
        _ip("link", "del", "dev", name)


# --- drive processes -----------------------------------------------------------------------------
@dataclass
class DriveSpec:
    channel: str
    node_id: int
    pacing: str
    extra: tuple[str, ...] = ()
    prestart: bool = True
    """Start with the pool (at the beginning of the session)."""
    nice: int = 0
    """Scheduling priority (``nice -n``); negative only as root, otherwise it stays 0."""


class DriveProc:
    """One ``pmsm-drive`` process."""

    def __init__(self, role: str, spec: DriveSpec, registry: ProcRegistry, workdir: Path) -> None:
        self.role = role
        self.spec = spec
        argv = [PMSM_DRIVE, "--interface", "socketcan", "--channel", spec.channel, "--node-id", str(spec.node_id),
                "--pacing", spec.pacing, *spec.extra]
        if spec.nice and (spec.nice > 0 or os.geteuid() == 0) and shutil.which("nice"):
            argv = ["nice", "-n", str(spec.nice), *argv]
        self.proc = registry.add(Proc(f"drive-{role}", argv, workdir))
        self.ready_s: float | None = None
        self.first_slice_s: float | None = None
        self.rc: int | None = None
        self._lock = threading.Lock()

    def wait_ready(self, timeout: float = START_TIMEOUT_S) -> None:
        """Until the node has opened its bus and printed its banner."""
        if self.ready_s is not None:
            return
        deadline = time.monotonic() + timeout
        while "pmsm-drive: node" not in self.proc.stderr():
            if not self.proc.running():
                raise RuntimeError(f"pmsm-drive ({self.role}) exited with {self.proc.popen.returncode}: "
                                   f"{self.proc.stderr()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"pmsm-drive ({self.role}) not ready after {timeout:.0f} s: {self.proc.stderr()}")
            time.sleep(0.1)
        self.ready_s = self.proc.elapsed()

    def ready(self, timeout: float = START_TIMEOUT_S) -> None:
        """Until the drive can serve a host: its banner, and for realtime pacing its first slice.

        No warm-up SYNC is needed: DriveNode loads (or compiles) the numba tick before the banner
        (``self.drive.run(0)`` in its constructor; ~10 s in the VM, ~1 min on a cold cache), so a
        lockstep drive answers its first SYNC at once and stays at drive time 0 for the host.
        """
        import can

        from firmware_sim.can_node.database import Codec

        with self._lock:
            self.wait_ready(timeout)
            if self.spec.pacing == "lockstep" or self.first_slice_s is not None:
                return
            t0 = time.monotonic()
            want = Codec(self.spec.node_id).frame_id("TelemetryTime")
            with can.Bus(interface="socketcan", channel=self.spec.channel,
                         can_filters=[{"can_id": want, "can_mask": 0x7FF, "extended": False}]) as bus:
                while (msg := bus.recv(timeout=1.0)) is None or msg.arbitration_id != want:
                    if not self.proc.running():
                        raise RuntimeError(f"pmsm-drive ({self.role}) died: {self.proc.stderr()}")
                    if time.monotonic() > t0 + timeout:
                        raise TimeoutError(f"pmsm-drive ({self.role}) sent no TelemetryTime in {timeout:.0f} s")
            self.first_slice_s = time.monotonic() - t0

    def stop(self) -> int:
        """SIGINT, as ^C: the node opens the bridge, announces it and exits 0."""
        self.rc = self.proc.stop(signal.SIGINT, timeout=60 * SLOW / 4)
        return self.rc


class DrivePool:
    """The suite's drives by role.

    ``run`` (lockstep, vcan0, node 1: the scenario run, then the stall tests) starts at once; the
    others when asked (the vcan run starts them once its host has finished, if they have lanes of
    their own): ``replay``, a fresh lockstep drive at node 1 for canplayer (on a shared vcan0 only
    after the run's drive has gone: the E2E CRC covers the frame id, so the replay cannot move to
    another node), and ``watchdog``, realtime at node 2 for the cansend bring-up and the watchdog.
    """

    def __init__(self, lanes: Lanes, registry: ProcRegistry, workdir: Path) -> None:
        self.lanes = lanes
        self.registry = registry
        self.workdir = workdir
        self.specs = {
            "run": DriveSpec(lanes.run, 1, "lockstep"),
            # realtime: ahead of the suite's own imports and runs in the scheduler, as a real-time
            # process would be (McuStatus.LateSlices shows whether it kept up)
            "watchdog": DriveSpec(lanes.watchdog, 2, "realtime",
                                  ("--time-scale", str(WATCHDOG_TIME_SCALE), "--watchdog-ms", f"{WATCHDOG_MS:g}"),
                                  prestart=False, nice=-10),
            "replay": DriveSpec(lanes.replay, 1, "lockstep", prestart=False),
        }
        self.drives: dict[str, DriveProc] = {}
        self._lock = threading.Lock()
        for role, spec in self.specs.items():
            if spec.prestart:
                self.start(role)

    def start(self, role: str) -> DriveProc:
        with self._lock:
            if role not in self.drives:
                if role == "replay" and not self.lanes.separate:
                    run = self.drives.get("run")
                    assert run is None or not run.proc.running(), "the replay drive would share node 1 with the run's"
                self.drives[role] = DriveProc(role, self.specs[role], self.registry, self.workdir)
            return self.drives[role]

    def get(self, role: str) -> DriveProc:
        """The role's drive, started if need be, and ready."""
        d = self.start(role)
        d.ready()
        return d


WATCHDOG_TIME_SCALE = 0.02 if IN_VM else 0.25
"""Drive seconds per wall second of the realtime drive. A 1 ms slice with its telemetry costs ~6-10 ms of
wall time in the VM when it has a CPU to itself, ~20+ ms while the other processes of the suite import
or run (at 0.05, 420 of 505 slices came late), so 50 ms per slice there (checked with
McuStatus.LateSlices). The 100 ms watchdog is then 5 s of wall time: room for a cansend per feed."""
WATCHDOG_MS = 100.0


