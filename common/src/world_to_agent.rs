//! World → agents: the one broadcast of each tick (`docs/protocol.md` gives the byte layout).
//!
//! A publish-subscribe service whose payload is the slice of burning cells (the large part:
//! zero-copy is exactly for it) and whose user header carries everything else: tick, time,
//! every vehicle's state, the alive mask, the fitted front and every vehicle's tank.

use crate::limits::{ALIVE_MASK_WORDS, MAX_AGENTS};
use crate::state::{CellIndex, FrontEllipse, VehicleState};

/// Payload element of the broadcast slice.
pub type BroadcastCell = CellIndex;

/// The broadcast's fixed part (its iceoryx2 type name is versioned with its layout: v2 since
/// protocol 2 added the tanks, v3 since protocol 3 made room for 1024 agents).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct WorldToAgentHeader {
    /// [`crate::PROTOCOL_VERSION`] of the world that published it.
    pub protocol_version: u32,
    /// Number of vehicles in `vehicles` (the scenario's agents).
    pub agents: u32,
    /// The tick agents answer: their command must carry this number.
    pub tick: u64,
    pub sim_time_s: f64,
    /// CLOCK_MONOTONIC at publish, for the latency of the world → agent link.
    pub published_ns: u64,
    /// 1: the run is over, agents exit cleanly.
    pub done: u32,
    /// The world's incarnation: 0, then one more each time a world is restored from a
    /// checkpoint (it broadcasts ticks again that agents saw before; a tick is new when
    /// (epoch, tick) is).
    pub epoch: u32,
    /// Bit i set: agent i's vehicle is flown by its agent; clear: by the failsafe.
    pub alive: [u64; ALIVE_MASK_WORDS],
    /// Track task: the fitted front (`valid` = 0 when unknown).
    pub front: FrontEllipse,
    /// Burning cells that did not fit into the slice (counted, never written past it).
    pub cells_truncated: u64,
    pub vehicles: [VehicleState; MAX_AGENTS],
    /// Cells a full tank puts out (`vehicle.tank_cells`); 0 = unlimited (the paper).
    pub tank_capacity_cells: u32,
    pub _pad: u32,
    /// Per vehicle: cells left in its tank (0 with unlimited tanks); index = agent id.
    pub tank_left_cells: [u32; MAX_AGENTS],
}
crate::zero_copy_send!(
    WorldToAgentHeader,
    "firefleet.WorldToAgentHeader.v3",
    [
        protocol_version,
        agents,
        tick,
        sim_time_s,
        published_ns,
        done,
        epoch,
        alive,
        front,
        cells_truncated,
        vehicles,
        tank_capacity_cells,
        _pad,
        tank_left_cells
    ]
);
const _: () = assert!(
    size_of::<WorldToAgentHeader>()
        == 8 * 5 + 8 * ALIVE_MASK_WORDS + 48 + 8 + 56 * MAX_AGENTS + 8 + 4 * MAX_AGENTS
);

impl Default for WorldToAgentHeader {
    fn default() -> Self {
        Self {
            protocol_version: crate::PROTOCOL_VERSION,
            agents: 0,
            tick: 0,
            sim_time_s: 0.0,
            published_ns: 0,
            done: 0,
            epoch: 0,
            alive: [0; ALIVE_MASK_WORDS],
            front: FrontEllipse::default(),
            cells_truncated: 0,
            vehicles: [VehicleState::default(); MAX_AGENTS],
            tank_capacity_cells: 0,
            _pad: 0,
            tank_left_cells: [0; MAX_AGENTS],
        }
    }
}

impl WorldToAgentHeader {
    /// Agent `id`'s tank: (cells left, capacity), `None` with unlimited tanks.
    pub fn tank(&self, id: usize) -> Option<(u32, u32)> {
        (self.tank_capacity_cells > 0).then(|| (self.tank_left_cells[id], self.tank_capacity_cells))
    }
    pub fn is_alive(&self, id: usize) -> bool {
        self.alive[id / 64] >> (id % 64) & 1 == 1
    }
    pub fn set_alive(&mut self, id: usize, alive: bool) {
        let bit = 1u64 << (id % 64);
        if alive {
            self.alive[id / 64] |= bit;
        } else {
            self.alive[id / 64] &= !bit;
        }
    }
}

/// What one UAV heard of another: the state last heard and the tick it was sent at. One
/// element of the views slice (`docs/protocol.md` §3): receiver i's row is elements
/// `i·N .. (i+1)·N`; its own entry is its own state (on-board sensing, never stale).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeardVehicle {
    pub state: VehicleState,
    /// The tick whose state this is; age = the broadcast's tick − this.
    pub heard_tick: u64,
}
crate::zero_copy_send!(
    HeardVehicle,
    "firefleet.HeardVehicle.v1",
    [state, heard_tick]
);
const _: () = assert!(size_of::<HeardVehicle>() == 64);

/// User header of the views slice: which broadcast the views belong to.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ViewsHeader {
    pub tick: u64,
    pub epoch: u32,
    /// N: the slice holds N × N entries.
    pub agents: u32,
}
crate::zero_copy_send!(
    ViewsHeader,
    "firefleet.ViewsHeader.v1",
    [tick, epoch, agents]
);
const _: () = assert!(size_of::<ViewsHeader>() == 16);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alive_mask_round_trips_every_bit() {
        let mut h = WorldToAgentHeader::default();
        for id in (0..MAX_AGENTS).step_by(7) {
            h.set_alive(id, true);
        }
        for id in 0..MAX_AGENTS {
            assert_eq!(h.is_alive(id), id % 7 == 0, "{id}");
        }
        h.set_alive(63, true);
        h.set_alive(63, false);
        assert!(!h.is_alive(63));
    }

    #[test]
    fn the_documented_offsets_hold() {
        // docs/protocol.md lists these; a foreign agent reads the header by them.
        let h = WorldToAgentHeader::default();
        let base = &h as *const _ as usize;
        let off = |p: *const u8| p as usize - base;
        assert_eq!(off(&h.tick as *const _ as *const u8), 8);
        assert_eq!(off(&h.sim_time_s as *const _ as *const u8), 16);
        assert_eq!(off(&h.published_ns as *const _ as *const u8), 24);
        assert_eq!(off(&h.done as *const _ as *const u8), 32);
        assert_eq!(off(&h.alive as *const _ as *const u8), 40);
        assert_eq!(off(&h.front as *const _ as *const u8), 168);
        assert_eq!(off(&h.cells_truncated as *const _ as *const u8), 216);
        assert_eq!(off(&h.vehicles as *const _ as *const u8), 224);
        assert_eq!(off(&h.tank_capacity_cells as *const _ as *const u8), 57568);
        assert_eq!(off(&h.tank_left_cells as *const _ as *const u8), 57576);
        assert_eq!(size_of::<WorldToAgentHeader>(), 57576 + 4 * MAX_AGENTS);
        assert_eq!(size_of::<WorldToAgentHeader>(), 61672);
        assert_eq!(align_of::<WorldToAgentHeader>(), 8);
    }
}
