//! `torqueloop model --robot URDF [--tip LINK] [--states FILE] [--json]`: an arm's model as
//! torqueloop computes it — its joints and parameters, and at each given state its gravity,
//! mass matrix, Coriolis torque, inverse dynamics and regressor — so that anyone can check it
//! against another library.

use anyhow::{bail, Context};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_model::chain::spatial::BODY_PARAMETERS;
use torqueloop_model::chain::{JointKind, JointVector, SerialChain};
use torqueloop_robot::{StateSampler, UrdfArm};

/// `torqueloop model` arguments.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// The arm's URDF.
    #[arg(long, value_name = "URDF")]
    pub robot: PathBuf,
    /// The link the chain ends at (needed when the URDF's tree branches); links beyond it ride
    /// on it as payload.
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// A JSON list of states `{"q": [...], "dq": [...], "ddq": [...]}` (joint order base to tip;
    /// `dq` and `ddq` may be left out for zero) to evaluate the model at.
    #[arg(long, value_name = "FILE")]
    pub states: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Random states to compare the bounds of Properties 1–4 with (their sampled extremes,
    /// which a bound must not undercut); 0 for the bounds alone.
    #[arg(long, default_value_t = 2000, value_name = "N")]
    pub samples: usize,
}

/// The bounds of Properties 1–4 (docs/robots.md, "Bounds") beside what sampling finds.
#[derive(Debug, Serialize)]
struct BoundsOut {
    /// How the bounds are obtained.
    method: &'static str,
    mu_min: f64,
    mu_max: f64,
    k_c: f64,
    f_min: f64,
    f_max: f64,
    gravity: Vec<f64>,
    /// Extremes over `samples` random states within the limits.
    sampled: Option<SampledOut>,
}

/// What sampling finds: λmin(H), λmax(H), ‖C(q, y) z‖ for unit y, z, and |g_i|.
#[derive(Debug, Serialize)]
struct SampledOut {
    samples: usize,
    mu_min: f64,
    mu_max: f64,
    k_c: f64,
    gravity: Vec<f64>,
}

fn bounds(arm: &UrdfArm, samples: usize) -> Result<BoundsOut, String> {
    let chain = &arm.chain;
    let n = chain.dof();
    let b = arm.bounds().map_err(|e| e.to_string())?;
    let sampled = (samples > 0).then(|| {
        let mut sampler = StateSampler::new(0x2545_f491_4f6c_dd1d);
        let (mut lo, mut hi, mut kc) = (f64::INFINITY, 0.0_f64, 0.0_f64);
        let mut g = vec![0.0_f64; n];
        for _ in 0..samples {
            let q = sampler.positions(arm);
            let (y, z) = (sampler.vector(n, 1.0), sampler.vector(n, 1.0));
            let h = chain.mass_matrix(&q).view((0, 0), (n, n)).into_owned();
            let eig = nalgebra::SymmetricEigen::new(h).eigenvalues;
            lo = lo.min(eig.min());
            hi = hi.max(eig.max());
            let (y, z) = (y / y.norm(), z / z.norm());
            kc = kc.max((chain.coriolis_matrix(&q, &y) * z).norm());
            let gq = chain.gravity(&q);
            for (gi, x) in g.iter_mut().zip(gq.iter()) {
                *gi = gi.max(x.abs());
            }
        }
        SampledOut {
            samples,
            mu_min: lo,
            mu_max: hi,
            k_c: kc,
            gravity: g,
        }
    });
    Ok(BoundsOut {
        method: "exact interpolation and norm propagation (docs/robots.md, Bounds): they hold for every q",
        mu_min: b.mu_min,
        mu_max: b.mu_max,
        k_c: b.k_c,
        f_min: b.f_min,
        f_max: b.f_max,
        gravity: b.gravity.as_slice()[..n].to_vec(),
        sampled,
    })
}

/// One state to evaluate the model at.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    q: Vec<f64>,
    #[serde(default)]
    dq: Option<Vec<f64>>,
    #[serde(default)]
    ddq: Option<Vec<f64>>,
}

/// The model at one state.
#[derive(Debug, Serialize)]
struct Evaluated {
    q: Vec<f64>,
    dq: Vec<f64>,
    ddq: Vec<f64>,
    /// g(q).
    gravity: Vec<f64>,
    /// H(q), row by row.
    mass_matrix: Vec<Vec<f64>>,
    /// C(q, q̇) q̇.
    coriolis: Vec<f64>,
    /// C(q, q̇) in Christoffel form, row by row.
    coriolis_matrix: Vec<Vec<f64>>,
    /// H q̈ + C q̇ + g, without friction.
    inverse_dynamics: Vec<f64>,
    /// F q̇, the viscous friction torque.
    friction: Vec<f64>,
    /// Y(q, q̇, q̈), row by row: Y · parameters = inverse_dynamics + friction.
    regressor: Vec<Vec<f64>>,
}

/// A joint as printed.
#[derive(Debug, Serialize)]
struct JointOut {
    name: String,
    link: String,
    kind: &'static str,
    lower: Option<f64>,
    upper: Option<f64>,
    effort: Option<f64>,
    velocity: Option<f64>,
    damping: f64,
}

/// The whole answer.
#[derive(Debug, Serialize)]
struct ModelOut {
    robot: String,
    urdf: PathBuf,
    base: String,
    tip: String,
    dof: usize,
    joints: Vec<String>,
    joint_details: Vec<JointOut>,
    payload: Vec<String>,
    /// θ, the URDF's values, in the order of the regressor's columns.
    parameters: Vec<f64>,
    parameter_names: Vec<String>,
    gravity_vector: [f64; 3],
    /// The bounds of Properties 1–4, or `null` with `bounds_unavailable` saying why.
    bounds: Option<BoundsOut>,
    bounds_unavailable: Option<String>,
    states: Vec<Evaluated>,
}

/// The names of θ's entries: ten per body (Pinocchio's order), then the joints' damping.
pub fn parameter_names(arm: &UrdfArm) -> Vec<String> {
    const BODY: [&str; BODY_PARAMETERS] = [
        "m", "mx", "my", "mz", "ixx", "ixy", "iyy", "ixz", "iyz", "izz",
    ];
    let mut names = Vec::new();
    for joint in &arm.joints {
        names.extend(BODY.iter().map(|p| format!("{}.{p}", joint.link)));
    }
    names.extend(arm.joints.iter().map(|j| format!("{}.damping", j.name)));
    names
}

fn joint_vector(values: &[f64]) -> JointVector {
    let mut v = JointVector::zeros();
    for (slot, x) in v.iter_mut().zip(values) {
        *slot = *x;
    }
    v
}

fn rows(m: impl Fn(usize, usize) -> f64, r: usize, c: usize) -> Vec<Vec<f64>> {
    (0..r).map(|i| (0..c).map(|j| m(i, j)).collect()).collect()
}

fn evaluate(chain: &SerialChain, state: &State) -> Evaluated {
    let n = chain.dof();
    let zeros = vec![0.0; n];
    let q = state.q.clone();
    let dq = state.dq.clone().unwrap_or_else(|| zeros.clone());
    let ddq = state.ddq.clone().unwrap_or(zeros);
    let (vq, vdq, vddq) = (joint_vector(&q), joint_vector(&dq), joint_vector(&ddq));
    let cut = |v: JointVector| v.as_slice()[..n].to_vec();
    let h = chain.mass_matrix(&vq);
    let c = chain.coriolis_matrix(&vq, &vdq);
    let y = chain.regressor(&vq, &vdq, &vddq);
    Evaluated {
        gravity: cut(chain.gravity(&vq)),
        mass_matrix: rows(|i, j| h[(i, j)], n, n),
        coriolis: cut(chain.coriolis_torque(&vq, &vdq)),
        coriolis_matrix: rows(|i, j| c[(i, j)], n, n),
        inverse_dynamics: cut(chain.inverse_dynamics(&vq, &vdq, &vddq)),
        friction: cut(chain.friction_torque(&vdq)),
        regressor: rows(|i, j| y[(i, j)], n, chain.parameters()),
        q,
        dq,
        ddq,
    }
}

fn read_states(args: &ModelArgs, arm: &UrdfArm) -> anyhow::Result<Vec<State>> {
    let Some(path) = &args.states else {
        return Ok(Vec::new());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the states file", path.display()))?;
    let states: Vec<State> = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not a JSON list of states {{\"q\": [...], \"dq\": [...], \"ddq\": [...]}}",
            path.display()
        )
    })?;
    for (k, state) in states.iter().enumerate() {
        let parts = [
            ("q", Some(&state.q)),
            ("dq", state.dq.as_ref()),
            ("ddq", state.ddq.as_ref()),
        ];
        for (name, values) in parts {
            let Some(values) = values else { continue };
            if values.len() != arm.dof() {
                bail!(
                    "{}: state {k}: {name} has {} values; '{}' has {} joints ({}), base to tip",
                    path.display(),
                    values.len(),
                    arm.name,
                    arm.dof(),
                    arm.joint_names().join(", ")
                );
            }
            if let Some(x) = values.iter().find(|x| !x.is_finite()) {
                bail!(
                    "{}: state {k}: {name} holds {x}, which is not a finite number",
                    path.display()
                );
            }
        }
    }
    Ok(states)
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Runs `torqueloop model`.
pub fn run(args: &ModelArgs) -> anyhow::Result<ExitCode> {
    let arm = torqueloop_robot::load(&args.robot, args.tip.as_deref())?;
    let states = read_states(args, &arm)?;
    let chain = &arm.chain;
    let found_bounds = bounds(&arm, args.samples);
    let out = ModelOut {
        robot: arm.name.clone(),
        urdf: args.robot.clone(),
        base: arm.base.clone(),
        tip: arm.tip.clone(),
        dof: arm.dof(),
        joints: arm.joint_names(),
        joint_details: arm
            .joints
            .iter()
            .zip(chain.joints())
            .map(|(j, c)| JointOut {
                name: j.name.clone(),
                link: j.link.clone(),
                kind: match (j.kind, j.continuous) {
                    (JointKind::Prismatic, _) => "prismatic",
                    (JointKind::Revolute, true) => "continuous",
                    (JointKind::Revolute, false) => "revolute",
                },
                lower: finite(j.lower),
                upper: finite(j.upper),
                effort: j.effort,
                velocity: j.velocity,
                damping: c.damping,
            })
            .collect(),
        payload: arm.payload.clone(),
        parameters: chain.parameter_vector().as_slice()[..chain.parameters()].to_vec(),
        parameter_names: parameter_names(&arm),
        gravity_vector: chain.gravity_vector().into(),
        bounds_unavailable: found_bounds.as_ref().err().cloned(),
        bounds: found_bounds.ok(),
        states: states.iter().map(|s| evaluate(chain, s)).collect(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&out);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_text(out: &ModelOut) {
    println!(
        "{} ({}): {} joints from '{}' to '{}', {} parameters",
        out.robot,
        out.urdf.display(),
        out.dof,
        out.base,
        out.tip,
        out.parameters.len()
    );
    // Four significant digits are enough to read a limit; --json has every digit.
    let limit = |x: Option<f64>| {
        x.map_or("—".to_string(), |x| {
            format!("{:.4}", x)
                .trim_end_matches('0')
                .trim_end_matches('.')
                .to_string()
        })
    };
    let width = out
        .joint_details
        .iter()
        .map(|j| j.name.len())
        .max()
        .unwrap_or(5)
        .max(5);
    println!(
        "  {:<width$} {:<10} {:>8} {:>8} {:>8} {:>8} {:>8}  moves",
        "joint", "kind", "lower", "upper", "effort", "velocity", "damping"
    );
    for j in &out.joint_details {
        println!(
            "  {:<width$} {:<10} {:>8} {:>8} {:>8} {:>8} {:>8}  {}",
            j.name,
            j.kind,
            limit(j.lower),
            limit(j.upper),
            limit(j.effort),
            limit(j.velocity),
            limit(Some(j.damping)),
            j.link
        );
    }
    if !out.payload.is_empty() {
        println!(
            "  payload (rigid, joints at zero): {}",
            out.payload.join(", ")
        );
    }
    let masses: Vec<String> = out
        .parameters
        .chunks(BODY_PARAMETERS)
        .take(out.dof)
        .map(|p| format!("{:.4}", p[0]))
        .collect();
    println!(
        "  body masses (kg, payload included): {}",
        masses.join(", ")
    );
    let Some(b) = &out.bounds else {
        println!(
            "  bounds: none ({})",
            out.bounds_unavailable.as_deref().unwrap_or("unknown")
        );
        return print_states(out);
    };
    let g: Vec<String> = b.gravity.iter().map(|x| format!("{x:.4}")).collect();
    println!(
        "  bounds, {}: µm {:.4e}, µM {:.4}, kC {:.4}, fm {}, fM {}, Bg {}",
        b.method,
        b.mu_min,
        b.mu_max,
        b.k_c,
        b.f_min,
        b.f_max,
        g.join(", ")
    );
    if let Some(s) = &b.sampled {
        let g: Vec<String> = s.gravity.iter().map(|x| format!("{x:.4}")).collect();
        println!(
            "  sampled at {} states: λmin(H) {:.4e}, λmax(H) {:.4}, ‖C(q,y)z‖ {:.4}, |g| {}",
            s.samples,
            s.mu_min,
            s.mu_max,
            s.k_c,
            g.join(", ")
        );
    }
    print_states(out);
}

fn print_states(out: &ModelOut) {
    for (k, s) in out.states.iter().enumerate() {
        println!("state {k}: q = {:?}", s.q);
        println!("  gravity          {:?}", s.gravity);
        println!("  coriolis         {:?}", s.coriolis);
        println!("  inverse dynamics {:?}", s.inverse_dynamics);
    }
}
