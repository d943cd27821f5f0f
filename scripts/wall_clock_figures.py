"""Wall-clock figures for docs/real-time.md: single process and three processes on udp_multicast.

    python scripts/wall_clock_figures.py [--networks tests/data/short.toml paper]

Runs, per network, ``inpipe run`` in lockstep and with ``--clock wall`` (one process,
threads, virtual bus); then, inside a private network namespace whose only interface
is the loopback (``unshare -n``; needs root), the three nodes as separate processes on
udp_multicast: a full traverse, one with the firmware killed mid-run (the plant's power
stage must brake) and one with the host killed mid-run (the firmware must begin its
stop). Prints one markdown table per part. Timing figures vary with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
INPIPE = [sys.executable, "-m", "hil.cli"]
UDP = ["--interface", "udp_multicast", "--channel", "239.74.163.2", "--allow-transmit",
       "--clock", "wall"]
NETNS = ("ip link set lo up && ip link set lo multicast on && "
         "ip route add 224.0.0.0/4 dev lo && exec \"$@\"")


def inpipe(args: list[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*INPIPE, *args], cwd=ROOT, text=True, capture_output=True,
                          check=False, **kwargs)


def run_json(args: list[str], out: Path) -> dict[str, Any]:
    done = inpipe([*args, "--json", str(out), "-q"])
    if not out.is_file():
        raise SystemExit(f"inpipe {' '.join(args)} failed: {done.stderr.strip()}")
    return dict(json.loads(out.read_text()))


def figures(report: dict[str, Any], lockstep: dict[str, Any] | None) -> dict[str, Any]:
    steady = [s for s in report["sections"] if s["steady"]]
    bends = [s["ape_max_percent"] for s in steady if s["kind"] == "bend"]
    straights = [s["ape_max_percent"] for s in steady if s["kind"] == "straight"]
    rt = report.get("realtime", {})
    row = {
        "outcome": report["outcome"],
        "worst bend %": max(bends, default=None),
        "worst straight %": max(straights, default=None),
        "traverse s": report["traverse_time_s"],
        "SIM_Sync": report["bus"]["by_message"].get("SIM_Sync", 0),
    }
    if lockstep is not None:
        row["vs lockstep %"] = round((report["traverse_time_s"] - lockstep["traverse_time_s"])
                                     / lockstep["traverse_time_s"] * 100.0, 2)
    if rt.get("clock") == "wall":
        row["cmd period jitter ms"] = rt["command_period_jitter_ms"]
        row["cmd latency ms"] = rt["command_latency_ms"]
        row["missed"] = rt["missed_commands"]
        row["overruns"] = rt["overruns"]
        row["SCHED_FIFO"] = rt["realtime_scheduling"]
    return row


def three(values: dict[str, Any]) -> str:
    return " / ".join(f"{values[k]:.2f}" for k in ("median", "p99", "max"))


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    head = ("| run | outcome | worst steady bend % | worst steady straight % | traverse [s] "
            "(vs lockstep) | SIM_Sync | command period jitter [ms] | command latency [ms] | "
            "missed | overruns | SCHED_FIFO |")
    lines = [head, "|" + " --- |" * 11]
    for name, r in rows:
        vs = f" ({r['vs lockstep %']:+.2f} %)" if "vs lockstep %" in r else ""
        wall = "cmd latency ms" in r
        lines.append(
            f"| {name} | {r['outcome']} | {r['worst bend %']} | {r['worst straight %']} | "
            f"{r['traverse s']:.2f}{vs} | {r['SIM_Sync']} | "
            f"{three(r['cmd period jitter ms']) if wall else '-'} | "
            f"{three(r['cmd latency ms']) if wall else '-'} | {r.get('missed', '-')} | "
            f"{r.get('overruns', '-')} | {r.get('SCHED_FIFO', '-')} |")
    return "\n".join(lines)


def single_process(networks: list[str], tmp: Path) -> list[tuple[str, dict[str, Any]]]:
    rows = []
    for net in networks:
        name = Path(net).stem
        lock = run_json(["run", "--network", net], tmp / f"{name}-lock.json")
        wall = run_json(["run", "--network", net, "--clock", "wall"], tmp / f"{name}-wall.json")
        rows.append((f"{name}, lockstep", figures(lock, None)))
        rows.append((f"{name}, --clock wall, one process", figures(wall, lock)))
    return rows


def start(args: list[str], tmp: Path, name: str) -> subprocess.Popen[str]:
    err = (tmp / f"{name}.err").open("w")
    return subprocess.Popen([*INPIPE, *args], cwd=ROOT, text=True, stdout=subprocess.DEVNULL,
                            stderr=err)


def wait_travel(progress: Path, percent: float, plant: subprocess.Popen[str]) -> None:
    """Until the plant's progress lines show ``percent`` of the travel done (the robot
    is driving)."""
    while plant.poll() is None:
        done = [float(m[1]) for m in re.finditer(r"([0-9.]+) % of travel",
                                                 progress.read_text())]
        if done and done[-1] >= percent:
            return
        time.sleep(0.05)


def three_processes(net: str, tmp: Path, kill: str | None = None) -> dict[str, Any]:
    """Inside the namespace: firmware, host, plant on udp_multicast; ``kill`` names a
    node to SIGKILL once 30 % of the travel is done."""
    common = [*UDP, "--network", net]
    fw = start(["firmware", *common], tmp, "fw")
    host = start(["host", *common], tmp, "host")
    time.sleep(3.0)  # both listening
    out = tmp / f"plant-{kill or 'none'}.json"
    plant = start(["plant", *common, "--json", str(out)], tmp, "plant")
    killed_at = None
    if kill is not None:
        wait_travel(tmp / "plant.err", 30.0, plant)
        victim = fw if kill == "firmware" else host
        killed_at = time.monotonic()
        victim.send_signal(signal.SIGKILL)
    plant.wait(timeout=600)
    rc = {"plant": plant.returncode, "firmware": fw.wait(timeout=60),
          "host": host.wait(timeout=60)}
    report = json.loads(out.read_text()) if out.is_file() else {}
    fw_err = (tmp / "fw.err").read_text()
    result: dict[str, Any] = {"rc": rc, "report": report, "killed_at": killed_at,
                              "firmware_stderr": fw_err.strip().splitlines()[-2:],
                              "plant_stderr": (tmp / "plant.err").read_text()
                              .strip().splitlines()[-3:]}
    m = re.search(r"HOST_TIMEOUT latched ([0-9.]+) s after the last host command "
                  r"\(monotonic ([0-9.]+)\)", fw_err)
    if m:
        result["host_timeout_after_last_command_s"] = float(m[1])
        if killed_at is not None:
            result["host_timeout_after_kill_s"] = round(float(m[2]) - killed_at, 4)
    if kill == "firmware" and report:
        rt = report["realtime"]
        brakes = rt["power_stage_brakes"]
        if brakes:
            braked_monotonic = rt["t0_monotonic_s"] + brakes[0]["braked_s"]
            result["brake_after_kill_s"] = round(braked_monotonic - (killed_at or 0.0), 4)
            result["brake_after_last_command_ms"] = brakes[0]["after_ms"]
    return result


def inside(networks: list[str]) -> None:
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        out: dict[str, Any] = {"runs": {}}
        for net in networks:
            out["runs"][net] = three_processes(net, tmp)
        out["kill_firmware"] = three_processes(networks[0], tmp, "firmware")
        out["kill_host"] = three_processes(networks[0], tmp, "host")
        print(json.dumps(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=["tests/data/short.toml", "paper"])
    parser.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--skip-single", action="store_true")
    args = parser.parse_args()
    if args.inside:
        inside(args.networks)
        return
    with tempfile.TemporaryDirectory() as folder:
        rows = [] if args.skip_single else single_process(args.networks, Path(folder))
    done = subprocess.run(["unshare", "-n", "sh", "-c", NETNS, "sh", sys.executable,
                           __file__, "--inside", "--networks", *args.networks],
                          text=True, capture_output=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"three processes: {done.stderr.strip()}")
    multi = json.loads(done.stdout)
    lock = {name.split(",")[0]: r for name, r in rows if name.endswith("lockstep")}
    for net, res in multi["runs"].items():
        name = Path(net).stem
        rows.append((f"{name}, three processes, udp_multicast",
                     {**figures(res["report"], None), **(
                         {"vs lockstep %": round(
                             (res["report"]["traverse_time_s"] - lock[name]["traverse s"])
                             / lock[name]["traverse s"] * 100.0, 2)} if name in lock else {})}))
    print(table(rows))
    kf, kh = multi["kill_firmware"], multi["kill_host"]
    print()
    print(f"firmware killed at 30 % of the travel: plant braked "
          f"{kf.get('brake_after_kill_s')} s after the kill "
          f"({kf.get('brake_after_last_command_ms')} ms after the last motor command); "
          f"plant outcome {kf['report'].get('outcome')}, exit {kf['rc']['plant']}")
    print(f"host killed at 30 % of the travel: firmware latched HOST_TIMEOUT "
          f"{kh.get('host_timeout_after_kill_s')} s after the kill "
          f"({kh.get('host_timeout_after_last_command_s')} s after the last host command); "
          f"plant outcome {kh['report'].get('outcome')}, firmware exit {kh['rc']['firmware']}")
    for name, run in (("firmware", kf), ("host", kh)):
        if not run["report"]:
            print(f"{name} killed: the plant wrote no report; it said: "
                  + " | ".join(run["plant_stderr"]))


if __name__ == "__main__":
    main()
