"""What the inspector needs to know about the databases and the drive's protocol, in one place.

Everything is driven from the DBCs: message names, cycle times (``GenMsgCycleTime``), send types, which
messages are E2E protected (they carry ``Crc`` and ``Counter`` signals), value tables for states and
codes. The two pieces of protocol knowledge that a DBC cannot hold are behind one function each and
call the drive's own modules, so they follow the protocol when it changes:

- :func:`node_and_base_id`: how a node id is folded into a frame id
  (:func:`firmware_sim.can_node.database.split_frame_id`);
- :func:`e2e_crc`: how a protected message's CRC is computed
  (:func:`firmware_sim.can_node.e2e.e2e_p01_crc`).

:class:`DriveRoles` names, by DBC message and signal name, the frames the drive's timeline and the
command → effect latencies are read from. A database without them still gets timing, E2E and load.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from firmware_sim.can_node import database as drive_database
from firmware_sim.can_node import e2e as drive_e2e
from host.errors import HostError

__all__ = [
    "E2E_SIGNALS",
    "DbcError",
    "DriveRoles",
    "KnownFrame",
    "MessageMatcher",
    "e2e_crc",
    "load_databases",
    "node_and_base_id",
    "uses_node_addressing",
]

E2E_SIGNALS = ("Crc", "Counter")
"""A message with both signals is E2E protected (the drive's DBC convention)."""


class DbcError(HostError):
    """A CAN database that cannot be loaded (missing, not a DBC, does not parse, no messages).

    Example scenarios:
    - ``--dbc notes.txt``;
    - a DBC with a syntax error or two signals overlapping (cantools' strict check).
    """


def load_databases(paths: list[Path] | None) -> list[tuple[str, Database]]:
    """The databases to inspect with: ``(label, database)``; the project's drive and bench DBCs by default.

    :raises DbcError: naming the file and cantools' reason.
    """
    if not paths:
        return [("drive.dbc", drive_database.load_drive_db()), ("bench.dbc", drive_database.load_bench_db())]
    out = []
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise DbcError(f"{path}: no such DBC file")
        try:
            db = cantools.database.load_file(path, strict=True)
        except Exception as exc:  # cantools raises many types (parse, strict checks, unsupported format)
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DbcError(f"{path}: the CAN database does not load: {reason}") from None
        if not isinstance(db, Database) or not db.messages:
            raise DbcError(f"{path}: not a CAN database with messages")
        out.append((path.name, db))
    return out


def node_and_base_id(arb_id: int, extended: bool) -> tuple[int, int] | None:
    """``(node, id at node 0)`` of a frame under the drive's node addressing, or None if it has none.

    The node sits in the same bits of 11-bit drive ids and 29-bit bench ids; the caller looks the base
    id up with the frame's own id format.
    """
    node, base = drive_database.split_frame_id(int(arb_id))
    return (node, base) if node else None


def uses_node_addressing(db: Database) -> bool:
    """Whether ``db`` is written the drive's way: every message defined at node 0 (no node bits in its id).

    Only such a database is matched with the drive's node addressing; any other (a vehicle's, an ECU's)
    is matched by exact id.
    """
    return all(node_and_base_id(m.frame_id, bool(m.is_extended_frame)) is None for m in db.messages)


def e2e_crc(message: DbcMessage, frame_id: int, payload: bytes) -> int:
    """The E2E CRC that ``payload`` of ``message`` sent at ``frame_id`` must carry (AUTOSAR E2E P01).

    The Data ID is a per-message ``E2EDataID`` attribute when the DBC defines one, else the low 16 bits
    of the frame id including the node (the drive's rule, as :class:`~firmware_sim.can_node.database.Codec`
    applies it: the whole id for 11-bit drive frames, ``0x8000 | node << 5 | cmd`` for 29-bit bench ones).
    """
    attribute = message.dbc.attributes.get("E2EDataID") if message.dbc is not None else None
    data_id = int(attribute.value) if attribute is not None else frame_id
    return drive_e2e.e2e_p01_crc(data_id & 0xFFFF, payload)


@dataclass(frozen=True, slots=True)
class KnownFrame:
    """A log frame id matched to a DBC message."""

    message: DbcMessage
    database: str
    node: int | None
    """Node under the drive's node addressing; None for an exact id match."""

    @property
    def label(self) -> str:
        return self.message.name if self.node is None else f"{self.message.name}@{self.node}"

    @property
    def protected(self) -> bool:
        names = {s.name for s in self.message.signals}
        return all(n in names for n in E2E_SIGNALS)


class MessageMatcher:
    """Maps (arbitration id, extended) to DBC messages: the exact id first, then the drive's node addressing
    for the databases that use it (:func:`uses_node_addressing`).

    :param exact_only: never try node addressing.
    """

    def __init__(self, databases: list[tuple[str, Database]], exact_only: bool = False) -> None:
        self._exact: dict[tuple[int, bool], tuple[DbcMessage, str]] = {}
        self._at_node0: dict[tuple[int, bool], tuple[DbcMessage, str]] = {}
        for label, db in databases:
            node_addressed = uses_node_addressing(db)
            for message in db.messages:
                key = (message.frame_id, bool(message.is_extended_frame))
                self._exact.setdefault(key, (message, label))
                if node_addressed:
                    self._at_node0.setdefault(key, (message, label))
        self._exact_only = exact_only
        self._cache: dict[tuple[int, bool], KnownFrame | None] = {}
        self.databases = databases

    def match(self, arb_id: int, extended: bool) -> KnownFrame | None:
        key = (int(arb_id), bool(extended))
        if key in self._cache:
            return self._cache[key]
        found: KnownFrame | None = None
        hit = self._exact.get(key)
        if hit is not None:
            found = KnownFrame(hit[0], hit[1], None)
        elif not self._exact_only:
            split = node_and_base_id(*key)
            if split is not None:
                hit = self._at_node0.get((split[1], key[1]))
                if hit is not None:
                    found = KnownFrame(hit[0], hit[1], split[0])
        self._cache[key] = found
        return found

    def bitrate(self) -> int | None:
        """The ``Baudrate`` attribute of the databases (bit/s), if they define one."""
        for _, db in self.databases:
            attribute = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
            if attribute is not None and int(attribute.value) > 0:
                return int(attribute.value)
        return None


@dataclass(frozen=True, slots=True)
class DriveRoles:
    """Message and signal names (as in dbc/drive.dbc) that the timeline and latency read.

    Each ``(message, signal)`` pair is looked up in the loaded databases; a missing one switches off the
    part of the report that needs it, and the report says so.
    """

    state: tuple[str, str] = ("Heartbeat", "State")
    fault: tuple[str, str] = ("Heartbeat", "FaultCode")
    controller: tuple[str, str] = ("Heartbeat", "Controller")
    emergency: str = "Emergency"
    emergency_code: str = "ErrorCode"
    emergency_register: str = "ErrorRegister"
    emergency_fault: str = "FaultCode"
    controlword: tuple[str, str] = ("Command", "Controlword")
    setpoint: tuple[str, str] = ("SpeedSetpoint", "SpeedRef")
    setpoint_echo: tuple[str, str] = ("TelemetrySpeed", "SpeedRef")
    """Telemetry signal that shows the setpoint the drive is following."""
    speed: tuple[str, str] = ("TelemetrySpeed", "Speed")
    controller_select: tuple[str, str] = ("ControllerSelect", "Controller")
    param_request: str = "ParamRequest"
    param_response: str = "ParamResponse"
    param_op: str = "Op"
    param_index: str = "Index"
    param_value: str = "Value"
    param_status: str = "Status"
    param_write: str = "Write"
    """Value-table name of the write operation in ``param_op``."""
    wall_clock: tuple[str, ...] = ("McuStatus",)
    """Messages whose content measures the machine the drive runs on (tick load, execution times), not
    the run: two identical lockstep runs differ in them. ``compare`` ignores their content by default."""
