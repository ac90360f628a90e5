"""Object labels for real meshes: per-face categories from names in the file or beside it.

Supported sources, tried in this order (:func:`label_faces`):

* **HM3D** ``<stem>.semantic.txt`` beside ``<stem>.glb`` with the semantic mesh
  ``<stem>.semantic.glb``: lines ``id,HEXCOLOR,"name",region`` after a header line; each
  triangle of the semantic mesh takes the object whose colour its vertex colours (``COLOR_0``)
  carry. (HM3D semantic meshes that store the colours in a texture are not supported.)
* **MP3D** ``<stem>.house`` beside the mesh (Habitat's MP3D layout; ``ASCII 1.1``): each face
  whose centroid lies inside an object's oriented box (``O`` lines, category from the ``C``
  line's raw name, else its mpcat40 name; the smallest box wins) takes that category, and each
  upward-facing face inside a region's box (``R`` lines, MP3D region codes -> room types) takes
  that room, which also fills ``rooms`` (type, level, bounds). ``.house`` coordinates are MP3D's
  z-up frame: the world is that frame turned y-up (Habitat's mapping) times ``scale``.
* **Labelled glTF/GLB**: node or mesh names such as ``sofa_01``, ``Bed_02``, ``Kitchen Fridge``,
  ``coffeeTable.003``; a node without a usable name inherits its parent's label.

Names are normalised to :data:`pipeline.scenes.semantics.CATEGORIES` by
:func:`normalise_label` (lower case, split at separators, digits and camelCase; the head noun,
i.e. the last word once part words such as ``leg`` or ``mesh`` are dropped, as the longest
matching phrase; synonyms such as couch -> sofa, refrigerator -> fridge); names that match no
category (``Cube.006``, ``aws_PortraitE_01_collision``) give no label. Each labelled triangle
of the source is matched to the imported mesh's triangle with the nearest centroid (both in
the imported y-up frame, within ``max_match`` metres), so the labels survive the importer's
own triangle order.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io import InputError
from pipeline.scenes.mesh import SceneMesh, up_axis_rotation
from pipeline.scenes.semantics import CATEGORIES

# Names seen in MP3D/HM3D/asset libraries -> our categories.
SYNONYMS: dict[str, str] = {
    "couch": "sofa", "settee": "sofa", "sectional": "sofa", "loveseat": "sofa",
    "refrigerator": "fridge", "freezer": "fridge", "oven": "stove", "cooktop": "stove", "range": "stove",
    "bookcase": "bookshelf", "shelf": "bookshelf", "shelves": "bookshelf", "shelving": "bookshelf",
    "closet": "wardrobe", "armoire": "wardrobe", "drawers": "dresser", "chest of drawers": "dresser",
    "bedside table": "nightstand", "night stand": "nightstand", "nightstand": "nightstand",
    "television": "tv", "tv monitor": "tv", "monitor": "tv", "tv stand": "tv_stand", "tv cabinet": "tv_stand",
    "media console": "tv_stand", "coffee table": "coffee_table", "side table": "table", "dining table": "table",
    "end table": "table", "office chair": "chair", "stool": "chair", "easy chair": "armchair",
    "recliner": "armchair", "bath": "bathtub", "tub": "bathtub", "shower": "bathtub", "wc": "toilet",
    "washbasin": "sink", "basin": "sink", "cupboard": "cabinet", "sideboard": "cabinet", "kitchen cabinet": "cabinet",
    "worktop": "counter", "kitchen counter": "counter", "potted plant": "plant", "flower": "plant",
    "floor lamp": "lamp", "light": "lamp", "stair": "stairs", "staircase": "stairs", "steps": "stairs",
    "doorframe": "door_frame", "door frame": "door_frame", "carpet": "rug", "mat": "rug", "bed frame": "bed",
}
_CATEGORY_PHRASES = {c.replace("_", " "): c for c in CATEGORIES}
_CAMEL = re.compile(r"(?<=[a-z])(?=[A-Z])")


def _words(name: str) -> list[str]:
    text = _CAMEL.sub(" ", name)
    return [w for w in re.split(r"[^a-z]+", text.lower()) if w]


# Trailing words that name a part, a mesh variant or an export artefact, not the object.
PART_WORDS = frozenset({
    "leg", "legs", "cushion", "cushions", "top", "base", "frame", "handle", "part", "parts", "mesh", "geo",
    "geometry", "lod", "collision", "lib", "obj", "model", "low", "high", "poly", "group", "grp", "node",
    "instance", "inst", "primitive", "shape", "body", "main", "material", "mat", "default", "final",
})


def normalise_label(name: str | None) -> str | None:
    """A category of :data:`CATEGORIES` for an object name, or None (see the module docstring).

    The object is the name's head noun: the last word after dropping trailing part words
    (``sofa_cushion_02`` -> sofa, ``Kitchen_Fridge.002`` -> fridge, ``wall clock`` -> None),
    matched as the longest phrase ending there (``coffeeTable`` -> coffee_table), singular or
    plural, directly or through :data:`SYNONYMS`.
    """
    if not name:
        return None
    words = _words(name)
    stripped = list(words)
    while len(stripped) > 1 and stripped[-1] in PART_WORDS:
        stripped.pop()
    for ws in (words, stripped):  # "door_frame" is a category before "frame" is a part word
        for n in (3, 2, 1):
            if len(ws) < n:
                continue
            phrase = " ".join(ws[-n:])
            for cand in (phrase, phrase[:-1] if phrase.endswith("s") else None):
                cat = (_CATEGORY_PHRASES.get(cand) or SYNONYMS.get(cand)) if cand else None
                if cat is not None:
                    return cat
    return None


# ----------------------------------------------------------------------------- glTF reading

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor(gltf: Any, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = np.dtype(_COMPONENT[acc.componentType])
    width = _WIDTH[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    stride = view.byteStride or dtype.itemsize * width
    raw = np.frombuffer(blob, dtype=np.uint8, count=stride * (acc.count - 1) + dtype.itemsize * width, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(acc.count, dtype.itemsize * width), strides=(stride, 1))
    out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width)
    if acc.normalized and dtype.kind in "iu":
        out = out.astype(np.float64) / np.iinfo(dtype).max
    return out


def _node_matrix(node: Any) -> np.ndarray:
    if node.matrix:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T  # column-major
    t = np.eye(4)
    if node.translation:
        t[:3, 3] = node.translation
    r = np.eye(4)
    if node.rotation:
        x, y, z, w = node.rotation
        r[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    s = np.eye(4)
    if node.scale:
        s[0, 0], s[1, 1], s[2, 2] = node.scale
    return t @ r @ s


def gltf_triangles(path: str | Path, with_colors: bool = False) -> list[dict]:
    """Triangles of every mesh node of a .glb/.gltf scene, in world coordinates of the file:
    one dict per primitive ``{"node", "name" (node name), "mesh_name", "label" (normalised, with
    parent inheritance), "centroids" (T, 3), "colors" (T, 3) uint8 or None}``."""
    import pygltflib

    p = Path(path)
    try:
        gltf = pygltflib.GLTF2().load(str(p))
    except Exception as exc:  # noqa: BLE001 - any parse failure is bad input
        raise InputError(f"{p}: not a readable glTF/GLB file ({exc})") from exc
    blob = gltf.binary_blob()
    if blob is None and gltf.buffers and gltf.buffers[0].uri:
        uri = gltf.buffers[0].uri
        blob = gltf.decode_data_uri(uri) if uri.startswith("data:") else (p.parent / uri).read_bytes()
    out: list[dict] = []
    if not gltf.nodes or blob is None:
        return out
    roots = gltf.scenes[gltf.scene or 0].nodes if gltf.scenes else list(range(len(gltf.nodes)))
    stack = [(int(i), np.eye(4), None) for i in roots]
    while stack:
        idx, parent_m, parent_label = stack.pop()
        node = gltf.nodes[idx]
        m = parent_m @ _node_matrix(node)
        mesh = gltf.meshes[node.mesh] if node.mesh is not None else None
        label = normalise_label(node.name) or (normalise_label(mesh.name) if mesh is not None else None) or parent_label
        if mesh is not None:
            for prim in mesh.primitives:
                if prim.mode not in (None, 4) or prim.attributes.POSITION is None:
                    continue
                pos = _accessor(gltf, blob, prim.attributes.POSITION).astype(np.float64)
                idx_arr = (_accessor(gltf, blob, prim.indices).reshape(-1) if prim.indices is not None
                           else np.arange(len(pos))).astype(np.int64)
                tri = idx_arr[: len(idx_arr) // 3 * 3].reshape(-1, 3)
                world = pos @ m[:3, :3].T + m[:3, 3]
                colors = None
                if with_colors and prim.attributes.COLOR_0 is not None:
                    c = _accessor(gltf, blob, prim.attributes.COLOR_0)[:, :3]
                    c = np.round(c * 255) if c.dtype.kind == "f" else c
                    colors = np.clip(c, 0, 255).astype(np.uint8)[tri[:, 0]]
                out.append({"node": idx, "name": node.name, "mesh_name": mesh.name, "label": label,
                            "centroids": world[tri].mean(axis=1), "colors": colors})
        for child in node.children or []:
            stack.append((int(child), m, label))
    return out


# ----------------------------------------------------------------------------- HM3D annotations


def read_hm3d_semantic_txt(path: str | Path) -> dict[str, str]:
    """HM3D ``*.semantic.txt``: hex colour (upper case, 6 digits) -> object name."""
    p = Path(path)
    out: dict[str, str] = {}
    for i, line in enumerate(p.read_text(encoding="utf-8").splitlines()):
        if i == 0 and not line[:1].isdigit():
            continue  # header
        if not line.strip():
            continue
        m = re.match(r'\s*\d+\s*,\s*([0-9A-Fa-f]{6})\s*,\s*"([^"]*)"', line)
        if not m:
            raise InputError(f"{p}: line {i + 1}: expected id,HEXCOLOR,\"name\",region, got {line[:60]!r}")
        out[m.group(1).upper()] = m.group(2)
    return out


def _hm3d_triangles(glb: Path, txt: Path) -> list[dict]:
    names = read_hm3d_semantic_txt(txt)
    out = []
    for prim in gltf_triangles(glb, with_colors=True):
        if prim["colors"] is None:
            continue
        hexes = np.array(["%02X%02X%02X" % tuple(c) for c in prim["colors"]])
        for h in np.unique(hexes):
            sel = hexes == h
            out.append({"node": h, "name": names.get(h), "label": normalise_label(names.get(h)),
                        "centroids": prim["centroids"][sel], "colors": None})
    return out


# ----------------------------------------------------------------------------- MP3D .house

# MP3D region label codes (Matterport3D data organisation) -> room types; None: not a room.
MP3D_REGIONS: dict[str, str | None] = {
    "a": "bathroom", "b": "bedroom", "c": "closet", "d": "dining_room", "e": "entryway", "f": "living_room",
    "g": "garage", "h": "hallway", "i": "library", "j": "laundry_room", "k": "kitchen", "l": "living_room",
    "m": "meeting_room", "n": "living_room", "o": "office", "p": "porch", "r": "rec_room", "s": "stairwell",
    "t": "bathroom", "u": "utility_room", "v": "tv_room", "w": "gym", "x": None, "y": "balcony", "z": None,
    "B": "bar", "C": "classroom", "D": "dining_room", "S": "spa", "Z": None, "-": None,
}


def read_mp3d_house(path: str | Path) -> tuple[list[dict], list[dict]]:
    """Objects ``{"name", "category", "center" (3,), "axes" (3, 3) rows, "radii" (3,)}`` and
    regions ``{"type", "level", "lo" (3,), "hi" (3,)}`` of an MP3D ``.house`` file, in its
    z-up frame (metres)."""
    p = Path(path)
    lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    if not lines or lines[0].strip() != "ASCII 1.1":
        raise InputError(f"{p}: not an MP3D house file (first line must be 'ASCII 1.1')")
    cats: dict[int, tuple[str, str]] = {}
    objects, regions = [], []
    try:
        for n, line in enumerate(lines[1:], start=2):
            t = line.split()
            if not t:
                continue
            if t[0] == "C":
                cats[int(t[1])] = (t[3].replace("#", " "), t[5].replace("#", " "))
            elif t[0] == "R":
                v = [float(x) for x in t[9:15]]
                regions.append({"type": MP3D_REGIONS.get(t[5][:1]), "level": int(t[2]),
                                "lo": np.array(v[:3]), "hi": np.array(v[3:])})
            elif t[0] == "O":
                raw, mpcat = cats.get(int(t[3]), ("", ""))
                a0 = np.array([float(x) for x in t[7:10]])
                a1 = np.array([float(x) for x in t[10:13]])
                objects.append({"name": raw or mpcat, "category": normalise_label(raw) or normalise_label(mpcat),
                                "center": np.array([float(x) for x in t[4:7]]),
                                "axes": np.stack([a0, a1, np.cross(a0, a1)]),
                                "radii": np.array([float(x) for x in t[13:16]])})
    except (IndexError, ValueError) as exc:
        raise InputError(f"{p}: line {n}: malformed {line[:1]!r} record ({exc})") from exc
    return objects, regions


def _label_from_house(mesh: SceneMesh, house: Path, scale: float, margin: float = 0.05) -> tuple[SceneMesh, dict]:
    objects, regions = read_mp3d_house(house)
    rot = up_axis_rotation("z")  # MP3D z-up -> y-up, as Habitat maps it
    c = mesh.vertices[mesh.faces].mean(axis=1).astype(np.float64)
    local = (c / float(scale)) @ rot  # world -> house frame (rot is orthonormal)
    categories = list(mesh.categories)
    cat = mesh.face_category.copy()
    best = np.full(mesh.num_faces, np.inf)
    counts: dict[str, int] = {}
    for o in objects:
        if o["category"] is None:
            continue
        d = (local - o["center"]) @ o["axes"].T
        inside = np.all(np.abs(d) <= o["radii"] + margin, axis=1)
        vol = float(np.prod(o["radii"] + margin))
        take = inside & (vol < best) & (mesh.face_category < 0)
        if not take.any():
            continue
        if o["category"] not in categories:
            categories.append(o["category"])
        cat[take] = categories.index(o["category"])
        best[take] = vol
        counts[o["category"]] = counts.get(o["category"], 0) + 1
    rooms, room = list(mesh.rooms), mesh.face_room.copy()
    up = mesh.face_normals()[:, 1] > 0.7
    for r in regions:
        if r["type"] is None:
            continue
        corners = np.stack([r["lo"], r["hi"]]) @ rot.T * float(scale)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        inside = up & (room < 0) & np.all((c >= lo - [0, 0.3, 0]) & (c <= hi), axis=1)
        rooms.append({"type": r["type"], "level": r["level"], "bounds": [lo.tolist(), hi.tolist()]})
        room[inside] = len(rooms) - 1
    out = SceneMesh(mesh.vertices, mesh.faces, cat, room, mesh.face_color, categories, rooms)
    return out, {"source": "mp3d_house", "objects": int(sum(counts.values())), "labelled_faces": int((cat >= 0).sum()),
                 "categories": counts, "rooms": len(rooms)}


# ----------------------------------------------------------------------------- labelling


def label_faces(mesh: SceneMesh, path: str | Path, up_axis: str, scale: float, max_match: float = 0.05) -> tuple[SceneMesh, dict]:
    """``mesh`` (imported from ``path`` with ``up_axis``/``scale``) with ``face_category`` and
    ``categories`` filled from the labels found (see the module docstring), and a summary
    ``{"source": "mp3d_house" | "hm3d_semantic" | "gltf_names" | None, "objects", "labelled_faces",
    "categories"}`` (MP3D also fills ``face_room`` and ``rooms``).
    Faces already labelled and faces without a match keep their value."""
    p = Path(path)
    stem = p.name[: -len(p.suffix)]
    txt, sem_glb = p.with_name(stem + ".semantic.txt"), p.with_name(stem + ".semantic.glb")
    if p.with_name(stem + ".house").is_file():
        return _label_from_house(mesh, p.with_name(stem + ".house"), scale)
    source, prims = None, []
    if txt.is_file() and sem_glb.is_file():
        source, prims = "hm3d_semantic", _hm3d_triangles(sem_glb, txt)
    elif p.suffix.lower() in (".glb", ".gltf"):
        source, prims = "gltf_names", gltf_triangles(p)
    prims = [q for q in prims if q["label"] is not None and len(q["centroids"])]
    summary: dict[str, Any] = {"source": source if prims else None, "objects": len(prims), "labelled_faces": 0, "categories": {}}
    if not prims:
        return mesh, summary
    from scipy.spatial import cKDTree

    rot = up_axis_rotation(up_axis)
    src = np.concatenate([q["centroids"] for q in prims]) @ rot.T * float(scale)
    src_label = np.concatenate([np.full(len(q["centroids"]), k) for k, q in enumerate(prims)])
    tgt = mesh.vertices[mesh.faces].mean(axis=1).astype(np.float64)
    dist, nearest = cKDTree(src).query(tgt, distance_upper_bound=max_match)
    hit = np.isfinite(dist)
    categories = list(mesh.categories)
    cat = mesh.face_category.copy()
    for k, q in enumerate(prims):
        faces = hit & (src_label[np.minimum(nearest, len(src) - 1)] == k)
        if not faces.any():
            continue
        if q["label"] not in categories:
            categories.append(q["label"])
        cat[faces & (cat < 0)] = categories.index(q["label"])
        summary["categories"][q["label"]] = summary["categories"].get(q["label"], 0) + 1
    summary["labelled_faces"] = int((cat >= 0).sum())
    out = SceneMesh(mesh.vertices, mesh.faces, cat, mesh.face_room, mesh.face_color, categories, list(mesh.rooms))
    return out, summary
