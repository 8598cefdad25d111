"""raukf_gym.trees: the numpy walk of boosted trees against scikit-learn and by hand; the JSON file and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raukf_gym.trees import BoostedTrees, Tree, fit_classifier
from raukf_gym.validation import ConfigError


def _stump() -> BoostedTrees:
    # feature 1 <= 0.5: -1, else +2; baseline 0.5
    tree = Tree(np.array([1, 0, 0]), np.array([0.5, 0.0, 0.0]), np.array([1, 0, 0]), np.array([2, 0, 0]), np.array([False, True, True]), np.array([0.0, -1.0, 2.0]))
    return BoostedTrees(0.5, (tree,), 2)


def test_stump_by_hand():
    p = _stump().probability(np.array([[9.0, 0.5], [-9.0, 0.51]]))
    assert p == pytest.approx([1 / (1 + np.exp(0.5)), 1 / (1 + np.exp(-2.5))], abs=1e-15)  # 0.5 goes left (<=)
    with pytest.raises(ValueError, match="take 2 features"):
        _stump().probability(np.zeros((1, 3)))


def test_fitted_trees_match_scikit_learn_and_survive_json():
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 4))
    y = (x[:, 0] + x[:, 1] * x[:, 2] + 0.3 * rng.normal(size=600) > 0).astype(int)
    w = rng.uniform(0.1, 2.0, 600)
    trees = fit_classifier(x, y, w, seed=3, n_trees=40)
    ref = HistGradientBoostingClassifier(max_depth=2, max_iter=40, learning_rate=0.05, min_samples_leaf=20, early_stopping=False, random_state=3)
    ref.fit(x, y, sample_weight=w)
    xt = rng.normal(size=(300, 4))
    assert np.abs(trees.probability(xt) - ref.predict_proba(xt)[:, 1]).max() < 1e-12
    again = BoostedTrees.from_json(json.loads(json.dumps(trees.to_json())))
    assert np.array_equal(again.probability(xt), trees.probability(xt)) and len(again.trees) == 40
    with pytest.raises(ValueError, match="both classes"):
        fit_classifier(x, np.ones(600), w, seed=0)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda d: d.update(format="other"), "format 'other'"),
        (lambda d: d["trees"][0].update(left=[0, 0, 0]), "points outside"),  # a child before its parent: a loop
        (lambda d: d["trees"][0].update(feature=[5, 0, 0]), "points outside"),
        (lambda d: d["trees"][0].update(value=[0.0]), "differ in length"),
        (lambda d: d.pop("baseline"), "not a boosted-trees file"),
    ],
)
def test_a_broken_file_is_one_line(change, words):
    data = _stump().to_json()
    change(data)
    with pytest.raises(ConfigError, match=words) as exc:
        BoostedTrees.from_json(data, "veto.json")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("veto.json")
