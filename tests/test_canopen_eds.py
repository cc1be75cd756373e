"""The EDS (dbc/pmsm_drive.eds): loads cleanly with the canopen package, ships as package data, agrees
with the core and the face, and the object table of docs/canopen.md is generated from it."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import canopen
import pytest

from firmware_sim.canopen_face import eds_table
from firmware_sim.canopen_face.drive_objects import CORE_PARAM_BASE
from firmware_sim.canopen_face.objects import eds_path, variables
from firmware_sim.canopen_face.profile import SUPPORTED_MODES
from firmware_sim.core import PARAMETERS

REPO = Path(__file__).resolve().parents[1]


def test_import_od_loads_the_eds_without_warnings(caplog):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level(logging.DEBUG, logger="canopen"):
            od = canopen.import_od(str(REPO / "dbc" / "pmsm_drive.eds"), node_id=9)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert od[0x1400][1].default == 0x209 and od[0x1800][1].default & 0x7FF == 0x189  # $NODEID resolved
    assert od.device_information.nr_of_RXPDO == 4 and od.device_information.nr_of_TXPDO == 4


def test_the_shipped_eds_is_the_repository_file():
    assert eds_path().resolve() == (REPO / "dbc" / "pmsm_drive.eds").resolve()


def test_device_type_and_supported_modes():
    od = canopen.import_od(str(eds_path()), 1)
    assert od[0x1000].default == 0x00020192
    bits = {3: 1 << 2, 9: 1 << 8, 10: 1 << 9}
    assert od[0x6502].default == sum(bits[m] for m in SUPPORTED_MODES)


def test_core_parameters_are_objects_with_their_access():
    od = canopen.import_od(str(eds_path()), 1)
    for spec in PARAMETERS:
        var = od[CORE_PARAM_BASE + spec.index]
        assert var.writable == spec.writable, spec.key
    listed = {i - CORE_PARAM_BASE for i in od.indices if CORE_PARAM_BASE <= i < CORE_PARAM_BASE + 0x100}
    assert listed == {p.index for p in PARAMETERS}


def test_every_pdo_mappable_object_is_a_number_with_a_value():
    od = canopen.import_od(str(eds_path()), 1)
    for var in variables(od):
        if var.pdo_mappable:
            assert var.data_type in canopen.objectdictionary.NUMBER_TYPES, hex(var.index)


def test_docs_object_table_is_generated_from_the_eds():
    assert eds_table.main([str(REPO / "docs" / "canopen.md"), "--check"]) == 0
    text = (REPO / "docs" / "canopen.md").read_text(encoding="utf-8")
    table = text.split(eds_table.BEGIN)[1].split(eds_table.END)[0]
    assert table.count("\n| 0x") == len(variables(canopen.import_od(str(eds_path()), 1)))


@pytest.mark.parametrize("bad", ["no markers here\n"])
def test_table_generator_refuses_a_document_without_markers(tmp_path, bad, capsys):
    doc = tmp_path / "x.md"
    doc.write_text(bad)
    assert eds_table.main([str(doc)]) == 2
    assert "markers" in capsys.readouterr().err


def test_speed_controller_object_lists_every_controller_id():
    from firmware_sim.config import CONTROLLER_NAMES

    od = canopen.import_od(str(eds_path()), 1)
    var = od[0x2000]
    assert (var.min, var.max) == (0, len(CONTROLLER_NAMES) - 1)
    listed = [item.split(" ", 1) for item in var.description.split(", ")]
    assert [(int(i), name) for i, name in listed] == list(enumerate(CONTROLLER_NAMES))
    assert CONTROLLER_NAMES[var.default] == "ptasmsc-v2"


def test_target_torque_is_pdo_mappable_in_per_mille_of_the_rated_torque():
    od = canopen.import_od(str(eds_path()), 1)
    for index in (0x6071, 0x6077):
        assert od[index].pdo_mappable and od[index].data_type == canopen.objectdictionary.INTEGER16
    assert od[0x6071].writable and not od[0x6077].writable
    assert "0x6076" in od[0x6071].unit
