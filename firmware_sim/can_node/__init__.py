"""CAN side of the drive: the DBC databases, E2E protection and bus-load arithmetic.

- :mod:`.database`: ``load_drive_db``/``load_bench_db`` and :class:`Codec` (encode/decode by name for one
  node, with E2E counters and checks and typed :class:`FrameError` kinds).
- :mod:`.e2e`: AUTOSAR E2E Profile 1 (CRC-8 SAE J1850, counter, receiver check).
- :mod:`.busload`: worst-case frame lengths and the load of a database's cyclic messages.
"""

from firmware_sim.can_node.busload import bus_load, frame_bits_worst_case
from firmware_sim.can_node.database import (
    BENCH_BASE,
    LOG_FRAME_ID_MASK,
    NODE_SHIFT,
    Codec,
    DbcNotFound,
    Decoded,
    EncodeError,
    FrameError,
    FrameErrorKind,
    UnknownMessageError,
    database_for_node,
    frame_id_for,
    load_bench_db,
    load_drive_db,
    split_frame_id,
    write_node_dbc,
)
from firmware_sim.can_node.e2e import E2EChecker, E2EReceiver, E2EStatus, crc8_j1850, e2e_p01_crc, protect

__all__ = [
    "BENCH_BASE",
    "LOG_FRAME_ID_MASK",
    "NODE_SHIFT",
    "Codec",
    "DbcNotFound",
    "Decoded",
    "E2EChecker",
    "E2EReceiver",
    "E2EStatus",
    "EncodeError",
    "FrameError",
    "FrameErrorKind",
    "UnknownMessageError",
    "bus_load",
    "crc8_j1850",
    "database_for_node",
    "e2e_p01_crc",
    "frame_bits_worst_case",
    "frame_id_for",
    "load_bench_db",
    "load_drive_db",
    "protect",
    "split_frame_id",
    "write_node_dbc",
]
