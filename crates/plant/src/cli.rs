//! `torqueloop-plant`'s command line (here, not in `main.rs`, so the CLI can render its man
//! page and completions).

use std::path::PathBuf;
use torqueloop_config::cli::ConfigArgs;
use torqueloop_config::RunMode;

/// The emulated rig: DSP board (torque DAC, encoders, sample clock) and 2-DOF arm.
#[derive(Debug, clap::Parser)]
#[command(name = "torqueloop-plant", version)]
pub struct PlantArgs {
    /// The configuration: `--config FILE`, `--set SECTION.KEY=VALUE`.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Run in real time or in lockstep (overrides plant.mode).
    #[arg(long, value_enum)]
    pub mode: Option<RunMode>,
    /// Wait for a supervisor to subscribe before the first tick.
    #[arg(long)]
    pub wait_supervisor: bool,
    /// Write plant.json, trajectory.csv and run.mcap here, as the run goes.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Record the run to this MCAP file (default: run.mcap in --out, unless record.mcap = false).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

impl PlantArgs {
    /// The configuration, with `--mode` applied.
    pub fn load(&self) -> Result<torqueloop_config::Config, torqueloop_config::ConfigError> {
        let extra: Vec<String> = self
            .mode
            .map(|m| torqueloop_config::cli::set_enum("plant.mode", m))
            .into_iter()
            .collect();
        self.config.load_with(&extra)
    }
}
