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
    /// Bind the plant to its controllers with this run key (an owner-only file of 32 hex
    /// digits; `torqueloop run` makes one): only the keyed boards of controllers started with
    /// the same --key-file are read (docs/running.md).
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<PathBuf>,
    /// With --key-file: keyed boards per source, one per controller start (a controller's
    /// --board is 0 … N−1).
    #[arg(long, value_name = "N", default_value_t = 1, requires = "key_file",
          value_parser = clap::value_parser!(u32).range(1..=i64::from(crate::trust::MAX_BOARDS_PER_SOURCE)))]
    pub boards_per_source: u32,
    /// Apply commands only from boards written by this process (repeatable; with or without
    /// --key-file).
    #[arg(long, value_name = "PID")]
    pub expect_controller: Vec<u32>,
    /// Apply commands only from boards written by children of this process (what
    /// `torqueloop run` passes: its own pid).
    #[arg(long, value_name = "PID")]
    pub controllers_of: Option<u32>,
}

impl PlantArgs {
    /// Who may drive the arm, as the flags say (reads the key file).
    pub fn binding(&self) -> anyhow::Result<crate::trust::Binding> {
        let key = self
            .key_file
            .as_deref()
            .map(torqueloop_proto::bind::RunKey::read)
            .transpose()?;
        Ok(crate::trust::Binding {
            key,
            boards_per_source: self.boards_per_source,
            expected_pids: self.expect_controller.clone(),
            children_of: self.controllers_of,
        })
    }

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
