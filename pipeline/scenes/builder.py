"""Build a :class:`SceneMesh` from labelled primitives (boxes, prisms, stairs, ramps).

All sizes in metres in the y-up world frame. Every part carries a category name, a room index
and an RGB colour; faces are wound counter-clockwise seen from outside (normals point out).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.scenes.mesh import SceneMesh

# The 12 triangles of a unit box [0,1]^3, outward-facing.
_BOX_CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64
)
_BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # z = 0 (normal -z)
        [4, 5, 6], [4, 6, 7],  # z = 1 (+z)
        [0, 1, 5], [0, 5, 4],  # y = 0 (-y)
        [3, 7, 6], [3, 6, 2],  # y = 1 (+y)
        [0, 4, 7], [0, 7, 3],  # x = 0 (-x)
        [1, 2, 6], [1, 6, 5],  # x = 1 (+x)
    ],
    dtype=np.int64,
)


class MeshBuilder:
    """Accumulates labelled triangles; :meth:`build` returns the finished :class:`SceneMesh`."""

    def __init__(self) -> None:
        self._vertices: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._cat: list[np.ndarray] = []
        self._room: list[np.ndarray] = []
        self._color: list[np.ndarray] = []
        self._count = 0
        self.categories: list[str] = []
        self.rooms: list[dict] = []

    def category_id(self, name: str) -> int:
        if name not in self.categories:
            self.categories.append(name)
        return self.categories.index(name)

    def add_room(self, info: dict) -> int:
        """Register a room (``{"type": ..., "level": ..., "bounds": ...}``); returns its index."""
        self.rooms.append(dict(info))
        return len(self.rooms) - 1

    def add_triangles(
        self, vertices: np.ndarray, faces: np.ndarray, category: str, color: tuple[int, int, int], room: int = -1
    ) -> None:
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self._vertices.append(v)
        self._faces.append(f + self._count)
        self._count += len(v)
        m = len(f)
        self._cat.append(np.full(m, self.category_id(category), np.int16))
        self._room.append(np.full(m, room, np.int16))
        self._color.append(np.tile(np.asarray(color, np.uint8), (m, 1)))

    def add_box(
        self,
        lo: tuple[float, float, float],
        hi: tuple[float, float, float],
        category: str,
        color: tuple[int, int, int],
        room: int = -1,
        yaw: float = 0.0,
        pivot: tuple[float, float] | None = None,
    ) -> None:
        """Axis-aligned box from corner ``lo`` to ``hi``, optionally turned by ``yaw`` radians
        (counter-clockwise seen from above, about the vertical axis through ``pivot`` (x, z),
        default the box centre)."""
        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        if np.any(hi_a - lo_a <= 0):
            return
        v = lo_a + _BOX_CORNERS * (hi_a - lo_a)
        if yaw:
            px, pz = pivot if pivot is not None else ((lo_a[0] + hi_a[0]) / 2, (lo_a[2] + hi_a[2]) / 2)
            c, s = math.cos(yaw), math.sin(yaw)
            x, z = v[:, 0] - px, v[:, 2] - pz
            v[:, 0], v[:, 2] = px + c * x + s * z, pz - s * x + c * z
        self.add_triangles(v, _BOX_FACES, category, color, room)

    def add_prism(
        self,
        center_xz: tuple[float, float],
        radius: float,
        y0: float,
        y1: float,
        category: str,
        color: tuple[int, int, int],
        room: int = -1,
        sides: int = 12,
        radius_top: float | None = None,
    ) -> None:
        """Closed vertical prism (cylinder / cone frustum approximation) between heights y0 < y1."""
        rt = radius if radius_top is None else radius_top
        ang = np.arange(sides) * 2 * math.pi / sides
        cx, cz = center_xz
        bottom = np.stack([cx + radius * np.cos(ang), np.full(sides, y0), cz + radius * np.sin(ang)], 1)
        top = np.stack([cx + rt * np.cos(ang), np.full(sides, y1), cz + rt * np.sin(ang)], 1)
        v = np.concatenate([bottom, top, [[cx, y0, cz], [cx, y1, cz]]])
        faces = []
        for i in range(sides):
            j = (i + 1) % sides
            faces += [[i, sides + j, j], [i, sides + i, sides + j]]  # side walls, outward
            faces += [[2 * sides, i, j]]  # bottom (-y)
            faces += [[2 * sides + 1, sides + j, sides + i]]  # top (+y)
        self.add_triangles(v, np.array(faces), category, color, room)

    def add_stairs(
        self,
        start: tuple[float, float, float],
        direction: float,
        width: float,
        rise: float,
        run: float,
        steps: int,
        category: str = "stairs",
        color: tuple[int, int, int] = (150, 120, 90),
        room: int = -1,
    ) -> None:
        """Solid straight staircase: ``steps`` blocks of ``rise`` x ``run`` climbing from ``start``
        (x, y, z of the bottom front-left corner) along axis ``direction``: 0 = +x, 1 = +z."""
        x0, y0, z0 = start
        for k in range(steps):
            top = y0 + rise * (k + 1)
            if direction == 0:
                self.add_box((x0 + run * k, y0, z0), (x0 + run * (k + 1), top, z0 + width), category, color, room)
            else:
                self.add_box((x0, y0, z0 + run * k), (x0 + width, top, z0 + run * (k + 1)), category, color, room)

    def add_ramp(
        self,
        start: tuple[float, float, float],
        direction: int,
        width: float,
        length: float,
        rise: float,
        category: str = "ramp",
        color: tuple[int, int, int] = (140, 140, 150),
        room: int = -1,
    ) -> None:
        """Solid wedge rising by ``rise`` over ``length`` from ``start`` along +x (0) or +z (1)."""
        x0, y0, z0 = start
        if direction == 0:
            p = [(x0, y0, z0), (x0 + length, y0, z0), (x0 + length, y0 + rise, z0),
                 (x0, y0, z0 + width), (x0 + length, y0, z0 + width), (x0 + length, y0 + rise, z0 + width)]
        else:
            p = [(x0, y0, z0), (x0, y0, z0 + length), (x0, y0 + rise, z0 + length),
                 (x0 + width, y0, z0), (x0 + width, y0, z0 + length), (x0 + width, y0 + rise, z0 + length)]
        faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [0, 3, 5], [0, 5, 2]]
        v = np.array(p, float)
        faces_arr = np.array(faces)
        # Fix winding so every normal points away from the wedge centroid.
        c = v.mean(0)
        tri = v[faces_arr]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        flip = np.einsum("ij,ij->i", n, tri.mean(1) - c) < 0
        faces_arr[flip] = faces_arr[flip][:, ::-1]
        self.add_triangles(v, faces_arr, category, color, room)

    def build(self) -> SceneMesh:
        if not self._faces:
            raise ValueError("MeshBuilder.build: no triangles were added")
        return SceneMesh(
            np.concatenate(self._vertices),
            np.concatenate(self._faces),
            np.concatenate(self._cat),
            np.concatenate(self._room),
            np.concatenate(self._color),
            list(self.categories),
            list(self.rooms),
        )

    def add_wedge(
        self,
        lo_xz: tuple[float, float],
        hi_xz: tuple[float, float],
        y0: float,
        rise: float,
        up: int,
        category: str = "ramp",
        color: tuple[int, int, int] = (140, 140, 150),
        room: int = -1,
    ) -> None:
        """Solid wedge over the footprint ``[x0,x1] x [z0,z1]`` whose top rises linearly from
        ``y0`` to ``y0 + rise`` in direction ``up``: 0 = +x, 1 = +z, 2 = -x, 3 = -z."""
        (x0, z0), (x1, z1) = lo_xz, hi_xz
        if x1 <= x0 or z1 <= z0 or rise <= 0:
            return
        if up in (0, 2):
            start, length = ((x0, y0, z0), x1 - x0)
            self.add_ramp(start, 0, z1 - z0, length, rise, category, color, room)
            if up == 2:  # mirror the last wedge about the footprint centre line x = (x0+x1)/2
                self._mirror_last(axis=0, about=(x0 + x1) / 2)
        else:
            self.add_ramp((x0, y0, z0), 1, x1 - x0, z1 - z0, rise, category, color, room)
            if up == 3:
                self._mirror_last(axis=2, about=(z0 + z1) / 2)

    def _mirror_last(self, axis: int, about: float) -> None:
        """Reflect the most recently added part across the plane ``coord[axis] = about``,
        reversing its winding so normals still point outwards."""
        v = self._vertices[-1].copy()
        v[:, axis] = 2 * about - v[:, axis]
        self._vertices[-1] = v
        self._faces[-1] = self._faces[-1][:, ::-1].copy()
