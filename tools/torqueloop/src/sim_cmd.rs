//! `torqueloop sim`.

use anyhow::Context;
use clap::Args;
use std::fs;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_control::presets;
use torqueloop_control::Variant;
use torqueloop_cycle::{simulate, Metrics};
use torqueloop_report::artifacts;

/// Arguments shared by every command that reads a configuration (the four process binaries
/// take the same).
pub use torqueloop_config::cli::ConfigArgs;

/// `torqueloop sim` arguments.
#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Print one JSON object on stdout instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// Write the trajectory CSV, the JSON report and the Figure 3/4 plots into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// The longest offline simulation (s of loop time): it keeps every sample in memory for the
/// report and the CSV (about 250 MB per hour at the rig's 2.5 ms).
const MAX_SIM_DURATION_S: f64 = 3600.0;

pub fn run(args: &SimArgs) -> anyhow::Result<ExitCode> {
    let cfg = args.config.load()?;
    if cfg.runs_until_stopped() {
        anyhow::bail!(
            "loop.duration_s = 0 means run until stopped, which only `torqueloop run` does; give `torqueloop sim` a length, e.g. --set loop.duration_s=10"
        );
    }
    if cfg.r#loop.duration_s > MAX_SIM_DURATION_S {
        anyhow::bail!(
            "loop.duration_s = {} s is longer than `torqueloop sim` simulates (at most {MAX_SIM_DURATION_S} s: it keeps every sample in memory); use `torqueloop run --mode lockstep` for longer runs",
            cfg.r#loop.duration_s
        );
    }
    let run = simulate(&cfg)?;
    for w in run.conditions.warnings() {
        eprintln!("torqueloop: warning: {w}");
    }
    if !run.rig.is_paper() {
        eprintln!("torqueloop: {}", tuned_gains_line(&run.rig, &cfg));
    }
    if let Some(dir) = &args.out {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        artifacts::write_all(&dir.join(artifacts::TRAJECTORY_CSV), &run.samples)?;
        fs::write(
            dir.join("report.json"),
            serde_json::to_string_pretty(&run.metrics)? + "\n",
        )?;
        fs::write(dir.join("config.toml"), cfg.to_toml()?)?;
        crate::plot::tracking_figures(dir, &run.samples, run.rig.torque_limit())?;
    }
    if args.json {
        let mut j = serde_json::to_value(&run.metrics)?;
        j["swaps"] = serde_json::to_value(&run.swaps)?;
        println!("{}", serde_json::to_string(&j)?);
    } else {
        print!("{}", text_report(&run.metrics, run.rig.is_paper()));
        if let Some(dir) = &args.out {
            println!("files:          {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// What a run on a URDF arm says of its gains: tuned, by which rules, and how to see them.
pub fn tuned_gains_line(rig: &torqueloop_cycle::Rig, cfg: &torqueloop_config::Config) -> String {
    let o = rig.tune_options();
    let urdf = cfg
        .robot
        .as_ref()
        .map_or_else(String::new, |r| r.urdf.display().to_string());
    format!(
        "{} ({} joints: {}): {} gains tuned by `torqueloop tune`'s rules (ρ {}, ω_n {} rad/s, ζ {}, γ {}; the [tune] knobs); see them with `torqueloop tune --robot {urdf} --variant {}`",
        rig.name(),
        rig.dof(),
        rig.joint_names().join(", "),
        cfg.controller.variant.id(),
        o.uncertainty,
        o.bandwidth,
        o.damping_ratio,
        o.adaptation,
        cfg.controller.variant.id()
    )
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "—".to_owned(), |x| format!("{x:.6} {unit}"))
}

/// The human report of one run's closed-loop figures.
pub fn text_report(m: &Metrics, paper_arm: bool) -> String {
    let mut s = String::new();
    let variant = Variant::from_id(&m.variant).map_or(m.variant.clone(), |v| v.title().to_owned());
    s += &format!("variant:        {variant} ({})\n", m.variant);
    s += &format!("cycles:         {} × {} ms\n", m.cycles, m.period_s * 1e3);
    s += &format!("rms ‖q̄‖:        {}", opt(m.rms_error, "rad"));
    if let Some(rig) = Variant::from_id(&m.variant)
        .ok()
        .and_then(presets::paper_rig_rms)
        .filter(|_| paper_arm)
    {
        s += &format!("   (paper, real rig: {rig} rad)");
    }
    s += "\n";
    s += &format!("settle time:    {}\n", opt(m.settle_time_s, "s"));
    let joined = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    s += &format!("max |u|:        {} N·m\n", joined(&m.max_abs_u));
    s += &format!("max |τ|:        {} N·m\n", joined(&m.max_abs_tau));
    s += &format!("saturated:      {} cycles\n", m.saturated_cycles);
    if m.variant == Variant::EXTERNAL_NAME {
        s += "θ̂ final:        none (an external law: torqueloop saw no estimate)\n";
    } else {
        s += &format!("θ̂ final:        {:.4?}\n", m.theta_hat_final);
    }
    s
}
