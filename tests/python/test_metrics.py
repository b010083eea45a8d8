"""The Rust metrics (spikemap::metrics) agree with scikit-learn and numpy
on random data, ties included."""

import numpy as np
import pytest

import spikemap

sklearn_metrics = pytest.importorskip("sklearn.metrics")


@pytest.mark.parametrize("seed", range(20))
def test_roc_auc_matches_scikit_learn(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 400))
    labels = rng.integers(0, 2, n)
    labels[:2] = (0, 1)  # both classes present
    # Continuous scores on even seeds, heavily tied ones on odd seeds.
    scores = rng.normal(size=n) + labels if seed % 2 == 0 else rng.integers(0, 4, n).astype(float)
    expected = sklearn_metrics.roc_auc_score(labels, scores)
    assert spikemap.roc_auc(scores, labels) == pytest.approx(expected, abs=1e-12)


def test_roc_auc_of_one_class_is_none_where_scikit_learn_has_no_value():
    with pytest.warns(Warning):  # scikit-learn: undefined (nan, or an error in old versions)
        try:
            assert np.isnan(sklearn_metrics.roc_auc_score([1, 1, 1], [0.1, 0.2, 0.3]))
        except ValueError:
            import warnings

            warnings.warn("undefined")
    assert spikemap.roc_auc([0.1, 0.2, 0.3], [1, 1, 1]) is None


@pytest.mark.parametrize("seed", range(20))
def test_pearson_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 1000))
    a = rng.normal(size=n) * 10.0 ** rng.integers(-3, 4)
    b = 0.3 * a + rng.normal(size=n) if seed % 3 else rng.integers(0, 3, n).astype(float)
    if np.ptp(b) == 0:
        b[0] += 1.0
    expected = np.corrcoef(a, b)[0, 1]
    assert spikemap.pearson(a, b) == pytest.approx(expected, abs=1e-12)


def test_pearson_of_a_constant_is_none_and_lengths_must_match():
    assert spikemap.pearson([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]) is None
    with pytest.raises(spikemap.ShapeError):
        spikemap.pearson([1.0, 2.0], [1.0, 2.0, 3.0])


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_scores_and_values_are_refused(bad):
    # A NaN has no rank: the AUC would depend on where the sort puts it.
    with pytest.raises(spikemap.NonFiniteError, match="scores"):
        spikemap.roc_auc([bad, 0.5, 0.2], [0, 1, 1])
    with pytest.raises(spikemap.NonFiniteError, match="`b`"):
        spikemap.pearson([1.0, 2.0, 3.0], [1.0, bad, 2.0])


def test_pearson_is_none_only_for_constant_input_and_stays_in_range():
    # Naive sums read a constant input as r = 0, tiny or huge values as
    # inf / NaN / None, exact lines as 1.0000000000000004.
    assert spikemap.pearson([0.1, 0.1, 0.1], [1, 2, 3]) is None
    for scale in (1e-200, 1e-160, 1.0, 1e160):
        r = spikemap.pearson(np.array([1, 2, 3]) * scale, [1, 2, 3])
        assert abs(r - 1.0) < 1e-15, (scale, r)
    assert abs(spikemap.pearson([1e160, -1e160], [1e160, -1e160]) - 1.0) < 1e-15
    worst = max(spikemap.pearson(np.arange(n) * 0.1 + 0.3, np.arange(n) * 0.7 + 0.1) for n in range(2, 200))
    assert 1.0 - 1e-14 < worst <= 1.0
