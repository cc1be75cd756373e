"""Opening a python-can bus from command-line options (shared by ``pmsm-drive`` and ``pmsm-host``)."""

from __future__ import annotations

import can

from firmware_sim.cli_options import add_bus_options, parse_bus_option
from firmware_sim.errors import DriveError

__all__ = ["BusOpenError", "add_bus_options", "open_bus", "parse_bus_option"]


class BusOpenError(DriveError):
    """python-can could not open the requested interface and channel.

    Example scenarios:
    - ``--interface socketcan --channel vcan0`` on a kernel without vcan0;
    - a misspelt interface name, or a missing optional dependency of an interface.
    """


def open_bus(interface: str, channel: str, bitrate: int | None = None,
             options: list[tuple[str, object]] | None = None) -> can.BusABC:
    """``can.Bus(interface=..., channel=..., bitrate=..., **options)``, or BusOpenError saying why not."""
    kwargs = dict(options or [])
    if bitrate:
        kwargs["bitrate"] = bitrate
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        raise BusOpenError(f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}") from None
