//! `torqueloop-plant`: the board and arm emulation, and the loop's clock master.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_config::Config;

/// The emulated rig: DSP board (torque DAC, encoders, sample clock) and 2-DOF arm.
#[derive(Debug, Parser)]
#[command(name = "torqueloop-plant", version)]
struct Args {
    /// Configuration file (TOML); the built-in default if omitted.
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Override one key (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    set: Vec<String>,
    /// `realtime` or `lockstep` (overrides plant.mode).
    #[arg(long)]
    mode: Option<String>,
    /// Wait for a supervisor to subscribe before the first tick.
    #[arg(long)]
    wait_supervisor: bool,
    /// Write plant.json, trajectory.csv and run.mcap here, as the run goes.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Record the run to this MCAP file (default: run.mcap in --out, unless record.mcap = false).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
}

#[global_allocator]
static ALLOCATOR: torqueloop_rt::CountingAllocator = torqueloop_rt::CountingAllocator;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("torqueloop-plant: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut set = args.set.clone();
    if let Some(mode) = &args.mode {
        set.push(format!("plant.mode={mode}"));
    }
    let cfg = Config::load_or_builtin(args.config.as_deref(), &set)?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    torqueloop_plant::run(
        &cfg,
        &shutdown,
        args.wait_supervisor,
        args.out.as_deref(),
        args.record.as_deref(),
    )?;
    Ok(())
}
