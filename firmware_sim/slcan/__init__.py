"""SLCAN (Lawicel ASCII) on a serial line: an emulated USB-CAN adapter with the drive behind it.

- :mod:`firmware_sim.slcan.protocol`: the adapter's protocol engine, bytes in → replies and frames out;
- :mod:`firmware_sim.slcan.pty_adapter`: that engine on a pseudo-terminal, bridged to a python-can bus;
- :func:`open_adapter_bus`: a private python-can virtual bus for the drive node, with the adapter on it
  (what ``pmsm-drive --interface slcan-pty`` runs).

User documentation: docs/slcan.md.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import can

from firmware_sim.slcan.protocol import BITRATES, SlcanCounters, SlcanEngine, encode_frame, line_length
from firmware_sim.slcan.pty_adapter import PtyLinkError, SlcanPtyAdapter

__all__ = ["BITRATES", "PTY_LINE_PREFIX", "PtyLinkError", "SlcanCounters", "SlcanEngine", "SlcanPtyAdapter",
           "encode_frame", "line_length", "open_adapter_bus"]

PTY_LINE_PREFIX = "slcan-pty: "
"""``pmsm-drive --interface slcan-pty`` prints ``slcan-pty: /dev/pts/N`` as its one line of stdout."""


def open_adapter_bus(link: Path | None = None, bus_bitrate: int | None = 1_000_000,
                     line_rate_baud: int | None = None) -> tuple[can.BusABC, SlcanPtyAdapter]:
    """A bus for the drive node and a started adapter on the same private virtual channel.

    Close the adapter (which shuts its own bus down) and shut the node's bus down when done.
    """
    channel = f"slcan-pty-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    adapter_bus = can.Bus(interface="virtual", channel=channel)
    try:
        adapter = SlcanPtyAdapter(adapter_bus, SlcanEngine(bus_bitrate=bus_bitrate), link=link,
                                  line_rate_baud=line_rate_baud, owns_bus=True)
    except BaseException:
        adapter_bus.shutdown()
        node_bus.shutdown()
        raise
    return node_bus, adapter.start()

