//! Benchmarks of the world's pure cores: the grid fire's step, the ellipse fit, and a whole
//! world tick. Run with `cargo bench --bench cores` (criterion; HTML-free, results in
//! `target/criterion/`).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

use firefleet_common::Scenario;
use firefleet_world::fire::grid::FireGrid;
use firefleet_world::fire::spread::SpreadRates;
use firefleet_world::fit::fit_ellipse;
use firefleet_world::sim::World;

/// A grid fire that burned for `burn_s` seconds from the centre of a `side`×`side` grid.
fn grid(side: usize, burn_s: f64) -> FireGrid {
    let sc = Scenario::preset("paper-suppress-single").expect("preset");
    let rates = SpreadRates::from_fire(&sc.fire);
    let mut g = FireGrid::new(side, side, 1.0, rates, sc.fire.residence_s, 5);
    let c = side as f64 / 2.0;
    g.ignite_at(c, c, 0.0);
    g.advance_to(burn_s);
    g
}

fn fire_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("fire_grid_step_1s");
    group.sample_size(20);
    for (side, burn_s) in [(100, 60.0), (100, 180.0), (400, 300.0)] {
        let id = format!(
            "{side}x{side}_after_{burn_s}s_{}_burning",
            grid(side, burn_s).burning_count()
        );
        group.bench_function(BenchmarkId::from_parameter(id), |b| {
            b.iter_batched(
                || grid(side, burn_s),
                |mut g| {
                    g.advance_to(burn_s + 1.0);
                    black_box(g.burning_count())
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

fn ellipse_fit(c: &mut Criterion) {
    let mut group = c.benchmark_group("ellipse_fit");
    for n in [16usize, 256, 4096] {
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                let (s, co) = t.sin_cos();
                // A rotated 30 x 18 m ellipse with a little deterministic wobble.
                let (u, v) = (30.0 * co, 18.0 * s * (1.0 + 0.01 * (7.0 * t).sin()));
                [50.0 + 0.866 * u - 0.5 * v, 40.0 + 0.5 * u + 0.866 * v]
            })
            .collect();
        group.bench_with_input(BenchmarkId::from_parameter(n), &pts, |b, pts| {
            b.iter(|| fit_ellipse(black_box(pts)))
        });
    }
    group.finish();
}

fn world_tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("world_step_10_ticks");
    group.sample_size(20);
    for (preset, n) in [
        ("paper-suppress-single", 10),
        ("paper-suppress-single", 100),
        ("paper-track-growing", 10),
    ] {
        let mut sc = Scenario::preset(preset).expect("preset");
        sc.agents = n;
        let cmds = vec![None; n];
        group.bench_function(BenchmarkId::new(preset, n), |b| {
            b.iter_batched(
                || World::new(&sc).expect("world"),
                |mut w| {
                    for _ in 0..10 {
                        w.step(&cmds);
                    }
                    black_box(w.tick())
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, fire_step, ellipse_fit, world_tick);
criterion_main!(benches);
