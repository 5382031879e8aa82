//! What the request-response subcommands (`switch`, `handover`) share: how they find the
//! instance and how long they wait, and where a remote request goes (`--connect`: through a
//! Zenoh bridge, carried by the `torqueloop-bridge` binary, see [`crate::remote`]).

use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use torqueloop_config::{limits, Config};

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
    /// How long to wait for a server to take the request (s; > 0, at most 3600).
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true, value_parser = parse_timeout_s)]
    pub timeout_s: f64,
    #[command(flatten)]
    pub remote: RemoteArgs,
}

/// `--connect` and what goes with it: the request travels over Zenoh to the bridge of the
/// instance's host, which forwards it to the same request-response service. These arguments
/// are parsed here only to be listed in `--help`; `torqueloop-bridge` reads them.
#[derive(Debug, Args)]
#[allow(dead_code)] // read by torqueloop-bridge, which gets the same arguments
pub struct RemoteArgs {
    /// Send the request through the Zenoh bridge reachable at ENDPOINT (e.g.
    /// tcp/rig1.lab:7447) instead of over this host's shared memory (needs the
    /// torqueloop-bridge binary beside this one).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// The host whose instance is meant (the bridge's --host; default: the one host that
    /// runs the instance).
    #[arg(long, requires = "connect")]
    pub host: Option<String>,
    /// The Zenoh user to authenticate as (the bridge's --auth-file has its password).
    #[arg(long, requires = "connect")]
    pub user: Option<String>,
    /// The user's password.
    #[arg(long, requires = "user")]
    pub password: Option<String>,
    /// A Zenoh configuration (JSON5) to start from: a TLS client certificate, say.
    #[arg(long, value_name = "FILE", requires = "connect")]
    pub zenoh_config: Option<PathBuf>,
}

/// `--timeout-s`: a finite number of seconds, > 0 and at most an hour.
pub fn parse_timeout_s(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("--timeout-s takes a number of seconds, got `{text}`"))?;
    limits::check_timeout_s("--timeout-s", value)
}

/// `--duration`: a finite number of seconds, ≥ 0 (0 runs until stopped) and at most a year.
pub fn parse_duration_s(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("--duration takes a number of seconds, got `{text}`"))?;
    limits::check_duration_s("--duration", value)
}

/// The `--set` that makes a run `duration_s` long. Written with `{:?}` so that TOML reads a
/// float (`1e30` would print as a 31-digit integer, which TOML refuses as a type error).
pub fn duration_override(duration_s: f64) -> String {
    format!("loop.duration_s={duration_s:?}")
}

/// A `--at-seq` as given: `u64::MAX` is the wire's "next cycle", so it is refused as a seq.
pub fn check_at_seq(at_seq: Option<u64>) -> anyhow::Result<u64> {
    match at_seq {
        Some(u64::MAX) => anyhow::bail!(
            "--at-seq {} is reserved for \"the next cycle\"; leave --at-seq out for that",
            u64::MAX
        ),
        Some(seq) => Ok(seq),
        None => Ok(u64::MAX),
    }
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
        // `parse_timeout_s` bounds it; a value set in code is clamped all the same.
        let secs = if self.timeout_s.is_finite() {
            self.timeout_s.clamp(0.0, limits::MAX_TIMEOUT_S)
        } else {
            limits::MAX_TIMEOUT_S
        };
        Instant::now() + Duration::from_secs_f64(secs)
    }
}
