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
    /// Write the keyed board of this run key (the plant's --key-file), which a bound plant
    /// reads, instead of the plain `command/<source>` board (docs/running.md).
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<PathBuf>,
    /// With --key-file: which controller start of the run this is (0 first; each start needs
    /// a board of its own, below the plant's --boards-per-source).
    #[arg(long, value_name = "N", default_value_t = 0, requires = "key_file")]
    pub board: u32,
}
