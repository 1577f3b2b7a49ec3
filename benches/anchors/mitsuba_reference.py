#!/usr/bin/env python3
"""Render a reference image of a radiant scene with Mitsuba 3 (an independent
renderer), for `scenes/references/`.

    python3 benches/anchors/mitsuba_reference.py scenes/cornell-sphere.json \
        scenes/references/cornell-sphere.exr --spp 16384 --max-depth 7 --rr-depth 4

The image is the mean of passes of --pass-spp samples, each with its own
seed. Its own noise is written beside it: per pixel, the variance of the
mean estimated from the spread of the passes' means (OUT with .var.exr for
.exr), and overall, the RMSE against the exact image estimated from the
difference of the means of two halves of the passes, in the .json with the
settings.
"""

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mitsuba_scene as ms  # noqa: E402

mi = ms.mi


def write_exr(path, img):
    import OpenEXR
    img = np.ascontiguousarray(img, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": img}) as f:
        f.write(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--spp", type=int, default=16384)
    ap.add_argument("--pass-spp", type=int, default=256)
    ap.add_argument("--max-depth", type=int, default=7)
    ap.add_argument("--rr-depth", type=int, default=4)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    args = ap.parse_args()
    mi.set_variant(args.variant)
    scene_json = ms.read_scene(args.scene)
    passes = max(2, args.spp // args.pass_spp)
    passes += passes % 2
    halves = [None, None]
    sum2 = None
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        scene = ms.load(scene_json, folder=tmp, spp=args.pass_spp, max_depth=args.max_depth,
                        rr_depth=args.rr_depth)
        for k in range(passes):
            img = np.array(mi.render(scene, seed=1000 + k), dtype=np.float64)
            h = k % 2
            halves[h] = img if halves[h] is None else halves[h] + img
            sum2 = img * img if sum2 is None else sum2 + img * img
            print(f"\rpass {k + 1}/{passes}, {time.time() - t0:.0f} s", end="", file=sys.stderr)
    print(file=sys.stderr)
    a, b = halves[0] / (passes / 2), halves[1] / (passes / 2)
    mean = 0.5 * (a + b)
    # Var(mean) = Var(a - b) / 4 for independent halves of equal size.
    noise_rgb = np.sqrt(((a - b) ** 2).mean(axis=(0, 1)) / 4)
    noise = float(np.sqrt(((a - b) ** 2).mean() / 4))
    write_exr(args.out, mean[..., :3])
    # The unbiased variance of the passes' means, over the number of passes.
    var = np.maximum(sum2 / passes - mean * mean, 0) * passes / (passes - 1) / passes
    write_exr(os.path.splitext(args.out)[0] + ".var.exr", var[..., :3])
    h, w = mean.shape[:2]
    meta = {
        "renderer": f"Mitsuba {mi.__version__}",
        "variant": args.variant,
        "scene": os.path.basename(args.scene),
        "contract_max_depth": args.max_depth,
        "contract_rr_depth": args.rr_depth,
        "mitsuba_integrator": {"type": "path", "max_depth": args.max_depth + 1,
                               "rr_depth": args.rr_depth + 1, "hide_emitters": False},
        "sampler": "independent",
        "rfilter": "box",
        "width": w,
        "height": h,
        "spp": passes * args.pass_spp,
        "seconds": round(time.time() - t0, 1),
        "mean_rgb": mean[..., :3].mean(axis=(0, 1)).tolist(),
        "noise_rmse_est": noise,
        "noise_rmse_est_rgb": noise_rgb[:3].tolist(),
        "noise_note": "noise_rmse_est: RMSE of this reference against the exact image, "
                      "estimated from two halves of its passes",
        "made_by": "benches/anchors/mitsuba_reference.py",
    }
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump(meta, f, indent=1)
    print(json.dumps(meta))


if __name__ == "__main__":
    main()
