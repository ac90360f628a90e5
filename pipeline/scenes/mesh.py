"""The scene mesh every later stage reads: geometry + per-triangle semantics, y-up metres.

On disk a scene is a folder ``data/scenes/<scene_id>/`` holding
    * ``mesh.ply``: binary PLY, float32 vertex positions and vertex colours (viewable anywhere);
    * ``semantics.npz``: ``face_category`` (int16, index into ``categories``, -1 unknown),
      ``face_room`` (int16, index into ``rooms``, -1 none), ``face_color`` (uint8 RGB per face);
    * ``labels.json``: ``{"categories": [...], "rooms": [{"type", "level", "bounds"}...]}``.
Colours are kept per face as well as per vertex so flat-shaded parts stay exact after loading.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from pipeline.io import InputError, atomic_path, write_json

MESH_FILE = "mesh.ply"
SEMANTICS_FILE = "semantics.npz"
LABELS_FILE = "labels.json"
MESH_SUFFIXES = (".glb", ".gltf", ".ply", ".obj")


@dataclasses.dataclass
class SceneMesh:
    """A triangle mesh in the world frame (metres, y up) with per-face labels and colours."""

    vertices: np.ndarray  # (N, 3) float32
    faces: np.ndarray  # (M, 3) int64
    face_category: np.ndarray  # (M,) int16, index into categories, -1 unknown
    face_room: np.ndarray  # (M,) int16, index into rooms, -1 none
    face_color: np.ndarray  # (M, 3) uint8 RGB
    categories: list[str] = dataclasses.field(default_factory=list)
    rooms: list[dict] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        m = len(self.faces)
        self.face_category = np.ascontiguousarray(self.face_category, dtype=np.int16).reshape(m)
        self.face_room = np.ascontiguousarray(self.face_room, dtype=np.int16).reshape(m)
        self.face_color = np.ascontiguousarray(self.face_color, dtype=np.uint8).reshape(m, 3)

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))

    def bounds(self) -> tuple[list[float], list[float]]:
        """Axis-aligned (min, max) corners in metres."""
        return self.vertices.min(axis=0).tolist(), self.vertices.max(axis=0).tolist()

    def face_normals(self) -> np.ndarray:
        """Unit face normals (M, 3) float32 from the vertex winding (zero for degenerate faces)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.maximum(norm, 1e-12)).astype(np.float32)

    def category_name(self, index: int) -> str:
        return self.categories[index] if 0 <= index < len(self.categories) else "unknown"


def vertex_colors_from_faces(mesh: SceneMesh) -> np.ndarray:
    """Per-vertex colour (N, 3) float in [0, 1]: the colour of the last face using the vertex."""
    colors = np.full((len(mesh.vertices), 3), 0.7, dtype=np.float64)
    colors[mesh.faces.reshape(-1)] = np.repeat(mesh.face_color, 3, axis=0) / 255.0
    return colors


def save_scene(mesh: SceneMesh, folder: str | Path) -> None:
    """Write a scene folder atomically (all three files or none)."""
    import open3d as o3d

    folder = Path(folder)
    with atomic_path(folder) as tmp:
        tmp.mkdir(parents=True)
        legacy = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(mesh.vertices.astype(np.float64)),
            o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)),
        )
        legacy.vertex_colors = o3d.utility.Vector3dVector(vertex_colors_from_faces(mesh))
        if not o3d.io.write_triangle_mesh(str(tmp / MESH_FILE), legacy, write_ascii=False, print_progress=False):
            raise OSError(f"could not write {folder / MESH_FILE}")
        with open(tmp / SEMANTICS_FILE, "wb") as fh:
            np.savez_compressed(
                fh, face_category=mesh.face_category, face_room=mesh.face_room, face_color=mesh.face_color
            )
        write_json(tmp / LABELS_FILE, {"categories": mesh.categories, "rooms": mesh.rooms})


def load_scene(folder: str | Path) -> SceneMesh:
    """Read a scene folder written by :func:`save_scene`; missing or bad files raise InputError."""
    import open3d as o3d

    folder = Path(folder)
    mesh_path = folder / MESH_FILE
    if not mesh_path.is_file():
        raise InputError(f"scene mesh not found: {mesh_path}")
    legacy = o3d.io.read_triangle_mesh(str(mesh_path), enable_post_processing=False, print_progress=False)
    vertices = np.asarray(legacy.vertices, dtype=np.float32)
    faces = np.asarray(legacy.triangles, dtype=np.int64)
    if len(faces) == 0:
        raise InputError(f"scene mesh {mesh_path} is empty or unreadable (no triangles)")
    sem_path = folder / SEMANTICS_FILE
    if sem_path.is_file():
        try:
            sem = np.load(sem_path)
            cat, room, color = sem["face_category"], sem["face_room"], sem["face_color"]
        except Exception as exc:  # noqa: BLE001 - any read failure is bad input
            raise InputError(f"{sem_path}: unreadable semantics ({exc})") from exc
        if len(cat) != len(faces):
            raise InputError(f"{sem_path}: face_category has {len(cat)} entries, mesh has {len(faces)} faces")
    else:
        cat = np.full(len(faces), -1, np.int16)
        room = np.full(len(faces), -1, np.int16)
        color = np.full((len(faces), 3), 180, np.uint8)
    labels = {"categories": [], "rooms": []}
    if (folder / LABELS_FILE).is_file():
        labels = json.loads((folder / LABELS_FILE).read_text(encoding="utf-8"))
    return SceneMesh(vertices, faces, cat, room, color, list(labels.get("categories", [])), list(labels.get("rooms", [])))


def up_axis_rotation(up_axis: str) -> np.ndarray:
    """3x3 rotation taking a mesh whose up axis is ``up_axis`` (x|y|z|-x|-y|-z) to y-up.

    For z-up meshes (MP3D/Gazebo convention) this is Habitat's mapping
    (x, y, z) -> (x, z, -y), so a z-up point keeps x and its height becomes y.
    """
    table = {
        "y": np.eye(3),
        "z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float64),
        "-z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64),
        "-y": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64),
        "x": np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=np.float64),
        "-x": np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=np.float64),
    }
    if up_axis not in table:
        raise ValueError(f"up axis must be one of {sorted(table)}, got {up_axis!r}")
    return table[up_axis]


def import_mesh_file(path: str | Path, up_axis: str = "y", scale: float = 1.0) -> SceneMesh:
    """Load a real mesh (.glb/.gltf/.ply/.obj) into a y-up :class:`SceneMesh` in metres.

    Open3D only logs a warning and returns an empty mesh when a file is missing, corrupt or
    unsupported; this function checks and raises :class:`InputError` naming the file instead.
    Vertex colours are kept when the file has them (textures are not baked); semantics are
    unknown (-1).
    """
    import open3d as o3d

    p = Path(path)
    if not p.is_file():
        raise InputError(f"mesh file not found: {p}")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"mesh file {p}: unsupported format {p.suffix!r}; expected one of {MESH_SUFFIXES}")
    if p.stat().st_size == 0:
        raise InputError(f"mesh file {p} is empty (0 bytes)")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        legacy = o3d.io.read_triangle_mesh(str(p), enable_post_processing=False, print_progress=False)
    vertices = np.asarray(legacy.vertices, dtype=np.float64)
    faces = np.asarray(legacy.triangles, dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError(f"mesh file {p} is corrupt, unreadable or has no triangles (Open3D read 0 faces)")
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"mesh file {p} has non-finite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"mesh file {p} has face indices outside the vertex list")
    vertices = (vertices @ up_axis_rotation(up_axis).T) * float(scale)
    if legacy.has_vertex_colors():
        vc = np.asarray(legacy.vertex_colors)
        face_color = (np.clip(vc[faces].mean(axis=1), 0, 1) * 255).astype(np.uint8)
    else:
        face_color = np.full((len(faces), 3), 180, np.uint8)
    m = len(faces)
    return SceneMesh(vertices, faces, np.full(m, -1), np.full(m, -1), face_color, [], [])


def raycasting_scene(mesh: SceneMesh, nthreads: int = 0):
    """An Open3D ``RaycastingScene`` holding the mesh (geometry id 0); built once per mesh."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    return scene
