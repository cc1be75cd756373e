"""The ``pmsm_drive`` pytest plugin (entry point ``pytest11``: installing the package enables it).

A test asks for the ``pmsm_drive`` fixture, a factory::

    def test_spins(pmsm_drive):
        drive = pmsm_drive(node_id=1)                  # lockstep, dbc protocol, virtual bus
        bus = can.Bus(**drive.bus_kwargs)              # the code under test connects here
        ...
        drive.advance(0.5)                             # 500 ms of drive time, deterministic
        assert drive.truth().speed > 90

Every drive, thread, bus connection and process the factory started is stopped when the test ends, pass
or fail. A failing test's report gets a section ``pmsm-drive frames``: the last frames on the bus in
candump form. Options: ``--pmsm-interface``/``--pmsm-channel`` (e.g. ``socketcan``/``vcan0``: the drives
run as ``pmsm-drive`` processes on that bus), ``--pmsm-tail N`` (frames in the report, default 40).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from host.testing.drives import DriveHandle, DriveRig

__all__ = ["pmsm_drive", "pmsm_rig"]

_RIG_KEY = pytest.StashKey[DriveRig]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("pmsm-drive", "emulated PMSM drives (pmsm-drive-emu)")
    group.addoption("--pmsm-interface", default=None,
                    help="python-can interface for the drives (default: virtual, in the test process)")
    group.addoption("--pmsm-channel", default=None, help="channel on --pmsm-interface, e.g. vcan0")
    group.addoption("--pmsm-tail", type=int, default=40, help="frames shown in a failing test's report")


@pytest.fixture
def pmsm_rig(request: pytest.FixtureRequest) -> Iterator[DriveRig]:
    """The test's bus and everything started on it (see :class:`host.testing.DriveRig`)."""
    config = request.config
    rig = DriveRig(config.getoption("--pmsm-interface"), config.getoption("--pmsm-channel"),
                   tail_size=config.getoption("--pmsm-tail"))
    request.node.stash[_RIG_KEY] = rig
    try:
        yield rig
    finally:
        rig.close()


@pytest.fixture
def pmsm_drive(pmsm_rig: DriveRig) -> Callable[..., DriveHandle]:
    """Factory: ``pmsm_drive(node_id=1, protocol="dbc", pacing="lockstep", **options)`` → a DriveHandle.

    Options: ``controller``, ``watchdog_ms``, ``bench``, ``telemetry_ms`` ({message: ms}), ``drive_cfg``,
    ``time_scale`` (see :meth:`host.testing.DriveRig.start`). Call it once per drive; they share one bus.
    """

    def start(node_id: int = 1, protocol: str = "dbc", pacing: str = "lockstep", **options: Any) -> DriveHandle:
        return pmsm_rig.start(node_id, protocol, pacing, **options)

    return start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    rig = item.stash.get(_RIG_KEY, None)
    if rig is not None and report.failed and call.when in ("setup", "call"):
        report.sections.append(("pmsm-drive frames", rig.report()))
