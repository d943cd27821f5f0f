"""The table of a real bus's events (docs/safety.md): each case of
``devtools.busevents`` (the three nodes as processes on udp_multicast in a private
network namespace, root), once or ``--repeat`` times, with what happened.

    python scripts/bus_events_table.py [--cases NAME ...] [--repeat N] [--load N]
        [--out DIR] [--json FILE]

``--load N`` runs N CPU-bound processes beside the cases (a busy machine). Prints a
Markdown table; ``--json`` keeps every result.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from devtools.busevents import CASE_NAMES, EventResult, case_named, run_case


def _burn() -> None:
    while True:
        sum(range(10_000))


def _row(results: list[EventResult]) -> str:
    r = results[0]
    case = case_named(r.case)

    def each(values: list[str]) -> str:
        return values[0] if len(set(values)) == 1 else " / ".join(values)

    faults = each([" > ".join(x.faults) or "none" for x in results])
    status = each([", ".join(f"{k} {v}" for k, v in x.exit_status.items()) for x in results])
    brakes = each([", ".join(f"{b * 1000.0:.0f}" for b in x.power_stage_brakes_s) or "-"
                   for x in results])
    drive = sum(x.drive_after_brake for x in results)
    refused = sum(x.drive_refused_by_plant or 0 for x in results)
    vmax = max((x.max_true_speed_mm_s or 0.0) for x in results)
    outcome = each([x.plant_outcome or "no report" for x in results])
    return (f"| {case.name} | {case.expect} | {len(results)} | {outcome} | {faults} | "
            f"{brakes} | {drive} / {refused} | {vmax:.1f} | {status} |")


HEADER = ("| case | expected | runs | plant outcome | faults (heartbeat, in order) | "
          "power stage braked [ms after the event] | DRIVE after brake (bus / refused) | "
          "max true speed [mm/s] | exit status |\n"
          "|---|---|---|---|---|---|---|---|---|")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", choices=CASE_NAMES, default=list(CASE_NAMES))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--load", type=int, default=0,
                        help="CPU-bound processes to run beside the cases")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--markdown", type=Path, default=None,
                        help="also write the table, with the command and the machine's "
                             "load, to this Markdown file (docs/bus-events.md)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="inpipe-bus-events-"))
    burners = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(args.load)]
    for b in burners:
        b.start()
    rows, everything = [], []
    t0 = time.monotonic()
    try:
        for name in args.cases:
            results = []
            for k in range(args.repeat):
                result = run_case(case_named(name), out / f"{name}-{k + 1}")
                results.append(result)
                everything.append(result.to_json())
                print(f"{name} run {k + 1}: {' > '.join(result.faults) or 'no fault'}, "
                      f"exit {result.exit_status}", file=sys.stderr, flush=True)
            rows.append(_row(results))
    finally:
        for b in burners:
            b.terminate()
    took = time.monotonic() - t0
    print(f"{len(everything)} runs in {took:.0f} s, {args.load} CPU-bound "
          f"processes beside them; raw results in {out}", file=sys.stderr)
    table = HEADER + "\n" + "\n".join(rows)
    print(table)
    if args.markdown is not None:
        load = os.getloadavg()
        command = "python scripts/bus_events_table.py " + " ".join(
            argv if argv is not None else sys.argv[1:])
        args.markdown.write_text(
            "# A real bus's life: stalls, kills, restarts and a second host\n\n"
            "Made by `" + command.strip() + "` (root: each case in its own private network "
            "namespace), " + time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + ", "
            f"{len(everything)} runs in {took:.0f} s, {args.load} CPU-bound processes beside "
            f"them, load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} "
            f"on {os.cpu_count()} cores.\n\n"
            "Each case starts `inpipe firmware`, `inpipe host` and `inpipe plant` "
            "(`--clock wall`, `tests/data/short.toml`) at the same moment on udp_multicast "
            "and acts 3 s after the heartbeat first shows RUNNING "
            "(`devtools/busevents.py`; how each part works: docs/stalls.md). Times are "
            "from the event; exit status -9 is a killed node, 3 the plant's safe stop, "
            "4 a firmware that latched a fault, 5 a host that found another host.\n\n"
            + table + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps(everything, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
