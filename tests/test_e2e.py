"""E2E Profile 1: CRC known answers, protect layout, and every status of the receiver check."""

from __future__ import annotations

import random

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from crccheck.crc import Crc8Autosar, Crc8SaeJ1850

from firmware_sim.can_node.e2e import (
    COUNTER_MAX,
    E2EChecker,
    E2EGenericStatus,
    E2EStatus,
    crc8_h2f,
    crc8_j1850,
    e2e_p01_crc,
    generic_status,
    next_counter,
    protect,
    read_counter,
)
from firmware_sim.errors import ConfigError, DriveError

# AUTOSAR SWS CRC library examples (data -> CRC8 SAE J1850 with 0xFF/0xFF, CRC8H2F).
SWS_VECTORS = [
    ("00000000", 0x59, 0x12),
    ("F20183", 0x37, 0xC2),
    ("0FAA0055", 0x79, 0xC6),
    ("00FF5511", 0xB8, 0x77),
    ("332255AABBCCDDEEFF", 0xCB, 0x11),
    ("926B55", 0x8C, 0x33),
    ("FFFFFFFF", 0x74, 0x6C),
]
ACCEPTED = {E2EStatus.OK, E2EStatus.OKSOMELOST, E2EStatus.INITIAL, E2EStatus.SYNC}
DATA = bytes.fromhex("0000112233445566")


@pytest.mark.parametrize(("data", "j1850", "h2f"), SWS_VECTORS)
def test_sws_known_answers(data: str, j1850: int, h2f: int) -> None:
    raw = bytes.fromhex(data)
    assert crc8_j1850(raw, start=0xFF, xor_out=0xFF) == j1850
    assert crc8_h2f(raw) == h2f
    # independent implementation (crccheck, a cantools dependency)
    assert Crc8SaeJ1850.calc(raw) == j1850
    assert Crc8Autosar.calc(raw) == h2f


def test_check_values_and_residues() -> None:
    check = b"123456789"
    assert crc8_j1850(check, 0xFF, 0xFF) == 0x4B
    assert crc8_h2f(check) == 0xDF
    # residue: register after the codeword (data + transmitted CRC), before the final XOR
    assert crc8_j1850(check + bytes([0x4B]), 0xFF, 0x00) == 0xC4
    assert crc8_h2f(check + bytes([0xDF]), 0xFF, 0x00) == 0x42


def test_tables_start_like_the_autosar_library() -> None:
    # CRC of a single byte with start 0 and no XOR is the table entry (Crc_8_Tab, Crc_8_8H2FTab).
    assert [crc8_j1850(bytes([i])) for i in range(4)] == [0x00, 0x1D, 0x3A, 0x27]
    assert [crc8_h2f(bytes([i]), 0x00, 0x00) for i in range(4)] == [0x00, 0x2F, 0x5E, 0x71]


def test_p01_default_is_zero_start_zero_xor() -> None:
    # SWS_E2E_00083: P01 uses start 0x00 and XOR 0x00, not the library's 0xFF/0xFF.
    raw = bytes.fromhex("F20183")
    assert crc8_j1850(raw) == crc8_j1850(raw, 0x00, 0x00) != crc8_j1850(raw, 0xFF, 0xFF)


def test_p01_frame_known_answer() -> None:
    frame = protect(0x1234, DATA, 1)
    assert frame.hex(" ").upper() == "C0 01 11 22 33 44 55 66"
    assert e2e_p01_crc(0x1234, frame) == 0xC0
    # CRC order: Data ID low byte, high byte, then bytes 1..7
    assert crc8_j1850(bytes([0x34, 0x12]) + frame[1:]) == 0xC0


def test_p01_crc_ignores_byte0_and_keeps_high_nibble() -> None:
    payload = bytearray(DATA)
    payload[1] = 0xA0
    frame = protect(0x1234, payload, 7)
    assert frame[1] == 0xA7 and frame[2:] == DATA[2:]
    assert e2e_p01_crc(0x1234, b"\xff" + frame[1:]) == frame[0]
    assert payload[1] == 0xA0  # input untouched


def test_p02_frame_known_answer_cross_check() -> None:
    # P02 (Data IDs 0x10..0x1F, counter 1): CRC8H2F over bytes 1..7 then DataIDList[1] = 0x11.
    frame = bytes.fromhex("B001AABBCCDDEEFF")
    assert crc8_h2f(frame[1:] + bytes([0x11])) == 0xB0
    assert compute_profile2_crc(frame, 0x11) == 0xB0


def test_counter_sequence_skips_15() -> None:
    seq = [0]
    for _ in range(16):
        seq.append(next_counter(seq[-1]))
    assert seq == [*range(15), 0, 1]
    with pytest.raises(ConfigError):
        protect(0x10, DATA, 15)
    with pytest.raises(ConfigError):
        protect(0x10, DATA, -1)
    with pytest.raises(ConfigError):
        protect(0x10000, DATA, 0)
    with pytest.raises(ConfigError):
        protect(0x10, b"\x00", 0)


def _frames(data_id: int, counters: list[int]) -> list[bytes]:
    return [protect(data_id, DATA, c) for c in counters]


def test_initial_ok_repeated() -> None:
    checker = E2EChecker(0x23, max_delta_counter=1)
    f0, f1 = _frames(0x23, [0, 1])
    assert checker.check(f0) is E2EStatus.INITIAL
    assert checker.check(f1) is E2EStatus.OK
    assert checker.check(f1) is E2EStatus.REPEATED
    assert checker.last_valid_counter == 1


def test_skipped_counters_are_oksomelost() -> None:
    checker = E2EChecker(0x23, max_delta_counter=3)
    for frame in _frames(0x23, [0, 1]):
        checker.check(frame)
    # after a good frame the window is max_delta_counter + 1 on the next call (MaxDeltaCounter++ first)
    assert checker.check(protect(0x23, DATA, 5)) is E2EStatus.OKSOMELOST
    assert checker.lost_data == 3
    assert checker.check(protect(0x23, DATA, 6)) is E2EStatus.OK
    assert checker.lost_data == 0


def test_sws_window_example() -> None:
    # SWS: last counter 1, MaxDeltaCounterInit 1 -> next reception accepts 2 and 3, not 4.
    for counter, expected in ((2, E2EStatus.OK), (3, E2EStatus.OKSOMELOST), (4, E2EStatus.WRONGSEQUENCE)):
        checker = E2EChecker(0x23, max_delta_counter=1)
        checker.check(protect(0x23, DATA, 0))
        checker.check(protect(0x23, DATA, 1))
        assert checker.check(protect(0x23, DATA, counter)) is expected, counter


def test_large_jump_is_wrongsequence_and_keeps_last_valid() -> None:
    checker = E2EChecker(0x23, max_delta_counter=2)
    for frame in _frames(0x23, [3, 4]):
        checker.check(frame)
    assert checker.check(protect(0x23, DATA, 12)) is E2EStatus.WRONGSEQUENCE
    assert checker.last_valid_counter == 4
    assert checker.check(protect(0x23, DATA, 5)) is E2EStatus.OK


def test_window_grows_while_no_new_data() -> None:
    checker = E2EChecker(0x23, max_delta_counter=1)
    checker.check(protect(0x23, DATA, 0))
    for _ in range(4):
        assert checker.check(None) is E2EStatus.NONEWDATA
    # window is now 1 + 5 calls = 6: a jump of 6 is still accepted
    assert checker.check(protect(0x23, DATA, 6)) is E2EStatus.OKSOMELOST
    assert checker.lost_data == 5


def test_wrap_from_14_to_0_is_ok() -> None:
    checker = E2EChecker(0x23)
    checker.check(protect(0x23, DATA, 13))
    assert checker.check(protect(0x23, DATA, 14)) is E2EStatus.OK
    assert checker.check(protect(0x23, DATA, 0)) is E2EStatus.OK


def test_bad_crc_and_wrong_data_id() -> None:
    checker = E2EChecker(0x23)
    frame = bytearray(protect(0x23, DATA, 0))
    frame[0] ^= 0x01
    assert checker.check(bytes(frame)) is E2EStatus.WRONGCRC
    # the same frame sent at another node's id (Data ID 0x43) does not pass as 0x23
    assert checker.check(protect(0x43, DATA, 0)) is E2EStatus.WRONGCRC
    assert checker.check(protect(0x23, DATA, 0)) is E2EStatus.INITIAL  # first good frame after errors


def test_every_single_bit_flip_is_rejected() -> None:
    good = protect(0x23, DATA, 4)
    for bit in range(64):
        checker = E2EChecker(0x23)
        corrupt = bytearray(good)
        corrupt[bit // 8] ^= 1 << (bit % 8)
        assert checker.check(bytes(corrupt)) not in ACCEPTED, bit


def test_counter_15_is_input_error_and_status_unchanged() -> None:
    checker = E2EChecker(0x23)
    checker.check(protect(0x23, DATA, 0))
    frame = bytearray(DATA)
    frame[1] = 0x0F
    frame[0] = e2e_p01_crc(0x23, frame)  # valid CRC, invalid counter
    assert read_counter(bytes(frame)) == 15
    assert checker.check(bytes(frame)) is E2EStatus.INPUTERR_WRONG
    assert checker.status is E2EStatus.INITIAL


def test_sync_after_wrongsequence() -> None:
    checker = E2EChecker(0x23, max_delta_counter=1, sync_counter_init=2)
    checker.check(protect(0x23, DATA, 0))
    assert checker.check(protect(0x23, DATA, 9)) is E2EStatus.WRONGSEQUENCE
    assert checker.last_valid_counter == 9  # resynchronised because SyncCounterInit > 0
    assert [checker.check(protect(0x23, DATA, c)) for c in (10, 11, 12)] == [
        E2EStatus.SYNC, E2EStatus.SYNC, E2EStatus.OK]


def test_sync_after_too_many_repeats() -> None:
    checker = E2EChecker(0x23, max_no_new_or_repeated_data=2)
    f0, f1 = _frames(0x23, [0, 1])
    checker.check(f0)
    for _ in range(3):
        assert checker.check(f0) is E2EStatus.REPEATED
    assert checker.check(f1) is E2EStatus.SYNC
    assert checker.check(protect(0x23, DATA, 2)) is E2EStatus.OK


def test_reset_restarts_with_initial() -> None:
    checker = E2EChecker(0x23)
    checker.check(protect(0x23, DATA, 0))
    checker.reset()
    assert checker.check(protect(0x23, DATA, 9)) is E2EStatus.INITIAL


def test_random_losses_within_window_always_accepted() -> None:
    rng = random.Random(402)
    for max_delta in (1, 2, 5, 14):
        checker = E2EChecker(0x63, max_delta_counter=max_delta)
        counter = rng.randrange(15)
        checker.check(protect(0x63, DATA, counter))
        for _ in range(300):
            step = rng.randint(1, min(max_delta + 1, COUNTER_MAX))
            counter = (counter + step) % 15
            status = checker.check(protect(0x63, DATA, counter))
            assert status is (E2EStatus.OK if step == 1 else E2EStatus.OKSOMELOST)
            assert checker.lost_data == step - 1


def test_generic_status_mapping() -> None:
    assert generic_status(E2EStatus.OK) is E2EGenericStatus.P_OK
    assert generic_status(E2EStatus.OKSOMELOST) is E2EGenericStatus.P_OK
    assert generic_status(E2EStatus.SYNC) is E2EGenericStatus.P_OK
    assert generic_status(E2EStatus.INITIAL) is E2EGenericStatus.P_WRONGSEQUENCE
    assert generic_status(E2EStatus.WRONGSEQUENCE) is E2EGenericStatus.P_WRONGSEQUENCE
    assert generic_status(E2EStatus.REPEATED) is E2EGenericStatus.P_REPEATED
    assert generic_status(E2EStatus.WRONGCRC) is E2EGenericStatus.P_ERROR
    assert generic_status(E2EStatus.INPUTERR_WRONG) is E2EGenericStatus.P_ERROR


def test_status_codes_are_autosar() -> None:
    assert {s.name: s.value for s in E2EStatus} == {
        "OK": 0x00, "NONEWDATA": 0x01, "WRONGCRC": 0x02, "SYNC": 0x03, "INITIAL": 0x04,
        "REPEATED": 0x08, "OKSOMELOST": 0x20, "WRONGSEQUENCE": 0x40, "INPUTERR_WRONG": 0x17}


@pytest.mark.parametrize("kwargs", [
    {"max_delta_counter": 0}, {"max_delta_counter": 15}, {"max_delta_counter": True},
    {"sync_counter_init": -1}, {"max_no_new_or_repeated_data": 15}])
def test_checker_config_validated(kwargs: dict[str, int]) -> None:
    with pytest.raises(ConfigError) as info:
        E2EChecker(0x23, **kwargs)
    assert isinstance(info.value, DriveError)
