"""A radiant scene (JSON, version 1) as a Mitsuba 3 scene dict.

Used by the anchor benchmarks and to make reference images with an
independent renderer. Covers what the bundled comparison scenes use:
perspective cameras, quads, cubes, disks, spheres (flip_normals), meshes,
diffuse materials, emission, point lights and a constant environment.
Anything else is refused by name rather than approximated.

radiant's conventions were chosen to be Mitsuba's (`rectangle` is [-1,1]^2
in z = 0 facing +z, `cube` is [-1,1]^3, `disk` the unit disk), so shapes
carry over with their transforms unchanged. Counting differs: radiant's
`max_depth` counts bounces, Mitsuba's path vertices, so radiant's N is
Mitsuba's N + 1, and the same for `rr_depth`.

Needs: pip install mitsuba==3.9.1 drjit==1.5.0 numpy; the llvm variants
need Debian's libllvm19 (DRJIT_LIBLLVM_PATH is set here when it is found).
"""

import glob
import json
import math
import os

import numpy as np


def _find_llvm():
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return
    for pattern in ("/lib/x86_64-linux-gnu/libLLVM.so.19*", "/usr/lib/llvm-19/lib/libLLVM*.so*"):
        hits = sorted(glob.glob(pattern))
        if hits:
            os.environ["DRJIT_LIBLLVM_PATH"] = hits[0]
            return


_find_llvm()

import mitsuba as mi  # noqa: E402


def rgb(c):
    if isinstance(c, (int, float)):
        return [float(c)] * 3
    return [float(x) for x in c]


def matrix(transform):
    """A radiant `transform` (16 numbers, row-major, or a list of steps) as a
    4x4 numpy array."""
    if transform is None:
        return np.eye(4)
    if len(transform) == 16 and all(isinstance(x, (int, float)) for x in transform):
        return np.array(transform, dtype=np.float64).reshape(4, 4)
    m = np.eye(4)
    for step in transform:
        (kind, arg), = step.items()
        s = np.eye(4)
        if kind == "scale":
            v = rgb(arg)
            s[0, 0], s[1, 1], s[2, 2] = v
        elif kind == "translate":
            s[:3, 3] = arg
        elif kind == "rotate":
            axis = np.array(arg["axis"], dtype=np.float64)
            axis /= np.linalg.norm(axis)
            a = math.radians(arg["angle"])
            x, y, z = axis
            c, si, t = math.cos(a), math.sin(a), 1 - math.cos(a)
            s[:3, :3] = [
                [t * x * x + c, t * x * y - si * z, t * x * z + si * y],
                [t * x * y + si * z, t * y * y + c, t * y * z - si * x],
                [t * x * z - si * y, t * y * z + si * x, t * z * z + c],
            ]
        else:
            raise ValueError(f"unknown transform step {kind!r}")
        m = s @ m  # steps apply in order
    return m


def to_mitsuba(scene, spp=64, sampler="independent", max_depth=7, rr_depth=4, seed=0,
               resolution=None, folder="/tmp"):
    """The Mitsuba scene dict of a radiant scene; depths in radiant's counting
    (rr_depth None: no roulette)."""
    cam = scene["camera"]
    if cam.get("type", "perspective") != "perspective":
        raise ValueError("only perspective cameras are converted")
    w, h = resolution or cam.get("resolution", [256, 256])
    d = {
        "type": "scene",
        "integrator": {
            "type": "path",
            "max_depth": max_depth + 1,
            "rr_depth": (rr_depth + 1) if rr_depth is not None else 100000,
            "hide_emitters": False,
        },
        "sensor": {
            "type": "perspective",
            "fov_axis": "y",
            "fov": float(cam["fov"]),
            "to_world": mi.ScalarTransform4f().look_at(
                origin=cam["from"], target=cam["to"], up=cam.get("up", [0, 1, 0])),
            "sampler": {"type": sampler, "sample_count": spp, "seed": seed},
            "film": {
                "type": "hdrfilm", "width": w, "height": h,
                "rfilter": {"type": "box"}, "pixel_format": "rgb",
            },
        },
    }
    bsdfs = {}
    for name, m in scene.get("materials", {}).items():
        if m["type"] != "diffuse":
            raise ValueError(f"material {name}: only diffuse materials are converted")
        bsdfs[name] = {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb(m["albedo"])}}
    black = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    for i, s in enumerate(scene["shapes"]):
        t = s["type"]
        out = {}
        if t in ("quad", "cube", "disk"):
            out["type"] = {"quad": "rectangle", "cube": "cube", "disk": "disk"}[t]
            out["to_world"] = mi.ScalarTransform4f(matrix(s.get("transform")).tolist())
        elif t == "sphere":
            out.update(type="sphere", center=s["center"], radius=float(s["radius"]),
                       flip_normals=bool(s.get("flip_normals", False)))
        elif t == "mesh":
            out = mesh_shape(s, folder)
        else:
            raise ValueError(f"shape {i}: type {t!r} is not converted")
        out["bsdf"] = bsdfs[s["material"]] if "material" in s else black
        if "emission" in s:
            out["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": rgb(s["emission"])}}
        d[f"shape_{i}"] = out
    for i, light in enumerate(scene.get("lights", [])):
        if light["type"] == "point":
            d[f"light_{i}"] = {"type": "point", "position": light["position"],
                               "intensity": {"type": "rgb", "value": rgb(light["intensity"])}}
        elif light["type"] == "environment" and "radiance" in light:
            d[f"light_{i}"] = {"type": "constant",
                               "radiance": {"type": "rgb", "value": rgb(light["radiance"])}}
        else:
            raise ValueError(f"light {i}: not converted")
    return d


def mesh_shape(s, folder):
    """A `mesh` shape as a binary PLY file in `folder`, in world space."""
    m = matrix(s.get("transform"))
    p = np.array(s["positions"], dtype=np.float64)
    p = (np.c_[p, np.ones(len(p))] @ m.T)[:, :3].astype("<f4")
    idx = np.array(s["indices"], dtype="<u4")
    normals = None
    if "normals" in s:
        nm = np.linalg.inv(m[:3, :3]).T
        n = np.array(s["normals"], dtype=np.float64) @ nm.T
        normals = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype("<f4")
    path = os.path.join(folder, f"mesh_{id(s)}.ply")
    write_ply(path, p, idx, normals)
    return {"type": "ply", "filename": path, "face_normals": normals is None}


def write_ply(path, p, idx, normals=None):
    props = "property float x\nproperty float y\nproperty float z\n"
    if normals is not None:
        props += "property float nx\nproperty float ny\nproperty float nz\n"
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(p)}\n{props}"
              f"element face {len(idx)}\nproperty list uchar uint vertex_indices\nend_header\n")
    verts = p if normals is None else np.concatenate([p, normals], axis=1).astype("<f4")
    faces = np.zeros(len(idx), dtype=[("n", "u1"), ("i", "<u4", 3)])
    faces["n"] = 3
    faces["i"] = idx
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(np.ascontiguousarray(verts).tobytes())
        f.write(faces.tobytes())


def load(scene_json, folder="/tmp", **kw):
    """A loaded Mitsuba scene from a radiant scene dict (meshes are written
    as PLY files into `folder`)."""
    return mi.load_dict(to_mitsuba(scene_json, folder=folder, **kw))


def read_scene(path):
    with open(path) as f:
        return json.load(f)
