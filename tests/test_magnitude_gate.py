"""benchmarks/magnitude_gate.py on hand-made records: which samples count as gated, and the tables' references."""

from __future__ import annotations

import os
import sys
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.magnitude_gate import GATED, gated_as_reference, gated_cell, gated_samples  # noqa: E402
from raukf_gym.filter import kernel as K  # noqa: E402
from raukf_gym.sim.faults import FaultConfig  # noqa: E402


def test_gated_samples_counts_dropped_samples_inside_magnetometer_faults_only():
    """Ten 1-s samples (rows are samples 1-10, t = 1 .. 10 s); a magnetometer fault over 3-7 s
    (samples 3-6) and a gyro fault over 1-10 s, which does not count. Rows: a gated sample has no
    innovation but a residual, a missing one neither. Samples 3 and 4 gated, 5 missing, 6 updated:
    3 samples with a measurement in the window, 2 gated; sample 8 gated outside the window is not counted
    here; an episode that stopped after 4 samples is padded (no measurement after)."""
    rec = np.zeros((10, K.N_REC))
    rec[[2, 3, 7], K.REC_INNOV] = np.nan  # samples 3, 4 and 8 gated
    rec[4, [K.REC_INNOV, K.REC_R]] = np.nan  # sample 5 missing
    faults = (
        FaultConfig(kind="mag_scale", t_start_s=3.0, duration_s=4.0, size=0.2),
        FaultConfig(kind="gyro_bias_step", t_start_s=1.0, duration_s=9.0, size=10.0),
    )
    episode = SimpleNamespace(faults=faults)
    assert gated_samples([rec], [episode], 10, 1.0) == (2, 3)
    assert gated_samples([rec, rec[:4]], [episode, episode], 10, 1.0) == (4, 5)
    assert gated_samples([rec], [SimpleNamespace(faults=faults[1:])], 10, 1.0) == (0, 0)


def test_gated_cells_and_the_gated_runs_as_references():
    assert gated_cell((3, 2, 8, 1000)) == "0.0030, 0.250 of 8"
    assert gated_cell((3, 0, 0, 1000)) == "0.0030"
    res = [{"label": "constant", "rmse": [1.0]}, {"label": "constant" + GATED, "rmse": [2.0]}, {"label": "pair" + GATED, "rmse": [3.0]}]
    assert gated_as_reference(res) == [{"label": "constant", "rmse": [2.0]}, {"label": "pair", "rmse": [3.0]}]
