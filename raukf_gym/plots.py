"""Figures: the paper's Figs. 2-5 for all variants, the adapted Q, the evaluation box plots and the learning curve.

Each figure has a ``make_*`` function that builds and returns a :class:`matplotlib.figure.Figure` (for tests
and notebooks) and a thin writer that saves it atomically. The figures are built with the object API, not
pyplot, so that importing or calling this module never switches the user's matplotlib backend.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from raukf_gym.atomic import save_figure_atomic

#: variant -> line style. UKF black and RAUKF red as in the paper; the others differ in colour *and* dash
#: pattern, so that a line stays visible on an almost identical one under it and apart in greyscale too.
STYLE = {
    "ukf": dict(color="black", lw=1.0, ls="-", label="UKF"),
    "aukf": dict(color="tab:blue", lw=1.0, ls="-.", label="AUKF (Q only)"),
    "rukf": dict(color="tab:green", lw=1.2, ls="--", label="RUKF (R only)"),
    "raukf": dict(color="red", lw=1.1, ls="-", label="RAUKF"),
    "oracle": dict(color="0.45", lw=1.3, ls=":", label="UKF, analytic Q (oracle)"),
    "raukf_pf": dict(color="tab:purple", lw=1.1, ls=(0, (5, 1, 1, 1)), label="RAUKF + process-fault response"),
}
FAULT_SPAN = dict(color="orange", alpha=0.2, lw=0)
FAULT_LABEL = "fault active"
#: window of the moving RMS on the log panel: long enough to average the measurement noise, short
#: enough to show the fault response (the fault windows are a few hundred seconds)
RMS_WINDOW_S = 100.0


def _style(variant: str) -> dict[str, Any]:
    return dict(STYLE.get(variant, dict(color=None, lw=1.0, ls="-", label=variant)))


def _new_figure(figsize: tuple[float, float], **kwargs):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, **kwargs)


def save_and_close(fig, path: str, dpi: int = 110) -> str:
    """Save ``fig`` atomically (whole or absent) and release it; returns ``path``."""
    try:
        save_figure_atomic(fig, path, dpi=dpi)
    finally:
        fig.clf()  # object-API figures are not in pyplot's registry: clearing frees the artists
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            plt.close(fig)  # a caller's pyplot figure leaves pyplot's registry too; no-op for the others
    return path


def log_ticks(axis, lo: float, hi: float) -> None:
    """Plain-number labelled ticks on a log ``axis`` (e.g. ``ax.yaxis``) spanning ``lo``..``hi``.

    Matplotlib labels only the decades (and, below about one decade, a few minor ticks), which leaves a
    narrow axis such as 0.8-1.6 with one or two labels: the labelled mantissas here get finer as the span shrinks.
    """
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    decades = math.log10(hi / lo) if lo > 0 and hi > lo else 1.0
    if decades < 0.6:
        # under ~4x the log axis is almost linear: round linear steps (0.8, 1, 1.2, ...) read best
        ticks = MaxNLocator(nbins=9, steps=[1, 2, 2.5, 5, 10], min_n_ticks=4).tick_values(lo, hi)
        axis.set_major_locator(FixedLocator([v for v in ticks if v > 0]))
        # unlabelled minor ticks half-way, not the log decade's 0.9, 0.8 ... that would look like missing labels
        mid = (ticks[:-1] + ticks[1:]) / 2
        axis.set_minor_locator(FixedLocator([v for v in mid if v > 0]))
    else:
        subs = (1.0, 1.5, 2.0, 3.0, 5.0, 7.0) if decades < 1.2 else (1.0, 2.0, 5.0) if decades < 3.0 else (1.0,)
        axis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=100))
        axis.set_minor_locator(LogLocator(base=10.0, subs=np.arange(1.0, 10.0), numticks=100))
    axis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))  # 0.9, 1.2, 1e-05: not 9x10^-1
    axis.set_minor_formatter(NullFormatter())


# ---------------------------------------------------------------------------------------------
# benchmark: Figs. 2-5 and Q
# ---------------------------------------------------------------------------------------------


def moving_rms(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving RMS over ``window`` samples, ignoring non-finite samples (NaN where none is finite)."""
    x = np.asarray(x, dtype=float)
    w = max(1, int(window))
    ok = np.isfinite(x)
    with np.errstate(over="ignore"):  # a diverged run's huge errors give inf (a gap), not a warning
        sq = np.where(ok, x * x, 0.0)
    c_sq = np.concatenate([[0.0], np.cumsum(sq)])
    c_n = np.concatenate([[0], np.cumsum(ok)])
    i = np.arange(x.size)
    lo = np.clip(i - w // 2, 0, x.size)
    hi = np.clip(i - w // 2 + w, 0, x.size)
    n = c_n[hi] - c_n[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(np.maximum(c_sq[hi] - c_sq[lo], 0.0) / n)
    out[n == 0] = np.nan
    return out


def _rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _shade_faults(ax, windows: Sequence[tuple[float, float]]) -> None:
    for i, (s, e) in enumerate(windows):
        ax.axvspan(s, e, label=FAULT_LABEL if i == 0 else "_nolegend_", **FAULT_SPAN)


def make_series_figure(
    scen,
    column: str,
    title: str,
    ylabel: str,
    zoom_t: tuple[float, float] | None = None,
    zoom_y: tuple[float, float] | None = None,
    scale: float = 1.0,
    unit: str = "",
):
    """One error channel of every variant: full run, log moving RMS, and one zoom panel per variant.

    ``scen`` needs ``t_s`` (N,), ``display`` {variant: {column: (N,)}} and ``fault_windows``. The variants
    are close to each other (RUKF ~ UKF and AUKF ~ RAUKF ~ oracle in the nominal run), so overlaid raw traces
    hide some of them whatever the draw order; the log panel separates their levels and the per-variant
    zoom panels (shared axes) show each trace on its own.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    t = np.asarray(scen.t_s, dtype=float)
    variants = list(scen.display)
    data = {v: np.asarray(scen.display[v][column], dtype=float) * scale for v in variants}
    zoom_t = tuple(zoom_t) if zoom_t else (float(t[0]), float(t[-1]))
    in_zoom = (t >= zoom_t[0]) & (t <= zoom_t[1])
    zoom_rms = {v: _rms(data[v][in_zoom]) for v in variants}

    n_v = len(variants)
    fig = _new_figure((9.0, 5.6 + 1.05 * n_v), layout="constrained")
    gs = fig.add_gridspec(2 + n_v, 1, height_ratios=[1.9, 2.4] + [1.0] * n_v)
    ax_full = fig.add_subplot(gs[0])
    ax_log = fig.add_subplot(gs[1], sharex=ax_full)
    ax_v = [fig.add_subplot(gs[2])]
    ax_v += [fig.add_subplot(gs[2 + i], sharex=ax_v[0], sharey=ax_v[0]) for i in range(1, n_v)]

    # 1. full run, raw: the largest errors are drawn first so that the small ones stay on top of them
    back_to_front = sorted(variants, key=lambda v: -zoom_rms[v] if np.isfinite(zoom_rms[v]) else -np.inf)
    for z, v in enumerate(back_to_front):
        st = _style(v)
        # the dash patterns let a trace show through an almost identical one drawn under it (RUKF over UKF)
        ax_full.plot(t, data[v], color=st["color"], lw=0.9, ls=st["ls"], zorder=2 + z, label=st["label"], gid=f"full:{v}")
    _shade_faults(ax_full, scen.fault_windows)
    ax_full.set_ylabel(ylabel)
    ax_full.set_title(title)
    ax_full.tick_params(labelbottom=False)

    # 2. moving RMS on a log axis: levels a decade apart no longer sit on top of each other
    win = max(1, int(round(RMS_WINDOW_S / np.median(np.diff(t))))) if t.size > 1 else 1
    for z, v in enumerate(back_to_front):
        st = _style(v)
        ax_log.semilogy(t, moving_rms(data[v], win), color=st["color"], lw=st["lw"], ls=st["ls"], zorder=2 + z, gid=f"rms:{v}")
    pos = np.concatenate([moving_rms(data[v], win) for v in variants])
    pos = pos[np.isfinite(pos) & (pos > 0)]
    if pos.size:
        # a bottom limit from the data, not from a few near-zero samples that would squash the rest
        ax_log.set_ylim(max(np.percentile(pos, 0.5), pos.max() * 1e-6) / 1.5, pos.max() * 1.5)
    _shade_faults(ax_log, scen.fault_windows)
    if zoom_t != (float(t[0]), float(t[-1])):
        ax_log.axvspan(*zoom_t, facecolor="none", edgecolor="0.5", lw=0.8, ls="--", zorder=1)  # where the zoom panels look
    ax_log.set_ylabel(f"{RMS_WINDOW_S:g} s moving RMS" + (f" [{unit}]" if unit else ""))
    ax_log.set_xlabel("time [s]")

    # 3. zoom, one panel per variant on shared axes: every trace is visible and comparable
    for ax, v in zip(ax_v, variants):
        st = _style(v)
        ax.plot(t[in_zoom], data[v][in_zoom], color=st["color"], lw=0.9, gid=f"zoom:{v}")
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=1)
        _shade_faults(ax, scen.fault_windows)
        r = zoom_rms[v]
        txt = f"{st['label']}   RMS {r:.3g}{' ' + unit if unit else ''}" if np.isfinite(r) else f"{st['label']}   (no finite data)"
        box = dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.5)
        ax.text(0.005, 0.93, txt, transform=ax.transAxes, ha="left", va="top", fontsize=8, color=st["color"], bbox=box)
        ax.tick_params(labelsize=8)
        if ax is not ax_v[-1]:
            ax.tick_params(labelbottom=False)
    ax_v[0].set_xlim(*zoom_t)
    ax_v[0].set_title(f"zoom {zoom_t[0]:g}-{zoom_t[1]:g} s, one panel per variant (shared axes; RMS over this window)", fontsize=9)
    if zoom_y:
        ax_v[0].set_ylim(*zoom_y)
    else:
        vals = np.concatenate([data[v][in_zoom] for v in variants])
        vals = vals[np.isfinite(vals)]
        if vals.size:
            pad = 0.05 * (vals.max() - vals.min() + 1e-12)
            ax_v[0].set_ylim(vals.min() - pad, vals.max() + pad)
    ax_v[n_v // 2].set_ylabel(ylabel)
    ax_v[-1].set_xlabel("time [s]")
    for ax in (ax_full, ax_log, *ax_v):
        ax.grid(alpha=0.3, which="major")
    ax_log.grid(alpha=0.15, which="minor")

    # one legend for the figure; its handles show colour and dash pattern as on the log panel
    handles = [Line2D([], [], color=_style(v)["color"], lw=1.4, ls=_style(v)["ls"], label=_style(v)["label"]) for v in variants]
    if scen.fault_windows:
        handles.append(Patch(label=FAULT_LABEL, **FAULT_SPAN))
    fig.legend(handles=handles, loc="outside upper center", ncol=min(len(handles), 6), fontsize=8, frameon=False)
    return fig


def make_q_figure(scen, seed: int):
    """Q_q,x of every variant over the run (log axis)."""
    fig = _new_figure((9.0, 3.8), layout="constrained")
    ax = fig.add_subplot()
    t = np.asarray(scen.t_s, dtype=float)
    for z, v in enumerate(scen.display):
        st = _style(v)
        q = np.asarray(scen.display[v]["q_q_x"], dtype=float)
        # UKF and RUKF share the same constant Q: the dash pattern keeps the second visible on the first;
        # a zero Q has no place on the log axis, so it is left out rather than drawn at the bottom
        ax.semilogy(t, np.where(q > 0, q, np.nan), color=st["color"], lw=st["lw"], ls=st["ls"], zorder=2 + z, label=st["label"], gid=f"q:{v}")
    _shade_faults(ax, scen.fault_windows)
    ax.set_title(f"Q_q (x) in force, nominal (seed {seed})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Q_q,x [rad^2]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, ncol=3)  # the fault span is labelled by _shade_faults
    return fig


def benchmark_figures(res, out_dir: str) -> list[str]:
    """Write fig2-fig5 (and the Q history) of the display seed; returns the paths."""
    paths = []
    seed = res.display_seed
    jobs = []
    if "nominal" in res.scenarios:
        s = res.scenarios["nominal"]
        jobs.append(("fig2_pitch_nominal.png", s, "pitch_deg", f"Fig. 2: pitch error, nominal (seed {seed})", "pitch error [deg]", "deg", (5000, s.t_s[-1]), (-0.6, 0.6)))
        title = f"Fig. 3: z magnetometer-bias error, nominal (seed {seed})"
        jobs.append(("fig3_mag_bias_z_nominal.png", s, "mag_bias_err_z_nT", title, "b_z error [nT]", "nT", (5000, s.t_s[-1]), (-100, 100)))
    if "fault" in res.scenarios:
        s = res.scenarios["fault"]
        jobs.append(("fig4_roll_fault.png", s, "roll_deg", f"Fig. 4: roll error, fault on x magnetometer (seed {seed})", "roll error [deg]", "deg", (30000, 31500), None))
        title = f"Fig. 5: x magnetometer-bias error, fault (seed {seed})"
        jobs.append(("fig5_mag_bias_x_fault.png", s, "mag_bias_err_x_nT", title, "b_x error [nT]", "nT", (29000, 34000), None))
    for fname, s, col, title, ylabel, unit, zt, zy in jobs:
        fig = make_series_figure(s, col, title, ylabel, zoom_t=zt, zoom_y=zy, unit=unit)
        paths.append(save_and_close(fig, os.path.join(out_dir, fname), dpi=110))
    if "nominal" in res.scenarios:
        fig = make_q_figure(res.scenarios["nominal"], seed)
        paths.append(save_and_close(fig, os.path.join(out_dir, "fig_q_attitude_nominal.png"), dpi=110))
    return paths


# ---------------------------------------------------------------------------------------------
# evaluation: per-scenario box plots
# ---------------------------------------------------------------------------------------------

#: box-plot artists, set explicitly so that the legend's proxies look exactly like them
_MEAN = dict(marker="^", markerfacecolor="tab:green", markeredgecolor="tab:green", markersize=6, linestyle="none")
_MEDIAN = dict(color="tab:orange", lw=1.5)
_FLIER = dict(marker="o", markerfacecolor="none", markeredgecolor="black", markersize=5, linestyle="none")
_LOST = dict(marker="x", color="red", markersize=7, mew=1.6, linestyle="none")
SCENARIO_METRICS = (("attitude_rmse_deg", "attitude RMSE [deg]"), ("fault_window_max_deg", "fault-window max [deg]"))


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _is_lost(row: Mapping[str, Any]) -> bool:
    v = row.get("lost", False)  # older rows have no "lost" key: then no run counts as lost
    if isinstance(v, str):
        return v.strip().lower() in ("true", "1", "yes")
    return bool(v)


def make_scenario_figure(rows: Sequence[Mapping[str, Any]], scenario: str, policies: Sequence[str] | None = None):
    """Box plots of the paired-seed metrics of every policy on one scenario.

    Boxes describe the runs that were not lost; lost runs (``row["lost"]``, when present) are drawn as red
    crosses on top and counted in the tick labels, so that one diverged run neither hides nor inflates a box.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sc_rows = [r for r in rows if r["scenario"] == scenario]
    pols = list(policies) if policies is not None else list(dict.fromkeys(r["policy"] for r in rows))
    n_lost = {p: sum(_is_lost(r) for r in sc_rows if r["policy"] == p) for p in pols}
    ticks = [f"{p} ({n_lost[p]} lost)" if n_lost[p] else p for p in pols]
    # only the metrics with data get a panel (the fault-window max is NaN on fault-free scenarios)
    metrics = [(m, lab) for m, lab in SCENARIO_METRICS if any(_finite(r.get(m)) for r in sc_rows)]
    if not metrics:
        fig = _new_figure((6.0, 2.0), layout="constrained")
        fig.add_subplot().text(0.5, 0.5, "no finite metric values", ha="center", va="center")
        fig.suptitle(f"{scenario}: paired seeds")
        return fig
    fig = _new_figure((5.0 * len(metrics) + 1.0, 4.2), layout="constrained")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    any_lost = False
    for ax, (metric, label) in zip(axes, metrics):
        kept = [[float(r[metric]) for r in sc_rows if r["policy"] == p and not _is_lost(r) and _finite(r.get(metric))] for p in pols]
        lost = [[float(r[metric]) for r in sc_rows if r["policy"] == p and _is_lost(r) and _finite(r.get(metric))] for p in pols]
        ax.boxplot([d if d else [np.nan] for d in kept], showmeans=True, meanprops=_MEAN, medianprops=_MEDIAN, flierprops=_FLIER)
        for i, vals in enumerate(lost, start=1):
            if vals:
                any_lost = True
                # a small deterministic spread so that several lost runs of one policy do not coincide
                dx = np.linspace(-0.12, 0.12, len(vals)) if len(vals) > 1 else np.zeros(1)
                ax.plot(i + dx, vals, zorder=5, gid=f"lost:{pols[i - 1]}", **_LOST)
        ax.set_xticks(range(1, len(pols) + 1), ticks, rotation=25, ha="right", fontsize=8)
        ax.set_yscale("log")
        log_ticks(ax.yaxis, *ax.get_ylim())
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="major")
        ax.grid(alpha=0.12, which="minor")
    handles = [
        Patch(facecolor="white", edgecolor="black", label="box: quartiles (IQR)"),
        Line2D([], [], label="median", **_MEDIAN),
        Line2D([], [], label="mean", **_MEAN),
        Line2D([], [], color="black", lw=1.0, label="whiskers: furthest run within 1.5 IQR of the box"),
        Line2D([], [], label="outlier (beyond whiskers)", **_FLIER),
        Line2D([], [], label="lost run (not in box)" if any_lost else "lost run (none here)", **_LOST),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"{scenario}: paired seeds")
    return fig


def scenario_figures(rows: list[dict], out_dir: str) -> list[str]:
    """Write ``fig_<scenario>.png`` (box plots of every policy) for each scenario in ``rows``; returns the paths."""
    paths = []
    pols = list(dict.fromkeys(r["policy"] for r in rows))
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        paths.append(save_and_close(make_scenario_figure(rows, sc, pols), os.path.join(out_dir, f"fig_{sc}.png"), dpi=100))
    return paths


# ---------------------------------------------------------------------------------------------
# training: learning curve
# ---------------------------------------------------------------------------------------------


def _float(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _ratio_column(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """The validation ratio to the action-0 policy (``rmse_ratio_to_paper`` in runs before issue 11)."""
    key = "ratio_to_reference" if rows and "ratio_to_reference" in rows[0] else "rmse_ratio_to_paper"
    return np.array([_float(r.get(key)) for r in rows])


def make_learning_curve_figure(rows: Sequence[Mapping[str, Any]]):
    """Validation RMSE ratio (and the selection score) to the action-0 policy against env steps, on a log axis."""
    fig = _new_figure((7.0, 3.8), layout="constrained")
    ax = fig.add_subplot()
    x = np.array([_float(r.get("timesteps")) for r in rows])
    ratio = _ratio_column(rows)
    ax.plot(x, ratio, "r.-", label="learned / action 0 (validation RMSE)")
    series = [ratio]
    if rows and "selection_score" in rows[0]:  # absent in older metrics.csv files
        score = np.array([_float(r.get("selection_score")) for r in rows])
        ax.plot(x, score, "b.--", lw=0.8, label="selection score (worst of the suite and each scenario)")
        series.append(score)
    _finish_ratio_axes(fig, ax, series)
    return fig


def _finish_ratio_axes(fig, ax, series) -> None:
    ax.set_yscale("log")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="action-0 policy")
    vals = np.concatenate(series + [np.array([1.0])])
    vals = vals[np.isfinite(vals) & (vals > 0)]
    lo, hi = float(vals.min()), float(vals.max())
    ax.set_ylim(lo / 1.05, hi * 1.05)
    log_ticks(ax.yaxis, lo / 1.05, hi * 1.05)
    ax.set_xlabel("env steps")
    ax.set_ylabel("RMSE ratio to the action-0 policy")
    ax.grid(alpha=0.3, which="major")
    ax.grid(alpha=0.12, which="minor")
    longest = max(len(label) for label in ax.get_legend_handles_labels()[1])
    ncol = 3 if longest <= 32 else 2  # three columns of longer labels are wider than the figure
    fig.legend(loc="outside upper center", ncol=ncol, fontsize=8, frameon=False)  # above the axes: the curves fill the whole panel


def seed_learning_curves(run_dirs: Sequence[str], png_path: str) -> str | None:
    """Every training seed's validation curve in one figure: suite ratio (solid) and selection
    score (dotted) to the action-0 policy, from ``selection.csv`` (``raukf-gym select``: every
    checkpoint on more validation seeds) where the run has one, else from ``metrics.csv``; a star
    marks the run's best model (``best.json``)."""
    curves = []
    for d in run_dirs:
        for name in ("selection.csv", "metrics.csv"):
            p = os.path.join(d, name)
            if os.path.exists(p):
                with open(p, newline="") as fh:
                    rows = [r for r in csv.DictReader(fh) if r.get("candidate", "step_").startswith(("step_", "final"))]
                if rows:
                    rows.sort(key=lambda r: _float(r.get("timesteps")))
                    best = None
                    bp = os.path.join(d, "best.json")
                    if os.path.exists(bp):
                        with open(bp) as fh:
                            best = json.load(fh)
                    curves.append((os.path.basename(os.path.normpath(d)), name, rows, best))
                    break
    if not curves:
        return None
    fig = _new_figure((7.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    series = []
    for i, (name, source, rows, best) in enumerate(curves):
        x = np.array([_float(r.get("timesteps")) for r in rows])
        ratio = _ratio_column(rows)
        score = np.array([_float(r.get("selection_score")) for r in rows])
        c = f"C{i % 10}"
        ax.plot(x, ratio, ".-", color=c, label=f"{name}: suite ({source})")
        ax.plot(x, score, ":", color=c, lw=0.9, label=f"{name}: selection score")
        if best is not None and best.get("ratio_to_reference") is not None:
            ax.plot([_float(best.get("timesteps"))], [_float(best.get("ratio_to_reference"))], "*", color=c, ms=11, mec="k", mew=0.5)
        series += [ratio, score]
    _finish_ratio_axes(fig, ax, series)
    ax.set_title("validation suite, ratio to the action-0 policy (star: best model)", fontsize=9)
    return save_and_close(fig, png_path, dpi=100)


def learning_curve(metrics_csv_path: str, png_path: str) -> str | None:
    """Plot ``metrics.csv`` of a training run to ``png_path``; returns the path, or None without data."""
    if not os.path.exists(metrics_csv_path):
        return None
    with open(metrics_csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    return save_and_close(make_learning_curve_figure(rows), png_path, dpi=100)
