"""Percentile bootstrap confidence intervals, optionally clustered.

Episodes (or graph nodes) of one scene are not independent: with ``clusters`` (e.g. scene ids)
whole clusters are resampled with replacement and the statistic is computed on the pooled
items of the drawn clusters, which widens the interval when clusters are internally correlated.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

Statistic = Callable[[np.ndarray], float]


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    clusters: Sequence[object] | np.ndarray | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
    statistic: Statistic = np.mean,
) -> tuple[float, float, float]:
    """``(estimate, low, high)``: the statistic on ``values`` and its percentile bootstrap CI.

    ``clusters`` (same length as ``values``) switches to a cluster bootstrap: clusters are drawn
    with replacement, all their items pooled. Deterministic from ``seed``. One item (or one
    cluster) or all-equal values give a zero-width interval; the interval always contains the
    estimate. Raises ``ValueError`` on an empty
    sample, non-finite values, a length mismatch or a level outside (0, 1).
    """
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("bootstrap_ci: empty sample")
    if not np.all(np.isfinite(x)):
        raise ValueError("bootstrap_ci: values must be finite (filter inf/NaN first)")
    if not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_ci: level must be in (0, 1), got {level}")
    if n_boot < 1:
        raise ValueError(f"bootstrap_ci: n_boot must be >= 1, got {n_boot}")
    estimate = float(statistic(x))
    rng = np.random.default_rng(seed)
    if clusters is None:
        if x.size == 1 or np.all(x == x[0]):
            return estimate, estimate, estimate
        idx = rng.integers(0, x.size, size=(n_boot, x.size))
        if statistic is np.mean:
            stats = x[idx].mean(axis=1)
        else:
            stats = np.array([statistic(x[row]) for row in idx], dtype=np.float64)
    else:
        labels = np.asarray(clusters, dtype=object).reshape(-1)
        if labels.size != x.size:
            raise ValueError(
                f"bootstrap_ci: {labels.size} cluster labels for {x.size} values"
            )
        _, inverse = np.unique(labels.astype(str), return_inverse=True)
        groups = [x[inverse == g] for g in range(int(inverse.max()) + 1)]
        if len(groups) == 1 or np.all(x == x[0]):
            return estimate, estimate, estimate
        draws = rng.integers(0, len(groups), size=(n_boot, len(groups)))
        stats = np.array(
            [statistic(np.concatenate([groups[g] for g in row])) for row in draws],
            dtype=np.float64,
        )
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(stats, [alpha, 1.0 - alpha])
    return estimate, float(min(low, estimate)), float(max(high, estimate))
