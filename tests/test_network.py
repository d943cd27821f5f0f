"""Pipe network files: the paper's network and clear errors for bad files."""

from __future__ import annotations

import math

import pytest

from inpipe.errors import NetworkFileError
from sim_plant.network import load_network

GOOD_SEGMENT = '''
[[segment]]
name = "s1"
kind = "straight"
length_mm = 300.0
'''


def test_paper_network_lengths():
    net = load_network("paper")
    lengths = [round(s.length_mm, 2) for s in net.segments]
    assert lengths == [550.0, 657.83, 350.0, 1315.67, 150.0]
    assert net.length_mm == pytest.approx(3023.49, abs=0.02)
    assert net.pipe_inner_radius_mm == pytest.approx(137.96)


def test_paper_network_turns_in_one_plane():
    net = load_network("paper")
    end = net.frame(net.length_mm)
    assert end.t == pytest.approx([-1.0, 0.0, 0.0], abs=1e-9)
    horizontal = net.frame(1300.0)
    assert horizontal.t == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)
    assert horizontal.n1 == pytest.approx([0.0, 0.0, -1.0], abs=1e-9)


def test_mean_curvature_window():
    net = load_network("paper")
    elbow = net.segments[1]
    mid = (elbow.s_start_mm + elbow.s_end_mm) / 2.0
    assert net.mean_curvature(mid, 100.0)[0] == pytest.approx(1.0 / 418.79)
    assert net.mean_curvature(elbow.s_start_mm, 100.0)[0] == pytest.approx(0.5 / 418.79)
    assert net.mean_curvature(100.0, 100.0) == (0.0, 0.0)


def write(tmp_path, text):
    path = tmp_path / "net.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "needle"), [
    ("pipe_inner_radius_mm = 100\n", "need at least one [[segment]]"),
    ("pipe_inner_radius_mm = -3\n" + GOOD_SEGMENT, "'pipe_inner_radius_mm': must be positive"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT.replace("300.0", '"long"'),
     "segment 1 (s1): field 'length_mm': expected a number"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT.replace("straight", "zigzag"),
     "segment 1 (s1): field 'kind'"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT
     + '[[segment]]\nname = "b"\nkind = "bend"\nangle_deg = 90\nradius_mm = 50\n',
     "segment 2 (b): field 'radius_mm': bend radius 50 mm must exceed"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT
     + '[[segment]]\nname = "b"\nkind = "bend"\nradius_mm = 500\n',
     "segment 2 (b): field 'angle_deg': missing"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT + GOOD_SEGMENT,
     "field 'name': duplicate"),
    ("pipe_inner_radius_mm = 100\ncolour = 1\n" + GOOD_SEGMENT, "field 'colour': unknown"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT
     + '[[patch]]\nsegment = "nope"\nlength_mm = 10\nwidth_deg = 30\nfriction = 0.1\n',
     "patch 1: field 'segment': no segment named 'nope'"),
    ("pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT
     + '[[patch]]\nsegment = "s1"\nstart_mm = 250\nlength_mm = 100\nwidth_deg = 30\n'
       'friction = 0.1\n', "patch ends past segment"),
    ("this is = = not toml", "not valid TOML"),
])
def test_bad_files_name_file_segment_and_field(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(NetworkFileError) as info:
        load_network(path)
    message = str(info.value)
    assert str(path) in message
    assert needle in message
    assert "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(NetworkFileError, match="not found"):
        load_network(tmp_path / "nope.toml")


def test_patch_friction_blends_by_overlap(tmp_path):
    path = write(tmp_path, "pipe_inner_radius_mm = 100\n" + GOOD_SEGMENT
                 + '[[patch]]\nsegment = "s1"\nstart_mm = 100\nlength_mm = 100\n'
                   'center_deg = 0\nwidth_deg = 60\nfriction = 0.1\n')
    net = load_network(path)
    assert net.contact_friction(150.0, 0.0, 100.0, 0.5) == pytest.approx(0.1)
    assert net.contact_friction(100.0, 0.0, 100.0, 0.5) == pytest.approx(0.3)
    assert net.contact_friction(150.0, 120.0, 100.0, 0.5) == pytest.approx(0.5)
    assert math.isclose(net.contact_friction(20.0, 0.0, 100.0, 0.5), 0.5)
