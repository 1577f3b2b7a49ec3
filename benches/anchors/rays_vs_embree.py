#!/usr/bin/env python3
"""radiant's rays bench and Embree 4 in turn, round after round, on the same rays.

    python3 benches/anchors/rays_vs_embree.py                 # builds the bench, 4 rounds
    python3 benches/anchors/rays_vs_embree.py --rounds 6 --only cornell-box

A shared machine's speed drifts by tens of percent within minutes: two whole
runs one after the other (`rays -- --dump DIR`, then `embree_rays.py DIR`)
can differ by more than the renderers do. Here each round runs both, in
alternating order, for each thread count; the one-thread measurements are
pinned to one core, so that neither is moved between cores mid-run. The
table gives each side's best rate over the rounds, the ratio of the bests,
and the median of the rounds' own ratios (radiant ÷ Embree; above 1,
radiant is faster). The two agree when the machine was steady. `--raw FILE`
also writes every round's rates, one JSON line each, for a look at the spread.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def bench_binary():
    """Builds the rays bench and returns its executable's path."""
    out = subprocess.run(
        ["cargo", "bench", "--bench", "rays", "--no-run", "--message-format=json"],
        cwd=ROOT, check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg["target"]["name"] == "rays" \
                and msg.get("executable"):
            return msg["executable"]
    sys.exit("cargo built no rays bench executable")


def pinned(threads):
    """For one thread, a pre-exec hook that pins the child to one core."""
    if threads != 1:
        return None
    core = max(os.sched_getaffinity(0))
    return lambda: os.sched_setaffinity(0, {core})


def rates(cmd, threads):
    """The JSON lines a run prints: {(case, query, threads): M rays/s}."""
    out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                         preexec_fn=pinned(threads)).stdout
    got = {}
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            if "mrays_per_s" in r:
                got[(r["case"], r["query"], r["threads"])] = r["mrays_per_s"]
    return got


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", help="the rays bench executable (default: build it)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=5, help="best of this many runs per round")
    ap.add_argument("--only", default="icosphere", choices=("icosphere", "cornell-box"))
    ap.add_argument("--threads", type=int, choices=(1, 2), help="one thread count (default both)")
    ap.add_argument("--dir", default="/tmp/radiant-rays", help="where the rays are dumped")
    ap.add_argument("--raw", help="a file for every round's rates (JSON lines)")
    ap.add_argument("--levels", type=int, default=8,
                    help="icosphere subdivisions (20·4^N triangles; 8 = 1.31M)")
    args = ap.parse_args()
    bench = args.bench or bench_binary()
    # The triangles and rays, once; every round reads the same.
    levels = ["--levels", str(args.levels)]
    subprocess.run([bench, "--only", args.only, "--dump", args.dir, "--repeat", "1"] + levels,
                   check=True, capture_output=True)
    embree = [sys.executable, os.path.join(HERE, "embree_rays.py"), args.dir, str(args.repeat),
              "--only", args.only, "--no-build"]
    radiant = [bench, "--only", args.only, "--repeat", str(args.repeat)] + levels
    seen = {"radiant": [], "embree": []}
    raw = open(args.raw, "w") if args.raw else None
    for r in range(args.rounds):
        for threads in [args.threads] if args.threads else [1, 2]:
            runs = [("radiant", radiant + ["--threads", str(threads)]),
                    ("embree", embree + ["--threads", str(threads)])]
            for name, cmd in runs if r % 2 == 0 else runs[::-1]:
                seen[name].append(rates(cmd, threads))
                if raw:
                    for (case, query, thr), rate in seen[name][-1].items():
                        raw.write(json.dumps({"round": r + 1, "renderer": name, "case": case,
                                              "query": query, "threads": thr,
                                              "mrays_per_s": rate}) + "\n")
                    raw.flush()
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
    print(f"{args.only}: radiant ÷ Embree 4, {args.rounds} rounds of best-of-{args.repeat}"
          " (one thread pinned to one core)")
    print(f"{'case':<20} {'query':<8} {'thr':>3} {'radiant':>9} {'embree':>9}"
          f" {'best÷best':>10} {'median':>7}")
    keys = sorted(set().union(*seen["radiant"]) & set().union(*seen["embree"]))
    for key in keys:
        a = [m[key] for m in seen["radiant"] if key in m]
        b = [m[key] for m in seen["embree"] if key in m]
        median = statistics.median(x / y for x, y in zip(a, b))
        print(f"{key[0]:<20} {key[1]:<8} {key[2]:>3} {max(a):>9.3f} {max(b):>9.3f}"
              f" {max(a) / max(b):>10.2f} {median:>7.2f}")


if __name__ == "__main__":
    main()
