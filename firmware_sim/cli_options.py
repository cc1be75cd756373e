"""Command-line helpers shared by ``pmsm-drive`` and ``pmsm-host``: ``--set KEY=VALUE``, the bus options and
``--version`` (standard library only, so that ``--help`` is fast)."""

from __future__ import annotations

import argparse
import tomllib
from dataclasses import fields

from firmware_sim.config import GAIN_SOURCES, PRECISIONS, DriveCfg, drive_setting_names

DISTRIBUTION = "pmsm-drive-emu"

_CHOICES = {"gains": GAIN_SOURCES, "precision": PRECISIONS}


def version_text(prog: str) -> str:
    """``"<prog> <version>"``, the version from the installed package's metadata."""
    from importlib import metadata  # here: importlib.metadata costs start-up time that --help need not pay

    try:
        version = metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        version = "unknown (not installed)"
    return f"{prog} {version}"


class VersionAction(argparse.Action):
    """``--version``: print ``"<prog> <version>"`` and exit (the version looked up only when asked)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, prog: str = "", **kwargs) -> None:
        super().__init__(option_strings, dest=argparse.SUPPRESS, nargs=0, help="show the version and exit", **kwargs)
        self.prog = prog

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(version_text(self.prog or parser.prog))
        parser.exit()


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
    """-b/--bitrate and --bus-option KEY=VALUE, as python-can's tools name them (-i/-c are added per tool).

    Here, not beside ``open_bus``, so that building a parser does not import python-can.
    """
    parser.add_argument("-b", "--bitrate", type=int, default=None, help="bit rate for interfaces that take one")
    parser.add_argument("--bus-option", action="append", default=[], type=parse_bus_option, metavar="KEY=VALUE",
                        help="extra keyword argument for can.Bus (repeatable)")


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.settings`` as (key, value) pairs."""
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        type=parse_setting,
                        help="override a drive setting, e.g. speed_loop_divider=10 or gains=paper-table "
                        f"(keys: {', '.join(drive_setting_names())})")


def parse_setting(text: str) -> tuple[str, object]:
    """Parse KEY=VALUE and check VALUE's type against the setting (argparse reports the error, exit 2).

    VALUE is read as a TOML value (number, bool) or else kept as a string; a whole-number setting
    takes only a whole number, a real-valued one any number, a text one a string (of its choices).
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    if key not in drive_setting_names():
        raise argparse.ArgumentTypeError(f"unknown drive setting {key!r}; known: {', '.join(drive_setting_names())}")
    try:
        value: object = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, _check_type(key, value, raw.strip())


def _check_type(key: str, value: object, raw: str) -> object:
    default = next(f.default for f in fields(DriveCfg) if f.name == key)
    if isinstance(default, str):
        if not isinstance(value, str):
            value = raw
        choices = _CHOICES.get(key)
        if choices is not None and value not in choices:
            raise argparse.ArgumentTypeError(f"{key}={raw}: expected one of {', '.join(choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "a whole number" if isinstance(default, int) else "a number"
        raise argparse.ArgumentTypeError(f"{key}={raw}: expected {kind}")
    if isinstance(default, int) and not isinstance(value, int):
        raise argparse.ArgumentTypeError(f"{key}={raw}: expected a whole number")
    if isinstance(default, float):
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{key}={raw}: expected a finite number")
    return value
