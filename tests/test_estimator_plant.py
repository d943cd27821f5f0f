"""The odometer wheel in the plant, its DBC frame, and the network-level robot overrides."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc import Codec
from hil.overrides import apply_network_overrides
from inpipe.errors import NetworkFileError
from sim_plant import PAPER_ROBOT, DriveInput, Plant, load_network
from sim_plant.network import NETWORKS_DIR
from tests.conftest import DATA


def test_odometer_follows_the_distance_with_its_small_errors():
    plant = Plant(PAPER_ROBOT, load_network(DATA / "short.toml"), 0.0, "three_output",
                  np.random.default_rng(4))
    start = plant.state.position_mm
    for _ in range(100):  # stays in the first straight
        plant.step(0.02, DriveInput(brake=False, duty=0.45))
    p = PAPER_ROBOT
    odometer_mm = plant.odometer_count() * math.pi * p.odometer_wheel_diameter_mm \
        / p.odometer_encoder_cpr
    travelled = plant.state.position_mm - start
    assert travelled > 50.0
    error = odometer_mm / travelled - 1.0
    assert -0.004 < error < 0.0  # scale error and slip: reads a little short, never long


def test_odometer_does_not_change_the_other_sensors_noise():
    net = load_network(DATA / "short.toml")
    a = Plant(PAPER_ROBOT, net, 0.0, "three_output", np.random.default_rng(9))
    b = Plant(PAPER_ROBOT, net, 0.0, "three_output", np.random.default_rng(9))
    a.step(0.02, DriveInput(brake=False, duty=0.3))
    b.step(0.02, DriveInput(brake=False, duty=0.3))
    assert a.sense() == b.sense()


def test_odometer_frame_layout(codec: Codec):
    info = codec.info("PLANT_Odometer")
    assert info.protected and info.e2e_data_id == info.frame_id
    assert info.cycle_time_s == pytest.approx(0.02)
    assert codec.wrap_modulus("PLANT_Odometer", "OdometerCount") == 65536
    assert "FW" in info.receivers


def test_weak_preload_network_sets_the_preload():
    network = load_network(NETWORKS_DIR / "paper-weak-preload.toml")
    assert network.robot_overrides == {"spring_preload_mm": pytest.approx(0.68)}
    params = apply_network_overrides(PAPER_ROBOT, network)
    assert params.spring_preload_mm == pytest.approx(0.68)
    explicit = PAPER_ROBOT.with_overrides({"spring_preload_mm": "1.0"})
    assert apply_network_overrides(explicit, network).spring_preload_mm == 1.0


def test_unknown_robot_parameter_in_network_is_an_error(tmp_path):
    text = (DATA / "short.toml").read_text() + "\n[robot]\nwarp_factor = 9\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(NetworkFileError, match="warp_factor"):
        load_network(path)


def test_slip_scenario_networks_load():
    oil = load_network(NETWORKS_DIR / "paper-oil-patch.toml")
    assert len(oil.patches) == 1 and oil.patches[0].segment == "horizontal"
    assert oil.length_mm == pytest.approx(load_network("paper").length_mm)
