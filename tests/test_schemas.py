"""The JSON Schemas of the tool's outputs (hil/schemas/, docs/json-outputs.md): up to date
with the typed reports, valid draft 2020-12 schemas, and the real outputs of the suite's
runs validate (the suite also checks every JSON before it is written:
``INPIPE_CHECK_SCHEMAS=1`` in tests/conftest.py); a wrong one does not."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from jsonschema import Draft202012Validator

from hil.analysis import schema
from hil.analysis.reports import SCHEMA_VERSION, RunReport
from hil.sweep.case import DERIVED_TYPES, derived_figures, run_case
from tests.helpers import ROOT, SHORT, cli, one_line_error


def test_shipped_schemas_and_docs_are_those_the_reports_give():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "json_schemas.py"), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("name", ["run-report", "faults", "replay", "sweep-row"])
def test_each_schema_is_a_draft_2020_12_schema(name):
    Draft202012Validator.check_schema(schema.load_schema(name))


def test_the_run_report_of_the_cli_validates(cli_short_run, cli_fault_run):
    for run in (cli_short_run, cli_fault_run):
        report = json.loads((run.folder / "r.json").read_text())
        assert report["schema_version"] == SCHEMA_VERSION
        assert schema.errors("run-report", report) == []
    assert "faults" in report and "safety" in report  # the faulted run's sections


def test_a_report_off_its_schema_is_caught(cli_short_run):
    report = json.loads((cli_short_run.folder / "r.json").read_text())
    broken = dict(report, seed="one", extra=1)
    del broken["bus"]
    found = schema.errors("run-report", broken)
    assert any(e.startswith("seed:") for e in found)
    assert any("'bus' is a required property" in e for e in found)
    assert any("'extra' was unexpected" in e for e in found)
    broken = json.loads(json.dumps(report))
    broken["sections"][0]["max_abs_slip"]["A"] = None
    assert schema.errors("run-report", broken)[0].startswith("sections/0/max_abs_slip/A:")


def test_a_json_off_its_schema_is_not_written(tmp_path, capsys, monkeypatch):
    """Under INPIPE_CHECK_SCHEMAS=1 a report that breaks its schema is a one-line error
    and no file."""
    real = RunReport.to_json
    monkeypatch.setattr(RunReport, "to_json", lambda self: {**real(self), "oops": 1})
    err = one_line_error(capsys, ["run", "-q", "--network", str(SHORT), "--json",
                                  str(tmp_path / "r.json")])
    assert "the run-report JSON does not match its schema" in err and "'oops'" in err
    assert not (tmp_path / "r.json").exists()


def test_the_fault_campaigns_rows_validate(faults_campaign):
    status, _, _, rows = faults_campaign
    assert status == 0 and len(rows) == 4
    assert schema.errors("faults", rows) == []
    assert {row["schema_version"] for row in rows} == {SCHEMA_VERSION}


def test_a_replay_report_validates(short_run, tmp_path):
    out = tmp_path / "replay.json"
    assert cli(["replay", str(short_run.log), "--network", str(SHORT), "--json",
                str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["identical"] is True and schema.errors("replay", data) == []


def test_sweep_rows_validate_finished_and_failed():
    ok = run_case("k1", {"network": str(SHORT)})
    failed = run_case("k2", {"network": str(SHORT), "param.mass_kg": -1.0})
    for row in (ok, failed):
        row["study"] = "test"
        assert schema.errors("sweep-row", row) == [], row.get("error")
    assert ok["status"] == "ok" and failed["status"] == "failed"
    assert set(derived_figures(json.loads(json.dumps({"sections": [], "estimation": {},
                                                       "outcome": "completed"})))) <= \
        set(DERIVED_TYPES)
    assert schema.errors("sweep-row", {**ok, "derived.max_abs_slip": "big"})
