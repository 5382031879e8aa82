//! The plant period and the whole offline experiment.
//!
//! * `plant_period`: one [`PlantCore::sample`] + [`PlantCore::apply`] (board and arm, RK4 with
//!   the configured sub-steps), for the realistic board of the default config and for
//!   `board.ideal=true`. The torques are those the SPD+ controller commanded in the closed-loop
//!   run of the same config, replayed from the same initial state, so the plant goes through
//!   exactly the states of that run (bit for bit: the plant is deterministic). Every 4,000
//!   periods the plant restarts from a clone made outside the timed section. Target: ≤ 5 µs.
//! * `experiment_10s`: the whole [`simulate`] of the 4,000-cycle experiment for each preset
//!   config of `configs/`. Target: ≤ 20 ms.
//! * `driver_overhead`: what the loop drivers and the in-memory ports cost over the cycle cores
//!   composed by hand ([`cores_composed_by_hand`], what `simulate` was before the drivers), the
//!   SPD+ preset's 4,000 cycles, the two measured side by side in this one process.
//!
//! `cargo bench -p torqueloop-cycle --bench loop`
#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};
use torqueloop_config::Config;
use torqueloop_cycle::{cores_composed_by_hand, simulate, PlantCore};
use torqueloop_model::Vector;

const PRESETS: [&str; 4] = ["paper-spsd", "paper-spd", "paper-spdhc", "paper-de99"];

fn preset(name: &str) -> Config {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../configs"))
        .join(format!("{name}.toml"));
    Config::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn plant_period(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant_period");
    for (id, overrides) in [
        ("realistic", vec![]),
        ("ideal", vec!["board.ideal=true".to_owned()]),
    ] {
        let cfg = Config::builtin(&overrides).unwrap_or_else(|e| panic!("{id}: {e}"));
        let run = simulate(&cfg).unwrap_or_else(|e| panic!("{id}: {e}"));
        let torques: Vec<Vector<2>> = run.samples.iter().map(|s| Vector::<2>::from(s.u)).collect();
        let initial = PlantCore::new(&cfg);
        group.bench_function(id, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let n = left.min(torques.len() as u64) as usize;
                    let mut plant = initial.clone();
                    let start = Instant::now();
                    for u in &torques[..n] {
                        black_box(plant.sample());
                        black_box(plant.apply(black_box(u)));
                    }
                    total += start.elapsed();
                    black_box(&plant);
                    left -= n as u64;
                }
                total
            })
        });
    }
    group.finish();
}

fn experiment_10s(c: &mut Criterion) {
    let mut group = c.benchmark_group("experiment_10s");
    group.sample_size(20);
    for name in PRESETS {
        let cfg = preset(name);
        assert_eq!(cfg.cycles(), 4_000, "{name}");
        group.bench_function(name, |b| {
            b.iter(|| simulate(black_box(&cfg)).unwrap_or_else(|e| panic!("{name}: {e}")))
        });
    }
    group.finish();
}

fn driver_overhead(c: &mut Criterion) {
    let mut group = c.benchmark_group("driver_overhead");
    group.sample_size(30);
    let cfg = preset("paper-spd");
    group.bench_function("cores_by_hand", |b| {
        b.iter(|| cores_composed_by_hand(black_box(&cfg)).unwrap())
    });
    group.bench_function("drivers_over_memory_ports", |b| {
        b.iter(|| simulate(black_box(&cfg)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, plant_period, experiment_10s, driver_overhead);
criterion_main!(benches);
