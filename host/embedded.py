"""The embedded default: the drive node in this process, on python-can's ``virtual`` bus, in lockstep.

No vcan, no root, no second process: the node runs in a thread exactly as ``pmsm-drive`` runs it,
and the host talks to it over a private virtual channel.
"""

from __future__ import annotations

import itertools
import os
import threading
from types import TracebackType

import can

from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

_CHANNELS = itertools.count()


class EmbeddedDrive:
    """Context manager: a drive node thread on a fresh virtual channel; ``.host_bus`` is the host's end."""

    def __init__(self, cfg: DriveCfg, node_id: int = 1, controller: str = "ptasmsc-v2",
                 watchdog_timeout_s: float = 0.1) -> None:
        self.channel = f"pmsm-embedded-{os.getpid()}-{next(_CHANNELS)}"
        self._node_bus = can.Bus(interface="virtual", channel=self.channel, rx_queue_size=0)
        self.host_bus = can.Bus(interface="virtual", channel=self.channel, rx_queue_size=0)
        self.node = DriveNode(self._node_bus, Drive(cfg=cfg, controller=controller),
                              NodeCfg(node_id=node_id, watchdog_timeout_s=watchdog_timeout_s))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=serve, args=(self.node, PacingCfg(mode="lockstep"), self._stop),
                                        name="pmsm-drive-node", daemon=True)

    def __enter__(self) -> EmbeddedDrive:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.host_bus.shutdown()
        self._node_bus.shutdown()
