//! Where a tick's wall time goes, by stage (`docs/latency.md` §6).
//!
//! The world's step and the driver mark the end of each stage through [`Laps`]; the pure
//! core never reads a clock itself: the driver hands it a [`StageClock`] (the one clock,
//! `Instant`), and every other caller the no-op `()`. The marks cost a clock read each, a
//! dozen per tick, so every run measures itself and `summary.json` says where its ticks
//! went (`tick_cost_us`).

use std::time::Instant;

use firefleet_common::rundir::{StageCost, TickCost};

/// The stages of one tick, in the order they run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The driver's own work before the exchange: progress, the fault timeline's steps,
    /// process actions, checkpoints (pacing's sleep is not counted).
    Driver,
    /// What each UAV hears (the radio model), the held slots' hellos, the alive mask.
    Radio,
    /// The broadcast and the agents' commands: over ipc the wait for the slowest agent, in
    /// process the agents' observations and laws, in the learning environment Python's turn.
    Exchange,
    /// Every vehicle under its command or the failsafe (`World::step` stage 1).
    Integrate,
    /// Suppression and refills at bases.
    Suppress,
    /// The fire's spread, the fitted front, the far-field index's reset.
    Fire,
    /// The trajectory hash chain.
    Hash,
    /// ∂U/∂t: the task potential with the positions held and the fire moved.
    Potential,
    /// Ψ = U + V + ½|p|² over the swarm.
    Psi,
    /// The front distance and gap ratio of every UAV (track task).
    Front,
    /// The smallest separation, near misses, the tick's row.
    Separation,
    /// `ticks.csv`, `trajectories.csv`, snapshots.
    Record,
}

impl Stage {
    pub const ALL: [Stage; 12] = [
        Stage::Driver,
        Stage::Radio,
        Stage::Exchange,
        Stage::Integrate,
        Stage::Suppress,
        Stage::Fire,
        Stage::Hash,
        Stage::Potential,
        Stage::Psi,
        Stage::Front,
        Stage::Separation,
        Stage::Record,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Driver => "driver",
            Stage::Radio => "radio",
            Stage::Exchange => "exchange",
            Stage::Integrate => "integrate",
            Stage::Suppress => "suppress",
            Stage::Fire => "fire",
            Stage::Hash => "hash",
            Stage::Potential => "potential",
            Stage::Psi => "psi",
            Stage::Front => "front",
            Stage::Separation => "separation",
            Stage::Record => "record",
        }
    }
}

/// Marks the end of a stage.
pub trait Laps {
    fn lap(&mut self, stage: Stage);
}

/// No clock: the world stepped by a test, a bench of the core alone, a pre-burn.
impl Laps for () {
    fn lap(&mut self, _stage: Stage) {}
}

/// The driver's clock: the wall time since the previous mark goes to the stage marked.
#[derive(Clone, Copy, Debug)]
pub struct StageClock {
    last: Instant,
    ns: [u64; Stage::ALL.len()],
    ticks: u64,
}

impl Default for StageClock {
    fn default() -> Self {
        StageClock {
            last: Instant::now(),
            ns: [0; Stage::ALL.len()],
            ticks: 0,
        }
    }
}

impl Laps for StageClock {
    fn lap(&mut self, stage: Stage) {
        let now = Instant::now();
        self.ns[stage as usize] += now.duration_since(self.last).as_nanos() as u64;
        self.last = now;
    }
}

impl StageClock {
    /// Starts timing from now (after a pause that belongs to no stage: pacing's sleep).
    pub fn restart(&mut self) {
        self.last = Instant::now();
    }

    /// One more tick done.
    pub fn tick_done(&mut self) {
        self.ticks += 1;
    }

    /// Mean wall time per tick of each stage, and its share of the sum.
    pub fn cost(&self) -> TickCost {
        let total_ns: u64 = self.ns.iter().sum();
        let per_tick_us = |ns: u64| {
            if self.ticks == 0 {
                0.0
            } else {
                round3(ns as f64 / self.ticks as f64 / 1e3)
            }
        };
        TickCost {
            ticks: self.ticks,
            total_us: per_tick_us(total_ns),
            stages: Stage::ALL
                .iter()
                .map(|&s| StageCost {
                    stage: s.name().to_string(),
                    mean_us: per_tick_us(self.ns[s as usize]),
                    share: if total_ns == 0 {
                        0.0
                    } else {
                        round3(self.ns[s as usize] as f64 / total_ns as f64)
                    },
                })
                .collect(),
        }
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stage_gets_the_time_since_the_previous_mark_and_shares_sum_to_one() {
        let mut c = StageClock::default();
        for _ in 0..3 {
            c.restart();
            std::thread::sleep(std::time::Duration::from_millis(2));
            c.lap(Stage::Exchange);
            c.lap(Stage::Hash);
            c.tick_done();
        }
        let cost = c.cost();
        assert_eq!(cost.ticks, 3);
        assert_eq!(cost.stages.len(), Stage::ALL.len());
        let ex = cost.stages.iter().find(|s| s.stage == "exchange").unwrap();
        assert!(ex.mean_us >= 2000.0, "{cost:?}");
        assert!(ex.share > 0.9, "{cost:?}");
        let sum: f64 = cost.stages.iter().map(|s| s.share).sum();
        assert!((sum - 1.0).abs() < 0.01, "{cost:?}");
        // Nothing marked, nothing counted.
        assert_eq!(
            cost.stages
                .iter()
                .find(|s| s.stage == "fire")
                .unwrap()
                .mean_us,
            0.0
        );
    }
}
