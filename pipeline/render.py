"""Ray-cast panoramas (12 depth views, optional RGB) of a :class:`SceneMesh` at graph nodes.

Cameras (see ``pipeline/conventions.py``): view k of a node with heading h looks along heading
``h + k * 30 deg`` (clockwise), level, at ``foot + (0, camera_height, 0)``; pinhole with square
pixels, ``hfov`` horizontal field of view, pixel centres at +0.5 (as Open3D's
``create_rays_pinhole``). Ray directions are ``R^T K^-1 [u + 0.5, v + 0.5, 1]`` (not normalised,
camera-z component 1), so the ray parameter of a hit is the camera-plane **z-depth** (Habitat's
depth), not the Euclidean range (range = depth * |direction|).

Depth rule: a hit with z-depth in ``[0, max_depth]`` is clipped to ``[min_depth, max_depth]``;
a miss or a hit beyond ``max_depth`` is **0** ("no hit", like Habitat's holes). float32 metres.

RGB: per-face colour (``SceneMesh.face_color``) times ``ambient + diffuse * |n . L| +
headlight * |n . v|`` (L a fixed sun direction, v the unit view ray; two-sided), clipped to
[0, 255]; misses are black. The ray directions of the 12 views are computed once per embodiment
for heading 0 and rotated about +y per node heading; one ``RaycastingScene`` serves all nodes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pipeline.conventions import NUM_VIEWS, VIEW_STEP, pinhole_intrinsics, world_to_camera_extrinsic
from pipeline.params import Embodiment
from pipeline.scenes.mesh import SceneMesh, raycasting_scene


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """Renderer settings. ``nthreads`` is passed to Open3D (0 = all cores)."""

    nthreads: int = 0
    rgb: bool = True
    ambient: float = 0.35  # fraction of the face colour lit regardless of orientation
    diffuse: float = 0.4  # Lambert term weight for the sun direction
    headlight: float = 0.35  # weight of |n . view| so faces seen head-on are brighter
    sun_direction: tuple[float, float, float] = (0.3, 1.0, 0.5)  # towards the light, world

    def validate(self) -> None:
        if self.nthreads < 0:
            raise ValueError(f"nthreads must be >= 0, got {self.nthreads}")
        for k in ("ambient", "diffuse", "headlight"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)}")


@dataclasses.dataclass
class Panorama:
    """One node's views: ``depth`` (12, H, W) float32 z-depth metres (0 = no hit) and ``rgb``
    (12, h, w, 3) uint8 or None."""

    depth: np.ndarray
    rgb: np.ndarray | None = None


def view_ray_directions(width: int, height: int, hfov_deg: float, heading: float = 0.0) -> np.ndarray:
    """(12, H, W, 3) float32 world ray directions of the 12 views of a node at ``heading``.

    Direction = ``R^T K^-1 [u+0.5, v+0.5, 1]``: its component along the view's forward axis is 1,
    so ray parameter = z-depth (identical to Open3D's ``create_rays_pinhole``).
    """
    k_inv = np.linalg.inv(pinhole_intrinsics(width, height, hfov_deg))
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)  # (H, W, 3)
    cam = pix @ k_inv.T  # camera frame (x right, y down, z forward)
    out = np.empty((NUM_VIEWS, height, width, 3), np.float32)
    for k in range(NUM_VIEWS):
        rot = world_to_camera_extrinsic(np.zeros(3), heading + k * VIEW_STEP)[:3, :3]
        out[k] = cam @ rot  # R^T applied to row vectors
    return out


def rotate_about_up(directions: np.ndarray, heading: float) -> np.ndarray:
    """Rotate world vectors (..., 3) so that heading 0 maps to ``heading`` (clockwise from above)."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], np.float32)  # columns = images of axes
    # x' = x c - z s, z' = x s + z c  (forward (0,0,1) -> (-sin h, 0, cos h))
    return directions @ rot


class _RayBundle:
    """Preallocated (12, H, W, 6) float32 rays for one resolution; origins change per node."""

    def __init__(self, width: int, height: int, hfov_deg: float) -> None:
        self.base = view_ray_directions(width, height, hfov_deg, 0.0)
        self.rays = np.empty(self.base.shape[:-1] + (6,), np.float32)
        self.rays[..., 3:] = self.base
        self.heading = 0.0
        self.inv_norm = (1.0 / np.linalg.norm(self.base, axis=-1)).astype(np.float32)

    def set_pose(self, origin: np.ndarray, heading: float) -> np.ndarray:
        if heading != self.heading:
            self.rays[..., 3:] = self.base if heading == 0.0 else rotate_about_up(self.base, heading)
            self.heading = heading
        self.rays[..., :3] = np.asarray(origin, np.float32)
        return self.rays


def depth_from_hits(t_hit: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    """Apply the depth rule to ray parameters (z-depth, inf on miss): see the module docstring."""
    t = np.asarray(t_hit, np.float32)
    hit = np.isfinite(t) & (t <= max_depth)
    return np.where(hit, np.clip(t, min_depth, max_depth), np.float32(0.0)).astype(np.float32)


class PanoramaRenderer:
    """Render panoramas of one mesh for one embodiment. Build once, call :meth:`render` per node."""

    def __init__(self, mesh: SceneMesh, embodiment: Embodiment, config: RenderConfig = RenderConfig()) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.mesh = mesh
        self.embodiment = embodiment
        self.config = config
        self.scene = raycasting_scene(mesh, nthreads=config.nthreads)
        e = embodiment
        self.depth_rays = _RayBundle(e.depth_width, e.depth_height, e.hfov)
        self.rgb_rays = _RayBundle(e.rgb_width, e.rgb_height, e.hfov) if config.rgb else None
        sun = np.asarray(config.sun_direction, np.float32)
        self._sun = sun / np.linalg.norm(sun)
        self._face_color = mesh.face_color.astype(np.float32)

    @property
    def intrinsics(self) -> np.ndarray:
        """3x3 depth-camera intrinsic matrix (pixels)."""
        e = self.embodiment
        return pinhole_intrinsics(e.depth_width, e.depth_height, e.hfov)

    def camera_origin(self, foot: np.ndarray) -> np.ndarray:
        """World camera centre (3,) above a foot position."""
        return np.asarray(foot, np.float64) + np.array([0.0, self.embodiment.camera_height, 0.0])

    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """Cast (..., 6) float32 rays; returns numpy ``t_hit``, ``primitive_ids``, ``primitive_normals``."""
        tensor = self._o3d.core.Tensor.from_numpy(rays)
        ans = self.scene.cast_rays(tensor, nthreads=self.config.nthreads)
        return {k: ans[k].numpy() for k in ("t_hit", "primitive_ids", "primitive_normals")}

    def render_depth(self, foot: np.ndarray, heading: float) -> np.ndarray:
        """(12, H, W) float32 z-depth metres, 0 = no hit within max_depth."""
        rays = self.depth_rays.set_pose(self.camera_origin(foot), float(heading))
        t = self.cast(rays)["t_hit"]
        return depth_from_hits(t, self.embodiment.min_depth, self.embodiment.max_depth)

    def render_rgb(self, foot: np.ndarray, heading: float) -> np.ndarray:
        """(12, h, w, 3) uint8 shaded RGB views (misses and hits beyond max_depth black)."""
        bundle = self.rgb_rays or _RayBundle(self.embodiment.rgb_width, self.embodiment.rgb_height, self.embodiment.hfov)
        rays = bundle.set_pose(self.camera_origin(foot), float(heading))
        ans = self.cast(rays)
        return shade(
            ans["t_hit"], ans["primitive_ids"], ans["primitive_normals"], rays[..., 3:] * bundle.inv_norm[..., None],
            self._face_color, self._sun, self.config, self.embodiment.max_depth,
        )

    def render(self, foot: np.ndarray, heading: float = 0.0) -> Panorama:
        """Depth (and RGB when ``config.rgb``) panorama at a node."""
        depth = self.render_depth(foot, heading)
        rgb = self.render_rgb(foot, heading) if self.config.rgb else None
        return Panorama(depth, rgb)


def shade(
    t_hit: np.ndarray,
    primitive_ids: np.ndarray,
    normals: np.ndarray,
    unit_dirs: np.ndarray,
    face_color: np.ndarray,
    sun: np.ndarray,
    config: RenderConfig,
    max_depth: float,
) -> np.ndarray:
    """uint8 (..., 3) colours: face colour x (ambient + diffuse |n.sun| + headlight |n.view|)."""
    hit = np.isfinite(t_hit) & (t_hit <= max_depth)
    ids = np.where(hit, primitive_ids, 0).astype(np.int64)
    n = normals.astype(np.float32)
    light = (
        config.ambient
        + config.diffuse * np.abs(n @ sun)
        + config.headlight * np.abs(np.einsum("...i,...i->...", n, unit_dirs))
    )
    col = face_color[ids] * (light * hit)[..., None]
    return np.clip(col, 0.0, 255.0).astype(np.uint8)
