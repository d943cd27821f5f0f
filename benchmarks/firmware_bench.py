"""Cost of the firmware's control step and of its estimator, in microseconds (medians).

Not a timed test: run ``.venv/bin/python benchmarks/firmware_bench.py [--quick]``, or call
:func:`run` (``make bench``). Figures:

- ``estimator_step_us``: one :class:`SlipEstimator` step on synthetic measurements in a
  bend (all seven measurements and the map's curvature, the largest update) plus its
  estimate (``benchmarks/estimator_bench.py``);
- ``matcher_step_us``: the map matcher's step through the paper network's turn rates;
- ``firmware_step_us``: :meth:`Firmware.step` as a whole (state machine, plausibility,
  the estimator's front end with map matching, and building and encoding the frames it
  sends), replaying the recorded short-network run ``tests/data/golden-short-seed1.log``
  through a fresh firmware in lockstep order, over the cycles it drives (RUNNING);
  ``firmware_estimation_us``, ``firmware_plausibility_us`` and ``firmware_send_us`` are
  its parts (the estimator's front end, the physics checks, the frames out), and
  ``firmware_handle_us`` the frames received in one period (decode and checks, outside
  the step);
- ``replay_mismatches``: estimate and map frames of the replay that differ from the
  log's (0: the firmware still computes what was recorded).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import can

from dbc import load_codec
from firmware_model import Firmware, State
from firmware_model.estimator import ESTIMATE_FRAMES, MAP_FRAMES
from hil.analysis.replay import CaptureBus
from hil.wiring import estimator_config_for, firmware_config_from
from sim_plant import PAPER_ROBOT
from sim_plant.network import load_network

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "tests" / "data" / "golden-short-seed1.log"
NETWORK = ROOT / "tests" / "data" / "short.toml"


def _estimator_bench() -> ModuleType:
    """benchmarks/estimator_bench.py, loaded from its path (this works whether this file
    runs as a script or is imported; benchmarks/ is not a package)."""
    path = Path(__file__).with_name("estimator_bench.py")
    spec = importlib.util.spec_from_file_location("estimator_bench", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Timer:
    """Wraps a callable and adds its wall time (us) to ``total``."""

    def __init__(self, func: Callable[..., Any]) -> None:
        self.func = func
        self.total = 0.0

    def __call__(self, *args: Any) -> Any:
        t0 = time.perf_counter_ns()
        out = self.func(*args)
        self.total += (time.perf_counter_ns() - t0) / 1000.0
        return out


def replay_costs(repeats: int = 1) -> dict[str, float]:
    """Replay the recorded run ``repeats`` times; medians per driving cycle (us)."""
    codec = load_codec()
    network = load_network(NETWORK)
    fw_ids = {i.frame_id for i in codec.messages if "FW" in i.senders}
    estimate_ids = {codec.info(name).frame_id for name in MAP_FRAMES + ESTIMATE_FRAMES}
    sync_id = codec.info("SIM_Sync").frame_id
    frames = [m for m in can.LogReader(str(LOG)) if not m.is_extended_id]
    live = [bytes(m.data) for m in frames if m.arbitration_id in estimate_ids]
    inputs = [m for m in frames if m.arbitration_id not in fw_ids]
    parts: dict[str, list[float]] = {k: [] for k in (
        "firmware_step_us", "firmware_estimation_us", "firmware_plausibility_us",
        "firmware_send_us", "firmware_handle_us")}
    mismatches = 0
    for _ in range(repeats):
        config = firmware_config_from(
            PAPER_ROBOT, codec, "three_output", True,
            estimator=estimator_config_for(PAPER_ROBOT, network, "three_output"))
        bus = CaptureBus()
        fw = Firmware(bus, config, codec)
        assert fw.estimator is not None
        est = _Timer(fw.estimator.step)
        plaus = _Timer(fw.plausibility.step)
        send = _Timer(fw._send_outputs)
        fw.estimator.step = est  # type: ignore[method-assign,assignment]
        fw.plausibility.step = plaus  # type: ignore[method-assign,assignment]
        fw._send_outputs = send  # type: ignore[method-assign]
        replayed: list[bytes] = []
        now, handled = 0.0, 0.0
        for msg in inputs:
            t0 = time.perf_counter_ns()
            fw.handle(msg, now)
            handled += (time.perf_counter_ns() - t0) / 1000.0
            if msg.arbitration_id != sync_id:
                continue
            signals = codec.decode(msg).signals
            now = float(signals["SimTime"])
            est.total = plaus.total = send.total = 0.0
            t0 = time.perf_counter_ns()
            fw.step(now, int(signals["Cycle"]))
            step = (time.perf_counter_ns() - t0) / 1000.0
            replayed += [bytes(m.data) for m in bus.sent if m.arbitration_id in estimate_ids]
            bus.sent.clear()
            if fw.state is State.RUNNING:
                parts["firmware_step_us"].append(step)
                parts["firmware_estimation_us"].append(est.total)
                parts["firmware_plausibility_us"].append(plaus.total)
                parts["firmware_send_us"].append(send.total)
                parts["firmware_handle_us"].append(handled)
            handled = 0.0
        mismatches = abs(len(live) - len(replayed)) + sum(
            1 for a, b in zip(live, replayed, strict=False) if a != b)
    out = {name: statistics.median(values) for name, values in parts.items()}
    out["replay_mismatches"] = float(mismatches)
    return out


def run(quick: bool = False) -> dict[str, float]:
    """The medians (us per step) and the replay check; ``quick``: fewer steps."""
    steps = 1000 if quick else 5000
    synthetic = _estimator_bench()
    out = {
        "estimator_step_us": statistics.median(synthetic.bench(steps)[100:]),
        "matcher_step_us": statistics.median(synthetic.bench_matcher(steps)[100:]),
    }
    out.update(replay_costs(1 if quick else 3))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps")
    args = parser.parse_args()
    for name, value in run(args.quick).items():
        print(f"{name}: {value:.1f}")


if __name__ == "__main__":
    main()
