"""How soon the estimator's slips go invalid after an input fault (lockstep, paper).

    python scripts/invalid_after_faults.py [--seed N]

Cases: the built-in plans ``sensor-silence`` and ``frozen-encoder`` (from 7 s), sprocket
A's count held at its 7 s value in otherwise valid frames (the fault injector has no
kind for a frozen value, so this wraps the firmware's receive path and re-encodes the
frame with its own alive counter), and the sliding robot (``wall_friction=0``, from the
start). For each track: the first cycle after the fault with the slip not valid, and
how many cycles after the fault it was valid, from the run's estimate frames.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace

import can
import numpy as np

from dbc import load_codec
from firmware_model import Firmware
from hil.analysis.estimation import EstimationSeries
from hil.faults.plan import FAULT_START_S, load_plan
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from sim_plant import PAPER_ROBOT


@contextmanager
def _frozen_count_a(start_s: float) -> Iterator[None]:
    codec = load_codec()
    frame_id = codec.info("PLANT_TrackEncoders").frame_id
    original: Callable[[Firmware, can.Message, float], None] = Firmware.handle
    held: dict[str, float | int] = {}

    def handle(self: Firmware, msg: can.Message, now: float) -> None:
        if msg.arbitration_id == frame_id and now >= start_s - 1e-9:
            d = codec.decode(msg)
            signals = {k: v for k, v in d.signals.items() if k not in ("CRC", "AliveCounter")}
            signals["CountA"] = held.setdefault("CountA", signals["CountA"])
            msg = can.Message(arbitration_id=frame_id, is_extended_id=False,
                              timestamp=msg.timestamp,
                              data=codec.encode("PLANT_TrackEncoders", signals, d.counter))
        original(self, msg, now)

    Firmware.handle = handle  # type: ignore[method-assign]
    try:
        yield
    finally:
        Firmware.handle = original  # type: ignore[method-assign,assignment]


def _series(scenario: Scenario) -> EstimationSeries:
    estimation = run_lockstep(scenario, keep_series=True).estimation
    assert estimation is not None and estimation.series is not None
    return estimation.series


def _row(label: str, ser: EstimationSeries, start_s: float) -> str:
    t = np.asarray(ser.time_s)
    valid = np.asarray(ser.valid, dtype=bool)
    after = t >= start_s - 1e-9
    cells = []
    for j in range(3):
        off = np.nonzero(after & ~valid[:, j])[0]
        first = f"invalid after {t[off[0]] - start_s:.2f} s" if off.size else "never invalid"
        cells.append(f"{first}, valid in {int((after & valid[:, j]).sum())} cycles after "
                     "the fault")
    return f"| {label} | " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    codec = load_codec()
    base = Scenario(seed=args.seed, time_limit_factor=0.25)
    print("| fault | track A | track B | track C |")
    print("| --- | --- | --- | --- |")
    for plan in ("sensor-silence", "frozen-encoder"):
        ser = _series(replace(base, faults=load_plan(plan, codec)))
        print(_row(f"`--faults {plan}`", ser, FAULT_START_S), flush=True)
    with _frozen_count_a(FAULT_START_S):
        ser = _series(base)
    print(_row("sprocket A's count frozen", ser, FAULT_START_S), flush=True)
    sliding = replace(base, params=PAPER_ROBOT.with_overrides({"wall_friction": "0"}),
                      time_limit_factor=0.2)
    print(_row("`--param wall_friction=0`", _series(sliding), 0.0), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
