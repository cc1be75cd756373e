"""Several emulated drives (axes) on one CAN bus, each with its own plant, node, watchdog and telemetry.

Every axis opens its own connection to the bus (a python-can ``Bus`` per axis, as separate controllers on
one cable would) and runs its own pacing thread, so the axes share nothing but the bus: a host that falls
silent for one node trips that node's watchdog only. The node ids address the frames (dbc: 1..31,
CANopen: 1..127), so each axis accepts only its own.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import can

from firmware_sim.can_node.node import TELEMETRY_PERIOD_PARAMS, DriveNode, NodeCfg
from firmware_sim.can_node.pacing import PACINGS, Face, PacingCfg, serve
from firmware_sim.config import CONTROLLER_NAMES, DriveCfg
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError

__all__ = ["PROTOCOLS", "Axis", "AxisCfg", "make_face", "parse_node_ids", "start_axes"]

PROTOCOLS = ("dbc", "canopen")


def parse_node_ids(text: str) -> list[int]:
    """``"1,2,3"`` → ``[1, 2, 3]``; ConfigError for a non-number, a duplicate or an empty item."""
    items = [item.strip() for item in text.split(",")]
    try:
        ids = [int(item) for item in items]
    except ValueError:
        raise ConfigError(f"node ids must be whole numbers separated by commas, got {text!r}") from None
    if len(set(ids)) != len(ids):
        raise ConfigError(f"node ids must differ, got {text!r}")
    return ids


@dataclass(frozen=True, slots=True)
class AxisCfg:
    """One axis: its node id and how it runs.

    Parameters
    ----------
    node_id : int
        dbc: 1..31; canopen: 1..127 (the bench only for 1..31).
    protocol : str
        ``"dbc"`` (dbc/drive.dbc + dbc/bench.dbc) or ``"canopen"`` (CiA 301/402, dbc/pmsm_drive.eds).
    pacing : str
        ``"lockstep"`` (drive time advances on the bench's SYNC) or ``"realtime"`` (wall clock).
    controller : str
        Speed controller at power-up.
    watchdog_timeout_s : float
        Command watchdog (drive seconds).
    telemetry_ms : mapping
        dbc: period (ms, 0 = off) by cyclic message name (``TelemetrySpeed``, ...), written to the node's
        telemetry-period parameters 0x0050..0x0056 at start; the same parameters stay writable over CAN.
    drive_cfg : DriveCfg
        Plant and firmware settings.
    """

    node_id: int = 1
    protocol: str = "dbc"
    pacing: str = "lockstep"
    controller: str = "ptasmsc-v2"
    watchdog_timeout_s: float = 0.1
    time_scale: float = 1.0
    bench: bool = True
    telemetry_ms: Mapping[str, float] = field(default_factory=dict)
    drive_cfg: DriveCfg = field(default_factory=DriveCfg)

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        if self.pacing not in PACINGS:
            raise ConfigError(f"pacing must be one of {', '.join(PACINGS)}, got {self.pacing!r}")
        if self.controller not in CONTROLLER_NAMES:
            raise ConfigError(f"controller must be one of {', '.join(CONTROLLER_NAMES)}, got {self.controller!r}")
        unknown = sorted(set(self.telemetry_ms) - set(TELEMETRY_PERIOD_PARAMS))
        if unknown:
            raise ConfigError(f"telemetry periods name unknown messages {', '.join(unknown)}; known: "
                              f"{', '.join(TELEMETRY_PERIOD_PARAMS)}")
        if self.telemetry_ms and self.protocol != "dbc":
            raise ConfigError("telemetry periods by message name are for the dbc protocol (CANopen: PDO event "
                              "timers over SDO)")


def make_face(bus: can.BusABC, cfg: AxisCfg) -> Face:
    """The drive of ``cfg`` behind its protocol face on ``bus`` (not yet running)."""
    drive = Drive(cfg=cfg.drive_cfg, controller=cfg.controller)
    node_cfg = NodeCfg(node_id=min(cfg.node_id, 31) if cfg.protocol == "canopen" else cfg.node_id,
                       watchdog_timeout_s=cfg.watchdog_timeout_s, bench=cfg.bench)
    if cfg.protocol == "canopen":
        from firmware_sim.canopen_face.face import CanopenFace, check_node_id

        check_node_id(cfg.node_id)
        return CanopenFace.for_drive(bus, drive, cfg.node_id, lockstep=cfg.pacing == "lockstep",
                                     core_cfg=node_cfg.core_cfg(), bench=cfg.bench)
    node = DriveNode(bus, drive, node_cfg)
    for name, period_ms in cfg.telemetry_ms.items():
        node.core.write_param(TELEMETRY_PERIOD_PARAMS[name], float(period_ms))
    return node


class Axis:
    """One running axis: its face (``.face``, a :class:`DriveNode` for dbc), its bus and its pacing thread.

    ``start()`` runs the pacing loop in a thread; ``stop()`` sets the stop event, joins the thread (the face
    opens the bridge and announces it) and shuts the axis's bus down. Both are idempotent.
    """

    def __init__(self, cfg: AxisCfg, open_bus: Callable[[], can.BusABC]) -> None:
        self.cfg = cfg
        self.bus = open_bus()
        try:
            self.face = make_face(self.bus, cfg)
        except BaseException:
            self.bus.shutdown()
            raise
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=serve, args=(self.face, PacingCfg(mode=cfg.pacing, time_scale=cfg.time_scale), self._stop),
            name=f"pmsm-axis-{cfg.node_id}", daemon=True)
        self._stopped = False

    @property
    def drive(self) -> Drive:
        """The axis's emulated drive (plant and firmware)."""
        return self.face.core.drive

    @property
    def alive(self) -> bool:
        """The pacing thread is running."""
        return self._thread.is_alive()

    def start(self) -> Axis:
        """Start the pacing thread; returns the axis."""
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0, *, shutdown_bus: bool = True) -> None:
        """Stop the pacing thread (the bridge opens), then shut the bus down unless the caller owns it."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        if shutdown_bus:
            self.bus.shutdown()


def start_axes(cfgs: Iterable[AxisCfg], open_bus: Callable[[], can.BusABC]) -> list[Axis]:
    """Build and start one :class:`Axis` per config, each on its own ``open_bus()``; all or none."""
    axes: list[Axis] = []
    try:
        for cfg in cfgs:
            axes.append(Axis(cfg, open_bus))
        for axis in axes:
            axis.start()
    except BaseException:
        for axis in axes:
            axis.stop()
        raise
    return axes
