#!/usr/bin/env python3
"""Compares firefleet's lattice forest with the independent reference (lattice_reference.py).

Runs `firefleet eval` of `lattice-10` with the `none` law (uncontrolled) and with `haksar`
(their heuristic) over seeds 1..N, and the reference over its seeds 0..N-1, and prints the
markdown table of docs/benchmarks.md section 5: mean healthy fraction and mean fire steps with
their standard errors, and the difference in standard errors of the difference (|z| < 2 is
within the sampling error at 95 %).

    python3 scripts/lattice_fidelity.py --seeds 300 --firefleet target/release/firefleet
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def mean_se(xs):
    n = len(xs)
    m = sum(xs) / n
    var = sum((x - m) ** 2 for x in xs) / (n - 1)
    return m, math.sqrt(var / n)


def firefleet(exe, law, seeds, out):
    subprocess.run([exe, "eval", "--scenarios", "lattice-10", "--controllers", law,
                    "--seeds", f"1-{seeds}", "--quiet", "--force", "--out", out], check=True)
    with open(os.path.join(out, "results.csv")) as f:
        header = f.readline().strip().split(",")
        h, s = header.index("healthy_fraction"), header.index("lattice_steps")
        rows = [line.strip().split(",") for line in f]
    return [float(r[h]) for r in rows], [float(r[s]) for r in rows]


def reference(uavs, seeds):
    out = subprocess.run([sys.executable, os.path.join(HERE, "lattice_reference.py"),
                          "--seeds", str(seeds), "--uavs", str(uavs)],
                         check=True, capture_output=True, text=True).stdout
    d = json.loads(out)
    return d["healthy_fraction"], [float(s) for s in d["steps"]]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=300)
    ap.add_argument("--firefleet", default="target/release/firefleet")
    args = ap.parse_args()
    print(f"| case | measure | firefleet (seeds 1-{args.seeds}) | reference (seeds 0-{args.seeds - 1}) | z |")
    print("| --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for law, uavs, name in [("none", 0, "uncontrolled"), ("haksar", 10, "their heuristic, 10 UAVs")]:
            ours = firefleet(args.firefleet, law, args.seeds, os.path.join(tmp, law))
            ref = reference(uavs, args.seeds)
            for k, what, digits in [(0, "healthy fraction", 4), (1, "fire steps", 1)]:
                (ma, sa), (mb, sb) = mean_se(ours[k]), mean_se(ref[k])
                z = (ma - mb) / math.hypot(sa, sb)
                print(f"| {name} | {what} | {ma:.{digits}f} ± {sa:.{digits}f} | {mb:.{digits}f} ± {sb:.{digits}f} | {z:+.2f} |")


if __name__ == "__main__":
    main()
