"""Map matching on synthetic turn rates (joints found and corrected; geometry that does
not match the map flagged and never used), and end to end in lockstep."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.map_match import MapEventKind, MapMatchConfig, MapMatcher, fit_crossing
from hil.cli import main
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from hil.wiring import pipe_map_for
from sim_plant import PAPER_ROBOT
from sim_plant.network import Network, load_network
from tests.conftest import DATA
from tests.helpers import estimation_figures

GYRO_NOISE = PAPER_ROBOT.gyro_noise_rad_s
DT = 0.02
SPEED = 50.0


def _network(tmp_path, bends: list[tuple[float, float]], name: str = "net") -> Network:
    """Straight 500 mm, then each (angle, radius) bend followed by 400 mm straight."""
    lines = [f'name = "{name}"', "pipe_inner_radius_mm = 137.96",
             "[[segment]]", 'name = "s0"', 'kind = "straight"', "length_mm = 500.0"]
    for k, (angle, radius) in enumerate(bends):
        lines += ["[[segment]]", f'name = "b{k}"', 'kind = "bend"', f"angle_deg = {angle}",
                  f"radius_mm = {radius}",
                  "[[segment]]", f'name = "s{k + 1}"', 'kind = "straight"', "length_mm = 400.0"]
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return load_network(path)


def _straight(tmp_path, like: Network) -> Network:
    """One straight as long as ``like``."""
    path = tmp_path / "straight.toml"
    path.write_text(f'name = "straight"\npipe_inner_radius_mm = 137.96\n[[segment]]\n'
                    f'name = "s0"\nkind = "straight"\nlength_mm = {like.length_mm}\n')
    return load_network(path)


def _drive(real: Network, mapped: Network, offset_mm: float, drift: float = 0.0,
           seed: int = 4, segments: list[tuple[float, int, int]] | None = None,
           leaving: list[tuple[float, bool]] | None = None,
           ) -> tuple[MapMatcher, list[float]]:
    """The robot through ``real`` at 50 mm/s; the matcher knows ``mapped``. The filter's
    distance starts ``offset_mm`` off and drifts by ``drift`` of the travel; every fix
    is applied in full. Returns the matcher and the distance error after each step;
    ``segments`` collects (true arc length, reported segment, true segment) per step,
    ``leaving`` (true arc length, :meth:`MapMatcher.leaving_bend`)."""
    rng = np.random.default_rng(seed)
    matcher = MapMatcher(pipe_map_for(mapped, PAPER_ROBOT),
                         MapMatchConfig(gyro_noise_rad_s=GYRO_NOISE))
    lc = PAPER_ROBOT.contact_length_mm
    start = PAPER_ROBOT.robot_length_mm / 2.0
    error = offset_mm
    errors = []
    travelled = 0.0
    t = 0.0
    while start + travelled < real.length_mm - start:
        s = start + travelled
        kappa = math.hypot(*real.mean_curvature(s, lc))
        rate = SPEED * kappa + float(rng.normal(0.0, GYRO_NOISE))
        fix = matcher.step(t, travelled + error, 1.0, SPEED, 0.002, abs(rate))
        if fix is not None:
            error = fix.distance_mm - travelled
        errors.append(error)
        if segments is not None:
            true = next(i for i, seg in enumerate(real.segments) if s < seg.s_end_mm)
            segments.append((s, matcher.position(travelled + error)[1], true))
        if leaving is not None:
            leaving.append((s, matcher.leaving_bend(travelled + error)))
        travelled += SPEED * DT
        error += drift * SPEED * DT
        t += DT
    return matcher, errors


def test_fit_crossing_finds_the_half_level_of_a_noisy_ramp():
    rng = np.random.default_rng(1)
    d = np.linspace(0.0, 100.0, 101)
    rate = 0.001 * (d - 40.0) + 0.05 + rng.normal(0.0, 0.002, d.size)
    fit = fit_crossing(d, rate, 0.05, 0.002)
    assert fit is not None
    assert fit.found_mm == pytest.approx(40.0, abs=3 * fit.std_mm)
    assert fit.std_mm < 1.0
    assert fit_crossing(d[:5], rate[:5], 0.05, 0.002) is None  # too few samples


def test_joints_correct_the_distance(tmp_path):
    net = _network(tmp_path, [(90.0, 418.79), (45.0, 300.0)])
    matcher, errors = _drive(net, net, offset_mm=6.0, drift=0.003)
    kinds = [e.kind for e in matcher.events]
    assert kinds == [MapEventKind.ENTRY, MapEventKind.EXIT] * 2
    # 6 mm off at the start plus 0.3 % drift over the 450 mm to the first joint
    assert matcher.events[0].correction_mm == pytest.approx(-7.35, abs=1.0)
    assert matcher.matched and not matcher.mismatch
    # right after each fix the error is the travel since the crossing times the drift
    for event in matcher.events:
        k = round(event.time_s / DT)
        assert abs(errors[k]) < 1.0, event


def test_segment_changes_at_the_joints_whatever_the_distance_says(tmp_path):
    net = _network(tmp_path, [(90.0, 418.79), (45.0, 300.0)])
    segments: list[tuple[float, int, int]] = []
    # the distance 10 mm ahead at the first joint (the matcher's gate still takes it):
    # by distance alone the segment would change 10 cycles early there
    matcher, errors = _drive(net, net, offset_mm=9.0, drift=0.003, segments=segments)
    assert not matcher.mismatch
    early = sum(1 for (s, _, true), e in zip(segments, errors, strict=True)
                if net.segments[true].name == "s0" and s + e >= 500.0)
    assert early >= 8
    joints = [seg.s_start_mm for seg in net.segments[1:]]
    wrong = [s for s, reported, true in segments if reported != true]
    assert all(min(abs(s - j) for j in joints) <= 3.0 for s in wrong), wrong
    assert len(wrong) <= 2 * len(joints)


def test_leaving_bend_from_past_the_entry_to_half_a_contact_after_the_exit(tmp_path):
    net = _network(tmp_path, [(90.0, 418.79), (45.0, 300.0)])
    lc = PAPER_ROBOT.contact_length_mm
    flags: list[tuple[float, bool]] = []
    _drive(net, net, offset_mm=0.0, leaving=flags)
    for bend in (net.segments[1], net.segments[3]):
        near = [(s, flag) for s, flag in flags
                if bend.s_start_mm - 100.0 <= s <= bend.s_end_mm + 100.0]
        for s, flag in near:
            if s < bend.s_start_mm + lc or s > bend.s_end_mm + lc / 2.0 + 10.0:
                assert not flag, s
            elif bend.s_start_mm + lc + 5.0 < s < bend.s_end_mm + lc / 2.0 + 5.0:
                assert flag, s
    # a mismatch (an unknown bend) ends it
    real = _network(tmp_path, [(90.0, 418.79)], "real")
    flags = []
    matcher, _ = _drive(real, _straight(tmp_path, real), offset_mm=0.0, leaving=flags)
    assert matcher.mismatch and not any(flag for _, flag in flags)


def test_unknown_bend_is_flagged_not_forced(tmp_path):
    real = _network(tmp_path, [(90.0, 418.79)], "real")
    matcher, errors = _drive(real, _straight(tmp_path, real), offset_mm=3.0)
    assert any(e.kind is MapEventKind.UNKNOWN_BEND for e in matcher.events)
    assert all(e.correction_mm == 0.0 for e in matcher.events)
    assert matcher.mismatch and not matcher.matched
    assert set(np.round(errors, 9)) == {3.0}  # nothing corrected


def test_missed_bend_and_wrong_radius_are_flagged(tmp_path):
    mapped = _network(tmp_path, [(90.0, 418.79)], "mapped")
    matcher, _ = _drive(_straight(tmp_path, mapped), mapped, offset_mm=0.0)
    assert [e.kind for e in matcher.events][:1] == [MapEventKind.MISSED_BEND]
    assert matcher.mismatch
    tight = _network(tmp_path, [(90.0, 250.0)], "tight")  # the real bend is tighter
    matcher, errors = _drive(tight, mapped, offset_mm=2.0)
    assert MapEventKind.GEOMETRY_MISMATCH in [e.kind for e in matcher.events]
    assert MapEventKind.ENTRY not in [e.kind for e in matcher.events]
    assert errors[len(errors) // 2] == pytest.approx(2.0)


@pytest.fixture(scope="module")
def paper_no_odometer():
    return run_lockstep(Scenario(odometer=False))


def test_paper_traverse_is_map_matched_to_2_mm(paper_no_odometer):
    est = estimation_figures(paper_no_odometer.report)
    on_network, matching = est.map.network, est.map.matching
    assert on_network is not None and matching is not None
    assert abs(est.distance_error_mm) <= 2.0
    assert all(e.error_mm is not None and abs(e.error_mm) <= 2.0
               for e in on_network.distance_error_after_exit_mm)
    correct = on_network.segment_correct_percent
    assert correct is not None and correct >= 99.0
    assert [e.event for e in matching.map_events] == ["ENTRY", "EXIT", "ENTRY", "EXIT"]
    assert matching.map_mismatch_fraction == 0.0


@pytest.mark.parametrize(("network", "seed"), [("s-bend-horizontal", 3),
                                             ("bends-45-out-of-plane", 1)])
def test_other_networks_without_the_wheel_are_map_matched_to_2_mm(network, seed):
    # the runs that missed the target before the ramp changes (docs/map-joint-ramps.md):
    # the s-bend ended +2.54 mm off, the 45 degree network's middle exit +2.10 mm
    path = Path(__file__).resolve().parents[1] / "sim_plant" / "networks" / f"{network}.toml"
    est = run_lockstep(Scenario(network=path, seed=seed, odometer=False)).report.to_json()[
        "estimation"]
    assert abs(est["distance_error_mm"]) <= 2.0
    assert all(abs(e["error_mm"]) <= 2.0 for e in est["distance_error_after_exit_mm"])
    assert est["segment_correct_percent"] >= 99.0
    assert est["map_mismatch_fraction"] == 0.0


def test_no_map_option_sends_no_map_frames(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "-q", "--network", str(DATA / "short.toml"), "--no-map",
                 "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert "FW_MapEstimate" not in report["bus"]["by_message"]
    assert "segment_correct_percent" in report["estimation"]  # computed, but no map
    assert report["estimation"]["segment_correct_percent"] is None
    assert "map events" not in capsys.readouterr().out


def test_joints_next_to_short_segments_are_not_landmarks():
    from firmware_model.map_match import MapSegment, PipeMap

    segs = (MapSegment("a", 0.0, 500.0, 0.0), MapSegment("b", 500.0, 300.0, 1 / 400),
            MapSegment("c", 800.0, 80.0, 0.0), MapSegment("d", 880.0, 300.0, 1 / 400),
            MapSegment("e", 1180.0, 500.0, 0.0))
    pm = PipeMap(segs, start_mm=100.0, contact_length_mm=122.0)
    assert not pm.landmark(1) and not pm.landmark(3)  # 80 mm between them
    assert pm.mean_curvature(500.0) == pytest.approx(0.5 / 400)  # half way up the ramp
    assert pm.segment_index(880.0) == 3 and pm.segment_index(5000.0) == 4
