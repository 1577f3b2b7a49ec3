#!/usr/bin/env python3
"""Embree 4 on exactly the triangles and rays radiant's ray benchmark uses.

    cargo bench --bench rays -- --dump /tmp/rays     # radiant's figures, and the data
    python3 benches/anchors/embree_rays.py /tmp/rays # Embree's, one JSON line each

`--only icosphere|cornell-box` keeps one scene, `--threads 1|2` one thread
count, and `--no-build` leaves out the build's timing: what
`rays_vs_embree.py` asks for when it alternates with radiant's bench.

Embree comes from pip (`embreex`, Embree 4 with its robust, watertight mode
on, as radiant's test is watertight): closest hits by rtcIntersect1 and
shadow rays by rtcOccluded1, one ray at a time from embreex's C loop. The
build is Embree's BVH build (all cores, its default), timed from adding the
mesh to the committed scene. Two threads: two processes tracing half the
rays each at the same time, each with the scene built once before the
clock starts.
"""

import argparse
import glob
import json
import multiprocessing as mp
import os
import time

import numpy as np
from embreex import mesh_construction, rtcore_scene


def load(path):
    return np.fromfile(path, dtype="<f4")


def scene_of(tris):
    scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(scene, tris.reshape(-1, 3, 3))
    # The first query commits (builds) the scene.
    scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
    return scene


def trace(scene, o, d, query):
    t = time.perf_counter()
    r = scene.run(o, d, query=query)
    secs = time.perf_counter() - t
    hits = int((r >= 0).sum()) if query == "INTERSECT" else int((r == 0).sum())
    return secs, hits


def worker(args):
    tris_path, rays_path, lo, hi, query, barrier = args
    scene = scene_of(load(tris_path))
    rays = load(rays_path).reshape(-1, 6)[lo:hi]
    o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 3:])
    barrier.wait()
    return trace(scene, o, d, query)


def main():
    ap = argparse.ArgumentParser(description="Embree 4 on the rays bench's triangles and rays.")
    ap.add_argument("folder", help="what `cargo bench --bench rays -- --dump DIR` wrote")
    ap.add_argument("repeat", nargs="?", type=int, default=5, help="best of this many runs")
    ap.add_argument("--only", help="one scene: icosphere or cornell-box")
    ap.add_argument("--threads", type=int, choices=(1, 2), help="one thread count")
    ap.add_argument("--no-build", action="store_true", help="leave out the build's timing")
    args = ap.parse_args()
    folder, repeat = args.folder, args.repeat
    for rays_path in sorted(glob.glob(os.path.join(folder, "*.rays"))):
        case = os.path.basename(rays_path)[:-5]
        if args.only and case.rsplit("-", 1)[0] != args.only:
            continue
        tris_path = os.path.join(folder, case.rsplit("-", 1)[0] + "-random.tris")
        if not os.path.exists(tris_path):
            tris_path = rays_path[:-5] + ".tris"
        tris = load(tris_path)
        n_tris = len(tris) // 9
        if case.endswith("-random") and not args.no_build:
            best = min(_timed(lambda: scene_of(tris)) for _ in range(min(repeat, 3)))
            print(json.dumps({"renderer": "embree", "case": case.rsplit("-", 1)[0], "query": "build",
                              "threads": os.cpu_count(), "triangles": n_tris, "seconds": round(best, 6)}))
        # The two-thread runs build their own, one per process.
        scene = scene_of(tris) if args.threads in (None, 1) else None
        rays = load(rays_path).reshape(-1, 6)
        o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 3:])
        for query, name in (("INTERSECT", "closest"), ("OCCLUDED", "shadow")):
            if args.threads in (None, 1):
                secs, hits = min(trace(scene, o, d, query) for _ in range(repeat))
                print(json.dumps({"renderer": "embree", "case": case, "query": name,
                                  "threads": 1, "rays": len(rays), "hits": hits,
                                  "seconds": round(secs, 6),
                                  "mrays_per_s": round(len(rays) / secs / 1e6, 3)}))
            if args.threads == 1:
                continue
            best = None
            for _ in range(repeat):
                with mp.Manager() as m:
                    barrier = m.Barrier(2)
                    half = len(rays) // 2
                    jobs = [(tris_path, rays_path, 0, half, query, barrier),
                            (tris_path, rays_path, half, len(rays), query, barrier)]
                    with mp.Pool(2) as pool:
                        res = pool.map(worker, jobs)
                secs = max(r[0] for r in res)
                best = secs if best is None else min(best, secs)
                hits = sum(r[1] for r in res)
            print(json.dumps({"renderer": "embree", "case": case, "query": name, "threads": 2,
                              "rays": len(rays), "hits": hits, "seconds": round(best, 6),
                              "mrays_per_s": round(len(rays) / best / 1e6, 3)}))


def _timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
