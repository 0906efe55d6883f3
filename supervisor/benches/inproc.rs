//! The whole in-process run of each suppress preset (fire, vehicles, ten agents' control,
//! the per-tick logs), seed 1: the "well under a second" figure, measured as a
//! benchmark rather than asserted in a test. `cargo bench --bench inproc`.

use criterion::{Criterion, criterion_group, criterion_main};

use firefleet_common::Scenario;
use firefleet_supervisor::inproc;
use firefleet_supervisor::plan::SwarmPlan;

fn whole_run(c: &mut Criterion) {
    let mut group = c.benchmark_group("inproc_run_seed1");
    group.sample_size(10);
    for preset in [
        "paper-suppress-single",
        "paper-suppress-double",
        "paper-track-static",
    ] {
        let sc = Scenario::preset(preset).expect("preset");
        let plan = SwarmPlan::new(sc, "firefleet".into(), "paper");
        let dir =
            std::env::temp_dir().join(format!("firefleet-bench-{}-{preset}", std::process::id()));
        group.bench_function(preset, |b| {
            b.iter(|| {
                // Every run writes its files afresh (a run never overwrites another).
                let _ = std::fs::remove_dir_all(&dir);
                std::fs::create_dir_all(&dir).expect("bench dir");
                inproc::run(&plan, &dir, &mut |_| {}, &|| false).expect("run")
            });
        });
        let _ = std::fs::remove_dir_all(&dir);
    }
    group.finish();
}

criterion_group!(benches, whole_run);
criterion_main!(benches);
