//! `torqueloop layout [--robot URDF [--tip LINK]] [--params P] [--source-id ID] [--out FILE]`:
//! the Foxglove layout for an arm's recordings — a panel per joint (q̄_i; u_i beside τ_i), θ̂,
//! the loop's stages — named by the URDF's joints (`torqueloop_record::layout`). Without a
//! robot, the paper's arm: `docs/foxglove-layout.json`.

use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_record::LayoutArm;

/// `torqueloop layout` arguments.
#[derive(Debug, Args)]
pub struct LayoutArgs {
    /// The arm's URDF (default: the paper's 2-DOF arm).
    #[arg(long, value_name = "URDF")]
    pub robot: Option<PathBuf>,
    /// The link the chain ends at (needed when the URDF's tree branches).
    #[arg(long, value_name = "LINK", requires = "robot")]
    pub tip: Option<String>,
    /// The laws' parameter count to plot θ̂ for (default: 11 a joint for a URDF arm, the
    /// chain's regressor; 7 for the paper's arm).
    #[arg(long, value_name = "P")]
    pub params: Option<usize>,
    /// The controller whose θ̂ is plotted.
    #[arg(long, value_name = "ID", default_value_t = 1)]
    pub source_id: u32,
    /// Write the layout here instead of to stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Prints or writes the layout; exit 0, or 2 for a robot that cannot be read or drawn.
pub fn run(args: &LayoutArgs) -> anyhow::Result<ExitCode> {
    let mut arm = LayoutArm::paper();
    if let Some(path) = &args.robot {
        let urdf = torqueloop_robot::load(path, args.tip.as_deref())?;
        arm.joints = urdf.joint_names();
        arm.params = urdf.chain.parameters();
    }
    if let Some(p) = args.params {
        arm.params = p;
    }
    arm.source_id = args.source_id;
    let text = torqueloop_record::foxglove_layout_text(&arm)?;
    match &args.out {
        Some(out) => std::fs::write(out, text)
            .with_context(|| format!("cannot write the layout to {}", out.display()))?,
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
