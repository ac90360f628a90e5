"""Waypoint controller and the reference agents on tiny worlds."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.conventions import direction_to_heading
from pipeline.nav.agents import ForwardOnlyAgent, OracleAgent, RandomWaypointAgent
from pipeline.nav.controller import go_to, turns_toward
from pipeline.nav.env import NavEnv
from pipeline.nav.geodesic import geodesic_distance
from pipeline.nav.loop import run_episode
from tests.nav_worlds import box_room, embodiment, l_corridor


def test_turns_toward_shorter_way_and_residual() -> None:
    t = math.radians(15.0)
    assert turns_toward(0.0, math.radians(350.0), t) == -1  # 10 deg to the left
    assert turns_toward(math.radians(350.0), math.radians(40.0), t) == 3  # 50 deg right, across 0
    for target in np.linspace(0, 2 * math.pi, 37):
        n = turns_toward(1.0, target, t)
        resid = (target - (1.0 + n * t) + math.pi) % (2 * math.pi) - math.pi
        assert abs(resid) <= t / 2 + 1e-9


@pytest.mark.parametrize("turn", [15.0, 30.0])
def test_go_to_reaches_target_and_records_every_position(turn: float) -> None:
    env = NavEnv(box_room(), embodiment(turn=turn))
    env.reset(np.array([0.6, 0.0, 0.6]), 0.0)
    target = np.array([3.9, 0.0, 2.3])
    res = go_to(env, target)
    assert res.reached and res.reason == "reached" and res.final_distance < 0.125
    assert np.hypot(*(env.position - target)[[0, 2]]) == pytest.approx(res.final_distance)
    traj = env.trajectory
    assert len(traj) == len(res.actions) + 1 == env.steps + 1
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    fwd = np.array([a == "move_forward" for a in res.actions])
    assert np.allclose(steps[fwd], 0.25) and np.allclose(steps[~fwd], 0.0)
    # Turned first, toward the target, the shorter way; a straight walk needs few re-aims.
    first_fwd = res.actions.index("move_forward")
    bearing = direction_to_heading(target[0] - 0.6, target[2] - 0.6)
    assert all(a == "turn_left" for a in res.actions[:first_fwd])  # 0 -> ~301 deg: left
    aimed = -first_fwd * math.radians(turn)  # the heading after the first turns
    resid = (bearing - aimed + math.pi) % (2 * math.pi) - math.pi
    assert abs(resid) <= math.radians(turn) / 2 + 1e-9
    assert fwd.sum() <= math.ceil(np.hypot(3.3, 1.7) / 0.25) + 2


def test_go_to_gives_up_when_blocked_and_respects_budgets() -> None:
    scene = l_corridor()
    env = NavEnv(scene, embodiment(sliding=False))
    env.reset(np.array([2.5, 0.0, 0.5]), 0.0)
    res = go_to(env, np.array([2.5, 0.0, 2.5]), max_actions=300, max_recoveries=4)  # inside the block
    assert not res.reached and res.reason == "blocked" and res.collided_steps >= 1
    assert len(res.actions) < 300
    env.reset(np.array([0.5, 0.0, 0.5]), 0.0)
    res = go_to(env, np.array([3.5, 0.0, 0.5]), max_actions=5)
    assert not res.reached and res.reason == "max_actions" and len(res.actions) == 5
    short = NavEnv(scene, embodiment(), max_steps=7)
    short.reset(np.array([0.5, 0.0, 0.5]), 0.0)
    res = go_to(short, np.array([3.5, 0.0, 0.5]))
    assert res.reason == "budget" and short.steps == 7 and short.done


def _episode(start, heading, goal) -> SimpleNamespace:
    return SimpleNamespace(episode_id="e1", start_position=np.asarray(start, float), start_heading=heading,
                           goal_position=np.asarray(goal, float))


@pytest.mark.parametrize("sliding", [True, False])
def test_oracle_reaches_goal_round_the_corner(sliding: bool) -> None:
    scene = l_corridor()
    env = NavEnv(scene, embodiment(sliding=sliding))
    ep = _episode([0.5, 0.0, 0.5], 0.0, [3.5, 0.0, 3.5])
    res = run_episode(env, ep, OracleAgent())
    assert res.stop_called and res.actions[-1] == "stop"
    final = geodesic_distance(scene.nav, res.positions[-1], ep.goal_position)
    assert final <= 0.5
    walked = np.linalg.norm(np.diff(res.positions, axis=0), axis=1).sum()
    assert walked <= 1.15 * geodesic_distance(scene.nav, ep.start_position, ep.goal_position)
    assert res.extra["agent"] == "oracle"


def test_random_and_forward_agents() -> None:
    env = NavEnv(box_room(), embodiment())
    ep = _episode([1.0, 0.0, 1.0], 0.0, [4.0, 0.0, 1.0])
    a = run_episode(env, ep, RandomWaypointAgent(), np.random.default_rng(3))
    b = run_episode(env, ep, RandomWaypointAgent(), np.random.default_rng(3))
    c = run_episode(env, ep, RandomWaypointAgent(), np.random.default_rng(4))
    assert a.actions == b.actions and np.array_equal(a.positions, b.positions)  # seeded
    assert a.actions != c.actions
    assert a.stop_called and 4 <= a.extra["waypoints_planned"] <= 7
    assert np.linalg.norm(np.diff(a.positions, axis=0), axis=1).sum() >= 1.0
    f = run_episode(env, ep, ForwardOnlyAgent(max_distance=8.4))
    # Facing +z from z = 1 the wall (radius kept) is 2.9 m ahead: blocked before 8.4 m.
    assert f.extra["blocked"] and f.positions[-1][2] == pytest.approx(3.9, abs=0.01)
    assert f.collisions == 1 and f.actions[-1] == "stop"
