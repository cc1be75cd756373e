"""Argument helpers shared by several subcommands (standard library only: ``--help`` stays fast)."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator

from firmware_sim.cli_options import add_set_option, parse_setting
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES

__all__ = ["add_controller_option", "add_gains_option", "add_set_option", "controllers_to_run",
           "parse_setting", "progress_bar"]


def add_controller_option(parser: argparse.ArgumentParser) -> None:
    """``--controller NAME``; without it every controller the scenario lists runs (``-c`` is the channel)."""
    parser.add_argument("--controller", "-C", choices=CONTROLLER_NAMES, default=None, metavar="NAME",
                        help="speed controller, one of " + ", ".join(CONTROLLER_NAMES) +
                        " (default: every controller the scenario's `controllers` lists, one after the other, "
                        "overlaid in one plot)")


def add_gains_option(parser: argparse.ArgumentParser) -> None:
    """``--gains`` (same as ``--set gains=...``; default: the scenario's, else equations)."""
    parser.add_argument("--gains", choices=GAIN_SOURCES, default=None,
                        help="PTASMSC gain source, same as --set gains=... (default: the scenario's [drive] gains, "
                        "else equations)")


def add_scenario_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario TOML file, or the name of a shipped one (e.g. case2_step; "
                        "`pmsm-host scenarios` lists them)")


def controllers_to_run(chosen: str | None, listed: tuple[str, ...]) -> tuple[str, ...]:
    """The controllers a command runs: the chosen one, else the scenario's list."""
    return (chosen,) if chosen else tuple(listed)


@contextlib.contextmanager
def progress_bar(total: float, desc: str, unit: str) -> Iterator[Callable[[float], None]]:
    """A tqdm bar on stderr (hidden when stderr is not a terminal); yields ``update(amount)``."""
    import sys

    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, disable=None, file=sys.stderr, leave=False,
              bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} {unit} [{elapsed}<{remaining}]") as bar:
        yield bar.update
