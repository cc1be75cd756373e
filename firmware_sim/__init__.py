"""pmsm-drive-emu, the drive side: what a user imports to build, run and inspect an emulated drive.

Everything in ``__all__`` is public API (semantic versioning, CHANGELOG.md; reference: docs/api.md).
Names are imported on first use, so ``import firmware_sim`` does not compile the drive.

- the drive: :class:`Drive` (float32 FOC + speed controller + plant), :class:`DriveCfg`, ``CONTROLLER_NAMES``;
- the core and its DBC face: :class:`DriveCore`, :class:`CoreCfg`, :class:`DriveNode`, :class:`NodeCfg`,
  :class:`State`, :class:`Controlword`, :class:`Bench`;
- the bus: :class:`Codec` (encode/decode with E2E), ``load_drive_db``/``load_bench_db``, ``bus_load``;
- running it: :func:`serve` with :class:`PacingCfg`, several axes with :class:`AxisCfg`/:func:`start_axes`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_sim._lazy import lazy_exports

_EXPORTS = {
    "CONTROLLER_NAMES": "firmware_sim.config",
    "DriveCfg": "firmware_sim.config",
    "Drive": "firmware_sim.drive",
    "DriveCore": "firmware_sim.core",
    "CoreCfg": "firmware_sim.core",
    "State": "firmware_sim.core",
    "Controlword": "firmware_sim.core",
    "Bench": "firmware_sim.core",
    "DriveNode": "firmware_sim.can_node.node",
    "NodeCfg": "firmware_sim.can_node.node",
    "Codec": "firmware_sim.can_node",
    "load_drive_db": "firmware_sim.can_node",
    "load_bench_db": "firmware_sim.can_node",
    "bus_load": "firmware_sim.can_node",
    "serve": "firmware_sim.can_node.pacing",
    "PacingCfg": "firmware_sim.can_node.pacing",
    "AxisCfg": "firmware_sim.testing",
    "Axis": "firmware_sim.testing",
    "start_axes": "firmware_sim.testing",
}

__all__ = [
    "CONTROLLER_NAMES",
    "Axis",
    "AxisCfg",
    "Bench",
    "Codec",
    "Controlword",
    "CoreCfg",
    "Drive",
    "DriveCfg",
    "DriveCore",
    "DriveNode",
    "NodeCfg",
    "PacingCfg",
    "State",
    "bus_load",
    "load_bench_db",
    "load_drive_db",
    "serve",
    "start_axes",
]

__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from firmware_sim.can_node import Codec, bus_load, load_bench_db, load_drive_db
    from firmware_sim.can_node.node import DriveNode, NodeCfg
    from firmware_sim.can_node.pacing import PacingCfg, serve
    from firmware_sim.config import CONTROLLER_NAMES, DriveCfg
    from firmware_sim.core import Bench, Controlword, CoreCfg, DriveCore, State
    from firmware_sim.drive import Drive
    from firmware_sim.testing import Axis, AxisCfg, start_axes
