"""Every value of a network file and every robot parameter is bounded before use, from
physics (docs/input-bounds.md): a value outside its range is a one-line error naming the
file (or the parameter) and the field, never a traceback, a hang or a silent run."""

from __future__ import annotations

import dataclasses
import re

import pytest

from hil.overrides import apply_network_overrides
from inpipe.errors import ConfigError, NetworkFileError
from sim_plant import PAPER_ROBOT, load_network
from sim_plant.network import (
    MAX_BEND_RADIUS_MM,
    MAX_FILE_BYTES,
    MAX_LENGTH_MM,
    MAX_PATCHES,
    MAX_PIPE_RADIUS_MM,
    MAX_SEGMENTS,
    MIN_SEGMENT_MM,
    NETWORKS_DIR,
)
from sim_plant.params import MAX_FRICTION, PARAM_RANGES
from tests.helpers import ROOT, SHORT, one_line_error

SHORT_TEXT = SHORT.read_text()
HEAD = "pipe_inner_radius_mm = 137.96\n"
PATCH = ('[[patch]]\nsegment = "in"\nstart_mm = 0\nlength_mm = 100\ncenter_deg = {c}\n'
         "width_deg = {w}\nfriction = {f}\n")


def straight(name: str, length: str) -> str:
    return f'[[segment]]\nname = "{name}"\nkind = "straight"\nlength_mm = {length}\n'


NETWORKS = {
    "length-1e300": (HEAD + straight("in", "1e300"), "segment 1 (in): field 'length_mm'"),
    "too-long": (HEAD + straight("a", f"{MAX_LENGTH_MM / 2 + 1}") +
                 straight("b", f"{MAX_LENGTH_MM / 2}"), "segment 2 (b): field 'length_mm'"),
    "short-segment": (HEAD + straight("in", "500") + straight("nub", f"{MIN_SEGMENT_MM / 2}"),
                      "segment 2 (nub): field 'length_mm': must be at least 1"),
    "tiny-bend": (SHORT_TEXT.replace("angle_deg = 45.0", "angle_deg = 1e-9"),
                  "field 'angle_deg': a 1e-09 degree bend"),
    "pipe-radius": (SHORT_TEXT.replace("pipe_inner_radius_mm = 137.96",
                                       f"pipe_inner_radius_mm = {MAX_PIPE_RADIUS_MM * 2}"),
                    "field 'pipe_inner_radius_mm': must be at most 1000"),
    "bend-radius": (SHORT_TEXT.replace("radius_mm = 418.79",
                                       f"radius_mm = {MAX_BEND_RADIUS_MM * 10}"),
                    "field 'radius_mm': must be at most 80000"),
    "friction": (SHORT_TEXT + PATCH.format(c=0, w=60, f=MAX_FRICTION * 5),
                 "patch 1: field 'friction': must be at most 2"),
    "width": (SHORT_TEXT + PATCH.format(c=0, w=720, f=0.1),
              "patch 1: field 'width_deg': must be at most 360"),
    "center": (SHORT_TEXT + PATCH.format(c=1e300, w=60, f=0.1),
               "patch 1: field 'center_deg': must be at most 360"),
    "robot-mass": (SHORT_TEXT + "[robot]\nmass_kg = 1e-300\n",
                   "[robot]: field 'mass_kg': must be at least 0.1"),
    "robot-cpr": (SHORT_TEXT + "[robot]\nshaft_encoder_cpr = 1e12\n",
                  "[robot]: field 'shaft_encoder_cpr': must be at most 1048576"),
    "segments": (HEAD + "".join(straight(f"s{k}", "10") for k in range(MAX_SEGMENTS + 1)),
                 f"field 'segment': {MAX_SEGMENTS + 1} segments, more than the "
                 f"{MAX_SEGMENTS}"),
    "patches": (SHORT_TEXT + PATCH.format(c=0, w=10, f=0.1) * (MAX_PATCHES + 1),
                f"field 'patch': {MAX_PATCHES + 1} patches"),
}


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_network_values_out_of_bounds_are_one_line_errors(tmp_path, capsys, monkeypatch,
                                                          name):
    text, needle = NETWORKS[name]
    monkeypatch.chdir(tmp_path)
    net = tmp_path / f"{name}.toml"
    net.write_text(text)
    before = set(tmp_path.iterdir())
    err = one_line_error(capsys, ["run", "-q", "--network", str(net), "--log", "r.log"])
    assert str(net) in err and needle in err, err
    assert set(tmp_path.iterdir()) == before


def test_a_huge_network_file_is_refused_before_it_is_read(tmp_path, capsys):
    """5.7 MB of segments hung for minutes (quadratic name check, then a set-up per
    segment): its size is refused at once, before the TOML is parsed."""
    net = tmp_path / "huge.toml"
    one = straight("s", "1.0")
    with net.open("w") as out:
        out.write(HEAD)
        for k in range(MAX_FILE_BYTES // len(one) + 10):
            out.write(one.replace('"s"', f'"s{k}"'))
    err = one_line_error(capsys, ["run", "-q", "--network", str(net)])
    assert f"more than the {MAX_FILE_BYTES} a network file may have" in err


def test_the_most_segments_load(tmp_path):
    """MAX_SEGMENTS segments of the shortest length load (the duplicate-name check was
    quadratic in the segment count)."""
    net = tmp_path / "many.toml"
    net.write_text(HEAD + "".join(straight(f"s{k}", f"{MIN_SEGMENT_MM}")
                                  for k in range(MAX_SEGMENTS)))
    assert len(load_network(net).segments) == MAX_SEGMENTS
    assert net.stat().st_size < MAX_FILE_BYTES


@pytest.mark.parametrize("path", sorted(NETWORKS_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_every_built_in_network_is_within_the_bounds(path):
    network = load_network(path)
    apply_network_overrides(PAPER_ROBOT, network).validate()
    assert network.length_mm <= MAX_LENGTH_MM


def _outside(name: str) -> list[float]:
    low, high = PARAM_RANGES[name]
    values = [high * 10 if high > 0 else 1.0]
    values.append(low / 10 if low > 0 else -1.0)
    return values


@pytest.mark.parametrize("name", sorted(PARAM_RANGES))
def test_every_parameter_is_bounded(name):
    """Each parameter's default lies in its range; a value outside it (either side) is
    refused naming the parameter and the range."""
    low, high = PARAM_RANGES[name]
    assert low <= getattr(PAPER_ROBOT, name) <= high
    for value in _outside(name):
        text = str(int(value)) if isinstance(getattr(PAPER_ROBOT, name), int) and \
            float(value).is_integer() else repr(value)
        with pytest.raises(ConfigError, match=rf"parameter {name}: "):
            PAPER_ROBOT.with_overrides({name: text})


def test_every_field_has_a_range():
    assert set(PARAM_RANGES) == {f.name for f in dataclasses.fields(PAPER_ROBOT)}


def test_network_robot_table_names_the_file(tmp_path):
    net = tmp_path / "heavy.toml"
    net.write_text(SHORT_TEXT + "[robot]\nmass_kg = 1000\n")
    with pytest.raises(NetworkFileError, match=r"heavy.toml: \[robot\]: field 'mass_kg'"):
        load_network(net)


def test_the_bounds_document_lists_every_parameter_range():
    """docs/input-bounds.md gives each parameter's range as the code has it."""
    text = (ROOT / "docs" / "input-bounds.md").read_text()
    for name, (low, high) in PARAM_RANGES.items():
        row = re.search(rf"^\| `{name}` \| ([^|]+) \| ([^|]+) \|", text, re.MULTILINE)
        assert row is not None, name
        assert float(row.group(1).replace(",", "")) == low, name
        assert float(row.group(2).replace(",", "")) == high, name
