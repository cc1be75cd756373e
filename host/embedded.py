"""The embedded default: the drive node in this process, in lockstep, on a private python-can bus.

No vcan, no root, no second process, no thread: the node is the same ``DriveNode`` as ``pmsm-drive``
runs, on the drive end of a :class:`~firmware_sim.can_node.lockstep_link.LockstepLink`; the host's
frames (its SYNCs too) are delivered to it in the host's thread, the node's frames wait on the host
end until the host reads them. Same frames, in the same order, as a node thread on a ``virtual`` bus.
"""

from __future__ import annotations

import itertools
import os
from types import TracebackType

from firmware_sim.can_node.lockstep_link import LockstepLink
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

_CHANNELS = itertools.count()


class EmbeddedDrive:
    """Context manager: a drive node on a fresh private lockstep link; ``.host_bus`` is the host's end."""

    def __init__(self, cfg: DriveCfg, node_id: int = 1, controller: str = "ptasmsc-v2",
                 watchdog_timeout_s: float = 0.1) -> None:
        self.channel = f"pmsm-embedded-{os.getpid()}-{next(_CHANNELS)}"
        self._link = LockstepLink(self.channel)
        self.host_bus = self._link.host
        self.node = DriveNode(self._link.drive, Drive(cfg=cfg, controller=controller),
                              NodeCfg(node_id=node_id, watchdog_timeout_s=watchdog_timeout_s))

    def __enter__(self) -> EmbeddedDrive:
        self._link.attach(self.node)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.node.shutdown()  # open the bridge and announce it, as the node thread did on stop
        self._link.shutdown()
