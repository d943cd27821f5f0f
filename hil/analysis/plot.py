"""Plot of a run like the paper's figures, with the firmware's estimates against truth.

Panels, sharing the time axis: the track speeds from the sprocket encoders with Kim's
theory per section; the true slip of each track with the firmware's estimate; the error
of the firmware's distance estimate (and of naive odometry) with its one-sigma band.
Each track has its own colour, line style and marker, so tracks that run at the same
speed (B and C at mu = 0) stay visible; the sections are shaded and named; the legends
sit outside the data, on the right.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.analysis.reports import RunReport
from inpipe.errors import ConfigError
from inpipe.extras import install_hint
from sim_plant.params import TRACKS

if TYPE_CHECKING:
    from hil.scenario import RunResult

#: Window of the speed estimate from encoder counts in the plot.
SPEED_WINDOW_CYCLES = 5
COLOURS = ("tab:blue", "tab:orange", "tab:green")
LINE_STYLES = ("-", "--", ":")
MARKERS = ("o", "s", "^")
#: Markers per line over the whole run (offset per track so they do not overlap).
MARKER_COUNT = 40


def require_matplotlib() -> None:
    """A one-line :class:`ConfigError` when matplotlib (the ``plot`` extra) is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ConfigError(f"--plot needs matplotlib: {install_hint('plot')}") from None


def _style(j: int, n: int) -> dict[str, Any]:
    every = max(1, n // MARKER_COUNT)
    return {"color": COLOURS[j], "ls": LINE_STYLES[j], "marker": MARKERS[j],
            "markevery": (j * every // 3, every), "ms": 4, "lw": 1.2}


def _sections(axes: list[Any], report: RunReport) -> None:
    """Shade every other section on every panel; name them above the first."""
    top = axes[0]
    for k, row in enumerate(report.sections):
        t0, t1 = row.t_start_s, row.t_end_s
        for ax in axes:
            ax.axvspan(t0, t1, color="0.92" if k % 2 == 0 else "0.97", zorder=0, lw=0)
        top.text((t0 + t1) / 2.0, 1.01, row.name, transform=top.get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=8, color="0.25")


def plot_run(result: RunResult, path: Path) -> None:
    """Write the figure of :func:`run_figure` to ``path`` (.png, .svg, .pdf)."""
    import matplotlib.pyplot as plt

    fig = run_figure(result)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_figure(result: RunResult) -> Any:
    """The matplotlib figure of a run (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report = result.report
    ser = result.collector.series
    if ser is None:
        raise ValueError("run_figure: the run kept no series (run it with keep_series)")
    t = np.asarray(ser.time_s)
    counts = np.asarray(ser.counts, dtype=float)
    slip = np.asarray(ser.slip)
    mm_per_count = result.firmware.config.calibration.drive.sprocket_mm_per_count
    n = SPEED_WINDOW_CYCLES
    speed = (counts[n:] - counts[:-n]) * mm_per_count / (t[n:] - t[:-n])[:, None]
    t_mid = (t[n:] + t[:-n]) / 2.0
    est = result.estimation.series if result.estimation is not None else None
    panels = 3 if est is not None and est.time_s else 2
    fig, axes = plt.subplots(panels, 1, figsize=(12, 3.2 + 2.3 * panels), sharex=True,
                             gridspec_kw={"height_ratios": [3, 1.6, 1.4][:panels]})
    ax, ax_slip = axes[0], axes[1]
    for j, name in enumerate(TRACKS):
        ax.plot(t_mid, speed[:, j], label=f"track {name}", **_style(j, len(t_mid)))
        ax_slip.plot(t, slip[:, j] * 100.0, label=f"true {name}", zorder=4,
                     **_style(j, len(t)))
    for k, row in enumerate(report.sections):
        w0, w1 = row.window_s
        for j, name in enumerate(TRACKS):
            ax.hlines(row.theory_track_speed_mm_s[name], w0, w1, colors="k",
                      linestyles="dashdot", lw=1.0, zorder=5,
                      label="theory (Kim)" if k == 0 and j == 0 else None)
    if est is not None and panels == 3:
        _estimates(axes, est, mm_per_count)
    _sections(list(axes), report)
    ax.set_ylabel("track speed [mm/s]")
    ax.set_title(f"{report.scenario} network, mu = {report.orientation_deg:g} deg, "
                 f"{report.differential} differential: traverse "
                 f"{report.traverse_time_s:.2f} s (theory "
                 f"{report.theory_traverse_time_s:.2f} s)", pad=16)
    ax_slip.set_ylabel("slip [%]")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    axes[-1].set_xlabel("simulated time [s]")
    fig.tight_layout()
    return fig


def _estimates(axes: Any, est: Any, mm_per_count: float) -> None:
    """The firmware's slip estimates on the slip panel, its distance error on the last."""
    t = np.asarray(est.time_s)
    slip = np.asarray(est.slip)
    ax_slip, ax_dist = axes[1], axes[2]
    for j, name in enumerate(TRACKS):
        ax_slip.plot(t, slip[:, j] * 100.0, color=COLOURS[j], lw=0.6, alpha=0.45,
                     zorder=2, label=f"estimated {name}")
    true_mm = np.asarray(est.true_position_mm) - est.true_position_mm[0]
    distance = np.asarray(est.distance_mm)
    std = np.asarray(est.distance_std_mm)
    ax_dist.fill_between(t, -std, std, color="tab:purple", alpha=0.2, lw=0,
                         label="estimate one-sigma")
    ax_dist.plot(t, distance - true_mm, color="tab:purple", lw=1.2,
                 label="estimated - true")
    naive = np.asarray(est.counts, dtype=float).mean(axis=1) * mm_per_count
    ax_dist.plot(t, naive - naive[0] - true_mm, color="0.4", ls="--", lw=1.0,
                 label="naive odometry - true")
    ax_dist.set_ylabel("distance error [mm]")
