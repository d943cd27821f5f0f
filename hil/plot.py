"""Plot of a run like the paper's figures: track speeds against time, theory dashed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from inpipe.errors import ConfigError
from sim_plant.params import TRACKS

if TYPE_CHECKING:
    from hil.lockstep import RunResult

#: Window of the speed estimate from encoder counts in the plot.
SPEED_WINDOW_CYCLES = 5
COLOURS = ("tab:blue", "tab:orange", "tab:green")


def require_matplotlib() -> None:
    """A one-line :class:`ConfigError` when matplotlib (the ``plot`` extra) is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ConfigError("--plot needs matplotlib: pip install 'inpipe[plot]'") from None


def plot_run(result: RunResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report = result.report
    ser = result.collector.series
    t = np.asarray(ser.time_s)
    counts = np.asarray(ser.counts, dtype=float)
    slip = np.asarray(ser.slip)
    cpr = result.firmware.config.calibration.sprocket_encoder_cpr
    diameter = result.firmware.config.calibration.sprocket_diameter_mm
    n = SPEED_WINDOW_CYCLES
    speed = (counts[n:] - counts[:-n]) * math.pi * diameter / cpr / (t[n:] - t[:-n])[:, None]
    t_mid = (t[n:] + t[:-n]) / 2.0
    fig, (ax, ax_slip) = plt.subplots(2, 1, figsize=(11, 7), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1]})
    for j, name in enumerate(TRACKS):
        ax.plot(t_mid, speed[:, j], color=COLOURS[j], lw=1.0, label=f"track {name}")
        ax_slip.plot(t, slip[:, j] * 100.0, color=COLOURS[j], lw=1.0, label=f"track {name}")
    for k, row in enumerate(report["sections"]):
        t0, t1 = row["t_start_s"], row["t_end_s"]
        if k % 2 == 0:
            ax.axvspan(t0, t1, color="0.93", zorder=0)
            ax_slip.axvspan(t0, t1, color="0.93", zorder=0)
        ax.text((t0 + t1) / 2.0, 0.02, row["name"], transform=ax.get_xaxis_transform(),
                ha="center", fontsize=8, color="0.3")
        w0, w1 = row["window_s"]
        for j, name in enumerate(TRACKS):
            ax.hlines(row["theory_track_speed_mm_s"][name], w0, w1, colors="k",
                      linestyles="dashed", lw=0.9, zorder=5,
                      label="theory (Kim)" if k == 0 and j == 0 else None)
    ax.set_ylabel("track speed [mm/s]")
    ax.set_title(f"{report['scenario']} network, mu = {report['orientation_deg']:g} deg, "
                 f"{report['differential']} differential: traverse "
                 f"{report['traverse_time_s']:.2f} s (theory "
                 f"{report['theory_traverse_time_s']:.2f} s)")
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    ax_slip.set_ylabel("true slip [%]")
    ax_slip.set_xlabel("simulated time [s]")
    ax_slip.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
