//! `torqueloop-controller`: the hard loop running the configured bounded adaptive law.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_config::Config;

/// The hard-loop controller.
#[derive(Debug, Parser)]
#[command(name = "torqueloop-controller", version)]
struct Args {
    /// Configuration file (TOML); the built-in default if omitted.
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Override one key (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    set: Vec<String>,
    /// This controller's command source id (overrides ipc.source_id).
    #[arg(long)]
    source_id: Option<u32>,
    /// Start as a standby: compute on the same samples without being applied (commands flagged
    /// STANDBY, under --source-id), starting from the incumbent's published θ̂, until
    /// `torqueloop handover` makes the plant apply this source.
    #[arg(long, requires = "source_id")]
    standby: bool,
    /// The core of the hard thread (overrides rt.controller_core; a standby beside the
    /// incumbent wants its own).
    #[arg(long)]
    core: Option<i64>,
    /// Keep controller.json current here while it runs (complete once it stopped).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[global_allocator]
static ALLOCATOR: torqueloop_rt::CountingAllocator = torqueloop_rt::CountingAllocator;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("torqueloop-controller: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = Config::load_or_builtin(args.config.as_deref(), &args.set)?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)?;
    }
    let role = torqueloop_controller::Role {
        source_id: args.source_id,
        standby: args.standby,
        core: args.core,
        out: args.out.clone(),
    };
    let summary = torqueloop_controller::run(&cfg, &shutdown, role)?;
    if let Some(dir) = &args.out {
        // The last word: complete, with the hard thread's own counts.
        let mut file = serde_json::to_value(&summary)?;
        file["complete"] = true.into();
        file["heap_live_bytes"] = torqueloop_rt::live_heap_bytes().into();
        torqueloop_report::artifacts::write_json_atomic(&dir.join("controller.json"), &file)?;
    }
    Ok(())
}
