"""How long radiant takes to load a million-triangle glTF: parse and build.

    cargo build --release
    python3 benches/anchors/gltf_load.py [--levels 8] [--runs 5] [--threads 2] [--binary B ...]

Writes the mesh Cornell box's sphere (an icosphere of 20·4^N flat
triangles, N = 8: 1 310 720, radius 0.3, where the short box stood) as a
binary glTF (.glb: positions, 32-bit indices, one diffuse material) beside
a copy of the bundled Cornell box that names it instead of the short box.
Then it runs `radiant render` on that scene at 16×16 pixels and 1 sample
per pixel, so that nearly all of the time is the load, `--runs` times per
binary, alternating when several binaries are given, and prints the median
wall, user and system time and the peak resident memory of each.

The render's own seconds (radiant's --stats) are printed too, to show how
little of the time they are. A benchmark, not a test: it asserts nothing.
Needs numpy.
"""

import argparse
import json
import os
import statistics
import struct
import subprocess
import tempfile
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
from meshes import icosphere  # noqa: E402


def write_glb(path, positions, indices):
    """A .glb of one mesh: float32 positions, uint32 indices, a diffuse
    material (no metal, full roughness)."""
    p = positions.astype(np.float32)
    pb, ib = p.tobytes(), indices.astype(np.uint32).tobytes()
    data = pb + ib
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1,
                                    "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1],
                                                "metallicFactor": 0, "roughnessFactor": 1}}],
        "buffers": [{"byteLength": len(data)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pb), "target": 34962},
                        {"buffer": 0, "byteOffset": len(pb), "byteLength": len(ib),
                         "target": 34963}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(p), "type": "VEC3",
                       "min": p.min(0).tolist(), "max": p.max(0).tolist()},
                      {"bufferView": 1, "componentType": 5125, "count": int(indices.size),
                       "type": "SCALAR"}],
    }
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    data += b"\0" * (-len(data) % 4)
    with open(path, "wb") as out:
        out.write(struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(data)))
        out.write(struct.pack("<II", len(js), 0x4E4F534A) + js)
        out.write(struct.pack("<II", len(data), 0x004E4942) + data)


def run(binary, scene, threads):
    """One load: wall, user and system seconds, peak RSS (MB), render seconds."""
    cmd = [binary, "render", scene, "--spp", "1", "--resolution", "16x16",
           "--threads", str(threads), "-o", os.path.join(os.path.dirname(scene), "out.png"),
           "--stats"]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    out = child.stdout.read()
    # wait4 gives this child's own usage (ru_maxrss in KiB on Linux).
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with {child.returncode}")
    stats = json.loads(out.splitlines()[-1])
    return wall, usage.ru_utime, usage.ru_stime, usage.ru_maxrss / 1024, stats["seconds"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=8)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--binary", nargs="+",
                    default=[os.path.join(ROOT, "target/release/radiant")])
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        v, f = icosphere(args.levels)
        write_glb(os.path.join(tmp, "sphere.glb"), v * 0.3 + np.array([0.335, -0.7, 0.38]), f)
        with open(os.path.join(ROOT, "scenes/cornell-box.json")) as s:
            scene = json.load(s)
        short = next(i for i, s in enumerate(scene["shapes"]) if s["type"] == "cube")
        scene["shapes"][short] = {"type": "gltf", "file": "sphere.glb"}
        path = os.path.join(tmp, "scene.json")
        with open(path, "w") as s:
            json.dump(scene, s)
        times = {b: [] for b in args.binary}
        for _ in range(args.runs):
            for b in args.binary:
                times[b].append(run(b, path, args.threads))
        mb = os.path.getsize(os.path.join(tmp, "sphere.glb")) / 1e6
        print(f"load of a {len(f)}-triangle glTF (.glb {mb:.1f} MB) in the Cornell box, "
              f"{args.threads} threads, {args.runs} runs (medians)")
        print(f"{'binary':<40} {'wall s':>7} {'user s':>7} {'sys s':>7} {'peak MB':>8} "
              f"{'render s':>9}")
        for b, rows in times.items():
            med = [statistics.median(c) for c in zip(*rows)]
            print(f"{b[-40:]:<40} {med[0]:>7.3f} {med[1]:>7.3f} {med[2]:>7.3f} "
                  f"{med[3]:>8.0f} {med[4]:>9.4f}")


if __name__ == "__main__":
    main()
