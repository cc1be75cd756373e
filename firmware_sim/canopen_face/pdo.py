"""The drive's 4 RPDOs and 4 TPDOs (CiA 301), configured through the object dictionary.

Communication parameters 0x1400+k / 0x1800+k and mappings 0x1600+k / 0x1A00+k live in the
:class:`~firmware_sim.canopen_face.objects.ObjectStore`; this module validates SDO writes to them
(the remap sequence: COB-ID bit 31 set, sub 0 = 0, entries, sub 0 = n, bit 31 clear), packs TPDOs
from the live values and applies RPDOs to the store.

Timing, all in drive time: an RPDO of transmission type 0..240 is buffered and applied at the next
SYNC, of type 254/255 at once (the node dispatches frames at slice boundaries). A TPDO of type 0 is
sent at a SYNC when its data changed, of type n = 1..240 at every n-th SYNC, of type 254/255 at the
end of a slice when its data changed (no earlier than the inhibit time after the previous one) and
whenever its event timer expires. RTR is not supported.

Written by hand: the ``canopen`` package's PDO classes are the master's view (they send by their own
threads and have no slave-side SYNC or event logic). Its object dictionary entries do the encoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from canopen import objectdictionary as odm

from firmware_sim.canopen_face import objects as ob
from firmware_sim.canopen_face.objects import ObjectStore, SdoAbortError

PDO_COUNT = 4
NOT_VALID = 1 << 31
NO_RTR = 1 << 30
EXTENDED = 1 << 29
_RPDO_TYPES = frozenset([*range(0, 241), 254, 255])
_RESTRICTED = ((0x000, 0x000), (0x001, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F),
               (0x6E0, 0x6FF), (0x701, 0x77F), (0x780, 0x7FF))
"""CiA 301 restricted CAN-IDs: a PDO may not use them."""


@dataclass(frozen=True, slots=True)
class MapEntry:
    """One mapped object: ``var`` is None for a dummy entry (type index 0x0002..0x0007)."""

    index: int
    subindex: int
    bits: int
    var: odm.ODVariable | None


@dataclass
class _TpdoState:
    last_data: bytes | None = None
    last_sent_us: int | None = None
    sync_count: int = 0
    changed_since_sync: bool = True


@dataclass
class _RpdoState:
    pending: bytes | None = None
    last_rx_us: int | None = None
    timed_out: bool = False


@dataclass
class PdoCounters:
    """PDO receive problems (counted, never raised)."""

    length_errors: int = 0
    refused_values: int = 0
    rpdo_frames: int = 0
    tpdo_frames: int = 0


@dataclass
class PdoEngine:
    """RPDO/TPDO configuration checks, reception and transmission for one node."""

    store: ObjectStore
    counters: PdoCounters = field(default_factory=PdoCounters)

    def __post_init__(self) -> None:
        self._tpdo = [_TpdoState() for _ in range(PDO_COUNT)]
        self._rpdo = [_RpdoState() for _ in range(PDO_COUNT)]
        self.rpdo_by_id: dict[int, int] = {}
        for k in range(PDO_COUNT):
            for base, tx in ((0x1400, False), (0x1800, True)):
                self.store.add_validator(base + k, self._comm_validator(base + k, tx, 1), 1)
                self.store.add_validator(base + k, self._type_validator(tx), 2)
                if tx:
                    self.store.add_validator(base + k, self._inhibit_validator(base + k), 3)
            for base, tx in ((0x1600, False), (0x1A00, True)):
                self.store.add_validator(base + k, self._count_validator(base + k, tx), 0)
                for sub in range(1, 9):
                    self.store.add_validator(base + k, self._entry_validator(base + k, tx), sub)
        self.store.add_observer(self._on_write)
        self.rebuild()

    def reset(self) -> None:
        """After an NMT reset: no buffered data, no timers, the receive table from the (reset) objects."""
        self._tpdo = [_TpdoState() for _ in range(PDO_COUNT)]
        self._rpdo = [_RpdoState() for _ in range(PDO_COUNT)]
        self.rebuild()

    # --- configuration -----------------------------------------------------------------------
    def cob_id(self, comm_index: int) -> int:
        return int(self.store.get(comm_index, 1))

    def valid(self, comm_index: int) -> bool:
        return not self.cob_id(comm_index) & NOT_VALID

    def entries(self, map_index: int) -> list[MapEntry]:
        """The mapped objects of mapping record ``map_index`` (as sub 0 says)."""
        out = []
        for sub in range(1, int(self.store.get(map_index, 0)) + 1):
            out.append(self._entry(int(self.store.get(map_index, sub)), tx=map_index >= 0x1A00))
        return out

    def _entry(self, value: int, tx: bool) -> MapEntry:
        index, sub, bits = value >> 16, (value >> 8) & 0xFF, value & 0xFF
        if 0x0002 <= index <= 0x0007 and not tx:  # dummy entry: skips bits in an RPDO
            if sub != 0 or bits not in (8, 16, 32) or bits != {2: 8, 3: 16, 4: 32, 5: 8, 6: 16, 7: 32}[index]:
                raise SdoAbortError(ob.CANNOT_MAP)
            return MapEntry(index, sub, bits, None)
        var = self.store.variable(index, sub)
        if not var.pdo_mappable or var.data_type not in odm.NUMBER_TYPES or bits != len(var):
            raise SdoAbortError(ob.CANNOT_MAP, f"0x{index:04X}:{sub} ({bits} bits)")
        if (tx and not var.readable) or (not tx and not var.writable):
            raise SdoAbortError(ob.CANNOT_MAP, f"0x{index:04X}:{sub} cannot be mapped in this direction")
        return MapEntry(index, sub, bits, var)

    def rebuild(self) -> None:
        """Recompute the receive table after a configuration change."""
        self.rpdo_by_id = {}
        for k in range(PDO_COUNT):
            if self.valid(0x1400 + k):
                self.rpdo_by_id[self.cob_id(0x1400 + k) & 0x7FF] = k

    def tpdo_ids(self) -> set[int]:
        return {self.cob_id(0x1800 + k) & 0x7FF for k in range(PDO_COUNT) if self.valid(0x1800 + k)}

    def _on_write(self, index: int, subindex: int, value: object) -> None:
        if 0x1400 <= index <= 0x1403 or 0x1600 <= index <= 0x1603:
            self.rebuild()
            k = index & 0xF
            if index < 0x1600 and subindex == 1:
                self._rpdo[k] = _RpdoState()
        elif 0x1800 <= index <= 0x1803 or 0x1A00 <= index <= 0x1A03:
            self._tpdo[index & 0xF] = _TpdoState()

    # --- validators (SDO writes) ----------------------------------------------------------------
    def _comm_validator(self, comm_index: int, tx: bool, _sub: int):
        def check(value: object) -> None:
            value = int(value)  # type: ignore[call-overload]
            can_id = value & 0x7FF
            if value & EXTENDED or value & 0x1FFFF800:
                raise SdoAbortError(ob.VALUE_RANGE, "29-bit PDO identifiers are not supported")
            if not value & NOT_VALID:
                if any(lo <= can_id <= hi for lo, hi in _RESTRICTED):
                    raise SdoAbortError(ob.VALUE_RANGE, f"CAN-ID 0x{can_id:03X} is restricted")
                if self.valid(comm_index) and can_id != self.cob_id(comm_index) & 0x7FF:
                    raise SdoAbortError(ob.VALUE_RANGE, "the CAN-ID of a valid PDO cannot change")
                map_index = comm_index + 0x200
                if sum(e.bits for e in self.entries(map_index)) > 64:
                    raise SdoAbortError(ob.PDO_LENGTH_EXCEEDED)
        return check

    @staticmethod
    def _type_validator(tx: bool):
        def check(value: object) -> None:
            if int(value) not in _RPDO_TYPES:  # type: ignore[call-overload]
                raise SdoAbortError(ob.VALUE_RANGE, "transmission types 241-253 (RTR) are not supported")
        return check

    def _inhibit_validator(self, comm_index: int):
        def check(_value: object) -> None:
            if self.valid(comm_index):
                raise SdoAbortError(ob.DEVICE_STATE, "the inhibit time of a valid TPDO cannot change")
        return check

    def _count_validator(self, map_index: int, tx: bool):
        comm_index = map_index - 0x200

        def check(value: object) -> None:
            if self.valid(comm_index):
                raise SdoAbortError(ob.DEVICE_STATE, "set bit 31 of the COB-ID before remapping")
            n = int(value)  # type: ignore[call-overload]
            entries = [self._entry(int(self.store.get(map_index, s)), tx) for s in range(1, n + 1)]
            if sum(e.bits for e in entries) > 64:
                raise SdoAbortError(ob.PDO_LENGTH_EXCEEDED)
        return check

    def _entry_validator(self, map_index: int, tx: bool):
        comm_index = map_index - 0x200

        def check(value: object) -> None:
            if self.valid(comm_index) or int(self.store.get(map_index, 0)) != 0:
                raise SdoAbortError(ob.DEVICE_STATE, "set bit 31 of the COB-ID and sub-index 0 to 0 before remapping")
            if int(value):  # type: ignore[call-overload]
                self._entry(int(value), tx)  # type: ignore[call-overload]
        return check

    # --- reception ------------------------------------------------------------------------------
    def receive(self, k: int, data: bytes, now_us: int) -> None:
        """An RPDO frame of channel ``k`` arrived (NMT operational)."""
        entries = self.entries(0x1600 + k)
        need = sum(e.bits for e in entries) // 8
        if len(data) < need:
            self.counters.length_errors += 1
            raise PdoLengthError(k)
        self.counters.rpdo_frames += 1
        state = self._rpdo[k]
        state.last_rx_us, state.timed_out = now_us, False
        if int(self.store.get(0x1400 + k, 2)) <= 240:
            state.pending = bytes(data[:need])
        else:
            self._apply(entries, bytes(data[:need]))

    def _apply(self, entries: list[MapEntry], data: bytes) -> None:
        offset = 0
        for e in entries:
            n = e.bits // 8
            if e.var is not None:
                try:
                    self.store.write(e.index, e.subindex, data[offset:offset + n], from_pdo=True)
                except SdoAbortError:
                    self.counters.refused_values += 1
            offset += n

    def rpdo_timeouts(self, now_us: int) -> list[int]:
        """RPDO channels whose event timer (deadline) expired since their last frame (reported once)."""
        out = []
        for k, state in enumerate(self._rpdo):
            timer_ms = int(self.store.get(0x1400 + k, 5))
            if (timer_ms and self.valid(0x1400 + k) and state.last_rx_us is not None and not state.timed_out
                    and now_us - state.last_rx_us > timer_ms * 1000):
                state.timed_out = True
                out.append(k)
        return out

    def any_timed_out(self) -> bool:
        return any(state.timed_out for state in self._rpdo)

    def forget_reception(self) -> None:
        """Deadline monitoring starts again with the next RPDO (on entering operational)."""
        for state in self._rpdo:
            state.last_rx_us, state.timed_out, state.pending = None, False, None

    # --- transmission ----------------------------------------------------------------------------
    def _pack(self, map_index: int) -> bytes:
        out = bytearray()
        for e in self.entries(map_index):
            if e.var is not None:
                out += ob.encode(e.var, self.store.get(e.index, e.subindex))
        return bytes(out)

    def on_sync(self) -> None:
        """Apply the RPDOs buffered for this SYNC (before its cycle runs)."""
        for k, state in enumerate(self._rpdo):
            if state.pending is not None:
                data, state.pending = state.pending, None
                self._apply(self.entries(0x1600 + k), data)

    def sync_tpdos(self, now_us: int) -> list[tuple[int, bytes]]:
        """Synchronous TPDOs for this SYNC, sampled now."""
        frames = []
        for k, state in enumerate(self._tpdo):
            comm = 0x1800 + k
            if not self.valid(comm):
                continue
            tt = int(self.store.get(comm, 2))
            if tt > 240:
                continue
            data = self._pack(0x1A00 + k)
            if tt == 0:
                due = data != state.last_data
            else:
                state.sync_count += 1
                due = state.sync_count >= tt
                if due:
                    state.sync_count = 0
            if due:
                frames.append(self._sent(k, data, now_us))
        return frames

    def event_tpdos(self, now_us: int) -> list[tuple[int, bytes]]:
        """Event-driven TPDOs (254/255) due at the end of a slice: changed data or event timer."""
        frames = []
        for k, state in enumerate(self._tpdo):
            comm = 0x1800 + k
            if not self.valid(comm) or int(self.store.get(comm, 2)) < 254:
                continue
            data = self._pack(0x1A00 + k)
            inhibit_us = int(self.store.get(comm, 3)) * 100
            timer_us = int(self.store.get(comm, 5)) * 1000
            last = state.last_sent_us
            if last is not None and now_us - last < inhibit_us:
                continue
            changed = data != state.last_data
            timer_due = timer_us > 0 and (last is None or now_us - last >= timer_us)
            if changed or timer_due:
                frames.append(self._sent(k, data, now_us))
        return frames

    def _sent(self, k: int, data: bytes, now_us: int) -> tuple[int, bytes]:
        state = self._tpdo[k]
        state.last_data, state.last_sent_us = data, now_us
        self.counters.tpdo_frames += 1
        return self.cob_id(0x1800 + k) & 0x7FF, data

    def mark_all_changed(self) -> None:
        """Every event-driven TPDO goes out at the next slice end (on entering operational)."""
        for state in self._tpdo:
            state.last_data, state.last_sent_us = None, None


class PdoLengthError(Exception):
    """An RPDO shorter than its mapping (EMCY 0x8210)."""

    def __init__(self, k: int) -> None:
        super().__init__(f"RPDO{k + 1} shorter than its mapping")
        self.k = k
