//! Benchmarks of the agent's pure core: one agent's control law per tick, against the swarm
//! size N (pairwise terms) and the number of burning cells (task 2's sum over cells).
//! Run with `cargo bench --bench control`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use firefleet_agent::FlightComputer;
use firefleet_agent::controller::{Observation, law};
use firefleet_common::{CellIndex, FrontEllipse, Scenario, VehicleState};

fn swarm(n: usize) -> Vec<VehicleState> {
    (0..n)
        .map(|i| {
            let (x, y) = ((i % 16) as f64 * 6.0 + 2.0, (i / 16) as f64 * 6.0 + 2.0);
            VehicleState {
                x_m: x,
                y_m: y,
                ..VehicleState::default()
            }
        })
        .collect()
}

fn cells(n: usize) -> Vec<CellIndex> {
    let side = (n as f64).sqrt().ceil().max(1.0) as usize;
    (0..n)
        .map(|i| CellIndex {
            ix: (20 + i % side) as u32,
            iy: (20 + i / side) as u32,
        })
        .collect()
}

fn bench_task(c: &mut Criterion, preset: &str, group_name: &str, cell_counts: &[usize]) {
    let sc = Scenario::preset(preset).expect("preset");
    let front = fixed_front();
    let mut group = c.benchmark_group(group_name);
    for &n in &[1usize, 10, 32, 100, 256] {
        for &nc in cell_counts {
            let vs = swarm(n);
            let alive = vec![true; n];
            let ages = vec![0u32; n];
            let burning = cells(nc);
            let obs = Observation {
                id: 0,
                tick: 0,
                sim_time_s: 0.0,
                vehicles: &vs,
                alive: &alive,
                age_ticks: &ages,
                far_field: None,
                tank: None,
                bases: &[],
                front,
                burning: &burning,
                cell_m: 1.0,
            };
            let mut fc = FlightComputer::new(law("paper").expect("built in"), &sc);
            group.throughput(Throughput::Elements((n + nc) as u64));
            group.bench_function(BenchmarkId::new(format!("agents_{n}"), nc), |b| {
                b.iter(|| fc.command(black_box(&obs)))
            });
        }
    }
    group.finish();
}

/// A fixed 30 x 18 m front ellipse (what the world broadcasts in task 1).
fn fixed_front() -> FrontEllipse {
    FrontEllipse {
        valid: 1,
        xc_m: 50.0,
        yc_m: 50.0,
        e_m: 30.0,
        f_m: 18.0,
        alpha_rad: 0.5,
        ..FrontEllipse::default()
    }
}

fn control_law(c: &mut Criterion) {
    bench_task(c, "paper-track-static", "control_track", &[0]);
    bench_task(
        c,
        "paper-suppress-single",
        "control_suppress",
        &[0, 100, 1000, 10_000],
    );
}

criterion_group!(benches, control_law);
criterion_main!(benches);
