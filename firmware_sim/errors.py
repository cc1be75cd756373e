"""Errors raised by the emulated drive (firmware, plant and configuration).

Every user-facing failure derives from :class:`DriveError`, so command-line tools can print one
``error:`` line for these and let real bugs show their traceback.
"""

from __future__ import annotations


class DriveError(Exception):
    """Base of every error the drive emulator raises on purpose."""


class ConfigError(DriveError, ValueError):
    """A parameter or configuration value is outside what the model allows.

    Example scenarios:
    - ``k = 2.1`` for PTASMSC, which violates ``1 <= k < 2``;
    - a current limit of 0 A, or a tick rate that is not a positive integer.
    """


class UnknownControllerError(ConfigError):
    """A speed controller name that the firmware does not implement."""


class SimulationDivergedError(DriveError):
    """The plant state became NaN or infinite, or grew beyond physical bounds."""
