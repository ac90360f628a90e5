"""Landmark objects of a scene and what can be seen of them from a path.

* Landmark categories (:data:`LANDMARK_CATEGORIES`): furniture and fittings a person would name
  (pipeline/scenes/semantics.py CATEGORIES). Structural or ubiquitous parts (wall, floor,
  ceiling, door_frame, door, window, threshold, railing, platform, rug, box) are never
  landmarks; stairs and ramps (:data:`STAIR_CATEGORIES`) are kept as instances too, for motion.
* :class:`SceneSemantics`: one scene's landmark instances (one physical object each:
  ``NavScene.face_instance``), their sample points (face centroids), room and colour name, and
  an Open3D ray-casting scene, built once.
* Visibility (:meth:`SceneSemantics.visibility`): an instance is visible from a foot point when
  one of its samples lies within ``max_range`` metres horizontally of the eye (the foot raised by
  the camera height), within ``fov_deg`` degrees around the walking direction, and the ray from
  the eye to it first hits a face of that same instance (nothing in between).
* Rooms under the path (:meth:`SceneSemantics.floor_under`): the floor face under a foot point
  (a ray cast down: ``face_room``), else the room bounds in ``labels.json``.

Frames: world y-up metres; headings radians clockwise from +z (``pipeline.conventions``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from pipeline.conventions import direction_to_heading
from pipeline.scenes.mesh import SceneMesh, raycasting_scene

LANDMARK_CATEGORIES: tuple[str, ...] = (
    "table", "chair", "bed", "sofa", "armchair", "coffee_table", "nightstand", "wardrobe",
    "dresser", "desk", "bookshelf", "counter", "stove", "fridge", "sink", "toilet", "bathtub",
    "mirror", "tv_stand", "tv", "cabinet", "plant", "lamp",
)
STAIR_CATEGORIES: tuple[str, ...] = ("stairs", "ramp")


@dataclasses.dataclass
class Instance:
    """One object instance: category, room type (or None), samples (S, 3) and centroid (3,)."""

    index: int
    category: str
    room: str | None
    samples: np.ndarray
    centroid: np.ndarray
    color: str | None  # basic colour name of the median face colour (None when uncoloured)


def color_name(rgb: Sequence[float]) -> str | None:
    """Basic English colour word for an 8-bit sRGB colour (hue/saturation/value rules)."""
    import colorsys

    r, g, b = (float(c) / 255.0 for c in rgb)
    h, sat, v = colorsys.rgb_to_hsv(r, g, b)
    deg = h * 360.0
    if v < 0.22:
        return "black"
    if sat < 0.15:
        return "white" if v > 0.85 else "grey"
    if 15 <= deg < 50:
        if v < 0.7:
            return "brown"
        return "beige" if sat < 0.45 else ("orange" if deg < 40 else "yellow")
    if deg < 15 or deg >= 340:
        return "red"
    if deg < 70:
        return "yellow"
    if deg < 170:
        return "green"
    if deg < 260:
        return "blue"
    return "purple"


class SceneSemantics:
    """Landmark instances, rooms and a ray-casting scene of one mesh, built once per scene."""

    def __init__(self, mesh: SceneMesh, object_samples: int = 12, face_instance: np.ndarray | None = None) -> None:
        """``face_instance``: (M,) object id per face (``NavScene.face_instance``); computed
        with :func:`pipeline.nav.scene.compute_face_instances` when not given."""
        from pipeline.nav.scene import compute_face_instances

        self.mesh = mesh
        self.rooms = list(mesh.rooms)
        self.ray_scene = raycasting_scene(mesh)
        inst = compute_face_instances(mesh) if face_instance is None else np.asarray(face_instance)
        self.face_instance = np.asarray(inst, np.int64)
        centroids = mesh.vertices[mesh.faces].mean(axis=1).astype(np.float64)
        self.instances: list[Instance] = []
        wanted = {i for i, c in enumerate(mesh.categories) if c in LANDMARK_CATEGORIES + STAIR_CATEGORIES}
        ids = np.unique(self.face_instance[np.isin(mesh.face_category, list(wanted)) & (self.face_instance >= 0)]) if wanted else []
        order = np.argsort(self.face_instance, kind="stable")
        sorted_ids = self.face_instance[order]
        for i in ids:
            faces = order[np.searchsorted(sorted_ids, i, "left"):np.searchsorted(sorted_ids, i, "right")]
            cat = mesh.category_name(int(mesh.face_category[faces[0]]))
            pick = faces[np.unique(np.linspace(0, len(faces) - 1, min(object_samples, len(faces))).round().astype(int))]
            rooms = mesh.face_room[faces]
            rooms = rooms[rooms >= 0]
            room = self.room_type(int(np.bincount(rooms).argmax())) if len(rooms) else None
            color = color_name(np.median(mesh.face_color[faces].astype(np.float64), axis=0)) if mesh.face_color.size else None
            self.instances.append(Instance(int(i), cat, room, centroids[pick], centroids[faces].mean(axis=0), color))
        self.landmarks = [inst for inst in self.instances if inst.category in LANDMARK_CATEGORIES]

    @property
    def label_free(self) -> bool:
        """True when the mesh names no landmark object (e.g. an unannotated real mesh)."""
        return not self.landmarks

    def room_type(self, index: int) -> str | None:
        if 0 <= index < len(self.rooms):
            t = self.rooms[index].get("type")
            return str(t) if t else None
        return None

    def floor_under(self, points: np.ndarray) -> tuple[list[str | None], list[int]]:
        """Category name and room index (-1 none) of the face under each foot point (N, 3):
        a ray cast down from 0.3 m above the foot; room falls back to the labels.json bounds."""
        import open3d as o3d

        p = np.asarray(points, np.float64).reshape(-1, 3)
        rays = np.zeros((len(p), 6), np.float32)
        rays[:, :3] = p + [0.0, 0.3, 0.0]
        rays[:, 4] = -1.0
        hit = self.ray_scene.cast_rays(o3d.core.Tensor(rays))
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t) & (t < 1.0) & (prim >= 0) & (prim < self.mesh.num_faces)
        cats: list[str | None] = []
        rooms: list[int] = []
        for k in range(len(p)):
            if ok[k]:
                ci = int(self.mesh.face_category[prim[k]])
                cats.append(self.mesh.categories[ci] if 0 <= ci < len(self.mesh.categories) else None)
                r = int(self.mesh.face_room[prim[k]])
            else:
                cats.append(None)
                r = -1
            rooms.append(r if r >= 0 else self._room_by_bounds(p[k]))
        return cats, rooms

    def _room_by_bounds(self, point: np.ndarray) -> int:
        for i, room in enumerate(self.rooms):
            rects = room.get("rects")
            b = room.get("bounds")
            if not b:
                continue
            if not (float(b[0][1]) - 0.3 <= point[1] <= float(b[1][1])):
                continue
            boxes = rects if rects else [[b[0][0], b[0][2], b[1][0], b[1][2]]]
            for x0, z0, x1, z1 in boxes:
                if x0 <= point[0] <= x1 and z0 <= point[2] <= z1:
                    return i
        return -1

    def visibility(
        self, points: np.ndarray, headings: np.ndarray | None, instances: Sequence[Instance] | None = None, *,
        camera_height: float, max_range: float, fov_deg: float,
    ) -> np.ndarray:
        """(N, I) bool: instance i is visible from foot point n (see the module docstring):
        eye at ``camera_height`` m above the foot, samples within ``max_range`` m horizontally
        and ``fov_deg`` degrees (full angle) around ``headings`` (N,) radians; None looks all
        around."""
        import open3d as o3d

        insts = self.landmarks if instances is None else list(instances)
        p = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.zeros((len(p), len(insts)), bool)
        if not insts or not len(p):
            return out
        eye = p + [0.0, camera_height, 0.0]
        half_fov = math.radians(fov_deg) / 2.0
        ray_list, owner = [], []
        for j, inst in enumerate(insts):
            d = inst.samples[None, :, :] - eye[:, None, :]  # (N, S, 3)
            horiz = np.hypot(d[..., 0], d[..., 2])
            ok = horiz <= max_range
            if headings is not None and half_fov < math.pi - 1e-9:
                ang = direction_to_heading(d[..., 0], d[..., 2])
                rel = np.abs(np.remainder(ang - np.asarray(headings)[:, None] + math.pi, 2 * math.pi) - math.pi)
                ok &= (rel <= half_fov) | (horiz < 0.3)
            n_idx, s_idx = np.nonzero(ok)
            if len(n_idx):
                dd = d[n_idx, s_idx]
                ray_list.append(np.concatenate([eye[n_idx], dd / np.linalg.norm(dd, axis=1, keepdims=True)], axis=1))
                owner.append(np.stack([n_idx, np.full(len(n_idx), j)], axis=1))
        if not ray_list:
            return out
        rays = np.concatenate(ray_list).astype(np.float32)
        own = np.concatenate(owner)
        hit = self.ray_scene.cast_rays(o3d.core.Tensor(rays))
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        valid = (prim >= 0) & (prim < self.mesh.num_faces)
        hit_inst = np.where(valid, self.face_instance[np.where(valid, prim, 0)], -1)
        target = np.array([insts[j].index for j in own[:, 1]])
        seen = hit_inst == target
        out[own[seen, 0], own[seen, 1]] = True
        return out
