"""The two CAN databases (``dbc/drive.dbc``, ``dbc/bench.dbc``) and a codec bound to one node.

The DBC files are the single source of truth: names, layouts, scaling, ranges and cycle times all come
from them, and nothing here packs signal bytes by hand (only the E2E CRC byte is patched, by
:mod:`firmware_sim.can_node.e2e`).

Frame ids: every message is defined at node 0. A drive at node ``N`` (1..31) sends and receives drive
messages at the 11-bit id ``N << 5 | cmd`` and bench messages at the 29-bit id
``BENCH_BASE | N << 5 | cmd`` (``BENCH_BASE`` = 0x1BE08000): no bench frame can be taken for a CANopen
service (11-bit, 0x000-0x7FF) or a drive frame, even by a tool that ignores the IDE bit.
:func:`database_for_node` and :func:`write_node_dbc` give a copy with the ids of one node filled in, for
tools that cannot mask.
"""

from __future__ import annotations

import math
import numbers
import struct
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from firmware_sim.can_node.e2e import E2EReceiver, E2EStatus, next_counter, protect
from firmware_sim.errors import ConfigError, DriveError

__all__ = [
    "BENCH_BASE",
    "BENCH_DBC",
    "CMD_MASK",
    "DBC_DIR",
    "DLC",
    "DRIVE_DBC",
    "LOG_FRAME_ID_MASK",
    "NODE_ID_MAX",
    "NODE_ID_MIN",
    "NODE_SHIFT",
    "Codec",
    "DbcNotFound",
    "Decoded",
    "EncodeError",
    "FrameError",
    "FrameErrorKind",
    "UnknownMessageError",
    "database_for_node",
    "frame_id_for",
    "load_bench_db",
    "load_drive_db",
    "split_frame_id",
    "write_node_dbc",
]

DBC_DIR = Path(__file__).parent / "dbc"
"""Folder holding the databases: a link to ``<repo>/dbc`` in a checkout, a copy in an installed wheel."""
DRIVE_DBC = DBC_DIR / "drive.dbc"
BENCH_DBC = DBC_DIR / "bench.dbc"

NODE_SHIFT = 5
"""Frame id = ``node_id << NODE_SHIFT | cmd``."""
CMD_MASK = 0x1F
"""Command bits of a frame id."""
NODE_MASK = 0x1F << NODE_SHIFT
BENCH_BASE = 0x1BE08000
"""29-bit id of the bench messages at node 0 (``| node << 5 | cmd``); its low 16 bits (0x8000 | ...)
are the E2E Data ID of a bench frame, never equal to a drive frame's Data ID (0x021..0x3FF)."""
LOG_FRAME_ID_MASK = 0x1FFFFC1F
"""``cantools decode -m 0x1FFFFC1F``: clears only the node bits, keeps drive and bench frames apart."""
NODE_ID_MIN, NODE_ID_MAX = 1, 31
DLC = 8
"""Every frame of both databases carries exactly 8 data bytes."""

E2E_SIGNALS = ("Crc", "Counter")
"""A message with both signals is E2E Profile 1 protected (CRC byte 0, counter low nibble of byte 1)."""

FrameErrorKind = Literal["length", "format", "crc", "counter", "range", "unknown"]
Which = Literal["drive", "bench"]


class DbcNotFound(DriveError, FileNotFoundError):  # noqa: N818 - name fixed by the project's API
    """A database file is missing.

    Example scenarios:
    - the package was installed without the repository's ``dbc/`` folder;
    - ``dbc/drive.dbc`` was renamed or deleted.
    """


class UnknownMessageError(DriveError, KeyError):
    """A message name that neither database defines.

    Example scenarios:
    - ``codec.encode("SpeedSetPoint", ...)`` (wrong case);
    - a name from an old database version (ODrive's ``Axis0_...`` names).
    """

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class EncodeError(DriveError, ValueError):
    """Signal values that the database cannot encode.

    Example scenarios:
    - a missing or misspelt signal name, or a signal of another message;
    - ``SpeedRef=1500`` rad/s (maximum 1000), or a NaN/infinite value;
    - a node id outside 1..31.
    """


class FrameError(DriveError):
    """A received frame addressed to this node that must not be used.

    ``kind`` tells the receive-error class, so a drive can count each one:

    - ``"length"``: DLC other than 8;
    - ``"format"``: a CAN FD frame or a remote (RTR) frame (the databases define classic data frames);
    - ``"crc"``: E2E CRC wrong (E2E status WRONGCRC);
    - ``"counter"``: E2E counter repeated, too far ahead, or 15 (REPEATED, WRONGSEQUENCE, INPUTERR_WRONG);
    - ``"range"``: a signal outside its [minimum, maximum], or not finite;
    - ``"unknown"``: a command number that the databases do not define.

    Example scenarios:
    - a host sends ``SpeedSetpoint`` twice with the same counter (``"counter"``);
    - a bit flip on the wire that the CAN CRC missed (``"crc"``).
    """

    def __init__(self, kind: FrameErrorKind, frame_id: int, detail: str, *, name: str | None = None,
                 node_id: int | None = None, signals: Mapping[str, int | float] | None = None,
                 e2e: E2EStatus | None = None) -> None:
        where = f'"{name}"' if name else "frame"
        super().__init__(f"{kind} error in {where} id {frame_id:#05x}: {detail}")
        self.kind: FrameErrorKind = kind
        #: Arbitration id of the frame.
        self.frame_id = frame_id
        #: Message name, or ``None`` for an unknown command.
        self.name = name
        #: Node the frame was addressed to.
        self.node_id = node_id
        #: Decoded signals when the payload could be decoded (``"range"``, ``"counter"``), else ``None``.
        self.signals = dict(signals) if signals is not None else None
        #: E2E status for ``"crc"`` and ``"counter"`` errors.
        self.e2e = e2e
        self.detail = detail


@dataclass(frozen=True, slots=True)
class Decoded:
    """A received frame decoded by :meth:`Codec.decode`."""

    name: str
    node_id: int
    frame_id: int
    signals: dict[str, int | float]
    """Physical values (``decode_choices=False``: value-table signals are plain ints)."""
    data: bytes
    timestamp: float = 0.0
    e2e: E2EStatus | None = None
    """E2E result for protected messages checked on decode (OK, OKSOMELOST, INITIAL or SYNC)."""
    bus: Which = field(default="drive")


def _load(path: Path) -> Database:
    if not path.is_file():
        raise DbcNotFound(f"CAN database not found: {path} (expected in the repository's dbc/ folder)")
    db = cantools.database.load_file(path, strict=True)
    if not isinstance(db, Database):  # pragma: no cover - a .dbc always loads as a CAN database
        raise DbcNotFound(f"{path} is not a CAN database")
    return db


def load_drive_db() -> Database:
    """Load ``dbc/drive.dbc`` (messages at node 0), strictly checked.

    :raises DbcNotFound: if the file is missing.
    """
    return _load(DRIVE_DBC)


def load_bench_db() -> Database:
    """Load ``dbc/bench.dbc`` (messages at node 0, 29-bit ids ``BENCH_BASE | cmd``), strictly checked.

    :raises DbcNotFound: if the file is missing.
    """
    return _load(BENCH_DBC)


def _check_node(node_id: int) -> int:
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not NODE_ID_MIN <= node_id <= NODE_ID_MAX:
        raise ConfigError(f"CAN node id must be a whole number {NODE_ID_MIN}..{NODE_ID_MAX}, got {node_id!r}")
    return node_id


def frame_id_for(base_id: int, node_id: int) -> int:
    """Frame id of a message defined at node 0 (``base_id``) when sent by/to ``node_id``."""
    return (base_id & ~NODE_MASK) | _check_node(node_id) << NODE_SHIFT


def split_frame_id(frame_id: int) -> tuple[int, int]:
    """``(node_id, base_id)`` of a drive (11-bit) or bench (29-bit) frame id; ``base_id`` is the id at node 0."""
    return (frame_id & NODE_MASK) >> NODE_SHIFT, frame_id & ~NODE_MASK


def database_for_node(node_id: int, which: Which = "drive") -> Database:
    """A fresh copy of one database with every frame id set for ``node_id``.

    For tools without a frame-id mask (CANalyzer, SavvyCAN, ``cantools.tester``). Names, layouts and
    attributes are unchanged.
    """
    _check_node(node_id)
    if which not in ("drive", "bench"):
        raise ConfigError(f'database must be "drive" or "bench", got {which!r}')
    db = load_drive_db() if which == "drive" else load_bench_db()
    for message in db.messages:
        message.frame_id = frame_id_for(message.frame_id, node_id)
    db.refresh()
    return db


def write_node_dbc(node_id: int, path: str | Path, which: Which = "drive") -> Path:
    """Write :func:`database_for_node` as a DBC file, e.g. ``drive_node1.dbc``; returns the path."""
    path = Path(path)
    cantools.database.dump_file(database_for_node(node_id, which), path, database_format="dbc")
    return path


@dataclass(frozen=True, slots=True)
class _Field:
    """One signal's place in the payload word (little-endian bit numbering) and its conversion."""

    name: str
    shift: int
    length: int
    signed: bool
    float_format: str | None
    """``struct`` format of a float signal (``<f``/``<d``), None for an integer signal."""
    to_raw: Callable[[float], int | float]
    to_scaled: Callable[..., int | float]


def _to_raw_source(f: _Field, conversion: object, value: str, env: dict[str, object]) -> str:
    """Python expression of cantools' ``numeric_scaled_to_raw`` for ``conversion`` applied to ``value``:
    the same operations on the same constants as cantools (so the same rounding), inlined for the two
    plain conversions; any other conversion (value tables ...) calls cantools' own method."""
    kind = type(conversion)
    if kind is cantools.database.conversion.IdentityConversion:
        return value if conversion.is_float else f"round({value})"  # type: ignore[attr-defined]
    if kind is cantools.database.conversion.LinearConversion:
        expr = f"({value} - {conversion.offset!r}) / {conversion.scale!r}"  # type: ignore[attr-defined]
        return expr if conversion.is_float else f"round({expr})"  # type: ignore[attr-defined]
    env[f"to_raw_{f.name}"] = f.to_raw
    return f"to_raw_{f.name}({value})"


def _to_scaled_source(f: _Field, conversion: object, raw: str, env: dict[str, object]) -> str:
    """Python expression of cantools' ``raw_to_scaled(raw, decode_choices=False)`` (see :func:`_to_raw_source`)."""
    kind = type(conversion)
    if kind is cantools.database.conversion.IdentityConversion:
        return raw
    if kind is cantools.database.conversion.LinearConversion:
        return f"{raw} * {conversion.scale!r} + {conversion.offset!r}"  # type: ignore[attr-defined]
    env[f"to_scaled_{f.name}"] = f.to_scaled
    return f"to_scaled_{f.name}({raw}, False)"


class _Packer:
    """The payload layout of one message, built once from its cantools definition.

    The DBC stays the only source of the layout: start bits, lengths, signedness, float types and the
    conversions (cantools' own arithmetic on cantools' constants, so rounding is cantools') all come
    from the loaded message; only the bit packing is done here, as one integer, instead of by
    cantools' general (validating, big- and little-endian) codec. :meth:`pack` and :meth:`unpack` are
    generated once per message from those definitions (one straight-line function each, no loop over
    the signals). ``tests/test_packers.py`` checks them against cantools on every message, on edge and
    random values.
    """

    def __init__(self, message: DbcMessage, accept: Mapping[str, tuple[float, float]] | None = None,
                 saturate: Mapping[str, tuple[float, float, int | float, int | float]] | None = None) -> None:
        self.length = message.length
        fields = []
        conversions = []
        for s in message.signals:
            if s.byte_order != "little_endian" or s.multiplexer_ids or s.is_multiplexer:
                raise ValueError(f'signal {s.name} of "{message.name}": only plain little-endian signals')
            if not s.name.isidentifier():
                raise ValueError(f'signal {s.name} of "{message.name}": not a Python identifier')
            fmt = None
            if s.is_float:
                fmt = {32: "<f", 64: "<d"}[s.length]
            fields.append(_Field(s.name, s.start, s.length, s.is_signed, fmt, s.conversion.numeric_scaled_to_raw,
                                 s.conversion.raw_to_scaled))
            conversions.append(s.conversion)
        self.fields = tuple(fields)
        self.names = frozenset(f.name for f in fields)
        env: dict[str, object] = {"struct": struct, "int_from_bytes": int.from_bytes}
        pack_lines = ["def pack(values):", "    word = 0"]
        unpack_lines = ["def unpack(data):", "    word = int_from_bytes(data, 'little')"]
        checks: list[str | None] = []  # after each value of unpack: its range check in unpack_in_range
        for i, (f, conversion) in enumerate(zip(fields, conversions, strict=True)):
            mask = (1 << f.length) - 1
            raw = _to_raw_source(f, conversion, f"values[{f.name!r}]", env)
            if f.float_format is not None:
                pack_lines.append(f"    word |= int_from_bytes(struct.pack({f.float_format!r}, {raw}), 'little') "
                                  f"<< {f.shift}")
                unpack_lines.append(f"    raw = struct.unpack({f.float_format!r}, ((word >> {f.shift}) & {mask})"
                                    f".to_bytes({f.length // 8}, 'little'))[0]")
            else:
                pack_lines.append(f"    word |= (int({raw}) & {mask}) << {f.shift}")
                unpack_lines.append(f"    raw = (word >> {f.shift}) & {mask}")
                if f.signed:
                    unpack_lines.append(f"    if raw >> {f.length - 1}:")
                    unpack_lines.append(f"        raw -= {1 << f.length}")
            unpack_lines.append(f"    v{i} = {_to_scaled_source(f, conversion, 'raw', env)}")
            checks.extend([None] * (len(unpack_lines) - len(checks) - 1))
            if accept is not None:
                low, high = accept[f.name]
                checks.append(f"    if not {float(low)!r} <= v{i} <= {float(high)!r}:\n        return None")
            else:
                checks.append(None)
        pack_lines.append(f"    return word.to_bytes({self.length}, 'little')")
        saturated_lines: list[str] = []
        if saturate is not None:  # pack(values clamped to [low, high]: below low -> minimum, above high -> maximum)
            saturated_lines = ["def pack_saturated(values):", f"    if len(values) != {len(fields)}:",
                               "        return None", "    word = 0"]
            for f, pack_line in zip(fields, pack_lines[2:-1], strict=True):
                low, high, minimum, maximum = saturate[f.name]
                saturated_lines += [f"    v = values.get({f.name!r}, None)",
                                    "    if (type(v) is not float and type(v) is not int) or v != v:",
                                    "        return None",  # missing, not a plain number, or NaN: the general path
                                    f"    if not {float(low)!r} <= v <= {float(high)!r}:",
                                    f"        v = {minimum!r} if v < {float(low)!r} else {maximum!r}",
                                    pack_line.replace(f"values[{f.name!r}]", "v")]  # the line of pack, on v
            saturated_lines.append(pack_lines[-1])
        result = "    return {" + ", ".join(f"{f.name!r}: v{i}" for i, f in enumerate(fields)) + "}"
        checked_lines = ["def unpack_in_range(data):"] + [
            line + ("" if check is None else "\n" + check) for line, check in zip(unpack_lines[1:], checks[1:],
                                                                                 strict=True)]
        unpack_lines.append(result)
        checked_lines.append(result)
        source = "\n".join(pack_lines + unpack_lines + (checked_lines if accept is not None else [])
                            + saturated_lines)
        exec(compile(source, f"<packer of {message.name}>", "exec"), env)  # source built above from the DBC only
        self.pack: Callable[[Mapping[str, int | float]], bytes] = env["pack"]  # type: ignore[assignment]
        """Payload of physical ``values`` (every signal, numbers in range: the caller checked)."""
        self.unpack: Callable[[bytes], dict[str, int | float]] = env["unpack"]  # type: ignore[assignment]
        """Physical values of a payload of the message's length (value tables as plain ints)."""
        self.unpack_in_range: Callable[[bytes], dict[str, int | float] | None] | None = env.get(
            "unpack_in_range")  # type: ignore[assignment]
        """:attr:`unpack`, or None if a value is outside its ``accept`` range [low, high] (or NaN); None
        when built without ``accept``."""
        self.pack_saturated: Callable[[Mapping[str, object]], bytes | None] | None = env.get(
            "pack_saturated")  # type: ignore[assignment]
        """:attr:`pack` of every signal's value clamped by ``saturate`` ((low, high, minimum, maximum): below
        low it is minimum, above high maximum); None if a signal is missing, extra, not an int or float, or
        NaN. None when built without ``saturate``."""


def _packer(message: DbcMessage, accept: Mapping[str, tuple[float, float]] | None = None,
            saturate: Mapping[str, tuple[float, float, int | float, int | float]] | None = None) -> _Packer | None:
    try:
        return _Packer(message, accept, saturate)
    except (ValueError, KeyError):
        return None  # a layout the packer does not cover: cantools' codec serves it


@dataclass(slots=True)
class _Entry:
    message: DbcMessage
    bus: Which
    protected: bool
    limits: tuple[tuple[str, float | None, float | None, float], ...]
    """(signal, minimum, maximum, tolerance) for the range checks."""
    packer: _Packer | None
    """Fast codec from the DBC (None: cantools' codec)."""
    user_signals: frozenset[str]
    """Signals the caller gives to :meth:`Codec.encode` (all but the E2E ``Crc`` and ``Counter``)."""
    bounds: dict[str, tuple[float, float]]
    """[minimum, maximum] of each signal (± the largest float where the DBC gives none)."""
    accept: tuple[tuple[str, float, float], ...]
    """(signal, lowest, highest) a received value may have: the range widened by the tolerance."""


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _entry(message: DbcMessage, bus: Which) -> _Entry:
    names = {s.name for s in message.signals}
    limits = tuple(
        (s.name, s.minimum, s.maximum, abs(s.conversion.scale) * 1e-6) for s in message.signals)
    protected = all(n in names for n in E2E_SIGNALS)
    big = sys.float_info.max  # finite, so an infinite value is never "in range"
    bounds = {s.name: (-big if s.minimum is None else float(s.minimum),
                       big if s.maximum is None else float(s.maximum)) for s in message.signals}
    accept = tuple((name, -big if low is None else low - tol, big if high is None else high + tol)
                   for name, low, high, tol in limits)
    saturate = None if protected else {  # what encode_saturated does to each value (unprotected messages)
        s.name: (*bounds[s.name], s.minimum, s.maximum) for s in message.signals}
    return _Entry(message, bus, protected, limits,
                  _packer(message, {name: (low, high) for name, low, high in accept}, saturate),
                  frozenset(names - set(E2E_SIGNALS)) if protected else frozenset(names), bounds, accept)


def _message_factory() -> Callable[[int, bytes, bool], can.Message]:
    """``make(frame_id, data, extended)``: a classic 8-byte data frame to send (``is_rx`` False, no time stamp),
    as ``can.Message(arbitration_id=..., data=..., is_extended_id=..., dlc=8, ...)`` builds it, at a third of
    the cost (the slots set directly). Checked against ``can.Message.__init__`` here, slot by slot: a
    python-can whose Message has other slots gets ``__init__`` itself."""
    new, message = can.Message.__new__, can.Message

    def direct(frame_id: int, data: bytes, extended: bool) -> can.Message:
        m = new(message)
        m.timestamp = 0.0
        m.arbitration_id = frame_id
        m.is_extended_id = extended
        m.is_remote_frame = m.is_error_frame = m.is_fd = m.is_rx = m.bitrate_switch = False
        m.error_state_indicator = False
        m.channel = None
        m.data = bytearray(data)
        m.dlc = DLC
        return m

    def by_init(frame_id: int, data: bytes, extended: bool) -> can.Message:
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended, dlc=DLC,
                           is_remote_frame=False, is_fd=False, is_rx=False)

    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    try:
        a, b = direct(0x123, bytes(range(8)), True), by_init(0x123, bytes(range(8)), True)
        same = all(getattr(a, s) == getattr(b, s) and type(getattr(a, s)) is type(getattr(b, s)) for s in slots)
    except AttributeError:
        same = False
    return direct if same else by_init


_new_frame = _message_factory()

_PLAIN_NUMBERS = (int, float)
_EXTENDED_KEY = 1 << 29
"""Added to a 29-bit frame id in id-keyed lookups, so a 29-bit id never meets an 11-bit one."""


def _plain_in_range(entry: _Entry, values: Mapping[str, object]) -> bool:
    """Every value a finite int/float within its signal's [minimum, maximum], exactly the signals due:
    what cantools' strict encode accepts without question (anything else goes through cantools)."""
    if values.keys() != entry.user_signals:
        return False
    bounds = entry.bounds
    for key, value in values.items():
        if type(value) not in _PLAIN_NUMBERS:
            return False
        low, high = bounds[key]
        if not low <= value <= high:  # False for NaN
            return False
    return True


class Codec:
    """Encode and decode the frames of one node with both databases.

    Parameters
    ----------
    node_id : int
        This node's id, 1..31. Frames of other nodes decode to ``None``.
    drive_db, bench_db : Database, optional
        Databases at node 0; loaded from ``dbc/`` when not given.
    max_delta_counter : int
        Largest accepted E2E counter step of the receivers (see :class:`~.e2e.E2EReceiver`).

    Sending: :meth:`encode` owns the E2E counter of each protected message (0..14, wrapping) and writes
    the CRC. Receiving: :meth:`decode` checks length, E2E (one checker per message and node) and ranges,
    and raises :class:`FrameError` with the class of the fault.
    """

    def __init__(self, node_id: int, *, drive_db: Database | None = None, bench_db: Database | None = None,
                 max_delta_counter: int = 2) -> None:
        self._node_id = _check_node(node_id)
        self.drive_db = drive_db if drive_db is not None else load_drive_db()
        self.bench_db = bench_db if bench_db is not None else load_bench_db()
        self._max_delta_counter = max_delta_counter
        E2EReceiver(0, max_delta_counter)  # validate now, not on the first frame
        self._by_name: dict[str, _Entry] = {}
        self._by_base_id: dict[int, _Entry] = {}
        for db, bus in ((self.drive_db, "drive"), (self.bench_db, "bench")):
            for message in db.messages:
                entry = _entry(message, bus)  # type: ignore[arg-type]
                base = message.frame_id
                ok = (message.is_extended_frame and base & ~CMD_MASK == BENCH_BASE) if bus == "bench" else (
                    not message.is_extended_frame and base & ~CMD_MASK == 0)
                if not ok:
                    raise ConfigError(
                        f'message "{message.name}" ({bus}.dbc) must be defined at node 0 with '
                        f"{'the 29-bit id BENCH_BASE | cmd' if bus == 'bench' else 'the 11-bit id cmd'}, "
                        f"got {base:#x}")
                if message.name in self._by_name or base in self._by_base_id:
                    raise ConfigError(f'message "{message.name}" ({base:#x}) is defined twice')
                self._by_name[message.name] = entry
                self._by_base_id[base] = entry
        self._tx_counter: dict[str, int] = {}
        self._checkers: dict[tuple[str, int], E2EReceiver] = {}
        self._frame_ids = {name: frame_id_for(e.message.frame_id, node_id) for name, e in self._by_name.items()}
        self._by_node_key = {fid | (_EXTENDED_KEY if self._by_name[name].bus == "bench" else 0): self._by_name[name]
                             for name, fid in self._frame_ids.items()}
        """This node's messages by frame id (| _EXTENDED_KEY for a 29-bit id): the receive path's lookup."""
        self._rx_fast = {key: (e.message.name, e.packer.unpack_in_range) for key, e in self._by_node_key.items()
                         if e.packer is not None and e.packer.unpack_in_range is not None}
        """(name, range-checked unpacker) of this node's messages by id key: the reader's path."""
        self._saturated_tx = {name: (e.packer.pack_saturated, self._frame_ids[name], e.bus == "bench")
                              for name, e in self._by_name.items()
                              if e.packer is not None and e.packer.pack_saturated is not None}
        """(saturating packer, frame id, 29-bit) of each unprotected message: the sender's path."""

    @property
    def node_id(self) -> int:
        """This codec's node id."""
        return self._node_id

    @property
    def message_names(self) -> tuple[str, ...]:
        """Names of all messages of both databases."""
        return tuple(self._by_name)

    def _lookup(self, name: str) -> _Entry:
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownMessageError(
                f'unknown CAN message "{name}"; drive.dbc and bench.dbc define: '
                f"{', '.join(sorted(self._by_name))}") from None

    def message(self, name: str) -> DbcMessage:
        """The cantools message definition (at node 0) named ``name``.

        :raises UnknownMessageError: if neither database defines it.
        """
        return self._lookup(name).message

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name`` at this node."""
        return frame_id_for(self._lookup(name).message.frame_id, self._node_id)

    def is_protected(self, name: str) -> bool:
        """Whether message ``name`` carries E2E Profile 1 protection."""
        return self._lookup(name).protected

    def encode(self, name: str, /, **signals: int | float | str) -> can.Message:
        """Encode message ``name`` for this node as a classic 8-byte standard frame.

        Give every signal except ``Crc`` and ``Counter`` (value-table signals also take the choice name,
        e.g. ``Controller="PTASMSC_V2"``). For protected messages the codec sets the counter (0, 1, ...,
        14, 0, ...) per message and writes the E2E CRC. Fault injection may pass ``Counter`` (used as is,
        the managed counter does not advance) and ``Crc`` (written as is instead of the computed CRC).

        :raises UnknownMessageError: for an unknown name.
        :raises EncodeError: for missing or extra signals, values out of range, NaN or infinity.
        """
        entry = self._lookup(name)
        if entry.packer is not None and _plain_in_range(entry, signals):
            return self._pack(entry, name, signals)
        values = dict(signals)
        for key, value in values.items():
            if _is_number(value) and not math.isfinite(float(value)):  # type: ignore[arg-type]
                raise EncodeError(f'cannot encode "{name}": signal {key} is {value}, not a finite number')
        forced_crc = values.pop("Crc", None) if entry.protected else None
        counter = 0
        advance = False
        if entry.protected:
            given = values.pop("Counter", None)
            advance = given is None
            counter = self._tx_counter.get(name, 0) if given is None else given  # type: ignore[assignment]
            values["Crc"] = 0
            values["Counter"] = counter
        try:
            data = entry.message.encode(values, strict=True)
        except (cantools.database.EncodeError, KeyError, ValueError, TypeError) as exc:
            raise EncodeError(f'cannot encode "{name}": {exc}') from None
        fid = frame_id_for(entry.message.frame_id, self._node_id)
        if entry.protected:
            data = protect(fid & 0xFFFF, data, int(counter))
            if forced_crc is not None:
                data = bytes((int(forced_crc) & 0xFF,)) + data[1:]  # type: ignore[arg-type]
            if advance:
                self._tx_counter[name] = next_counter(int(counter))
        return can.Message(arbitration_id=fid, data=data, is_extended_id=entry.bus == "bench", dlc=DLC,
                           is_remote_frame=False, is_fd=False, is_rx=False)

    def _pack(self, entry: _Entry, name: str, signals: Mapping[str, int | float]) -> can.Message:
        """:meth:`encode` of values already known to be valid, with the message's packer."""
        fid = self._frame_ids[name]
        if entry.protected:
            counter = self._tx_counter.get(name, 0)
            data = protect(fid & 0xFFFF, entry.packer.pack({**signals, "Crc": 0, "Counter": counter}),  # type: ignore[union-attr]
                           counter)
            self._tx_counter[name] = next_counter(counter)
        else:
            data = entry.packer.pack(signals)  # type: ignore[union-attr]
        return _new_frame(fid, data, entry.bus == "bench")

    def encode_saturated(self, name: str, /, **signals: int | float | str) -> can.Message:
        """:meth:`encode` after clamping numeric values to each signal's [minimum, maximum].

        For telemetry, where a value beyond the scale (a speed past 1000 rad/s during a fault) should
        be sent as the scale's end rather than stop the sender. NaN still raises :class:`EncodeError`.
        """
        return self.encode_saturated_from(name, signals)

    def encode_saturated_from(self, name: str, values: Mapping[str, int | float | str]) -> can.Message:
        """:meth:`encode_saturated` of the signal values in a mapping (a sender's hot path: no keywords)."""
        fast = self._saturated_tx.get(name)
        if fast is not None:  # an unprotected message: at once
            pack_saturated, fid, extended = fast
            data = pack_saturated(values)
            if data is not None:
                return _new_frame(fid, data, extended)
        entry = self._lookup(name)
        bounds = entry.bounds
        if entry.packer is not None and values.keys() == entry.user_signals:  # the common case, at once
            fast: Mapping[str, int | float | str] = values
            for key, value in values.items():
                if type(value) not in _PLAIN_NUMBERS or value != value:  # value != value: NaN
                    break
                low, high = bounds[key]
                if not low <= value <= high:  # type: ignore[operator]
                    if fast is values:
                        fast = dict(values)
                    signal = entry.message.get_signal_by_name(key)
                    fast[key] = signal.minimum if value < low else signal.maximum  # type: ignore[index,operator]
            else:
                return self._pack(entry, name, fast)  # type: ignore[arg-type]
        clamped: dict[str, int | float | str] = {}
        for key, value in values.items():
            limits = bounds.get(key)
            if limits is not None and _is_number(value):
                if value < limits[0]:  # type: ignore[operator]
                    value = entry.message.get_signal_by_name(key).minimum
                elif value > limits[1]:  # type: ignore[operator]
                    value = entry.message.get_signal_by_name(key).maximum
            clamped[key] = value
        return self.encode(name, **clamped)

    def _classify(self, msg: can.Message) -> tuple[_Entry, int] | None:
        if not self.addressed_to_node(msg):
            return None
        fid = msg.arbitration_id
        base = split_frame_id(fid)[1]
        entry = self._by_base_id.get(base)
        if entry is None:
            raise FrameError("unknown", fid, f"command {base & CMD_MASK:#04x} is not defined in "
                             f"{'bench' if msg.is_extended_id else 'drive'}.dbc", node_id=self._node_id)
        return entry, fid

    @staticmethod
    def is_bench_frame(msg: can.Message) -> bool:
        """The frame has a bench id (29-bit ``BENCH_BASE | node << 5 | cmd``), of any node."""
        return msg.is_extended_id and msg.arbitration_id & ~(NODE_MASK | CMD_MASK) == BENCH_BASE

    def addressed_to_node(self, msg: can.Message) -> bool:
        """Acceptance filter: a drive (11-bit) or bench (29-bit) id of this node, whatever its command."""
        if msg.is_error_frame:
            return False
        fid = msg.arbitration_id
        if msg.is_extended_id:
            if fid & ~(NODE_MASK | CMD_MASK) != BENCH_BASE:
                return False
        elif fid > 0x3FF:
            return False
        return (fid & NODE_MASK) >> NODE_SHIFT == self._node_id

    def decode(self, msg: can.Message, *, e2e: bool = True) -> Decoded | None:
        """Decode a received frame addressed to this node.

        Checks, in this order: command known, classic data frame, 8 data bytes, E2E CRC and counter
        (protected messages, when ``e2e`` is true; this advances the message's checker), signal ranges.

        :returns: ``None`` for frames of other nodes, extended ids and error frames.
        :raises FrameError: with ``kind`` ``"unknown"``, ``"length"``, ``"crc"``, ``"counter"`` or
            ``"range"`` (and ``"format"`` for CAN FD and remote frames).
        """
        parts = self._decode_parts(msg, e2e)
        if parts is None:
            return None
        entry, fid, data, signals, status = parts
        return Decoded(name=entry.message.name, node_id=self._node_id, frame_id=fid, signals=signals, data=data,
                       timestamp=msg.timestamp, e2e=status, bus=entry.bus)

    def decode_signals(self, msg: can.Message) -> tuple[str, dict[str, int | float]] | None:
        """``(name, signals)`` of :meth:`decode` with ``e2e=False``, without building a :class:`Decoded`
        (a reader that only looks, as a host logging the drive's frames: same checks, same errors)."""
        if not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd) and msg.dlc == DLC:  # the common case
            fid = msg.arbitration_id
            fast = self._rx_fast.get(fid | _EXTENDED_KEY if msg.is_extended_id else fid)
            if fast is not None:
                data = msg.data
                if len(data) == DLC:
                    signals = fast[1](data)
                    if signals is not None:
                        return fast[0], signals
        parts = self._decode_parts(msg, False)  # anything else: every check, in order, with its error
        return None if parts is None else (parts[0].message.name, parts[3])

    def _decode_parts(self, msg: can.Message, e2e: bool
                      ) -> tuple[_Entry, int, bytes, dict[str, int | float], E2EStatus | None] | None:
        """The work of :meth:`decode`: (entry, frame id, payload, signals, E2E status) or None."""
        fid = msg.arbitration_id
        entry = None if msg.is_error_frame else self._by_node_key.get(fid | _EXTENDED_KEY if msg.is_extended_id
                                                                      else fid)
        if entry is None:  # not one of this node's messages: the full acceptance and lookup say why
            found = self._classify(msg)
            if found is None:
                return None
            entry, fid = found
        name = entry.message.name
        if msg.is_remote_frame or msg.is_fd:
            kind = "remote" if msg.is_remote_frame else "CAN FD"
            raise FrameError("format", fid, f"{kind} frames are not used", name=name, node_id=self._node_id)
        data = bytes(msg.data)
        if msg.dlc != DLC or len(data) != DLC:
            raise FrameError("length", fid, f"expected DLC {DLC}, got {msg.dlc} ({len(data)} data bytes)",
                             name=name, node_id=self._node_id)
        status: E2EStatus | None = None
        if e2e and entry.protected:
            status = self._checker(name).check(data)
            if status is E2EStatus.WRONGCRC:
                raise FrameError("crc", fid, f"E2E CRC {data[0]:#04x} is wrong", name=name,
                                 node_id=self._node_id, e2e=status)
            if status not in (E2EStatus.OK, E2EStatus.OKSOMELOST, E2EStatus.INITIAL, E2EStatus.SYNC):
                raise FrameError("counter", fid, f"E2E counter {data[1] & 0x0F} gives {status.name}",
                                 name=name, node_id=self._node_id, e2e=status,
                                 signals=self._raw_decode(entry, data))
        packer = entry.packer
        if packer is not None and packer.unpack_in_range is not None:
            signals = packer.unpack_in_range(data)
            if signals is not None:  # every value within its range: the common case, checked at once
                return entry, fid, data, signals, status
        signals = self._raw_decode(entry, data)
        for key, lowest, highest in entry.accept:
            value = signals[key]
            if not lowest <= value <= highest:  # also NaN and infinity (the bounds are finite)
                _, low, high, _ = next(lim for lim in entry.limits if lim[0] == key)
                raise FrameError("range", fid, f"signal {key} = {value} is outside [{low}, {high}]",
                                 name=name, node_id=self._node_id, signals=signals, e2e=status)
        return entry, fid, data, signals, status

    def decode_or_error(self, msg: can.Message, *, e2e: bool = True) -> Decoded | FrameError | None:
        """:meth:`decode`, returning the :class:`FrameError` instead of raising it."""
        try:
            return self.decode(msg, e2e=e2e)
        except FrameError as exc:
            return exc

    @staticmethod
    def _raw_decode(entry: _Entry, data: bytes) -> dict[str, int | float]:
        if entry.packer is not None and len(data) == entry.packer.length:
            return entry.packer.unpack(data)
        return entry.message.decode(data, decode_choices=False, allow_truncated=False)  # type: ignore[return-value]

    def _checker(self, name: str) -> E2EReceiver:
        key = (name, self._node_id)
        checker = self._checkers.get(key)
        if checker is None:
            fid = frame_id_for(self._by_name[name].message.frame_id, self._node_id)
            checker = self._checkers[key] = E2EReceiver(fid & 0xFFFF, self._max_delta_counter)
        return checker

    def check_e2e(self, item: Decoded | can.Message) -> E2EStatus:
        """Run the receive-side E2E check of this node for one frame (for ``decode(..., e2e=False)``).

        Each call advances the message's checker, so checking a frame that :meth:`decode` already
        checked reports it REPEATED.

        :raises FrameError: ``"unknown"`` or ``"length"`` for frames :meth:`decode` would reject so;
            ``ConfigError`` if the message is not E2E protected or belongs to another node.
        """
        if isinstance(item, Decoded):
            if item.node_id != self._node_id:
                raise ConfigError(
                    f"frame of node {item.node_id} checked by the codec of node {self._node_id}")
            name, data = item.name, item.data
        else:
            found = self._classify(item)
            if found is None:
                raise ConfigError(f"frame {item.arbitration_id:#x} is not addressed to node {self._node_id}")
            name, data = found[0].message.name, bytes(item.data)
            if item.is_remote_frame or item.is_fd:
                raise FrameError("format", item.arbitration_id, "remote and CAN FD frames are not used",
                                 name=name, node_id=self._node_id)
            if len(data) != DLC:
                raise FrameError("length", item.arbitration_id, f"expected {DLC} data bytes, got {len(data)}",
                                 name=name, node_id=self._node_id)
        if not self._by_name[name].protected:
            raise ConfigError(f'message "{name}" has no E2E protection')
        return self._checker(name).check(data)

    def reset_e2e(self) -> None:
        """Forget all E2E sequences: counters restart at 0, checkers expect an INITIAL frame."""
        self._tx_counter.clear()
        self._checkers.clear()
