"""Train a firefleet policy by imitation of a built-in law with DAgger, numpy only
(docs/learning.md §5).

    python examples/python/learn/train_bc.py --out policy.npz [--teacher sweep] [--minutes 18]

Round 0 flies the teacher (the environment's `expert=`: the law's command from the very
observation the agent has) on training seeds and records (observation, command); each later
round flies the learner and records what the teacher would have commanded in the states the
learner reaches (DAgger: the learner is taught where it goes, not only where the teacher
goes). After each round the policy (`firefleet.policy.Policy`, two tanh layers and a velocity
loop) is fitted to every sample so far by minibatch Adam on the squared command error, and
scored on validation seeds; the best is kept. Training seeds are 10000 and up, validation
seeds 20000 and up: the evaluation seeds 1–20 are never seen. Writes the policy, a
learning curve (*-curve.csv and *-curve.svg) and prints one line per round.
"""

import argparse
import csv
import json
import os
import sys
import time

import numpy as np

import firefleet
from firefleet.curve import write_svg
from firefleet.policy import Policy, act_batch, velocity_blind


class Fit:
    """The policy's parameters and Adam state; `step` fits a minibatch."""

    def __init__(self, policy: Policy, lr: float):
        self.p, self.lr, self.t = policy, lr, 0
        self.m = np.zeros(policy.size())
        self.v = np.zeros(policy.size())

    def loss_grad(self, o, u):
        """Squared error of the wanted velocity (/ V) the teacher's command stands for:
        u = g·V·(z − v/V) solved for z. For a law that tracks a wanted velocity with time
        constant 1/g (sweep's 0.5 s), z* is that velocity exactly, and it lies in [−1, 1]."""
        p = self.p
        x = velocity_blind(o)
        h = np.tanh(x @ p.w1.T + p.b1)                 # (B, H)
        z = np.tanh(h @ p.w2.T + p.b2)                 # (B, 2)
        target = np.clip(o[:, 2:4] + u / (p.gain_per_s * p.speed_mps), -0.999, 0.999)
        e = z - target                                 # (B, 2)
        loss = float(np.mean(np.sum(e * e, axis=1)))
        dz = 2.0 * e / len(o) * (1.0 - z * z)          # (B, 2)
        gw2 = dz.T @ h
        gb2 = dz.sum(0)
        dh = (dz @ p.w2) * (1.0 - h * h)
        gw1 = dh.T @ x
        gb1 = dh.sum(0)
        return loss, np.concatenate([gw1.ravel(), gb1, gw2.ravel(), gb2])

    def step(self, o, u):
        loss, g = self.loss_grad(o, u)
        self.t += 1
        self.m = 0.9 * self.m + 0.1 * g
        self.v = 0.999 * self.v + 0.001 * g * g
        mh = self.m / (1 - 0.9 ** self.t)
        vh = self.v / (1 - 0.999 ** self.t)
        self.p.set_params(self.p.params - self.lr * mh / (np.sqrt(vh) + 1e-8))
        return loss


def fly(v, seeds, learner, every):
    """One episode per seed; the learner flies (None: the teacher). Returns the samples
    (observations, teacher commands) of every `every`-th tick and each episode's outcome."""
    obs = v.reset(seeds)
    done = np.zeros(v.n, bool)
    xs, ys = [], []
    tick = 0
    while not done.all():
        u_teacher = v.expert_actions()
        if tick % every == 0:
            live = ~done
            xs.append(obs[live].reshape(-1, obs.shape[-1]).copy())
            ys.append(u_teacher[live].reshape(-1, 2).copy())
        if learner is None:
            u = u_teacher
        else:
            u = np.stack([act_batch(learner, obs[i]) for i in range(v.n)])
        obs, _, term, trunc = v.step(u)
        done |= term | trunc
        tick += 1
    return np.concatenate(xs), np.concatenate(ys), v.outcomes()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hard-tanks-small")
    ap.add_argument("--teacher", default="sweep")
    ap.add_argument("--out", required=True)
    ap.add_argument("--minutes", type=float, default=18.0, help="wall-clock budget")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=8, help="episodes a round")
    ap.add_argument("--every", type=int, default=4, help="keep every k-th tick's samples")
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--gain-per-s", type=float, default=2.0,
                    help="the velocity loop's gain: 1/τ of the teacher's (sweep: 1/0.5 s)")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0, help="the fit's own seed")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()

    t0 = time.monotonic()
    v = firefleet.vector_env(a.episodes, scenario=a.scenario, expert=a.teacher,
                             threads=a.threads)
    speed = json.loads(firefleet.parallel_env(scenario=a.scenario).scenario_json())[
        "vehicle"]["max_speed_mps"]
    rng = np.random.default_rng(a.seed)
    policy = Policy(firefleet.OBS_LEN, a.hidden, speed, a.gain_per_s)
    init = rng.normal(0.0, 1.0, policy.size())
    h, d = a.hidden, firefleet.OBS_LEN
    init[:h * d] /= np.sqrt(d)
    init[h * d + h:h * d + h + 2 * h] /= np.sqrt(h)
    init[h * d:h * d + h] = 0.0
    init[-2:] = 0.0
    policy.set_params(init)
    fit = Fit(policy, a.lr)
    X = np.zeros((0, d), np.float32)
    Y = np.zeros((0, 2), np.float32)
    rows, best = [], None
    curve_path = os.path.splitext(a.out)[0] + "-curve.csv"
    for r in range(a.rounds):
        if time.monotonic() - t0 > a.minutes * 60.0:
            break
        seeds = [10000 + r * a.episodes + i for i in range(a.episodes)]
        x, y, outs = fly(v, seeds, None if r == 0 else policy, a.every)
        X, Y = np.concatenate([X, x]), np.concatenate([Y, y])
        flown = float(np.median([o["affected_cells"] for o in outs]))
        losses = []
        for _ in range(a.epochs):
            order = rng.permutation(len(X))
            for i in range(0, len(X), a.batch):
                j = order[i:i + a.batch]
                losses.append(fit.step(X[j].astype(np.float64), Y[j].astype(np.float64)))
        val = [20000 + i for i in range(a.episodes)]
        _, _, vouts = fly(v, val, policy, 10**9)
        score = float(np.median([o["affected_cells"] for o in vouts]))
        rows.append((r, round(time.monotonic() - t0, 1), len(X), float(np.mean(losses[-50:])),
                     flown, score))
        who = "teacher" if r == 0 else "learner"
        print(f"round {r}  {rows[-1][1]:6.1f} s  {len(X):7d} samples  loss {rows[-1][3]:.4f}  "
              f"{who} flew median {flown:.0f} cells  validation median {score:.0f} cells",
              flush=True)
        if best is None or score < best:
            best = score
            policy.save(a.out)
        with open(curve_path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["round", "wall_s", "samples", "loss", "flown_affected_median",
                        "validation_affected_median"])
            w.writerows(rows)
    rr = np.array(rows)
    svg = os.path.splitext(a.out)[0] + "-curve.svg"
    write_svg(svg, rr[:, 0], {"learner, validation seeds": rr[:, 5],
                              "whoever flew the round (0: the teacher)": rr[:, 4]},
              f"imitating {a.teacher} on {a.scenario}", "DAgger round", "median affected cells")
    print(f"wrote {a.out} (validation median {best:.0f} cells), {curve_path} and {svg}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
