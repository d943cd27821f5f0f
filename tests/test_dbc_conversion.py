"""What canmatrix's conversions of our DBC keep (docs/dbc-conversion.md): KCD keeps the
cycle times and the baudrate and loses the E2E data IDs and SimOnly; the JSON export with
``jsonExportAll`` keeps every attribute."""

from __future__ import annotations

import pytest

from dbc import DBC_PATH

formats = pytest.importorskip("canmatrix.formats")


def _round_trip(tmp_path, suffix, **options):
    path = tmp_path / f"inpipe{suffix}"
    formats.dumpp({"": formats.loadp_flat(str(DBC_PATH))}, str(path), **options)
    return formats.loadp_flat(str(path))


def test_kcd_keeps_cycle_times_and_baudrate_not_the_e2e_ids(tmp_path):
    original = formats.loadp_flat(str(DBC_PATH))
    kcd = _round_trip(tmp_path, ".kcd")
    assert (tmp_path / "inpipe.kcd").read_text().count('baudrate="500000"') == 1
    for frame in original.frames:
        back = kcd.frame_by_name(frame.name)
        if frame.attributes.get("GenMsgSendType") == "Event":  # SIM_RunEnd: no cycle
            assert back.cycle_time == frame.cycle_time == 0, frame.name
            continue
        assert back.cycle_time == frame.cycle_time > 0, frame.name
        assert "E2E_DataID" not in back.attributes and "SimOnly" not in back.attributes
    assert any("E2E_DataID" in f.attributes for f in original.frames)
    wrapping = original.frame_by_name("PLANT_MotorEncoder").signal_by_name("ShaftCount")
    assert wrapping.attributes.get("Wrapping") == "1"
    back = kcd.frame_by_name("PLANT_MotorEncoder").signal_by_name("ShaftCount")
    assert "Wrapping: 1" in back.comment and "Wrapping" not in back.attributes


def test_json_export_all_keeps_every_attribute(tmp_path):
    original = formats.loadp_flat(str(DBC_PATH))
    back = _round_trip(tmp_path, ".json", jsonExportAll=True)
    for frame in original.frames:
        other = back.frame_by_name(frame.name)
        assert other.cycle_time == frame.cycle_time
        for name, value in frame.attributes.items():
            assert other.attributes[name] == value, (frame.name, name)
