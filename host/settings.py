"""Which drive settings are in force: one resolution order for ``simulate`` and ``run``.

defaults (:class:`~firmware_sim.config.DriveCfg`) < the scenario's ``[drive]`` table < the command
line. The command line has two spellings for some settings (``--gains X`` and ``--set gains=X``,
``--tick-hz N`` and ``--set tick_hz=N``); giving one setting two different values is an error, not a
silent pick. The run's meta file records the result and where each value came from.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, replace

from firmware_sim.config import DriveCfg
from firmware_sim.errors import ConfigError
from host.errors import HostError, UsageError
from host.scenario import Scenario, drive_overrides


@dataclass(frozen=True)
class Settings:
    """Drive settings in force and the origin of each: ``"default"``, ``"scenario"`` or ``"command line"``."""

    cfg: DriveCfg
    source: Mapping[str, str]

    def as_meta(self) -> dict[str, object]:
        """JSON-ready: every setting's value and, for those not at their default, where it came from."""
        return {"values": asdict(self.cfg),
                "from": {k: v for k, v in self.source.items() if v != "default"}}


def command_line_settings(pairs: Iterable[tuple[str, object]],
                          spellings: Mapping[str, tuple[str, object | None]] | None = None) -> dict[str, object]:
    """Merge ``--set`` pairs and the dedicated options into one mapping.

    ``spellings`` maps a setting to (option text, value or None when not given), e.g.
    ``{"gains": ("--gains", args.gains)}``. Raises UsageError when one setting gets two values.
    """
    merged: dict[str, object] = {}
    spelled: dict[str, str] = {}
    for key, value in pairs:
        _put(merged, spelled, key, value, f"--set {key}={value}")
    for key, (option, value) in (spellings or {}).items():
        if value is not None:
            _put(merged, spelled, key, value, f"{option} {value}")
    return merged


def _put(merged: dict[str, object], spelled: dict[str, str], key: str, value: object, text: str) -> None:
    if key in merged and merged[key] != value:
        raise UsageError(f"argument {text} conflicts with {spelled[key]}")
    merged[key] = value
    spelled.setdefault(key, text)


def resolve_settings(sc: Scenario, cli: Mapping[str, object] | None = None) -> Settings:
    """defaults < scenario ``[drive]`` < ``cli``; UsageError if the command line alone is invalid."""
    cli = dict(cli or {})
    scenario = drive_overrides(sc)
    try:
        replace(DriveCfg(), **cli)  # type: ignore[arg-type]
    except (ConfigError, TypeError) as exc:
        if not _only_cross_field(exc, scenario):
            raise UsageError(f"argument --set: {exc}") from None
    try:
        cfg = replace(DriveCfg(), **{**scenario, **cli})  # type: ignore[arg-type]
    except (ConfigError, TypeError) as exc:
        raise HostError(f"{sc.path}: drive settings of the scenario with the command line's: {exc}") from None
    source = {name: ("command line" if name in cli else "scenario" if name in scenario else "default")
              for name in asdict(cfg)}
    return Settings(cfg, source)


def _only_cross_field(exc: Exception, scenario: Mapping[str, object]) -> bool:
    """A check between settings (dc_link_min_v < v_dc_v < dc_link_max_v) that the scenario's may satisfy."""
    return "drive settings need" in str(exc) and bool(scenario)
