//! One [`ControlLaw::step`] of every law, with the Table I parameters, on realistic inputs.
//!
//! The inputs are 64 instants of the paper's trajectory (eq. 30) spread over the 10 s
//! experiment, with small position and velocity errors (a few of them large enough to leave
//! the linear region of sP), cycled through so that the branches taken vary as they do on the
//! rig. Target: ≤ 0.5 µs median per variant.
//!
//! `cargo bench -p torqueloop-control --bench control_step`
#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use torqueloop_control::{presets, ControlLaw, Law, LawInput, SinusoidTrajectory, Variant};
use torqueloop_model::{TwoLinkArm, Vector};

/// How many distinct inputs the benchmark cycles through (a power of two).
const INPUTS: usize = 64;
/// Ts of the rig.
const PERIOD: f64 = 0.0025;

/// A deterministic value in [-1, 1) from a 64-bit LCG (no `rand` needed).
fn unit(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// 64 inputs on the paper trajectory: errors mostly within a few mrad and tens of mrad/s,
/// every eighth one up to 0.05 rad and 0.5 rad/s (the saturations' nonlinear regions).
fn inputs() -> [LawInput<2>; INPUTS] {
    let traj = SinusoidTrajectory::paper();
    let mut rng = 0x5eed_u64;
    std::array::from_fn(|k| {
        let t = k as f64 * (10.0 / INPUTS as f64);
        let desired = traj.at(t);
        let (eq, edq) = if k % 8 == 7 {
            (0.05, 0.5)
        } else {
            (0.005, 0.05)
        };
        let q = desired.q + Vector::<2>::new(eq * unit(&mut rng), eq * unit(&mut rng));
        let dq = desired.dq + Vector::<2>::new(edq * unit(&mut rng), edq * unit(&mut rng));
        LawInput {
            q,
            dq,
            desired,
            dt: PERIOD,
        }
    })
}

fn control_step(c: &mut Criterion) {
    let inputs = inputs();
    let mut group = c.benchmark_group("control_step");
    for variant in Variant::ALL {
        let mut law = Law::build(&presets::paper(variant), TwoLinkArm::paper())
            .unwrap_or_else(|e| panic!("{variant}: {e}"));
        // Warm the adaptation up on the inputs once, as after the first cycles of a run.
        for input in &inputs {
            black_box(law.step(input));
        }
        let mut k = 0usize;
        group.bench_function(variant.id(), |b| {
            b.iter(|| {
                let input = &inputs[k & (INPUTS - 1)];
                k = k.wrapping_add(1);
                law.step(black_box(input))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, control_step);
criterion_main!(benches);
