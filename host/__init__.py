"""pmsm-drive-emu, the host side: what a user imports to command, test and analyse emulated drives.

Everything in ``__all__`` is public API (semantic versioning, CHANGELOG.md; reference: docs/api.md).
Names are imported on first use.

- the supervisor: :class:`Supervisor`, :class:`SupervisorCfg` (bring-up, play a scenario, log);
- scenarios: :class:`Scenario`, :func:`load_scenario`;
- analysis: :func:`evaluate`, ``METRIC_KEYS``, :func:`read_log`;
- testing: :class:`DriveRig`, :class:`DriveHandle`, :class:`PlantTruth` (the ``pmsm_drive`` pytest fixture's
  parts; docs/testing.md), :class:`EmbeddedDrive`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_sim._lazy import lazy_exports

_EXPORTS = {
    "Supervisor": "host.supervisor",
    "SupervisorCfg": "host.supervisor",
    "Scenario": "host.scenario",
    "load_scenario": "host.scenario",
    "evaluate": "host.analysis",
    "METRIC_KEYS": "host.analysis",
    "read_log": "host.analysis.canlog",
    "DriveRig": "host.testing",
    "DriveHandle": "host.testing",
    "PlantTruth": "host.testing",
    "EmbeddedDrive": "host.embedded",
}

__all__ = [
    "METRIC_KEYS",
    "DriveHandle",
    "DriveRig",
    "EmbeddedDrive",
    "PlantTruth",
    "Scenario",
    "Supervisor",
    "SupervisorCfg",
    "evaluate",
    "load_scenario",
    "read_log",
]

__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from host.analysis import METRIC_KEYS, evaluate
    from host.analysis.canlog import read_log
    from host.embedded import EmbeddedDrive
    from host.scenario import Scenario, load_scenario
    from host.supervisor import Supervisor, SupervisorCfg
    from host.testing import DriveHandle, DriveRig, PlantTruth
