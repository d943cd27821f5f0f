"""The built-in studies, written as study tables and read by the same parser as a file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.faults.plan import BUILTIN_PLANS
from hil.sweep.study import Study, study_from_mapping


def _study(data: dict[str, Any]) -> Study:
    return study_from_mapping(data, f"built-in study {data['name']}", Path("."))


def orientation() -> Study:
    return _study({
        "name": "orientation",
        "description": "Roll orientation mu of track A, 0-120 degrees in 5 degree steps, "
                       "for the three drive trains on the paper network: bend APE, slip "
                       "and track speeds against Kim's speeds.",
        "metrics": ["derived.bend_ape_percent", "derived.bend_max_abs_slip",
                    "traverse_time_s"],
        "base": {"network": "paper", "seed": 1},
        "axes": {"orientation": {"start": 0, "stop": 120, "step": 5},
                 "differential": ["three_output", "cascade", "locked"]},
    })


def climb_envelope() -> Study:
    return _study({
        "name": "climb-envelope",
        "description": "Spring preload x wall friction on the paper's 550 mm vertical "
                       "climb: does the robot climb, stall or slide back; its maximum "
                       "slip and motor current, against the traction limit.",
        "metrics": ["derived.motion", "derived.max_abs_slip", "derived.max_abs_current_a"],
        "base": {"network": "vertical", "seed": 1},
        "axes": {"param.spring_preload_mm": {"start": 0.4, "stop": 2.0, "num": 17},
                 "param.wall_friction": [0.2, 0.3, 0.4, 0.5, 0.6]},
    })


def estimation_monte_carlo() -> Study:
    return _study({
        "name": "estimation-monte-carlo",
        "description": "Seeds 1-100 on the two slip scenarios (oil patch under track A, "
                       "weak spring preload): distributions of the estimator's distance "
                       "error and slip RMSE.",
        "metrics": ["estimation.distance_error_percent", "derived.slip_rmse_max",
                    "estimation.naive_distance_error_percent"],
        "axes": {"network": ["paper-oil-patch", "paper-weak-preload"],
                 "seed": {"start": 1, "stop": 100, "step": 1}},
    })


def fault_seeds() -> Study:
    return _study({
        "name": "fault-seeds",
        "description": "Every built-in fault plan x seeds 1-50 on the paper network: "
                       "outcome counts and the time to a safe state.",
        "metrics": ["derived.fault_outcome", "faults.time_to_safe_state_s",
                    "faults.corrupted_accepted"],
        "base": {"network": "paper"},
        "axes": {"faults": list(BUILTIN_PLANS), "seed": {"start": 1, "stop": 50, "step": 1}},
    })


def sensitivity() -> Study:
    return _study({
        "name": "sensitivity",
        "description": "Morris screening of eight uncertain parameters on the paper "
                       "traverse: traverse time, maximum slip and the estimator's "
                       "distance error.",
        "metrics": ["traverse_time_s", "derived.max_abs_slip",
                    "derived.abs_distance_error_percent"],
        "base": {"network": "paper", "seed": 1},
        "axes": {
            "param.mass_kg": {"start": 4.0, "stop": 6.0},
            "param.module_stiffness_n_per_mm": {"start": 40.0, "stop": 65.0},
            "param.wall_friction": {"start": 0.35, "stop": 0.65},
            "param.traction_slip_scale": {"start": 0.002, "stop": 0.005},
            "param.rolling_resistance": {"start": 0.01, "stop": 0.04},
            "param.motor_resistance_ohm": {"start": 1.5, "stop": 2.5},
            "param.sprocket_encoder_cpr": {"start": 4096, "stop": 16384},
            "param.gyro_noise_rad_s": {"start": 0.001, "stop": 0.004},
        },
        "sampling": {"method": "morris", "n": 10, "num_levels": 4, "seed": 1},
    })


BUILTIN_STUDIES: dict[str, Callable[[], Study]] = {
    "orientation": orientation,
    "climb-envelope": climb_envelope,
    "estimation-monte-carlo": estimation_monte_carlo,
    "fault-seeds": fault_seeds,
    "sensitivity": sensitivity,
}
