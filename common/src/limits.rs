//! Limits on everything: the IPC services are sized for these, and scenarios are checked
//! against them before any process starts.

/// Largest swarm the broadcast is laid out for (and the iceoryx2 services sized to). Above
/// it a run is refused up front: the services cannot be resized once created. 1024 since
/// protocol 3 (a thousand agent processes, `docs/latency.md` §6); the header is then 61 KB,
/// of which a run writes only its N vehicles.
pub const MAX_AGENTS: usize = 1024;

/// Words in the alive bit mask (one bit per agent).
pub const ALIVE_MASK_WORDS: usize = MAX_AGENTS.div_ceil(64);

/// Largest terrain side in cells; 4096² cells is 16 M cells, a few hundred MB of state at most.
pub const MAX_GRID_SIDE_CELLS: usize = 4096;

/// Largest number of ignition points in a scenario.
pub const MAX_IGNITIONS: usize = 64;

/// Largest number of ticks a run may take (duration_s / dt_s): about 11.5 sim-days at 0.1 s.
pub const MAX_TICKS: u64 = 10_000_000;

/// Largest number of burning cells one broadcast carries; a larger fire is truncated and the
/// truncation counted, never written past the shared-memory segment.
pub const MAX_BROADCAST_CELLS: usize = 4 * 1024 * 1024;

/// Largest number of refill bases (`[[bases]]`).
pub const MAX_BASES: usize = 64;

/// Largest tank (`vehicle.tank_cells`); it travels as a u32 in the broadcast.
pub const MAX_TANK_CELLS: u64 = 1_000_000_000;

/// Most hosts (`[[hosts]]`, `run --host`) one run places agents on.
pub const MAX_HOSTS: usize = 16;

/// The process ids the supervisor gives processes on other hosts start here (above any
/// Linux pid, `pid_max` ≤ 2²²): the world knows by it that it cannot read that process's
/// state in its `/proc`.
pub const REMOTE_PID_BASE: u32 = 1 << 30;

/// Largest number of entries in `[[fire.wind_schedule]]`.
pub const MAX_WIND_CHANGES: usize = 1024;
