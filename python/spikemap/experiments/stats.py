"""Statistics of the report: confidence intervals and two-sample tests.

The unit of replication is a run (one configuration and seed): each run
contributes its mean reward, so the samples of a comparison are runs, not
episodes of one run (episodes of one policy are not independent draws of
the method).

Example:
    >>> from spikemap.experiments.stats import compare, mean_ci
    >>> m, lo, hi = mean_ci([1.0, 2.0, 3.0])
    >>> round(m, 3), round(lo, 3), round(hi, 3)
    (2.0, -0.484, 4.484)
    >>> r = compare([10.0, 11.0, 12.0, 13.0], [5.0, 6.0, 5.5, 6.5], n_resamples=999)
    >>> round(r["relative_difference"], 3), r["p_value"] < 0.1
    (1.0, True)
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

#: Confidence level of every interval in the report.
CONFIDENCE = 0.95


def mean_ci(x: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval of the mean; the interval is
    NaN for fewer than two values."""
    from scipy import stats

    a = np.asarray(x, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(a.mean())
    if a.size < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + confidence / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return mean, mean - half, mean + half


def _relative_difference(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    mb = np.mean(b, axis=axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.mean(a, axis=axis) - mb) / np.abs(mb)


def _mean_difference(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


def compare(
    a: Sequence[float],
    b: Sequence[float],
    n_resamples: int = 9999,
    seed: int = 0,
    confidence: float = CONFIDENCE,
    paired: bool = False,
) -> dict[str, Any]:
    """Method A against method B from per-run values.

    Returns ``n_a``, ``n_b``, ``mean_a``, ``mean_b``,
    ``relative_difference`` = ``(mean_a - mean_b) / |mean_b|``, its
    bootstrap confidence interval (``rel_ci_low``, ``rel_ci_high``;
    ``scipy.stats.bootstrap``, percentile method) and the two-sided p-value
    of a permutation test of the difference in means
    (``scipy.stats.permutation_test``). Independent samples by default;
    ``paired=True`` when ``a[i]`` and ``b[i]`` are one run measured two
    ways (the same policy observing two mappers): pairs are resampled
    together and the test swaps values within pairs (``a`` and ``b`` of
    one length; a pair with a non-finite value is dropped). Values that
    need two runs per method are NaN with fewer.

    Example:
        >>> r = compare([10.0, 12.0, 9.0, 11.0], [9.5, 11.0, 8.0, 10.5], paired=True)
        >>> r["n_a"], round(r["relative_difference"], 3)
        (4, 0.077)
    """
    from scipy import stats

    x = np.asarray(a, float)
    y = np.asarray(b, float)
    if paired:
        if x.shape != y.shape:
            raise ValueError(f"paired samples differ in length: {x.size} and {y.size}")
        keep = np.isfinite(x) & np.isfinite(y)
        x, y = x[keep], y[keep]
    else:
        x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    out: dict[str, Any] = {
        "n_a": int(x.size), "n_b": int(y.size),
        "mean_a": float(x.mean()) if x.size else math.nan,
        "mean_b": float(y.mean()) if y.size else math.nan,
        "relative_difference": math.nan, "rel_ci_low": math.nan, "rel_ci_high": math.nan,
        "p_value": math.nan,
    }
    if x.size and y.size and out["mean_b"] != 0:
        out["relative_difference"] = float(_relative_difference(x, y))
    if x.size < 2 or y.size < 2:
        return out
    rng = np.random.default_rng(seed)
    boot = stats.bootstrap((x, y), _relative_difference, vectorized=True, paired=paired,
                           confidence_level=confidence, n_resamples=n_resamples,
                           method="percentile", random_state=rng)
    out["rel_ci_low"] = float(boot.confidence_interval.low)
    out["rel_ci_high"] = float(boot.confidence_interval.high)
    perm = stats.permutation_test((x, y), _mean_difference, vectorized=True,
                                  permutation_type="samples" if paired else "independent",
                                  alternative="two-sided", n_resamples=n_resamples,
                                  random_state=rng)
    out["p_value"] = float(perm.pvalue)
    return out
