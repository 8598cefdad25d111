"""Figures: the paper's Figs. 2-5 for all variants, and the adapted Q."""

from __future__ import annotations

import os

import numpy as np

from raukf_gym.atomic import save_figure_atomic

STYLE = {
    "ukf": dict(color="black", lw=1.0, label="UKF", zorder=3),
    "aukf": dict(color="tab:blue", lw=0.8, label="AUKF (Q only)"),
    "rukf": dict(color="tab:green", lw=0.8, label="RUKF (R only)"),
    "raukf": dict(color="red", lw=1.0, label="RAUKF", zorder=4),
    "oracle": dict(color="0.55", lw=0.8, ls="--", label="UKF, analytic Q (oracle)"),
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _series_figure(scen, column, title, ylabel, zoom_t=None, zoom_y=None, scale=1.0):
    plt = _plt()
    n_ax = 2 if (zoom_t or zoom_y) else 1
    fig, axes = plt.subplots(n_ax, 1, figsize=(9, 3.2 * n_ax), squeeze=False)
    t = scen.t_s
    for ax_i, ax in enumerate(axes[:, 0]):
        for v, d in scen.display.items():
            ax.plot(t, d[column] * scale, **STYLE[v])
        if ax_i == 1:
            if zoom_t:
                ax.set_xlim(*zoom_t)
            if zoom_y:
                ax.set_ylim(*zoom_y)
            ax.set_title("zoom", fontsize=9)
        for s, e in scen.fault_windows:
            ax.axvspan(s, e, color="orange", alpha=0.2, lw=0)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8, ncol=3)
    fig.tight_layout()
    return fig


def benchmark_figures(res, out_dir: str) -> list[str]:
    """Write fig2-fig5 (and the Q history) of the display seed; returns the paths."""
    plt = _plt()
    paths = []
    seed = res.display_seed
    jobs = []
    if "nominal" in res.scenarios:
        s = res.scenarios["nominal"]
        jobs.append(("fig2_pitch_nominal.png", s, "pitch_deg", f"Fig. 2: pitch error, nominal (seed {seed})", "pitch error [deg]", (5000, s.t_s[-1]), (-0.6, 0.6)))
        title = f"Fig. 3: z magnetometer-bias error, nominal (seed {seed})"
        jobs.append(("fig3_mag_bias_z_nominal.png", s, "mag_bias_err_z_nT", title, "b_z error [nT]", (5000, s.t_s[-1]), (-100, 100)))
    if "fault" in res.scenarios:
        s = res.scenarios["fault"]
        jobs.append(("fig4_roll_fault.png", s, "roll_deg", f"Fig. 4: roll error, fault on x magnetometer (seed {seed})", "roll error [deg]", (30000, 31500), None))
        title = f"Fig. 5: x magnetometer-bias error, fault (seed {seed})"
        jobs.append(("fig5_mag_bias_x_fault.png", s, "mag_bias_err_x_nT", title, "b_x error [nT]", (29000, 34000), None))
    for fname, s, col, title, ylabel, zt, zy in jobs:
        fig = _series_figure(s, col, title, ylabel, zoom_t=zt, zoom_y=zy)
        if zt and zy is None:
            # y range of the zoom from the data inside the zoomed time range
            ax = fig.axes[1]
            m = (s.t_s >= zt[0]) & (s.t_s <= zt[1])
            vals = np.concatenate([d[col][m] for d in s.display.values()])
            vals = vals[np.isfinite(vals)]
            if vals.size:
                pad = 0.05 * (vals.max() - vals.min() + 1e-12)
                ax.set_ylim(vals.min() - pad, vals.max() + pad)
        p = os.path.join(out_dir, fname)
        save_figure_atomic(fig, p, dpi=110)
        plt.close(fig)
        paths.append(p)
    if "nominal" in res.scenarios:
        s = res.scenarios["nominal"]
        fig, ax = plt.subplots(figsize=(9, 3.4))
        for v, d in s.display.items():
            ax.semilogy(s.t_s, d["q_q_x"], **STYLE[v])
        ax.set_title(f"Q_q (x) in force, nominal (seed {seed})")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("Q_q,x [rad^2]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, ncol=3)
        fig.tight_layout()
        p = os.path.join(out_dir, "fig_q_attitude_nominal.png")
        save_figure_atomic(fig, p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
