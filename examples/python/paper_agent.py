"""The paper's gradient laws (Kumar, Cohen & HomChaudhuri 2011) in numpy, flown as a firefleet
agent program: `firefleet run --agent-cmd "python examples/python/paper_agent.py"`.

    u_i = −∇U − ∇V − c·p_i

* track (task 1): the shape function h = (Q − 1)² of the fitted front ellipse pulls the UAV
  onto the front (weight k_h); V = a/r^k spreads the UAVs along it. No valid front: brake.
* suppress (task 2): every burning cell pulls with f'(r) = b(1/r − d/r²) toward itself;
  V = a(ln r + d0/r) keeps the swarm together yet spread over the fire.
* vehicles flown by the failsafe (alive mask clear) only repel, within dead_repulsion_m.
* finite tanks (suppress): an empty UAV flies to the nearest base, damped, the others only
  repelling within dead_repulsion_m; the world refills it there and it fights again.

What it leaves out: the far field (`[control] far_field_theta`, Barnes–Hut groups of far
cells), which the Rust law switches to above `far_field_min_cells` sensed cells. Here every
sum is exact, so in such worlds the two differ by the far field's error (within 1 %);
with `far_field_theta = 0` they fly the same again.

A port of agent/src/laws/paper.rs and common/src/potential.rs that flies bit for bit what the
Rust law flies. What that takes, beyond the same formulas in the same order of operations:
* sums in index order (cells as the broadcast lists them, then the other vehicles by id),
  one after the other as Rust's loop adds them: `np.add.accumulate` is sequential, while
  `np.sum`/`np.add.reduce` sum pairwise and would round differently;
* libm's hypot (`np.hypot`; Python's math.hypot is another algorithm) and libm's pow
  (`math.pow`; numpy's vectorised power may use other kernels, e.g. SVML on AVX-512).
"""

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import firefleet_agent as ff  # noqa: E402

#: Shortest distance any potential is evaluated at: keeps every 1/r^n finite.
R_MIN_M = 1e-3
#: Coincident vehicles push apart along a direction fixed by their ids (golden angle).
GOLDEN_ANGLE = 2.399_963_229_728_653


def in_order(start, terms):
    """start + terms[0] + terms[1] + …, added one after the other (as a Rust loop does)."""
    if len(terms) == 0:
        return float(start)
    return float(np.add.accumulate(np.concatenate(([start], terms)))[-1])


def suppress_pull(obs, g, x, y):
    """Σ over burning cells of −∇ b(ln r + d/r): toward each cell beyond d."""
    b, d = g["suppress_b"], g["suppress_d_m"]
    dx = obs.cells[:, 0] - x
    dy = obs.cells[:, 1] - y
    r = np.hypot(dx, dy)
    keep = r != 0.0  # exactly over a centre: no direction
    if not keep.all():
        dx, dy, r = dx[keep], dy[keep], r[keep]
    rr = np.maximum(r, R_MIN_M)
    df = b * (1.0 / rr - d / (rr * rr))
    return df * dx / r, df * dy / r


def track_pull(front, k_h, x, y):
    """−k_h·∇h at (x, y), or None without a usable front."""
    ok = (
        front.valid
        and all(math.isfinite(v) for v in front[:5])
        and front.e_m > 0.0
        and front.f_m > 0.0
    )
    if not ok:
        return None
    sa, ca = math.sin(front.alpha_rad), math.cos(front.alpha_rad)
    inv_e2 = 1.0 / (front.e_m * front.e_m)
    inv_f2 = 1.0 / (front.f_m * front.f_m)
    dx, dy = x - front.xc_m, y - front.yc_m
    u = ca * dx + sa * dy
    v = -sa * dx + ca * dy
    qm1 = u * u * inv_e2 + v * v * inv_f2 - 1.0
    gu, gv = 2.0 * u * inv_e2, 2.0 * v * inv_f2
    s = 2.0 * qm1
    return -(k_h * (s * (gu * ca - gv * sa))), -(k_h * (s * (gu * sa + gv * ca)))


def pair_push(obs, g, i, x, y, alive=None):
    """Per other vehicle j (by id): the terms −V'(r)·(q_i − q_j)/r, as (jx, jy).

    `alive` overrides the broadcast's mask (all False: collision avoidance only)."""
    n = obs.n
    others = np.array([j for j in range(n) if j != i], dtype=np.int64)
    if len(others) == 0:
        return np.empty(0), np.empty(0)
    dx = x - obs.x[others]
    dy = y - obs.y[others]
    r = np.hypot(dx, dy)
    alive = (obs.alive if alive is None else alive)[others]
    with np.errstate(invalid="ignore", divide="ignore"):
        ex, ey = dx / r, dy / r
    for k in np.flatnonzero(r == 0.0):
        # Coincident: a direction fixed by the two ids, opposite for the two.
        j = int(others[k])
        lo, hi = min(i, j), max(i, j)
        phi = GOLDEN_ANGLE * (lo * 7.0 + hi)
        sign = 1.0 if i == lo else -1.0
        ex[k], ey[k] = sign * math.cos(phi), sign * math.sin(phi)
    rr = np.maximum(r, R_MIN_M)
    if obs.task == "track":
        a, k = g["track_a"], g["track_k"]
        rk = np.array([math.pow(v, -k) for v in rr.tolist()])
        dv = -a * k * rk / rr
        cut = g["dead_repulsion_m"]
    else:
        a, d0 = g["suppress_a"], g["suppress_d0_m"]
        dv = a * (1.0 / rr - d0 / (rr * rr))
        cut = min(g["dead_repulsion_m"], d0)
    use = alive | (rr < cut)  # the dead repel only within their cut-off
    return -(dv * ex)[use], -(dv * ey)[use]


#: Cruise speed to a base when the scenario sets no speed limit (Rust: RETURN_SPEED_MPS).
RETURN_SPEED_MPS = 5.0


def to_base(obs, g):
    """An empty UAV's command: to the nearest base (ties: the lower index), damped, clear of
    the others within dead_repulsion_m (as if they were dead). None without a base."""
    if len(obs.bases) == 0:
        return None
    x, y, vx, vy = obs.me()
    dist = np.hypot(obs.bases[:, 0] - x, obs.bases[:, 1] - y)
    bx, by = (float(v) for v in obs.bases[int(np.argmin(dist))])
    vmax = float(obs.scenario["vehicle"]["max_speed_mps"])
    cruise = vmax if vmax > 0.0 else RETURN_SPEED_MPS
    c = g["c_damping"]
    k = 0.25 * c * c
    fx, fy = k * (bx - x), k * (by - y)
    f = float(np.hypot(fx, fy))
    cap = c * cruise
    if f > cap:
        fx, fy = fx * (cap / f), fy * (cap / f)
    ux, uy = fx - c * vx, fy - c * vy
    px, py = pair_push(obs, g, obs.id, x, y, alive=np.zeros(obs.n, dtype=bool))
    return in_order(ux, px), in_order(uy, py)


def control(obs):
    g = obs.scenario["control"]
    i = obs.id
    x, y, vx, vy = obs.me()
    c = g["c_damping"]
    if obs.task == "suppress" and obs.tank is not None and obs.tank[0] == 0:
        u = to_base(obs, g)
        if u is not None:
            return u
    ux, uy = -c * vx, -c * vy
    if obs.task == "track":
        pull = track_pull(obs.front, g["track_k_h"], x, y)
        if pull is None:
            return ux, uy  # no front known: hold still rather than chase a stale one
        ux, uy = ux + pull[0], uy + pull[1]
    elif obs.task == "suppress":
        tx, ty = suppress_pull(obs, g, x, y)
        ux, uy = in_order(ux, tx), in_order(uy, ty)
    else:
        raise ValueError(f"unknown task {obs.task!r}")
    px, py = pair_push(obs, g, i, x, y)
    return in_order(ux, px), in_order(uy, py)


if __name__ == "__main__":
    ff.run(control)
