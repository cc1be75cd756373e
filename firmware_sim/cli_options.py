"""The ``--set KEY=VALUE`` drive-setting option, shared by ``pmsm-drive`` and ``pmsm-host``."""

from __future__ import annotations

import argparse
import tomllib

from firmware_sim.config import drive_setting_names


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.settings`` as (key, value) pairs."""
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        type=parse_setting,
                        help="override a drive setting, e.g. speed_loop_divider=10 or gains=paper-table "
                        f"(keys: {', '.join(drive_setting_names())})")


def parse_setting(text: str) -> tuple[str, object]:
    """Parse KEY=VALUE; VALUE is read as a TOML value (number, bool) or else kept as a string."""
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
    return key, value
