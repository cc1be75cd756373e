"""The object dictionary of the CANopen face: the EDS, loaded by the ``canopen`` package, plus live values.

:func:`load_od` reads ``dbc/pmsm_drive.eds`` with :func:`canopen.import_od` (the EDS is the single
source of truth for indices, types, access and defaults). :class:`ObjectStore` keeps the current
value of every entry, checks each access the way CiA 301 asks (access type, length, range) and raises
:class:`SdoAbortError` with the standard abort code when it refuses. The drive's process values
(statusword, velocity actual, ...) are not stored: the face registers a getter per index, evaluated
when an SDO upload or a TPDO samples them, and a validator per index that may refuse a write.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import canopen
from canopen import objectdictionary as odm

EDS_NAME = "pmsm_drive.eds"


class SdoAbortError(Exception):
    """A refused access; ``code`` is the CiA 301 SDO abort code (u32)."""

    def __init__(self, code: int, text: str = "") -> None:
        super().__init__(f"SDO abort 0x{code:08X}{': ' + text if text else ''}")
        self.code = code


# CiA 301 abort codes the drive gives (names as in canopen.sdo.constants)
TOGGLE_NOT_ALTERNATED = 0x0503_0000
INVALID_COMMAND_SPECIFIER = 0x0504_0001
UNSUPPORTED_ACCESS = 0x0601_0000
READ_WRITE_ONLY = 0x0601_0001
WRITE_READ_ONLY = 0x0601_0002
OBJECT_DOES_NOT_EXIST = 0x0602_0000
CANNOT_MAP = 0x0604_0041
PDO_LENGTH_EXCEEDED = 0x0604_0042
PARAMETER_INCOMPATIBLE = 0x0604_0043
LENGTH_MISMATCH = 0x0607_0010
LENGTH_TOO_HIGH = 0x0607_0012
LENGTH_TOO_LOW = 0x0607_0013
SUBINDEX_DOES_NOT_EXIST = 0x0609_0011
VALUE_RANGE = 0x0609_0030
VALUE_TOO_HIGH = 0x0609_0031
VALUE_TOO_LOW = 0x0609_0032
GENERAL_ERROR = 0x0800_0000
CANNOT_TRANSFER = 0x0800_0020
DEVICE_STATE = 0x0800_0022

ABORT_CODES: dict[int, str] = {
    TOGGLE_NOT_ALTERNATED: "toggle bit not alternated",
    INVALID_COMMAND_SPECIFIER: "client/server command specifier not valid",
    WRITE_READ_ONLY: "attempt to write a read-only object",
    OBJECT_DOES_NOT_EXIST: "object does not exist",
    CANNOT_MAP: "object cannot be mapped to the PDO",
    PDO_LENGTH_EXCEEDED: "mapped objects exceed the PDO length",
    PARAMETER_INCOMPATIBLE: "general parameter incompatibility (a heartbeat producer monitored twice)",
    LENGTH_MISMATCH: "data type does not match, length does not match",
    LENGTH_TOO_HIGH: "length of service parameter too high",
    LENGTH_TOO_LOW: "length of service parameter too low",
    SUBINDEX_DOES_NOT_EXIST: "sub-index does not exist",
    VALUE_RANGE: "value range of parameter exceeded",
    VALUE_TOO_HIGH: "value of parameter written too high",
    VALUE_TOO_LOW: "value of parameter written too low",
    DEVICE_STATE: "data cannot be transferred or stored because of the present device state",
}
"""Every abort code this drive sends, with its CiA 301 meaning (the EDS has no write-only object, so
0x06010001 never occurs; 0x08000000 only if the core refuses a parameter without a code)."""

Getter = Callable[[], int | float | str]
Validator = Callable[[int | float | str], None]
"""Raises SdoAbortError to refuse a value; returns to accept it."""
Observer = Callable[[int, int, int | float | str], None]


def eds_path() -> Path:
    """Path of the shipped EDS (package data next to the DBCs)."""
    return Path(str(resources.files("firmware_sim.can_node").joinpath("dbc", EDS_NAME)))


def load_od(node_id: int, path: Path | None = None) -> odm.ObjectDictionary:
    """The object dictionary of node ``node_id`` from the EDS ($NODEID resolved)."""
    return canopen.import_od(str(path or eds_path()), node_id)


def variables(od: odm.ObjectDictionary) -> list[odm.ODVariable]:
    """Every entry (sub-index) of ``od`` in index order, the dummy types left out."""
    out: list[odm.ODVariable] = []
    for index in sorted(od.indices):
        if index < 0x1000:
            continue
        obj = od[index]
        if isinstance(obj, odm.ODVariable):
            out.append(obj)
        else:
            out.extend(obj[sub] for sub in sorted(obj.subindices))
    return out


class ObjectStore:
    """Current values of the object dictionary, with CiA 301 access checks.

    Parameters
    ----------
    od : canopen.objectdictionary.ObjectDictionary
        From :func:`load_od`; its defaults are the power-on values.
    """

    def __init__(self, od: odm.ObjectDictionary) -> None:
        self.od = od
        self._values: dict[tuple[int, int], int | float | str] = {}
        self._getters: dict[tuple[int, int], Getter] = {}
        self._validators: dict[tuple[int, int | None], Validator] = {}
        self._observers: list[Observer] = []
        self.reset(0x0000, 0xFFFF)

    # --- structure ------------------------------------------------------------------------------
    def variable(self, index: int, subindex: int) -> odm.ODVariable:
        """The entry, or SdoAbortError 0x06020000 / 0x06090011."""
        if index < 0x1000 or index not in self.od.indices:
            raise SdoAbortError(OBJECT_DOES_NOT_EXIST, f"0x{index:04X}")
        obj = self.od[index]
        if isinstance(obj, odm.ODVariable):
            if subindex != 0:
                raise SdoAbortError(SUBINDEX_DOES_NOT_EXIST, f"0x{index:04X}:{subindex}")
            return obj
        if subindex not in obj.subindices:
            raise SdoAbortError(SUBINDEX_DOES_NOT_EXIST, f"0x{index:04X}:{subindex}")
        return obj[subindex]

    def reset(self, first: int, last: int) -> None:
        """Power-on values (the EDS defaults) for indices ``first``..``last``."""
        for var in variables(self.od):
            if first <= var.index <= last:
                self._values[(var.index, var.subindex)] = _default(var)

    # --- hooks ------------------------------------------------------------------------------------
    def add_getter(self, index: int, getter: Getter, subindex: int = 0) -> None:
        """Read ``index``:``subindex`` live from ``getter`` instead of the stored value."""
        self._getters[(index, subindex)] = getter

    def add_validator(self, index: int, validator: Validator, subindex: int | None = None) -> None:
        """Check writes of ``index`` (any sub-index when ``subindex`` is None) after the type and range checks."""
        self._validators[(index, subindex)] = validator

    def add_observer(self, observer: Observer) -> None:
        """Call ``observer(index, subindex, value)`` after every accepted write."""
        self._observers.append(observer)

    # --- access ------------------------------------------------------------------------------------
    def get(self, index: int, subindex: int = 0) -> int | float | str:
        """Current value (no access check)."""
        getter = self._getters.get((index, subindex))
        if getter is not None:
            return getter()
        return self._values[(index, subindex)]

    def set(self, index: int, subindex: int, value: int | float | str) -> None:
        """Store a value from inside the drive (no access check, no observers)."""
        self._values[(index, subindex)] = value

    def read(self, index: int, subindex: int) -> bytes:
        """Encoded value for an SDO upload (access checked)."""
        var = self.variable(index, subindex)
        if not var.readable:
            raise SdoAbortError(READ_WRITE_ONLY)
        return encode(var, self.get(index, subindex))

    def write(self, index: int, subindex: int, data: bytes, *, from_pdo: bool = False) -> int | float | str:
        """Decode, check and store ``data`` (SDO download or RPDO); returns the value written."""
        var = self.variable(index, subindex)
        if not var.writable:
            raise SdoAbortError(WRITE_READ_ONLY, f"0x{index:04X}:{subindex}")
        if var.data_type in odm.NUMBER_TYPES:
            size = len(var) // 8
            if len(data) != size and not from_pdo:
                raise SdoAbortError(LENGTH_TOO_HIGH if len(data) > size else LENGTH_TOO_LOW)
            data = bytes(data[:size])
        value = var.decode_raw(bytes(data))
        if isinstance(value, float) and value != value:  # NaN: outside every range
            raise SdoAbortError(VALUE_RANGE)
        if var.min is not None and value < var.min:
            raise SdoAbortError(VALUE_TOO_LOW)
        if var.max is not None and value > var.max:
            raise SdoAbortError(VALUE_TOO_HIGH)
        for key in ((index, subindex), (index, None)):
            validator = self._validators.get(key)
            if validator is not None:
                validator(value)
        self._values[(index, subindex)] = value
        for observer in self._observers:
            observer(index, subindex, value)
        return value


def _default(var: odm.ODVariable) -> int | float | str:
    if var.default is not None:
        return var.default
    if var.data_type in (odm.VISIBLE_STRING, odm.UNICODE_STRING):
        return ""
    return 0.0 if var.data_type in odm.FLOAT_TYPES else 0


def encode(var: odm.ODVariable, value: int | float | str) -> bytes:
    """Little-endian encoding of ``value`` for ``var``; integers saturate to the type's range."""
    if var.data_type in odm.INTEGER_TYPES:
        fmt = var.STRUCT_TYPES[var.data_type]
        bits = fmt.size * 8
        signed = var.data_type in odm.SIGNED_TYPES
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        return fmt.pack(min(hi, max(lo, int(value))))
    if var.data_type in odm.FLOAT_TYPES:
        return var.STRUCT_TYPES[var.data_type].pack(float(value))
    if var.data_type == odm.VISIBLE_STRING:
        return str(value).encode("ascii", errors="replace")
    return var.encode_raw(value)


def struct_of(var: odm.ODVariable) -> struct.Struct:
    """The struct of a numeric entry."""
    return var.STRUCT_TYPES[var.data_type]
