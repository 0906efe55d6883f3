"""Score policies on held-out seeds in the environment (docs/learning.md §8).

    python examples/python/learn/evaluate.py policy.npz [more.npz …] [--seeds 1-20]
        [--scenario hard-tanks-small] [--json out.json]

Each policy flies one episode per seed, every agent's command from `Policy.act` one vector
at a time: exactly what its processes fly (the same trajectory hash, tests/learn.rs), so the
numbers are those of `firefleet eval --agent-cmd …`, only faster. Two baselines fly beside
them: `zero` (every UAV commands nothing) and `random` (each command uniform in ±12 m/s² per
axis, seeded: the policies' own command range). Prints, per policy, the median affected
cells and burnt area with the fraction of fires put out.
"""

import argparse
import json
import sys

import numpy as np

import firefleet
from firefleet.policy import Policy


def seeds_of(text):
    out = []
    for part in text.split(","):
        if "-" in part:
            lo, hi = part.split("-")
            out.extend(range(int(lo), int(hi) + 1))
        else:
            out.append(int(part))
    return out


def score(name, act, scenario, seeds):
    rows = []
    for s in seeds:
        env = firefleet.parallel_env(scenario=scenario, seed=s)
        obs, _ = env.reset(seed=s)
        rng = np.random.default_rng(s)
        while env.agents:
            o = np.stack([obs[a] for a in env.possible_agents])
            u = act(o, rng)
            obs, *_ = env.step({a: u[i] for i, a in enumerate(env.possible_agents)})
        out = env.outcome()
        rows.append({"seed": s, "affected_cells": out["affected_cells"],
                     "burnt_area_m2": out["burnt_area_m2"], "end": out["end"],
                     "fire_out_time_s": out["fire_out_time_s"],
                     "near_miss_ticks": out["safety"]["near_miss_ticks"] if out.get("safety") else None,
                     "trajectory_sha256": env.trajectory_sha256()})
    cells = [r["affected_cells"] for r in rows]
    out_frac = sum(r["end"] == "fire-out" for r in rows) / len(rows)
    print(f"{name:24s} median affected cells {np.median(cells):8.0f}  "
          f"[{min(cells)}, {max(cells)}]  fire out {100 * out_frac:5.1f} %", flush=True)
    return {"name": name, "median_affected_cells": float(np.median(cells)),
            "fire_out_fraction": out_frac, "runs": rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="*")
    ap.add_argument("--seeds", default="1-20")
    ap.add_argument("--scenario", default="hard-tanks-small")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    seeds = seeds_of(a.seeds)
    print(f"{a.scenario}, seeds {a.seeds}")
    results = [
        score("zero", lambda o, rng: np.zeros((len(o), 2), np.float32), a.scenario, seeds),
        score("random", lambda o, rng: rng.uniform(-12, 12, (len(o), 2)).astype(np.float32),
              a.scenario, seeds),
    ]
    for path in a.policies:
        p = Policy.load(path)
        results.append(score(path, lambda o, rng, p=p: p.act_all(o), a.scenario, seeds))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
