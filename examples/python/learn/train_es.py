"""Train a firefleet policy with evolution strategies, numpy only (docs/learning.md §5).

    python examples/python/learn/train_es.py --out policy.npz --minutes 18

OpenAI-style ES with antithetic pairs: each generation perturbs the policy's parameters with
`--pairs` Gaussian directions, flies each ± perturbation for one episode of the scenario on a
training seed (the vector env: all episodes at once on Rust threads), and steps along the
rank-weighted directions. Fitness is the episode's team reward (docs/learning.md §3: the
burnt cells dominate). Writes the best policy so far after every generation, and a learning
curve (*-curve.csv and *-curve.svg) beside it. Training seeds are
10000 and up: the evaluation seeds 1–20 are never seen.
"""

import argparse
import csv
import os
import sys
import time

import numpy as np

import firefleet
from firefleet.curve import write_svg
from firefleet.policy import Policy, act_batch


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hard-tanks-small")
    ap.add_argument("--out", required=True, help="the policy file (.npz)")
    ap.add_argument("--minutes", type=float, default=18.0, help="wall-clock budget")
    ap.add_argument("--pairs", type=int, default=8, help="antithetic pairs per generation")
    ap.add_argument("--sigma", type=float, default=0.05)
    ap.add_argument("--lr", type=float, default=0.03)
    ap.add_argument("--hidden", type=int, default=16)
    ap.add_argument("--duration-s", type=float, default=None,
                    help="shorter training episodes (default: the scenario's)")
    ap.add_argument("--seed", type=int, default=0, help="the optimiser's own seed")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()

    v = firefleet.vector_env(2 * a.pairs, scenario=a.scenario, duration_s=a.duration_s,
                             threads=a.threads)
    probe = firefleet.parallel_env(scenario=a.scenario)
    import json
    speed = json.loads(probe.scenario_json())["vehicle"]["max_speed_mps"]
    policy = Policy(firefleet.OBS_LEN, a.hidden, speed)
    rng = np.random.default_rng(a.seed)
    theta = rng.normal(0.0, 0.1, policy.size()) / np.sqrt(firefleet.OBS_LEN)
    curve_path = os.path.splitext(a.out)[0] + "-curve.csv"
    rows = []
    t0 = time.monotonic()
    best = -np.inf
    gen = 0
    # Adam on the ES gradient.
    m, s2 = np.zeros_like(theta), np.zeros_like(theta)
    while time.monotonic() - t0 < a.minutes * 60.0:
        eps = rng.normal(0.0, 1.0, (a.pairs, theta.size))
        cands = np.concatenate([theta + a.sigma * eps, theta - a.sigma * eps])
        seed = 10000 + gen
        obs = v.reset([seed] * (2 * a.pairs))
        pols = [Policy(firefleet.OBS_LEN, a.hidden, speed, params=c) for c in cands]
        ret = np.zeros(2 * a.pairs)
        done = np.zeros(2 * a.pairs, bool)
        while not done.all():
            acts = np.stack([act_batch(p, obs[i]) for i, p in enumerate(pols)])
            obs, rew, term, trunc = v.step(acts)
            ret += np.where(done, 0.0, rew)
            done |= term | trunc
        # Centred ranks: robust to the reward's scale.
        ranks = np.empty(2 * a.pairs)
        ranks[np.argsort(ret)] = np.arange(2 * a.pairs)
        ranks = ranks / (2 * a.pairs - 1) - 0.5
        g = (ranks[:a.pairs] - ranks[a.pairs:]) @ eps / (2 * a.pairs * a.sigma)
        gen += 1
        m = 0.9 * m + 0.1 * g
        s2 = 0.999 * s2 + 0.001 * g * g
        theta = theta + a.lr * (m / (1 - 0.9 ** gen)) / (np.sqrt(s2 / (1 - 0.999 ** gen)) + 1e-8)
        mean = float(ret.mean())
        burnt = [o["affected_cells"] for o in v.outcomes()]
        rows.append((gen, round(time.monotonic() - t0, 1), mean, float(ret.max()),
                     float(np.median(burnt))))
        print(f"gen {gen:3d}  {rows[-1][1]:7.1f} s  return mean {mean:9.3f} max {ret.max():9.3f}"
              f"  median affected cells {np.median(burnt):.0f}", flush=True)
        if mean > best:
            best = mean
            Policy(firefleet.OBS_LEN, a.hidden, speed, params=theta).save(a.out)
        with open(curve_path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["generation", "wall_s", "return_mean", "return_max",
                        "affected_cells_median"])
            w.writerows(rows)
    r = np.array(rows)
    svg = os.path.splitext(a.out)[0] + "-curve.svg"
    write_svg(svg, r[:, 0], {"mean return": r[:, 2], "best return": r[:, 3]},
              f"ES on {a.scenario}, {2 * a.pairs} episodes a generation", "generation",
              "episode return")
    print(f"wrote {a.out} and {curve_path} after {gen} generations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
