"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse

from firmware_sim.cli_options import add_set_option, parse_setting
from firmware_sim.config import CONTROLLER_NAMES

__all__ = ["add_controller_option", "add_set_option", "parse_setting"]


def add_controller_option(parser: argparse.ArgumentParser, default: str = "ptasmsc-v2") -> None:
    parser.add_argument("--controller", "-c", choices=CONTROLLER_NAMES, default=default,
                        help=f"speed controller (default {default})")
