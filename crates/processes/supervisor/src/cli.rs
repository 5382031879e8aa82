//! `torqueloop-supervisor`'s command line (here, not in `main.rs`, so the CLI can render its
//! man page and completions).

use std::path::PathBuf;
use torqueloop_config::cli::ConfigArgs;

/// Watches the loop without touching it.
#[derive(Debug, clap::Parser)]
#[command(name = "torqueloop-supervisor", version)]
pub struct SupervisorArgs {
    /// The configuration: `--config FILE`, `--set SECTION.KEY=VALUE`.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// No per-second line.
    #[arg(long)]
    pub quiet: bool,
    /// Stream histograms (latency/*.hlog, *.hgrm), cycles.csv and supervisor.json here as the
    /// run goes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Append to the files an earlier supervisor left in --out (a restart) instead of starting
    /// them anew.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// Serve the live view (Foxglove WebSocket protocol) on ADDR, e.g. 127.0.0.1:8765 or :8765
    /// (loopback unless live.allow_remote = true).
    #[arg(long, value_name = "ADDR", value_parser = parse_live)]
    pub live: Option<std::net::SocketAddr>,
}

fn parse_live(text: &str) -> Result<std::net::SocketAddr, String> {
    torqueloop_live::parse_listen(text).map_err(|e| e.to_string())
}
