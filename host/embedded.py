"""The embedded default: the drive node in this process, in lockstep, on a private python-can bus.

No vcan, no root, no second process, no thread: the node is the same ``DriveNode`` as ``pmsm-drive``
runs, on the drive end of a :class:`~firmware_sim.can_node.lockstep_link.LockstepLink`; the host's
frames (its SYNCs too) are delivered to it in the host's thread, the node's frames wait on the host
end until the host reads them. Same frames, in the same order, as a node thread on a ``virtual`` bus.
"""

from __future__ import annotations

import itertools
import os
import threading
from types import TracebackType

import can

from firmware_sim.can_node.lockstep_link import LockstepLink
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

_CHANNELS = itertools.count()


class EmbeddedDrive:
    """Context manager: a drive node on a fresh private lockstep link; ``.host_bus`` is the host's end.

    ``on_virtual_channel=True``: the node runs in a thread on python-can's ``virtual`` channel
    ``.channel`` instead (lockstep pacing, as ``pmsm-drive``), reachable by any virtual bus of this
    process: a stand-in for an external drive.
    """

    def __init__(self, cfg: DriveCfg, node_id: int = 1, controller: str = "ptasmsc-v2",
                 watchdog_timeout_s: float = 0.1, *, on_virtual_channel: bool = False) -> None:
        self.channel = f"pmsm-embedded-{os.getpid()}-{next(_CHANNELS)}"
        self._link: LockstepLink | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        if on_virtual_channel:
            node_bus: can.BusABC = can.Bus(interface="virtual", channel=self.channel, rx_queue_size=0)
            self.host_bus: can.BusABC = can.Bus(interface="virtual", channel=self.channel, rx_queue_size=0)
        else:
            self._link = LockstepLink(self.channel)
            node_bus, self.host_bus = self._link.drive, self._link.host
        self.node = DriveNode(node_bus, Drive(cfg=cfg, controller=controller),
                              NodeCfg(node_id=node_id, watchdog_timeout_s=watchdog_timeout_s))
        if on_virtual_channel:
            self._thread = threading.Thread(target=serve, args=(self.node, PacingCfg(mode="lockstep"), self._stop),
                                            name="pmsm-drive-node", daemon=True)

    def __enter__(self) -> EmbeddedDrive:
        if self._link is not None:
            self._link.attach(self.node)
        else:
            self._thread.start()  # type: ignore[union-attr]
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._link is not None:
            self.node.shutdown()  # open the bridge and announce it, as the node thread does on stop
            self._link.shutdown()
            return
        self._stop.set()
        self._thread.join(timeout=5.0)  # type: ignore[union-attr]
        self.host_bus.shutdown()
        self.node.bus.shutdown()
