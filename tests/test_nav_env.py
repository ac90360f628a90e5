"""NavEnv: step/turn geometry, sliding vs stopping, collisions, stairs, budget, oracle views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.nav.camera import project
from pipeline.nav.controller import go_to
from pipeline.nav.env import NavEnv
from pipeline.params import Embodiment
from tests.nav_worlds import box_room, embodiment, stairs_world


def test_forward_step_and_turn_geometry() -> None:
    env = NavEnv(box_room(), embodiment())
    env.reset(np.array([2.0, 0.0, 2.0]), 0.0)
    r = env.step("move_forward")
    assert np.allclose(r.position, [2.0, 0.0, 2.25]) and not r.collided  # heading 0 = +z
    env.step("turn_left")  # left decreases the heading: 360 - 15 deg
    assert env.heading == pytest.approx(math.radians(345.0))
    for _ in range(7):
        env.step("turn_right")
    assert env.heading == pytest.approx(math.radians(90.0))  # 345 + 105 = 90
    env.step(1)  # VLN-CE id of move_forward; heading 90 deg looks along -x
    assert np.allclose(env.position, [1.75, 0.0, 2.25])
    rx = NavEnv(box_room(), embodiment(turn=30.0))
    rx.reset(np.array([2.0, 0.0, 2.0]), 0.0)
    rx.step("turn_right")
    assert rx.heading == pytest.approx(math.radians(30.0))


def test_trajectory_actions_and_result() -> None:
    env = NavEnv(box_room(), embodiment())
    env.reset(np.array([1.0, 0.0, 1.0]), 0.0)
    for a in ("move_forward", "turn_right", "move_forward", "stop"):
        env.step(a)
    res = env.result("ep1")
    assert res.steps == 4 and res.stop_called and res.actions[-1] == "stop"
    assert res.positions.shape == (5, 3) and np.allclose(res.positions[0], [1.0, 0.0, 1.0])
    assert np.allclose(res.positions[1], res.positions[2])  # a turn repeats the position
    assert env.done
    with pytest.raises(RuntimeError):
        env.step("move_forward")


def test_oblique_wall_sliding_vs_stopping_and_collision_flag() -> None:
    """Walk at 30 deg off the wall normal into the x = 5 wall: r2r_ce slides along it (z keeps
    growing), sliding off stops at the wall (position frozen); both flag the collision."""
    heading = math.radians(270.0 + 30.0)  # +x is 270 deg; 30 deg toward +z (clockwise)
    results = {}
    for sliding in (True, False):
        env = NavEnv(box_room(), embodiment(sliding=sliding))
        env.reset(np.array([4.5, 0.0, 1.0]), heading)
        flags, zs = [], []
        for _ in range(8):
            r = env.step("move_forward")
            flags.append(r.collided)
            zs.append(r.position[2])
        results[sliding] = (np.array(flags), np.array(zs), env.position)
    flags, zs, pos = results[True]
    assert not flags[0] and flags[-1]
    assert pos[0] <= 4.9 + 1e-6 and pos[0] > 4.8  # against the wall, radius kept
    assert np.all(np.diff(zs[flags]) > 0.05)  # each blocked step still slides along +z
    flags_n, zs_n, pos_n = results[False]
    first = int(np.argmax(flags_n))
    assert flags_n[first:].all() and np.ptp(zs_n[first:]) < 1e-9  # stopped, no further motion
    assert pos_n[2] < pos[2] - 0.3


def test_step_budget_stop_counts() -> None:
    env = NavEnv(box_room(), embodiment(), max_steps=500)
    env.reset(np.array([2.0, 0.0, 2.0]), 0.0)
    for i in range(499):
        assert not env.step("turn_left").done
    assert env.step("turn_left").done and env.steps == 500 and not env.stop_called
    short = NavEnv(box_room(), embodiment(), max_steps=3)
    short.reset(np.array([2.0, 0.0, 2.0]), 0.0)
    short.step("turn_left")
    short.step("turn_left")
    assert short.step("stop").done and short.steps == 3 and short.stop_called


def test_reset_rejects_unwalkable_start_and_mismatched_body() -> None:
    env = NavEnv(box_room(), embodiment())
    with pytest.raises(ValueError, match="navigable"):
        env.reset(np.array([4.0, 0.0, 3.5]), 0.0)  # inside the sofa
    rxr = Embodiment(
        name="rxr_ce", agent_height=0.88, agent_radius=0.18, camera_height=0.88, hfov=79.0, depth_width=32,
        depth_height=24, min_depth=0.5, max_depth=5.0, rgb_width=32, rgb_height=24, turn_angle=30.0,
        forward_step=0.25, allow_sliding=False,
    )
    with pytest.raises(ValueError, match="agent_radius"):
        NavEnv(box_room(), rxr)


def test_agent_walks_up_the_stairs() -> None:
    env = NavEnv(stairs_world(), embodiment())
    env.reset(np.array([1.0, 0.0, 1.5]), math.radians(270.0))  # facing +x, the stairs
    for _ in range(24):  # 6 m straight ahead
        r = env.step("move_forward")
        assert not r.collided
    assert env.position[0] == pytest.approx(7.0, abs=1e-6)
    assert env.position[1] == pytest.approx(1.7, abs=1e-4)  # on the upper platform
    ys = env.trajectory[:, 1]
    assert np.all(np.diff(ys) >= -1e-6) and np.max(np.diff(ys)) <= 0.2 + 1e-6  # climbed step by step
    # ... and the controller brings it down again.
    res = go_to(env, np.array([1.0, 0.0, 2.0]), max_actions=100)
    assert res.reached and env.position[1] == pytest.approx(0.0, abs=1e-4)


def test_oracle_semantics_name_the_sofa_in_front() -> None:
    scene = box_room()
    env = NavEnv(scene, embodiment(size=24, rgb=32))
    env.reset(np.array([4.0, 0.0, 1.5]), 0.0)  # facing +z, the sofa 1.7 m ahead
    obs = env.observe(rgb=True, semantics=True)
    sofa = scene.categories.index("sofa")
    h, w = obs.category.shape[1:]
    centre_low = obs.category[0, h // 2 + 4 : h // 2 + 8, w // 2 - 2 : w // 2 + 2]  # below the horizon
    assert np.all(centre_low == sofa)
    assert not np.any(obs.category[6] == sofa)  # view 6 looks backwards
    # One object: seat and back boxes share one instance id.
    sofa_ids = np.unique(obs.instance[obs.category == sofa])
    assert len(sofa_ids) == 1 and scene.instance_category[sofa_ids[0]] == sofa
    assert np.all(obs.room[obs.category == sofa] == 0)
    assert obs.labels_in_view(0, scene.categories)[:1] != [] and "sofa" in obs.labels_in_view(0, scene.categories)
    # The sofa's seat front centre projects into the view at a pixel labelled sofa.
    uv, depth, ok = project(np.array([[4.0, 0.3, 3.2]]), obs.cameras[0])
    assert ok[0] and depth[0] == pytest.approx(1.7)
    assert obs.category[0, int(uv[0, 1]), int(uv[0, 0])] == sofa
    # Semantics only (no RGB shading) gives the same labels.
    ids_only = env.observe(rgb=False, semantics=True, depth=False)
    assert ids_only.rgb is None and ids_only.depth is None
    assert np.array_equal(ids_only.category, obs.category)


def test_room_lookup() -> None:
    scene = box_room()
    assert scene.room_at(np.array([[1.0, 0.0, 1.0], [9.0, 0.0, 1.0], [1.0, 5.0, 1.0]])).tolist() == [0, -1, -1]
    assert scene.room_info(np.array([2.0, 0.0, 2.0]))["type"] == "living_room"


def test_odometry_tracks_displacement_and_turns() -> None:
    env = NavEnv(box_room(), embodiment())
    env.reset(np.array([1.0, 0.0, 1.0]), 0.0)
    for a in ("move_forward", "move_forward", "turn_left", "turn_left", "move_forward"):
        env.step(a)
    odo = env.odometry()
    assert odo["heading_change"] == pytest.approx(-math.radians(30.0))
    assert odo["distance_travelled"] == pytest.approx(0.75)
    expected = np.array([0.25 * math.sin(math.radians(30.0)), 0.0, 0.5 + 0.25 * math.cos(math.radians(30.0))])
    assert np.allclose(odo["displacement"], expected)  # heading -30 deg: forward = (+sin 30, cos 30)
