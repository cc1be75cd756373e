"""Shared helpers for the tests that need a real SocketCAN interface.

These tests run only where a ``vcan0`` (or ``$PMSM_VCAN_CHANNEL``) interface
exists: on a host with the vcan module loaded, or inside the throw-away VM of
``docker/vcan-vm.sh`` (``docker/with-vcan.sh`` picks whichever is available)::

    docker/with-vcan.sh .venv/bin/python -m pytest tests/vcan -q

The integration suite's process plumbing (drives, candump captures, extra vcan
lanes) is in ``vcan_support.py``; its session fixtures are here, and so is the
end-of-session table of timings and figures.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from vcan_support import (
    IN_VM,
    PMSM_DRIVE,
    PMSM_HOST,
    PYTHON,
    REPO,
    SESSION_T0,
    START_TIMEOUT_S,
    TIMINGS,
    DrivePool,
    Lanes,
    ProcRegistry,
    make_lanes,
    record,
    remove_lanes,
)

VCAN_CHANNEL = os.environ.get("PMSM_VCAN_CHANNEL", "vcan0")

# Generous: inside the TCG VM code runs ~16x slower than on the host.
VCAN_TIMEOUT_S = float(os.environ.get("PMSM_VCAN_TIMEOUT", "10"))


def vcan_available(channel: str = VCAN_CHANNEL) -> bool:
    """True when the network interface exists (it is created up by the scripts)."""
    return Path("/sys/class/net", channel).exists()


NO_VCAN_REASON = (
    f"no {VCAN_CHANNEL} interface (/sys/class/net/{VCAN_CHANNEL} missing): run through "
    "docker/with-vcan.sh or docker/vcan-vm.sh to get one"
)


@pytest.fixture
def vcan_channel() -> str:
    """Name of the vcan interface; skips the test when it does not exist."""
    if not vcan_available():
        pytest.skip(NO_VCAN_REASON)
    return VCAN_CHANNEL


@pytest.fixture
def vcan_timeout() -> float:
    """Seconds to wait for a frame (``$PMSM_VCAN_TIMEOUT``, default 10)."""
    return VCAN_TIMEOUT_S


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Print the integration suite's timings and figures (shown even with -q and passing tests)."""
    if not TIMINGS:
        return
    terminalreporter.section("vcan integration: timings and figures")
    rows = [*TIMINGS, ("pytest session, wall (from conftest import)",
                       f"{time.monotonic() - SESSION_T0:.1f} s{' inside the vcan VM' if IN_VM else ''}")]
    width = max(len(label) for label, _ in rows)
    for label, text in rows:
        terminalreporter.write_line(f"{label:<{width}}  {text}")


@pytest.fixture(scope="session")
def lanes() -> Iterator[Lanes]:
    """vcan interfaces for the roles of the integration suite (see vcan_support.make_lanes).

    With separate lanes every drive starts at the beginning of the session; on one shared vcan0 the
    drives use distinct node ids and the replay drive starts once the run's drive is gone.
    """
    if not vcan_available():
        pytest.skip(NO_VCAN_REASON)
    lanes = make_lanes(VCAN_CHANNEL)
    record("lanes", ", ".join(f"{role}={getattr(lanes, role)}" for role in ("run", "replay", "watchdog", "cansend")))
    try:
        yield lanes
    finally:
        remove_lanes(lanes.created)


@pytest.fixture(scope="session")
def vcan_workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("vcan-integration")


@pytest.fixture(scope="session")
def proc_registry() -> Iterator[ProcRegistry]:
    """Every background process of the suite; whatever still runs at the end is stopped, then killed."""
    reg = ProcRegistry()
    try:
        yield reg
    finally:
        reg.stop_all()


WARM_UP = ("from firmware_sim.drive import Drive; from host.scenario import load_scenario; "
           "from host.simulate import simulate; d = Drive(); d.run(0); d.enable(); d.run(10, 1.0); "
           "simulate(load_scenario('scenarios/case2_step.toml'), 'ptasmsc-v2')")
"""Loads, or compiles into numba's cache, the kernels the suite's processes run: the node's tick (a 1 ms
slice), simulate's logged tick and the metric kernels that ``pmsm-host run`` evaluates with."""


def warm_numba_cache() -> float:
    """Run :data:`WARM_UP` in one process, alone; its wall seconds.

    On a cold cache (a new version of the sources) every drive and host of the suite would otherwise
    compile the same kernels side by side, about a minute each in the VM: the realtime drive at nice -10,
    started while the vcan host brings its lockstep drive up, then starves that host past the drive's 1 s
    stall window (CommandTimeout at t = 0). Warm, this takes the seconds of an import.
    """
    t0 = time.monotonic()
    subprocess.run([str(PYTHON), "-c", WARM_UP], cwd=REPO, check=True, timeout=2 * START_TIMEOUT_S,
                   capture_output=True)
    return time.monotonic() - t0


@pytest.fixture(scope="session")
def drive_pool(lanes: Lanes, proc_registry: ProcRegistry, vcan_workdir: Path) -> Iterator[DrivePool]:
    """Drives for the integration tests; all that can start now do, so their imports overlap (after one
    process has put the compiled kernels in numba's cache)."""
    for tool in ("candump", "cansend", "canplayer"):
        if shutil.which(tool) is None:
            pytest.skip(f"can-utils' {tool} is not installed")
    if not PMSM_DRIVE.exists() or not PMSM_HOST.exists():
        pytest.skip(f"{PMSM_DRIVE} / {PMSM_HOST} not installed (make: pip install -e .)")
    record("numba cache warm-up (one process, before the drives)", warm_numba_cache())
    pool = DrivePool(lanes, proc_registry, vcan_workdir)
    try:
        yield pool
    finally:
        for d in pool.drives.values():
            if d.proc.running():
                d.stop()
