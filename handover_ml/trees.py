"""Gradient-boosted trees as plain arrays: safe to store, evaluated with numpy.

A fitted scikit-learn `HistGradientBoostingClassifier` (binary, numeric features) is
exported to flat node arrays that fit into a safetensors file; `TreeEnsemble` evaluates
them without unpickling anything. The traversal follows scikit-learn's predictor: go
left when x[feature] <= threshold, a missing value goes where `missing_go_to_left` says;
P(open) = sigmoid(baseline + Σ leaf values).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handover_core.errors import ArtifactError, ConfigError

TREE_KEYS = ("feature", "threshold", "left", "right", "is_leaf", "value", "missing_left", "roots")


@dataclass(frozen=True)
class TreeEnsemble:
    feature: np.ndarray  # int64 per node
    threshold: np.ndarray  # float64 per node
    left: np.ndarray  # int64 global node index
    right: np.ndarray
    is_leaf: np.ndarray  # bool
    value: np.ndarray  # float64 leaf value
    missing_left: np.ndarray  # bool
    roots: np.ndarray  # int64 root node of each tree
    baseline: float
    n_features: int

    @classmethod
    def from_sklearn(cls, clf: object) -> TreeEnsemble:
        predictors = clf._predictors  # type: ignore[attr-defined]
        if getattr(clf, "n_trees_per_iteration_", 1) != 1:
            raise ConfigError("only binary classifiers can be exported")
        parts, roots, offset = [], [], 0
        for (pred,) in predictors:
            nodes = pred.nodes
            if np.any(nodes["is_categorical"]):
                raise ConfigError("categorical splits are not supported")
            parts.append((nodes, offset))
            roots.append(offset)
            offset += len(nodes)
        cat = np.concatenate([p for p, _ in parts])
        shift = np.concatenate([np.full(len(p), o, dtype=np.int64) for p, o in parts])
        leaf = cat["is_leaf"].astype(bool)
        return cls(
            feature=cat["feature_idx"].astype(np.int64),
            threshold=cat["num_threshold"].astype(np.float64),
            left=np.where(leaf, 0, cat["left"].astype(np.int64) + shift),
            right=np.where(leaf, 0, cat["right"].astype(np.int64) + shift),
            is_leaf=leaf,
            value=cat["value"].astype(np.float64),
            missing_left=cat["missing_go_to_left"].astype(bool),
            roots=np.asarray(roots, dtype=np.int64),
            baseline=float(np.ravel(clf._baseline_prediction)[0]),  # type: ignore[attr-defined]
            n_features=int(clf.n_features_in_),  # type: ignore[attr-defined]
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "feature": self.feature,
            "threshold": self.threshold,
            "left": self.left,
            "right": self.right,
            "is_leaf": self.is_leaf.astype(np.uint8),
            "value": self.value,
            "missing_left": self.missing_left.astype(np.uint8),
            "roots": self.roots,
        }

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], baseline: float, n_features: int
    ) -> TreeEnsemble:
        missing = [k for k in TREE_KEYS if k not in arrays]
        if missing:
            raise ArtifactError(f"tree arrays missing: {', '.join(missing)}")
        n = len(arrays["feature"])
        if any(len(arrays[k]) != n for k in TREE_KEYS if k != "roots"):
            raise ArtifactError("tree arrays of different lengths")
        ens = cls(
            feature=arrays["feature"].astype(np.int64),
            threshold=arrays["threshold"].astype(np.float64),
            left=arrays["left"].astype(np.int64),
            right=arrays["right"].astype(np.int64),
            is_leaf=arrays["is_leaf"].astype(bool),
            value=arrays["value"].astype(np.float64),
            missing_left=arrays["missing_left"].astype(bool),
            roots=arrays["roots"].astype(np.int64),
            baseline=float(baseline),
            n_features=int(n_features),
        )
        inner = ~ens.is_leaf
        bad = (
            np.any((ens.left[inner] < 0) | (ens.left[inner] >= n))
            or np.any((ens.right[inner] < 0) | (ens.right[inner] >= n))
            or np.any((ens.feature[inner] < 0) | (ens.feature[inner] >= n_features))
            or np.any((ens.roots < 0) | (ens.roots >= n))
        )
        if bad:
            raise ArtifactError("tree arrays index outside the ensemble")
        return ens

    def raw(self, x: np.ndarray) -> np.ndarray:
        """(B, F) features → (B,) raw scores (log-odds of "open")."""
        node = np.broadcast_to(self.roots, (x.shape[0], len(self.roots))).copy()
        rows = np.arange(x.shape[0])[:, None]
        for _ in range(len(self.feature)):  # bounded: a tree is never deeper than its nodes
            active = ~self.is_leaf[node]
            if not active.any():
                break
            v = x[rows, self.feature[node]]
            go_left = np.where(np.isnan(v), self.missing_left[node], v <= self.threshold[node])
            nxt = np.where(go_left, self.left[node], self.right[node])
            node = np.where(active, nxt, node)
        return self.baseline + self.value[node].sum(axis=1)

    def probability(self, x: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.raw(x)))
