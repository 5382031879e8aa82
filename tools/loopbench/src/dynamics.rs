//! `loopbench dynamics --robot URDF [--tip LINK]`: what one call of each of the model's
//! algorithms costs on an arm from its URDF — RNEA (inverse dynamics), CRBA (mass matrix),
//! forward dynamics, gravity, C(q, q̇) and the regressor — in nanoseconds, over a ring of
//! random states within the joint limits, the median of several passes.
//!
//! Then what the loop would pay per period at that joint count: the plant's integration of one
//! period (RK4, four sub-steps, 16 forward dynamics: `plant_period`) and one step of each law
//! with gains from `torqueloop tune` (`law_step_<variant>`), through the same `Robot<N, P>` the
//! laws run on, a tenth of `--calls` a pass.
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
    f: impl FnMut(&(JointVector, JointVector, JointVector)),
) -> f64 {
    time_calls(args, args.calls, states, f)
}

/// [`time`] with `calls` calls a pass.
fn time_calls(
    args: &DynamicsArgs,
    calls: usize,
    states: &[(JointVector, JointVector, JointVector)],
    mut f: impl FnMut(&(JointVector, JointVector, JointVector)),
) -> f64 {
    let calls = calls.max(1);
    let mut passes: Vec<f64> = (0..args.passes.max(1))
        .map(|_| {
            let start = Instant::now();
            for k in 0..calls {
                f(black_box(&states[k % STATES]));
            }
            start.elapsed().as_nanos() as f64 / calls as f64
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
    let mut rows: Vec<(String, f64)> = rows.into_iter().map(|(k, v)| (k.to_owned(), v)).collect();
    rows.extend(
        torqueloop_robot::with_dof!(n, loop_costs(args, &arm, &states))
            .ok_or_else(|| anyhow::anyhow!("{n} joints: torqueloop models 1 to 8"))??,
    );
    if args.json {
        let mut out = serde_json::Map::new();
        out.insert("robot".into(), arm.name.clone().into());
        out.insert("dof".into(), n.into());
        out.insert("calls".into(), args.calls.into());
        for (name, ns) in &rows {
            out.insert(format!("{name}_ns"), (*ns).into());
        }
        println!("{}", serde_json::Value::Object(out));
    } else {
        println!(
            "{} ({n} joints), median of {} passes of {} calls:",
            arm.name, args.passes, args.calls
        );
        for (name, ns) in &rows {
            println!("  {name:<22} {:>9.1} ns", ns);
        }
    }
    Ok(())
}

/// The plant's period and each law's step at N joints (see the module doc).
fn loop_costs<const N: usize, const P: usize>(
    args: &DynamicsArgs,
    arm: &torqueloop_robot::UrdfArm,
    states: &[(JointVector, JointVector, JointVector)],
) -> anyhow::Result<Vec<(String, f64)>> {
    use torqueloop_control::tune::{tune, TuneOptions};
    use torqueloop_control::{ControlLaw, Desired, Law, LawInput, SinusoidTrajectory, Variant};
    use torqueloop_model::{Arm, Vector};
    let robot = arm.robot::<N, P>()?;
    let first = |v: &JointVector| Vector::<N>::from_fn(|i, _| v[i]);
    // A period costs tens of algorithm calls: a tenth of the calls keeps the run short.
    let calls = args.calls / 10;
    let period = 0.0025;
    let mut rows = Vec::new();
    let mut plant = Arm::new(robot, Vector::<N>::zeros(), Vector::<N>::zeros(), 4);
    rows.push((
        "plant_period".to_owned(),
        time_calls(args, calls, states, |(q, dq, tau)| {
            plant.set_state(first(q), first(dq));
            plant.advance(&first(tau), period);
            black_box(plant.position());
        }),
    ));
    // Gains as `torqueloop tune` gives them; efforts where the URDF has them, else 100 N·m.
    let limits = Vector::<N>::from_fn(|i, _| arm.joints[i].effort.unwrap_or(100.0));
    let trajectory = SinusoidTrajectory::<N> {
        offset: Vector::<N>::zeros(),
        amplitude: Vector::<N>::repeat(0.3),
        phase: Vector::<N>::zeros(),
        omega: 1.0,
    };
    for variant in Variant::ALL {
        let tuned = tune(
            variant,
            &robot,
            limits,
            &trajectory,
            &TuneOptions::default(),
        );
        let mut law = Law::build(&tuned.spec, robot)?;
        rows.push((
            format!("law_step_{}", variant.id()),
            time_calls(args, calls, states, |(q, dq, ddq)| {
                let input = LawInput {
                    q: first(q),
                    dq: first(dq),
                    desired: Desired {
                        q: first(q) * 0.99,
                        dq: first(dq),
                        ddq: first(ddq),
                    },
                    dt: period,
                };
                black_box(law.step(&input));
            }),
        ));
    }
    Ok(rows)
}
