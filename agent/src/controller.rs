//! What a control law is: a function from what one UAV observes to the command it sends.
//!
//! Every law — the paper's, a new one, or a researcher's own — implements [`Controller`]. It
//! sees only an [`Observation`]: its own state, the others' states as it last heard them with
//! the age of each, the alive mask, and the fire information its task needs. Never anything
//! global. The in-process run and the agent process build the observation from the same data
//! (the world's broadcast), so a law flies the same in both.
//!
//! Adding a law is one file in `laws/` plus one line in [`crate::laws::LAWS`].

use firefleet_common::cellgrid::CellGrid;
use firefleet_common::farfield::CellTree;
use firefleet_common::scenario::Base;
use firefleet_common::world_to_agent::HeardVehicle;
use firefleet_common::{CellIndex, Control, FrontEllipse, Scenario, VehicleState};

/// What one agent sees in one world broadcast: everything its control law may use.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// This agent's id: its index in `vehicles` and `alive`.
    pub id: usize,
    /// The tick this observation belongs to (the command answers it).
    pub tick: u64,
    pub sim_time_s: f64,
    /// All N vehicles' controlled points; index = agent id. Its own entry is its own state
    /// (on-board sensing); the others are what it last heard of them.
    pub vehicles: &'a [VehicleState],
    /// Alive mask, same length as `vehicles`: false = flown by the world's failsafe.
    pub alive: &'a [bool],
    /// Per vehicle: ticks since this agent last heard it (0 = heard this tick; its own is 0).
    pub age_ticks: &'a [u32],
    /// Task 1: the fitted front (ignored by task 2).
    pub front: FrontEllipse,
    /// Task 2: the burning cells this UAV senses (ignored by task 1): those of the broadcast
    /// within `sensing.range_m` of it, or all of them (0, the paper).
    pub burning: &'a [CellIndex],
    /// Side of a grid cell, to place the burning cells.
    pub cell_m: f64,
    /// The far-field index of exactly `burning`, when the scenario's far field applies (more
    /// than `control.far_field_min_cells` cells, `control.far_field_theta` > 0); a law that
    /// sums over cells may use it ([`CellTree::pull`]).
    pub far_field: Option<&'a CellTree>,
    /// This UAV's own tank; `None`: unlimited (the paper).
    pub tank: Option<Tank>,
    /// Where tanks are refilled (`[[bases]]`).
    pub bases: &'a [Base],
}

/// A UAV's suppressant, in cells it can still put out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tank {
    pub left_cells: u32,
    pub capacity_cells: u32,
}

impl Observation<'_> {
    /// This agent's own state.
    pub fn me(&self) -> &VehicleState {
        &self.vehicles[self.id]
    }
}

/// What a transport does with the broadcast's cells before a law sees them, the same in the
/// agent process and in the in-process run: keep those within `sensing.range_m` of the UAV
/// (squared distance of cell centres, so every implementation filters alike), and give the
/// far-field index of what is kept when the scenario's far field applies.
#[derive(Clone, Debug, Default)]
pub struct Senses {
    kept: Vec<CellIndex>,
    tree: Option<CellTree>,
    /// The candidates an index gave, by position in the burning list.
    near: Vec<u32>,
    /// The cells `tree` was built from: the same cells (in the same order) give the same
    /// tree, so a UAV whose sensed cells did not change since the last tick keeps it (the
    /// build was a tenth of the 1 km² world's in-process run).
    tree_of: Vec<CellIndex>,
}

impl Senses {
    /// The cells agent at `q` senses out of `cells`, and their far-field index: `shared` is
    /// the index of all of `cells` if the caller has one (the in-process run shares the
    /// world's), else it is built here when needed. `grid`, an index of exactly `cells` for
    /// the sensing range ([`CellGrid`]), only narrows what is tested: the same cells come
    /// out in the same order with or without it.
    pub fn sense<'a>(
        &'a mut self,
        sc: &Scenario,
        cells: &'a [CellIndex],
        q: [f64; 2],
        shared: Option<&'a CellTree>,
        grid: Option<&CellGrid>,
    ) -> (&'a [CellIndex], Option<&'a CellTree>) {
        let g = &sc.control;
        let applies = |n: usize| g.far_field_theta > 0.0 && n > g.far_field_min_cells;
        let range = sc.sensing.range_m;
        let cell_m = sc.terrain.cell_m;
        if range <= 0.0 {
            if !applies(cells.len()) {
                return (cells, None);
            }
            if let Some(t) = shared {
                return (cells, Some(t));
            }
            self.keep_tree(cells, cell_m);
            return (cells, self.tree.as_ref());
        }
        let r2 = range * range;
        let within = |c: &CellIndex| {
            let p = c.centre_m(cell_m);
            let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
            dx * dx + dy * dy <= r2
        };
        self.kept.clear();
        match grid {
            Some(g) if g.near(q, range, cell_m, &mut self.near) => {
                let near = self.near.iter().map(|&k| cells[k as usize]);
                self.kept.extend(near.filter(within));
            }
            _ => self.kept.extend(cells.iter().copied().filter(within)),
        }
        if applies(self.kept.len()) {
            let kept = std::mem::take(&mut self.kept);
            self.keep_tree(&kept, cell_m);
            self.kept = kept;
        } else {
            self.tree = None;
        }
        (&self.kept, self.tree.as_ref())
    }

    /// `tree` becomes the far-field index of `cells`: the one it is when it was built from
    /// the same cells, else a new one.
    fn keep_tree(&mut self, cells: &[CellIndex], cell_m: f64) {
        if self.tree.is_none() || self.tree_of != cells {
            self.tree = Some(CellTree::build(cells, cell_m));
            self.tree_of.clear();
            self.tree_of.extend_from_slice(cells);
        }
    }
}

/// What a UAV heard over an imperfect radio (its row of the views, `docs/protocol.md` §3),
/// as the observation's `vehicles` and `age_ticks`. Both transports build the observation
/// through this, so a law sees the same thing in-process and as a process.
pub fn heard_into(
    row: &[HeardVehicle],
    tick: u64,
    vehicles: &mut Vec<VehicleState>,
    age_ticks: &mut Vec<u32>,
) {
    vehicles.clear();
    age_ticks.clear();
    for h in row {
        vehicles.push(h.state);
        age_ticks.push(tick.saturating_sub(h.heard_tick).min(u32::MAX as u64) as u32);
    }
}

/// A decentralized control law. `control` is called once per tick with what this agent
/// observes and returns the commanded acceleration of its controlled point (u_i).
///
/// A law may keep state between ticks (`&mut self`); a restarted agent gets a fresh one from
/// its [`LawInfo::make`], which is part of the replay (the in-process transport does the same).
pub trait Controller: Send {
    fn control(&mut self, obs: &Observation) -> Control;
}

/// A built-in law: its name (`--controller NAME`), what it does, and how to make one.
#[derive(Clone, Copy)]
pub struct LawInfo {
    pub name: &'static str,
    pub description: &'static str,
    /// The law firefleet recommends for harder problems than the paper's.
    pub recommended: bool,
    pub make: fn(&Scenario) -> Box<dyn Controller>,
}

impl std::fmt::Debug for LawInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LawInfo").field("name", &self.name).finish()
    }
}

/// A law name that is not built in.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller `{name}` (known: {known})")]
pub struct UnknownLaw {
    pub name: String,
    pub known: String,
}

/// The built-in law called `name`.
pub fn law(name: &str) -> Result<&'static LawInfo, UnknownLaw> {
    crate::laws::LAWS
        .iter()
        .find(|l| l.name == name)
        .ok_or_else(|| UnknownLaw {
            name: name.to_string(),
            known: crate::laws::LAWS
                .iter()
                .map(|l| l.name)
                .collect::<Vec<_>>()
                .join(", "),
        })
}
