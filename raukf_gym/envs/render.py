"""rgb_array frames of an episode's error history (single env)."""

from __future__ import annotations

import numpy as np


def error_history_frame(history: np.ndarray, cfg, width_in: float = 6.4, height_in: float = 4.0, dpi: int = 80) -> np.ndarray:
    """``(H, W, 3)`` uint8 frame: interval RMS error of the agent and the paper policy, and the
    parameters in force, against time. ``history`` rows: (t_s, rmse, ref_rmse, gamma, threshold)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    if len(history):
        h = np.asarray(history, dtype=float)
        ax1.semilogy(h[:, 0], np.maximum(h[:, 1], 1e-6), "r-", label="agent")
        ax1.semilogy(h[:, 0], np.maximum(h[:, 2], 1e-6), "k--", lw=0.8, label="paper policy")
        ax2.semilogy(h[:, 0], h[:, 3], "b-", label="gamma")
        ax2b = ax2.twinx()
        ax2b.semilogy(h[:, 0], h[:, 4], "g-", label="threshold")
        ax2b.set_ylabel("chi2 threshold", color="g")
        ax1.legend(fontsize=7, loc="upper right")
    ax1.set_ylabel("RMS error [deg]")
    ax1.grid(alpha=0.3)
    ax2.set_ylabel("gamma", color="b")
    ax2.set_xlabel("time [s]")
    ax2.set_xlim(0, cfg.episode_duration_s)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
