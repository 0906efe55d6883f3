#!/usr/bin/env python3
"""An independent reference of Haksar & Schwager's lattice forest fire benchmark (IROS 2018).

Written from their published rules (their 2018 code, `docs/benchmarks.md` sections 1-3), in
their coordinates (x, y 1-based, y up), with Python's own random generator: it shares no code
and no random stream with firefleet, so it checks firefleet's lattice statistically (the
burn statistics over many seeds), not draw for draw.

    python3 scripts/lattice_reference.py --seeds 200 --uavs 0          # uncontrolled
    python3 scripts/lattice_reference.py --seeds 200 --uavs 10         # their heuristic
    python3 scripts/lattice_reference.py --seeds 200 --uavs 10 --capped

Prints one JSON object: per-episode healthy fractions and fire steps, their means, and their
adjusted score. Pure Python, no dependencies.
"""

import argparse
import json
import math
import random

GRID = 50
ALPHA = 0.2763
BETA = math.exp(-1 / 10)
DBETA = 0.15 / 0.2763
ACT_REPEAT = 6
CAPACITY = 10
BASE = (5, 5)
HEALTHY, BURNING, BURNT = 0, 1, 2
NEIGHBOURS = [(-1, 0), (1, 0), (0, -1), (0, 1)]
MOVES = {1: (-1, 1), 2: (0, 1), 3: (1, 1), 4: (-1, 0), 5: (1, 0), 6: (-1, -1), 7: (0, -1), 8: (1, -1)}
LEFT = {1: [6, 4], 2: [4, 1], 3: [1, 2], 5: [2, 3], 8: [3, 5], 7: [5, 8], 6: [8, 7], 4: [7, 6]}
RIGHT = {1: 2, 2: 3, 3: 5, 5: 8, 8: 7, 7: 6, 6: 4, 4: 1}


class Forest:
    def __init__(self, rng, block=4):
        self.rng = rng
        self.state = {}
        c = math.ceil(GRID / 2)
        deltas = range(-1, 3) if block == 4 else range(-5, 5)
        self.fires = [(c + dx, c + dy) for dx in deltas for dy in deltas]
        for f in self.fires:
            self.state[f] = BURNING
        self.iter = 1  # the ignition counts as fire step 1, as theirs

    def at(self, p):
        x, y = p
        if 1 <= x <= GRID and 1 <= y <= GRID:
            return self.state.get(p, HEALTHY)
        return None

    def step(self, treated):
        add, checked = [], set()
        for (x, y) in self.fires:
            for dx, dy in NEIGHBOURS:
                n = (x + dx, y + dy)
                if self.at(n) == HEALTHY and n not in checked:
                    k = sum(1 for ex, ey in NEIGHBOURS if self.at((n[0] + ex, n[1] + ey)) == BURNING)
                    if self.rng.random() <= 1 - (1 - ALPHA) ** k:
                        add.append(n)
                    checked.add(n)
        keep = []
        for f in self.fires:
            delta = DBETA if f in treated else 0.0
            if self.rng.random() > BETA - delta:
                self.state[f] = BURNT
            else:
                keep.append(f)
        for n in add:
            self.state[n] = BURNING
        self.fires = keep + add
        self.iter += 1

    def healthy_fraction(self):
        return 1 - len(self.state) / GRID**2


def seen(forest, p):
    s = forest.at(p)
    return HEALTHY if s is None else s


def approach(pos, centre):
    best = None
    for idx, a in enumerate([2, 5, 7, 4, 1, 3, 8, 6]):
        n = (pos[0] + MOVES[a][0], pos[1] + MOVES[a][1])
        score = abs(centre - n[0]) + abs(centre - n[1]) - (8 - idx) * 0.1
        cand = (score, n, a)
        if best is None or cand < best:
            best = cand
    return best[1]


def heuristic(k, pos, forest, seen_fire, centre, close):
    x, y = pos
    if seen(forest, pos) in (BURNING, BURNT) or seen_fire:
        seen_fire = True
        cx, cy = x - centre, y - centre
        norm = math.hypot(cx, cy)
        cx, cy = cx / norm, cy / norm
        best = None
        for a in range(1, 9):
            dx, dy = MOVES[a]
            m = math.hypot(dx, dy)
            cand = (cx * dy / m - cy * dx / m, (x + dx, y + dy), a)
            if best is None or cand < best:
                best = cand
        _, tan, act = best
        target = lambda a: (x + MOVES[a][0], y + MOVES[a][1])
        out = next((target(a) for a in LEFT[act] if seen(forest, target(a)) == BURNING), None)
        if out is None:
            out = next((target(a) for a in LEFT[act] if seen(forest, target(a)) == BURNT), None)
        new = out if out is not None else tan
        if out is None and seen(forest, tan) == HEALTHY:
            healthy = sum(1 for dx, dy in MOVES.values() if seen(forest, (tan[0] + dx, tan[1] + dy)) == HEALTHY)
            if healthy >= 6:
                new = target(RIGHT[act])
        if close is not None:
            cid, cpos = close
            if math.hypot(new[0] - cpos[0], new[1] - cpos[1]) <= 1 and k > cid:
                new = pos
        return new, seen_fire
    return approach(pos, centre), seen_fire


def episode(seed, uavs, capped, block):
    rng = random.Random(seed)
    forest = Forest(rng, block)
    spawn = list(range(GRID // 3 // 2, GRID, GRID // 3))
    perturb = list(range(-GRID // 3 // 2 + 1, GRID // 3 // 2 + 1))
    pos = [(rng.choice(spawn) + rng.choice(perturb), rng.choice(spawn) + rng.choice(perturb)) for _ in range(uavs)]
    seen_fire = [False] * uavs
    cap = [CAPACITY] * uavs
    centre = (GRID + 1) / 2
    control, repeat = set(), 1
    while forest.fires:
        new_pos = list(pos)
        for k in range(uavs):
            others = [(abs(pos[j][0] - pos[k][0]) + abs(pos[j][1] - pos[k][1]), j, pos[j]) for j in range(uavs) if j != k]
            close = min(others)[1:] if others else None
            nxt, seen_fire[k] = heuristic(k, pos[k], forest, seen_fire[k], centre, close)
            hits = [p for p in (pos[k], nxt) if forest.at(p) == BURNING]
            hits = list(dict.fromkeys(hits))
            if capped:
                for p in hits:
                    cap[k] -= 1
                    control.add(p)
                    if cap[k] <= 0:
                        break
                if cap[k] <= 0:
                    seen_fire[k], cap[k], nxt = False, CAPACITY, BASE
            else:
                control.update(hits)
            new_pos[k] = nxt
        if repeat % ACT_REPEAT == 0:
            forest.step(control)
            control, repeat = set(), 1
        else:
            repeat += 1
        pos = new_pos
    return forest.healthy_fraction(), forest.iter


def adjusted_score(fracs):
    mean = sum(fracs) / len(fracs)
    above = [f for f in fracs if f >= mean]
    return len(above) / len(fracs) * (sum(above) / len(above)) * 100


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=200, help="episodes, seeds 0..N-1")
    ap.add_argument("--uavs", type=int, default=0, help="UAVs flying their heuristic (0: uncontrolled)")
    ap.add_argument("--capped", action="store_true", help="their water cap (10 treatments, base at (5, 5))")
    ap.add_argument("--block", type=int, default=4, choices=[4, 10], help="the initial fire: 4x4 or 10x10")
    args = ap.parse_args()
    runs = [episode(s, args.uavs, args.capped, args.block) for s in range(args.seeds)]
    fracs = [r[0] for r in runs]
    steps = [r[1] for r in runs]
    print(json.dumps({
        "seeds": args.seeds, "uavs": args.uavs, "capped": args.capped, "block": args.block,
        "healthy_fraction_mean": sum(fracs) / len(fracs),
        "steps_mean": sum(steps) / len(steps),
        "adjusted_score": adjusted_score(fracs),
        "healthy_fraction": fracs, "steps": steps,
    }))


if __name__ == "__main__":
    main()
