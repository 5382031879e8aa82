//! `torqueloop-supervisor`: loop jitter and latency histograms, logs, peer health.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_config::Config;

/// Watches the loop without touching it.
#[derive(Debug, Parser)]
#[command(name = "torqueloop-supervisor", version)]
struct Args {
    /// Configuration file (TOML); the built-in default if omitted.
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Override one key (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    set: Vec<String>,
    /// No per-second line.
    #[arg(long)]
    quiet: bool,
    /// Stream histograms (latency/*.hlog, *.hgrm), cycles.csv and supervisor.json here as the
    /// run goes.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Append to the files an earlier supervisor left in --out (a restart) instead of starting
    /// them anew.
    #[arg(long, requires = "out")]
    resume: bool,
    /// Serve the live view (Foxglove WebSocket protocol) on ADDR, e.g. 127.0.0.1:8765 or :8765
    /// (loopback unless live.allow_remote = true).
    #[arg(long, value_name = "ADDR", value_parser = parse_live)]
    live: Option<std::net::SocketAddr>,
}

fn parse_live(text: &str) -> Result<std::net::SocketAddr, String> {
    torqueloop_live::parse_listen(text).map_err(|e| e.to_string())
}

#[global_allocator]
static ALLOCATOR: torqueloop_rt::CountingAllocator = torqueloop_rt::CountingAllocator;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("torqueloop-supervisor: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = Config::load_or_builtin(args.config.as_deref(), &args.set)?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    // Swap requests typed on stdin (`switch spdhc at=4000`); a closed stdin ends the thread.
    let instance = cfg.ipc.instance.clone();
    let loop_cores = [cfg.rt.plant_core, cfg.rt.controller_core];
    std::thread::Builder::new()
        .name("commands".into())
        .spawn(move || torqueloop_supervisor::commands::serve_stdin(instance, loop_cores))?;
    torqueloop_supervisor::run(
        &cfg,
        &shutdown,
        args.quiet,
        args.out.as_deref(),
        args.resume,
        args.live,
    )?;
    Ok(())
}
