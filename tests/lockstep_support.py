"""Shared by the lockstep tests: a whole supervised run (bring-up, play, bring-down) with a fixed epoch,
so two runs' candump logs can be compared line by line."""

from __future__ import annotations

from pathlib import Path

import can

from host.scenario import Scenario
from host.supervisor import Supervisor, SupervisorCfg

EPOCH = 1_700_000_000.0
"""Wall-clock epoch of every such run (lockstep stamps are drive time + epoch)."""


def play_logged(bus: can.BusABC, log: Path, sc: Scenario, controller: str,
                cfg: SupervisorCfg | None = None) -> Supervisor:
    """Bring the drive on ``bus`` up with ``controller``, play ``sc``, bring it down; every frame in ``log``."""
    sup = Supervisor(bus, log, cfg or SupervisorCfg())
    sup.epoch = EPOCH
    try:
        sup.bring_up(controller)
        sup.play(sc)
        sup.bring_down()
    finally:
        sup.close()
    return sup
