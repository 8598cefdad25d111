"""Gradient-boosted decision trees as plain data: fitted with scikit-learn, saved as JSON, evaluated in numpy.

A classifier that a policy consults every decision should load without unpickling code and run
without the library that fitted it. :func:`fit_classifier` fits scikit-learn's
``HistGradientBoostingClassifier`` (imported only there) and returns a :class:`BoostedTrees`:
the baseline log-odds and, per tree, its nodes (feature, threshold, children, leaf value).
:meth:`BoostedTrees.probability` walks the trees in numpy, a sample going left where its feature
is at most the node's threshold, as scikit-learn does for features without missing values, and
:meth:`BoostedTrees.to_json` / :meth:`BoostedTrees.from_json` write and read the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raukf_gym.validation import ConfigError

FORMAT = "raukf_gym.trees/1"


@dataclass(frozen=True)
class Tree:
    """One regression tree: per node the feature index, the threshold (go left when <=), the left
    and right child and, at a leaf (``is_leaf``), the value added to the log-odds."""

    feature: np.ndarray  # (nodes,) int
    threshold: np.ndarray  # (nodes,) float
    left: np.ndarray  # (nodes,) int
    right: np.ndarray  # (nodes,) int
    is_leaf: np.ndarray  # (nodes,) bool
    value: np.ndarray  # (nodes,) float

    def raw(self, x: np.ndarray) -> np.ndarray:
        """The leaf value of each row of ``x`` (n, features)."""
        node = np.zeros(x.shape[0], dtype=np.int64)
        rows = np.arange(x.shape[0])
        for _ in range(len(self.feature)):  # a path is never longer than the tree
            leaf = self.is_leaf[node]
            if leaf.all():
                break
            go_left = x[rows, self.feature[node]] <= self.threshold[node]
            node = np.where(leaf, node, np.where(go_left, self.left[node], self.right[node]))
        return self.value[node]


@dataclass(frozen=True)
class BoostedTrees:
    """A binary classifier: probability = sigmoid(baseline + sum of the trees' leaf values)."""

    baseline: float
    trees: tuple[Tree, ...]
    n_features: int

    def probability(self, x: np.ndarray) -> np.ndarray:
        """P(class 1) for each row of ``x`` (n, n_features)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        if x.shape[1] != self.n_features:
            raise ValueError(f"the trees take {self.n_features} features, got {x.shape[1]}")
        s = np.full(x.shape[0], self.baseline)
        for t in self.trees:
            s += t.raw(x)
        return 1.0 / (1.0 + np.exp(-s))

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "baseline": float(self.baseline),
            "n_features": int(self.n_features),
            "trees": [
                {"feature": t.feature.tolist(), "threshold": t.threshold.tolist(), "left": t.left.tolist(), "right": t.right.tolist(),
                 "is_leaf": t.is_leaf.tolist(), "value": t.value.tolist()}  # fmt: skip
                for t in self.trees
            ],
        }

    @classmethod
    def from_json(cls, data: dict, where: str = "trees") -> BoostedTrees:
        """The classifier :meth:`to_json` wrote; a file of another shape is a one-line ConfigError."""
        try:
            if data.get("format") != FORMAT:
                raise ConfigError(f"{where}: format {data.get('format')!r}, expected {FORMAT!r}")
            n = int(data["n_features"])
            trees = []
            for t in data["trees"]:
                tree = Tree(
                    np.asarray(t["feature"], dtype=np.int64), np.asarray(t["threshold"], dtype=np.float64), np.asarray(t["left"], dtype=np.int64),
                    np.asarray(t["right"], dtype=np.int64), np.asarray(t["is_leaf"], dtype=bool), np.asarray(t["value"], dtype=np.float64),
                )  # fmt: skip
                m = len(tree.feature)
                if not m or any(len(a) != m for a in (tree.threshold, tree.left, tree.right, tree.is_leaf, tree.value)):
                    raise ConfigError(f"{where}: a tree whose node arrays differ in length")
                idx = np.nonzero(~tree.is_leaf)[0]
                children = np.concatenate([tree.left[idx], tree.right[idx]])
                # children after their parent: every path ends at a leaf
                if np.any(tree.feature[idx] < 0) or np.any(tree.feature[idx] >= n) or np.any(children <= np.tile(idx, 2)) or np.any(children >= m):
                    raise ConfigError(f"{where}: a node points outside its tree or its {n} features")
                trees.append(tree)
            return cls(float(data["baseline"]), tuple(trees), n)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"{where}: not a boosted-trees file ({type(exc).__name__}: {exc})") from None


def fit_classifier(x: np.ndarray, y: np.ndarray, weight: np.ndarray, seed: int, max_depth: int = 2, n_trees: int = 100,
                   learning_rate: float = 0.05, min_samples_leaf: int = 20) -> BoostedTrees:  # fmt: skip
    """scikit-learn's HistGradientBoostingClassifier on (x, y) with sample weights, as a :class:`BoostedTrees`
    (no early stopping: every one of ``n_trees`` trees is kept)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    y = np.asarray(y, dtype=int)
    if set(np.unique(y)) != {0, 1}:
        raise ValueError("fit_classifier needs examples of both classes")
    model = HistGradientBoostingClassifier(
        max_depth=max_depth, max_iter=n_trees, learning_rate=learning_rate, min_samples_leaf=min_samples_leaf, early_stopping=False, random_state=seed
    )
    model.fit(x, y, sample_weight=weight)
    trees = []
    for (predictor,) in model._predictors:  # one tree per iteration for a binary classifier
        nd = predictor.nodes
        trees.append(Tree(nd["feature_idx"].astype(np.int64), nd["num_threshold"].astype(np.float64), nd["left"].astype(np.int64),
                          nd["right"].astype(np.int64), nd["is_leaf"].astype(bool), nd["value"].astype(np.float64)))  # fmt: skip
    return BoostedTrees(float(np.ravel(model._baseline_prediction)[0]), tuple(trees), int(x.shape[1]))
