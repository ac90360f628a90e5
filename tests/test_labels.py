"""Object labels for real meshes: name normalisation, labelled GLB, HM3D annotations, hospital."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.scenes.importer import import_scene
from pipeline.scenes.labels import normalise_label, read_hm3d_semantic_txt

BOX_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], np.float32)
BOX_F = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.uint32)


@pytest.mark.parametrize("name, expected", [
    ("sofa_01", "sofa"), ("Bed_02", "bed"), ("Couch", "sofa"), ("coffeeTable.003", "coffee_table"),
    ("Kitchen_Fridge.002", "fridge"), ("refrigerator", "fridge"), ("TV stand 1", "tv_stand"),
    ("Chairs", "chair"), ("potted_plant", "plant"), ("Kitchen Cabinet", "cabinet"), ("wall_3", "wall"),
    ("sofa_cushion_02", "sofa"), ("Chair_Leg.001", "chair"), ("wall clock", None), ("bed_frame", "bed"), ("door_frame_01", "door_frame"),
    ("Cube.006", None), ("aws_PortraitE_01_collision-lib", None), ("", None), (None, None),
])
def test_normalise_label(name, expected) -> None:
    assert normalise_label(name) == expected


def _write_glb(path: Path, objects: list[dict], colors: bool = False) -> None:
    """A GLB with one mesh per object: ``{"name", "scale" (3,), "translation" (3,), "parent"?,
    "color"?}``; box vertices are unit cubes scaled in the vertex data, placed by node translation."""
    import pygltflib

    blob = b""
    accessors, views, meshes, nodes = [], [], [], []
    for k, obj in enumerate(objects):
        v = (BOX_V * np.asarray(obj.get("scale", (1, 1, 1)), np.float32)).astype(np.float32)
        parts = [("POSITION", v.tobytes(), pygltflib.FLOAT, "VEC3", len(v))]
        if colors:
            c = np.tile(np.asarray(obj["color"], np.float32) / 255.0, (len(v), 1)).astype(np.float32)
            parts.append(("COLOR_0", c.tobytes(), pygltflib.FLOAT, "VEC3", len(v)))
        parts.append(("indices", BOX_F.tobytes(), pygltflib.UNSIGNED_INT, "SCALAR", BOX_F.size))
        attrs = {}
        ind = None
        for name, data, comp, typ, count in parts:
            views.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data)))
            acc = pygltflib.Accessor(bufferView=len(views) - 1, componentType=comp, count=count, type=typ)
            if name == "POSITION":
                acc.min, acc.max = v.min(0).tolist(), v.max(0).tolist()
            accessors.append(acc)
            blob += data
            if name == "indices":
                ind = len(accessors) - 1
            else:
                attrs[name] = len(accessors) - 1
        meshes.append(pygltflib.Mesh(name=obj.get("mesh_name", f"mesh{k}"),
                                     primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(**attrs), indices=ind)]))
        nodes.append(pygltflib.Node(name=obj["name"], mesh=k, translation=list(map(float, obj.get("translation", (0, 0, 0))))))
    roots = []
    for k, obj in enumerate(objects):
        if "parent" in obj:
            nodes.append(pygltflib.Node(name=obj["parent"], children=[k], translation=[0.0, 0.0, 0.0]))
            roots.append(len(nodes) - 1)
        else:
            roots.append(k)
    gltf = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=roots)], nodes=nodes, meshes=meshes,
                           accessors=accessors, bufferViews=views, buffers=[pygltflib.Buffer(byteLength=len(blob))])
    gltf.set_binary_blob(blob)
    gltf.save_binary(str(path))


OBJECTS = [
    {"name": "Floor", "scale": (8, 0.1, 6), "translation": (0, -0.1, 0)},
    {"name": "sofa_01", "scale": (2, 0.8, 0.9), "translation": (1, 0, 1)},
    {"name": "Cube.004", "scale": (0.5, 0.5, 0.5), "translation": (6, 0, 4)},
    {"name": "mesh_part", "parent": "Bed_02", "scale": (2, 0.6, 1.6), "translation": (4, 0, 1)},
    {"name": "Kitchen_Fridge.002", "scale": (0.7, 1.8, 0.7), "translation": (1, 0, 4.5)},
]


def _category_in(mesh, obj) -> set[str]:
    """Categories of the faces whose centroid lies inside ``obj``'s box (y-up file)."""
    lo = np.asarray(obj.get("translation", (0, 0, 0)), float)
    hi = lo + np.asarray(obj.get("scale", (1, 1, 1)), float)
    c = mesh.vertices[mesh.faces].mean(axis=1)
    inside = np.all((c >= lo - 1e-3) & (c <= hi + 1e-3), axis=1)
    assert inside.sum() == 12
    return {mesh.category_name(int(i)) for i in mesh.face_category[inside]}


def test_labelled_glb_names_reach_the_faces(tmp_path) -> None:
    path = tmp_path / "labelled.glb"
    _write_glb(path, OBJECTS)
    mesh, meta = import_scene(path, "y", 1.0)
    assert meta["labels"]["source"] == "gltf_names"
    assert set(meta["labels"]["categories"]) == {"floor", "sofa", "bed", "fridge"}
    assert _category_in(mesh, OBJECTS[1]) == {"sofa"}  # the box placed by its node translation
    assert _category_in(mesh, OBJECTS[3]) == {"bed"}  # inherited from the parent node "Bed_02"
    assert _category_in(mesh, OBJECTS[4]) == {"fridge"}
    assert _category_in(mesh, OBJECTS[2]) == {"unknown"}  # "Cube.004" stays unlabelled
    assert (mesh.face_category >= 0).sum() == 4 * 12


def test_labels_follow_the_up_axis(tmp_path) -> None:
    """A z-up file: labels are matched after the same rotation the importer applies."""
    path = tmp_path / "zup.glb"
    objs = [dict(o, translation=(o.get("translation", (0, 0, 0))[0], -o.get("translation", (0, 0, 0))[2],
                                 o.get("translation", (0, 0, 0))[1])) for o in OBJECTS[:2]]
    _write_glb(path, objs)
    mesh, meta = import_scene(path, "z", 1.0)
    assert meta["labels"]["labelled_faces"] == 24
    assert {"sofa", "floor"} <= set(meta["labels"]["categories"])


def test_hm3d_semantic_annotations(tmp_path) -> None:
    objs = [dict(o, color=c) for o, c in zip(OBJECTS[:3], [(10, 20, 30), (200, 16, 1), (7, 7, 7)])]
    _write_glb(tmp_path / "scene.glb", objs)
    _write_glb(tmp_path / "scene.semantic.glb", objs, colors=True)
    (tmp_path / "scene.semantic.txt").write_text(
        'HM3D Semantic Annotations\n1,0A141E,"floor",0\n2,C81001,"couch",1\n3,070707,"unknown object",1\n')
    assert read_hm3d_semantic_txt(tmp_path / "scene.semantic.txt")["C81001"] == "couch"
    mesh, meta = import_scene(tmp_path / "scene.glb", "y", 1.0)
    assert meta["labels"]["source"] == "hm3d_semantic"
    assert _category_in(mesh, OBJECTS[1]) == {"sofa"}  # "couch" in the annotation file
    assert _category_in(mesh, OBJECTS[2]) == {"unknown"}  # "unknown object" matches no category


def test_unlabelled_hospital_has_no_labels(shared_data) -> None:
    from pipeline.scenes.labels import gltf_triangles

    path = shared_data / "meshes" / "hospital_two_floors_collision.glb"
    prims = gltf_triangles(path)
    assert [p["name"] for p in prims] == ["aws_PortraitE_01_collision-lib"] and prims[0]["label"] is None
    mesh, meta = import_scene(path, "z", 1.0)
    assert meta["labels"]["source"] is None and meta["labels"]["labelled_faces"] == 0
    assert (mesh.face_category < 0).all() and mesh.num_faces == 55220


def test_mp3d_house_objects_and_regions(tmp_path) -> None:
    """An MP3D .house beside the (y-up, Habitat-frame) GLB: boxes and regions are z-up."""
    from pipeline.scenes.labels import read_mp3d_house

    _write_glb(tmp_path / "scan.glb", OBJECTS[:3])
    # world (x, y, z) = house (x, z, -y): the sofa box [1,3]x[0,0.8]x[1,1.9] has its centre at
    # house (2, -1.45, 0.4), axes house x / y / z with half-sizes 1, 0.45, 0.4
    (tmp_path / "scan.house").write_text(
        "ASCII 1.1\n"
        "H scan house 0 0 0 0 0 2 2 1 0 1  0 0 0 0 0  0 -6 -0.1 8 0 2.5  0 0 0 0 0\n"
        "L 0 1 - 4 -3 0  0 -6 -0.1 8 0 2.5  0 0 0 0 0\n"
        "R 0 0 0 0 l 4 -3 0  0 -6 -0.1 8 0 2.5  2.5 0 0 0 0\n"
        "C 0 1 couch 10 sofa 0 0 0 0 0\n"
        "C 1 2 wall#clock 38 misc 0 0 0 0 0\n"
        "O 0 0 0  2 -1.45 0.4  1 0 0  0 1 0  1 0.45 0.4  0 0 0 0 0 0 0 0\n"
        "O 1 0 1  6.25 -4.25 0.25  1 0 0  0 1 0  0.25 0.25 0.25  0 0 0 0 0 0 0 0\n")
    objects, regions = read_mp3d_house(tmp_path / "scan.house")
    assert [o["category"] for o in objects] == ["sofa", None] and regions[0]["type"] == "living_room"
    mesh, meta = import_scene(tmp_path / "scan.glb", "y", 1.0)
    assert meta["labels"]["source"] == "mp3d_house" and meta["labels"]["categories"] == {"sofa": 1}
    assert _category_in(mesh, OBJECTS[1]) == {"sofa"}
    assert _category_in(mesh, OBJECTS[2]) == {"unknown"}  # "wall clock" is no category of ours
    assert mesh.rooms[0]["type"] == "living_room"
    floor_top = (mesh.face_normals()[:, 1] > 0.7) & (mesh.vertices[mesh.faces].mean(axis=1)[:, 1] > -0.01)
    assert (mesh.face_room[floor_top] == 0).any()
    with pytest.raises(Exception, match="ASCII 1.1"):
        (tmp_path / "bad.house").write_text("not a house\n")
        read_mp3d_house(tmp_path / "bad.house")
