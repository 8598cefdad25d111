"""Figures on small synthetic data: every variant drawn and in the legend, legends for the box plots, readable log ticks."""

from __future__ import annotations

import csv
import os
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from raukf_gym import plots  # noqa: E402

VARIANTS = ("ukf", "aukf", "rukf", "raukf", "oracle")
COLUMNS = ("pitch_deg", "roll_deg", "mag_bias_err_x_nT", "mag_bias_err_z_nT", "q_q_x")


def fake_scenario(name: str, fault_windows: list[tuple[float, float]], n: int = 1200) -> SimpleNamespace:
    """A ScenarioResult look-alike: ``t_s``, ``display`` {variant: {column: (N,)}}, ``fault_windows``, ``name``."""
    rng = np.random.default_rng(0)
    t = np.arange(1.0, n + 1.0)
    # like the real runs, some variants are nearly identical (RUKF ~ UKF): each must still be drawn
    base = {"ukf": 0.1, "aukf": 0.03, "rukf": 0.1, "raukf": 0.02, "oracle": 0.015}
    display = {}
    for v, s in base.items():
        e = s * rng.standard_normal(n) + 5.0 * np.exp(-t / 50.0)
        display[v] = {c: e * (100.0 if c.endswith("_nT") else 1.0) for c in COLUMNS}
        display[v]["q_q_x"] = np.abs(e) * 1e-8 + 1e-16
    return SimpleNamespace(name=name, scenario=None, t_s=t, display=display, fault_windows=fault_windows)


def legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes)] if leg is not None for t in leg.get_texts()]


def visible_ytick_labels(ax) -> list[str]:
    ax.figure.draw_without_rendering()
    lo, hi = ax.get_ylim()
    return [t.get_text() for t in ax.yaxis.get_ticklabels() if t.get_text() and t.get_visible() and lo <= t.get_position()[1] <= hi]


def no_tmp_left(d) -> bool:
    return not [f for f in os.listdir(d) if f.startswith(".tmp-")]


# ---------------------------------------------------------------------------------------------
# (a) benchmark series figures
# ---------------------------------------------------------------------------------------------


def test_series_figure_has_every_variant_and_the_fault():
    scen = fake_scenario("fault", [(600.0, 700.0)])
    fig = plots.make_series_figure(scen, "roll_deg", "Fig. 4", "roll error [deg]", zoom_t=(500.0, 900.0), unit="deg")
    labels = legend_texts(fig)
    for v in VARIANTS:
        assert plots.STYLE[v]["label"] in labels
    assert plots.FAULT_LABEL in labels
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    for v in VARIANTS:
        for panel in ("full", "rms", "zoom"):
            ln = lines[f"{panel}:{v}"]
            assert ln.get_visible() and np.isfinite(ln.get_ydata()).any(), (panel, v)
    # one zoom panel per variant, all on the same axes so that they compare
    zoom_axes = [ln.axes for g, ln in lines.items() if g.startswith("zoom:")]
    assert len(set(zoom_axes)) == len(VARIANTS)
    assert len({ax.get_ylim() for ax in zoom_axes}) == 1 and len({ax.get_xlim() for ax in zoom_axes}) == 1
    assert zoom_axes[0].get_xlim() == (500.0, 900.0)
    # UKF black and RAUKF red as in the paper
    assert matplotlib.colors.same_color(lines["zoom:ukf"].get_color(), "black")
    assert matplotlib.colors.same_color(lines["zoom:raukf"].get_color(), "red")
    # the fault is shaded on every panel
    assert all(any(p.get_label() == plots.FAULT_LABEL for p in ax.patches) for ax in fig.axes)


def test_series_figure_without_fault_has_no_fault_entry():
    fig = plots.make_series_figure(fake_scenario("nominal", []), "pitch_deg", "Fig. 2", "pitch error [deg]", zoom_t=(200.0, 1200.0), zoom_y=(-0.6, 0.6))
    labels = legend_texts(fig)
    assert plots.FAULT_LABEL not in labels
    assert all(plots.STYLE[v]["label"] in labels for v in VARIANTS)
    assert fig.axes[-1].get_ylim() == (-0.6, 0.6)


def test_moving_rms_ignores_non_finite_samples():
    x = np.array([3.0, 4.0, np.nan, 3.0, 4.0, np.inf])
    r = plots.moving_rms(x, 2)
    assert np.isclose(r[1], np.sqrt((9 + 16) / 2))
    assert np.isclose(r[2], 4.0)  # window (4, nan): only the finite sample counts
    assert np.isnan(plots.moving_rms(np.full(3, np.nan), 2)).all()


def test_benchmark_figures_writes_the_paper_figures(tmp_path):
    res = SimpleNamespace(display_seed=7, scenarios={"nominal": fake_scenario("nominal", []), "fault": fake_scenario("fault", [(600.0, 700.0)])})
    paths = plots.benchmark_figures(res, str(tmp_path))
    names = [os.path.basename(p) for p in paths]
    assert names == ["fig2_pitch_nominal.png", "fig3_mag_bias_z_nominal.png", "fig4_roll_fault.png", "fig5_mag_bias_x_fault.png", "fig_q_attitude_nominal.png"]
    for p in paths:
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert no_tmp_left(tmp_path)


def test_q_figure_draws_every_variant():
    fig = plots.make_q_figure(fake_scenario("nominal", []), seed=0)
    gids = {ln.get_gid() for ln in fig.axes[0].get_lines()}
    assert {f"q:{v}" for v in VARIANTS} <= gids
    assert all(plots.STYLE[v]["label"] in legend_texts(fig) for v in VARIANTS)


# ---------------------------------------------------------------------------------------------
# (b) evaluation box plots
# ---------------------------------------------------------------------------------------------


def eval_rows(with_lost: bool = True) -> list[dict]:
    rng = np.random.default_rng(1)
    rows = []
    for sc, fault in (("paper_nominal", False), ("paper_fault", True)):
        for pol, scale in (("paper", 0.07), ("learned:ppo", 0.03)):
            for seed in range(8):
                r = {
                    "scenario": sc,
                    "policy": pol,
                    "seed": seed,
                    "attitude_rmse_deg": float(scale * np.exp(0.3 * rng.standard_normal())),
                    "fault_window_max_deg": float(10 * scale * np.exp(0.3 * rng.standard_normal())) if fault else float("nan"),
                }
                if with_lost:
                    r["lost"] = pol == "paper" and sc == "paper_fault" and seed == 3
                    if r["lost"]:
                        r["attitude_rmse_deg"], r["fault_window_max_deg"] = 40.0, 120.0  # large but finite
                rows.append(r)
    return rows


def test_scenario_figure_explains_the_markers_and_counts_lost_runs():
    fig = plots.make_scenario_figure(eval_rows(), "paper_fault")
    labels = " | ".join(legend_texts(fig))
    for word in ("mean", "median", "outlier", "whiskers", "quartiles", "lost run"):
        assert word in labels, word
    assert len(fig.axes) == 2
    for ax in fig.axes:
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert ticks == ["paper (1 lost)", "learned:ppo"]
        lost = [ln for ln in ax.get_lines() if ln.get_gid() == "lost:paper"]
        assert len(lost) == 1 and lost[0].get_marker() == "x"
        assert len(visible_ytick_labels(ax)) >= 2


def test_scenario_figure_without_lost_key_and_without_fault_metric():
    fig = plots.make_scenario_figure(eval_rows(with_lost=False), "paper_nominal")
    assert len(fig.axes) == 1  # the fault-window max is NaN on a fault-free scenario: no empty panel
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["paper", "learned:ppo"]
    assert not [ln for ln in fig.axes[0].get_lines() if (ln.get_gid() or "").startswith("lost:")]
    assert any("lost run" in t for t in legend_texts(fig))


def test_scenario_figures_writes_one_file_per_scenario(tmp_path):
    paths = plots.scenario_figures(eval_rows(), str(tmp_path))
    assert sorted(os.path.basename(p) for p in paths) == ["fig_paper_fault.png", "fig_paper_nominal.png"]
    assert all(os.path.getsize(p) > 0 for p in paths)
    assert no_tmp_left(tmp_path)


# ---------------------------------------------------------------------------------------------
# (c) learning curve
# ---------------------------------------------------------------------------------------------

FIELDS = ["timesteps", "wall_s", "heldout_rmse_deg", "paper_rmse_deg", "rmse_ratio_to_paper", "selection_score", "score_group", "ep_rew_mean"]


def metrics_rows(ratios, scores=None) -> list[dict]:
    rows = []
    for i, q in enumerate(ratios):
        r = dict(timesteps=i * 100_000, wall_s=10.0 * i, heldout_rmse_deg=0.15 * q, paper_rmse_deg=0.15, rmse_ratio_to_paper=q, score_group="none", ep_rew_mean="nan")
        if scores is not None:
            r["selection_score"] = scores[i]
        rows.append(r)
    return rows


def write_csv(path, rows, fields) -> str:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return str(path)


@pytest.mark.parametrize("ratios", [np.linspace(0.8, 1.6, 9), np.linspace(0.95, 1.05, 5), np.geomspace(0.1, 3.0, 8)])
def test_learning_curve_has_readable_log_ticks(ratios):
    fig = plots.make_learning_curve_figure(metrics_rows(list(ratios), scores=list(ratios * 1.1)))
    ax = fig.axes[0]
    labels = visible_ytick_labels(ax)
    assert len(labels) >= 4, labels
    assert all("10^" not in s and "times" not in s for s in labels)  # plain numbers
    assert any(ln.get_label() == "action-0 policy" and np.allclose(ln.get_ydata(), 1.0) for ln in ax.get_lines())


def test_learning_curve_files(tmp_path):
    assert plots.learning_curve(str(tmp_path / "missing.csv"), str(tmp_path / "lc.png")) is None
    empty = write_csv(tmp_path / "empty.csv", [], FIELDS)
    assert plots.learning_curve(empty, str(tmp_path / "lc.png")) is None
    assert not os.path.exists(tmp_path / "lc.png")
    # an old metrics.csv without selection_score still plots
    old_fields = [f for f in FIELDS if f != "selection_score"]
    src = write_csv(tmp_path / "metrics.csv", metrics_rows([1.0, 0.9, 1.2]), old_fields)
    out = str(tmp_path / "sub" / "learning_curve.png")
    assert plots.learning_curve(src, out) == out
    assert os.path.getsize(out) > 0
    assert no_tmp_left(tmp_path / "sub")


def test_seed_learning_curves_draw_every_seed(tmp_path):
    runs = []
    for i, q in enumerate((0.9, 1.1, 0.7)):
        d = tmp_path / f"run__{i}"
        d.mkdir()
        fields = ["timesteps", "ratio_to_reference", "selection_score"]
        write_csv(d / "metrics.csv", [{"timesteps": k * 1000, "ratio_to_reference": q ** k, "selection_score": q ** k * 1.1} for k in range(4)], fields)
        runs.append(str(d))
    out = str(tmp_path / "curves.png")
    assert plots.seed_learning_curves(runs + [str(tmp_path / "missing")], out) == out and os.path.getsize(out) > 0
    assert plots.seed_learning_curves([str(tmp_path / "missing")], str(tmp_path / "none.png")) is None
