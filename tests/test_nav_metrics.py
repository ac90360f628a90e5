"""VLN-CE measures on hand-computed cases, both protocols, inf handling, aggregation, real R2R-CE gt paths."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.metrics import nav as M

R2R_VAL = Path("/work/shared/data/r2r_ce/val_unseen")
_here = Path(__file__).resolve().parents[2] / "shared" / "data" / "r2r_ce" / "val_unseen"
if _here.is_dir():
    R2R_VAL = _here
needs_real = pytest.mark.skipif(not (R2R_VAL / "val_unseen.json.gz").is_file(), reason="shared R2R-CE files absent")


def line(x0: float, x1: float, step: float = 0.25, z: float = 0.0) -> np.ndarray:
    n = int(round(abs(x1 - x0) / step))
    xs = np.linspace(x0, x1, n + 1)
    return np.stack([xs, np.zeros_like(xs), np.full_like(xs, z)], axis=1)


def test_straight_walk_all_measures():
    pos = line(0.0, 5.0)  # 21 positions, 20 forward steps
    goal = np.array([6.0, 0.0, 0.0])
    m = M.episode_metrics(pos, M.euclidean_distance_to(goal), gt_locations=line(0.0, 6.0), stop_called=True)
    assert m["protocol"] == "official"
    assert m["ne"] == pytest.approx(1.0)
    assert m["path_length"] == pytest.approx(5.0)
    assert m["start_distance"] == pytest.approx(6.0)
    assert m["success"] == 1.0 and m["oracle_success"] == 1.0
    assert m["spl"] == pytest.approx(1.0)  # L* = 6 > P = 5
    assert m["steps"] == 20.0 and m["collisions"] == 0.0 and m["collision_rate"] == 0.0
    # DTW of the 21-point prefix against the 25-point reference: the 4 extra reference points
    # (5.25 .. 6.0) all match the last agent point 5.0: 0.25 + 0.5 + 0.75 + 1.0 = 2.5 m
    assert M.dtw_distance(pos, line(0.0, 6.0)) == pytest.approx(2.5)
    assert m["ndtw"] == pytest.approx(math.exp(-2.5 / (25 * 3.0)))
    assert m["sdtw"] == pytest.approx(m["ndtw"])


def test_success_boundary_and_stop_per_protocol():
    pos = line(0.0, 2.0)
    goal = np.array([5.0, 0.0, 0.0])  # final distance exactly 3.0
    d = M.euclidean_distance_to(goal)
    both = M.episode_metrics_all(pos, d, stop_called=True)
    assert both["official"]["success"] == 0.0  # strict <
    assert both["waypoint"]["success"] == 1.0  # <=
    assert both["official"]["oracle_success"] == 0.0 and both["waypoint"]["oracle_success"] == 1.0
    near = np.array([4.0, 0.0, 0.0])  # final distance 2.0, no stop
    both = M.episode_metrics_all(pos, M.euclidean_distance_to(near), stop_called=False)
    assert both["official"]["success"] == 0.0 and both["official"]["spl"] == 0.0
    assert both["waypoint"]["success"] == 1.0
    assert both["waypoint"]["spl"] == pytest.approx(4.0 / 4.0)  # L* 4 >= P 2
    assert both["official"]["oracle_success"] == 1.0  # oracle needs no STOP


def test_oracle_success_passes_goal_then_leaves_and_start_counts():
    goal = np.array([3.0, 0.0, 0.0])
    pos = line(0.0, 8.0)  # passes the goal and ends 5 m beyond it
    m = M.episode_metrics(pos, M.euclidean_distance_to(goal), stop_called=True)
    assert m["success"] == 0.0 and m["oracle_success"] == 1.0
    assert m["ne"] == pytest.approx(5.0) and m["oracle_ne"] == pytest.approx(0.0)
    # start within 2 m, the agent walks away: OSR from the reset position alone
    m = M.episode_metrics(line(0.0, -6.0), M.euclidean_distance_to(np.array([2.0, 0, 0])), stop_called=True)
    assert m["oracle_success"] == 1.0 and m["success"] == 0.0


def test_spl_detour_and_degenerate_cases():
    pos = np.array([[0, 0, 0], [0, 0, 3], [4, 0, 3], [4, 0, 0]], dtype=float)
    m = M.episode_metrics(pos, M.euclidean_distance_to(np.array([4.0, 0, 0])), stop_called=True)
    assert m["path_length"] == pytest.approx(10.0)
    assert m["spl"] == pytest.approx(4.0 / 10.0)
    assert M.spl(1.0, 0.0, 0.0) == 1.0  # started at the goal and stopped
    assert M.spl(1.0, math.inf, 3.0) == 0.0
    assert M.spl(0.0, 5.0, 5.0) == 0.0


def test_ndtw_hand_case_and_dedup():
    ref = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    p = ref + [0, 0, 1.0]
    assert M.dtw_distance(p, ref) == pytest.approx(3.0)
    assert M.ndtw(p, ref) == pytest.approx(math.exp(-3.0 / 9.0))
    with_repeats = np.array([p[0], p[0], p[1], p[1], p[1], p[2]])
    assert M.ndtw(with_repeats, ref) == pytest.approx(math.exp(-1.0 / 3.0))  # repeats removed
    assert M.dtw_distance(with_repeats, ref) == pytest.approx(6.0)  # raw DTW would count them
    back = np.array([p[0], p[1], p[0]])  # a non-consecutive repeat stays
    assert len(M.dedup_positions(back)) == 3
    assert M.ndtw(ref, ref) == 1.0
    # cost is 3-D Euclidean: a vertical offset counts
    assert M.dtw_distance(ref + [0, 0.5, 0], ref) == pytest.approx(1.5)


def test_collisions_count_and_rate():
    pos = np.array([[0, 0, 0], [0, 0, 0.25], [0, 0, 0.25], [0, 0, 0.5], [0, 0, 0.75], [0, 0, 1.0]])
    c = M.collisions(2, pos)
    assert c == {"collisions": 2.0, "collision_rate": 2.0 / 5.0}


def test_episode_result_object_and_overrides():
    res = SimpleNamespace(positions=line(0, 2), stop_called=True, collisions=3, steps=12)
    m = M.episode_metrics(res, M.euclidean_distance_to(np.array([2.0, 0, 0])), protocol="official")
    assert m["success"] == 1.0 and m["collisions"] == 3.0 and m["steps"] == 12.0 and m["stop_called"] == 1.0
    assert m["ndtw"] is None and m["sdtw"] is None
    m = M.episode_metrics(res, M.euclidean_distance_to(np.array([2.0, 0, 0])), stop_called=False)
    assert m["success"] == 0.0
    with pytest.raises(ValueError, match="protocol"):
        M.episode_metrics(res, M.euclidean_distance_to(np.zeros(3)), protocol="lenient")


def test_infinite_geodesic_is_failure_never_nan():
    pos = line(0, 1)
    inf_everywhere = lambda pts: np.full(len(pts), np.inf)  # noqa: E731
    both = M.episode_metrics_all(pos, inf_everywhere, gt_locations=pos, stop_called=True)
    for m in both.values():
        assert m["success"] == 0.0 and m["spl"] == 0.0 and m["oracle_success"] == 0.0 and m["sdtw"] == 0.0
        assert m["ne"] == math.inf
        assert not any(isinstance(v, float) and math.isnan(v) for v in m.values())
    # inf at the start only (start on an island), goal reached: success, but no finite L* -> SPL 0
    start_inf = lambda pts: np.where(np.arange(len(pts)) == 0, np.inf, 1.0)  # noqa: E731
    m = M.episode_metrics(pos, start_inf, stop_called=True)
    assert m["success"] == 1.0 and m["spl"] == 0.0
    with pytest.raises(ValueError, match="NaN"):
        M.episode_metrics(pos, lambda pts: np.full(len(pts), np.nan))


def test_aggregate_means_cis_and_infinite_ne():
    goal = np.array([3.0, 0, 0])
    eps = []
    for i, end in enumerate([1.0, 2.0, 4.0, 9.0]):  # final distances 2, 1, 1, 6
        eps.append(M.episode_metrics(line(0, end), M.euclidean_distance_to(goal), stop_called=True))
    inf_ep = M.episode_metrics(line(0, 1), lambda p: np.full(len(p), np.inf), stop_called=True)
    agg = M.aggregate(eps + [inf_ep], clusters=["a", "a", "b", "b", "c"], seed=1)
    assert agg["protocol"] == "official" and agg["episodes"] == 5
    assert agg["success"]["mean"] == pytest.approx(3 / 5)
    assert agg["ne"]["mean"] == pytest.approx((2 + 1 + 1 + 6) / 4)
    assert agg["ne_infinite"] == 1
    for key in ("success", "spl", "ne", "path_length", "oracle_success"):
        s = agg[key]
        assert s["ci_low"] <= s["mean"] <= s["ci_high"]
    assert agg["success"]["ci_high"] - agg["success"]["ci_low"] > 0.2
    assert agg["ndtw"] is None and agg["ci"]["clusters"] == 3
    assert M.aggregate(eps, seed=1) == M.aggregate(eps, seed=1)
    waypoint = M.episode_metrics(line(0, 1), M.euclidean_distance_to(goal), protocol="waypoint")
    with pytest.raises(ValueError, match="mix protocols"):
        M.aggregate(eps + [waypoint])


def _real_episodes():
    from pipeline.nav.episodes import read_episodes

    return read_episodes(R2R_VAL / "val_unseen.json.gz", R2R_VAL / "val_unseen_gt.json.gz")


def _score_gt_as_agent(episodes):
    out = []
    for e in episodes:
        out.append(M.episode_metrics_all(e.gt_locations, M.euclidean_distance_to(e.goal_position), e.gt_locations, stop_called=True))
    return out


def _check_gt_scores(episodes, scores):
    for e, s in zip(episodes, scores):
        for proto in M.PROTOCOLS:
            m = s[proto]
            assert m["ndtw"] == 1.0, e.episode_id
            assert m["success"] == 1.0 and m["oracle_success"] == 1.0 and m["sdtw"] == 1.0
            assert m["ne"] < 0.5  # the gt follower stops within its 0.5 m GOAL_RADIUS
            # 0.25 m horizontal per forward step; stairs add the vertical part (3-D Euclidean TL)
            steps = e.extra["gt_forward_steps"]
            assert 0.25 * steps - 1e-3 <= m["path_length"] <= 0.45 * steps + 1e-3


@needs_real
def test_real_gt_paths_score_perfectly_sample():
    eps = _real_episodes()
    sample = eps[::12]  # 154 of 1,839 episodes, every scene
    assert len({e.scene_id for e in sample}) == 11
    _check_gt_scores(sample, _score_gt_as_agent(sample))


@needs_real
@pytest.mark.slow
def test_real_gt_paths_score_perfectly_all_1839():
    eps = _real_episodes()
    scores = _score_gt_as_agent(eps)
    _check_gt_scores(eps, scores)
    agg = M.aggregate([s["official"] for s in scores], clusters=[e.scene_id for e in eps], seed=0)
    assert agg["success"]["mean"] == 1.0 and agg["ndtw"]["mean"] == 1.0 and agg["episodes"] == 1839


def _brute_dtw(p, r):
    n, m = len(p), len(r)
    d = np.full((n + 1, m + 1), np.inf)
    d[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = float(np.linalg.norm(p[i - 1] - r[j - 1]))
            d[i, j] = c + min(d[i - 1, j], d[i, j - 1], d[i - 1, j - 1])
    return d[n, m]


def test_exact_dtw_matches_brute_force_and_bounds_fastdtw():
    rng = np.random.default_rng(4)
    for n, m in [(1, 1), (1, 5), (6, 1), (7, 9), (20, 13), (31, 40)]:
        p = np.cumsum(rng.normal(size=(n, 3)) * 0.3, axis=0)
        r = np.cumsum(rng.normal(size=(m, 3)) * 0.3, axis=0)
        exact = M.exact_dtw_distance(p, r)
        assert exact == pytest.approx(_brute_dtw(p, r), rel=1e-12, abs=1e-12)
        assert exact <= M.dtw_distance(p, r) + 1e-9  # fastdtw is an approximation from above
    ref = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    assert M.ndtw(ref + [0, 0, 1.0], ref, exact=True) == pytest.approx(math.exp(-1.0 / 3.0))
    m = M.episode_metrics(line(0, 3), M.euclidean_distance_to(np.array([3.0, 0, 0])), gt_locations=line(0, 3.5))
    assert m["ndtw_exact"] >= m["ndtw"]


def test_goal_distances_expand_repeats():
    calls = []

    def dist(pts):
        calls.append(len(pts))
        return pts[:, 0].copy()

    pos = np.array([[1, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0], [2, 0, 0], [1, 0, 0]], dtype=float)
    np.testing.assert_array_equal(M.goal_distances(pos, dist), [1, 1, 2, 2, 2, 1])
    assert calls == [3]
