//! What the request-response subcommands (`switch`, `handover`) share: how they find the
//! instance and how long they wait.

use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use torqueloop_config::Config;

/// Which running loop to talk to, and how.
#[derive(Debug, Args)]
pub struct ClientArgs {
    /// The run's configuration (for its ipc.instance).
    #[arg(long, short = 'c')]
    pub config: Option<PathBuf>,
    /// The instance (overrides the configuration's).
    #[arg(long)]
    pub instance: Option<String>,
    /// Print the answer as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for a server to take the request (s).
    #[arg(long, default_value_t = 15.0)]
    pub timeout_s: f64,
}

impl ClientArgs {
    /// The run's configuration and the instance to talk to.
    pub fn resolve(&self) -> anyhow::Result<(Config, String)> {
        let cfg = Config::load_or_builtin(self.config.as_deref(), &[])?;
        let instance = self.instance.clone().unwrap_or(cfg.ipc.instance.clone());
        Ok((cfg, instance))
    }

    /// When the wait for a server (and for its answer) gives up.
    pub fn deadline(&self) -> Instant {
        Instant::now() + Duration::from_secs_f64(self.timeout_s)
    }
}
