//! The whole loop in one process: fire, vehicles and every agent's control law.
//!
//! Each agent's command is computed from exactly the observation the world would broadcast,
//! and goes through the same validation as an ipc command, so this run is the reference the
//! multi-process run must match bit for bit.

use std::path::Path;

use firefleet_agent::command;
use firefleet_common::{Control, Scenario};
use firefleet_world::record::{Recorder, WorldOutcome};
use firefleet_world::sim::World;

/// Runs the scenario to its end (or until `stop()` says so), writing the per-tick logs into
/// `out_dir`; `progress(tick, ticks)` is called once per tick.
pub fn run(
    sc: &Scenario,
    out_dir: &Path,
    mut progress: impl FnMut(u64, u64),
    stop: impl Fn() -> bool,
) -> anyhow::Result<WorldOutcome> {
    let mut world = World::new(sc)?;
    let mut rec = Recorder::create(out_dir)?;
    rec.record(&world, 0)?;
    let mut cmds: Vec<Option<Control>> = vec![None; sc.agents];
    let mut rejected = 0u64;
    let total = sc.ticks();
    while !world.is_done() && !stop() {
        for (id, slot) in cmds.iter_mut().enumerate() {
            let u = command(sc, &world.observation(id));
            *slot = world.validate(u).ok();
            rejected += slot.is_none() as u64;
        }
        world.step(&cmds);
        rec.record(&world, 0)?;
        progress(world.tick(), total);
    }
    rec.snapshot(&world)?;
    rec.finish()?;
    Ok(WorldOutcome::from_world(&world, 0, rejected))
}
