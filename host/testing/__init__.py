"""Testing against the emulated drive: the ``pmsm_drive`` pytest fixture and what it is built from.

- :mod:`.plugin`: the pytest plugin (``pytest11`` entry point ``pmsm_drive``; docs/testing.md).
- :mod:`.drives`: :class:`DriveRig` (one test's bus, drives, tap) and :class:`DriveHandle` (one drive).
- :mod:`.frames`: :class:`FrameTail`, the candump-style tail of a failing test's report.
"""

from host.testing.drives import DriveHandle, DriveRig, PlantTruth, RigError
from host.testing.frames import FrameTail, candump_line

__all__ = ["DriveHandle", "DriveRig", "FrameTail", "PlantTruth", "RigError", "candump_line"]
