"""Fault plan files: built-in names, TOML files, one-line errors for bad ones."""

from __future__ import annotations

import pytest

from hil.faults.plan import BUILTIN_PLANS, load_plan
from inpipe.errors import ConfigError
from tests.helpers import one_line_error


def test_builtin_plans_load(codec):
    for name in BUILTIN_PLANS:
        assert load_plan(name, codec).name == name
    assert load_plan("host-silence", codec).stop_due
    assert not load_plan("drop5-flip1", codec).stop_due


def test_toml_plan(codec, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('name = "mine"\n[[fault]]\nkind = "drop"\nprobability = 0.1\n'
                 'messages = ["HOST_Command", 0x181]\nstart_s = 1\n')
    plan = load_plan(f, codec)
    assert plan.name == "mine" and plan.faults[0].ids == (0x50, 0x181)
    assert plan.faults[0].start_s == 1.0


@pytest.mark.parametrize(("text", "needle"), [
    ("[[fault]\n", "invalid TOML"),
    ('[[fault]]\nkind = "explode"\n', "fault 1: unknown fault kind"),
    ('[[fault]]\nprobability = 0.5\n', "fault 1: field 'kind' missing"),
    ('[[fault]]\nkind = "drop"\nprobability = "high"\n', "'probability' must be a float"),
    ('[[fault]]\nkind = "drop"\nmessages = ["NOPE"]\n', "unknown message 'NOPE'"),
    ('[[fault]]\nkind = "drop"\nwhen = 3\n', "unknown field 'when'"),
    ('colour = "red"\n', "unknown key 'colour'"),
    ('fault = 3\n', "[[fault]] tables"),
])
def test_bad_plan_files(codec, tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_plan(f, codec)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_binary_plan_file(codec, tmp_path):
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match=r"cannot read fault plan|invalid TOML"):
        load_plan(f, codec)


def test_cli_bad_plan_one_line(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[[fault]]\nkind = "drop"\nprobability = 7\n')
    err = one_line_error(capsys, ["run", "-q", "--faults", str(f), "--json",
                                  str(tmp_path / "r.json")])
    assert "probability" in err and not (tmp_path / "r.json").exists()
    err = one_line_error(capsys, ["faults", "nosuch", "--json", str(tmp_path / "r.json")])
    assert "no such fault plan" in err and not (tmp_path / "r.json").exists()
