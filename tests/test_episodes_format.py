"""VLN-CE episode files: quaternion <-> heading, the real R2R-CE val_unseen files, round trips, malformed input."""

from __future__ import annotations

import copy
import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.conventions import (
    heading_from_quaternion,
    heading_to_direction,
    quaternion_from_heading,
    wrap_angle,
)
from pipeline.io import InputError
from pipeline.nav.episodes import (
    Episode,
    gt_path_for,
    read_episodes,
    read_split,
    scan_id_from_scene_path,
    write_episodes,
)

R2R_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "r2r_ce"
if not R2R_DIR.is_dir():
    R2R_DIR = Path("/work/shared/data/r2r_ce")
VAL = R2R_DIR / "val_unseen" / "val_unseen.json.gz"
VAL_GT = R2R_DIR / "val_unseen" / "val_unseen_gt.json.gz"
needs_real = pytest.mark.skipif(not VAL.is_file(), reason="shared R2R-CE files not present")


# ------------------------------------------------------------------ quaternion conventions


def _habitat_forward(q):
    """Habitat forward (x, z): rotate -z about +y by the quaternion (Rodrigues, yaw only)."""
    theta = 2 * math.atan2(q[1], q[3])
    return np.array([-math.sin(theta), -math.cos(theta)])


@pytest.mark.parametrize("h", np.linspace(0, 2 * math.pi, 25, endpoint=False))
def test_heading_quaternion_round_trip_and_forward_agrees(h):
    q = quaternion_from_heading(h)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert q[3] >= 0.0
    back = heading_from_quaternion(q)
    assert math.isclose(math.cos(back - h), 1.0, abs_tol=1e-12)
    np.testing.assert_allclose(_habitat_forward(q), heading_to_direction(h), atol=1e-12)
    # q and -q are the same rotation
    assert math.isclose(math.cos(heading_from_quaternion([-v for v in q]) - h), 1.0, abs_tol=1e-12)


def test_known_quaternions():
    # identity: Habitat looks along -z, i.e. our heading pi
    assert heading_from_quaternion([0, 0, 0, 1]) == pytest.approx(math.pi)
    # +90 deg about +y: Habitat forward -x, our heading pi/2
    s = math.sqrt(0.5)
    assert heading_from_quaternion([0, s, 0, s]) == pytest.approx(math.pi / 2)
    assert heading_from_quaternion([0, 1, 0, 0]) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "q", [[0, 0.5, 0, 0.5], [0.1, 0.7, 0, 0.7], [0, 0.7, 0.1, 0.7], [0, 1, 0], [0, float("nan"), 0, 1]]
)
def test_bad_quaternions_rejected(q):
    with pytest.raises(ValueError):
        heading_from_quaternion(q)


@needs_real
def test_real_start_yaw_is_multiple_of_30_degrees():
    data = json.load(gzip.open(VAL, "rt"))
    heads = np.array([heading_from_quaternion(e["start_rotation"]) for e in data["episodes"]])
    deg = np.degrees(heads)
    r = np.mod(deg, 30.0)
    assert np.max(np.minimum(r, 30.0 - r)) < 1e-6
    assert len(np.unique(np.round(deg) % 360)) == 12  # all 12 directions occur


# ------------------------------------------------------------------ real R2R-CE files


@needs_real
def test_real_val_unseen_parsed_with_gt():
    eps = read_episodes(VAL, VAL_GT)
    assert len(eps) == 1839
    assert len({e.scene_id for e in eps}) == 11
    e = next(x for x in eps if x.episode_id == "1")
    assert e.scene_id == "zsNo4HB9uLZ" and e.extra["scene_id_raw"] == "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb"
    assert e.instruction.startswith("Exit the bedroom and turn left.")
    assert e.trajectory_id == "15"
    np.testing.assert_allclose(e.start_position, [15.0686, 0.171628, -4.48482], atol=1e-4)
    # start_rotation [0, 0.5, 0, 0.866] = +60 deg yaw -> our heading 120 deg
    assert math.degrees(e.start_heading) == pytest.approx(120.0)
    for ep in eps:
        np.testing.assert_allclose(ep.reference_path[-1], ep.goal_position, atol=1e-6)
        assert ep.gt_locations is not None
        assert len(ep.gt_locations) == ep.extra["gt_forward_steps"] + 1
        assert ep.extra["gt_actions"][-1] == 0
    ends = np.array([np.linalg.norm(ep.gt_locations[-1] - ep.goal_position) for ep in eps])
    assert ends.max() < 0.5  # the follower's GOAL_RADIUS


@needs_real
def test_read_split_and_role_files(tmp_path):
    eps = read_split(R2R_DIR, "val_unseen")
    assert len(eps) == 1839 and all(e.gt_locations is not None for e in eps)
    # RxR layout: {split}_{role}.json.gz with instruction ids and languages
    sub = eps[:6]
    for i, e in enumerate(sub):
        e.extra.update(instruction_id=str(100 + i), language=["en-US", "hi-IN", "en-IN"][i % 3], annotator_id=str(i))
    d = tmp_path / "val_unseen"
    write_episodes(d / "val_unseen_guide.json.gz", d / "val_unseen_guide_gt.json.gz", sub, with_vocab=False)
    got = read_split(tmp_path, "val_unseen", dataset="rxr_ce", roles=["guide"], languages=["en-US", "en-IN"])
    assert [e.extra["language"] for e in got] == ["en-US", "en-IN", "en-US", "en-IN"]
    assert all(e.extra["role"] == "guide" for e in got)
    assert got[1].extra["instruction_id"] == "102"
    with pytest.raises(InputError, match="follower"):
        read_split(tmp_path, "val_unseen", dataset="rxr_ce", roles=["guide", "follower"])
    with pytest.raises(InputError, match="roles"):
        read_split(tmp_path, "val_unseen", dataset="rxr_ce", roles=["leader"])


# ------------------------------------------------------------------ round trip


def _episode(i: int, scene: str = "house_003") -> Episode:
    rng = np.random.default_rng(i)
    path = np.cumsum(rng.normal(size=(5, 3)) * [1, 0, 1], axis=0)
    dense = np.linspace(path[0], path[-1], 9)
    return Episode(
        episode_id=str(i),
        scene_id=scene,
        start_position=path[0],
        start_heading=float(wrap_angle(0.3 * i)),
        goal_position=path[-1],
        instruction=f"Walk past the sofa, turn left and stop by fridge number {i}.",
        reference_path=path,
        gt_locations=dense,
        geodesic_distance=float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))),
        trajectory_id=str(i // 2),
        extra={"node_ids": [1, 2, 3], "landmarks": ["sofa", "fridge"], "gt_actions": [1, 1, 0]},
    )


def test_write_read_round_trip(tmp_path):
    eps = [_episode(i) for i in range(5)] + [_episode(7, "mp3d_scan")]
    eps[-1].extra["scene_id_raw"] = "mp3d/mp3d_scan/mp3d_scan.glb"
    p, g = tmp_path / "val_unseen.json.gz", tmp_path / "val_unseen_gt.json.gz"
    write_episodes(p, g, eps)
    assert gt_path_for(p) == g
    back = read_episodes(p, g)
    assert [b.episode_id for b in back] == [e.episode_id for e in eps]
    for a, b in zip(eps, back):
        assert b.scene_id == a.scene_id and b.instruction == a.instruction and b.trajectory_id == a.trajectory_id
        np.testing.assert_allclose(b.start_position, a.start_position)
        np.testing.assert_allclose(b.goal_position, a.goal_position)
        np.testing.assert_allclose(b.reference_path, a.reference_path)
        np.testing.assert_allclose(b.gt_locations, a.gt_locations)
        assert math.cos(b.start_heading - a.start_heading) == pytest.approx(1.0)
        assert b.geodesic_distance == pytest.approx(a.geodesic_distance)
        assert b.extra["node_ids"] == [1, 2, 3] and b.extra["landmarks"] == ["sofa", "fridge"]
        assert b.extra["gt_actions"] == [1, 1, 0] and b.extra["gt_forward_steps"] == 8
    raw = json.load(gzip.open(p, "rt"))
    assert raw["episodes"][0]["episode_id"] == 0 and raw["episodes"][0]["scene_id"] == "house_003/house_003.glb"
    assert raw["episodes"][-1]["scene_id"] == "mp3d/mp3d_scan/mp3d_scan.glb"
    vocab = raw["instruction_vocab"]
    toks = raw["episodes"][0]["instruction"]["instruction_tokens"]
    assert " ".join(vocab["itos"][t] for t in toks).startswith("walk past the sofa , turn left")
    # deterministic bytes
    first = p.read_bytes()
    write_episodes(p, g, eps)
    assert p.read_bytes() == first


@needs_real
def test_real_file_round_trips(tmp_path):
    eps = read_episodes(VAL, VAL_GT)[:50]
    p, g = tmp_path / "x.json.gz", tmp_path / "x_gt.json.gz"
    write_episodes(p, g, eps)
    back = read_episodes(p, g)
    raw_orig = {e["episode_id"]: e for e in json.load(gzip.open(VAL, "rt"))["episodes"]}
    raw_new = json.load(gzip.open(p, "rt"))["episodes"]
    for a, b, rb in zip(eps, back, raw_new):
        ro = raw_orig[int(a.episode_id)]
        assert rb["scene_id"] == ro["scene_id"] and rb["trajectory_id"] == ro["trajectory_id"]
        np.testing.assert_allclose(rb["start_rotation"], ro["start_rotation"], atol=1e-9) if ro["start_rotation"][3] >= 0 \
            else np.testing.assert_allclose(rb["start_rotation"], [-v for v in ro["start_rotation"]], atol=1e-9)
        np.testing.assert_allclose(b.gt_locations, a.gt_locations)
        assert b.extra["gt_actions"] == a.extra["gt_actions"]


def test_scan_id_from_scene_path():
    assert scan_id_from_scene_path("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb") == "zsNo4HB9uLZ"
    assert scan_id_from_scene_path("data/scene_datasets/hm3d/00800-TEE/TEE.basis.glb") == "TEE"
    assert scan_id_from_scene_path("house_003") == "house_003"


# ------------------------------------------------------------------ malformed input


def _write_raw(tmp_path, episodes, gt=None):
    p = tmp_path / "bad.json.gz"
    with gzip.open(p, "wt") as fh:
        json.dump({"episodes": episodes}, fh)
    g = None
    if gt is not None:
        g = tmp_path / "bad_gt.json.gz"
        with gzip.open(g, "wt") as fh:
            json.dump(gt, fh)
    return p, g


def _good_raw():
    return {
        "episode_id": 42,
        "trajectory_id": 7,
        "scene_id": "mp3d/abc/abc.glb",
        "start_position": [0.0, 0.1, 0.0],
        "start_rotation": [0, 0, 0, 1],
        "info": {"geodesic_distance": 4.0},
        "goals": [{"position": [4.0, 0.1, 0.0], "radius": 3.0}],
        "instruction": {"instruction_text": "go", "instruction_tokens": []},
        "reference_path": [[0.0, 0.1, 0.0], [4.0, 0.1, 0.0]],
    }


def _mutate(path: str, value):
    raw = _good_raw()
    keys = path.split(".")
    target = raw
    for k in keys[:-1]:
        target = target[int(k)] if isinstance(target, list) else target[k]
    last = keys[-1]
    if value is KeyError:
        del target[last]
    elif isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return raw


@pytest.mark.parametrize(
    "path, value, needle",
    [
        ("start_position", KeyError, "missing field 'start_position'"),
        ("start_position", [0.0, 1.0], "start_position"),
        ("start_position", [0.0, "a", 1.0], "start_position"),
        ("start_rotation", [0.3, 0.3, 0.3, 0.3], "start_rotation"),
        ("start_rotation", [0, 0.5, 0, 0.5], "not unit"),
        ("goals", [], "goals"),
        ("goals", KeyError, "missing field 'goals'"),
        ("goals.0.position", [1.0, 2.0, None], "goals[0].position"),
        ("instruction", 5, "instruction"),
        ("instruction.instruction_text", KeyError, "instruction_text"),
        ("reference_path", [], "reference_path"),
        ("reference_path", [[0, 0, 0], [1, 1]], "reference_path[1]"),
        ("info.geodesic_distance", "far", "info.geodesic_distance"),
        ("info", KeyError, "info"),
        ("scene_id", "", "scene_id"),
    ],
)
def test_malformed_episode_names_file_episode_and_field(tmp_path, path, value, needle):
    p, _ = _write_raw(tmp_path, [_mutate(path, value)])
    with pytest.raises(InputError) as err:
        read_episodes(p)
    msg = str(err.value)
    assert str(p) in msg and "episode 42" in msg and needle in msg


def test_malformed_files_and_gt(tmp_path):
    p, _ = _write_raw(tmp_path, [_good_raw(), _good_raw()])
    with pytest.raises(InputError, match="duplicate episode_id"):
        read_episodes(p)
    p, g = _write_raw(tmp_path, [_good_raw()], gt={"41": {"locations": [[0, 0, 0]], "actions": [0], "forward_steps": 0}})
    with pytest.raises(InputError, match=r"episode 42.*no ground truth"):
        read_episodes(p, g)
    p, g = _write_raw(tmp_path, [_good_raw()], gt={"42": {"locations": [[0, 0]], "actions": [0], "forward_steps": 0}})
    with pytest.raises(InputError, match=r"bad_gt.*episode 42.*locations\[0\]"):
        read_episodes(p, g)
    p, g = _write_raw(tmp_path, [_good_raw()], gt={"42": {"locations": [[0, 0, 0]], "actions": ["x"]}})
    with pytest.raises(InputError, match="actions"):
        read_episodes(p, g)
    bad = tmp_path / "junk.json.gz"
    bad.write_bytes(b"not gzip")
    with pytest.raises(InputError, match="junk"):
        read_episodes(bad)
    with pytest.raises(InputError, match="not found"):
        read_episodes(tmp_path / "missing.json.gz")
    nolist = tmp_path / "nolist.json.gz"
    with gzip.open(nolist, "wt") as fh:
        json.dump({"eps": []}, fh)
    with pytest.raises(InputError, match="'episodes' list"):
        read_episodes(nolist)
    ok = read_episodes(_write_raw(tmp_path, [_good_raw()])[0])
    assert ok[0].start_heading == pytest.approx(math.pi) and ok[0].gt_locations is None


def test_writer_requires_gt_and_unique_ids(tmp_path):
    e = _episode(1)
    e.gt_locations = None
    with pytest.raises(ValueError, match="gt_locations"):
        write_episodes(tmp_path / "a.json.gz", tmp_path / "a_gt.json.gz", [e])
    with pytest.raises(ValueError, match="duplicate"):
        write_episodes(tmp_path / "a.json.gz", None, [_episode(1), _episode(1)])
