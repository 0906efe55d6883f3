//! What crosses between a run and its hosts (`docs/hosts.md` has the layout).
//!
//! Two planes, on Zenoh keys that carry the run's id and the host's name, so two runs and
//! two hosts never share one:
//! * **control**, JSON, one enum per direction ([`RunToHost`], [`HostToRun`]): the run's
//!   hello, spawns, signals and goodbye; the host's answers and each agent process's fate;
//! * **data**, a compact binary frame per tick each way: the world's broadcast (and the
//!   host's agents' rows of the views) down ([`DownFrame`]); the agents' messages up, with the
//!   stamps that split their round trip into the host's time and the network's
//!   ([`UpFrame`]).
//!
//! Every frame carries a sequence number, so a lost one is counted, and every decoder checks
//! lengths and limits before it allocates: a hostile peer that knows the key still cannot
//! make a reader panic or allocate without bound.

use serde::{Deserialize, Serialize};

use firefleet_common::agent_to_world::AgentToWorld;
use firefleet_common::limits::{ALIVE_MASK_WORDS, MAX_AGENTS, MAX_BROADCAST_CELLS};
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_agent::{HeardVehicle, ViewsHeader, WorldToAgentHeader};
use firefleet_common::{CellIndex, Control, FrontEllipse, VehicleState};
use firefleet_supervisor::plan::AgentProgram;

use crate::agent::AgentConfig;

/// Version of the run ↔ host link; both sides refuse another. 2: the alive mask has
/// `ALIVE_MASK_WORDS` = 16 words (agent protocol 3, 1024 agents).
pub const HOST_PROTOCOL_VERSION: u32 = 2;

/// Where a run says hello (a host's daemon answers on the run's own keys).
pub const HELLO_KEY: &str = "firefleet/hello";
/// The liveliness token each daemon holds while it lives (`…/<daemon's zenoh id>`).
pub const DAEMON_ALIVE_PREFIX: &str = "firefleet/daemon";

/// The keys of one run and one host.
#[derive(Clone, Debug)]
pub struct Keys {
    pub to_host: String,
    pub to_run: String,
    pub down: String,
    pub up: String,
    /// The run's liveliness token: a daemon that sees it go ends the run's agents.
    pub run_alive: String,
    /// The host's token for this run: the run that sees it go has lost the host.
    pub host_alive: String,
}

impl Keys {
    pub fn new(run_id: &str, host: &str) -> Keys {
        let k = |s: &str| format!("firefleet/run/{run_id}/{host}/{s}");
        Keys {
            to_host: k("to-host"),
            to_run: k("to-run"),
            down: k("down"),
            up: k("up"),
            run_alive: format!("firefleet/run/{run_id}/alive"),
            host_alive: k("alive"),
        }
    }
}

/// Run → host.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "msg", rename_all = "kebab-case")]
pub enum RunToHost {
    /// Serve this run: fly `agents` of a swarm of `swarm` for it.
    Hello {
        version: u32,
        run_id: String,
        host: String,
        swarm: usize,
        agents: Vec<usize>,
        /// The radio is not perfect: the views cross too.
        views: bool,
    },
    /// Start agent `config.agent_id` as `config.incarnation`, flown by `program`. The daemon
    /// fills in its own namespace and pid (`ipc`, `supervisor_pid`).
    Spawn {
        program: AgentProgram,
        config: Box<AgentConfig>,
    },
    /// Send `sig` to agent `id`'s process `incarnation`; answered by [`HostToRun::Signalled`]
    /// with the same `seq` (a SIGSTOP once the process is seen stopped).
    Signal {
        id: usize,
        incarnation: u32,
        sig: i32,
        seq: u64,
    },
    /// The run is over: end every agent, forget the run.
    Bye,
}

/// Host → run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "msg", rename_all = "kebab-case")]
pub enum HostToRun {
    /// The daemon serves the run.
    Welcome {
        version: u32,
        daemon_pid: u32,
    },
    /// It does not (serving another run, another version, an impossible request).
    Refused {
        why: String,
    },
    Spawned {
        id: usize,
        incarnation: u32,
        pid: u32,
    },
    SpawnFailed {
        id: usize,
        incarnation: u32,
        error: String,
    },
    /// Agent `id`'s process `incarnation` was reaped on the host.
    Exited {
        id: usize,
        incarnation: u32,
        exit: ExitKind,
    },
    Signalled {
        seq: u64,
        ok: bool,
    },
    /// What the host saw of the down frames (sent with its goodbye, and when asked).
    Stats {
        frames_down: u64,
        lost_down: u64,
    },
}

/// Largest control message read.
pub const MAX_CONTROL_BYTES: usize = 4 << 20;

/// A control message as bytes.
pub fn encode_control<T: Serialize>(m: &T) -> Vec<u8> {
    serde_json::to_vec(m).expect("a control message serialises")
}

/// A control message from bytes, bounded.
pub fn decode_control<T: for<'de> Deserialize<'de>>(b: &[u8]) -> Result<T, String> {
    if b.len() > MAX_CONTROL_BYTES {
        return Err(format!("a control message of {} bytes", b.len()));
    }
    serde_json::from_slice(b).map_err(|e| e.to_string())
}

const DOWN_MAGIC: u32 = u32::from_le_bytes(*b"FFDN");
const UP_MAGIC: u32 = u32::from_le_bytes(*b"FFUP");

/// A little-endian writer.
struct W(Vec<u8>);

impl W {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn vehicle(&mut self, v: &VehicleState) {
        for x in [
            v.x_m,
            v.y_m,
            v.vx_mps,
            v.vy_mps,
            v.heading_rad,
            v.speed_mps,
            v.omega_radps,
        ] {
            self.f64(x);
        }
    }
}

/// A little-endian reader that fails, never panics, on a short input.
struct R<'a>(&'a [u8]);

impl R<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        if self.0.len() < n {
            return Err(format!(
                "a frame cut short ({} bytes missing)",
                n - self.0.len()
            ));
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Ok(a)
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn count(&mut self, max: usize, what: &str) -> Result<usize, String> {
        let n = self.u32()? as usize;
        if n > max {
            return Err(format!("{n} {what}, at most {max}"));
        }
        Ok(n)
    }
    fn vehicle(&mut self) -> Result<VehicleState, String> {
        Ok(VehicleState {
            x_m: self.f64()?,
            y_m: self.f64()?,
            vx_mps: self.f64()?,
            vy_mps: self.f64()?,
            heading_rad: self.f64()?,
            speed_mps: self.f64()?,
            omega_radps: self.f64()?,
        })
    }
}

/// What one agent heard of the others (an imperfect radio): its id and its row.
pub type ViewRow = (u32, Vec<HeardVehicle>);

/// The views of one tick as a host needs them: the views' header and its agents' rows.
pub type HostViews = (ViewsHeader, Vec<ViewRow>);

/// One tick of the world, as a host needs it.
#[derive(Clone, Debug)]
pub struct DownFrame {
    pub seq: u64,
    /// When the run's relay sent it (the run host's CLOCK_MONOTONIC): echoed back with the
    /// answers, so the run can time the round trip on its own clock.
    pub relay_out_ns: u64,
    /// The broadcast: its header (of which the first `agents` vehicles and tanks are sent)
    /// and its cells.
    pub header: WorldToAgentHeader,
    pub cells: Vec<CellIndex>,
    /// With an imperfect radio: the views' header and the rows of the host's agents.
    pub views: Option<HostViews>,
}

impl DownFrame {
    pub fn encode(&self) -> Vec<u8> {
        let h = &self.header;
        let n = (h.agents as usize).min(MAX_AGENTS);
        let mut w = W(Vec::with_capacity(256 + n * 60 + self.cells.len() * 8));
        w.u32(DOWN_MAGIC);
        w.u32(HOST_PROTOCOL_VERSION);
        w.u64(self.seq);
        w.u64(self.relay_out_ns);
        w.u32(h.protocol_version);
        w.u32(n as u32);
        w.u64(h.tick);
        w.f64(h.sim_time_s);
        w.u64(h.published_ns);
        w.u32(h.done);
        w.u32(h.epoch);
        for a in h.alive {
            w.u64(a);
        }
        let f = &h.front;
        for x in [f.xc_m, f.yc_m, f.e_m, f.f_m, f.alpha_rad] {
            w.f64(x);
        }
        w.u32(f.valid);
        w.u64(h.cells_truncated);
        w.u32(h.tank_capacity_cells);
        for v in &h.vehicles[..n] {
            w.vehicle(v);
        }
        for t in &h.tank_left_cells[..n] {
            w.u32(*t);
        }
        w.u32(self.cells.len() as u32);
        for c in &self.cells {
            w.u32(c.ix);
            w.u32(c.iy);
        }
        match &self.views {
            None => w.u32(0),
            Some((vh, rows)) => {
                w.u32(1);
                w.u64(vh.tick);
                w.u32(vh.epoch);
                w.u32(vh.agents);
                w.u32(rows.len() as u32);
                for (id, row) in rows {
                    w.u32(*id);
                    w.u32(row.len() as u32);
                    for hv in row {
                        w.vehicle(&hv.state);
                        w.u64(hv.heard_tick);
                    }
                }
            }
        }
        w.0
    }

    pub fn decode(b: &[u8]) -> Result<DownFrame, String> {
        let mut r = R(b);
        if r.u32()? != DOWN_MAGIC {
            return Err("not a down frame".into());
        }
        let v = r.u32()?;
        if v != HOST_PROTOCOL_VERSION {
            return Err(format!(
                "host link version {v}, this end speaks {HOST_PROTOCOL_VERSION}"
            ));
        }
        let seq = r.u64()?;
        let relay_out_ns = r.u64()?;
        let mut h = WorldToAgentHeader {
            protocol_version: r.u32()?,
            ..WorldToAgentHeader::default()
        };
        let n = r.count(MAX_AGENTS, "vehicles")?;
        h.agents = n as u32;
        h.tick = r.u64()?;
        h.sim_time_s = r.f64()?;
        h.published_ns = r.u64()?;
        h.done = r.u32()?;
        h.epoch = r.u32()?;
        for a in h.alive.iter_mut().take(ALIVE_MASK_WORDS) {
            *a = r.u64()?;
        }
        h.front = FrontEllipse {
            xc_m: r.f64()?,
            yc_m: r.f64()?,
            e_m: r.f64()?,
            f_m: r.f64()?,
            alpha_rad: r.f64()?,
            valid: r.u32()?,
            _pad: 0,
        };
        h.cells_truncated = r.u64()?;
        h.tank_capacity_cells = r.u32()?;
        for v in h.vehicles.iter_mut().take(n) {
            *v = r.vehicle()?;
        }
        for t in h.tank_left_cells.iter_mut().take(n) {
            *t = r.u32()?;
        }
        let nc = r.count(MAX_BROADCAST_CELLS, "cells")?;
        // Bounded by what is there, before anything is allocated for it.
        if r.0.len() < nc * 8 {
            return Err("a frame cut short in its cells".into());
        }
        let mut cells = Vec::with_capacity(nc);
        for _ in 0..nc {
            cells.push(CellIndex {
                ix: r.u32()?,
                iy: r.u32()?,
            });
        }
        let views = match r.u32()? {
            0 => None,
            _ => {
                let vh = ViewsHeader {
                    tick: r.u64()?,
                    epoch: r.u32()?,
                    agents: r.u32()?,
                };
                let rows_n = r.count(MAX_AGENTS, "rows")?;
                let mut rows = Vec::with_capacity(rows_n);
                for _ in 0..rows_n {
                    let id = r.u32()?;
                    let len = r.count(MAX_AGENTS, "entries in a row")?;
                    if r.0.len() < len * 64 {
                        return Err("a frame cut short in its views".into());
                    }
                    let mut row = Vec::with_capacity(len);
                    for _ in 0..len {
                        row.push(HeardVehicle {
                            state: r.vehicle()?,
                            heard_tick: r.u64()?,
                        });
                    }
                    rows.push((id, row));
                }
                Some((vh, rows))
            }
        };
        Ok(DownFrame {
            seq,
            relay_out_ns,
            header: h,
            cells,
            views,
        })
    }
}

/// One agent message on its way up, with the stamps that split its round trip.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpMessage {
    /// As the agent sent it (its stamps in the host's clock).
    pub msg: AgentToWorld,
    /// The down frame it answers: its relay stamp (run clock; 0 for a hello) …
    pub relay_out_ns: u64,
    /// … and when the daemon delivered it to the agents (host clock).
    pub host_in_ns: u64,
    /// When the daemon sent it on (host clock).
    pub host_out_ns: u64,
}

/// The messages the host's agents sent since the last frame.
#[derive(Clone, Debug, PartialEq)]
pub struct UpFrame {
    pub seq: u64,
    pub messages: Vec<UpMessage>,
}

/// Most messages one up frame carries (a flooding agent is cut here, as by the world's
/// bounded drain).
pub const MAX_UP_MESSAGES: usize = 4 * MAX_AGENTS + 64;

impl UpFrame {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = W(Vec::with_capacity(24 + self.messages.len() * 88));
        w.u32(UP_MAGIC);
        w.u32(HOST_PROTOCOL_VERSION);
        w.u64(self.seq);
        w.u32(self.messages.len() as u32);
        for m in &self.messages {
            let a = &m.msg;
            w.u32(a.agent_id);
            w.u32(a.incarnation);
            w.u32(a.protocol_version);
            w.u32(a.kind);
            w.u64(a.token);
            w.u64(a.tick);
            w.f64(a.control.ux_mps2);
            w.f64(a.control.uy_mps2);
            w.u64(a.received_ns);
            w.u64(a.sent_ns);
            w.u64(m.relay_out_ns);
            w.u64(m.host_in_ns);
            w.u64(m.host_out_ns);
        }
        w.0
    }

    pub fn decode(b: &[u8]) -> Result<UpFrame, String> {
        let mut r = R(b);
        if r.u32()? != UP_MAGIC {
            return Err("not an up frame".into());
        }
        let v = r.u32()?;
        if v != HOST_PROTOCOL_VERSION {
            return Err(format!(
                "host link version {v}, this end speaks {HOST_PROTOCOL_VERSION}"
            ));
        }
        let seq = r.u64()?;
        let n = r.count(MAX_UP_MESSAGES, "messages")?;
        if r.0.len() < n * 88 {
            return Err("a frame cut short in its messages".into());
        }
        let mut messages = Vec::with_capacity(n);
        for _ in 0..n {
            let msg = AgentToWorld {
                agent_id: r.u32()?,
                incarnation: r.u32()?,
                protocol_version: r.u32()?,
                kind: r.u32()?,
                token: r.u64()?,
                tick: r.u64()?,
                control: Control {
                    ux_mps2: r.f64()?,
                    uy_mps2: r.f64()?,
                },
                received_ns: r.u64()?,
                sent_ns: r.u64()?,
            };
            messages.push(UpMessage {
                msg,
                relay_out_ns: r.u64()?,
                host_in_ns: r.u64()?,
                host_out_ns: r.u64()?,
            });
        }
        Ok(UpFrame { seq, messages })
    }
}

/// The relayed form of an up message, in the run host's clock (`RelayToWorld`'s stamps): the
/// host's share of the round trip kept where the agent's own stamps put it, the network's
/// share (`network_ns`) taken out. `relay_in_ns` is when the run's relay received it.
pub fn on_run_clock(m: &UpMessage, relay_in_ns: u64) -> (AgentToWorld, u64) {
    let mut msg = m.msg;
    if m.relay_out_ns == 0 || msg.received_ns == 0 {
        // A hello, or a message that answers nothing the relay timed: no round trip.
        msg.received_ns = relay_in_ns;
        msg.sent_ns = relay_in_ns;
        return (msg, 0);
    }
    let to_agent = m.msg.received_ns.saturating_sub(m.host_in_ns);
    let compute = m.msg.sent_ns.saturating_sub(m.msg.received_ns);
    let on_host = m.host_out_ns.saturating_sub(m.host_in_ns);
    let network = relay_in_ns
        .saturating_sub(m.relay_out_ns)
        .saturating_sub(on_host);
    msg.received_ns = m.relay_out_ns + to_agent;
    msg.sent_ns = msg.received_ns + compute;
    (msg, network)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> DownFrame {
        let mut h = WorldToAgentHeader {
            agents: 3,
            tick: 42,
            sim_time_s: 4.2,
            published_ns: 123,
            epoch: 1,
            tank_capacity_cells: 9,
            ..WorldToAgentHeader::default()
        };
        h.set_alive(0, true);
        h.set_alive(2, true);
        h.vehicles[1].x_m = 7.5;
        h.vehicles[2].omega_radps = -0.25;
        h.tank_left_cells[2] = 4;
        h.front.valid = 1;
        h.front.e_m = 30.0;
        DownFrame {
            seq: 5,
            relay_out_ns: 999,
            header: h,
            cells: vec![CellIndex { ix: 1, iy: 2 }, CellIndex { ix: 3, iy: 4 }],
            views: Some((
                ViewsHeader {
                    tick: 42,
                    epoch: 1,
                    agents: 3,
                },
                vec![(
                    2,
                    vec![
                        HeardVehicle {
                            heard_tick: 40,
                            ..HeardVehicle::default()
                        };
                        3
                    ],
                )],
            )),
        }
    }

    #[test]
    fn a_down_frame_carries_every_field_an_agent_reads() {
        let f = frame();
        let back = DownFrame::decode(&f.encode()).unwrap();
        let (a, b) = (&f.header, &back.header);
        assert_eq!(
            (a.agents, a.tick, a.sim_time_s, a.epoch, a.alive, a.front),
            (b.agents, b.tick, b.sim_time_s, b.epoch, b.alive, b.front)
        );
        assert_eq!(a.vehicles[..3], b.vehicles[..3]);
        assert_eq!(a.tank_left_cells[..3], b.tank_left_cells[..3]);
        assert_eq!(a.tank_capacity_cells, b.tank_capacity_cells);
        assert_eq!((back.seq, back.relay_out_ns), (5, 999));
        assert_eq!(back.cells, f.cells);
        assert_eq!(back.views, f.views);
    }

    #[test]
    fn a_cut_or_forged_frame_is_an_error_never_a_panic() {
        let b = frame().encode();
        for n in 0..b.len() {
            assert!(DownFrame::decode(&b[..n]).is_err(), "cut at {n}");
        }
        let mut huge = b.clone();
        // The cell count (after the fixed part and three vehicles and tanks).
        let at = 4 * 2
            + 8 * 2
            + 4 * 2
            + 8 * 3
            + 4 * 2
            + 8 * ALIVE_MASK_WORDS
            + 8 * 5
            + 4
            + 8
            + 4
            + 3 * 56
            + 3 * 4;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(DownFrame::decode(&huge).unwrap_err().contains("cells"));
        assert!(UpFrame::decode(&b).is_err(), "a down frame is no up frame");
    }

    #[test]
    fn the_network_is_taken_out_of_the_round_trip_on_the_run_clock() {
        let m = UpMessage {
            msg: AgentToWorld {
                kind: 2,
                received_ns: 5_000 + 30,
                sent_ns: 5_000 + 30 + 200,
                ..AgentToWorld::default()
            },
            relay_out_ns: 1_000_000,
            host_in_ns: 5_000,
            host_out_ns: 5_000 + 30 + 200 + 20,
        };
        let up = UpFrame {
            seq: 1,
            messages: vec![m],
        };
        assert_eq!(UpFrame::decode(&up.encode()).unwrap(), up);
        // Sent at 1 000 000, back at 1 001 250: 250 ns on the host, 1 000 on the wire.
        let (msg, network) = on_run_clock(&m, 1_001_250);
        assert_eq!(network, 1_000);
        assert_eq!(msg.received_ns, 1_000_000 + 30);
        assert_eq!(
            msg.sent_ns - msg.received_ns,
            200,
            "the compute is the agent's own"
        );
    }
}
