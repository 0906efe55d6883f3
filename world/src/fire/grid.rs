//! The fire as a grid of cells, each burning cell a Huygens point source (`docs/design.md` §3).
//!
//! A cell that ignites at `t0` ignites each neighbour at distance ρ in direction ψ (from θ)
//! at `t0 + ρ/r(ψ)` if it still burns then, so the burnt shape of a point ignition follows
//! the closed-form ellipse (the paper's Fig. 1b). The simulation is event driven: igniting a
//! cell schedules its neighbours' ignitions on a priority queue, burnouts wait in a FIFO, so
//! the cost of a step scales with the burning cells, never with the (up to 2000×2000) grid.

use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

use firefleet_common::CellIndex;

use super::spread::SpreadRates;

mod lattice;
pub use lattice::Lattice;

/// What a cell is doing.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CellState {
    /// Fuel not yet reached by the fire.
    Unburnt = 0,
    /// On fire: a Huygens source for its neighbours, a target for the suppress task.
    Burning = 1,
    /// Burnt out after its residence time; never burns again.
    Burnt = 2,
    /// Put out by a UAV; never burns again and ignites nothing from then on.
    Suppressed = 3,
    /// No fuel (a fuel map's 0 or NODATA: a river, a road, rock): never burns, and fire does
    /// not cross it.
    Unburnable = 4,
}

/// Marks "this ignition came from outside the grid" (an ignition point, not a cell).
const NO_SOURCE: u32 = u32::MAX;
/// Position-index value of a cell that is not in the burning list.
const NOT_BURNING: u32 = u32::MAX;

/// A pending ignition of `target` by `source` at `time_s`.
///
/// Ordered so that `BinaryHeap` (a max-heap) pops the earliest time first, ties broken by the
/// target then the source index: the run is deterministic whatever the push order. Times are
/// finite by construction, and `total_cmp` orders floats without NaN surprises anyway.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct Ignition {
    time_s: f64,
    target: u32,
    source: u32,
}

impl Eq for Ignition {}

impl Ord for Ignition {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .time_s
            .total_cmp(&self.time_s)
            .then_with(|| other.target.cmp(&self.target))
            .then_with(|| other.source.cmp(&self.source))
    }
}

impl PartialOrd for Ignition {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A Huygens neighbour: cell offset and how long the fire takes to get there (in uniform
/// fuel of multiplier 1).
#[derive(Clone, Copy, Debug)]
struct Neighbour {
    dx: i32,
    dy: i32,
    delay_s: f64,
}

/// The neighbour table of `rates`: every offset within the Euclidean disc of radius `n`
/// cells, with its delay (offsets the fire never reaches, R = 0, are left out).
fn neighbour_table(rates: &SpreadRates, cell_m: f64, n: u32) -> Vec<Neighbour> {
    let n = n.max(1) as i32;
    let (sin_t, cos_t) = rates.theta_rad.sin_cos();
    let mut neighbours = Vec::new();
    for dy in -n..=n {
        for dx in -n..=n {
            if (dx, dy) == (0, 0) || dx * dx + dy * dy > n * n {
                continue;
            }
            let (x, y) = (dx as f64 * cell_m, dy as f64 * cell_m);
            let along = x * sin_t + y * cos_t;
            let across = x * cos_t - y * sin_t;
            let rate = rates.rate_in_direction(across.atan2(along));
            let delay_s = x.hypot(y) / rate;
            // A fire that does not spread (R = 0) has no finite delays: no neighbours.
            if delay_s.is_finite() {
                neighbours.push(Neighbour { dx, dy, delay_s });
            }
        }
    }
    neighbours
}

/// The cells the straight line from a cell's centre to the centre of the cell `(dx, dy)`
/// away crosses, each with the fraction of the line's length inside it (the fractions add up
/// to 1). Where the line passes exactly through a corner, the two cells that meet there
/// diagonally are included with weight 0: fire never slips between two unburnable cells that
/// touch at a corner. Fire from a cell to its neighbour takes `delay × Σ weight / fuel`, the
/// travel time along the line through each cell's fuel, and never arrives if any cell on the
/// line is unburnable.
fn path_cells(dx: i32, dy: i32) -> Vec<(i32, i32, f64)> {
    let (ax, ay) = (dx.unsigned_abs() as i64, dy.unsigned_abs() as i64);
    // Crossings of cell boundaries as exact fractions num/den of the way, den = 2·ax·ay
    // (a boundary at half-integer h along x is crossed at t = h/|dx|).
    let den = 2 * ax.max(1) * ay.max(1);
    let mut ts: Vec<i64> = vec![0, den];
    for k in 0..ax {
        ts.push((2 * k + 1) * den / (2 * ax));
    }
    for k in 0..ay {
        ts.push((2 * k + 1) * den / (2 * ay));
    }
    ts.sort_unstable();
    let (sx, sy) = (dx.signum(), dy.signum());
    let mut out: Vec<(i32, i32, f64)> = Vec::new();
    let mut add = |c: (i32, i32), w: f64| match out.iter_mut().find(|e| (e.0, e.1) == c) {
        Some(e) => e.2 += w,
        None => out.push((c.0, c.1, w)),
    };
    let cell_at = |num2: i64| -> (i32, i32) {
        // num2 is twice the numerator of a point strictly inside an interval.
        let f = |d: i32| ((num2 as f64 * d as f64) / (2.0 * den as f64)).round() as i32;
        (f(dx), f(dy))
    };
    for w in ts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b == a {
            // Both axes crossed at once: a corner. The diagonal neighbours there are touched.
            let (cx, cy) = cell_at(2 * a - 1);
            add((cx + sx, cy), 0.0);
            add((cx, cy + sy), 0.0);
            continue;
        }
        add(cell_at(a + b), (b - a) as f64 / den as f64);
    }
    out
}

/// The grid fire model. Cell `(ix, iy)` spans `[ix·cell_m, (ix+1)·cell_m) × [iy·cell_m, …)`.
///
/// Memory per cell: 1 byte of state, 4 bytes of ignition time (f32: ~10 ms resolution over a
/// day, only reported, never used to decide anything) and 4 bytes of burning-list position,
/// i.e. 36 MB for 2000×2000 cells.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(try_from = "GridState<'static>")]
pub struct FireGrid {
    cols: usize,
    rows: usize,
    cell_m: f64,
    rates: SpreadRates,
    residence_s: f64,
    neighbourhood_cells: u32,
    /// Neighbour offsets with their ignition delays in uniform fuel, computed when the rates
    /// are set.
    neighbours: Vec<Neighbour>,
    /// With a fuel map: 1/multiplier per cell (∞ unburnable).
    slowness: Option<Vec<f32>>,
    /// With a fuel map, per neighbour: the cells on the line to it ([`path_cells`]).
    paths: Vec<Vec<(i32, i32, f64)>>,
    state: Vec<CellState>,
    /// When each cell ignited, s (NaN while unburnt).
    ignition_s: Vec<f32>,
    /// Index of each burning cell in `burning`, for O(1) removal.
    burning_pos: Vec<u32>,
    burning: Vec<CellIndex>,
    pending: BinaryHeap<Ignition>,
    /// Burnout times in ignition order; sorted because ignitions are processed in time order
    /// and the residence time is one constant.
    burnouts: VecDeque<(f64, u32)>,
    time_s: f64,
    affected: usize,
    burnt: usize,
    suppressed: usize,
    /// Burning cells in the grid's outermost ring of cells, and when the first cell there
    /// ignited (fire time): the terrain edge is a firebreak nobody asked for, so its contact
    /// with the fire is measured.
    edge_burning: usize,
    edge_first_ignition_s: Option<f64>,
    /// Cells that started or stopped burning since [`FireGrid::take_changes`] (drained every
    /// tick by the world; not part of a checkpoint, taken at a tick's top when it is empty).
    changes: Vec<(CellIndex, i8)>,
    /// The lattice model's rules and state ([`FireGrid::with_lattice`]); `None`: Huygens.
    lattice: Option<Box<Lattice>>,
}

impl FireGrid {
    /// An unburnt grid of `cols × rows` square cells of side `cell_m` metres. A cell burns for
    /// `residence_s` seconds; its Huygens neighbours are the cells within
    /// `neighbourhood_cells` cells (Euclidean; radius 3 gives 28 neighbours). A radius of 0 is
    /// raised to 1, or the fire could never spread.
    pub fn new(
        cols: usize,
        rows: usize,
        cell_m: f64,
        rates: SpreadRates,
        residence_s: f64,
        neighbourhood_cells: u32,
    ) -> Self {
        assert!(cols > 0 && rows > 0, "empty fire grid");
        assert!(
            cols * rows < NO_SOURCE as usize,
            "fire grid too large for u32 cell indices"
        );
        assert!(cell_m > 0.0 && cell_m.is_finite(), "cell side must be > 0");
        let neighbours = neighbour_table(&rates, cell_m, neighbourhood_cells);
        let cells = cols * rows;
        FireGrid {
            cols,
            rows,
            cell_m,
            rates,
            residence_s,
            neighbourhood_cells,
            neighbours,
            slowness: None,
            paths: Vec::new(),
            state: vec![CellState::Unburnt; cells],
            ignition_s: vec![f32::NAN; cells],
            burning_pos: vec![NOT_BURNING; cells],
            burning: Vec::new(),
            pending: BinaryHeap::new(),
            burnouts: VecDeque::new(),
            time_s: 0.0,
            affected: 0,
            burnt: 0,
            suppressed: 0,
            edge_burning: 0,
            edge_first_ignition_s: None,
            changes: Vec::new(),
            lattice: None,
        }
    }

    /// Gives the grid a fuel map: `multipliers[iy·cols + ix]` multiplies the spread rates in
    /// that cell; 0 (or less, or NaN) makes it unburnable. Call it before the first ignition.
    /// Fire from a cell to a neighbour travels the straight line between their centres, each
    /// stretch at the rate of the cell it crosses (see [`path_cells`]).
    pub fn with_fuel(mut self, multipliers: &[f32]) -> Self {
        assert_eq!(
            multipliers.len(),
            self.cols * self.rows,
            "one multiplier a cell"
        );
        assert_eq!(self.affected, 0, "fuel is set before the fire starts");
        let slowness: Vec<f32> = multipliers
            .iter()
            .map(|&m| if m > 0.0 { 1.0 / m } else { f32::INFINITY })
            .collect();
        for (st, s) in self.state.iter_mut().zip(&slowness) {
            if s.is_infinite() {
                *st = CellState::Unburnable;
            }
        }
        self.slowness = Some(slowness);
        self.paths = self
            .neighbours
            .iter()
            .map(|nb| path_cells(nb.dx, nb.dy))
            .collect();
        self
    }

    /// The fuel multiplier of cell `(ix, iy)` (1 without a fuel map, 0 unburnable).
    pub fn fuel(&self, ix: u32, iy: u32) -> f64 {
        match &self.slowness {
            Some(s) => 1.0 / s[iy as usize * self.cols + ix as usize] as f64,
            None => 1.0,
        }
    }

    /// Changes the spread rates (a wind shift) at the grid's current time. The fire keeps the
    /// progress it made: an ignition scheduled from a burning cell s to a neighbour at
    /// `t0 + d_old` (s ignited at `t0`, so by now a fraction `p = (now − t0)/d_old` of the way
    /// was covered) is rescheduled to `now + (1 − p)·d_new`, the rest of the way at the new
    /// rate — and a neighbour that the old rates would not have reached before s burns out
    /// may now be. Ignition points from outside (not yet due) keep their times. Deterministic:
    /// the queue's order depends only on times and cell indices.
    pub fn set_rates(&mut self, rates: SpreadRates) {
        let old = std::mem::replace(
            &mut self.neighbours,
            neighbour_table(&rates, self.cell_m, self.neighbourhood_cells),
        );
        self.rates = rates;
        if self.slowness.is_some() {
            self.paths = self
                .neighbours
                .iter()
                .map(|nb| path_cells(nb.dx, nb.dy))
                .collect();
        }
        let old_delay: std::collections::HashMap<(i32, i32), f64> =
            old.iter().map(|nb| ((nb.dx, nb.dy), nb.delay_s)).collect();
        let old_paths: Vec<Vec<(i32, i32, f64)>> =
            old.iter().map(|nb| path_cells(nb.dx, nb.dy)).collect();
        let old_index: std::collections::HashMap<(i32, i32), usize> = old
            .iter()
            .enumerate()
            .map(|(k, nb)| ((nb.dx, nb.dy), k))
            .collect();
        let mut pending: Vec<Ignition> = std::mem::take(&mut self.pending)
            .into_vec()
            .into_iter()
            .filter(|e| e.source == NO_SOURCE)
            .collect();
        let now = self.time_s;
        for &(burnout_s, idx) in &self.burnouts {
            if self.state[idx as usize] != CellState::Burning {
                continue;
            }
            let t0 = burnout_s - self.residence_s;
            let (ix, iy) = (
                (idx as usize % self.cols) as i32,
                (idx as usize / self.cols) as i32,
            );
            for (k, nb) in self.neighbours.iter().enumerate() {
                let (nx, ny) = (ix + nb.dx, iy + nb.dy);
                if nx < 0 || ny < 0 || nx as usize >= self.cols || ny as usize >= self.rows {
                    continue;
                }
                let target = ny as usize * self.cols + nx as usize;
                if self.state[target] != CellState::Unburnt {
                    continue;
                }
                let path: &[(i32, i32, f64)] = self.paths.get(k).map_or(&[], |p| p.as_slice());
                let d_new = self.path_delay(ix, iy, nb.delay_s, path);
                if !d_new.is_finite() {
                    continue;
                }
                let p = match old_delay.get(&(nb.dx, nb.dy)) {
                    Some(&d) => {
                        let kp = old_index[&(nb.dx, nb.dy)];
                        let d_old = self.path_delay(ix, iy, d, &old_paths[kp]);
                        if d_old.is_finite() && d_old > 0.0 {
                            ((now - t0) / d_old).clamp(0.0, 1.0)
                        } else {
                            0.0
                        }
                    }
                    None => 0.0,
                };
                let time_s = now + (1.0 - p) * d_new;
                if time_s < burnout_s {
                    pending.push(Ignition {
                        time_s,
                        target: target as u32,
                        source: idx,
                    });
                }
            }
        }
        self.pending = pending.into();
    }

    /// The delay from cell `(ix, iy)` along `path` (uniform-fuel delay `delay_s`): with a
    /// fuel map the travel time through each cell's fuel, ∞ across an unburnable one.
    fn path_delay(&self, ix: i32, iy: i32, delay_s: f64, path: &[(i32, i32, f64)]) -> f64 {
        let Some(slow) = &self.slowness else {
            return delay_s;
        };
        let mut sum = 0.0;
        for &(dx, dy, w) in path {
            let s = slow[(iy + dy) as usize * self.cols + (ix + dx) as usize];
            if s.is_infinite() {
                return f64::INFINITY;
            }
            sum += w * s as f64;
        }
        delay_s * sum
    }

    /// Cells that started burning (`+1`) or stopped (`−1`: burnt out or put out) since the
    /// last call, in the order it happened: what changed U between two ticks.
    pub fn take_changes(&mut self) -> Vec<(CellIndex, i8)> {
        std::mem::take(&mut self.changes)
    }

    /// Ignites the cell containing `(x_m, y_m)` at `t_s`. Points off the grid are ignored.
    /// A time in the past (before [`time_s`](Self::time_s)) means "now": the history up to
    /// now has already been simulated. A future time is scheduled and happens during
    /// [`advance_to`](Self::advance_to).
    pub fn ignite_at(&mut self, x_m: f64, y_m: f64, t_s: f64) {
        let Some(idx) = self.cell_at(x_m, y_m) else {
            return;
        };
        let t = if t_s.is_finite() {
            t_s.max(self.time_s)
        } else {
            self.time_s
        };
        if t <= self.time_s {
            if self.state[idx as usize] == CellState::Unburnt {
                self.ignite(idx, t);
            }
        } else {
            self.pending.push(Ignition {
                time_s: t,
                target: idx,
                source: NO_SOURCE,
            });
        }
    }

    /// Runs the fire forward to `t_s` (a time not later than now does nothing): processes
    /// every burnout and ignition due by then in time order; at equal times burnouts first,
    /// since a source that burns out at `t` no longer ignites anything at `t`.
    pub fn advance_to(&mut self, t_s: f64) {
        if t_s.is_nan() || t_s <= self.time_s {
            return;
        }
        if self.lattice.is_some() {
            self.advance_lattice(t_s);
            return;
        }
        loop {
            let next_burnout = self.burnouts.front().map(|&(t, _)| t);
            let next_ignition = self.pending.peek().map(|e| e.time_s);
            match (next_burnout, next_ignition) {
                (Some(tb), ti) if tb <= t_s && ti.is_none_or(|ti| tb <= ti) => {
                    let (_, idx) = self.burnouts.pop_front().expect("peeked");
                    // A suppressed cell stays suppressed.
                    if self.state[idx as usize] == CellState::Burning {
                        self.state[idx as usize] = CellState::Burnt;
                        self.burnt += 1;
                        self.remove_burning(idx);
                    }
                }
                (_, Some(ti)) if ti <= t_s => {
                    let ev = self.pending.pop().expect("peeked");
                    let source_burns = ev.source == NO_SOURCE
                        || self.state[ev.source as usize] == CellState::Burning;
                    if source_burns && self.state[ev.target as usize] == CellState::Unburnt {
                        self.ignite(ev.target, ev.time_s);
                    }
                }
                _ => break,
            }
        }
        self.time_s = t_s;
    }

    /// Puts out every burning cell whose centre lies within `radius_m` of `centre_m`; returns
    /// how many. Only the cells under the disc's bounding box are visited.
    pub fn suppress_disc(&mut self, centre_m: [f64; 2], radius_m: f64) -> usize {
        self.suppress_disc_limited(centre_m, radius_m, usize::MAX)
    }

    /// Like [`FireGrid::suppress_disc`], but puts out at most `max_cells` cells, nearest to
    /// the centre first (ties by cell index, so the choice is deterministic): a UAV's
    /// suppressant flow is finite.
    pub fn suppress_disc_limited(
        &mut self,
        centre_m: [f64; 2],
        radius_m: f64,
        max_cells: usize,
    ) -> usize {
        if max_cells == 0 {
            return 0;
        }
        if radius_m.is_nan() || radius_m < 0.0 || !centre_m.iter().all(|v| v.is_finite()) {
            return 0;
        }
        let cell = self.cell_m;
        // Cell ix's centre is (ix + 0.5)·cell: ix ranges where the centre can be within reach.
        let range = |c: f64, n: usize| -> Option<(usize, usize)> {
            let lo = ((c - radius_m) / cell - 0.5).ceil().max(0.0);
            let hi = ((c + radius_m) / cell - 0.5).floor().min(n as f64 - 1.0);
            (lo <= hi).then_some((lo as usize, hi as usize))
        };
        let (Some((x0, x1)), Some((y0, y1))) =
            (range(centre_m[0], self.cols), range(centre_m[1], self.rows))
        else {
            return 0;
        };
        let r2 = radius_m * radius_m;
        let mut hits: Vec<(f64, u32)> = Vec::new();
        for iy in y0..=y1 {
            let dy = (iy as f64 + 0.5) * cell - centre_m[1];
            for ix in x0..=x1 {
                let dx = (ix as f64 + 0.5) * cell - centre_m[0];
                let idx = (iy * self.cols + ix) as u32;
                let d2 = dx * dx + dy * dy;
                if d2 <= r2 && self.state[idx as usize] == CellState::Burning {
                    hits.push((d2, idx));
                }
            }
        }
        if hits.len() > max_cells {
            hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            hits.truncate(max_cells);
        }
        for &(_, idx) in &hits {
            self.state[idx as usize] = CellState::Suppressed;
            self.remove_burning(idx);
        }
        self.suppressed += hits.len();
        hits.len()
    }

    /// The cells burning now. Order is deterministic (ignition order, perturbed by
    /// swap-removals) but carries no meaning.
    pub fn burning(&self) -> &[CellIndex] {
        &self.burning
    }

    pub fn burning_count(&self) -> usize {
        self.burning.len()
    }

    /// Cells that ever caught fire (burning, burnt or suppressed).
    pub fn affected_count(&self) -> usize {
        self.affected
    }

    pub fn burnt_count(&self) -> usize {
        self.burnt
    }

    pub fn suppressed_count(&self) -> usize {
        self.suppressed
    }

    /// State of cell `(ix, iy)`; off the grid counts as unburnt.
    pub fn state(&self, ix: u32, iy: u32) -> CellState {
        if (ix as usize) < self.cols && (iy as usize) < self.rows {
            self.state[iy as usize * self.cols + ix as usize]
        } else {
            CellState::Unburnt
        }
    }

    /// When cell `(ix, iy)` caught fire, s; `None` if it never did (or is off the grid).
    pub fn ignition_time_s(&self, ix: u32, iy: u32) -> Option<f64> {
        if (ix as usize) < self.cols && (iy as usize) < self.rows {
            let t = self.ignition_s[iy as usize * self.cols + ix as usize];
            (!t.is_nan()).then_some(t as f64)
        } else {
            None
        }
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Side of one square cell, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    pub fn rates(&self) -> &SpreadRates {
        &self.rates
    }

    pub fn residence_s(&self) -> f64 {
        self.residence_s
    }

    /// Cells burning now in the outermost ring of the grid (the terrain edge).
    pub fn edge_burning_count(&self) -> usize {
        self.edge_burning
    }

    /// Fire time at which a cell of the outermost ring first ignited, s.
    pub fn edge_first_ignition_s(&self) -> Option<f64> {
        self.edge_first_ignition_s
    }

    fn on_edge(&self, idx: u32) -> bool {
        let i = idx as usize;
        let (ix, iy) = (i % self.cols, i / self.cols);
        ix == 0 || iy == 0 || ix + 1 == self.cols || iy + 1 == self.rows
    }

    /// No cell burns now. (A scheduled future ignition point may still light one.)
    pub fn is_out(&self) -> bool {
        self.burning.is_empty()
    }

    /// The time the grid has been advanced to, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Ignition events waiting in the queue (a measure of the stepping work).
    pub fn pending_count(&self) -> usize {
        self.pending.len()
    }

    fn cell_at(&self, x_m: f64, y_m: f64) -> Option<u32> {
        let (fx, fy) = (x_m / self.cell_m, y_m / self.cell_m);
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.cols as f64 && fy < self.rows as f64) {
            return None;
        }
        Some((fy as usize * self.cols + fx as usize) as u32)
    }

    /// Sets `idx` burning at `t_s` and schedules its neighbours' ignitions: only those due
    /// before it burns out and aimed at fuel still unburnt now, which keeps the queue
    /// proportional to the burning cells.
    fn ignite(&mut self, idx: u32, t_s: f64) {
        let i = idx as usize;
        self.state[i] = CellState::Burning;
        self.ignition_s[i] = t_s as f32;
        self.burning_pos[i] = self.burning.len() as u32;
        let (ix, iy) = ((i % self.cols) as i32, (i / self.cols) as i32);
        self.burning.push(CellIndex {
            ix: ix as u32,
            iy: iy as u32,
        });
        self.affected += 1;
        if self.on_edge(idx) {
            self.edge_burning += 1;
            self.edge_first_ignition_s.get_or_insert(t_s);
        }
        self.changes.push((
            CellIndex {
                ix: ix as u32,
                iy: iy as u32,
            },
            1,
        ));
        if self.lattice.is_some() {
            // The lattice's steps decide spread and burn-out; nothing is scheduled.
            return;
        }
        let burnout_s = t_s + self.residence_s;
        self.burnouts.push_back((burnout_s, idx));
        for (k, nb) in self.neighbours.iter().enumerate() {
            let (nx, ny) = (ix + nb.dx, iy + nb.dy);
            if nx < 0 || ny < 0 || nx as usize >= self.cols || ny as usize >= self.rows {
                continue;
            }
            let target = ny as usize * self.cols + nx as usize;
            if self.state[target] != CellState::Unburnt {
                continue;
            }
            let time_s = match &self.paths.get(k) {
                Some(path) => t_s + self.path_delay(ix, iy, nb.delay_s, path),
                None => t_s + nb.delay_s,
            };
            if time_s < burnout_s && self.state[target] == CellState::Unburnt {
                self.pending.push(Ignition {
                    time_s,
                    target: target as u32,
                    source: idx,
                });
            }
        }
    }

    fn remove_burning(&mut self, idx: u32) {
        let pos = self.burning_pos[idx as usize];
        debug_assert_ne!(pos, NOT_BURNING);
        self.changes.push((self.burning[pos as usize], -1));
        self.burning.swap_remove(pos as usize);
        if let Some(moved) = self.burning.get(pos as usize) {
            let m = moved.iy as usize * self.cols + moved.ix as usize;
            self.burning_pos[m] = pos;
        }
        self.burning_pos[idx as usize] = NOT_BURNING;
        if self.on_edge(idx) {
            self.edge_burning -= 1;
        }
    }
}

/// A [`FireGrid`] as a checkpoint holds it: only the cells the fire ever reached, the
/// burning list in its order (the control laws sum over it in that order), the event queues
/// and the counters. The neighbour table and the burning-list positions are derived, rebuilt
/// on load; a checkpoint of a 4096² grid costs what its fire does, not 16 M cells.
///
/// The large parts are borrowed from the live grid when it is written (a copy of the grid
/// was most of a checkpoint's cost on a 4-million-cell grid: tens of MB allocated and freed
/// each time) and owned when one is read back: one layout for both, so both directions
/// cannot drift apart.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct GridState<'a> {
    cols: usize,
    rows: usize,
    cell_m: f64,
    rates: Cow<'a, SpreadRates>,
    residence_s: f64,
    neighbourhood_cells: u32,
    /// (cell index, state, ignition time) of every cell that is not unburnt.
    touched: Vec<(u32, u8, f32)>,
    burning: Cow<'a, [CellIndex]>,
    pending: Cow<'a, [Ignition]>,
    burnouts: Cow<'a, VecDeque<(f64, u32)>>,
    time_s: f64,
    affected: usize,
    burnt: usize,
    suppressed: usize,
    edge_burning: usize,
    edge_first_ignition_s: Option<f64>,
    /// The fuel map's slowness per cell, run-length encoded (runs of equal values, in cell
    /// order): maps are patches, so this costs what their boundaries do.
    fuel_runs: Option<Vec<(u32, f32)>>,
    lattice: Cow<'a, Option<Box<Lattice>>>,
}

impl serde::Serialize for FireGrid {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        let g = self;
        let touched = g
            .state
            .iter()
            .enumerate()
            .filter(|(_, s)| !matches!(**s, CellState::Unburnt | CellState::Unburnable))
            .map(|(i, s)| (i as u32, *s as u8, g.ignition_s[i]))
            .collect();
        let fuel_runs = g.slowness.as_ref().map(|sl| {
            let mut runs: Vec<(u32, f32)> = Vec::new();
            for &v in sl {
                match runs.last_mut() {
                    Some((n, last)) if last.to_bits() == v.to_bits() => *n += 1,
                    _ => runs.push((1, v)),
                }
            }
            runs
        });
        GridState {
            cols: g.cols,
            rows: g.rows,
            cell_m: g.cell_m,
            rates: Cow::Borrowed(&g.rates),
            residence_s: g.residence_s,
            neighbourhood_cells: g.neighbourhood_cells,
            touched,
            burning: Cow::Borrowed(&g.burning),
            pending: Cow::Borrowed(g.pending.as_slice()),
            burnouts: Cow::Borrowed(&g.burnouts),
            time_s: g.time_s,
            affected: g.affected,
            burnt: g.burnt,
            suppressed: g.suppressed,
            edge_burning: g.edge_burning,
            edge_first_ignition_s: g.edge_first_ignition_s,
            fuel_runs,
            lattice: Cow::Borrowed(&g.lattice),
        }
        .serialize(ser)
    }
}

impl TryFrom<GridState<'static>> for FireGrid {
    type Error = String;
    fn try_from(s: GridState<'static>) -> Result<Self, String> {
        if s.cols == 0
            || s.rows == 0
            || s.cols > firefleet_common::limits::MAX_GRID_SIDE_CELLS
            || s.rows > firefleet_common::limits::MAX_GRID_SIDE_CELLS
            || !(s.cell_m > 0.0 && s.cell_m.is_finite())
        {
            return Err(format!(
                "a {}×{} grid of {} m cells",
                s.cols, s.rows, s.cell_m
            ));
        }
        let mut g = FireGrid::new(
            s.cols,
            s.rows,
            s.cell_m,
            s.rates.into_owned(),
            s.residence_s,
            s.neighbourhood_cells,
        );
        let n = (s.cols * s.rows) as u32;
        if let Some(runs) = &s.fuel_runs {
            let total: u64 = runs.iter().map(|(k, _)| *k as u64).sum();
            if total != n as u64 {
                return Err(format!("fuel runs cover {total} cells of {n}"));
            }
            let mut m: Vec<f32> = Vec::with_capacity(n as usize);
            for &(k, slow) in runs {
                if slow.is_nan() || slow <= 0.0 {
                    return Err(format!("fuel slowness {slow}"));
                }
                m.extend(std::iter::repeat_n(1.0 / slow, k as usize));
            }
            // Infinite slowness gives 1/∞ = 0: unburnable, as it was.
            g = g.with_fuel(&m);
            // with_fuel derives the slowness from the multipliers again; keep the exact bits.
            let mut slow_exact = Vec::with_capacity(n as usize);
            for &(k, slow) in runs {
                slow_exact.extend(std::iter::repeat_n(slow, k as usize));
            }
            g.slowness = Some(slow_exact);
        }
        for (i, st, t) in s.touched {
            let state = match st {
                1 => CellState::Burning,
                2 => CellState::Burnt,
                3 => CellState::Suppressed,
                _ => return Err(format!("cell {i}: state {st}")),
            };
            if i >= n {
                return Err(format!("cell {i} off a grid of {n} cells"));
            }
            if g.state[i as usize] == CellState::Unburnable {
                return Err(format!("cell {i}: burns on unburnable fuel"));
            }
            g.state[i as usize] = state;
            g.ignition_s[i as usize] = t;
        }
        for (pos, c) in s.burning.iter().enumerate() {
            let i = c.iy as usize * s.cols + c.ix as usize;
            if c.ix as usize >= s.cols
                || c.iy as usize >= s.rows
                || g.state[i] != CellState::Burning
            {
                return Err(format!(
                    "burning list: cell ({}, {}) does not burn",
                    c.ix, c.iy
                ));
            }
            g.burning_pos[i] = pos as u32;
        }
        if s.pending.iter().any(|e| e.target >= n) || s.burnouts.iter().any(|(_, i)| *i >= n) {
            return Err("an event names a cell off the grid".into());
        }
        g.burning = s.burning.into_owned();
        g.pending = s.pending.into_owned().into();
        g.burnouts = s.burnouts.into_owned();
        g.time_s = s.time_s;
        g.affected = s.affected;
        g.burnt = s.burnt;
        g.suppressed = s.suppressed;
        g.edge_burning = s.edge_burning;
        g.edge_first_ignition_s = s.edge_first_ignition_s;
        if let Some(l) = s.lattice.into_owned() {
            if !((0.0..=1.0).contains(&l.alpha)
                && (0.0..=l.beta).contains(&l.delta_beta)
                && l.beta <= 1.0
                && l.step_s > 0.0
                && l.step_s.is_finite())
            {
                return Err(format!("lattice rules {l:?}"));
            }
            g.lattice = Some(l);
        }
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// R = 1 m/s, 3 m/s wind (LB ≈ 1.91), 1 m cells, radius-3 neighbourhood, no burnout.
    fn grid_with_fire(theta_deg: f64, cols: usize, rows: usize, ign: [f64; 2]) -> FireGrid {
        let rates = SpreadRates::new(1.0, 3.0, theta_deg.to_radians());
        let mut g = FireGrid::new(cols, rows, 1.0, rates, 1.0e6, 3);
        g.ignite_at(ign[0], ign[1], 0.0);
        g
    }

    /// Along-θ and across-θ extents of the affected cells' centres relative to `origin`:
    /// (max along, min along, max |across|).
    fn extents(g: &FireGrid, origin: [f64; 2]) -> (f64, f64, f64) {
        let (s, c) = g.rates().theta_rad.sin_cos();
        let (mut hi, mut lo, mut side) = (f64::MIN, f64::MAX, 0.0f64);
        for iy in 0..g.rows() as u32 {
            for ix in 0..g.cols() as u32 {
                if g.state(ix, iy) != CellState::Unburnt {
                    let p = CellIndex { ix, iy }.centre_m(g.cell_m());
                    let (dx, dy) = (p[0] - origin[0], p[1] - origin[1]);
                    let along = dx * s + dy * c;
                    hi = hi.max(along);
                    lo = lo.min(along);
                    side = side.max((dx * c - dy * s).abs());
                }
            }
        }
        (hi, lo, side)
    }

    /// Area of the convex hull of the neighbour velocities `offset/delay`, m²/s²: the exact
    /// shape (times T²) a point ignition grows on the discrete neighbourhood.
    fn hull_area(g: &FireGrid) -> f64 {
        let mut pts: Vec<[f64; 2]> = g
            .neighbours
            .iter()
            .map(|nb| {
                [
                    nb.dx as f64 * g.cell_m / nb.delay_s,
                    nb.dy as f64 * g.cell_m / nb.delay_s,
                ]
            })
            .collect();
        // Andrew's monotone chain.
        pts.sort_by(|p, q| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1])));
        let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
            (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        };
        let mut hull: Vec<[f64; 2]> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
                Box::new(pts.iter())
            } else {
                Box::new(pts.iter().rev())
            };
            for &p in iter {
                while hull.len() >= start + 2
                    && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
                {
                    hull.pop();
                }
                hull.push(p);
            }
            hull.pop();
        }
        let n = hull.len();
        0.5 * (0..n)
            .map(|i| {
                let (p, q) = (hull[i], hull[(i + 1) % n]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum::<f64>()
    }

    /// From one ignition the affected area after 100 s (1 m cells, R = 1 m/s, 3 m/s wind,
    /// LB ≈ 1.91) matches the discrete model's own exact oracle, the hull of the neighbour
    /// velocities × T², within 1 %, and the analytic Huygens ellipse π·a·T·b·T within 15 %
    /// (radius 3; measured −14.5 % at θ = 0°, −11.2 % at 30°) or 3 % (radius 6; measured
    /// −2.1 %, −1.0 %): the burnt shape is a polygon inscribed in the ellipse with one vertex
    /// per neighbour direction, so the area deficit is the neighbourhood's, not a bug. The
    /// shape reaches R·T downwind, R_b·T upwind and a·T across within 3 % of b·T plus one cell diagonal (cell
    /// centres quantise the extent) — for
    /// θ = 0° (grid-aligned) and θ = 30° (oblique).
    #[test]
    fn point_ignition_grows_the_analytic_ellipse() {
        let t = 100.0;
        for (radius, ellipse_tol) in [(3u32, 0.15), (6, 0.03)] {
            for theta_deg in [0.0, 30.0] {
                let ign = [200.5, 150.5];
                let rates = SpreadRates::new(1.0, 3.0, f64::to_radians(theta_deg));
                let mut g = FireGrid::new(400, 300, 1.0, rates, 1.0e6, radius);
                g.ignite_at(ign[0], ign[1], 0.0);
                g.advance_to(t);
                let r = *g.rates();
                let analytic = std::f64::consts::PI * r.a() * t * r.b() * t;
                let hull = hull_area(&g) * t * t;
                let area = g.affected_count() as f64;
                let (rel_e, rel_h) = (area / analytic - 1.0, area / hull - 1.0);
                println!(
                    "radius {radius}, θ {theta_deg}°: area {area} m², ellipse {analytic:.0} \
                     ({rel_e:+.4}), hull {hull:.0} ({rel_h:+.4})"
                );
                assert!(rel_h.abs() < 0.01, "area off the hull by {rel_h}");
                assert!(rel_e.abs() < ellipse_tol, "area off the ellipse by {rel_e}");
                let (hi, lo, side) = extents(&g, ign);
                let tol = 0.03 * r.b() * t + g.cell_m() * std::f64::consts::SQRT_2;
                println!(
                    "  head {hi:.1}/{:.1}, back {lo:.1}/{:.1}, flank {side:.1}/{:.1}",
                    r.head_mps * t,
                    -r.back_mps * t,
                    r.a() * t
                );
                assert!((hi - r.head_mps * t).abs() < tol);
                assert!((lo + r.back_mps * t).abs() < tol);
                assert!((side - r.a() * t).abs() < tol);
                assert_eq!(g.burning_count(), g.affected_count());
            }
        }
    }

    /// At the presets' neighbourhood radius (5) the burnt area of a point ignition is within
    /// 2 % of the analytic Huygens ellipse π·a·T·b·T, for the track presets' windy rates and
    /// the suppress presets' windless ones (scaled so the fire is ~100 cells across).
    #[test]
    fn the_preset_neighbourhood_keeps_the_fire_on_the_analytic_ellipse() {
        for (head_mps, wind_mps, theta_deg, t) in
            [(0.4, 2.9, 45.0, 180.0), (0.0042, 0.0, 0.0, 9000.0)]
        {
            let rates = SpreadRates::new(head_mps, wind_mps, f64::to_radians(theta_deg));
            let mut g = FireGrid::new(300, 300, 1.0, rates, 1.0e9, 5);
            g.ignite_at(150.5, 150.5, 0.0);
            g.advance_to(t);
            let r = *g.rates();
            let analytic = std::f64::consts::PI * r.a() * t * r.b() * t;
            let rel = g.affected_count() as f64 / analytic - 1.0;
            println!(
                "R {head_mps} m/s, wind {wind_mps} m/s: {} cells vs {analytic:.0} m² ({rel:+.4})",
                g.affected_count()
            );
            assert!(rel.abs() < 0.02, "area off the ellipse by {rel}");
        }
    }

    /// Cells burn out exactly residence_s after igniting: at T every cell that ignited
    /// before T − residence is burnt, every later one still burns, and the counts add up.
    #[test]
    fn cells_burn_out_after_residence() {
        let rates = SpreadRates::new(1.0, 3.0, 0.0);
        let mut g = FireGrid::new(200, 200, 1.0, rates, 8.0, 3);
        g.ignite_at(100.5, 60.5, 0.0);
        g.advance_to(40.0);
        assert!(g.burnt_count() > 0);
        assert_eq!(g.burnt_count() + g.burning_count(), g.affected_count());
        for iy in 0..200 {
            for ix in 0..200 {
                match g.state(ix, iy) {
                    CellState::Burnt => assert!(g.ignition_time_s(ix, iy).unwrap() <= 32.0),
                    CellState::Burning => assert!(g.ignition_time_s(ix, iy).unwrap() > 31.999),
                    CellState::Unburnt => assert!(g.ignition_time_s(ix, iy).is_none()),
                    CellState::Suppressed | CellState::Unburnable => unreachable!(),
                }
            }
        }
        for c in g.burning() {
            assert_eq!(g.state(c.ix, c.iy), CellState::Burning);
        }
    }

    /// A fire whose cells all burn out stops by itself once nothing burns (and nothing is
    /// pending): a tiny residence that is shorter than every neighbour delay.
    #[test]
    fn fire_with_short_residence_dies() {
        let rates = SpreadRates::new(1.0, 0.0, 0.0);
        let mut g = FireGrid::new(50, 50, 1.0, rates, 0.5, 3);
        g.ignite_at(25.0, 25.0, 0.0);
        g.advance_to(10.0);
        assert!(g.is_out());
        assert_eq!(g.affected_count(), 1);
        assert_eq!(g.burnt_count(), 1);
        assert_eq!(g.pending_count(), 0);
    }

    /// Suppressed cells never reignite and never ignite others: suppress a disc in a fire,
    /// keep burning, the disc's cells stay suppressed; suppress everything and the fire is
    /// out for good.
    #[test]
    fn suppression_is_permanent() {
        let ign = [100.5, 100.5];
        let mut g = grid_with_fire(0.0, 200, 200, ign);
        g.advance_to(20.0);
        let before = g.burning_count();
        let n = g.suppress_disc([100.5, 105.5], 4.0);
        assert!(n > 0);
        assert_eq!(g.suppressed_count(), n);
        assert_eq!(g.burning_count(), before - n);
        let disc: Vec<(u32, u32)> = (0..200u32)
            .flat_map(|iy| (0..200u32).map(move |ix| (ix, iy)))
            .filter(|&(ix, iy)| g.state(ix, iy) == CellState::Suppressed)
            .collect();
        assert_eq!(disc.len(), n);
        g.advance_to(40.0);
        for &(ix, iy) in &disc {
            assert_eq!(g.state(ix, iy), CellState::Suppressed);
        }
        // Put out everything that is left: the fire is out and stays out.
        let total = g.suppress_disc([100.5, 120.0], 1000.0);
        assert_eq!(g.suppressed_count(), n + total);
        assert!(g.is_out());
        let affected = g.affected_count();
        g.advance_to(200.0);
        assert!(g.is_out());
        assert_eq!(g.affected_count(), affected, "a suppressed fire spread");
        assert_eq!(g.burnt_count(), 0);
    }

    /// Two identical runs with the same interleaving of steps and suppressions give identical
    /// burning lists (order included) and ignition times: no hidden nondeterminism.
    #[test]
    fn runs_are_deterministic() {
        let run = || {
            let mut g = grid_with_fire(45.0, 150, 150, [75.0, 75.0]);
            for k in 1..=30 {
                g.advance_to(k as f64 * 2.0);
                if k % 7 == 0 {
                    g.suppress_disc([75.0 + k as f64, 80.0], 3.0);
                }
            }
            let times: Vec<u32> = (0..150u32)
                .flat_map(|iy| (0..150u32).map(move |ix| (ix, iy)))
                .map(|(ix, iy)| g.ignition_time_s(ix, iy).map_or(0, |t| t.to_bits() as u32))
                .collect();
            (g.burning().to_vec(), times)
        };
        assert_eq!(run(), run());
    }

    /// Stepping cost scales with the fire, not the grid: on a 2000×2000 grid a small fire's
    /// pending queue stays bounded by (burning cells × 28 neighbours), and a fine-grained
    /// advance (1000 steps of 0.1 s) finishes with the same result as one big step.
    #[test]
    fn work_scales_with_the_fire() {
        let mut fine = grid_with_fire(0.0, 2000, 2000, [1000.0, 1000.0]);
        let mut coarse = fine.clone();
        for k in 1..=1000 {
            fine.advance_to(k as f64 * 0.1);
            assert!(fine.pending_count() <= 28 * fine.burning_count().max(1));
        }
        coarse.advance_to(100.0);
        assert_eq!(fine.affected_count(), coarse.affected_count());
        assert_eq!(fine.burning(), coarse.burning());
    }

    /// The line from a cell to a neighbour: weights add up to 1, and a line through a corner
    /// touches the two cells meeting there diagonally.
    #[test]
    fn path_cells_cover_the_line_and_its_corners() {
        for dy in -5i32..=5 {
            for dx in -5i32..=5 {
                if (dx, dy) == (0, 0) {
                    continue;
                }
                let p = path_cells(dx, dy);
                let total: f64 = p.iter().map(|c| c.2).sum();
                assert!((total - 1.0).abs() < 1e-12, "({dx},{dy}): {p:?}");
                assert!(p.iter().any(|c| (c.0, c.1) == (0, 0)));
                assert!(p.iter().any(|c| (c.0, c.1) == (dx, dy)));
            }
        }
        let diag = path_cells(1, 1);
        for c in [(1, 0), (0, 1)] {
            assert!(
                diag.iter().any(|e| (e.0, e.1) == c && e.2 == 0.0),
                "{diag:?}"
            );
        }
        let straight = path_cells(3, 0);
        assert_eq!(straight.len(), 4);
        assert!((straight[1].2 - 1.0 / 3.0).abs() < 1e-12, "{straight:?}");
    }

    /// A grid of 200×120 cells whose fuel is `fuel(ix, iy)`, windy toward the east, radius-5
    /// neighbourhood (fire jumps up to 5 cells), a long residence.
    fn fuelled(fuel: impl Fn(usize, usize) -> f32, theta_deg: f64) -> FireGrid {
        let (c, r) = (200, 120);
        let m: Vec<f32> = (0..c * r).map(|i| fuel(i % c, i / c)).collect();
        let rates = SpreadRates::new(1.0, 4.0, theta_deg.to_radians());
        FireGrid::new(c, r, 1.0, rates, 1.0e6, 5).with_fuel(&m)
    }

    /// A river of fuel 0, one cell wide (straight or a diagonal staircase), stops a fire
    /// driven at it by the wind, though the fire jumps up to 5 cells: nothing beyond it ever
    /// burns, and its cells stay unburnable (code 4).
    #[test]
    fn a_river_stops_the_fire() {
        type River = Box<dyn Fn(usize, usize) -> bool>;
        let rivers: [(&str, River); 3] = [
            ("straight", Box::new(|ix, _| ix == 100)),
            ("diagonal 8-connected", Box::new(|ix, iy| ix == 60 + iy)),
            (
                "staircase 4-connected",
                Box::new(|ix, iy| ix == 60 + iy || ix == 61 + iy),
            ),
        ];
        for (name, river) in rivers {
            let mut g = fuelled(|ix, iy| if river(ix, iy) { 0.0 } else { 1.0 }, 90.0);
            g.ignite_at(40.5, 60.5, 0.0);
            g.advance_to(400.0);
            let mut beyond = 0;
            for iy in 0..120u32 {
                let mut east = false;
                for ix in 0..200u32 {
                    let st = g.state(ix, iy);
                    if river(ix as usize, iy as usize) {
                        assert_eq!(st, CellState::Unburnable, "{name}: river cell ({ix},{iy})");
                        east = true;
                    } else if east && st != CellState::Unburnt {
                        beyond += 1;
                    }
                }
            }
            assert_eq!(beyond, 0, "{name}: {beyond} cells beyond the river burnt");
            // The fire did reach it (it is not simply slow): cells next to the river burn.
            let reached = (0..120u32).any(|iy| {
                (0..199u32).any(|ix| {
                    river(ix as usize + 1, iy as usize) && g.state(ix, iy) == CellState::Burning
                })
            });
            assert!(reached, "{name}: the fire never reached the river");
        }
    }

    /// Fuel multiplies the spread rates: a uniform map of 2 burns twice as far in the same
    /// time as one of 1 (within a cell), and a uniform map of 1 burns as no map at all.
    #[test]
    fn fuel_multiplies_the_spread_rate() {
        let reach = |m: f32, t: f64| {
            let mut g = fuelled(|_, _| m, 90.0);
            g.ignite_at(20.5, 60.5, 0.0);
            g.advance_to(t);
            (0..200u32)
                .rev()
                .find(|&ix| g.state(ix, 60) != CellState::Unburnt)
                .unwrap() as f64
                - 20.0
        };
        let (one, two) = (reach(1.0, 60.0), reach(2.0, 30.0));
        assert!(
            (one - two).abs() <= 1.0,
            "fuel 1 over 60 s: {one}, fuel 2 over 30 s: {two}"
        );
        assert!(
            (one - 60.0).abs() <= 2.0,
            "head rate 1 m/s: {one} m in 60 s"
        );
        let rates = SpreadRates::new(1.0, 4.0, 90f64.to_radians());
        let mut plain = FireGrid::new(200, 120, 1.0, rates, 1.0e6, 5);
        plain.ignite_at(20.5, 60.5, 0.0);
        plain.advance_to(60.0);
        let mut ones = fuelled(|_, _| 1.0, 90.0);
        ones.ignite_at(20.5, 60.5, 0.0);
        ones.advance_to(60.0);
        // The same up to rounding (the path weights add to 1 within an ulp, which moves
        // arrivals that fall exactly on the 60 s boundary).
        let (a, b) = (plain.affected_count() as f64, ones.affected_count() as f64);
        assert!(
            (a / b - 1.0).abs() < 0.01,
            "no map {a} cells, map of 1s {b}"
        );
    }

    /// A wind shift changes the spread direction at its time: before it the fire is the one
    /// without the shift; after it the head runs the new way. Rescheduling keeps the progress
    /// made, and the result is deterministic.
    #[test]
    fn a_wind_shift_turns_the_fire_at_its_time() {
        let north = SpreadRates::new(0.5, 5.0, 0.0);
        let east = SpreadRates::new(0.5, 5.0, 90f64.to_radians());
        let run = |shift: bool| {
            let mut g = FireGrid::new(300, 300, 1.0, north, 1.0e6, 5);
            g.ignite_at(100.5, 100.5, 0.0);
            g.advance_to(100.0);
            let at_shift = g.burning().to_vec();
            if shift {
                g.set_rates(east);
            }
            g.advance_to(200.0);
            (g, at_shift)
        };
        let (steady, before_a) = run(false);
        let (shifted, before_b) = run(true);
        assert_eq!(before_a, before_b, "identical up to the shift");
        let extent = |g: &FireGrid| {
            let (mut e, mut n) = (0u32, 0u32);
            for iy in 0..300u32 {
                for ix in 0..300u32 {
                    if g.state(ix, iy) != CellState::Unburnt {
                        e = e.max(ix);
                        n = n.max(iy);
                    }
                }
            }
            (e as f64 - 100.0, n as f64 - 100.0)
        };
        let ((se, sn), (he, hn)) = (extent(&steady), extent(&shifted));
        eprintln!("steady: east {se}, north {sn}; shifted at 100 s: east {he}, north {hn}");
        // Steady north wind: 0.5 m/s × 200 s north, the flank slow to the east.
        assert!(sn > 90.0 && se < 30.0, "steady: east {se}, north {sn}");
        // After the shift the head runs east for 100 s (≈ 50 m) and the north stops early.
        assert!(he > 40.0 && he > 2.0 * se, "shifted: east {he}");
        assert!(hn < sn - 30.0, "shifted: north {hn} vs {sn}");
        let (again, _) = run(true);
        assert_eq!(again.burning(), shifted.burning(), "deterministic");
    }

    /// Points off the grid and a radius-0 neighbourhood are handled, and a future ignition
    /// happens at its time.
    #[test]
    fn edge_cases() {
        let rates = SpreadRates::new(1.0, 0.0, 0.0);
        let mut g = FireGrid::new(10, 10, 2.0, rates, 100.0, 0);
        g.ignite_at(-1.0, 5.0, 0.0);
        g.ignite_at(5.0, 25.0, 0.0);
        assert!(g.is_out());
        g.ignite_at(5.0, 5.0, 3.0);
        assert!(g.is_out());
        g.advance_to(2.9);
        assert!(g.is_out());
        g.advance_to(3.0);
        assert_eq!(g.burning(), &[CellIndex { ix: 2, iy: 2 }]);
        assert_eq!(g.ignition_time_s(2, 2), Some(3.0));
        g.advance_to(100.0);
        assert_eq!(
            g.affected_count(),
            100,
            "radius 0 is raised to 1 and spreads"
        );
        assert_eq!(g.state(99, 0), CellState::Unburnt);
    }
}
