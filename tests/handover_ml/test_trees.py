"""The exported tree ensemble predicts what scikit-learn predicts."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier

from handover_core.errors import ArtifactError
from handover_ml.trees import TreeEnsemble


def test_export_equals_sklearn() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3000, 5))
    y = (x[:, 0] + 0.5 * x[:, 1] ** 2 + 0.3 * rng.normal(size=3000) > 0.5).astype(int)
    x[::17, 2] = np.nan  # missing values follow missing_go_to_left
    clf = HistGradientBoostingClassifier(max_iter=40, random_state=0).fit(x, y)
    ens = TreeEnsemble.from_sklearn(clf)
    back = TreeEnsemble.from_arrays(ens.to_arrays(), ens.baseline, ens.n_features)
    np.testing.assert_allclose(back.probability(x), clf.predict_proba(x)[:, 1], atol=1e-12)


def test_arrays_pointing_outside_are_rejected() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, 2))
    clf = HistGradientBoostingClassifier(max_iter=3).fit(x, (x[:, 0] > 0).astype(int))
    arrays = TreeEnsemble.from_sklearn(clf).to_arrays()
    arrays["left"] = arrays["left"] + 10_000
    with pytest.raises(ArtifactError, match="outside"):
        TreeEnsemble.from_arrays(arrays, 0.0, 2)
