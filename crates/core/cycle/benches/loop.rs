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
//! * `arm_cycle`: the same plant period, and one [`ControllerCore::step`] (the law at the arm's
//!   own sizes, through `AnyLaw`), on the paper's arm and on the 7-joint Panda preset
//!   (`robots/panda/preset.toml`, its tuned SPD+ gains, the plant at the RK4 sub-steps its
//!   damping needs), side by side. Targets at N = 7: plant ≤ 25 µs, law ≤ 10 µs.
//!
//! `cargo bench -p torqueloop-cycle --bench loop`
#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};
use torqueloop_config::Config;
use torqueloop_cycle::{cores_composed_by_hand, simulate, ControllerCore, Joints, PlantCore};

const PRESETS: [&str; 4] = ["paper-spsd", "paper-spd", "paper-spdhc", "paper-de99"];

fn preset(name: &str) -> Config {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../configs"))
        .join(format!("{name}.toml"));
    Config::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `iters` plant periods under the recorded torques, restarting from `initial` (a clone made
/// outside the timed part) every `torques.len()` periods.
fn periods(initial: &PlantCore, torques: &[Joints], iters: u64) -> Duration {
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
}

fn plant_period(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant_period");
    for (id, overrides) in [
        ("realistic", vec![]),
        ("ideal", vec!["board.ideal=true".to_owned()]),
    ] {
        let cfg = Config::builtin(&overrides).unwrap_or_else(|e| panic!("{id}: {e}"));
        let run = simulate(&cfg).unwrap_or_else(|e| panic!("{id}: {e}"));
        let torques: Vec<Joints> = run.samples.iter().map(|s| Joints::from(s.u)).collect();
        let initial = PlantCore::new(&cfg, &run.rig);
        group.bench_function(id, |b| {
            b.iter_custom(|iters| periods(&initial, &torques, iters))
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

fn arm_cycle(c: &mut Criterion) {
    let mut group = c.benchmark_group("arm_cycle");
    let panda = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../robots/panda/preset.toml"
    ));
    let duration = vec!["loop.duration_s=10".to_owned()];
    for (id, cfg) in [
        ("paper-2dof", Config::builtin(&duration).unwrap()),
        ("panda-7dof", Config::load(panda, &duration).unwrap()),
    ] {
        let run = simulate(&cfg).unwrap_or_else(|e| panic!("{id}: {e}"));
        let torques: Vec<Joints> = run.samples.iter().map(|s| Joints::from(s.u)).collect();
        let initial = PlantCore::new(&cfg, &run.rig);
        group.bench_function(format!("plant_{id}"), |b| {
            b.iter_custom(|iters| periods(&initial, &torques, iters))
        });
        let measurements: Vec<torqueloop_board::Measurement<8>> = run
            .samples
            .iter()
            .map(|s| torqueloop_board::Measurement {
                q: Joints::from(s.q),
                dq: Joints::zeros(),
            })
            .collect();
        let law = ControllerCore::new(&cfg, &run.rig).unwrap();
        group.bench_function(format!("law_{id}"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let n = left.min(measurements.len() as u64) as usize;
                    let mut core = law.clone();
                    let start = Instant::now();
                    for (seq, m) in measurements[..n].iter().enumerate() {
                        black_box(core.step(seq as u64, black_box(m)));
                    }
                    total += start.elapsed();
                    left -= n as u64;
                }
                total
            })
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    plant_period,
    experiment_10s,
    driver_overhead,
    arm_cycle
);
criterion_main!(benches);
