"""glTF fixtures written by Blender's own glTF exporter, the way an artist's
file comes out of it. Run headless from the repository's root:

    blender -b --factory-startup --python tests/data/gltf/blender/make_fixtures.py

(Debian's `blender` package, 3.4.1, with its bundled io_scene_gltf2.) Each
fixture is a small mesh with a Principled BSDF whose inputs are wired to
image textures as artists wire them; the exporter turns the node graph into
glTF channels. The values the tests compare against go to expected.json,
computed here from Blender's own data (its mesh, its MikkTSpace tangents,
its UV convention), not by radiant.

Blender is Z-up; its exporter writes glTF's Y-up: (x, y, z) -> (x, z, -y).
"""

import json
import math
import os
import tempfile

import bpy

OUT = os.path.dirname(os.path.abspath(__file__))
TMP = tempfile.mkdtemp()


def to_gltf(v):
    return [v[0], v[2], -v[1]]


def clear():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def image(name, w, h, texel, non_color):
    """A w x h PNG image from texel(i, j) -> 4 bytes, j counted from the
    image's top row (as a PNG file stores it; Blender counts from the
    bottom)."""
    img = bpy.data.images.new(name, w, h, alpha=True)
    if non_color:
        img.colorspace_settings.name = "Non-Color"
    px = []
    for jb in range(h):  # Blender's rows, from the bottom
        for i in range(w):
            px.extend(b / 255.0 for b in texel(i, h - 1 - jb))
    img.pixels = px
    path = os.path.join(TMP, name + ".png")
    img.filepath_raw = path
    img.file_format = "PNG"
    img.save()
    img.reload()
    return img


def principled(name):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    return mat, bsdf


def tex_node(mat, img, interpolation="Linear", extension="REPEAT"):
    n = mat.node_tree.nodes.new("ShaderNodeTexImage")
    n.image = img
    n.interpolation = interpolation
    n.extension = extension
    return n


def plane(name, size=2.0):
    bpy.ops.mesh.primitive_plane_add(size=size)
    obj = bpy.context.active_object
    obj.name = name
    return obj


def export(obj, file, tangents=False):
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.export_scene.gltf(
        filepath=os.path.join(OUT, file),
        export_format="GLB",
        use_selection=True,
        export_tangents=tangents,
        export_yup=True,
        export_cameras=False,
        export_lights=False,
        export_animations=False,
    )


def blender_tangent_frame(obj):
    """The plane's first corner's normal, tangent and bitangent sign, by
    Blender's own MikkTSpace (mesh.calc_tangents), in glTF's axes."""
    me = obj.data
    me.calc_tangents()
    loop = me.loops[0]
    return {
        "normal": to_gltf(list(loop.normal)),
        "tangent": to_gltf(list(loop.tangent)),
        "bitangent_sign": loop.bitangent_sign,
    }


expected = {}

# 1. A normal-mapped plane: every texel is the tangent-space normal tilted
#    by theta towards the tangent (+u). Exported with and without TANGENT.
THETA = math.radians(30.0)
enc = lambda x: round((x + 1.0) * 0.5 * 255.0)
NTEX = [enc(math.sin(THETA)), enc(0.0), enc(math.cos(THETA)), 255]
clear()
obj = plane("normal-plane")
mat, bsdf = principled("normal-mapped")
bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
bsdf.inputs["Roughness"].default_value = 1.0
bsdf.inputs["Metallic"].default_value = 0.0
t = tex_node(mat, image("normal", 4, 4, lambda i, j: NTEX, True))
nm = mat.node_tree.nodes.new("ShaderNodeNormalMap")
nm.inputs["Strength"].default_value = 1.0
mat.node_tree.links.new(t.outputs["Color"], nm.inputs["Color"])
mat.node_tree.links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
obj.data.materials.append(mat)
frame = blender_tangent_frame(obj)
export(obj, "normal-plane.glb", tangents=False)
export(obj, "normal-plane-tangents.glb", tangents=True)
expected["normal-plane"] = {
    "theta_deg": 30.0,
    "texel": NTEX,
    "base_color": 0.8,
    "roughness": 1.0,
    **frame,
}

# 2. A metallic-roughness sphere: one constant texture, G = roughness,
#    B = metallic, wired through Separate RGB as Blender's exporter reads it.
MR = [0, 153, 204, 255]  # roughness 0.6, metallic 0.8
clear()
bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=48, ring_count=24)
obj = bpy.context.active_object
obj.name = "mr-sphere"
bpy.ops.object.shade_smooth()
mat, bsdf = principled("metal-rough")
bsdf.inputs["Base Color"].default_value = (0.9, 0.6, 0.3, 1.0)
t = tex_node(mat, image("metal-rough", 4, 4, lambda i, j: MR, True))
sep = mat.node_tree.nodes.new("ShaderNodeSeparateColor")
mat.node_tree.links.new(t.outputs["Color"], sep.inputs["Color"])
mat.node_tree.links.new(sep.outputs["Green"], bsdf.inputs["Roughness"])
mat.node_tree.links.new(sep.outputs["Blue"], bsdf.inputs["Metallic"])
obj.data.materials.append(mat)
export(obj, "mr-sphere.glb")
expected["mr-sphere"] = {
    "texel": MR,
    "roughness": MR[1] / 255.0,
    "metallic": MR[2] / 255.0,
    "base_color_linear": [0.9, 0.6, 0.3],
}

# 3. An emissive-textured panel: a constant sRGB texture into Emission,
#    strength 5 (written as KHR_materials_emissive_strength).
ETEX = [255, 128, 64, 255]
STRENGTH = 5.0
clear()
obj = plane("emissive-panel")
mat, bsdf = principled("glow")
bsdf.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
t = tex_node(mat, image("glow", 4, 4, lambda i, j: ETEX, False))
mat.node_tree.links.new(t.outputs["Color"], bsdf.inputs["Emission"])
bsdf.inputs["Emission Strength"].default_value = STRENGTH
obj.data.materials.append(mat)
export(obj, "emissive-panel.glb")
srgb = lambda c: c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4
expected["emissive-panel"] = {
    "texel": ETEX,
    "strength": STRENGTH,
    "radiance": [srgb(b / 255.0) * STRENGTH for b in ETEX[:3]],
    "half_side": 1.0,
}

# 4. An alpha-masked leaf card: the left half of its texture is clear,
#    the right half opaque; Blender's Alpha Clip exports alphaMode MASK.
clear()
obj = plane("leaf-card")
mat, bsdf = principled("leaf")
mat.blend_method = "CLIP"
mat.alpha_threshold = 0.5
leaf = lambda i, j: [40, 160, 40, 0 if i < 2 else 255]
t = tex_node(mat, image("leaf", 4, 4, leaf, False), extension="EXTEND")
mat.node_tree.links.new(t.outputs["Color"], bsdf.inputs["Base Color"])
mat.node_tree.links.new(t.outputs["Alpha"], bsdf.inputs["Alpha"])
obj.data.materials.append(mat)
export(obj, "leaf-card.glb")
expected["leaf-card"] = {
    "alpha_cutoff": 0.5,
    "covered_fraction": 0.5,
    # Blender's u runs along +x: the clear half is x < 0.
    "clear_side_x": -1,
    "half_side": 1.0,
}

# 5. A KHR_texture_transform tile: a 4 x 4 texture of distinct colours,
#    nearest filtering, repeated through a Mapping node (scale, offset).
clear()
obj = plane("tile")
mat, bsdf = principled("tile")
colours = {}
def tile_texel(i, j):
    c = [30 + 60 * i, 30 + 60 * j, 200 - 40 * i, 255]
    colours[(i, j)] = c
    return c
img = image("tile", 4, 4, tile_texel, False)
t = tex_node(mat, img, interpolation="Closest", extension="REPEAT")
uv = mat.node_tree.nodes.new("ShaderNodeTexCoord")
mp = mat.node_tree.nodes.new("ShaderNodeMapping")
mp.vector_type = "POINT"
SCALE = (3.0, 2.0)
LOC = (0.125, 0.25)
mp.inputs["Scale"].default_value = (SCALE[0], SCALE[1], 1.0)
mp.inputs["Location"].default_value = (LOC[0], LOC[1], 0.0)
mat.node_tree.links.new(uv.outputs["UV"], mp.inputs["Vector"])
mat.node_tree.links.new(mp.outputs["Vector"], t.inputs["Vector"])
mat.node_tree.links.new(t.outputs["Color"], bsdf.inputs["Base Color"])
obj.data.materials.append(mat)
export(obj, "tile.glb")
# Probes: points of the plane (Blender x, y in [-1, 1], uv = (x+1)/2,
# (y+1)/2 in Blender's v-up convention), the Mapping node applied as
# Blender applies it (scale, then location), and the texel Blender would
# show there, counted from the image's top row.
probes = []
for bx, by in [(-0.67, -0.58), (-0.23, 0.47), (0.31, -0.13), (0.77, 0.71), (0.03, 0.93), (-0.85, 0.13)]:
    u, v = (bx + 1) / 2, (by + 1) / 2
    mu, mv = u * SCALE[0] + LOC[0], v * SCALE[1] + LOC[1]
    # Well inside a texel, so that no convention of rounding decides it.
    for m in (mu * 4, mv * 4):
        assert 0.1 < m - math.floor(m) < 0.9, (bx, by)
    i = math.floor(mu * 4) % 4
    j_bottom = math.floor(mv * 4) % 4
    j = 3 - j_bottom
    probes.append({
        "point": to_gltf([bx, by, 0.0]),
        "texel": [i, j],
        "srgb": colours[(i, j)][:3],
        "linear": [srgb(b / 255.0) for b in colours[(i, j)][:3]],
    })
expected["tile"] = {"probes": probes}

# 6. A model with every channel, to look at: a smooth sphere with a
#    checker base colour, a metallic-roughness gradient, a bumpy normal
#    map, an emissive band, and a masked card beside it.
clear()
bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=64, ring_count=32)
sph = bpy.context.active_object
sph.name = "all-channels"
bpy.ops.object.shade_smooth()
mat, bsdf = principled("all")
N = 64
base = image("all-base", N, N, lambda i, j: [200, 60, 40, 255] if ((i // 8 + j // 8) % 2) else [230, 220, 200, 255], False)
mr = image("all-mr", N, N, lambda i, j: [0, 40 + 3 * i, 255 if j < N // 2 else 0, 255], True)
def bump(i, j):
    x = math.sin(2 * math.pi * i / 8) * 0.5
    y = math.sin(2 * math.pi * j / 8) * 0.5
    l = math.sqrt(x * x + y * y + 1)
    return [enc(x / l), enc(y / l), enc(1 / l), 255]
nrm = image("all-normal", N, N, bump, True)
emi = image("all-emissive", N, N, lambda i, j: [255, 200, 80, 255] if 28 <= j < 36 else [0, 0, 0, 255], False)
tb = tex_node(mat, base)
mat.node_tree.links.new(tb.outputs["Color"], bsdf.inputs["Base Color"])
tm = tex_node(mat, mr)
sep = mat.node_tree.nodes.new("ShaderNodeSeparateColor")
mat.node_tree.links.new(tm.outputs["Color"], sep.inputs["Color"])
mat.node_tree.links.new(sep.outputs["Green"], bsdf.inputs["Roughness"])
mat.node_tree.links.new(sep.outputs["Blue"], bsdf.inputs["Metallic"])
tn = tex_node(mat, nrm)
nm = mat.node_tree.nodes.new("ShaderNodeNormalMap")
mat.node_tree.links.new(tn.outputs["Color"], nm.inputs["Color"])
mat.node_tree.links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
te = tex_node(mat, emi)
mat.node_tree.links.new(te.outputs["Color"], bsdf.inputs["Emission"])
bsdf.inputs["Emission Strength"].default_value = 4.0
sph.data.materials.append(mat)
card = plane("card", size=1.6)
card.location = (1.9, 0.0, 0.0)
card.rotation_euler = (math.radians(90), 0.0, math.radians(-30))
lm, lb = principled("card")
lm.blend_method = "CLIP"
def leafy(i, j):
    x, y = (i + 0.5) / N * 2 - 1, (j + 0.5) / N * 2 - 1
    inside = (x * x) / 0.5 + (y * y) / 0.9 < 1 and abs(x) > 0.04
    return [50, 150, 40, 255 if inside else 0]
lt = tex_node(lm, image("card", N, N, leafy, False))
lm.node_tree.links.new(lt.outputs["Color"], lb.inputs["Base Color"])
lm.node_tree.links.new(lt.outputs["Alpha"], lb.inputs["Alpha"])
card.data.materials.append(lm)
bpy.ops.object.select_all(action="DESELECT")
sph.select_set(True)
card.select_set(True)
bpy.ops.export_scene.gltf(
    filepath=os.path.join(OUT, "all-channels.glb"),
    export_format="GLB",
    use_selection=True,
    export_yup=True,
    export_cameras=False,
    export_lights=False,
)

with open(os.path.join(OUT, "expected.json"), "w") as f:
    json.dump(expected, f, indent=2, sort_keys=True)
    f.write("\n")
print("wrote", sorted(os.listdir(OUT)))

# One more file, by another tool: gltf-transform (npm @gltf-transform/cli
# 4.5.1) adds its own MikkTSpace tangents to the plane that has none:
#
#     gltf-transform tangents normal-plane.glb normal-plane-gltf-transform.glb
