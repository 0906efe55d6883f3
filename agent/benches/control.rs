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

/// Burning fronts like a big fire's: rings of 6 cells depth around five centres, `n` cells in
/// all (about).
fn fronts(n: usize) -> Vec<CellIndex> {
    let centres = [
        [300.0, 700.0],
        [600.0, 250.0],
        [800.0, 800.0],
        [250.0, 300.0],
        [700.0, 550.0],
    ];
    // Perimeter per fire so that 5 rings of depth 6 hold n cells.
    let r0 = (n as f64 / 5.0 / 6.0 / std::f64::consts::TAU).max(5.0);
    let mut out = Vec::new();
    for c in centres {
        let lo = (c[0] - r0 - 8.0).max(0.0) as u32;
        let hi = (c[0] + r0 + 8.0) as u32;
        let (ylo, yhi) = ((c[1] - r0 - 8.0).max(0.0) as u32, (c[1] + r0 + 8.0) as u32);
        for iy in ylo..yhi {
            for ix in lo..hi {
                let r = (ix as f64 + 0.5 - c[0]).hypot(iy as f64 + 0.5 - c[1]);
                if r >= r0 && r < r0 + 6.0 {
                    out.push(CellIndex { ix, iy });
                }
            }
        }
    }
    out
}

/// The suppress law over large fires, summed exactly (every cell: before the aggregation) and
/// with the far field (the tree shared, as in-process; its build measured on its own): the
/// exact sum grows with the cells, the grouped one far slower.
fn far_field(c: &mut Criterion) {
    use firefleet_common::farfield::CellTree;
    let sc = Scenario::preset("paper-suppress-single").expect("preset");
    let mut group = c.benchmark_group("control_suppress_far_field");
    let vs = swarm(30);
    let alive = vec![true; 30];
    let ages = vec![0u32; 30];
    for nc in [3_000usize, 10_000, 30_000, 100_000] {
        let burning = fronts(nc);
        let tree = CellTree::build(&burning, 1.0);
        group.throughput(Throughput::Elements(burning.len() as u64));
        for (label, far) in [("exact", None), ("far-field", Some(&tree))] {
            let obs = Observation {
                id: 0,
                tick: 0,
                sim_time_s: 0.0,
                vehicles: &vs,
                alive: &alive,
                age_ticks: &ages,
                far_field: far,
                tank: None,
                bases: &[],
                front: FrontEllipse::default(),
                burning: &burning,
                cell_m: 1.0,
            };
            let mut fc = FlightComputer::new(law("paper").expect("built in"), &sc);
            group.bench_function(BenchmarkId::new(label, burning.len()), |b| {
                b.iter(|| fc.command(black_box(&obs)))
            });
        }
        group.bench_function(BenchmarkId::new("tree-build", burning.len()), |b| {
            b.iter(|| CellTree::build(black_box(&burning), 1.0))
        });
    }
    group.finish();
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

criterion_group!(benches, control_law, far_field);
criterion_main!(benches);
