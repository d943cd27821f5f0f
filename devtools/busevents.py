"""The moments of a real bus's life, played on the three nodes as processes.

Each :class:`EventCase` starts ``inpipe firmware``, ``inpipe host`` and ``inpipe plant``
(``--clock wall``) at the same moment on python-can's ``udp_multicast`` inside a private
network namespace whose only interface is the loopback (``unshare -n``, root), waits
until the firmware's heartbeat first shows RUNNING, then, ``at_s`` later, does what the
case says: stop a node (SIGSTOP, then SIGCONT after ``duration_s``), kill it (SIGKILL),
start a second ``inpipe host``, or send another host's commands from a script (valid CRC
and counter: a rogue sender). A recorder in the namespace keeps every frame with its
arrival time on the monotonic clock, which all processes on the machine share, and the
plant's report says when its power stage braked; :func:`judge` then reads off what
happened: the faults the heartbeat showed in order, DRIVE commands after the power
stage had braked and before a fresh ARM, the largest true speed, each node's exit
status and last line.

``tests/test_bus_events.py`` runs these cases; ``scripts/bus_events_table.py`` makes the
table in docs/safety.md. Usage (root, from the checkout)::

    python -m devtools.busevents --case stop-firmware-0.3 --out DIR
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can

from dbc import E2EState, load_codec
from inpipe.errors import FrameError

ROOT = Path(__file__).resolve().parents[1]
NETWORK = ROOT / "tests" / "data" / "short.toml"
GROUP = "239.74.163.3"
#: Inside the new namespace: loopback up, multicast routed to it, then the command.
NETNS = ("ip link set lo up && ip link set lo multicast on && "
         'ip route add 224.0.0.0/4 dev lo && exec "$@"')
NODES = ("firmware", "host", "plant")
#: Wall seconds a case may take, start-up on a loaded machine included.
CASE_TIMEOUT_S = 240.0


@dataclass(frozen=True)
class EventCase:
    """One event: ``event`` is none, stop, kill, second-host or rogue; ``node`` the node
    it hits; ``at_s`` after the heartbeat first shows RUNNING."""

    name: str
    event: str
    node: str = ""
    duration_s: float = 0.0
    at_s: float = 3.0
    #: Extra options for every node (e.g. longer idle timeouts for a 2 s stall).
    node_args: tuple[str, ...] = ()
    plant_args: tuple[str, ...] = ()
    #: What the case means for the robot, for the table.
    expect: str = ""


_LONG = ("--idle-timeout", "5")
_LONG_PLANT = ("--firmware-timeout", "5")
CASES = (
    EventCase("start-together", "none",
              expect="completes: no node takes the frames that queued before its loop"),
    EventCase("stop-firmware-0.3", "stop", "firmware", 0.3,
              expect="OVERRUN, braked, no DRIVE after the power stage's brake"),
    EventCase("stop-firmware-2", "stop", "firmware", 2.0, node_args=_LONG,
              plant_args=_LONG_PLANT,
              expect="OVERRUN, braked, no DRIVE after the power stage's brake"),
    EventCase("stop-plant-0.3", "stop", "plant", 0.3,
              expect="SENSOR_TIMEOUT (the plant's silence), braked"),
    EventCase("stop-plant-2", "stop", "plant", 2.0, node_args=_LONG, plant_args=_LONG_PLANT,
              expect="SENSOR_TIMEOUT (the plant's silence), braked"),
    EventCase("stop-host-0.3", "stop", "host", 0.3,
              expect="HOST_TIMEOUT (the host's silence), controlled stop"),
    EventCase("stop-host-2", "stop", "host", 2.0, node_args=_LONG, plant_args=_LONG_PLANT,
              expect="HOST_TIMEOUT (the host's silence), controlled stop"),
    EventCase("kill-firmware", "kill", "firmware",
              expect="the power stage brakes 100 ms after the last command"),
    EventCase("kill-plant", "kill", "plant",
              expect="SENSOR_TIMEOUT, braked"),
    EventCase("kill-host", "kill", "host",
              expect="HOST_TIMEOUT, controlled stop"),
    EventCase("term-plant", "term", "plant",
              expect="the plant ends interrupted (exit 143), its log and report written"),
    EventCase("second-host", "second-host",
              expect="the second host refuses to start (exit 5); the run completes"),
    EventCase("rogue-host", "rogue", duration_s=1.0,
              expect="SECOND_SENDER or STALE_DATA, braked; the host sends DISARM, stops "
                     "(exit 5)"),
)
CASE_NAMES = tuple(c.name for c in CASES)


def case_named(name: str) -> EventCase:
    for case in CASES:
        if case.name == name:
            return case
    raise ValueError(f"unknown case {name!r} (choose from {', '.join(CASE_NAMES)})")


# -- the namespace ----------------------------------------------------------------------
_PROBE = """
import can, sys
a = can.Bus(interface="udp_multicast", channel=sys.argv[1])
b = can.Bus(interface="udp_multicast", channel=sys.argv[1])
a.send(can.Message(arbitration_id=0x123, data=b"probe", is_extended_id=False))
got = b.recv(5.0)
a.shutdown()
b.shutdown()
raise SystemExit(0 if got is not None and bytes(got.data) == b"probe" else 1)
"""


def in_namespace(argv: Sequence[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
    """``argv`` in a new private network namespace, loopback only, multicast on it."""
    return subprocess.run(["unshare", "-n", "sh", "-c", NETNS, "sh", *argv], text=True,
                          capture_output=True, check=False, **kwargs)


@functools.cache
def multicast_unavailable() -> str | None:
    """``None`` if udp_multicast works on a private namespace's loopback, else why not."""
    if importlib.util.find_spec("msgpack") is None:  # python-can's udp_multicast needs it
        return "python-can's udp_multicast needs msgpack: pip install -e '.[multicast]'"
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} not found (util-linux, iproute2)"
    try:
        done = in_namespace([sys.executable, "-c", _PROBE, GROUP], timeout=120)
    except subprocess.TimeoutExpired:
        return "the loopback multicast probe did not finish within 120 s"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return ("no private network namespace with loopback multicast here (unshare -n "
                f"needs root or CAP_SYS_ADMIN): exit {done.returncode}: {last}")
    return None


# -- inside the namespace -------------------------------------------------------------
class _Recorder(can.Listener):
    """Every frame on the bus with its arrival on the monotonic clock; notes when the
    firmware's heartbeat first shows RUNNING."""

    def __init__(self) -> None:
        self.codec = load_codec()
        self.frames: list[tuple[float, can.Message]] = []
        self.running = threading.Event()
        self._heartbeat = self.codec.info("FW_Heartbeat").frame_id
        self._running_code = {v: k for k, v in
                              self.codec.choices("FW_Heartbeat", "State").items()}["RUNNING"]

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((time.monotonic(), msg))
        if msg.arbitration_id == self._heartbeat and not self.running.is_set():
            try:
                d = self.codec.decode(msg)
            except FrameError:
                return
            if int(d.signals["State"]) == self._running_code:
                self.running.set()


def _node_argv(node: str, case: EventCase, out: Path) -> list[str]:
    argv = [sys.executable, "-m", "hil.cli", node, "--interface", "udp_multicast",
            "--channel", GROUP, "--allow-transmit", "--clock", "wall",
            "--network", str(NETWORK)]
    if node != "plant":
        argv += case.node_args
    else:
        argv += ["-q", "--json", str(out / "plant.json"), "--log", str(out / "plant.log"),
                 *case.plant_args]
    return argv


def _start(node: str, case: EventCase, out: Path, tag: str = "") -> subprocess.Popen[bytes]:
    name = tag or node
    return subprocess.Popen(_node_argv(node, case, out), cwd=ROOT,
                            stdout=(out / f"{name}.out").open("wb"),
                            stderr=(out / f"{name}.err").open("wb"),
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def _rogue(bus: can.BusABC, seconds: float) -> int:
    """Another host's commands for ``seconds``: valid CRC and counter, 50 mm/s, at the
    host's cycle time (a second host left running); how many were sent."""
    codec = load_codec()
    e2e = E2EState()
    end = time.monotonic() + seconds
    sent = 0
    while time.monotonic() < end:
        bus.send(codec.message("HOST_Command", {"Request": 0, "TargetSpeed": 50.0,
                                                "ArmToken": 0}, e2e))
        sent += 1
        time.sleep(codec.info("HOST_Command").cycle_time_s or 0.02)
    return sent


def _wait_all(procs: dict[str, subprocess.Popen[bytes]], timeout_s: float) -> dict[str, int]:
    end = time.monotonic() + timeout_s
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes[name] = -999  # did not end in time: killed by the harness
    return codes


def _apply(case: EventCase, procs: dict[str, subprocess.Popen[bytes]], out: Path,
           bus: can.BusABC) -> dict[str, Any]:
    """Do the case's event now; what was done, with its monotonic times."""
    done: dict[str, Any] = {"event_s": time.monotonic()}
    target = procs.get(case.node)
    if case.event == "stop" and target is not None:
        target.send_signal(signal.SIGSTOP)
        time.sleep(case.duration_s)
        target.send_signal(signal.SIGCONT)
        done["resumed_s"] = time.monotonic()
    elif case.event == "kill" and target is not None:
        target.send_signal(signal.SIGKILL)
    elif case.event == "term" and target is not None:
        target.send_signal(signal.SIGTERM)
    elif case.event == "second-host":
        procs["host2"] = _start("host", case, out, "host2")
    elif case.event == "rogue":
        done["rogue_frames"] = _rogue(bus, case.duration_s)
    return done


def run_inside(case: EventCase, out: Path) -> None:
    """The case, inside the namespace: the nodes, the event, the record (``out``)."""
    bus = can.Bus(interface="udp_multicast", channel=GROUP, receive_own_messages=False)
    recorder = _Recorder()
    notifier = can.Notifier(bus, [recorder])
    started = time.monotonic()
    procs = {node: _start(node, case, out) for node in NODES}
    result: dict[str, Any] = {"case": case.name, "started_s": started}
    try:
        if recorder.running.wait(timeout=CASE_TIMEOUT_S / 2):
            result["running_s"] = time.monotonic()
            time.sleep(case.at_s)
            result.update(_apply(case, procs, out, bus))
        result["rc"] = _wait_all(procs, CASE_TIMEOUT_S)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
        notifier.stop()
        bus.shutdown()
    base = recorder.frames[0][0] if recorder.frames else started
    result["record_t0_s"] = base
    with can.Logger(str(out / "bus.log")) as log:
        for arrival, msg in recorder.frames:
            msg.timestamp = arrival - base
            log.on_message_received(msg)
    (out / "inside.json").write_text(json.dumps(result, indent=1))


# -- outside: run and judge ------------------------------------------------------------
@dataclass(frozen=True)
class EventResult:
    """What happened in one case (times in seconds from the event)."""

    case: str
    reached_running: bool
    exit_status: dict[str, int]
    last_lines: dict[str, str]
    plant_outcome: str | None
    #: Non-NONE faults the heartbeat showed, in order.
    faults: tuple[str, ...]
    #: When the power stage's watchdog brakes took effect, from the event.
    power_stage_brakes_s: tuple[float, ...]
    #: DRIVE commands on the bus after a watchdog brake and before a fresh ARM.
    drive_after_brake: int
    #: DRIVE commands the plant's power stage refused while braked.
    drive_refused_by_plant: int | None
    max_true_speed_mm_s: float | None
    frames_recorded: int
    #: Frames in the plant's log (its partial file when it was killed), and the frames
    #: the recorder saw up to one second before the event (what a log flushed at least
    #: once a second must hold).
    plant_log_frames: int | None
    recorded_before_event_1s: int
    plant_log: str

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def run_case(case: EventCase, out: Path) -> EventResult:
    """Run ``case`` in a fresh private network namespace; its result, with the raw
    material (bus.log, each node's stderr, plant.json, inside.json) left in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    done = in_namespace([sys.executable, "-m", "devtools.busevents", "--inside", "--case",
                         case.name, "--out", str(out)], cwd=ROOT, timeout=CASE_TIMEOUT_S * 2,
                        env={**os.environ, "PYTHONPATH": str(ROOT)})
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"{case.name}: the harness failed: exit {done.returncode}: {last}")
    return judge(case, out)


def _last_line(path: Path) -> str:
    if not path.exists():
        return ""
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


@dataclass
class _Scan:
    """What the recorded bus shows."""

    faults: list[str] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    drive_after_brake: int = 0
    frames: int = 0


def _scan(log: Path, brakes: list[float]) -> _Scan:
    """The faults the heartbeat showed in order, the true speeds, and the DRIVE commands
    after a watchdog brake (times ``brakes``, the log's clock) and before a fresh ARM."""
    codec = load_codec()
    states = codec.choices("FW_Heartbeat", "State")
    fault_names = codec.choices("FW_Heartbeat", "Fault")
    drive = {v: k for k, v in codec.choices("FW_MotorCommand", "Mode").items()}["DRIVE"]
    scan = _Scan()
    braked = False
    pending = sorted(brakes)
    for msg in can.LogReader(str(log)):
        scan.frames += 1
        try:
            d = codec.decode(msg)
        except FrameError:
            continue
        while pending and msg.timestamp >= pending[0]:
            pending.pop(0)
            braked = True
        if d.name == "FW_Heartbeat":
            fault = fault_names.get(int(d.signals["Fault"]), "?")
            if fault != "NONE" and (not scan.faults or scan.faults[-1] != fault):
                scan.faults.append(fault)
            braked = braked and states.get(int(d.signals["State"])) != "ARMED"
        elif d.name == "FW_MotorCommand":
            scan.drive_after_brake += braked and int(d.signals["Mode"]) == drive
        elif d.name == "SIM_TruthBody":
            scan.speeds.append(abs(float(d.signals["Speed"])))
    return scan


def judge(case: EventCase, out: Path) -> EventResult:
    """Read off what happened in a case run in ``out``."""
    inside = json.loads((out / "inside.json").read_text())
    t0 = float(inside["record_t0_s"])
    event = float(inside.get("event_s", t0)) - t0
    plant: dict[str, Any] | None = None
    if (out / "plant.json").exists():
        plant = json.loads((out / "plant.json").read_text())
    rt = plant.get("realtime") if plant is not None else None
    brakes = [] if not rt else [float(rt["t0_monotonic_s"]) - t0 + b["applied_s"]
                                for b in rt["power_stage_brakes"]]
    scan = _scan(out / "bus.log", brakes)
    plant_log = out / "plant.log"
    if not plant_log.exists() and (out / "plant.log.partial").exists():
        plant_log = out / "plant.log.partial"
    before = sum(1 for m in can.LogReader(str(out / "bus.log")) if m.timestamp < event - 1.0)
    names = list(inside.get("rc", {}))
    return EventResult(
        case=case.name,
        reached_running="running_s" in inside,
        exit_status={k: int(v) for k, v in inside.get("rc", {}).items()},
        last_lines={n: _last_line(out / f"{n}.err") for n in names},
        plant_outcome=None if plant is None else str(plant["outcome"]),
        faults=tuple(scan.faults),
        power_stage_brakes_s=tuple(round(b - event, 4) for b in brakes),
        drive_after_brake=scan.drive_after_brake,
        drive_refused_by_plant=None if not rt else int(rt["drive_commands_refused"]),
        max_true_speed_mm_s=round(max(scan.speeds), 2) if scan.speeds else None,
        frames_recorded=scan.frames,
        plant_log_frames=_complete_frames(plant_log) if plant_log.exists() else None,
        recorded_before_event_1s=before,
        plant_log=plant_log.name if plant_log.exists() else "",
    )


def _complete_frames(log: Path) -> int:
    """The frames of a candump log's complete lines (a killed writer's last line may be
    cut)."""
    if log.suffix == ".partial":
        text = log.read_text(errors="replace")
        return text[: text.rfind("\n") + 1].count("\n")
    return sum(1 for _ in can.LogReader(str(log)))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", required=True, choices=CASE_NAMES)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    case = case_named(args.case)
    if args.inside:
        run_inside(case, args.out)
        return 0
    result = run_case(case, args.out)
    sys.stdout.write(json.dumps(result.to_json(), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["CASES", "EventCase", "EventResult", "in_namespace", "judge",
           "multicast_unavailable", "run_case"]
