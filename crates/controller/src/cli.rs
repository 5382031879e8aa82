//! `torqueloop-controller`'s command line (here, not in `main.rs`, so the CLI can render its
//! man page and completions).

use std::path::PathBuf;
use torqueloop_config::cli::ConfigArgs;

/// The hard-loop controller.
#[derive(Debug, clap::Parser)]
#[command(name = "torqueloop-controller", version)]
pub struct ControllerArgs {
    /// The configuration: `--config FILE`, `--set SECTION.KEY=VALUE`.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// This controller's command source id (overrides ipc.source_id).
    #[arg(long)]
    pub source_id: Option<u32>,
    /// Start as a standby: compute on the same samples without being applied (commands flagged
    /// STANDBY, under --source-id), starting from the incumbent's published θ̂, until
    /// `torqueloop handover` makes the plant apply this source.
    #[arg(long, requires = "source_id")]
    pub standby: bool,
    /// The core of the hard thread (overrides rt.controller_core; a standby beside the
    /// incumbent wants its own).
    #[arg(long)]
    pub core: Option<i64>,
    /// Keep controller.json current here while it runs (complete once it stopped).
    #[arg(long)]
    pub out: Option<PathBuf>,
}
