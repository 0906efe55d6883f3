//! The potentials of the paper's analysis, below both the world and the agents.
//!
//! The control laws descend these potentials (agent crate) and the world measures them for
//! the per-tick log (Ψ, paper eq. 19). One implementation of each potential and of its
//! derivative serves both, so what a law descends and what the world reports cannot drift
//! apart. The equations, with the paper's misprints corrected, are in `docs/design.md` §3.
//!
//! * **Track** (task 1): `U = k_h·Σ_i h(q_i)`, `h = (Q − 1)²` with `Q` the fitted ellipse's
//!   quadratic form; `V_ij = a/r^k` (repulsive).
//! * **Suppress** (task 2): `U = Σ_cells Σ_i b(ln r + d/r)` — every burning cell *attracts*
//!   beyond `d` (eq. 31 as printed pushes away); `V_ij = a(ln r + d0/r)`, attraction beyond
//!   `d0`, repulsion inside it.
//! * **Dead vehicles** (alive mask false) take no part in coverage or spreading, but their
//!   airframes are still there, braking under the failsafe, so they still repel within
//!   `dead_repulsion_m = R`. The potential is the task's repulsive form shifted to vanish at
//!   its cut-off, so it is continuous: track `a(r^−k − R^−k)` for `r < R`; suppress
//!   `a[(ln r + d0/r) − (ln R' + d0/R')]` for `r < R' = min(R, d0)`.
//!
//! Every `1/r` is guarded: distances below [`R_MIN_M`] count as `R_MIN_M`, and two vehicles at
//! exactly the same point push apart along a direction fixed by their ids. Iteration is in
//! index order and nothing is allocated, so the same inputs always give bit-identical output.

use crate::scenario::{Gains, Task};
use crate::state::{CellIndex, FrontEllipse, VehicleState};

/// Shortest distance any potential is evaluated at: keeps every `1/r^n` finite.
pub const R_MIN_M: f64 = 1e-3;

/// The parts of the Lyapunov-like function Ψ = U + V + ½·pᵀp (paper eq. 19).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PsiParts {
    /// Task potential U over the alive UAVs.
    pub u: f64,
    /// Interaction potential: each alive pair once, plus each alive–dead pair's repulsion.
    pub v: f64,
    /// ½·Σ|p_i|² over the alive UAVs.
    pub kinetic: f64,
}

impl PsiParts {
    pub fn psi(&self) -> f64 {
        self.u + self.v + self.kinetic
    }
}

/// Ψ's parts for the whole swarm (the world computes this each tick for the log).
///
/// Uses exactly the potentials whose gradients the paper's law descends, so along the
/// continuous closed loop with every agent alive, dΨ/dt = −c·Σ|p|² ≤ 0 for a static fire.
pub fn psi_parts(
    task: Task,
    gains: &Gains,
    vehicles: &[VehicleState],
    alive: &[bool],
    front: FrontEllipse,
    burning: &[CellIndex],
    cell_m: f64,
) -> PsiParts {
    psi_parts_on(1, task, gains, vehicles, alive, front, burning, cell_m)
}

/// Below this many UAVs Ψ's pairs are summed on one thread.
const MIN_UAVS_FOR_THREADS: usize = 64;

/// [`psi_parts`], its pair values computed on up to `threads` threads and summed on this one
/// in the order [`psi_parts`] takes them: the same bits on any number of threads.
#[allow(clippy::too_many_arguments)]
pub fn psi_parts_on(
    threads: usize,
    task: Task,
    gains: &Gains,
    vehicles: &[VehicleState],
    alive: &[bool],
    front: FrontEllipse,
    burning: &[CellIndex],
    cell_m: f64,
) -> PsiParts {
    let mut parts = PsiParts {
        u: task_potential_on(
            threads, task, gains, vehicles, alive, front, burning, cell_m,
        ),
        ..PsiParts::default()
    };
    for (vi, &alive_i) in vehicles.iter().zip(alive) {
        if alive_i {
            parts.kinetic += 0.5 * (vi.vx_mps * vi.vx_mps + vi.vy_mps * vi.vy_mps);
        }
    }
    let n = vehicles.len();
    // Row i's pair values, in order, to `f`: alive pairs once (j > i), alive–dead pairs from
    // the alive side.
    let row = |i: usize, f: &mut dyn FnMut(f64)| {
        if !alive[i] {
            return;
        }
        let q = vehicles[i].pos();
        for (j, (vj, &alive_j)) in vehicles.iter().zip(alive).enumerate() {
            if j == i || (alive_j && j < i) {
                continue;
            }
            // `away_from`'s distance, without the direction Ψ does not need.
            let r = (q[0] - vj.x_m).hypot(q[1] - vj.y_m);
            if let Some(v) = pair_value(task, gains, alive_j, r) {
                f(v);
            }
        }
    };
    let threads = if n < MIN_UAVS_FOR_THREADS {
        1
    } else {
        threads.clamp(1, n)
    };
    if threads == 1 {
        for i in 0..n {
            row(i, &mut |v| parts.v += v);
        }
        return parts;
    }
    // Contiguous row ranges of about equal pair counts (row i has about n − i).
    let total = n * (n + 1) / 2;
    let mut cuts = vec![0];
    let mut acc = 0;
    for i in 0..n {
        acc += n - i;
        if acc * threads >= total * cuts.len() && cuts.len() < threads {
            cuts.push(i + 1);
        }
    }
    cuts.push(n);
    cuts.dedup();
    let ranges: Vec<std::ops::Range<usize>> = cuts.windows(2).map(|w| w[0]..w[1]).collect();
    let chunks = crate::shares::on_ranges(&ranges, |rows| {
        let mut out = Vec::with_capacity(rows.clone().map(|i| n - i).sum());
        for i in rows {
            row(i, &mut |v| out.push(v));
        }
        out
    });
    for v in chunks.iter().flatten() {
        parts.v += v;
    }
    parts
}

/// The task potential U alone, over the alive UAVs at the positions given. The world
/// evaluates it twice per tick with the positions held and the fire moved, for ∂U/∂t.
pub fn task_potential(
    task: Task,
    gains: &Gains,
    vehicles: &[VehicleState],
    alive: &[bool],
    front: FrontEllipse,
    burning: &[CellIndex],
    cell_m: f64,
) -> f64 {
    assert_eq!(vehicles.len(), alive.len(), "alive mask length");
    let ellipse = ShapeEllipse::new(&front);
    let mut u = 0.0;
    for (vi, &alive_i) in vehicles.iter().zip(alive) {
        if !alive_i {
            continue;
        }
        let q = vi.pos();
        match task {
            Task::Track => {
                if let Some(el) = &ellipse {
                    u += gains.track_k_h * el.h_and_grad(q).0;
                }
            }
            Task::Suppress => {
                for cell in burning {
                    u += suppress_term(gains, q, cell, cell_m);
                }
            }
        }
    }
    u
}

/// One burning cell's term of U for a UAV at `q`.
fn suppress_term(gains: &Gains, q: [f64; 2], cell: &CellIndex, cell_m: f64) -> f64 {
    let qc = cell.centre_m(cell_m);
    let r = (qc[0] - q[0]).hypot(qc[1] - q[1]);
    ln_plus_inverse(gains.suppress_b, gains.suppress_d_m, r.max(R_MIN_M)).0
}

/// Below this many UAV–cell terms U is summed on one thread.
const MIN_TERMS_FOR_THREADS: usize = 16_384;

/// [`task_potential`], its terms (one per live UAV and burning cell) computed on up to
/// `threads` threads and added on this one in [`task_potential`]'s order: the same bits.
#[allow(clippy::too_many_arguments)]
pub fn task_potential_on(
    threads: usize,
    task: Task,
    gains: &Gains,
    vehicles: &[VehicleState],
    alive: &[bool],
    front: FrontEllipse,
    burning: &[CellIndex],
    cell_m: f64,
) -> f64 {
    let live: Vec<[f64; 2]> = vehicles
        .iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .map(|(v, _)| v.pos())
        .collect();
    let threads = threads.min(live.len()).max(1);
    if task != Task::Suppress || threads == 1 || live.len() * burning.len() < MIN_TERMS_FOR_THREADS
    {
        return task_potential(task, gains, vehicles, alive, front, burning, cell_m);
    }
    assert_eq!(vehicles.len(), alive.len(), "alive mask length");
    let parts = crate::shares::on_ranges(&crate::shares::equal_ranges(live.len(), threads), |r| {
        let mut out = Vec::with_capacity(r.len() * burning.len());
        for q in &live[r] {
            for cell in burning {
                out.push(suppress_term(gains, *q, cell, cell_m));
            }
        }
        out
    });
    let mut u = 0.0;
    for t in parts.iter().flatten() {
        u += t;
    }
    u
}

/// `g(r) = s·(ln r + d/r)` and its derivative `s·(1/r − d/r²)`: the suppress task's cell
/// potential (s = b) and its inter-UAV potential (s = a, d = d0). Minimal at r = d.
pub fn ln_plus_inverse(s: f64, d: f64, r: f64) -> (f64, f64) {
    (s * (r.ln() + d / r), s * (1.0 / r - d / (r * r)))
}

/// The interaction potential between a UAV and vehicle j at distance `r`, and its derivative
/// in r; `None` where it is zero (a dead vehicle beyond its repulsion radius).
pub fn pair_potential(task: Task, gains: &Gains, alive_j: bool, r: f64) -> Option<(f64, f64)> {
    let r = r.max(R_MIN_M);
    match task {
        Task::Track => {
            let (a, k) = (gains.track_a, gains.track_k);
            let rk = r.powf(-k);
            let dv = -a * k * rk / r;
            if alive_j {
                Some((a * rk, dv))
            } else {
                let cut_m = gains.dead_repulsion_m;
                (r < cut_m).then(|| (a * (rk - cut_m.powf(-k)), dv))
            }
        }
        Task::Suppress => {
            let (a, d0) = (gains.suppress_a, gains.suppress_d0_m);
            let (v, dv) = ln_plus_inverse(a, d0, r);
            if alive_j {
                Some((v, dv))
            } else {
                let cut_m = gains.dead_repulsion_m.min(d0);
                (r < cut_m).then(|| (v - ln_plus_inverse(a, d0, cut_m).0, dv))
            }
        }
    }
}

/// [`pair_potential`]'s value alone, bit for bit: what Ψ sums over every pair each tick,
/// without the derivative (half of Ψ's cost at 256 UAVs went to the unused derivative and
/// direction).
pub fn pair_value(task: Task, gains: &Gains, alive_j: bool, r: f64) -> Option<f64> {
    let r = r.max(R_MIN_M);
    match task {
        Task::Track => {
            let (a, k) = (gains.track_a, gains.track_k);
            let rk = r.powf(-k);
            if alive_j {
                Some(a * rk)
            } else {
                let cut_m = gains.dead_repulsion_m;
                (r < cut_m).then(|| a * (rk - cut_m.powf(-k)))
            }
        }
        Task::Suppress => {
            let (a, d0) = (gains.suppress_a, gains.suppress_d0_m);
            let v = a * (r.ln() + d0 / r);
            if alive_j {
                Some(v)
            } else {
                let cut_m = gains.dead_repulsion_m.min(d0);
                (r < cut_m).then(|| v - ln_plus_inverse(a, d0, cut_m).0)
            }
        }
    }
}

/// Unit vector from vehicle j toward vehicle i, and their distance. Vehicles at exactly the
/// same point get a direction fixed by their ids, opposite for the two, so they separate
/// deterministically instead of producing NaN.
pub fn away_from(i: usize, qi: [f64; 2], j: usize, qj: [f64; 2]) -> ([f64; 2], f64) {
    let (dx, dy) = (qi[0] - qj[0], qi[1] - qj[1]);
    let r = dx.hypot(dy);
    if r > 0.0 {
        return ([dx / r, dy / r], r);
    }
    let (lo, hi) = (i.min(j), i.max(j));
    // Golden-angle spread so different pairs pick different directions.
    let phi = 2.399_963_229_728_653 * (lo as f64 * 7.0 + hi as f64);
    let (s, c) = phi.sin_cos();
    let sign = if i == lo { 1.0 } else { -1.0 };
    ([sign * c, sign * s], 0.0)
}

/// A valid fitted front in the form the shape function needs.
#[derive(Clone, Copy, Debug)]
pub struct ShapeEllipse {
    xc_m: f64,
    yc_m: f64,
    /// 1/e² and 1/f².
    inv_e2: f64,
    inv_f2: f64,
    cos_a: f64,
    sin_a: f64,
}

impl ShapeEllipse {
    /// `None` if the fit failed or is degenerate (no usable front).
    pub fn new(f: &FrontEllipse) -> Option<Self> {
        let ok = f.valid != 0
            && [f.xc_m, f.yc_m, f.e_m, f.f_m, f.alpha_rad]
                .iter()
                .all(|x| x.is_finite())
            && f.e_m > 0.0
            && f.f_m > 0.0;
        let (sin_a, cos_a) = f.alpha_rad.sin_cos();
        ok.then(|| ShapeEllipse {
            xc_m: f.xc_m,
            yc_m: f.yc_m,
            inv_e2: 1.0 / (f.e_m * f.e_m),
            inv_f2: 1.0 / (f.f_m * f.f_m),
            cos_a,
            sin_a,
        })
    }

    /// `h = (Q − 1)²` at q and its gradient
    /// `2(Q−1)·[(2u/e²)(cosα, sinα) + (2v/f²)(−sinα, cosα)]` (`docs/design.md` §3).
    pub fn h_and_grad(&self, q: [f64; 2]) -> (f64, [f64; 2]) {
        let (dx, dy) = (q[0] - self.xc_m, q[1] - self.yc_m);
        let (ca, sa) = (self.cos_a, self.sin_a);
        let u = ca * dx + sa * dy;
        let v = -sa * dx + ca * dy;
        let qm1 = u * u * self.inv_e2 + v * v * self.inv_f2 - 1.0;
        let (gu, gv) = (2.0 * u * self.inv_e2, 2.0 * v * self.inv_f2);
        let s = 2.0 * qm1;
        (
            qm1 * qm1,
            [s * (gu * ca - gv * sa), s * (gu * sa + gv * ca)],
        )
    }
}

#[cfg(test)]
mod pair_value_tests {
    use super::*;

    #[test]
    fn the_value_alone_is_the_value_of_the_pair_potential_to_the_bit() {
        let gains = crate::presets::by_name("paper-track-static")
            .unwrap()
            .control;
        for task in [Task::Track, Task::Suppress] {
            for alive in [true, false] {
                for k in 0..20_000 {
                    let r = 1e-4 * 1.0012f64.powi(k);
                    let full = pair_potential(task, &gains, alive, r).map(|p| p.0.to_bits());
                    assert_eq!(
                        pair_value(task, &gains, alive, r).map(f64::to_bits),
                        full,
                        "{task:?} {alive} r {r}"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> Gains {
        crate::presets::by_name("paper-suppress-single")
            .unwrap()
            .control
    }

    fn at(x_m: f64, y_m: f64) -> VehicleState {
        VehicleState {
            x_m,
            y_m,
            ..Default::default()
        }
    }

    /// Ψ summed from pair values computed on several threads has the bits of the one-thread
    /// sum (the order of the additions is kept), with dead UAVs among 200 and both tasks.
    #[test]
    fn psi_on_threads_is_the_one_thread_sum_bit_for_bit() {
        let mut rng = crate::rng::SplitMix64::new(7);
        let vs: Vec<VehicleState> = (0..200)
            .map(|_| VehicleState {
                vx_mps: rng.uniform(-3.0, 3.0),
                vy_mps: rng.uniform(-3.0, 3.0),
                ..at(rng.uniform(0.0, 100.0), rng.uniform(0.0, 100.0))
            })
            .collect();
        let alive: Vec<bool> = (0..200).map(|i| i % 7 != 3).collect();
        // Enough cells that U's terms (UAVs × cells) are summed on the threads too.
        let burning: Vec<CellIndex> = (0..100)
            .map(|k| CellIndex {
                ix: 30 + k % 10,
                iy: 40 + k / 10,
            })
            .collect();
        for task in [Task::Track, Task::Suppress] {
            let f = FrontEllipse {
                xc_m: 50.0,
                yc_m: 50.0,
                e_m: 20.0,
                f_m: 10.0,
                valid: 1,
                ..Default::default()
            };
            let one = psi_parts_on(1, task, &gains(), &vs, &alive, f, &burning, 1.0);
            for threads in [2, 3, 8] {
                let p = psi_parts_on(threads, task, &gains(), &vs, &alive, f, &burning, 1.0);
                assert_eq!(p.v.to_bits(), one.v.to_bits(), "{task:?} on {threads}");
                assert_eq!(p.u.to_bits(), one.u.to_bits(), "U, {task:?} on {threads}");
                assert_eq!(p.psi().to_bits(), one.psi().to_bits());
            }
        }
    }

    #[test]
    fn h_is_zero_on_the_ellipse_and_its_gradient_vanishes_there() {
        let f = FrontEllipse {
            xc_m: 10.0,
            yc_m: -5.0,
            e_m: 8.0,
            f_m: 3.0,
            alpha_rad: 0.7,
            valid: 1,
            _pad: 0,
        };
        let el = ShapeEllipse::new(&f).unwrap();
        for k in 0..16 {
            let t = k as f64 * std::f64::consts::TAU / 16.0;
            let (u, v) = (8.0 * t.cos(), 3.0 * t.sin());
            let (s, c) = 0.7f64.sin_cos();
            let q = [10.0 + c * u - s * v, -5.0 + s * u + c * v];
            let (h, g) = el.h_and_grad(q);
            assert!(
                h < 1e-24 && g[0].abs() < 1e-12 && g[1].abs() < 1e-12,
                "{h} {g:?}"
            );
        }
        assert!(ShapeEllipse::new(&FrontEllipse { valid: 0, ..f }).is_none());
    }

    #[test]
    fn psi_counts_pairs_once_and_the_dead_only_within_their_cut_off() {
        let g = gains();
        let vs = [at(0.0, 0.0), at(20.0, 0.0), at(1.0, 0.0)];
        let both = psi_parts(
            Task::Suppress,
            &g,
            &vs[..2],
            &[true, true],
            FrontEllipse::default(),
            &[],
            1.0,
        );
        let (v01, _) = ln_plus_inverse(g.suppress_a, g.suppress_d0_m, 20.0);
        assert_eq!(both.v, v01, "one alive pair counted once");
        // A dead vehicle 1 m from agent 0 (inside the 3 m cut-off) and 19 m from agent 1.
        let with_dead = psi_parts(
            Task::Suppress,
            &g,
            &vs,
            &[true, true, false],
            FrontEllipse::default(),
            &[],
            1.0,
        );
        let cut = g.dead_repulsion_m.min(g.suppress_d0_m);
        let dead = ln_plus_inverse(g.suppress_a, g.suppress_d0_m, 1.0).0
            - ln_plus_inverse(g.suppress_a, g.suppress_d0_m, cut).0;
        assert!((with_dead.v - (v01 + dead)).abs() < 1e-12, "{with_dead:?}");
    }
}
