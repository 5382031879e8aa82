//! `torqueloop plot DIR`: the figures of a finished run, from its files.

use crate::plot::{self, Curve};
use anyhow::Context;
use clap::Args;
use plotters::style::{BLUE, RED};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use torqueloop_config::Config;
use torqueloop_report::{histogram, Stage, WakeTiming};

/// `torqueloop plot` arguments.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The run directory (`torqueloop run --out DIR` or `torqueloop sim --out DIR`).
    pub dir: PathBuf,
    /// Only these stages in percentiles.png (repeatable); all by default.
    #[arg(long = "stage", value_name = "STAGE", value_enum)]
    pub stages: Vec<Stage>,
}

/// Draws every figure the files in `dir` allow; returns the files written.
pub fn draw(dir: &Path, stages: &[Stage]) -> anyhow::Result<Vec<PathBuf>> {
    let config_path = dir.join("config.toml");
    let trajectory = dir.join("trajectory.csv");
    if !config_path.is_file() || !trajectory.is_file() {
        return Err(torqueloop_report::ReportError::NoRun {
            dir: dir.display().to_string(),
            missing: if config_path.is_file() {
                "trajectory.csv"
            } else {
                "config.toml"
            },
        }
        .into());
    }
    let cfg = Config::load(&config_path, &[]).context("the run's config.toml")?;
    let samples = torqueloop_report::read_trajectory_csv(&trajectory)?;
    let mut written = Vec::new();
    let rig = torqueloop_cycle::Rig::of(&cfg).context("the run's arm")?;
    plot::tracking_figures(dir, &samples, rig.torque_limit())?;
    written.push(dir.join("position_errors.png"));
    written.push(dir.join("control_signals.png"));

    let cycles = dir.join("cycles.csv");
    if cycles.is_file() {
        let records = torqueloop_report::read_cycles_csv(&cycles)?;
        let period_ns = cfg.timing().period_ns;
        let hist = torqueloop_report::stage_histograms(&records);
        let baseline = dir.join("baseline.csv");
        let base = if baseline.is_file() {
            let deadline = cfg.timing().deadline_ns;
            Some(WakeTiming::of_ticks(
                &torqueloop_report::read_baseline_csv(&baseline)?,
                period_ns,
                deadline,
            ))
        } else {
            None
        };
        let run = WakeTiming::of_records(&records, period_ns);
        let mut panels = Vec::new();
        for &stage in stages {
            let loop_h = match stage {
                Stage::Period => run.period_jitter.clone(),
                s => hist.get(&s).cloned().unwrap_or_else(histogram),
            };
            let title = if stage == Stage::Period {
                "period_jitter".to_owned()
            } else {
                stage.name().to_owned()
            };
            let mut curves = vec![Curve {
                label: "loop".into(),
                histogram: loop_h,
                color: BLUE,
            }];
            if let Some(b) = &base {
                let bh = match stage {
                    Stage::TickLateness => Some(b.tick_lateness.clone()),
                    Stage::Period => Some(b.period_jitter.clone()),
                    _ => None,
                };
                if let Some(bh) = bh {
                    curves.push(Curve {
                        label: "OS baseline".into(),
                        histogram: bh,
                        color: RED,
                    });
                }
            }
            panels.push((title, curves));
        }
        plot::percentile_figure(&dir.join("percentiles.png"), &panels)?;
        written.push(dir.join("percentiles.png"));
        plot::latency_over_time(
            &dir.join("latency_over_time.png"),
            cfg.r#loop.period_s,
            &records,
        )?;
        written.push(dir.join("latency_over_time.png"));
    }
    Ok(written)
}

pub fn run(args: &PlotArgs) -> anyhow::Result<ExitCode> {
    let stages = if args.stages.is_empty() {
        Stage::ALL.to_vec()
    } else {
        args.stages.clone()
    };
    for f in draw(&args.dir, &stages)? {
        println!("{}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
