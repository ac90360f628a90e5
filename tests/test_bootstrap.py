"""Percentile bootstrap CIs: known cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.metrics.bootstrap import bootstrap_ci


def test_constant_sample_zero_width():
    est, lo, hi = bootstrap_ci([0.7] * 50, seed=3)
    assert est == lo == hi == pytest.approx(0.7)
    est, lo, hi = bootstrap_ci([1.0] * 10, clusters=list("aabbccddee"), seed=3)
    assert (est, lo, hi) == (1.0, 1.0, 1.0)


def test_single_item_and_single_cluster():
    assert bootstrap_ci([2.5]) == (2.5, 2.5, 2.5)
    est, lo, hi = bootstrap_ci([0.0, 1.0, 1.0], clusters=["s", "s", "s"])
    assert est == lo == hi == pytest.approx(2.0 / 3.0)


def test_bernoulli_matches_normal_approximation():
    rng = np.random.default_rng(0)
    n, p = 400, 0.3
    x = (rng.random(n) < p).astype(float)
    est, lo, hi = bootstrap_ci(x, n_boot=4000, seed=1)
    half = 1.96 * math.sqrt(est * (1 - est) / n)
    assert lo < est < hi
    assert lo == pytest.approx(est - half, abs=0.012)
    assert hi == pytest.approx(est + half, abs=0.012)


def test_deterministic_from_seed():
    x = np.random.default_rng(5).normal(size=30)
    assert bootstrap_ci(x, seed=7) == bootstrap_ci(x, seed=7)
    assert bootstrap_ci(x, seed=7) != bootstrap_ci(x, seed=8)


def test_clustered_wider_when_clusters_correlated():
    # 10 scenes of 20 episodes; success is decided per scene (perfectly correlated inside).
    rng = np.random.default_rng(2)
    scene_ok = rng.random(10) < 0.5
    x = np.repeat(scene_ok.astype(float), 20)
    clusters = np.repeat([f"scene_{i}" for i in range(10)], 20)
    _, lo_i, hi_i = bootstrap_ci(x, seed=0)
    _, lo_c, hi_c = bootstrap_ci(x, clusters=clusters, seed=0)
    assert (hi_c - lo_c) > 2.5 * (hi_i - lo_i)


def test_custom_statistic_and_level():
    x = np.arange(101, dtype=float)
    est, lo, hi = bootstrap_ci(x, statistic=np.median, seed=0)
    assert est == 50.0 and lo < 50.0 < hi
    _, lo90, hi90 = bootstrap_ci(x, level=0.90, seed=0)
    _, lo99, hi99 = bootstrap_ci(x, level=0.99, seed=0)
    assert hi90 - lo90 < hi99 - lo99


@pytest.mark.parametrize(
    "kwargs",
    [dict(values=[]), dict(values=[1.0, math.inf]), dict(values=[1.0, 2.0], clusters=["a"]),
     dict(values=[1.0, 2.0], level=1.5)],
)
def test_bad_input_rejected(kwargs):
    with pytest.raises(ValueError):
        bootstrap_ci(**kwargs)
