//! Scenarios: what a run simulates, as a TOML file or a built-in preset.
//!
//! A file may start from a preset (`preset = "NAME"`) and override any field; every key it
//! does not name keeps the preset's value. Unknown keys, wrong types, NaN and impossible
//! values are refused with an error naming the file, the key and (for parse errors) the line
//! and column: a typo must never silently fall back to a default.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::fuel::{self, FuelData};
use crate::limits::{
    MAX_AGENTS, MAX_BASES, MAX_GRID_SIDE_CELLS, MAX_HOSTS, MAX_IGNITIONS, MAX_TANK_CELLS,
    MAX_TICKS, MAX_WIND_CHANGES,
};
use crate::presets;

/// What the swarm does (the paper's two tasks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Task 1: keep the UAVs on the fire front, spread evenly along it.
    Track,
    /// Task 2: fly over burning cells and put them out.
    Suppress,
}

impl Task {
    pub fn as_str(&self) -> &'static str {
        match self {
            Task::Track => "track",
            Task::Suppress => "suppress",
        }
    }
}

/// How the fire is represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FireModel {
    /// Cells on a grid, each burning cell a Huygens source (suppress task).
    Grid,
    /// Richards' envelope model on a vertex polygon (track task, growing front).
    Envelope,
    /// A fixed ellipse that never moves (the paper's Fig. 5).
    StaticEllipse,
    /// The stochastic lattice forest of Haksar & Schwager (IROS 2018) (suppress task): a
    /// healthy cell catches fire from each burning 4-neighbour with `fire.lattice.alpha` per
    /// fire step, a burning cell keeps burning with `beta`, `beta − delta_beta` where a UAV
    /// treated it (`docs/benchmarks.md`).
    Lattice,
}

impl FireModel {
    /// The fire lives on the cells of a grid (the suppress task's models).
    pub fn on_cells(self) -> bool {
        matches!(self, FireModel::Grid | FireModel::Lattice)
    }
}

/// Vehicle dynamics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleModel {
    /// Unicycle with point-P feedback linearisation (paper eqs. 5–11).
    Unicycle,
    /// q̈ = u (paper eq. 18).
    DoubleIntegrator,
}

/// The uncontrolled baseline's law: its UAVs hold their positions and treat nothing.
pub const NO_CONTROL_LAW: &str = "none";

/// Largest side of an ignition block (`fire.ignition_block_cells`).
pub const MAX_IGNITION_BLOCK_CELLS: u32 = 64;

/// Largest scenario file read (a real one is a few kilobytes).
pub const MAX_SCENARIO_BYTES: u64 = 256 * 1024;

/// A whole run's description. Field names are the TOML keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Preset this scenario starts from (informational once resolved). Never skipped when
    /// serialised (TOML leaves a None out by itself; JSON must say null, or reading it back
    /// would fill in the default preset's name).
    pub preset: Option<String>,
    pub task: Task,
    pub agents: usize,
    pub seed: u64,
    /// Sim time the UAVs fly, from the moment their control starts.
    pub duration_s: f64,
    /// Vehicle/control step.
    pub dt_s: f64,
    pub terrain: Terrain,
    pub fire: Fire,
    pub vehicle: Vehicle,
    pub control: Gains,
    pub start: Start,
    /// What a UAV's control may see of the fire (`[sensing]`).
    pub sensing: Sensing,
    /// `[[bases]]`: where UAVs refill their suppressant (`vehicle.tank_cells`). Empty: none.
    pub bases: Vec<Base>,
    /// The radio between the UAVs (the paper: all-to-all, perfect).
    pub comm: Comm,
    /// What counts as a near miss (`[safety]`): measured and reported, never enforced.
    pub safety: Safety,
    /// How an ipc run's processes wake each other (`[ipc]`). Not part of the world: every
    /// path flies the same trajectory, and the in-process transport ignores it.
    pub ipc: IpcSettings,
    /// `[[hosts]]`: agents flown on other machines by their `firefleet host` daemons
    /// (`docs/hosts.md`). Not part of the world either: placement never changes a trajectory.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostPlacement>,
}

/// `[[hosts]]`: the agents one other machine flies.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostPlacement {
    /// Its name in the run's records (letters, digits, `-`, `_`).
    pub name: String,
    /// Where its daemon listens: `tcp/ADDRESS:PORT`.
    pub endpoint: String,
    /// Its agents: a range `"5-9"`, a list `"1,3,7"` (or both), or an array `[5, 6]`.
    #[serde(deserialize_with = "agent_ids", serialize_with = "agent_ids_as_text")]
    pub agents: Vec<usize>,
}

/// Agent ids from `"0-4"`, `"1,3,7"`, `"0-2,5"` or `[0, 1]`.
fn agent_ids<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<usize>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Text(String),
        List(Vec<usize>),
    }
    match Raw::deserialize(d)? {
        Raw::List(v) => Ok(v),
        Raw::Text(t) => parse_agent_ids(&t).map_err(serde::de::Error::custom),
    }
}

fn agent_ids_as_text<S: serde::Serializer>(ids: &[usize], s: S) -> Result<S::Ok, S::Error> {
    let t: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    s.serialize_str(&t.join(","))
}

/// Agent ids from a list of ranges and ids (`"5-9"`, `"1,3,7"`, `"0-2,5"`), in the order
/// given; a backward range, an empty item or more than [`MAX_AGENTS`] ids are errors.
pub fn parse_agent_ids(text: &str) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for item in text.split(',').map(str::trim) {
        let num = |s: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| format!("{s:?} in {text:?} is not an agent id"))
        };
        match item.split_once('-') {
            _ if item.is_empty() => return Err(format!("an empty item in {text:?}")),
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if b < a {
                    return Err(format!("{a}-{b} runs backward"));
                }
                if b - a >= MAX_AGENTS {
                    return Err(format!("{a}-{b}: more than {MAX_AGENTS} agents"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(item)?),
        }
        if out.len() > MAX_AGENTS {
            return Err(format!("more than {MAX_AGENTS} agents in {text:?}"));
        }
    }
    Ok(out)
}

/// A host daemon's endpoint, `tcp/ADDRESS:PORT`, checked: the address and the port (1..=65535).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let bad = || format!("must be tcp/ADDRESS:PORT (e.g. tcp/198.18.0.2:7447), found {e:?}");
    let rest = e.strip_prefix("tcp/").ok_or_else(bad)?;
    let (addr, port) = rest.rsplit_once(':').ok_or_else(bad)?;
    let port_ok = port.parse::<u16>().is_ok_and(|p| p > 0);
    let addr_ok = !addr.is_empty()
        && addr.len() <= 253
        && addr
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b".-:[]".contains(&b));
    if port_ok && addr_ok {
        Ok(())
    } else {
        Err(bad())
    }
}

/// `[[bases]]`: a refill base, a point on the terrain. A UAV within its suppression radius of
/// a base for `vehicle.refill_s` leaves it with a full tank.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Base {
    pub x_m: f64,
    pub y_m: f64,
}

impl Base {
    pub fn pos(&self) -> [f64; 2] {
        [self.x_m, self.y_m]
    }
}

/// `[safety]`: the world counts every tick on which two UAVs' controlled points come closer
/// than `min_separation_m` (a near miss), the pairs that did, and the closest approach, in
/// `summary.json` `safety` (`docs/design.md`, "What the world measures").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Two UAVs closer than this are a near miss. The default, 1 m between centres, is two
    /// airframes of a small quadrotor's size (about 0.5 m across) touching.
    pub min_separation_m: f64,
}

/// Default of `safety.min_separation_m`, m.
pub const DEFAULT_MIN_SEPARATION_M: f64 = 1.0;

impl Default for Safety {
    fn default() -> Self {
        Safety {
            min_separation_m: DEFAULT_MIN_SEPARATION_M,
        }
    }
}

/// `[sensing]`: the paper assumes perfect information; a real UAV sees the fire around it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensing {
    /// A UAV's control uses only the burning cells whose centres lie within this distance of
    /// its controlled point (filtered on the agent side, from the broadcast, before the law
    /// sees it); 0 = unlimited (the paper).
    pub range_m: f64,
}

/// `[[fire.wind_schedule]]`: from sim time `at_s` on, the wind blows `speed_mps` toward
/// `dir_deg` (replacing `fire.wind_speed_mps` and `fire.wind_dir_deg`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindChange {
    /// Sim time of the change (0 = the UAVs' start; negative: during the pre-burn).
    pub at_s: f64,
    pub speed_mps: f64,
    /// Direction the fire is pushed toward, degrees clockwise from north.
    pub dir_deg: f64,
}

/// `[ipc]`: the process layer's defaults for a scenario (`firefleet run --wake` overrides).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcSettings {
    /// The wake path (`docs/latency.md`): `datagram` (iceoryx2's default event; any agent
    /// program) or `semaphore` (faster; built-in agents only).
    #[serde(deserialize_with = "crate::wake::Wake::deserialize_swarm")]
    pub wake: crate::wake::Wake,
}

/// `[comm]`: what the UAVs' radios reach.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Comm {
    /// A UAV hears only UAVs within this distance; 0 = no limit (the default).
    pub range_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Terrain {
    pub width_m: f64,
    pub height_m: f64,
    /// Side of one square grid cell.
    pub cell_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fire {
    pub model: FireModel,
    /// Ignition points `[x_m, y_m]`.
    pub ignitions: Vec<[f64; 2]>,
    /// Mid-flame wind speed in m/s; sets the length-to-breadth ratio (Anderson 1983).
    pub wind_speed_mps: f64,
    /// Direction the fire is pushed toward (direction of maximum spread), degrees clockwise
    /// from north (+y), as a compass bearing.
    pub wind_dir_deg: f64,
    /// Head (maximum) rate of spread R.
    pub head_rate_mps: f64,
    /// How long a cell burns before it is burnt out.
    pub residence_s: f64,
    /// Free burning before the UAVs' control starts (sim time 0).
    pub preburn_s: f64,
    /// Fire stepping interval (a multiple of dt_s is best; it is rounded to ticks).
    pub step_s: f64,
    /// Grid model: cells within this many cells of a burning cell are its Huygens neighbours.
    pub neighbourhood_cells: u32,
    /// Envelope model: radius of the initial vertex circle around each ignition.
    pub initial_radius_m: f64,
    /// Envelope model: target spacing of front vertices.
    pub vertex_spacing_m: f64,
    /// Static-ellipse model: the fixed front.
    pub ellipse: EllipseSpec,
    /// Lattice model: its transition probabilities (Haksar & Schwager's by default).
    pub lattice: LatticeSpec,
    /// Grid and lattice models: each ignition point lights the square of this many cells a
    /// side centred on it (cells whose centres lie within it); 1 = the cell under the point.
    pub ignition_block_cells: u32,
    /// Grid model: an ESRI ASCII grid (`.asc`) whose values multiply the spread rates, 0 and
    /// NODATA unburnable; its path is relative to the scenario file (`builtin:NAME` for a map
    /// a preset ships). Empty: uniform fuel (the paper).
    pub fuel_map: String,
    /// Wind changes at given sim times, in order; the spread rates and the ellipse shape
    /// follow from each change on.
    pub wind_schedule: Vec<WindChange>,
    /// The map `fuel_map` names, once read (not serialised).
    #[serde(skip)]
    pub fuel_data: FuelData,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EllipseSpec {
    pub xc_m: f64,
    pub yc_m: f64,
    /// Semi-axis along `alpha_deg`.
    pub e_m: f64,
    /// Semi-axis across.
    pub f_m: f64,
    /// Angle of the `e` axis, degrees counter-clockwise from +x (paper eq. 26).
    pub alpha_deg: f64,
}

/// `[fire.lattice]`: the lattice model's probabilities per fire step (`fire.step_s`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatticeSpec {
    /// Chance that each burning 4-neighbour ignites a healthy cell (their 0.2763).
    pub alpha: f64,
    /// Chance that a burning cell keeps burning (their e^(−1/10) = 0.904837).
    pub beta: f64,
    /// How much a treatment lowers `beta` for the next fire step (their 0.15/0.2763); the
    /// treatments of one fire step do not add up.
    pub delta_beta: f64,
}

/// Haksar & Schwager's lattice parameters (`rhaksar/ddrl-firefighting`, 2018 code).
pub const LATTICE_ALPHA: f64 = 0.2763;
/// e^(−1/10), written as they did (`np.exp(-1/10)`).
pub fn lattice_beta() -> f64 {
    (-0.1f64).exp()
}
/// 0.15 / 0.2763, written as they did.
pub const LATTICE_DELTA_BETA: f64 = 0.15 / 0.2763;

impl Default for LatticeSpec {
    fn default() -> Self {
        base().fire.lattice
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    pub model: VehicleModel,
    /// Speed limit of the controlled point; 0 = no limit.
    pub max_speed_mps: f64,
    /// Limit on |u|; 0 = no limit.
    pub max_accel_mps2: f64,
    /// Unicycle turn-rate limit; 0 = no limit.
    pub max_turn_rate_radps: f64,
    pub mass_kg: f64,
    pub inertia_kgm2: f64,
    /// Unicycle: distance L from the centre to the controlled point P.
    pub offset_m: f64,
    /// Suppress task: a UAV puts out burning cells within this radius beneath it.
    pub suppress_radius_m: f64,
    /// Suppress task: at most this many cells per second per UAV (its suppressant flow),
    /// nearest first; 0 = every burning cell within the radius at once (the paper).
    pub suppress_rate_cells_per_s: f64,
    /// Suppress task: cells a full tank puts out; an empty UAV puts out nothing until it
    /// refills at a base (`[[bases]]`). 0 = unlimited (the paper). Every UAV starts full.
    pub tank_cells: u64,
    /// Sim seconds a UAV must stay within its suppression radius of a base to refill.
    pub refill_s: f64,
}

/// Gains of the control laws (paper eqs. 13–15, 28–31).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gains {
    /// Damping c in g = −c·p (both tasks).
    pub c_damping: f64,
    /// Task 1: weight k_h of the shape function h.
    pub track_k_h: f64,
    /// Task 1: repulsion strength a in V = a/r^k.
    pub track_a: f64,
    /// Task 1: exponent k.
    pub track_k: f64,
    /// Task 2: weight b of f(r) = b(ln r + d/r).
    pub suppress_b: f64,
    /// Task 2: d in f(r).
    pub suppress_d_m: f64,
    /// Task 2: strength a of V = a(ln r + d0/r).
    pub suppress_a: f64,
    /// Task 2: inter-UAV distance d0 where V is minimal.
    pub suppress_d0_m: f64,
    /// Both tasks: vehicles whose agent is dead still repel within this distance (collision
    /// avoidance), but no longer count for coverage.
    pub dead_repulsion_m: f64,
    /// The built-in law every agent flies (`firefleet controllers` lists them), unless
    /// `agents` gives some of them another law or another program.
    pub controller: String,
    /// Task 2, the far field: burning cells farther than `far_field_near_m` are summed as
    /// groups (a quadtree of cell moments, Barnes–Hut style) when a group of side s at
    /// distance r has s/r ≤ this opening angle; 0 = every cell summed exactly (the paper).
    pub far_field_theta: f64,
    /// Cells within this distance of the UAV are always summed one by one.
    pub far_field_near_m: f64,
    /// Groups are used only when more cells than this are observed (the paper's presets never
    /// burn this many at once: they sum exactly, bit for bit as before).
    pub far_field_min_cells: usize,
    /// Heterogeneous swarms: these agents fly another built-in law, or an external program.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub agents: Vec<AgentOverride>,
}

/// `[[control.agents]]`: who flies agents `ids` instead of `control.controller`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentOverride {
    pub ids: Vec<usize>,
    /// A built-in law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
    /// An external program (started once per agent, `sh -c 'exec COMMAND'`, speaking
    /// `docs/protocol.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// Its label in `summary.json` `controllers` (`external:LABEL`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Start {
    /// UAVs start uniformly at random in `[x_min, y_min, x_max, y_max]` (metres).
    pub region_m: [f64; 4],
    /// No two UAVs start closer than this.
    pub min_separation_m: f64,
    /// Each UAV starts at the centre of the cell its random point falls in (the lattice
    /// benchmark's UAVs start on cells); two may then share a cell if `min_separation_m` is 0.
    pub on_cell_centres: bool,
}

thread_local! {
    /// The preset a file is being read on top of: serde's container `default` fills every
    /// key the file leaves out from here, which is exactly "the file overrides the preset".
    static BASE: RefCell<Option<Scenario>> = const { RefCell::new(None) };
}

fn base() -> Scenario {
    BASE.with(|b| b.borrow().clone())
        .unwrap_or_else(presets::default_scenario)
}

macro_rules! default_from_base {
    ($t:ty, $field:ident) => {
        impl Default for $t {
            fn default() -> Self {
                base().$field
            }
        }
    };
}
default_from_base!(Terrain, terrain);
default_from_base!(Fire, fire);
default_from_base!(Vehicle, vehicle);
default_from_base!(Gains, control);
default_from_base!(Start, start);
default_from_base!(Sensing, sensing);
default_from_base!(Comm, comm);

impl Default for Scenario {
    fn default() -> Self {
        base()
    }
}

impl Default for EllipseSpec {
    fn default() -> Self {
        base().fire.ellipse
    }
}

/// Why a scenario was refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax, unknown key or wrong type; the message carries line, column and key.
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A value outside what firefleet can simulate.
    #[error("{path}: `{key}`: {message}")]
    Invalid {
        path: PathBuf,
        key: String,
        message: String,
    },
    #[error("unknown preset `{name}` (known: {known})")]
    UnknownPreset { name: String, known: String },
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let io = |source| ScenarioError::Io {
            path: path.to_owned(),
            source,
        };
        // Bounded as it is read: a scenario is a few kilobytes; a huge file would cost the
        // parser many times its size before any list length could be checked.
        let text = crate::bounded::read_to_string(path, MAX_SCENARIO_BYTES).map_err(io)?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates scenario text; `path` only names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let parse_err = |message: String| ScenarioError::Parse {
            path: path.to_owned(),
            message,
        };
        // First pass: only to learn which preset the file starts from.
        let table: toml::Table = parse_toml(text).map_err(parse_err)?;
        let preset = match table.get("preset") {
            None => None,
            Some(toml::Value::String(s)) => Some(s.clone()),
            Some(other) => {
                return Err(ScenarioError::Invalid {
                    path: path.to_owned(),
                    key: "preset".into(),
                    message: format!("must be a string, found {}", other.type_str()),
                });
            }
        };
        let base = match &preset {
            Some(name) => presets::by_name(name).ok_or_else(|| ScenarioError::Invalid {
                path: path.to_owned(),
                key: "preset".into(),
                message: format!(
                    "unknown preset `{name}` (known: {})",
                    presets::names().join(", ")
                ),
            })?,
            None => presets::default_scenario(),
        };
        BASE.with(|b| *b.borrow_mut() = Some(base));
        let parsed = parse_toml::<Scenario>(text);
        BASE.with(|b| *b.borrow_mut() = None);
        let mut sc = parsed.map_err(parse_err)?;
        sc.preset = preset;
        sc.validate()
            .map_err(|(key, message)| ScenarioError::Invalid {
                path: path.to_owned(),
                key,
                message,
            })?;
        let base_dir = path.parent().unwrap_or(Path::new(""));
        sc.load_files(base_dir)
            .map_err(|(key, message)| ScenarioError::Invalid {
                path: path.to_owned(),
                key,
                message,
            })?;
        Ok(sc)
    }

    /// A preset by name, validated, its shipped files (a fuel map) loaded.
    pub fn preset(name: &str) -> Result<Self, ScenarioError> {
        let mut sc = presets::by_name(name).ok_or_else(|| ScenarioError::UnknownPreset {
            name: name.into(),
            known: presets::names().join(", "),
        })?;
        sc.load_files(Path::new(""))
            .map_err(|(key, message)| ScenarioError::Invalid {
                path: PathBuf::from(format!("preset {name}")),
                key,
                message,
            })?;
        Ok(sc)
    }

    /// Reads the files the scenario names (its fuel map), relative to `base_dir` (the scenario
    /// file's directory; the run directory for a resolved scenario), and checks them against
    /// the scenario: the map covers the terrain, no ignition lies on unburnable fuel. On
    /// failure returns the key and why.
    pub fn load_files(&mut self, base_dir: &Path) -> Result<(), (String, String)> {
        let f = &mut self.fire;
        if f.fuel_map.is_empty() {
            f.fuel_data = FuelData(None);
            return Ok(());
        }
        let key = "fire.fuel_map".to_string();
        let loaded = fuel::load(&f.fuel_map, base_dir).map_err(|m| (key.clone(), m))?;
        if let Some(gap) =
            fuel::coverage_gap(&loaded.grid, self.terrain.width_m, self.terrain.height_m)
        {
            return Err((key, format!("{}: {gap}", f.fuel_map)));
        }
        let (cols, rows, cell_m) = (self.grid_cols(), self.grid_rows(), self.terrain.cell_m);
        let f = &mut self.fire;
        for (i, p) in f.ignitions.iter().enumerate() {
            let ix = ((p[0] / cell_m) as usize).min(cols - 1);
            let iy = ((p[1] / cell_m) as usize).min(rows - 1);
            let centre = [(ix as f64 + 0.5) * cell_m, (iy as f64 + 0.5) * cell_m];
            let m = fuel::resample_at(&loaded.grid, centre);
            if m <= 0.0 {
                return Err((
                    format!("fire.ignitions[{i}]"),
                    format!(
                        "[{}, {}] lies on unburnable fuel (0 or NODATA in {}): it would never burn",
                        p[0], p[1], f.fuel_map
                    ),
                ));
            }
        }
        f.fuel_data = FuelData(Some(std::sync::Arc::new(loaded)));
        Ok(())
    }

    /// Gives the scenario a fuel map from its text (`name` goes into `fire.fuel_map`), checked
    /// as a file would be. For tests and for programs that build scenarios.
    pub fn set_fuel_map_text(&mut self, name: &str, text: &str) -> Result<(), (String, String)> {
        let loaded = fuel::parse(name, std::sync::Arc::from(text))
            .map_err(|m| ("fire.fuel_map".to_string(), m))?;
        if let Some(gap) =
            fuel::coverage_gap(&loaded.grid, self.terrain.width_m, self.terrain.height_m)
        {
            return Err(("fire.fuel_map".into(), format!("{name}: {gap}")));
        }
        self.fire.fuel_map = name.to_string();
        self.fire.fuel_data = FuelData(Some(std::sync::Arc::new(loaded)));
        Ok(())
    }

    /// The fuel multipliers per fire cell (row-major from the south-west), if the scenario
    /// has a fuel map and it was loaded ([`Scenario::load_files`]).
    pub fn fuel_multipliers(&self) -> Option<Vec<f32>> {
        self.fire.fuel_data.0.as_ref().map(|l| {
            fuel::resample(
                &l.grid,
                self.grid_cols(),
                self.grid_rows(),
                self.terrain.cell_m,
            )
        })
    }

    /// This scenario as a TOML file that [`Scenario::from_toml`] reads back to the same value.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises")
    }

    /// Number of control ticks of the run.
    pub fn ticks(&self) -> u64 {
        (self.duration_s / self.dt_s).round() as u64
    }

    /// Fire step as a whole number of ticks (at least one).
    pub fn fire_step_ticks(&self) -> u64 {
        ((self.fire.step_s / self.dt_s).round() as u64).max(1)
    }

    pub fn grid_cols(&self) -> usize {
        (self.terrain.width_m / self.terrain.cell_m).round() as usize
    }

    pub fn grid_rows(&self) -> usize {
        (self.terrain.height_m / self.terrain.cell_m).round() as usize
    }

    /// The built-in law agent `id` flies by this scenario (`control.agents` overrides, the
    /// last one naming it winning as in the run's resolution, over `control.controller`);
    /// `None`: an external program.
    pub fn law_of(&self, id: usize) -> Option<&str> {
        match self
            .control
            .agents
            .iter()
            .rev()
            .find(|o| o.ids.contains(&id))
        {
            Some(o) => o.controller.as_deref(),
            None => Some(&self.control.controller),
        }
    }

    /// Agent `id`'s UAV puts out (or treats) what burns beneath it: every UAV but those of
    /// the uncontrolled baseline, [`NO_CONTROL_LAW`].
    pub fn treats(&self, id: usize) -> bool {
        self.law_of(id) != Some(NO_CONTROL_LAW)
    }

    /// Checks every value against the range firefleet can simulate; on failure returns the
    /// key and what is allowed.
    /// Checks every value against what firefleet can simulate: one validator per section,
    /// in the file's order. On failure the key (`fire.wind_speed_mps`) and why, with the
    /// allowed range.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.check_run()?;
        self.check_terrain()?;
        self.check_fire()?;
        self.check_fuel_map()?;
        self.check_wind_schedule()?;
        self.check_fire_model()?;
        self.check_vehicle()?;
        self.check_bases()?;
        self.check_sensing()?;
        if !(self.safety.min_separation_m > 0.0 && self.safety.min_separation_m <= 1000.0) {
            return Err((
                "safety.min_separation_m".into(),
                format!(
                    "must be in (0, 1000] m, found {}",
                    self.safety.min_separation_m
                ),
            ));
        }
        self.check_control()?;
        self.check_comm()?;
        self.check_start()?;
        self.check_hosts()?;
        Ok(())
    }

    /// `[[hosts]]`: at most [`MAX_HOSTS`], each named once, with an endpoint, its agents in
    /// the swarm and on no other host.
    fn check_hosts(&self) -> Result<(), (String, String)> {
        let bad = |key: String, msg: String| Err((key, msg));
        if self.hosts.len() > MAX_HOSTS {
            return bad(
                "hosts".into(),
                format!("at most {MAX_HOSTS} hosts, found {}", self.hosts.len()),
            );
        }
        let mut placed: Vec<Option<usize>> = vec![None; self.agents];
        for (i, h) in self.hosts.iter().enumerate() {
            let key = |k: &str| format!("hosts[{i}].{k}");
            let name_ok = (1..=32).contains(&h.name.len())
                && h.name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
            if !name_ok {
                return bad(
                    key("name"),
                    format!(
                        "must be 1..=32 letters, digits, `-` or `_`, found {:?}",
                        h.name
                    ),
                );
            }
            if self.hosts[..i].iter().any(|o| o.name == h.name) {
                return bad(key("name"), format!("{:?} names two hosts", h.name));
            }
            check_endpoint(&h.endpoint).map_err(|m| (key("endpoint"), m))?;
            if h.agents.is_empty() {
                return bad(key("agents"), "must place at least one agent".into());
            }
            for &id in &h.agents {
                match placed.get_mut(id) {
                    None => {
                        return bad(
                            key("agents"),
                            format!(
                                "agent {id} does not exist ({} agents: 0..{})",
                                self.agents,
                                self.agents - 1
                            ),
                        );
                    }
                    Some(Some(other)) => {
                        return bad(
                            key("agents"),
                            format!(
                                "agent {id} is placed on {} already",
                                self.hosts[*other].name
                            ),
                        );
                    }
                    Some(p) => *p = Some(i),
                }
            }
        }
        Ok(())
    }

    /// Every float finite; the swarm, the step and the duration (`agents`, `dt_s`, `duration_s`).
    fn check_run(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        // Every float first: NaN and infinities are never meaningful.
        for (key, v) in self.float_fields() {
            if !v.is_finite() {
                return bad(&key, format!("must be a finite number, found {v}"));
            }
        }
        if self.agents == 0 || self.agents > MAX_AGENTS {
            return bad(
                "agents",
                format!("must be 1..={MAX_AGENTS}, found {}", self.agents),
            );
        }
        if !(self.dt_s > 0.0 && self.dt_s <= 1.0) {
            return bad("dt_s", format!("must be in (0, 1] s, found {}", self.dt_s));
        }
        if self.duration_s <= 0.0 {
            return bad(
                "duration_s",
                format!("must be > 0 s, found {}", self.duration_s),
            );
        }
        if self.ticks() > MAX_TICKS {
            return bad(
                "duration_s",
                format!(
                    "duration_s / dt_s = {} ticks, more than the limit {MAX_TICKS}",
                    self.ticks()
                ),
            );
        }
        Ok(())
    }

    /// `[terrain]`: the cell size and the sides, within the grid limit.
    fn check_terrain(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let t = &self.terrain;
        if !(t.cell_m > 0.0 && t.cell_m <= 100.0) {
            return bad(
                "terrain.cell_m",
                format!("must be in (0, 100] m, found {}", t.cell_m),
            );
        }
        for (key, side) in [
            ("terrain.width_m", t.width_m),
            ("terrain.height_m", t.height_m),
        ] {
            let cells = side / t.cell_m;
            if !(side > 0.0 && cells >= 1.0 && cells <= MAX_GRID_SIDE_CELLS as f64) {
                return bad(
                    key,
                    format!(
                        "must be > 0 and at most {MAX_GRID_SIDE_CELLS} cells of {} m, found {side} m",
                        t.cell_m
                    ),
                );
            }
        }
        Ok(())
    }

    /// `[fire]`: the model (and that it fits the task), ignitions on the terrain, rates, the wind and its schedule, the fuel map's name, the static ellipse.
    /// `[fire]`: ignitions on the terrain, the rates and the wind, the grid's neighbourhood, the envelope's vertices.
    fn check_fire(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let t = &self.terrain;
        let f = &self.fire;
        if f.model != FireModel::StaticEllipse {
            if f.ignitions.is_empty() || f.ignitions.len() > MAX_IGNITIONS {
                return bad(
                    "fire.ignitions",
                    format!(
                        "needs 1..={MAX_IGNITIONS} points, found {}",
                        f.ignitions.len()
                    ),
                );
            }
            for (i, p) in f.ignitions.iter().enumerate() {
                if !(0.0..t.width_m).contains(&p[0]) || !(0.0..t.height_m).contains(&p[1]) {
                    return bad(
                        &format!("fire.ignitions[{i}]"),
                        format!(
                            "[{}, {}] is off the terrain [0, {}) x [0, {}) m",
                            p[0], p[1], t.width_m, t.height_m
                        ),
                    );
                }
            }
        }
        if !(0.0..=50.0).contains(&f.wind_speed_mps) {
            return bad(
                "fire.wind_speed_mps",
                format!("must be in [0, 50] m/s, found {}", f.wind_speed_mps),
            );
        }
        if !(-360.0..=360.0).contains(&f.wind_dir_deg) {
            return bad(
                "fire.wind_dir_deg",
                format!("must be in [-360, 360] degrees, found {}", f.wind_dir_deg),
            );
        }
        if !(f.head_rate_mps > 0.0 && f.head_rate_mps <= 10.0) {
            return bad(
                "fire.head_rate_mps",
                format!("must be in (0, 10] m/s, found {}", f.head_rate_mps),
            );
        }
        if !(f.residence_s >= 1e-3 && f.residence_s <= 1e7) {
            return bad(
                "fire.residence_s",
                format!("must be in [0.001, 1e7] s, found {}", f.residence_s),
            );
        }
        if !(0.0..=86_400.0).contains(&f.preburn_s) {
            return bad(
                "fire.preburn_s",
                format!("must be in [0, 86400] s, found {}", f.preburn_s),
            );
        }
        // Bounded below: the pre-burn is stepped at this interval (86400 s / 0.05 s at most).
        if !(f.step_s >= 0.05 && f.step_s <= 60.0) {
            return bad(
                "fire.step_s",
                format!("must be in [0.05, 60] s, found {}", f.step_s),
            );
        }
        if !(1..=8).contains(&f.neighbourhood_cells) {
            return bad(
                "fire.neighbourhood_cells",
                format!("must be 1..=8, found {}", f.neighbourhood_cells),
            );
        }
        if !(f.initial_radius_m > 0.0 && f.initial_radius_m <= 1e4) {
            return bad(
                "fire.initial_radius_m",
                format!("must be in (0, 10000] m, found {}", f.initial_radius_m),
            );
        }
        if !(f.vertex_spacing_m >= 0.01 && f.vertex_spacing_m <= 100.0) {
            return bad(
                "fire.vertex_spacing_m",
                format!("must be in [0.01, 100] m, found {}", f.vertex_spacing_m),
            );
        }
        Ok(())
    }

    /// `fire.fuel_map`: only for the grid model, a plain path (the file itself is read by `load_files`).
    fn check_fuel_map(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let f = &self.fire;
        if !f.fuel_map.is_empty() {
            if f.model != FireModel::Grid {
                return bad(
                    "fire.fuel_map",
                    format!(
                        "a fuel map needs fire.model = \"grid\", found {:?}",
                        f.model
                    ),
                );
            }
            if f.fuel_map.len() > 4096 || f.fuel_map.contains('\0') {
                return bad(
                    "fire.fuel_map",
                    "must be a path of 1..=4096 characters".into(),
                );
            }
        }
        Ok(())
    }

    /// `[[fire.wind_schedule]]`: how many, in order, within the run, each wind possible.
    fn check_wind_schedule(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let f = &self.fire;
        if f.wind_schedule.len() > MAX_WIND_CHANGES {
            return bad(
                "fire.wind_schedule",
                format!(
                    "at most {MAX_WIND_CHANGES} changes, found {}",
                    f.wind_schedule.len()
                ),
            );
        }
        let mut prev: Option<f64> = None;
        for (i, w) in f.wind_schedule.iter().enumerate() {
            let key = |k: &str| format!("fire.wind_schedule[{i}].{k}");
            if w.at_s < -f.preburn_s || w.at_s > MAX_TICKS as f64 * self.dt_s {
                return bad(
                    &key("at_s"),
                    format!(
                        "must be in [-fire.preburn_s, duration] = [{}, {}] s, found {}",
                        -f.preburn_s, self.duration_s, w.at_s
                    ),
                );
            }
            if let Some(p) = prev
                && w.at_s <= p
            {
                return bad(
                    &key("at_s"),
                    format!(
                        "the schedule must be in order: {} s does not come after the entry before it ({p} s)",
                        w.at_s
                    ),
                );
            }
            prev = Some(w.at_s);
            if !(0.0..=50.0).contains(&w.speed_mps) {
                return bad(
                    &key("speed_mps"),
                    format!("must be in [0, 50] m/s, found {}", w.speed_mps),
                );
            }
            if !(-360.0..=360.0).contains(&w.dir_deg) {
                return bad(
                    &key("dir_deg"),
                    format!("must be in [-360, 360] degrees, found {}", w.dir_deg),
                );
            }
        }
        Ok(())
    }

    /// `fire.model` fits the task; the static ellipse has positive semi-axes.
    fn check_fire_model(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let f = &self.fire;
        for (key, x) in [
            ("fire.ellipse.e_m", f.ellipse.e_m),
            ("fire.ellipse.f_m", f.ellipse.f_m),
        ] {
            if x.abs() > 1e6 {
                return bad(key, format!("must be at most 1e6 m, found {x}"));
            }
        }
        if f.model == FireModel::StaticEllipse && !(f.ellipse.e_m > 0.0 && f.ellipse.f_m > 0.0) {
            return bad("fire.ellipse", "semi-axes e_m and f_m must be > 0 m".into());
        }
        match (self.task, f.model) {
            (Task::Suppress, FireModel::Grid | FireModel::Lattice)
            | (Task::Track, FireModel::Envelope | FireModel::StaticEllipse) => {}
            (task, model) => {
                return bad(
                    "fire.model",
                    format!(
                        "{model:?} does not fit task {}: suppress needs \"grid\" or \"lattice\", track needs \"envelope\" or \"static-ellipse\"",
                        task.as_str()
                    ),
                );
            }
        }
        if !(1..=MAX_IGNITION_BLOCK_CELLS).contains(&f.ignition_block_cells) {
            return bad(
                "fire.ignition_block_cells",
                format!(
                    "must be 1..={MAX_IGNITION_BLOCK_CELLS} cells, found {}",
                    f.ignition_block_cells
                ),
            );
        }
        if f.model == FireModel::Lattice {
            self.check_lattice()?;
        }
        Ok(())
    }

    /// `[fire.lattice]` and what the lattice model cannot honour: probabilities in [0, 1], a
    /// treatment no larger than `beta`, no wind, a fire step of whole ticks.
    fn check_lattice(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let f = &self.fire;
        let l = &f.lattice;
        for (key, p) in [
            ("fire.lattice.alpha", l.alpha),
            ("fire.lattice.beta", l.beta),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(
                    key,
                    format!("is a probability: must be in [0, 1], found {p}"),
                );
            }
        }
        if !(0.0..=l.beta).contains(&l.delta_beta) {
            return bad(
                "fire.lattice.delta_beta",
                format!(
                    "must be in [0, fire.lattice.beta] = [0, {}], found {}",
                    l.beta, l.delta_beta
                ),
            );
        }
        if f.wind_speed_mps != 0.0 || !f.wind_schedule.is_empty() {
            return bad(
                if f.wind_schedule.is_empty() {
                    "fire.wind_speed_mps"
                } else {
                    "fire.wind_schedule"
                },
                "the lattice model has no wind: set fire.wind_speed_mps = 0 and leave out fire.wind_schedule".into(),
            );
        }
        let ticks = f.step_s / self.dt_s;
        if (ticks - ticks.round()).abs() > 1e-9 {
            return bad(
                "fire.step_s",
                format!(
                    "the lattice steps once per fire step, which must be a whole number of ticks: {} s is {ticks} ticks of dt_s = {} s",
                    f.step_s, self.dt_s
                ),
            );
        }
        Ok(())
    }

    /// `[vehicle]`: the limits, the unicycle's mass, inertia and offset, suppression and the tank.
    fn check_vehicle(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let v = &self.vehicle;
        for (key, x) in [
            ("vehicle.max_speed_mps", v.max_speed_mps),
            ("vehicle.max_accel_mps2", v.max_accel_mps2),
            ("vehicle.max_turn_rate_radps", v.max_turn_rate_radps),
        ] {
            if !(0.0..=1e6).contains(&x) {
                return bad(
                    key,
                    format!("must be in [0, 1e6] (0 = no limit), found {x}"),
                );
            }
        }
        // The unicycle inverts a matrix of these: far from [1e-3, 1e6] it overflows.
        for (key, x) in [
            ("vehicle.mass_kg", v.mass_kg),
            ("vehicle.inertia_kgm2", v.inertia_kgm2),
            ("vehicle.offset_m", v.offset_m),
        ] {
            if !(1e-3..=1e6).contains(&x) {
                return bad(key, format!("must be in [0.001, 1e6], found {x}"));
            }
        }
        if !(0.0..=1.0e6).contains(&v.suppress_rate_cells_per_s) {
            return bad(
                "vehicle.suppress_rate_cells_per_s",
                format!(
                    "must be in [0, 1e6] cells/s (0 = no limit), found {}",
                    v.suppress_rate_cells_per_s
                ),
            );
        }
        if !(0.0..=1e4).contains(&v.suppress_radius_m) {
            return bad(
                "vehicle.suppress_radius_m",
                format!("must be in [0, 10000] m, found {}", v.suppress_radius_m),
            );
        }
        if v.tank_cells > MAX_TANK_CELLS {
            return bad(
                "vehicle.tank_cells",
                format!(
                    "must be in 0..={MAX_TANK_CELLS} cells (0 = unlimited), found {}",
                    v.tank_cells
                ),
            );
        }
        if !(0.0..=86_400.0).contains(&v.refill_s) {
            return bad(
                "vehicle.refill_s",
                format!("must be in [0, 86400] s, found {}", v.refill_s),
            );
        }
        Ok(())
    }

    /// `[[bases]]`: how many, each on the terrain.
    fn check_bases(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let t = &self.terrain;
        if self.bases.len() > MAX_BASES {
            return bad(
                "bases",
                format!("at most {MAX_BASES} bases, found {}", self.bases.len()),
            );
        }
        for (i, b) in self.bases.iter().enumerate() {
            for (axis, v, side) in [("x_m", b.x_m, t.width_m), ("y_m", b.y_m, t.height_m)] {
                if !(0.0..=side).contains(&v) {
                    return bad(
                        &format!("bases[{i}].{axis}"),
                        format!(
                            "{v} m is off the terrain: a base must lie in [0, {}] x [0, {}] m",
                            t.width_m, t.height_m
                        ),
                    );
                }
            }
        }
        Ok(())
    }

    /// `[sensing]`: the range.
    fn check_sensing(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        if !(0.0..=1.0e6).contains(&self.sensing.range_m) {
            return bad(
                "sensing.range_m",
                format!(
                    "must be in [0, 1e6] m (0 = unlimited), found {}",
                    self.sensing.range_m
                ),
            );
        }
        Ok(())
    }

    /// `[control]`: the gains, the law's name, `[[control.agents]]` (each id once, a law or a program).
    fn check_control(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let g = &self.control;
        for (key, x) in [
            ("control.c_damping", g.c_damping),
            ("control.track_k_h", g.track_k_h),
            ("control.track_a", g.track_a),
            ("control.suppress_b", g.suppress_b),
            ("control.suppress_d_m", g.suppress_d_m),
            ("control.suppress_a", g.suppress_a),
            ("control.suppress_d0_m", g.suppress_d0_m),
            ("control.dead_repulsion_m", g.dead_repulsion_m),
            ("control.far_field_near_m", g.far_field_near_m),
        ] {
            if !(0.0..=1e9).contains(&x) {
                return bad(key, format!("must be in [0, 1e9], found {x}"));
            }
        }
        if !(0.0..=1.0).contains(&g.far_field_theta) {
            return bad(
                "control.far_field_theta",
                format!(
                    "must be in [0, 1] (0 = every cell summed exactly), found {}",
                    g.far_field_theta
                ),
            );
        }
        if g.controller.is_empty() || g.controller.len() > 64 {
            return bad(
                "control.controller",
                "must name a built-in law (1..=64 characters; see `firefleet controllers`)".into(),
            );
        }
        let mut taken = vec![false; self.agents];
        if g.agents.len() > MAX_AGENTS {
            return bad(
                "control.agents",
                format!("at most {MAX_AGENTS} entries, found {}", g.agents.len()),
            );
        }
        for (i, o) in g.agents.iter().enumerate() {
            let key = |k: &str| format!("control.agents[{i}].{k}");
            if o.ids.is_empty() {
                return bad(&key("ids"), "must list at least one agent id".into());
            }
            for &id in &o.ids {
                if id >= self.agents {
                    return bad(
                        &key("ids"),
                        format!(
                            "agent {id} does not exist ({} agents: 0..{})",
                            self.agents,
                            self.agents - 1
                        ),
                    );
                }
                if std::mem::replace(&mut taken[id], true) {
                    return bad(&key("ids"), format!("agent {id} is given twice"));
                }
            }
            match (&o.controller, &o.command) {
                (Some(_), None) | (None, Some(_)) => {}
                _ => {
                    return bad(
                        &format!("control.agents[{i}]"),
                        "give exactly one of `controller` (a built-in law) or `command` (a program)"
                            .into(),
                    );
                }
            }
            if o.command
                .as_ref()
                .is_some_and(|c| c.trim().is_empty() || c.len() > 4096)
            {
                return bad(
                    &key("command"),
                    "must be a command line of 1..=4096 characters".into(),
                );
            }
        }
        if !(g.track_k > 0.0 && g.track_k <= 4.0) {
            return bad(
                "control.track_k",
                format!("must be in (0, 4], found {}", g.track_k),
            );
        }
        Ok(())
    }

    /// `[comm]`: the range.
    fn check_comm(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        if !(0.0..=1e7).contains(&self.comm.range_m) {
            return bad(
                "comm.range_m",
                format!(
                    "must be in [0, 1e7] m (0 = no limit), found {}",
                    self.comm.range_m
                ),
            );
        }
        Ok(())
    }

    /// `[start]`: the region, and that the swarm fits in it that far apart.
    fn check_start(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, msg: String| Err((key.to_string(), msg));
        let s = &self.start;
        let [x0, y0, x1, y1] = s.region_m;
        if s.region_m.iter().any(|v| v.abs() > 1e7) {
            return bad(
                "start.region_m",
                format!("corners must be within ±1e7 m, found {:?}", s.region_m),
            );
        }
        if !(x0 < x1 && y0 < y1) {
            return bad(
                "start.region_m",
                format!(
                    "needs x_min < x_max and y_min < y_max, found {:?}",
                    s.region_m
                ),
            );
        }
        if s.min_separation_m < 0.0 {
            return bad(
                "start.min_separation_m",
                format!("must be >= 0 m, found {}", s.min_separation_m),
            );
        }
        // Can the requested number of UAVs be placed that far apart? A disc-packing bound.
        let area = (x1 - x0) * (y1 - y0);
        let need =
            self.agents as f64 * std::f64::consts::PI * (s.min_separation_m / 2.0).powi(2) * 2.0;
        if need > area {
            return bad(
                "start.min_separation_m",
                format!(
                    "{} UAVs cannot start {} m apart in a {:.0} m² region; lower it or widen start.region_m",
                    self.agents, s.min_separation_m, area
                ),
            );
        }
        Ok(())
    }

    fn float_fields(&self) -> Vec<(String, f64)> {
        let (f, v, g, t) = (&self.fire, &self.vehicle, &self.control, &self.terrain);
        let mut out: Vec<(String, f64)> = vec![
            ("duration_s".into(), self.duration_s),
            ("dt_s".into(), self.dt_s),
            ("terrain.width_m".into(), t.width_m),
            ("terrain.height_m".into(), t.height_m),
            ("terrain.cell_m".into(), t.cell_m),
            ("fire.wind_speed_mps".into(), f.wind_speed_mps),
            ("fire.wind_dir_deg".into(), f.wind_dir_deg),
            ("fire.head_rate_mps".into(), f.head_rate_mps),
            ("fire.residence_s".into(), f.residence_s),
            ("fire.preburn_s".into(), f.preburn_s),
            ("fire.step_s".into(), f.step_s),
            ("fire.initial_radius_m".into(), f.initial_radius_m),
            ("fire.vertex_spacing_m".into(), f.vertex_spacing_m),
            ("fire.ellipse.xc_m".into(), f.ellipse.xc_m),
            ("fire.ellipse.yc_m".into(), f.ellipse.yc_m),
            ("fire.ellipse.e_m".into(), f.ellipse.e_m),
            ("fire.ellipse.f_m".into(), f.ellipse.f_m),
            ("fire.ellipse.alpha_deg".into(), f.ellipse.alpha_deg),
            ("fire.lattice.alpha".into(), f.lattice.alpha),
            ("fire.lattice.beta".into(), f.lattice.beta),
            ("fire.lattice.delta_beta".into(), f.lattice.delta_beta),
            ("vehicle.max_speed_mps".into(), v.max_speed_mps),
            ("vehicle.max_accel_mps2".into(), v.max_accel_mps2),
            ("vehicle.max_turn_rate_radps".into(), v.max_turn_rate_radps),
            ("vehicle.mass_kg".into(), v.mass_kg),
            ("vehicle.inertia_kgm2".into(), v.inertia_kgm2),
            ("vehicle.offset_m".into(), v.offset_m),
            ("vehicle.suppress_radius_m".into(), v.suppress_radius_m),
            (
                "vehicle.suppress_rate_cells_per_s".into(),
                v.suppress_rate_cells_per_s,
            ),
            ("control.c_damping".into(), g.c_damping),
            ("control.track_k_h".into(), g.track_k_h),
            ("control.track_a".into(), g.track_a),
            ("control.track_k".into(), g.track_k),
            ("control.suppress_b".into(), g.suppress_b),
            ("control.suppress_d_m".into(), g.suppress_d_m),
            ("control.suppress_a".into(), g.suppress_a),
            ("control.suppress_d0_m".into(), g.suppress_d0_m),
            ("control.dead_repulsion_m".into(), g.dead_repulsion_m),
            ("start.min_separation_m".into(), self.start.min_separation_m),
            ("vehicle.refill_s".into(), v.refill_s),
            ("control.far_field_theta".into(), g.far_field_theta),
            ("control.far_field_near_m".into(), g.far_field_near_m),
            ("sensing.range_m".into(), self.sensing.range_m),
            ("comm.range_m".into(), self.comm.range_m),
            (
                "safety.min_separation_m".into(),
                self.safety.min_separation_m,
            ),
        ];
        for (i, b) in self.bases.iter().enumerate() {
            out.push((format!("bases[{i}].x_m"), b.x_m));
            out.push((format!("bases[{i}].y_m"), b.y_m));
        }
        for (i, w) in f.wind_schedule.iter().enumerate() {
            out.push((format!("fire.wind_schedule[{i}].at_s"), w.at_s));
            out.push((format!("fire.wind_schedule[{i}].speed_mps"), w.speed_mps));
            out.push((format!("fire.wind_schedule[{i}].dir_deg"), w.dir_deg));
        }
        for (i, p) in f.ignitions.iter().enumerate() {
            out.push((format!("fire.ignitions[{i}]"), p[0]));
            out.push((format!("fire.ignitions[{i}]"), p[1]));
        }
        for (i, x) in self.start.region_m.iter().enumerate() {
            out.push((format!("start.region_m[{i}]"), *x));
        }
        out
    }
}

/// Deserializes TOML into `T` with an error a user can act on, on one line: where (line and
/// column), which key (`fire.wind_speed_mps`), and what was wrong, in words (`expected a
/// number, found the string "3"`), never serde's type names.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    let de = toml::de::Deserializer::parse(text).map_err(|e| one_line(&e.to_string()))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        let at = inner
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let col = before.len() - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
                format!("line {line}, column {col}: ")
            })
            .unwrap_or_default();
        let what = plain_words(inner.message());
        if key.is_empty() || key == "." {
            format!("{at}{what}")
        } else {
            format!("{at}`{key}`: {what}")
        }
    })
}

/// serde's "invalid type: string \"ten\", expected usize" in words a user reads.
fn plain_words(msg: &str) -> String {
    let msg = msg.trim();
    let Some(rest) = msg
        .strip_prefix("invalid type: ")
        .or_else(|| msg.strip_prefix("invalid value: "))
    else {
        return msg.to_string();
    };
    let rest = rest.replace('`', "");
    let Some((found, expected)) = rest.split_once(", expected ") else {
        return msg.to_string();
    };
    let expected = match expected {
        "usize" | "u64" | "u32" | "u16" | "u8" => "a whole number (0 or more)".to_string(),
        "i64" | "i32" => "a whole number".to_string(),
        "f64" | "f32" => "a number".to_string(),
        "a boolean" | "bool" => "true or false".to_string(),
        "a sequence" => "a list".to_string(),
        e if e.starts_with("struct ") || e == "a map" => "a table".to_string(),
        e if e.starts_with("an array of length") => e.replace("an array", "a list"),
        e => e.to_string(),
    };
    let found = if let Some(s) = found.strip_prefix("string ") {
        format!("the string {s}")
    } else if let Some(n) = found.strip_prefix("integer ") {
        format!("the whole number {n}")
    } else if let Some(n) = found.strip_prefix("floating point ") {
        format!("the number {n}")
    } else if let Some(b) = found.strip_prefix("boolean ") {
        b.to_string()
    } else if found == "sequence" {
        "a list".to_string()
    } else if found == "map" {
        "a table".to_string()
    } else {
        found.to_string()
    };
    format!("expected {expected}, found {found}")
}

/// toml's messages span several lines with a source excerpt; keep the first line (which has
/// line and column) and the message proper, joined, so the CLI prints one clear line.
pub fn one_line(msg: &str) -> String {
    let lines: Vec<&str> = msg
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let head = lines.first().copied().unwrap_or("");
    let tail = lines.last().copied().unwrap_or("");
    if head == tail {
        head.to_string()
    } else {
        format!("{head}: {tail}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, Path::new("test.toml"))
    }

    #[test]
    fn file_overrides_only_the_keys_it_names() {
        let sc =
            parse("preset = \"paper-suppress-double\"\nagents = 7\n[fire]\nwind_speed_mps = 1.0\n")
                .unwrap();
        let base = Scenario::preset("paper-suppress-double").unwrap();
        assert_eq!(sc.agents, 7);
        assert_eq!(sc.fire.wind_speed_mps, 1.0);
        assert_eq!(
            sc.fire.ignitions, base.fire.ignitions,
            "unnamed key keeps the preset value"
        );
        assert_eq!(sc.control, base.control);
    }

    #[test]
    fn a_scenario_without_a_preset_round_trips_through_json() {
        let sc = parse("agents = 4\n").unwrap();
        assert_eq!(sc.preset, None);
        let back: Scenario = serde_json::from_str(&serde_json::to_string(&sc).unwrap()).unwrap();
        assert_eq!(back, sc);
        assert!(sc.to_toml().lines().all(|l| !l.starts_with("preset")));
    }

    #[test]
    fn every_preset_round_trips_through_its_toml() {
        for name in presets::names() {
            let sc = Scenario::preset(name).unwrap();
            sc.validate().unwrap_or_else(|e| panic!("{name}: {e:?}"));
            let back = parse(&sc.to_toml()).unwrap();
            assert_eq!(back, sc, "{name}");
        }
    }

    #[test]
    fn typo_names_file_line_and_key() {
        let err = parse("agents = 10\n[fire]\nwind_sped_mps = 3.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("test.toml"), "{err}");
        assert!(err.contains("line 3"), "{err}");
        assert!(err.contains("wind_sped_mps"), "{err}");
    }

    #[test]
    fn wrong_type_names_file_line_and_key_in_words() {
        let err = parse("agents = \"ten\"\n").unwrap_err().to_string();
        assert!(err.contains("line 1") && err.contains("test.toml"), "{err}");
        assert!(
            err.contains("`agents`: expected a whole number (0 or more), found the string \"ten\""),
            "{err}"
        );
        let err = parse("[fire]\nwind_speed_mps = \"3\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 2") && err.contains("`fire.wind_speed_mps`: expected a number"),
            "{err}"
        );
        let err = parse("[fire]\nignitions = [[1.0]]\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("fire.ignitions"), "{err}");
    }

    #[test]
    fn impossible_values_say_the_allowed_range() {
        for (text, key) in [
            ("agents = 0", "agents"),
            ("agents = 100000", "agents"),
            ("duration_s = -5.0", "duration_s"),
            ("duration_s = nan", "duration_s"),
            ("[fire]\nignitions = [[500.0, 5.0]]", "fire.ignitions[0]"),
            ("[fire]\nwind_speed_mps = inf", "fire.wind_speed_mps"),
            ("preset = \"nope\"", "preset"),
            ("[fire]\nstep_s = 1e-300", "fire.step_s"),
            ("[fire]\nresidence_s = 1e300", "fire.residence_s"),
            ("[vehicle]\nmass_kg = 1e-300", "vehicle.mass_kg"),
            ("[vehicle]\nmax_speed_mps = 1e300", "vehicle.max_speed_mps"),
            ("[control]\nsuppress_b = 1e300", "control.suppress_b"),
            (
                "[start]\nregion_m = [0.0, 0.0, 1e300, 1e300]",
                "start.region_m",
            ),
        ] {
            let err = parse(text).unwrap_err();
            match &err {
                ScenarioError::Invalid { key: k, .. } => assert_eq!(k, key, "{text}: {err}"),
                other => panic!("{text}: expected Invalid, got {other}"),
            }
        }
    }

    /// The harder-world keys round-trip through TOML (bases, a wind schedule, tanks,
    /// sensing, the far field), and every one appears in the serialised form.
    #[test]
    fn harder_world_keys_round_trip_and_show() {
        let text = "preset = \"paper-suppress-double\"\n\
            [vehicle]\ntank_cells = 300\nrefill_s = 20.0\n\
            [sensing]\nrange_m = 40.0\n\
            [[bases]]\nx_m = 5.0\ny_m = 5.0\n\
            [[bases]]\nx_m = 95.0\ny_m = 100.0\n\
            [[fire.wind_schedule]]\nat_s = 60.0\nspeed_mps = 3.0\ndir_deg = 90.0\n\
            [[fire.wind_schedule]]\nat_s = 120.0\nspeed_mps = 1.0\ndir_deg = 180.0\n";
        let sc = parse(text).unwrap();
        assert_eq!(sc.vehicle.tank_cells, 300);
        assert_eq!(sc.bases.len(), 2);
        assert_eq!(sc.fire.wind_schedule[1].dir_deg, 180.0);
        assert_eq!(sc.sensing.range_m, 40.0);
        let back = parse(&sc.to_toml()).unwrap();
        assert_eq!(back, sc);
        let paper = Scenario::preset("paper-suppress-single").unwrap().to_toml();
        for key in [
            "tank_cells",
            "refill_s",
            "fuel_map",
            "wind_schedule",
            "range_m",
            "bases",
            "far_field_theta",
            "far_field_near_m",
            "far_field_min_cells",
        ] {
            assert!(paper.contains(key), "{key} not shown:\n{paper}");
        }
    }

    /// Each bad harder-world input is refused with its key named and what is allowed.
    #[test]
    fn bad_harder_world_inputs_name_their_key() {
        for (text, key, needle) in [
            (
                "[[bases]]\nx_m = 150.0\ny_m = 5.0",
                "bases[0].x_m",
                "off the terrain",
            ),
            (
                "[[bases]]\nx_m = 5.0\ny_m = -1.0",
                "bases[0].y_m",
                "off the terrain",
            ),
            (
                "[[fire.wind_schedule]]\nat_s = 60.0\nspeed_mps = 1.0\ndir_deg = 0.0\n\
                 [[fire.wind_schedule]]\nat_s = 30.0\nspeed_mps = 1.0\ndir_deg = 0.0",
                "fire.wind_schedule[1].at_s",
                "in order",
            ),
            (
                "[[fire.wind_schedule]]\nat_s = 60.0\nspeed_mps = -1.0\ndir_deg = 0.0",
                "fire.wind_schedule[0].speed_mps",
                "[0, 50]",
            ),
            (
                "[vehicle]\ntank_cells = 5000000000",
                "vehicle.tank_cells",
                "0 = unlimited",
            ),
            (
                "[vehicle]\nrefill_s = -3.0",
                "vehicle.refill_s",
                "[0, 86400]",
            ),
            (
                "[sensing]\nrange_m = -3.0",
                "sensing.range_m",
                "0 = unlimited",
            ),
            (
                "[control]\nfar_field_theta = 2.0",
                "control.far_field_theta",
                "[0, 1]",
            ),
            (
                "[fire]\nfuel_map = \"nope.asc\"",
                "fire.fuel_map",
                "nope.asc",
            ),
        ] {
            match parse(text) {
                Err(ScenarioError::Invalid {
                    key: k, message, ..
                }) => {
                    assert_eq!(k, key, "{text}: {message}");
                    assert!(message.contains(needle), "{text}: {message}");
                }
                other => panic!("{text}: expected Invalid, got {other:?}"),
            }
        }
        // A negative tank does not even parse as a cell count: the key and line are named.
        let e = parse("[vehicle]\ntank_cells = -5").unwrap_err().to_string();
        assert!(
            e.contains("`vehicle.tank_cells`") && e.contains("line 2") && e.contains("-5"),
            "{e}"
        );
    }

    /// A fuel map beside the scenario file is read relative to it; one with a bad line or one
    /// that does not cover the terrain is refused naming the key, the file and the line.
    #[test]
    fn fuel_maps_are_read_beside_the_scenario_and_checked() {
        let dir = std::env::temp_dir().join(format!("ff-scn-fuel-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("maps")).unwrap();
        let map = |cols: usize, cell: f64, body: &str| {
            format!(
                "ncols {cols}\nnrows {cols}\nxllcorner 0\nyllcorner 0\ncellsize {cell}\n\
                 NODATA_value -9999\n{body}"
            )
        };
        let row = |v: &str, n: usize| vec![v; n].join(" ") + "\n";
        std::fs::write(
            dir.join("maps/ok.asc"),
            map(4, 25.0, &row("1", 4).repeat(4)),
        )
        .unwrap();
        std::fs::write(
            dir.join("maps/small.asc"),
            map(4, 20.0, &row("1", 4).repeat(4)),
        )
        .unwrap();
        std::fs::write(
            dir.join("maps/bad.asc"),
            map(
                4,
                25.0,
                &(row("1", 4).repeat(2) + "1 1 oops 1\n" + &row("1", 4)),
            ),
        )
        .unwrap();
        let scn = dir.join("s.toml");
        let with = |name: &str| {
            std::fs::write(&scn, format!("[fire]\nfuel_map = \"maps/{name}\"\n")).unwrap();
            Scenario::from_file(&scn)
        };
        let sc = with("ok.asc").unwrap();
        assert_eq!(sc.fuel_multipliers().unwrap().len(), 100 * 100);
        for (name, needle) in [
            ("bad.asc", "line 9"),
            ("small.asc", "does not cover the terrain"),
            ("none.asc", "cannot read"),
        ] {
            let e = with(name).unwrap_err().to_string();
            assert!(
                e.contains("fire.fuel_map") && e.contains(needle),
                "{name}: {e}"
            );
            assert!(e.contains(name), "{name}: {e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_lattice_refuses_wind_bad_probabilities_and_fractional_fire_steps() {
        let on = |extra: &str| parse(&format!("preset = \"lattice-10\"\n{extra}"));
        on("").unwrap();
        for (toml, key) in [
            ("[fire]\nwind_speed_mps = 2.0", "fire.wind_speed_mps"),
            ("[fire.lattice]\nalpha = 1.5", "fire.lattice.alpha"),
            ("[fire.lattice]\nbeta = -0.1", "fire.lattice.beta"),
            (
                "[fire.lattice]\ndelta_beta = 0.95",
                "fire.lattice.delta_beta",
            ),
            ("[fire]\nstep_s = 6.5", "fire.step_s"),
            (
                "[fire]\nignition_block_cells = 0",
                "fire.ignition_block_cells",
            ),
            ("[fire.lattice]\nalpah = 0.3", "alpah"),
        ] {
            let err = on(toml).unwrap_err().to_string();
            assert!(err.contains(key), "{toml}: {err}");
        }
        // The lattice fits the suppress task only.
        let err = parse("preset = \"paper-track-static\"\n[fire]\nmodel = \"lattice\"\nignitions = [[50.0, 50.0]]")
            .unwrap_err()
            .to_string();
        assert!(err.contains("fire.model"), "{err}");
    }

    #[test]
    fn task_and_fire_model_must_fit() {
        let err =
            parse("preset = \"paper-suppress-single\"\n[fire]\nmodel = \"envelope\"").unwrap_err();
        assert!(err.to_string().contains("fire.model"), "{err}");
    }
}
