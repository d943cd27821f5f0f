"""The benchmark suite (``make bench``): one table on stdout, ``benchmarks/results.json``.

Measured in one run, on whatever the machine is doing (say so when quoting figures):

* ``inpipe run`` on the paper network in-process (every frame encoded, E2E-protected,
  sent, received, decoded and logged to a candump file): wall time and real-time factor,
  the median of ``--repeats`` runs;
* the libraries' floor for the same frames: the frames of that run's log, each through
  cantools ``encode_message``, python-can's own virtual bus (send, one receiver's recv)
  and cantools ``decode_message``, in one loop; and the run's ratio to it;
* per frame: cantools encode, E2E protect, send/receive, our decode (E2E check and
  cantools), record (the candump writer);
* physics alone and the firmware's and estimator's step (benchmarks/physics_bench.py,
  benchmarks/firmware_bench.py where present);
* peak RSS of ``inpipe run`` in a child process, on the paper network and on a long one;
  wall time per metre of pipe on both;
* the import cost of ``inpipe --help``;
* the machine's own speed at the start and at the end (``machine_loop_s``: a fixed
  pure-Python loop, the median of three): this shared virtual machine's speed drifts by
  up to 40 % within minutes, and figures from different runs compare only at the same
  loop time.

Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from e2e import p01

from dbc import load_codec
from hil.analysis.logfiles import LogWriter, read_frames
from hil.buses import SharedVirtualBus
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results.json"
#: The long network of the memory and per-metre figures.
LONG_NETWORK = ROOT / "networks" / "pipeline-100m.toml"


def _module(name: str) -> Any | None:
    """benchmarks/NAME.py as a module (None: not there)."""
    path = HERE / f"{name}.py"
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location(f"benchmarks_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _per_frame_us(frames: list[Any], body: Callable[[Any], object], repeats: int) -> float:
    """Median over ``repeats`` of the time ``body`` takes per frame [us]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for f in frames:
            body(f)
        times.append((time.perf_counter() - t0) / len(frames) * 1e6)
    return statistics.median(times)


def measure_run(repeats: int, workdir: Path) -> tuple[dict[str, float], Path]:
    import filterpy.kalman  # noqa: F401  (imported at the first filter: not the run's cost)

    walls, sims, frames = [], [], 0
    log = workdir / "paper.log"
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run_lockstep(Scenario(), log_path=log)
        walls.append(time.perf_counter() - t0)
        sims.append(result.report.sim_time_s)
        frames = result.report.bus.frames
    wall = statistics.median(walls)
    return {"run_wall_s": round(wall, 3), "run_sim_s": sims[0], "run_frames": frames,
            "run_rtf": round(sims[0] / wall, 2)}, log


def measure_floor(log: Path, repeats: int) -> dict[str, float]:
    """The libraries alone for the run's frames, and the per-frame costs of each stage."""
    codec = load_codec()
    db = codec.db
    msgs = [m for m in read_frames(log) if not m.is_extended_id]
    decoded = [(m.arbitration_id, db.decode_message(m.arbitration_id, bytes(m.data),
                                                    decode_choices=False)) for m in msgs]
    floors = []
    for _ in range(repeats):
        tx = can.Bus(interface="virtual", channel="bench-floor", preserve_timestamps=True)
        rx = can.Bus(interface="virtual", channel="bench-floor")
        t0 = time.perf_counter()
        for frame_id, signals in decoded:
            data = db.encode_message(frame_id, signals, strict=False)
            tx.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
            got = rx.recv(0.0)
            assert got is not None
            db.decode_message(got.arbitration_id, bytes(got.data), decode_choices=False)
        floors.append(time.perf_counter() - t0)
        tx.shutdown()
        rx.shutdown()
    out: dict[str, float] = {"floor_s": round(statistics.median(floors), 3),
                             "floor_frames": len(decoded)}
    out["encode_us"] = _per_frame_us(decoded, lambda d: db.encode_message(d[0], d[1], strict=False),
                                     repeats)
    protected = [(bytearray(m.data), codec.info(codec.name_of(m.arbitration_id) or "")
                  .e2e_data_id) for m in msgs
                 if codec.name_of(m.arbitration_id) is not None and
                 codec.info(codec.name_of(m.arbitration_id) or "").protected]
    out["e2e_protect_us"] = _per_frame_us(
        protected, lambda p: p01.e2e_p01_protect(p[0], p[1], increment_counter=False),
        repeats)
    tx = SharedVirtualBus(channel="bench-path", preserve_timestamps=True)
    rx = SharedVirtualBus(channel="bench-path")

    def send_receive(msg: can.Message) -> None:
        tx.send(msg)
        rx.recv(0.0)

    out["send_receive_us"] = _per_frame_us(msgs, send_receive, repeats)
    tx.shutdown()
    rx.shutdown()
    out["decode_us"] = _per_frame_us(msgs, codec.decode, repeats)
    with tempfile.TemporaryDirectory() as tmp:
        writer = LogWriter(Path(tmp) / "r.log")
        out["record_us"] = _per_frame_us(msgs, writer.on_message_received, repeats)
        writer.stop()
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in out.items()}


#: The child's peak RSS is its own memory's high-water mark (VmHWM in /proc/self/status,
#: reset by exec). ``getrusage``'s ru_maxrss is not: Linux carries it across exec, so a
#: child started from this process reported this process's peak (docs/report-memory.md).
_CHILD = """
import sys, time
from pathlib import Path
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
t0 = time.perf_counter()
r = run_lockstep(Scenario(network=sys.argv[1]), log_path=Path(sys.argv[2]))
wall = time.perf_counter() - t0
hwm = next(line for line in Path("/proc/self/status").read_text().splitlines()
           if line.startswith("VmHWM:"))
print(wall, r.report.travel_mm, r.report.sim_time_s, r.report.outcome,
      int(hwm.split()[1]) / 1024.0)
"""


def measure_child(network: str, workdir: Path) -> dict[str, Any]:
    """Peak RSS [MB] and wall time per metre of one run in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", _CHILD, network, str(workdir / "c.log")],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    wall, travel, sim, outcome, rss = out.stdout.split()
    return {"wall_s": round(float(wall), 3), "travel_mm": float(travel),
            "sim_time_s": float(sim), "outcome": outcome,
            "wall_s_per_m": round(float(wall) / (float(travel) / 1000.0), 3),
            "peak_rss_mb": round(float(rss), 1)}


def measure_help_import() -> dict[str, Any]:
    code = ("import sys, time; t0 = time.perf_counter(); from hil.cli import build_parser; "
            "build_parser(); print(time.perf_counter() - t0, "
            "int('scipy' in sys.modules), int('filterpy' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    return {"help_import_s": round(float(out[0]), 3), "help_imports_scipy": out[1] == "1",
            "help_imports_filterpy": out[2] == "1"}


ROWS = (
    ("physics", "physics_us_per_period", "us per 20 ms period"),
    ("physics", "physics_rtf", "x real time"),
    ("physics", "physics_kernel", "the integration kernel it ran"),
    ("physics", "physics_python_us_per_period", "us per period, the Python kernel"),
    ("firmware", "firmware_step_us", "us per control step"),
    ("firmware", "estimator_step_us", "us per estimator step"),
    ("CAN path", "encode_us", "us per frame (cantools encode)"),
    ("CAN path", "e2e_protect_us", "us per protected frame (E2E P01)"),
    ("CAN path", "send_receive_us", "us per frame (virtual bus send + recv)"),
    ("CAN path", "decode_us", "us per frame (E2E check + cantools decode)"),
    ("CAN path", "record_us", "us per frame (candump writer)"),
    ("inpipe run", "run_wall_s", "s wall, paper network"),
    ("inpipe run", "run_rtf", "x real time"),
    ("floor", "floor_s", "s, the run's frames: encode + send + recv + decode"),
    ("floor", "floor_ratio", "run wall / floor"),
    ("memory", "peak_rss_mb", "MB peak RSS, paper network"),
    ("memory", "long_peak_rss_mb", "MB peak RSS, long network"),
    ("per metre", "wall_s_per_m", "s wall per metre, paper network"),
    ("per metre", "long_wall_s_per_m", "s wall per metre, long network"),
    ("start-up", "help_import_s", "s to build `inpipe --help`"),
    ("machine", "machine_loop_s_start", "s for a fixed Python loop, at the start"),
    ("machine", "machine_loop_s_end", "s for the same loop, at the end"),
)


def machine_loop_s() -> float:
    """Seconds for a fixed pure-Python loop (median of three): the machine's speed now."""
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        x = 0.0
        for i in range(3_000_000):
            x += i * 0.5
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 4)


def table(results: dict[str, Any], markdown: bool = False) -> str:
    """The results as one table (plain, or markdown for the README)."""
    lines = ["| part | figure | what |", "| --- | --- | --- |"] if markdown else \
        [f"{'part':<11} {'figure':>12}  what"]
    for part, key, what in ROWS:
        value = results.get(key)
        text = "-" if value is None else f"{value:.4g}" if isinstance(value, float) \
            else str(value)
        lines.append(f"| {part} | {text} | {what} |" if markdown
                     else f"{part:<11} {text:>12}  {what}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (median)")
    parser.add_argument("--quick", action="store_true", help="one repeat")
    parser.add_argument("--long", action="store_true",
                        help=f"also the long network ({LONG_NETWORK.name}): memory and "
                             "cost per metre")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--markdown", action="store_true", help="print a markdown table")
    parser.add_argument("--from-json", type=Path, metavar="FILE",
                        help="print the table of an earlier results file; measure nothing")
    args = parser.parse_args(argv)
    if args.from_json is not None:
        print(table(json.loads(args.from_json.read_text()), args.markdown))
        return 0
    repeats = 1 if args.quick else max(1, args.repeats)
    results: dict[str, Any] = {"python": sys.version.split()[0],
                               "load_average": [round(x, 2) for x in
                                                __import__("os").getloadavg()]}
    results["machine_loop_s_start"] = machine_loop_s()
    for name in ("physics_bench", "firmware_bench"):
        module = _module(name)
        if module is not None:
            results.update(module.run(quick=args.quick))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        run, log = measure_run(repeats, work)
        results.update(run)
        results.update(measure_floor(log, repeats))
        results["floor_ratio"] = round(results["run_wall_s"] / results["floor_s"], 2)
        paper = measure_child("paper", work)
        results["peak_rss_mb"] = paper["peak_rss_mb"]
        results["wall_s_per_m"] = paper["wall_s_per_m"]
        if args.long:
            long = measure_child(str(LONG_NETWORK), work)
            results["long_network"] = long
            results["long_peak_rss_mb"] = long["peak_rss_mb"]
            results["long_wall_s_per_m"] = long["wall_s_per_m"]
    results.update(measure_help_import())
    results["machine_loop_s_end"] = machine_loop_s()
    results["peak_rss_bench_mb"] = round(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
    print(table(results, args.markdown))
    args.out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
