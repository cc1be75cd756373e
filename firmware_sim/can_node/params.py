"""The parameter dictionary lives in the drive core (:mod:`firmware_sim.core.params`); re-exported here."""

from firmware_sim.core.params import PARAMETERS, Access, ParamError, ParamSpec, ParamStatus, SdoAbort

BY_INDEX = {p.index: p for p in PARAMETERS}

__all__ = ["BY_INDEX", "PARAMETERS", "Access", "ParamError", "ParamSpec", "ParamStatus", "SdoAbort"]
