"""Print the results tables of docs/results.md (markdown) from fresh lockstep runs.

    python scripts/results_tables.py                          # print them
    python scripts/results_tables.py --write docs/results.md  # make results

Runs the paper's scenario at mu = 0, 30, 60 with the three-output differential, and at
mu = 0 with the cascade and locked drives, each with seed 1 on the virtual bus.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path
from typing import Any

from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario


def section_table(report: dict[str, Any]) -> list[str]:
    lines = [
        "| section | steady | window [s] | v_A | v_B | v_C | theory A / B / C | APE % (max) "
        "| max abs slip A / B / C | compression A / B / C [mm] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in report["sections"]:
        v, th, s, c = (r["mean_track_speed_mm_s"], r["theory_track_speed_mm_s"],
                       r["max_abs_slip"], r["mean_compression_mm"])
        lines.append(
            f"| {r['name']} | {'yes' if r['steady'] else 'no'} | "
            f"{r['window_s'][0]:.2f}-{r['window_s'][1]:.2f} | {v['A']:.2f} | {v['B']:.2f} | "
            f"{v['C']:.2f} | {th['A']:.2f} / {th['B']:.2f} / {th['C']:.2f} | "
            f"{r['ape_percent']:.2f} ({r['ape_max_percent']:.2f}) | "
            f"{s['A']:.4f} / {s['B']:.4f} / {s['C']:.4f} | "
            f"{c['A']:.2f} / {c['B']:.2f} / {c['C']:.2f} |")
    return lines


def summary_row(label: str, report: dict[str, Any]) -> str:
    bends = [r for r in report["sections"] if r["kind"] == "bend" and r["steady"]]
    straights = [r for r in report["sections"] if r["kind"] == "straight" and r["steady"]]
    bend_ape = max(r["ape_max_percent"] for r in bends)
    straight_err = max(abs(v - report["target_speed_mm_s"]) / report["target_speed_mm_s"] * 100
                       for r in straights for v in r["mean_track_speed_mm_s"].values())
    bend_slip = max(max(r["max_abs_slip"].values()) for r in bends)
    return (f"| {label} | {bend_ape:.3f} | {straight_err:.3f} | {bend_slip:.4f} | "
            f"{report['traverse_time_s']:.2f} ({report['traverse_time_error_percent']:+.2f} %) "
            f"| {report['bus']['load_percent_500k']:.1f} | {report['wall_time_s']:.1f} "
            f"| {report['real_time_factor']:.1f} |")


BEGIN = "<!-- made by scripts/results_tables.py (make results): from here -->"
END = "<!-- made by scripts/results_tables.py: to here -->"


def machine_line(load_before: tuple[float, float, float]) -> str:
    """When, on what, and under which load the tables were made (the wall times and
    real-time factors depend on it)."""
    load_after = os.getloadavg()
    return (f"Made {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
            f"{platform.machine()} with {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, load average {load_before[0]:.1f} at the start "
            f"and {load_after[0]:.1f} at the end (1-minute; the machine may be shared).")


def tables(reports: list[tuple[str, dict[str, Any]]]) -> list[str]:
    lines = ["| run | worst bend APE % | worst straight error % | max bend slip "
             "| traverse [s] (vs 56.17) | bus load % | wall [s] | real-time factor |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    lines += [summary_row(label, report) for label, report in reports]
    for label, report in reports:
        lines += ["", f"**{label}**", "", *section_table(report)]
    return lines


def write_between_markers(path: Path, lines: list[str]) -> None:
    """Replace what is between :data:`BEGIN` and :data:`END` in ``path``."""
    text = path.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{path}: no markers {BEGIN!r} ... {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(head + "\n".join([BEGIN, *lines, END]) + tail, encoding="utf-8")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Print the results tables of docs/results.md (markdown) from fresh "
                    "lockstep runs "
                    "of the paper's scenario: three_output at mu = 0, 30, 60, cascade and "
                    "locked at mu = 0, seed 1, virtual bus (five traverses, about a minute "
                    "or more).")
    parser.add_argument("--write", type=Path, metavar="FILE.md",
                        help="replace the tables between the markers in FILE.md "
                             "(docs/results.md) instead of printing them")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    runs = [(f"three_output, mu = {mu:g}", Scenario(orientation_deg=mu))
            for mu in (0.0, 30.0, 60.0)]
    runs += [(f"{d}, mu = 0", Scenario(differential=d)) for d in ("cascade", "locked")]
    reports = [(label, run_lockstep(s).report.to_json()) for label, s in runs]
    lines = [machine_line(load_before), "", *tables(reports)]
    if args.write is None:
        print("\n".join(lines))
    else:
        write_between_markers(args.write, lines)
        print(f"wrote the tables into {args.write}")


if __name__ == "__main__":
    main()
