"""How fast the environment steps (docs/learning.md §7): agent-steps per second for 1, 8 and
64 environments, beside `firefleet run --transport inproc` of the same scenario in one run.

    python examples/python/learn/bench_env.py [--scenario hard-tanks-small] [--duration-s 60]
        [--repeats 3] [--firefleet target/release/firefleet]

Every environment flies zero commands (the world's cost, the binding's and the encoding's,
not a policy's). The in-process runs fly `none` (holds, treats nothing: no law's cost) and
`paper` (the law a user knows). Prints medians over the repeats and the ratio of one
environment's wall time per episode to the `none` run's.
"""

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

import numpy as np

import firefleet


def env_rate(n, scenario, duration_s, threads=None):
    v = firefleet.vector_env(n, scenario=scenario, duration_s=duration_s, threads=threads)
    acts = np.zeros((n, v.agents, 2), np.float32)
    t0 = time.perf_counter()
    v.reset(list(range(1, n + 1)))
    steps = 0
    done = np.zeros(n, bool)
    while not done.all():
        _, _, term, trunc = v.step(acts)
        done |= term | trunc
        steps += 1
    wall = time.perf_counter() - t0
    return n * v.agents * steps / wall, wall, steps


def parallel_rate(scenario, duration_s):
    e = firefleet.parallel_env(scenario=scenario, seed=1, duration_s=duration_s)
    t0 = time.perf_counter()
    e.reset(seed=1)
    zero = np.zeros(2, np.float32)
    steps = 0
    while e.agents:
        e.step({a: zero for a in e.agents})
        steps += 1
    wall = time.perf_counter() - t0
    return len(e.possible_agents) * steps / wall, wall, steps


def run_rate(exe, scenario, duration_s, law):
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "r")
        subprocess.run([exe, "run", "--preset", scenario, "--seed", "1", "--duration",
                        str(duration_s), "--transport", "inproc", "--controller", law,
                        "--quiet", "--no-plots", "--out", out], check=True,
                       stdout=subprocess.DEVNULL)
        with open(os.path.join(out, "summary.json")) as f:
            s = json.load(f)
    # The run's own wall time (summary.json): its world set up (the pre-burn), flown and
    # recorded, as an environment's episode is reset and stepped.
    return s["ticks"], s["wall_time_s"], s["agents"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="hard-tanks-small")
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--firefleet", default="target/release/firefleet")
    a = ap.parse_args()
    agents = firefleet.parallel_env(scenario=a.scenario).possible_agents
    n_agents = len(agents)
    res = {}
    for _ in range(a.repeats):
        for law in ("none", "paper"):
            ticks, wall, _ = run_rate(a.firefleet, a.scenario, a.duration_s, law)
            res.setdefault(f"run inproc {law}", []).append((ticks * n_agents / wall, wall))
        r, w, _ = parallel_rate(a.scenario, a.duration_s)
        res.setdefault("parallel_env (dict API)", []).append((r, w))
        for n in (1, 8, 64):
            r, w, _ = env_rate(n, a.scenario, a.duration_s)
            res.setdefault(f"vector_env n={n}", []).append((r, w / n))
    base = statistics.median(w for _, w in res["run inproc none"])
    print(f"{a.scenario}, {a.duration_s:g} sim-s, {n_agents} agents, medians of {a.repeats}")
    print(f"{'':28s} {'agent-steps/s':>14s} {'wall s / episode':>17s} {'× run none':>11s}")
    for k, v in res.items():
        rate = statistics.median(r for r, _ in v)
        w = statistics.median(w for _, w in v)
        print(f"{k:28s} {rate:14.0f} {w:17.3f} {w / base:11.2f}")


if __name__ == "__main__":
    main()
