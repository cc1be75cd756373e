"""Command-line helpers shared by ``pmsm-drive`` and ``pmsm-host``: ``--set KEY=VALUE`` and ``--version``."""

from __future__ import annotations

import argparse
import tomllib
from dataclasses import fields
from importlib import metadata

from firmware_sim.config import GAIN_SOURCES, PRECISIONS, DriveCfg, drive_setting_names

DISTRIBUTION = "pmsm-drive-emu"

_CHOICES = {"gains": GAIN_SOURCES, "precision": PRECISIONS}


def version_text(prog: str) -> str:
    """``"<prog> <version>"``, the version from the installed package's metadata."""
    try:
        version = metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        version = "unknown (not installed)"
    return f"{prog} {version}"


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
