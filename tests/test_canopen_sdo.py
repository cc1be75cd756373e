"""SDO server of the CANopen face: every abort code the drive gives, segmented transfer, bad requests.

Raw SDO frames (CiA 301 command bytes) into a face stepped by the test; each abort code of
``objects.ABORT_CODES`` is provoked by the request that CiA 301 says earns it.
"""

from __future__ import annotations

import random
import struct

import pytest
from canopen_rig import CanopenRig, abort_code

from firmware_sim.canopen_face import objects as ob


@pytest.fixture
def rig():
    r = CanopenRig()
    yield r
    r.close()


def _initiate(ccs_byte: int, index: int, sub: int, payload: bytes = b"\0" * 4) -> bytes:
    return struct.pack("<BHB", ccs_byte, index, sub) + payload


def test_segmented_upload_of_the_device_name(rig):
    assert rig.upload(0x1008) == b"pmsm-drive-emu emulated PMSM drive (CiA 402)"
    first = rig.sdo_raw(_initiate(0x40, 0x1008, 0))
    assert first[0] == 0x41 and struct.unpack_from("<L", first, 4)[0] == 44  # segmented, size given


def test_expedited_upload_and_download(rig):
    assert rig.read_int(0x1000) == 0x00020192
    assert rig.download(0x6083, 0, 500_000, 4) is None
    assert rig.read_int(0x6083) == 500_000
    assert rig.core.profile_accel == pytest.approx(500.0)  # written through to the core parameter


def test_segmented_download_of_a_number(rig):
    assert rig.sdo_raw(_initiate(0x21, 0x6083, 0, struct.pack("<L", 4)))[0] == 0x60
    seg = rig.sdo_raw(bytes([0x00 | (7 - 4) << 1 | 1]) + struct.pack("<L", 700_000) + b"\0" * 3)
    assert seg[0] == 0x20
    assert rig.read_int(0x6083) == 700_000


def _provoke(rig: CanopenRig) -> dict[int, int | None]:
    """One request per abort code; returns {expected code: code answered}."""
    got: dict[int, int | None] = {}
    # toggle bit: segmented upload whose first segment request has toggle 1
    rig.sdo_raw(_initiate(0x40, 0x1008, 0))
    got[ob.TOGGLE_NOT_ALTERNATED] = abort_code(rig.sdo_raw(bytes([0x70]) + b"\0" * 7))
    got[ob.INVALID_COMMAND_SPECIFIER] = abort_code(rig.sdo_raw(_initiate(0xE0, 0x1000, 0)))
    got[ob.WRITE_READ_ONLY] = rig.download(0x6041, 0, 1, 2)
    got[ob.OBJECT_DOES_NOT_EXIST] = abort_code(rig.sdo_raw(_initiate(0x40, 0x5FFF, 0)))
    # mapping: set RPDO1 invalid, count 0, then map the statusword (read-only) into it
    assert rig.download(0x1400, 1, 0x80000000 | 0x200 + rig.node_id, 4) is None
    assert rig.download(0x1600, 0, 0, 1) is None
    got[ob.CANNOT_MAP] = rig.download(0x1600, 1, 0x60410010, 4)
    assert rig.download(0x1A00, 0, 2, 1) == ob.DEVICE_STATE  # TPDO1 still valid: no remapping
    assert rig.download(0x1800, 1, 0x80000000 | 0x180 + rig.node_id, 4) is None
    assert rig.download(0x1A00, 0, 0, 1) is None
    for sub, entry in ((1, 0x606C0020), (2, 0x606B0020), (3, 0x60FF0020)):
        assert rig.download(0x1A00, sub, entry, 4) is None
    got[ob.PDO_LENGTH_EXCEEDED] = rig.download(0x1A00, 0, 3, 1)
    got[ob.PARAMETER_INCOMPATIBLE] = None
    assert rig.download(0x1016, 1, 0x007F0064, 4) is None
    got[ob.PARAMETER_INCOMPATIBLE] = rig.download(0x1016, 2, 0x007F00C8, 4)
    # segmented download whose data is shorter than the size it announced
    rig.sdo_raw(_initiate(0x21, 0x6083, 0, struct.pack("<L", 4)))
    got[ob.LENGTH_MISMATCH] = abort_code(rig.sdo_raw(bytes([0x00 | (7 - 3) << 1 | 1]) + b"\x01\x02\x03" + b"\0" * 4))
    got[ob.LENGTH_TOO_HIGH] = abort_code(rig.sdo_raw(_initiate(0x23, 0x6040, 0, b"\x06\0\0\0")))
    got[ob.LENGTH_TOO_LOW] = abort_code(rig.sdo_raw(_initiate(0x2F, 0x6083, 0, b"\x01\0\0\0")))
    got[ob.SUBINDEX_DOES_NOT_EXIST] = abort_code(rig.sdo_raw(_initiate(0x40, 0x1018, 9)))
    got[ob.VALUE_RANGE] = rig.download(0x6060, 0, 4, 1, signed=True)  # profile torque: not supported
    got[ob.VALUE_TOO_HIGH] = rig.download(0x2000, 0, 9, 1)
    got[ob.VALUE_TOO_LOW] = rig.download(0x6072, 0, 0, 2)
    rig.operational_enabled()
    got[ob.DEVICE_STATE] = rig.download(0x607F, 0, 100_000, 4)  # the speed limit: bridge off only
    return got


def test_every_abort_code_the_drive_gives(rig):
    got = _provoke(rig)
    assert set(got) == set(ob.ABORT_CODES)
    assert {code: got[code] for code in got} == {code: code for code in got}
    assert rig.core.counters.errors["handler"] == 0


def test_abort_answers_name_the_object(rig):
    answer = rig.sdo_raw(_initiate(0x40, 0x1018, 9))
    assert answer[0] == 0x80 and struct.unpack_from("<HB", answer, 1) == (0x1018, 9)


@pytest.mark.parametrize("request_bytes", [
    bytes([0x00]) + b"\0" * 7,         # download segment with no transfer open
    bytes([0x60]) + b"\0" * 7,         # upload segment with no transfer open
    bytes([0xA0]) + b"\0" * 7,         # block upload: not supported
    bytes([0xC0]) + b"\0" * 7,         # block download: not supported
    b"\x40\x00\x10",                   # a 3-byte request
    b"",                               # an empty request
])
def test_bad_requests_are_answered_with_an_abort(rig, request_bytes):
    answer = rig.sdo_raw(request_bytes)
    assert answer is not None and answer[0] == 0x80
    assert struct.unpack_from("<L", answer, 4)[0] == ob.INVALID_COMMAND_SPECIFIER


def test_client_abort_closes_the_transfer_without_an_answer(rig):
    rig.sdo_raw(_initiate(0x40, 0x1008, 0))
    assert rig.sdo_raw(struct.pack("<BHBL", 0x80, 0x1008, 0, 0x05040000)) is None
    assert abort_code(rig.sdo_raw(bytes([0x60]) + b"\0" * 7)) == ob.INVALID_COMMAND_SPECIFIER


def test_random_requests_never_crash(rig):
    rnd = random.Random(10)
    for _ in range(3000):
        n = rnd.choice((8, 8, 8, rnd.randrange(0, 9)))
        data = bytes(rnd.randrange(256) for _ in range(n))
        if n >= 4 and rnd.random() < 0.7:  # aim at objects that exist
            data = data[:1] + struct.pack("<H", rnd.choice((0x1000, 0x1008, 0x1017, 0x1400, 0x1A00, 0x6040,
                                                             0x6060, 0x60FF, 0x2010, 0x1003))) + data[3:]
        rig.sdo_raw(data)
        if rnd.random() < 0.05:
            rig.step()
    assert rig.core.counters.errors["handler"] == 0
    assert rig.read_int(0x1000) == 0x00020192  # still answering
