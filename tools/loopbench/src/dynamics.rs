//! `loopbench dynamics --robot URDF [--tip LINK]`: what one call of each of the model's
//! algorithms costs on an arm from its URDF — RNEA (inverse dynamics), CRBA (mass matrix),
//! forward dynamics, gravity, C(q, q̇) and the regressor — in nanoseconds, over a ring of
//! random states within the joint limits, the median of several passes.
//!
//! `tools/loopbench/dynamics_vs_pinocchio.py` runs it beside Pinocchio on the same URDF.

use clap::Args;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;
use torqueloop_model::chain::{JointVector, RegressorMatrix, SerialChain};
use torqueloop_robot::StateSampler;

/// `loopbench dynamics` arguments.
#[derive(Debug, Args)]
pub struct DynamicsArgs {
    /// The arm's URDF.
    #[arg(long)]
    pub robot: PathBuf,
    /// The chain's tip link (where the URDF branches).
    #[arg(long)]
    pub tip: Option<String>,
    /// Calls per pass.
    #[arg(long, default_value_t = 200_000)]
    pub calls: usize,
    /// Passes (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub passes: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

const STATES: usize = 256;

/// Median nanoseconds per call of `f` over the states.
fn time(
    args: &DynamicsArgs,
    states: &[(JointVector, JointVector, JointVector)],
    mut f: impl FnMut(&(JointVector, JointVector, JointVector)),
) -> f64 {
    let mut passes: Vec<f64> = (0..args.passes.max(1))
        .map(|_| {
            let start = Instant::now();
            for k in 0..args.calls {
                f(black_box(&states[k % STATES]));
            }
            start.elapsed().as_nanos() as f64 / args.calls as f64
        })
        .collect();
    passes.sort_by(f64::total_cmp);
    passes[passes.len() / 2]
}

/// Runs `loopbench dynamics`.
pub fn dynamics(args: &DynamicsArgs) -> anyhow::Result<()> {
    let arm = torqueloop_robot::load(&args.robot, args.tip.as_deref())?;
    let chain: SerialChain = arm.chain;
    let n = chain.dof();
    let mut sampler = StateSampler::new(0x9e37_79b9_7f4a_7c15);
    let states: Vec<_> = (0..STATES)
        .map(|_| {
            (
                sampler.positions(&arm),
                sampler.vector(n, 2.0),
                sampler.vector(n, 5.0),
            )
        })
        .collect();
    let mut y = RegressorMatrix::zeros();
    let rows = [
        (
            "rnea",
            time(args, &states, |(q, dq, ddq)| {
                black_box(chain.inverse_dynamics(q, dq, ddq));
            }),
        ),
        (
            "crba",
            time(args, &states, |(q, _, _)| {
                black_box(chain.mass_matrix(q));
            }),
        ),
        (
            "forward_dynamics",
            time(args, &states, |(q, dq, tau)| {
                black_box(chain.forward_dynamics(q, dq, tau));
            }),
        ),
        (
            "gravity",
            time(args, &states, |(q, _, _)| {
                black_box(chain.gravity(q));
            }),
        ),
        (
            "coriolis_matrix",
            time(args, &states, |(q, dq, _)| {
                black_box(chain.coriolis_matrix(q, dq));
            }),
        ),
        (
            "regressor",
            time(args, &states, |(q, dq, ddq)| {
                chain.regressor_into(q, dq, ddq, true, &mut y);
                black_box(&y);
            }),
        ),
    ];
    if args.json {
        let mut out = serde_json::Map::new();
        out.insert("robot".into(), arm.name.clone().into());
        out.insert("dof".into(), n.into());
        out.insert("calls".into(), args.calls.into());
        for (name, ns) in rows {
            out.insert(format!("{name}_ns"), ns.into());
        }
        println!("{}", serde_json::Value::Object(out));
    } else {
        println!(
            "{} ({n} joints), median of {} passes of {} calls:",
            arm.name, args.passes, args.calls
        );
        for (name, ns) in rows {
            println!("  {name:<18} {:>9.1} ns", ns);
        }
    }
    Ok(())
}
