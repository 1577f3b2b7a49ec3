"""radiant beside Mitsuba 3 on the Cornell box: samples/s and efficiency.

    cargo build --release
    python3 benches/anchors/cornell_vs_mitsuba.py [--rounds 3] [--spp 256] [--threads 2]
    python3 benches/anchors/cornell_vs_mitsuba.py --mesh-levels 8 --spp 32   # the mesh box

Renders the bundled `cornell-box` (256², 7 bounces, roulette from bounce 4,
MIS, box filter) with radiant (independent and sobol samplers, the packet
loop the CPU allows, and the scalar loop for comparison) and with Mitsuba
3's `llvm_ad_rgb` (independent, multijitter and ldsampler), in turn, round
after round in the same run. For each it prints samples/s, the RMSE against
the bundled 16k-spp reference (scenes/references/cornell-box.exr, made by
benches/anchors/mitsuba_reference.py) and the efficiency 1 / (MSE · time),
medians over the rounds, and the ratios to Mitsuba's best.

With --mesh-levels N the short box is replaced by a sphere of radius 0.3
standing where it stood, as an icosphere of 20·4^N flat triangles (N = 8:
1 310 720), written as an inline mesh: the mesh Cornell box. It has no
reference, so only samples/s are compared.

Timing: radiant's own render time (scene loading excluded); Mitsuba's
`mi.render` call after a warm-up render of the same scene object (so the
JIT compilation of its kernel is excluded), synchronized with `dr.sync_thread`.
Both use every thread given (`--threads`; Mitsuba through
`dr.set_thread_count`). A benchmark, not a test: it asserts nothing.

Needs: pip install mitsuba==3.9.1 drjit==1.5.0 numpy OpenEXR, and Debian's
libllvm19 for the llvm variant.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import mitsuba_scene as ms  # noqa: E402
from meshes import icosphere  # noqa: E402

mi = ms.mi


def read_exr(path):
    import OpenEXR
    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch:
            return np.asarray(ch["RGB"].pixels, dtype=np.float64)
        return np.stack([np.asarray(ch[c].pixels, dtype=np.float64) for c in "RGB"], axis=-1)


def mesh_box(levels):
    """The Cornell box with its short box replaced by an icosphere."""
    scene = ms.read_scene(os.path.join(ROOT, "scenes/cornell-box.json"))
    cubes = [i for i, s in enumerate(scene["shapes"]) if s["type"] == "cube"]
    short = cubes[0]
    v, f = icosphere(levels)
    center, radius = np.array([0.335, -0.7, 0.38]), 0.3
    p = v * radius + center
    scene["shapes"][short] = {"type": "mesh", "material": scene["shapes"][short]["material"],
                              "positions": np.round(p, 7).tolist(), "indices": f.tolist()}
    return scene


def radiant(binary, sampler, lanes, args, out):
    cmd = [binary, "render", args.scene_arg, "--spp", str(args.spp), "--max-depth", "7",
           "--rr-depth", "4", "--strategy", "mis", "--sampler", sampler, "--seed", "1",
           "--lanes", lanes, "--threads", str(args.threads), "-o", out, "--stats"]
    stats = json.loads(subprocess.run(cmd, check=True, capture_output=True,
                                      text=True).stdout.splitlines()[-1])
    return stats["seconds"], read_exr(out)


def mitsuba(scene, sampler_scenes, sampler):
    import drjit as dr
    scene = sampler_scenes[sampler]
    t0 = time.perf_counter()
    img = mi.render(scene, seed=1)
    dr.sync_thread()
    img = np.array(img, dtype=np.float64)
    return time.perf_counter() - t0, img[..., :3]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--binary", default=os.path.join(ROOT, "target/release/radiant"))
    ap.add_argument("--mesh-levels", type=int, default=None)
    args = ap.parse_args()
    args.scene_arg = "cornell-box"

    import drjit as dr
    mi.set_variant("llvm_ad_rgb")
    dr.set_thread_count(args.threads)
    ref = read_exr(os.path.join(ROOT, "scenes/references/cornell-box.exr"))
    ref_meta = json.load(open(os.path.join(ROOT, "scenes/references/cornell-box.json")))
    # The reference's own noise adds its MSE to every measured MSE.
    ref_mse = ref_meta["noise_rmse_est"] ** 2
    samplers = ["independent", "multijitter", "ldsampler"]
    with tempfile.TemporaryDirectory() as tmp:
        if args.mesh_levels is None:
            scene_json = ms.read_scene(os.path.join(ROOT, "scenes/cornell-box.json"))
        else:
            scene_json = mesh_box(args.mesh_levels)
            args.scene_arg = os.path.join(tmp, "mesh-box.json")
            with open(args.scene_arg, "w") as fh:
                json.dump(scene_json, fh)
            samplers = ["independent"]
        scenes = {s: ms.load(scene_json, folder=tmp, spp=args.spp, sampler=s, max_depth=7,
                             rr_depth=4) for s in samplers}
        for s in samplers:  # warm-up: compile each kernel once
            mitsuba(None, scenes, s)
        runs = [("radiant", s, lanes) for s in ("independent", "sobol")
                for lanes in ("auto", "scalar")]
        runs += [("mitsuba", s, None) for s in samplers]
        results = {r: [] for r in runs}
        out = os.path.join(tmp, "r.exr")
        for k in range(args.rounds):
            for r in runs:
                if r[0] == "radiant":
                    t, img = radiant(args.binary, r[1], r[2], args, out)
                else:
                    t, img = mitsuba(None, scenes, r[1])
                mse = float(((img - ref) ** 2).mean()) - ref_mse
                results[r].append((t, mse))
            print(f"round {k + 1}/{args.rounds} done", file=sys.stderr)

    paths = ref.shape[0] * ref.shape[1] * args.spp
    rows = []
    for r, vals in results.items():
        t = statistics.median(v[0] for v in vals)
        mse = statistics.median(v[1] for v in vals)
        eff = statistics.median(1.0 / (max(v[1], 1e-30) * v[0]) for v in vals)
        name = f"{r[0]} {r[1]}" + (f" ({r[2]})" if r[2] else "")
        rows.append((name, paths / t, np.sqrt(max(mse, 0.0)), eff, t))
    best_mi = max(r[3] for r in rows if r[0].startswith("mitsuba"))
    best_mi_sps = max(r[1] for r in rows if r[0].startswith("mitsuba"))
    mi_indep = next(r for r in rows if r[0] == "mitsuba independent")
    what = ("Cornell box" if args.mesh_levels is None else
            f"mesh Cornell box ({20 * 4 ** args.mesh_levels} sphere triangles; no reference: "
            "RMSE and efficiency are not meaningful)")
    print(f"{what} 256², 7 bounces, {args.spp} spp, MIS, {args.threads} threads, "
          f"{args.rounds} rounds (medians); reference noise RMSE {np.sqrt(ref_mse):.5f} "
          "subtracted in quadrature")
    print(f"{'renderer':<32} {'samples/s':>11} {'RMSE':>8} {'1/(MSE·t)':>10} "
          f"{'×MI indep s/s':>13} {'×MI best eff':>12}")
    for name, sps, rmse, eff, t in rows:
        print(f"{name:<32} {sps / 1e6:>9.3f} M {rmse:>8.5f} {eff:>10.0f} "
              f"{sps / mi_indep[1]:>13.2f} {eff / best_mi:>12.2f}")
    print(f"(fastest Mitsuba sampler: {best_mi_sps / 1e6:.3f} M samples/s)")


if __name__ == "__main__":
    main()
