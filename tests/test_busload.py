"""Worst-case frame lengths and the bus load of the default cyclic traffic."""

from __future__ import annotations

import pytest

from firmware_sim.can_node.busload import bus_load, cyclic_frames_per_second, frame_bits_worst_case
from firmware_sim.can_node.database import load_bench_db, load_drive_db
from firmware_sim.errors import ConfigError


@pytest.mark.parametrize("dlc", range(9))
def test_standard_frame_formula(dlc: int) -> None:
    assert frame_bits_worst_case(dlc) == 8 * dlc + 44 + (34 + 8 * dlc - 1) // 4
    assert frame_bits_worst_case(dlc, extended=True) == 8 * dlc + 64 + (54 + 8 * dlc - 1) // 4
    assert frame_bits_worst_case(dlc, interframe_space=True) == frame_bits_worst_case(dlc) + 3


def test_known_lengths() -> None:
    # Davis et al. 2007: 135 bits (11-bit id) and 160 bits (29-bit id) for 8 data bytes, with the
    # 3-bit interframe space; 55 and 80 bits for an empty frame.
    assert frame_bits_worst_case(8) == 132
    assert frame_bits_worst_case(8, interframe_space=True) == 135
    assert frame_bits_worst_case(8, extended=True, interframe_space=True) == 160
    assert frame_bits_worst_case(0, interframe_space=True) == 55
    assert frame_bits_worst_case(0, extended=True, interframe_space=True) == 80


@pytest.mark.parametrize("dlc", [-1, 9, 64, True])
def test_bad_dlc(dlc: int) -> None:
    with pytest.raises(ConfigError):
        frame_bits_worst_case(dlc)


def test_default_drive_traffic_below_half_of_1_mbit() -> None:
    db = load_drive_db()
    load = bus_load(db)
    rates = cyclic_frames_per_second(db)
    print(f"\ndrive bus load (one node, worst-case stuffing, with intermission): {load:.2%} of 1 Mbit/s; "
          f"{sum(rates.values()):.0f} frames/s")
    assert load < 0.5, f"default telemetry of one drive loads 1 Mbit/s to {load:.2%}"
    # 2 x 1000 + 4 x 100 + 20 + 2 x 10 frames/s of 135 bits
    assert sum(rates.values()) == pytest.approx(2340)
    assert load == pytest.approx(2340 * 135 / 1e6)
    assert bus_load(db, interframe_space=False) == pytest.approx(2340 * 132 / 1e6)


def test_drive_plus_bench_below_half() -> None:
    total = bus_load(load_drive_db()) + bus_load(load_bench_db())
    assert total < 0.5, f"drive + bench load 1 Mbit/s to {total:.2%}"
    # BenchStatus at 1 ms on a 29-bit id: 160 bits with the intermission
    assert bus_load(load_bench_db()) == pytest.approx(1000 * 160 / 1e6)
    print(f"\ndrive + bench: {total:.2%} of 1 Mbit/s")


def test_overrides_nodes_and_bitrate() -> None:
    db = load_drive_db()
    base = bus_load(db)
    no_current = bus_load(db, {"TelemetryCurrent": None})
    assert base - no_current == pytest.approx(1000 * 135 / 1e6)
    # an event message made cyclic counts too
    assert bus_load(db, {"Emergency": 100}) == pytest.approx(base + 10 * 135 / 1e6)
    assert bus_load(db, bitrate=500_000) == pytest.approx(2 * base)
    assert bus_load(db, nodes=3) == pytest.approx(3 * base)
    with pytest.raises(ConfigError):
        bus_load(db, {"NoSuchMessage": 10})
    with pytest.raises(ConfigError):
        bus_load(db, {"Heartbeat": -1})
    with pytest.raises(ConfigError):
        bus_load(db, bitrate=0)
    with pytest.raises(ConfigError):
        bus_load(db, nodes=0)
