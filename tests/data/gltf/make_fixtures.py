#!/usr/bin/env python3
"""Makes the glTF fixtures of tests/gltf.rs with tools other than radiant.

    pip install trimesh pygltflib numpy pillow
    python3 tests/data/gltf/make_fixtures.py        # writes next to this file

trimesh builds the meshes, materials and textures and exports them;
pygltflib adds what trimesh does not write (KHR_materials_emissive_strength,
a camera, extensionsRequired, a non-indexed primitive) by editing the JSON.
Expected values that tests compare against (world bounds of each node after
the scene graph, which texel lies where) are computed here, by trimesh and
numpy, and written to *.expected.json, so the renderer is checked against an
independent reading of the file, not against itself.

The sample models (scenes/models/still-life.glb, and showcase.glb for the
bundled scenes/showcase.json) are made here too.
"""

import io
import json
import os
import struct

import numpy as np
import pygltflib
import trimesh
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))


def quad():
    """The square [-1,1]^2 in z=0, facing +z (counter-clockwise from +z)."""
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


def glb_bytes(scene):
    return trimesh.exchange.gltf.export_glb(scene, include_normals=True)


def edit_glb(data, fn):
    g = pygltflib.GLTF2.load_from_bytes(data)
    fn(g)
    return b"".join(g.save_to_bytes())


def read_accessor(g, blob, index):
    acc = g.accessors[index]
    view = g.bufferViews[acc.bufferView]
    n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc.type]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc.componentType]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    count = acc.count * n
    return np.frombuffer(blob, dtype=dtype, count=count, offset=start).reshape(acc.count, n)


def textured():
    # A 4x2 texture (wider than tall, so a transposed lookup shows), sRGB
    # 8-bit, on a quad with a base colour factor that is not 1.
    texels = np.array(
        [
            [[200, 30, 60], [20, 180, 90], [90, 40, 220], [250, 250, 10]],
            [[5, 5, 5], [128, 128, 128], [255, 255, 255], [64, 160, 32]],
        ],
        dtype=np.uint8,
    )
    img = Image.fromarray(texels, "RGB")
    v, f = quad()
    # trimesh's uv has v up (OpenGL); it writes 1 - v, so image row 0 (top)
    # lands at y = +1 and column 0 at x = -1.
    uv = np.stack([(v[:, 0] + 1) / 2, (v[:, 1] + 1) / 2], axis=1)
    mat = trimesh.visual.material.PBRMaterial(
        baseColorTexture=img, baseColorFactor=[0.5, 1.0, 0.8, 1.0], metallicFactor=0.0, roughnessFactor=1.0
    )
    mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)
    data = glb_bytes(trimesh.Scene(mesh))

    # Nearest-texel lookup (trimesh writes no sampler): the pixel footprint
    # of the test camera then cannot blend in a neighbour.
    def nearest(g):
        g.samplers = [pygltflib.Sampler(magFilter=pygltflib.NEAREST, minFilter=pygltflib.NEAREST)]
        g.textures[0].sampler = 0

    data = edit_glb(data, nearest)

    # Read the written uv back to confirm where each texel is.
    g = pygltflib.GLTF2.load_from_bytes(data)
    blob = g.binary_blob()
    prim = g.meshes[0].primitives[0]
    pos = read_accessor(g, blob, prim.attributes.POSITION)
    tex = read_accessor(g, blob, prim.attributes.TEXCOORD_0)
    for p, t in zip(pos, tex):
        assert abs(t[0] - (p[0] + 1) / 2) < 1e-6 and abs(t[1] - (1 - p[1]) / 2) < 1e-6, (p, t)
    factor = g.materials[0].pbrMetallicRoughness.baseColorFactor

    def linear(c):
        c = c / 255.0
        return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)

    probes = []
    h, w = texels.shape[:2]
    for row in range(h):
        for col in range(w):
            u, vv = (col + 0.5) / w, (row + 0.5) / h
            x, y = 2 * u - 1, 1 - 2 * vv
            probes.append(
                {
                    "point": [x, y, 0.0],
                    "texel": texels[row, col].tolist(),
                    "albedo": (linear(texels[row, col].astype(np.float64)) * np.array(factor[:3])).tolist(),
                }
            )
    return data, {"base_color_factor": factor, "probes": probes}


def hierarchy():
    # A root with translation, rotation and scale; children under it with
    # their own transforms; one mirrored (negative determinant); one mesh
    # without indices; and a camera node.
    scene = trimesh.Scene()
    box = trimesh.creation.box(extents=[1.0, 2.0, 0.5])
    qv, qf = quad()
    q = trimesh.Trimesh(qv, qf, process=False)
    root = trimesh.transformations.compose_matrix(
        scale=[2.0, 2.0, 2.0], angles=[0.0, 0.0, np.pi / 2], translate=[10.0, 0.0, -3.0]
    )
    scene.graph.update(frame_to="root", frame_from=scene.graph.base_frame, matrix=root)
    scene.add_geometry(
        box,
        node_name="box",
        geom_name="box",
        parent_node_name="root",
        transform=trimesh.transformations.translation_matrix([1.0, 0.0, 0.0]),
    )
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    mirror[:3, 3] = [0.0, 5.0, 0.0]
    scene.add_geometry(q, node_name="mirrored", geom_name="quad", parent_node_name="root", transform=mirror)
    flat = trimesh.transformations.translation_matrix([0.0, -5.0, 0.0])
    scene.add_geometry(q.copy(), node_name="flat", geom_name="quad_flat", parent_node_name="root", transform=flat)

    expected = {}
    for name in ["box", "mirrored", "flat"]:
        m, geom = scene.graph[name]
        world = trimesh.transform_points(scene.geometry[geom].vertices, m)
        expected[name] = {"min": world.min(axis=0).tolist(), "max": world.max(axis=0).tolist()}
    # Front normal of the quads in world space: the inverse transpose of +z.
    for name in ["mirrored", "flat"]:
        m, _ = scene.graph[name]
        n = np.linalg.inv(m[:3, :3]).T @ np.array([0.0, 0.0, 1.0])
        expected[name]["normal"] = (n / np.linalg.norm(n)).tolist()
        expected[name]["det"] = float(np.linalg.det(m[:3, :3]))

    data = glb_bytes(scene)
    cam_pos = [0.0, 0.0, 30.0]

    def edit(g):
        names = {n.name: i for i, n in enumerate(g.nodes)}
        # The flat quad: drop its indices (and so its normals stay per
        # vertex, triangles in vertex order), after unrolling the vertices.
        mi = g.nodes[names["flat"]].mesh
        prim = g.meshes[mi].primitives[0]
        prim.indices = None
        g.meshes[mi].primitives[0] = prim
        g.cameras.append(
            pygltflib.Camera(
                type="perspective",
                perspective=pygltflib.Perspective(yfov=0.5, aspectRatio=1.5, znear=0.1, zfar=100.0),
            )
        )
        g.nodes.append(pygltflib.Node(name="camera", camera=len(g.cameras) - 1, translation=cam_pos))
        g.scenes[g.scene or 0].nodes.append(len(g.nodes) - 1)

    # Unindexed primitive: give the flat quad six vertices in triangle order.
    flat_mesh = scene.geometry["quad_flat"]
    unrolled = trimesh.Trimesh(flat_mesh.vertices[flat_mesh.faces.reshape(-1)], np.arange(6).reshape(2, 3), process=False)
    scene.geometry["quad_flat"] = unrolled
    data = glb_bytes(scene)
    data = edit_glb(data, edit)
    g = pygltflib.GLTF2.load_from_bytes(data)
    # As a .gltf with the buffer inline (a data: URI).
    g.convert_buffers(pygltflib.BufferFormat.DATAURI)
    text = json.dumps(json.loads(g.gltf_to_json()), indent=1)
    expected["camera"] = {"from": cam_pos, "to": [0.0, 0.0, 29.0], "up": [0.0, 1.0, 0.0], "fov_deg": float(np.degrees(0.5))}
    return text, expected


def emissive():
    v, f = quad()
    mat = trimesh.visual.material.PBRMaterial(
        baseColorFactor=[0.0, 0.0, 0.0, 1.0], emissiveFactor=[1.0, 0.5, 0.25], metallicFactor=0.0
    )
    mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(material=mat), process=False)
    data = glb_bytes(trimesh.Scene(mesh))
    strength = 4.0

    def edit(g):
        g.materials[0].extensions = {"KHR_materials_emissive_strength": {"emissiveStrength": strength}}
        g.extensionsUsed = sorted(set((g.extensionsUsed or []) + ["KHR_materials_emissive_strength"]))

    data = edit_glb(data, edit)
    return data, {"emissive_factor": [1.0, 0.5, 0.25], "emissive_strength": strength}


def draco():
    v, f = quad()
    data = glb_bytes(trimesh.Scene(trimesh.Trimesh(v, f, process=False)))

    def edit(g):
        g.extensionsUsed = ["KHR_draco_mesh_compression"]
        g.extensionsRequired = ["KHR_draco_mesh_compression"]

    return edit_glb(data, edit)


def escape():
    # A .gltf whose buffer points outside its folder.
    v, f = quad()
    data = glb_bytes(trimesh.Scene(trimesh.Trimesh(v, f, process=False)))
    g = pygltflib.GLTF2.load_from_bytes(data)
    blob = g.binary_blob()
    g.convert_buffers(pygltflib.BufferFormat.DATAURI)
    g.buffers[0].uri = "../escape.bin"
    # The buffer's real bytes, for the test that puts it where it may be.
    return json.dumps(json.loads(g.gltf_to_json()), indent=1), blob


def still_life():
    # Several meshes with plain and textured materials, for the showcase.
    rng = np.random.default_rng(7)
    scene = trimesh.Scene()
    checker = np.zeros((64, 64, 3), dtype=np.uint8)
    for i in range(64):
        for j in range(64):
            checker[i, j] = [230, 225, 210] if (i // 8 + j // 8) % 2 == 0 else [40, 60, 110]
    floor_v, floor_f = quad()
    floor_v = floor_v[:, [0, 2, 1]] * [3, 1, 3]
    floor_f = floor_f[:, ::-1]
    uv = np.stack([(floor_v[:, 0] + 3) / 6 * 4, (floor_v[:, 2] + 3) / 6 * 4], axis=1)
    floor = trimesh.Trimesh(
        floor_v,
        floor_f,
        visual=trimesh.visual.TextureVisuals(
            uv=uv, material=trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(checker, "RGB"))
        ),
        process=False,
    )
    scene.add_geometry(floor, node_name="floor")
    colours = [[0.8, 0.2, 0.15, 1], [0.9, 0.75, 0.3, 1], [0.2, 0.5, 0.8, 1]]
    shapes = [
        trimesh.creation.icosphere(subdivisions=3, radius=0.6),
        trimesh.creation.cylinder(radius=0.4, height=1.2, sections=48),
        trimesh.creation.box(extents=[0.9, 0.9, 0.9]),
    ]
    places = [[-1.4, 0.6, 0.3], [0.0, 0.6, -0.6], [1.4, 0.45, 0.4]]
    for k, (m, c, p) in enumerate(zip(shapes, colours, places)):
        if k == 1:
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        if k > 0:
            # Flat faces: vertices of different faces not shared, so the
            # exported normals are the faces' (a box with averaged normals
            # looks like a cushion).
            m.unmerge_vertices()
        m.visual = trimesh.visual.TextureVisuals(
            material=trimesh.visual.material.PBRMaterial(baseColorFactor=c, metallicFactor=0.0, roughnessFactor=0.5)
        )
        t = trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), [0, 1, 0])
        t[:3, 3] = p
        scene.add_geometry(m, node_name=f"object{k}", transform=t)
    return glb_bytes(scene)


def showcase():
    # The bundled showcase's model (scenes/showcase.json): a checker floor, a
    # glass sphere (KHR_materials_transmission + KHR_materials_ior, added by
    # pygltflib), a gold torus, a polished steel box and a rough red capsule.
    scene = trimesh.Scene()
    checker = np.zeros((64, 64, 3), dtype=np.uint8)
    for i in range(64):
        for j in range(64):
            checker[i, j] = [225, 222, 212] if (i // 8 + j // 8) % 2 == 0 else [52, 66, 96]
    floor_v, floor_f = quad()
    floor_v = floor_v[:, [0, 2, 1]] * [4, 1, 4]
    floor_f = floor_f[:, ::-1]
    uv = np.stack([(floor_v[:, 0] + 4) / 8 * 5, (floor_v[:, 2] + 4) / 8 * 5], axis=1)
    floor = trimesh.Trimesh(
        floor_v,
        floor_f,
        visual=trimesh.visual.TextureVisuals(
            uv=uv,
            material=trimesh.visual.material.PBRMaterial(
                name="checker", baseColorTexture=Image.fromarray(checker, "RGB"), metallicFactor=0.0, roughnessFactor=0.7
            ),
        ),
        process=False,
    )
    scene.add_geometry(floor, node_name="floor")
    objects = [
        ("glass", trimesh.creation.icosphere(subdivisions=5, radius=0.62), [0.0, 0.62, 0.2], [1, 1, 1, 1], 0.0, 0.0, False),
        ("gold", trimesh.creation.torus(major_radius=0.5, minor_radius=0.17, major_sections=96, minor_sections=48),
         [-1.45, 0.17, -0.3], [1.0, 0.78, 0.34, 1], 1.0, 0.25, False),
        ("steel", trimesh.creation.box(extents=[0.8, 0.8, 0.8]), [1.5, 0.4, -0.9], [0.78, 0.78, 0.8, 1], 1.0, 0.22, True),
        ("red", trimesh.creation.capsule(height=0.7, radius=0.3, count=[48, 48]), [1.1, 0.3, 1.0], [0.75, 0.12, 0.1, 1], 0.0, 0.45, False),
    ]
    for name, m, place, colour, metallic, rough, flat in objects:
        if name == "gold":
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        if name == "red":
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1]))
        if flat:
            m.unmerge_vertices()
        m.visual = trimesh.visual.TextureVisuals(
            material=trimesh.visual.material.PBRMaterial(
                name=name, baseColorFactor=colour, metallicFactor=metallic, roughnessFactor=rough
            )
        )
        t = trimesh.transformations.rotation_matrix(0.5 if name == "steel" else 0.0, [0, 1, 0])
        t[:3, 3] = place
        scene.add_geometry(m, node_name=name, transform=t)

    def add_glass(g):
        for mat in g.materials:
            if mat.name == "glass":
                mat.extensions = {
                    "KHR_materials_transmission": {"transmissionFactor": 1.0},
                    "KHR_materials_ior": {"ior": 1.5},
                }
        g.extensionsUsed = sorted(set((g.extensionsUsed or []) + ["KHR_materials_transmission", "KHR_materials_ior"]))

    return edit_glb(glb_bytes(scene), add_glass)


def main():
    out = {}
    data, exp = textured()
    out["textured.glb"] = data
    out["textured.expected.json"] = json.dumps(exp, indent=1).encode()
    text, exp = hierarchy()
    out["hierarchy.gltf"] = text.encode()
    out["hierarchy.expected.json"] = json.dumps(exp, indent=1).encode()
    data, exp = emissive()
    out["emissive.glb"] = data
    out["emissive.expected.json"] = json.dumps(exp, indent=1).encode()
    out["draco-required.glb"] = draco()
    text, blob = escape()
    out["escape.gltf"] = text.encode()
    out["escape-quad.bin"] = blob
    for name, data in out.items():
        with open(os.path.join(HERE, name), "wb") as fh:
            fh.write(data)
    models = os.path.join(ROOT, "scenes", "models")
    os.makedirs(models, exist_ok=True)
    with open(os.path.join(models, "still-life.glb"), "wb") as fh:
        fh.write(still_life())
    with open(os.path.join(models, "showcase.glb"), "wb") as fh:
        fh.write(showcase())


if __name__ == "__main__":
    main()
