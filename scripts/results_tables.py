"""Print the results tables of docs/results.md (markdown) from fresh lockstep runs.

    python scripts/results_tables.py > /tmp/results.md

Runs the paper's scenario at mu = 0, 30, 60 with the three-output differential, and at
mu = 0 with the cascade and locked drives, each with seed 1 on the virtual bus.
"""

from __future__ import annotations

import argparse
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


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(
        description="Print the results tables of docs/results.md (markdown) from fresh "
                    "lockstep runs "
                    "of the paper's scenario: three_output at mu = 0, 30, 60, cascade and "
                    "locked at mu = 0, seed 1, virtual bus (five traverses, about a minute "
                    "or more).").parse_args(argv)
    runs = [(f"three_output, mu = {mu:g}", Scenario(orientation_deg=mu))
            for mu in (0.0, 30.0, 60.0)]
    runs += [(f"{d}, mu = 0", Scenario(differential=d)) for d in ("cascade", "locked")]
    reports = [(label, run_lockstep(s).report.to_json()) for label, s in runs]
    print("| run | worst bend APE % | worst straight error % | max bend slip "
          "| traverse [s] (vs 56.17) | bus load % | wall [s] | real-time factor |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, report in reports:
        print(summary_row(label, report))
    for label, report in reports:
        print(f"\n**{label}**\n")
        print("\n".join(section_table(report)))


if __name__ == "__main__":
    main()
