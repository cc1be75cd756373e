"""Opening a python-can bus from command-line options (shared by ``pmsm-drive`` and ``pmsm-host``)."""

from __future__ import annotations

import argparse

import can

from firmware_sim.errors import DriveError


class BusOpenError(DriveError):
    """python-can could not open the requested interface and channel.

    Example scenarios:
    - ``--interface socketcan --channel vcan0`` on a kernel without vcan0;
    - a misspelt interface name, or a missing optional dependency of an interface.
    """


def parse_bus_option(text: str) -> tuple[str, object]:
    """KEY=VALUE for python-can's bus constructor; numbers and true/false are converted."""
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return key, lowered == "true"
    for cast in (int, float):
        try:
            return key, cast(raw)
        except ValueError:
            pass
    return key, raw


def add_bus_options(parser: argparse.ArgumentParser) -> None:
    """--bitrate and --bus-option KEY=VALUE (the interface and channel options differ per tool)."""
    parser.add_argument("-b", "--bitrate", type=int, default=None, help="bit rate for interfaces that take one")
    parser.add_argument("--bus-option", action="append", default=[], type=parse_bus_option, metavar="KEY=VALUE",
                        help="extra keyword argument for can.Bus (repeatable)")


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
