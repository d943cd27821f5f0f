"""A speed controller written against the plant's FMU in FMPy's FMI 2.0 master API: a PI
loop on the input-shaft encoder holds the shaft at a constant speed (default: the FMU's
``input_speed_rpm``, the paper's 120 rpm), then the mean track speeds over each section
the whole robot lies in are printed (docs/fmu.md).

    inpipe export-fmu -o paper.fmu
    python scripts/fmu_speed_loop.py paper.fmu [--orientation 30] [--rpm 120]

The controller knows only the FMU: variable names, start values and the step size come
from its model description; it reads the encoder counts a real controller reads.
"""

from __future__ import annotations

import argparse
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

TRACKS = ("A", "B", "C")
COUNTS = ("shaft.count", *(f"track.{t}.count" for t in TRACKS), "truth.segment")
REALS = ("truth.position", "truth.speed", "motor.current")


@dataclass(frozen=True)
class Gains:
    """PI gains on the shaft speed error [duty / rpm], [duty / (rpm s)]."""

    kp: float = 0.004
    ki: float = 0.08


def start_value(model: Any, name: str) -> float:
    return float(next(v.start for v in model.modelVariables if v.name == name))


def speed_loop(fmu_path: Path, target_rpm: float | None = None, gains: Gains = Gains(),
               orientation_deg: float = 0.0, stop_time_s: float = 600.0) -> np.ndarray:
    """Run the loop until the robot reaches the network's end (or ``stop_time_s``); one
    row per communication point: time, duty and the outputs of COUNTS and REALS."""
    model = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in model.modelVariables}
    dt = float(model.defaultExperiment.stepSize)
    cpr = start_value(model, "shaft_encoder_cpr")
    target = start_value(model, "input_speed_rpm") if target_rpm is None else target_rpm
    # feed-forward: the duty that turns the unloaded motor at the target speed
    volts_per_rpm = (start_value(model, "worm_ratio")
                     * start_value(model, "motor_torque_constant_nm_per_a") * 2 * math.pi / 60)
    feed_forward = target * volts_per_rpm / start_value(model, "supply_voltage_v")
    unzipped = extract(str(fmu_path))
    fmu = FMU2Slave(guid=model.guid, unzipDirectory=unzipped,
                    modelIdentifier=model.coSimulation.modelIdentifier, instanceName="plant")
    rows: list[tuple[float, ...]] = []
    try:
        fmu.instantiate(loggingOn=True)  # the slave says why it refuses a call
        fmu.setReal([vr["orientation_deg"]], [orientation_deg])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        count_vrs = [vr[n] for n in COUNTS]
        real_vrs = [vr[n] for n in REALS]
        integral, duty, k = 0.0, 0.0, 0
        last = fmu.getInteger(count_vrs)[0]
        while k * dt < stop_time_s and not fmu.getBoolean([vr["truth.finished"]])[0]:
            fmu.setReal([vr["duty"]], [duty])
            fmu.setBoolean([vr["brake"]], [False])
            fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
            k += 1
            counts = fmu.getInteger(count_vrs)
            rows.append((k * dt, duty, *counts, *fmu.getReal(real_vrs)))
            error = target - (counts[0] - last) / cpr / dt * 60.0
            last = counts[0]
            unclamped = feed_forward + gains.kp * error + gains.ki * (integral + error * dt)
            duty = min(1.0, max(-1.0, unclamped))
            if duty == unclamped:  # no wind-up while the duty saturates
                integral += error * dt
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
    names = ("time", "duty", *COUNTS, *REALS)
    dtype = [(n, np.int64 if n in COUNTS else np.float64) for n in names]
    return np.array(rows, dtype=dtype)


@dataclass(frozen=True)
class SectionSpeeds:
    segment: int
    window_s: tuple[float, float]
    track_speed_mm_s: tuple[float, float, float]


def steady_track_speeds(series: np.ndarray, robot_length_mm: float,
                        mm_per_count: float) -> list[SectionSpeeds]:
    """Mean track speeds from the sprocket encoders over each segment's stretch where the
    whole robot lies in it (its centre at least half a robot length from both ends)."""
    out = []
    half = robot_length_mm / 2.0
    for segment in np.unique(series["truth.segment"]):
        inside = series[series["truth.segment"] == segment]
        pos = inside["truth.position"]
        steady = inside[(pos >= pos.min() + half) & (pos <= pos.max() - half)]
        if len(steady) < 2:
            continue
        first, last = steady[0], steady[-1]
        span = float(last["time"] - first["time"])
        speeds = [float(last[f"track.{t}.count"] - first[f"track.{t}.count"]) * mm_per_count
                  / span for t in TRACKS]
        out.append(SectionSpeeds(int(segment), (float(first["time"]), float(last["time"])),
                                 (speeds[0], speeds[1], speeds[2])))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("fmu", type=Path)
    parser.add_argument("--orientation", type=float, default=0.0, metavar="DEG")
    parser.add_argument("--rpm", type=float, default=None,
                        help="input-shaft speed (default: the FMU's input_speed_rpm)")
    args = parser.parse_args()
    model = read_model_description(str(args.fmu))
    started = time.perf_counter()
    series = speed_loop(args.fmu, args.rpm, orientation_deg=args.orientation)
    wall = time.perf_counter() - started
    mm_per_count = math.pi * start_value(model, "sprocket_diameter_mm") \
        / start_value(model, "sprocket_encoder_cpr")
    print("| segment | window [s] | v_A | v_B | v_C [mm/s] |")
    print("| --- | --- | --- | --- | --- |")
    for row in steady_track_speeds(series, start_value(model, "robot_length_mm"),
                                   mm_per_count):
        a, b, c = row.track_speed_mm_s
        print(f"| {row.segment} | {row.window_s[0]:.2f}-{row.window_s[1]:.2f} | {a:.3f} | "
              f"{b:.3f} | {c:.3f} |")
    simulated = float(series["time"][-1])
    print(f"\n{len(series)} steps, {simulated:.2f} s simulated in {wall:.2f} s wall "
          f"(real-time factor {simulated / wall:.1f}, instantiation included)")


if __name__ == "__main__":
    main()
