"""Worst-case CAN bus load of the cyclic messages of a database.

Frame length (classic CAN, worst-case bit stuffing), from K. Tindell, A. Burns, A. Wellings,
"Calculating Controller Area Network (CAN) message response times", Control Eng. Practice 3(8), 1995,
as corrected by R. Davis, A. Burns, R. Bril, J. Lukkien, "Controller Area Network (CAN) schedulability
analysis: Refuted, revisited and revised", Real-Time Systems 35, 2007, eq. (1)::

    bits = g + 8·s + 13 + floor((g + 8·s − 1) / 4)      g = 34 (11-bit id) or 54 (29-bit id)

``g`` counts the stuffable header/CRC bits, ``8·s`` the data, ``13`` the bits that are never stuffed
(CRC delimiter, ACK slot and delimiter, 7-bit end of frame, 3-bit interframe space). Without the
interframe space that is ``8·s + 44 + floor((34 + 8·s − 1)/4)`` for standard frames: 132 bits at
DLC 8, 135 with the 3-bit intermission that the bus is also busy for.
"""

from __future__ import annotations

from collections.abc import Mapping

from cantools.database.can import Database

from firmware_sim.errors import ConfigError

__all__ = ["INTERFRAME_SPACE_BITS", "bus_load", "cyclic_frames_per_second", "frame_bits_worst_case"]

INTERFRAME_SPACE_BITS = 3
"""Intermission between frames (bits); the bus cannot start another frame during it."""


def frame_bits_worst_case(dlc: int, extended: bool = False, *, interframe_space: bool = False) -> int:
    """Bits of a classic CAN data frame with the most stuff bits its length allows.

    :param dlc: data bytes, 0..8.
    :param extended: 29-bit identifier instead of 11-bit.
    :param interframe_space: add the 3-bit intermission (Davis et al. 2007 include it).
    :returns: ``8·dlc + 44 + floor((34 + 8·dlc − 1)/4)`` for standard frames,
        ``8·dlc + 64 + floor((54 + 8·dlc − 1)/4)`` for extended ones (plus 3 with the intermission).
    :raises ConfigError: for a DLC outside 0..8.
    """
    if isinstance(dlc, bool) or not isinstance(dlc, int) or not 0 <= dlc <= 8:
        raise ConfigError(f"classic CAN DLC must be 0..8, got {dlc!r}")
    g = 54 if extended else 34
    bits = g + 8 * dlc + 10 + (g + 8 * dlc - 1) // 4
    return bits + (INTERFRAME_SPACE_BITS if interframe_space else 0)


def cyclic_frames_per_second(db: Database, cycle_overrides: Mapping[str, float | None] | None = None
                             ) -> dict[str, float]:
    """Frames per second of each cyclic message (``GenMsgCycleTime``, ms), by name.

    :param cycle_overrides: cycle time (ms) by message name; ``None`` or 0 turns a message off, a
        positive value also makes an event message cyclic.
    :raises ConfigError: for an override naming no message or a negative cycle time.
    """
    overrides = dict(cycle_overrides or {})
    names = {m.name for m in db.messages}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"cycle_overrides name unknown messages: {', '.join(unknown)}")
    rates: dict[str, float] = {}
    for message in db.messages:
        cycle = overrides.get(message.name, message.cycle_time)
        if cycle is None or cycle == 0:
            continue
        if cycle < 0:
            raise ConfigError(f'cycle time of "{message.name}" must be >= 0 ms, got {cycle}')
        rates[message.name] = 1000.0 / cycle
    return rates


def bus_load(db: Database, cycle_overrides: Mapping[str, float | None] | None = None,
             bitrate: int = 1_000_000, *, nodes: int = 1, interframe_space: bool = True) -> float:
    """Worst-case bus load of the cyclic messages of ``db`` as a fraction of ``bitrate`` (0.25 = 25 %).

    Every cyclic message is counted once per node (a database defines one node's traffic) at its
    worst-case stuffed length; event messages (no ``GenMsgCycleTime``) are not counted unless given a
    cycle in ``cycle_overrides``.

    :param db: a CAN database with ``GenMsgCycleTime`` attributes.
    :param cycle_overrides: see :func:`cyclic_frames_per_second`.
    :param bitrate: bus bit rate (bit/s).
    :param nodes: number of drives sending the same traffic.
    :param interframe_space: count the 3-bit intermission after each frame.
    """
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise ConfigError(f"bitrate must be a whole number > 0 bit/s, got {bitrate!r}")
    if isinstance(nodes, bool) or not isinstance(nodes, int) or nodes < 1:
        raise ConfigError(f"nodes must be a whole number >= 1, got {nodes!r}")
    bits_per_second = 0.0
    for name, rate in cyclic_frames_per_second(db, cycle_overrides).items():
        message = db.get_message_by_name(name)
        bits = frame_bits_worst_case(message.length, message.is_extended_frame,
                                     interframe_space=interframe_space)
        bits_per_second += rate * bits
    return nodes * bits_per_second / bitrate
