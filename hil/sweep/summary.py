"""``DIR/summary.md`` and the plots of a study, from its rows.

What is drawn follows the axes: a ``seed`` axis makes distributions (percentiles,
histograms) over the seeds; one numeric axis makes lines against it (one line per value
of the other, named axes); two numeric axes make heatmaps; Morris and Sobol samples make
SALib's indices and a bar chart. Theory is overlaid where it exists: Kim's track speeds
on an ``orientation`` axis, the traction limit on spring preload and wall friction axes
(:mod:`hil.sweep.theory`). Plots are matplotlib figures rendered with Agg.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hil.sweep.execute import SweepRun
from hil.sweep.sampling import Case, sample_matrix, sensitivity_indices
from hil.sweep.study import PARAM_PREFIX, Axis, Study
from hil.sweep.theory import (
    climb_friction_limit,
    climb_preload_limit_mm,
    climb_preload_slide_mm,
    climb_slip,
)
from sim_plant import PAPER_ROBOT, RobotParams
from sim_plant.geometry import kim_track_speeds
from sim_plant.network import load_network
from sim_plant.params import TRACKS

SUMMARY = "summary.md"
DEFAULT_METRICS = ("outcome", "traverse_time_s", "derived.max_abs_slip",
                   "derived.bend_ape_percent", "estimation.distance_error_percent")
PRELOAD = "param.spring_preload_mm"
FRICTION = "param.wall_friction"
PERCENTILES = (5, 50, 95)
#: Heatmap colours of the categorical outcomes (others get the colour cycle).
MOTION_COLOURS = {"completed": "tab:green", "stalled": "tab:orange", "slid_back": "tab:red"}


@dataclass(frozen=True)
class Layout:
    """How a study's rows are laid out: the seed axis (replicates), numeric axes, named
    (categorical) axes."""

    replicate: Axis | None
    numeric: tuple[Axis, ...]
    named: tuple[Axis, ...]


def layout(study: Study) -> Layout:
    varied = [a for a in study.axes if a.bounds is not None or len(set(a.values)) > 1]
    seed = next((a for a in varied if a.name == "seed"), None)
    rest = [a for a in varied if a is not seed]
    return Layout(seed, tuple(a for a in rest if a.numeric),
                  tuple(a for a in rest if not a.numeric))


def study_frame(cases: Sequence[Case], frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``cases``, one per case, in the study's order."""
    if frame.empty:
        return frame
    rows = frame.drop_duplicates("case_key", keep="last").set_index("case_key")
    keys = [c.key for c in cases if c.key in rows.index]
    return rows.loc[keys].reset_index()


def write_summary(study: Study, run: SweepRun, frame: pd.DataFrame, out: Path) -> Path:
    """Write ``out/summary.md`` and the plots it links; return the summary's path."""
    df = study_frame(run.cases, frame)
    ok = df[df["status"] == "ok"] if "status" in df else df
    metrics = [m for m in (study.metrics or DEFAULT_METRICS) if m in df.columns]
    lines = _header(study, run, df)
    lines += _failures(df)
    lay = layout(study)
    if ok.empty:
        lines.append("No finished case: nothing to summarise.")
    elif study.sampling.method in ("morris", "sobol"):
        lines += _sensitivity(study, run.cases, df, metrics, out)
    elif lay.replicate is not None or study.sampling.method == "random":
        lines += _distributions(ok, [a.name for a in lay.named + lay.numeric], metrics, out)
    elif len(lay.numeric) == 1:
        lines += _lines(study, ok, lay.numeric[0], lay.named, metrics, out)
    elif len(lay.numeric) == 2:
        lines += _heatmaps(study, ok, lay.numeric, lay.named, metrics, out)
    else:
        lines += _table(ok, [a.name for a in study.axes], metrics)
    path = out / SUMMARY
    tmp = path.with_name(f".{SUMMARY}.tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


# -- text ----------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float | np.floating):
        return f"{value:.4g}"
    return str(value)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    out += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return [*out, ""]


def _header(study: Study, run: SweepRun, df: pd.DataFrame) -> list[str]:
    lines = [f"# Study {study.name}", ""]
    if study.description:
        lines += [study.description, ""]
    axes = ", ".join(
        f"`{a.name}` {a.bounds[0]:g}-{a.bounds[1]:g}" if a.bounds is not None
        else f"`{a.name}` ({len(a.values)}: {_span(a)})" for a in study.axes) or "none"
    base = ", ".join(f"`{k}` = {v}" for k, v in study.base.items()) or "defaults"
    failed = int((df["status"] == "failed").sum()) if "status" in df else 0
    lines += [f"- base: {base}", f"- axes: {axes}",
              f"- sampling: {study.sampling.method}"
              + (f" (n = {study.sampling.n}, seed {study.sampling.seed})"
                 if study.sampling.n else ""),
              f"- cases: {len(run.cases)}; computed in this run: {run.computed} "
              f"({run.wall_s:.1f} s wall on {run.workers} worker(s)); from earlier runs: "
              f"{run.skipped}; failed: {failed}"]
    for column in ("tool_version", "dbc_sha256"):
        if column in df:
            values = sorted(set(df[column].dropna().astype(str)))
            lines.append(f"- {column}: {', '.join(values)}")
    return [*lines, ""]


def _span(axis: Axis) -> str:
    values = list(axis.values)
    if len(values) <= 6:
        return ", ".join(_fmt(v) for v in values)
    return f"{_fmt(values[0])} ... {_fmt(values[-1])}"


def _failures(df: pd.DataFrame) -> list[str]:
    if "status" not in df:
        return []
    bad = df[df["status"] == "failed"]
    if bad.empty:
        return []
    inputs = [c for c in df.columns if c.startswith(PARAM_PREFIX)] + \
        ["network", "orientation", "differential", "seed", "faults"]
    rows = [(r["case_key"], ", ".join(f"{c}={_fmt(r[c])}" for c in inputs if c in r),
             r["error"]) for _, r in bad.iterrows()]
    return ["## Failed cases", "", *_md_table(("case", "inputs", "error"), rows)]


def _numeric(df: pd.DataFrame, metric: str) -> bool:
    values = df[metric].dropna()
    return not values.empty and pd.api.types.is_numeric_dtype(values) and \
        not pd.api.types.is_bool_dtype(values)


def _table(df: pd.DataFrame, axes: Sequence[str], metrics: Sequence[str]) -> list[str]:
    cols = [c for c in axes if c in df] + list(metrics)
    return ["## Cases", "", *_md_table(cols, df[cols].itertuples(index=False))]


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() else "-" for ch in text).strip("-")


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (8.0, 5.0)) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig: Any, out: Path, name: str) -> str:
    fig.savefig(out / name, dpi=110)
    return name


def _groups(df: pd.DataFrame, names: Sequence[str]) -> list[tuple[str, pd.DataFrame]]:
    if not names:
        return [("all", df)]
    out = []
    for values, sub in df.groupby(list(names), sort=False, dropna=False):
        values = values if isinstance(values, tuple) else (values,)
        out.append((", ".join(f"{n}={_fmt(v)}" for n, v in zip(names, values, strict=True)),
                    sub))
    return out


# -- distributions (seeds, random samples) --------------------------------------------


def _distributions(df: pd.DataFrame, by: Sequence[str], metrics: Sequence[str],
                   out: Path) -> list[str]:
    lines = ["## Distributions", ""]
    groups = _groups(df, by)
    for metric in metrics:
        if _numeric(df, metric):
            rows = []
            for label, sub in groups:
                v = sub[metric].dropna().to_numpy(dtype=float)
                pct = np.percentile(v, PERCENTILES) if v.size else [math.nan] * 3
                rows.append((label, v.size, v.mean() if v.size else math.nan, *pct,
                             v.min() if v.size else math.nan, v.max() if v.size else math.nan))
            lines += [f"### {metric}", ""]
            lines += _md_table(("group", "n", "mean", *(f"p{p}" for p in PERCENTILES), "min",
                                "max"), rows)
            fig, ax = _figure()
            for label, sub in groups:
                v = sub[metric].dropna().to_numpy(dtype=float)
                if v.size:
                    ax[0, 0].hist(v, bins=min(30, max(5, v.size // 3)), alpha=0.6, label=label)
            ax[0, 0].set_xlabel(metric)
            ax[0, 0].set_ylabel("cases")
            ax[0, 0].legend(fontsize=8)
            name = _save(fig, out, f"hist-{_slug(metric)}.png")
            lines += [f"![{metric}]({name})", ""]
        else:
            lines += [f"### {metric} (counts)", ""]
            counts = [(label, ", ".join(f"{k}: {n}" for k, n in
                                        sub[metric].astype(str).value_counts().items()))
                      for label, sub in groups]
            lines += _md_table(("group", "counts"), counts)
    return lines


# -- one numeric axis: lines ----------------------------------------------------------


def _lines(study: Study, df: pd.DataFrame, axis: Axis, named: Sequence[Axis],
           metrics: Sequence[str], out: Path) -> list[str]:
    lines = ["## Against " + axis.name, ""]
    groups = _groups(df, [a.name for a in named])
    numeric = [m for m in metrics if _numeric(df, m)]
    for metric in metrics:
        table = df.pivot_table(index=axis.name, columns=[a.name for a in named] or None,
                               values=metric, aggfunc="first") if named else \
            df.set_index(axis.name)[[metric]]
        header = [axis.name] + [_fmt(c) if not isinstance(c, tuple) else
                                ", ".join(map(_fmt, c)) for c in table.columns]
        lines += [f"### {metric}", ""]
        lines += _md_table(header, [(i, *row) for i, row in zip(table.index,
                                                                 table.to_numpy(), strict=True)])
    if numeric:
        fig, ax = _figure(len(numeric), 1, (10.0, 3.2 * len(numeric)))
        for k, metric in enumerate(numeric):
            for label, sub in groups:
                ax[k, 0].plot(sub[axis.name], sub[metric], marker="o", ms=3, label=label)
            _limit_line(study, axis, metric, ax[k, 0])
            values = df[metric].dropna().to_numpy(dtype=float)
            if values.size and values.min() > 0 and values.max() > 100 * values.min():
                ax[k, 0].set_yscale("log")  # values over decades: each line readable
            ax[k, 0].set_ylabel(metric)
            ax[k, 0].grid(alpha=0.3)
            ax[k, 0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        ax[-1, 0].set_xlabel(axis.name)
        name = _save(fig, out, f"lines-{_slug(axis.name)}.png")
        lines += [f"![against {axis.name}]({name})", ""]
    if axis.name == "orientation":
        lines += _kim(study, df, named, out)
    return lines


def _base_params(study: Study) -> RobotParams:
    overrides = {k[len(PARAM_PREFIX):]: repr(v) for k, v in study.base.items()
                 if k.startswith(PARAM_PREFIX)}
    return PAPER_ROBOT.with_overrides(overrides) if overrides else PAPER_ROBOT


def _limit_line(study: Study, axis: Axis, metric: str, ax: Any) -> None:
    """The traction limit on a preload or friction axis, as a vertical line."""
    params = _base_params(study)
    if axis.name == PRELOAD:
        x = climb_preload_limit_mm(params, params.wall_friction)
    elif axis.name == FRICTION:
        x = climb_friction_limit(params)
    else:
        return
    if math.isfinite(x):
        ax.axvline(x, color="k", ls="--", lw=1.0, label="traction limit")


def _kim(study: Study, df: pd.DataFrame, named: Sequence[Axis], out: Path) -> list[str]:
    """Measured bend track speeds against mu with Kim's ``v (R - r cos mu_i) / R``."""
    network_name = str(study.base.get("network", "paper"))
    network = load_network(network_name)
    bends = [s for s in network.segments if s.kind == "bend"]
    if not bends:
        return []
    bend = bends[0]
    column = f"sections.{bend.name}.mean_track_speed_mm_s"
    if f"{column}.A" not in df:
        return []
    target = _base_params(study).nominal_track_speed_mm_s

    def kim(mus: Any) -> np.ndarray:
        return np.array([kim_track_speeds(target, network.pipe_inner_radius_mm,
                                          bend.radius_mm, float(m) - bend.plane_deg)
                         for m in mus])

    mu = np.linspace(float(df["orientation"].min()), float(df["orientation"].max()), 241)
    theory = kim(mu)
    groups = _groups(df, [a.name for a in named])
    fig, ax = _figure(len(groups), 1, (10.0, 3.4 * len(groups)))
    rows = []
    for k, (label, sub) in enumerate(groups):
        a = ax[k, 0]
        for j, track in enumerate(TRACKS):
            a.plot(mu, theory[:, j], color=f"C{j}", lw=1.0, ls="--",
                   label=f"Kim, track {track}")
            a.plot(sub["orientation"], sub[f"{column}.{track}"], "o", color=f"C{j}", ms=3,
                   label=f"run, track {track}")
        a.set_title(f"{bend.name}: {label}", fontsize=9)
        a.set_ylabel("track speed [mm/s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        expected = kim(sub["orientation"])
        err = np.abs(np.column_stack([sub[f"{column}.{t}"] for t in TRACKS]) - expected)
        rows.append((label, len(sub), float(err.max()), float((err / expected).max() * 100)))
    ax[-1, 0].set_xlabel("orientation mu of track A [deg]")
    name = _save(fig, out, "kim-track-speeds.png")
    intro = (f"Kim et al.: v_i = v (R - r cos mu_i) / R, v = {target:.3f} mm/s, "
             f"R = {bend.radius_mm} mm, r = {network.pipe_inner_radius_mm} mm; "
             "mu_i = mu, mu + 120, mu + 240 deg.")
    table = _md_table(("group", "cases", "largest |run - Kim| [mm/s]",
                       "largest error [%]"), rows)
    return [f"## {bend.name} track speeds against Kim's formula", "", intro, "",
            *table, f"![Kim]({name})", ""]


# -- two numeric axes: heatmaps -------------------------------------------------------


def _heatmaps(study: Study, df: pd.DataFrame, axes: Sequence[Axis], named: Sequence[Axis],
              metrics: Sequence[str], out: Path) -> list[str]:
    y_axis, x_axis = axes
    lines = [f"## {y_axis.name} x {x_axis.name}", ""]
    groups = _groups(df, [a.name for a in named])
    for metric in metrics:
        lines += [f"### {metric}", ""]
        fig, ax = _figure(1, len(groups), (6.5 * len(groups), 5.0))
        for k, (label, sub) in enumerate(groups):
            grid = sub.pivot_table(index=y_axis.name, columns=x_axis.name, values=metric,
                                   aggfunc="first")
            lines += ([f"{label}:", ""] if len(groups) > 1 else [])
            lines += _md_table([f"{y_axis.name} \\ {x_axis.name}"] +
                               [_fmt(c) for c in grid.columns],
                               [(i, *row) for i, row in zip(grid.index, grid.to_numpy(),
                                                            strict=True)])
            _heatmap(ax[0, k], grid, metric, _numeric(sub, metric))
            _limit_curve(study, x_axis, y_axis, grid, ax[0, k])
            ax[0, k].set_title(label if len(groups) > 1 else metric, fontsize=9)
            ax[0, k].set_xlabel(x_axis.name)
            ax[0, k].set_ylabel(y_axis.name)
        name = _save(fig, out, f"heatmap-{_slug(metric)}.png")
        lines += [f"![{metric}]({name})", ""]
    if {y_axis.name, x_axis.name} == {PRELOAD, FRICTION}:
        lines += _traction_comparison(study, df, metrics)
    return lines


def _heatmap(ax: Any, grid: pd.DataFrame, metric: str, numeric: bool) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    xs, ys = list(grid.columns), list(grid.index)
    extent = _extent(xs, ys)
    if numeric:
        from matplotlib.colors import LogNorm

        data = grid.to_numpy(dtype=float)
        low, high = np.nanmin(data), np.nanmax(data)
        norm = LogNorm(low, high) if low > 0 and high > 100 * low else None  # decades
        image = ax.imshow(data, origin="lower", aspect="auto", extent=extent, cmap="viridis",
                          norm=norm)
        ax.figure.colorbar(image, ax=ax, label=metric)
        return
    values = grid.astype(object).where(grid.notna(), "missing").to_numpy()
    kinds = sorted({str(v) for v in values.ravel()})
    colours = [MOTION_COLOURS.get(k, f"C{i + 4}") for i, k in enumerate(kinds)]
    codes = np.vectorize(lambda v: kinds.index(str(v)))(values)
    ax.imshow(codes, origin="lower", aspect="auto", extent=extent,
              cmap=ListedColormap(colours), vmin=-0.5, vmax=len(kinds) - 0.5)
    legend = ax.legend(handles=[Patch(color=c, label=k)
                                for k, c in zip(kinds, colours, strict=True)],
                       fontsize=8, loc="upper left")
    ax.add_artist(legend)  # a theory curve's legend goes beside it


def _extent(xs: Sequence[float], ys: Sequence[float]) -> tuple[float, float, float, float]:
    def edges(v: Sequence[float]) -> tuple[float, float]:
        half = (float(v[-1]) - float(v[0])) / (len(v) - 1) / 2.0 if len(v) > 1 else 0.5
        return float(v[0]) - half, float(v[-1]) + half

    return (*edges(xs), *edges(ys))


def _limit_curve(study: Study, x_axis: Axis, y_axis: Axis, grid: pd.DataFrame,
                 ax: Any) -> None:
    names = (x_axis.name, y_axis.name)
    if set(names) != {PRELOAD, FRICTION}:
        return
    params = _base_params(study)
    friction_values = grid.columns if x_axis.name == FRICTION else grid.index
    mu = np.linspace(float(min(friction_values)), float(max(friction_values)), 200)
    for limit, style, label in ((climb_preload_limit_mm, "k--", "climb limit"),
                                (climb_preload_slide_mm, "k:", "slide limit")):
        preload = np.array([limit(params, m) for m in mu])
        x, y = (mu, preload) if x_axis.name == FRICTION else (preload, mu)
        ax.plot(x, y, style, lw=1.5, label=label)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_xlim(*_extent(list(grid.columns), list(grid.index))[:2])
    ax.set_ylim(*_extent(list(grid.columns), list(grid.index))[2:])


def _traction_comparison(study: Study, df: pd.DataFrame, metrics: Sequence[str]) -> list[str]:
    """Per friction: where the runs slid back, stalled and climbed, against the limits."""
    if "derived.motion" not in df:
        return []
    params = _base_params(study)
    rows = []
    for mu, sub in df.groupby(FRICTION):
        mu = float(mu)
        preload = sub.set_index(PRELOAD)["derived.motion"].sort_index()
        slide, climb = climb_preload_slide_mm(params, mu), climb_preload_limit_mm(params, mu)
        expected = ["slid_back" if c < slide else "stalled" if c < climb else "completed"
                    for c in preload.index]
        climbed = preload[preload == "completed"]
        slip = "-"
        if not climbed.empty:
            low = float(climbed.index.min())
            measured = sub.loc[sub[PRELOAD] == low, "derived.max_abs_slip"].iloc[0]
            theory = climb_slip(_with(params, mu, low))
            slip = f"{_fmt(measured)} / {_fmt(theory)}"
        rows.append((mu, _range(preload, "slid_back"), slide, _range(preload, "stalled"),
                     climb, _range(preload, "completed"),
                     "yes" if list(preload) == expected else "no", slip))
    intro = ("Theory (hil/sweep/theory.py): the robot slides back below preload "
             "m g / (3 k mu), climbs above m g / (3 k (mu - c_rr)) and stalls (tracks "
             f"spinning) in between; m = {params.mass_kg} kg, "
             f"k = {params.module_stiffness_n_per_mm} N/mm, c_rr = {params.rolling_resistance}.")
    table = _md_table(("wall friction", "slid back at [mm]", "slide limit [mm]",
                       "stalled at [mm]", "climb limit [mm]", "climbed at [mm]",
                       "every case as theory says", "max slip run / theory at the lowest "
                       "climbing preload"), rows)
    return ["## Boundary against the traction limit", "", intro, "", *table]


def _range(motion: pd.Series, kind: str) -> str:
    values = [float(v) for v in motion[motion == kind].index]
    if not values:
        return "-"
    return _fmt(values[0]) if len(values) == 1 else f"{_fmt(min(values))}-{_fmt(max(values))}"


def _with(params: RobotParams, friction: float, preload: float) -> RobotParams:
    return params.with_overrides({"wall_friction": repr(friction),
                                  "spring_preload_mm": repr(preload)})


# -- sensitivity ----------------------------------------------------------------------


def _sensitivity(study: Study, cases: Sequence[Case], df: pd.DataFrame,
                 metrics: Sequence[str], out: Path) -> list[str]:
    method = study.sampling.method
    lines = [f"## Sensitivity ({method}, SALib)", ""]
    by_key = df.drop_duplicates("case_key").set_index("case_key")
    matrix = sample_matrix(study)
    names = [a.name for a in study.axes]
    numeric = [m for m in metrics if m in by_key and _numeric(by_key, m)]
    if len(cases) != len(matrix):
        return [*lines, "The cases do not match the sample matrix; no indices.", ""]
    results: dict[str, dict[str, list[float]]] = {}
    for metric in numeric:
        y = np.array([by_key[metric].get(c.key, math.nan) if c.key in by_key.index
                      else math.nan for c in cases], dtype=float)
        missing = int(np.isnan(y).sum())
        if missing:
            lines += [f"### {metric}", "", f"Not computed: {missing} of {len(y)} cases have "
                      "no value (failed or not yet run); SALib needs every case.", ""]
            continue
        idx = sensitivity_indices(study, matrix, y)
        results[metric] = idx
        keys = list(idx)
        lines += [f"### {metric}", ""]
        lines += _md_table(("input", *keys),
                           [(n, *(idx[k][i] for k in keys)) for i, n in enumerate(names)])
    if results:
        first = "mu_star" if method == "morris" else "ST"
        fig, ax = _figure(len(results), 1, (8.0, 0.45 * len(names) * len(results) + 1.5))
        for k, (metric, idx) in enumerate(results.items()):
            order = np.argsort(idx[first])
            ax[k, 0].barh([names[i] for i in order], [idx[first][i] for i in order],
                          color="tab:blue", label=first)
            second = "sigma" if method == "morris" else "S1"
            ax[k, 0].barh([names[i] for i in order], [idx[second][i] for i in order],
                          color="tab:orange", alpha=0.6, height=0.4, label=second)
            ax[k, 0].set_title(metric, fontsize=9)
            ax[k, 0].legend(fontsize=8)
            ax[k, 0].grid(alpha=0.3, axis="x")
        name = _save(fig, out, "sensitivity.png")
        lines += [f"![sensitivity]({name})", ""]
    return lines

