//! `torqueloop-bridge`: the Zenoh bridge of one host, and the commands that talk to bridges
//! (`torqueloop fleet|watch` and `torqueloop switch|handover --connect` run them).

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use torqueloop_bridge::client::{self, Connection};
use torqueloop_bridge::control::{HandoverQuery, SwitchQuery};
use torqueloop_bridge::discover::Filter;
use torqueloop_bridge::security::{self, BridgeUser, SessionOptions};
use torqueloop_bridge::serve::{self, BridgeOptions};
use torqueloop_config::cli::ConfigArgs;
use torqueloop_config::{limits, Config, VariantId};

/// Republishes this host's torqueloop instances on Zenoh (read-only unless
/// --allow-remote-control), or, with a subcommand, talks to bridges.
#[derive(Debug, Parser)]
#[command(
    name = "torqueloop-bridge",
    version,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(Debug, Args)]
struct ServeArgs {
    /// The configuration (`--config FILE`, `--set SECTION.KEY=VALUE`): its rt.plant_core and
    /// rt.controller_core are kept off, its loop.period_s is assumed until an instance's
    /// records tell its own.
    #[command(flatten)]
    config: ConfigArgs,
    /// Listen on this Zenoh endpoint (repeatable; default tcp/127.0.0.1:7447, loopback only).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Connect to this Zenoh endpoint: another bridge or a router (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// This host's name in the keys (default: the host name).
    #[arg(long)]
    host: Option<String>,
    /// Cycle records (and controller statuses) published per second and instance; 0: none.
    #[arg(long, default_value_t = 50.0, value_parser = parse_rate)]
    rate: f64,
    /// Serve only the instances matching this pattern (`*`, `?`; repeatable; default all).
    #[arg(long = "instances", value_name = "PATTERN")]
    instances: Vec<String>,
    /// Multicast scouting and gossip (off by default: only the endpoints given).
    #[arg(long)]
    scouting: bool,
    /// Serve switch and handover requests (needs --auth-file, or a --zenoh-config with its own
    /// deny-by-default access control).
    #[arg(long)]
    allow_remote_control: bool,
    /// Sessions must log in: one user:password per line (Zenoh usrpwd authentication).
    #[arg(long, value_name = "FILE")]
    auth_file: Option<PathBuf>,
    /// A user of --auth-file who may switch and hand over (repeatable; default: all of them).
    #[arg(long = "control-user", value_name = "NAME")]
    control_users: Vec<String>,
    /// Another bridge that connects through this one, logged in as USER of --auth-file: it may
    /// publish and answer under torqueloop/HOST/** only (repeatable).
    #[arg(long = "bridge-user", value_name = "HOST=USER")]
    bridge_users: Vec<BridgeUser>,
    /// A Zenoh configuration (JSON5) the options above are applied on: TLS, routers, ….
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// No line per instance found or gone, nor per remote request.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the instances that answer through a bridge, with their live line.
    Fleet(FleetArgs),
    /// Follow one instance: a line per second and one per swap, handover or fallback.
    Watch(WatchArgs),
    /// `torqueloop switch --connect`: ask a remote controller to swap its law.
    Switch(SwitchArgs),
    /// `torqueloop handover --connect`: ask a remote plant to apply another source.
    Handover(HandoverArgs),
    /// Print the access control (JSON) for a Zenoh router between bridges and clients: each
    /// bridge's user speaks for its host only, the control users may switch and hand over.
    RouterAcl(RouterAclArgs),
}

#[derive(Debug, Args)]
struct RouterAclArgs {
    /// A bridge's --host and the user it logs in to the router as (repeatable).
    #[arg(long = "bridge-user", value_name = "HOST=USER", required = true)]
    bridge_users: Vec<BridgeUser>,
    /// A user who may query switch and handover (repeatable).
    #[arg(long = "control-user", value_name = "NAME", required = true)]
    control_users: Vec<String>,
}

#[derive(Debug, Args)]
struct ConnectArgs {
    /// The Zenoh endpoint of a bridge (or of a router the bridges connect to).
    #[arg(long, value_name = "ENDPOINT")]
    connect: String,
    /// Log in as this user (the bridge's --auth-file).
    #[arg(long)]
    user: Option<String>,
    /// The user's password.
    #[arg(long, requires = "user")]
    password: Option<String>,
    /// A Zenoh configuration (JSON5) to start from: a TLS client certificate, say.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

impl ConnectArgs {
    fn connection(&self) -> Connection {
        Connection {
            endpoint: self.connect.clone(),
            user: self.user.clone(),
            password: self.password.clone(),
            zenoh_config: self.zenoh_config.clone(),
        }
    }
}

#[derive(Debug, Args)]
struct FleetArgs {
    #[command(flatten)]
    conn: ConnectArgs,
    /// One JSON object: {"instances": [live line, …]}.
    #[arg(long)]
    json: bool,
    /// How long to wait for the bridges' answers (s).
    #[arg(long, default_value_t = 2.0, value_parser = parse_timeout_s)]
    timeout_s: f64,
}

#[derive(Debug, Args)]
struct WatchArgs {
    #[command(flatten)]
    conn: ConnectArgs,
    /// The instance to follow.
    #[arg(long)]
    instance: String,
    /// Its host (default: any).
    #[arg(long, default_value = "*")]
    host: String,
    /// Print the live lines (and events) as JSON, one per line.
    #[arg(long)]
    json: bool,
    /// Stop after N live lines.
    #[arg(long)]
    count: Option<u64>,
}

/// What `torqueloop switch` and `torqueloop handover` share (tools/torqueloop/src/client.rs).
#[derive(Debug, Args)]
struct RequestArgs {
    #[command(flatten)]
    conn: ConnectArgs,
    /// The host whose instance is meant (default: the one host that runs it).
    #[arg(long)]
    host: Option<String>,
    /// The run's configuration (for its ipc.instance and loop.period_s).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// The instance (overrides the configuration's).
    #[arg(long)]
    instance: Option<String>,
    /// Print the answer as one JSON object.
    #[arg(long)]
    json: bool,
    /// How long to wait for a server to take the request (s; > 0, at most 3600).
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true, value_parser = parse_timeout_s)]
    timeout_s: f64,
}

impl RequestArgs {
    fn resolve(&self) -> anyhow::Result<(Config, String)> {
        let cfg = Config::load_or_builtin(self.config.as_deref(), &[])?;
        let instance = self.instance.clone().unwrap_or(cfg.ipc.instance.clone());
        Ok((cfg, instance))
    }
}

#[derive(Debug, Args)]
struct SwitchArgs {
    /// The new law.
    #[arg(long, value_enum)]
    variant: VariantId,
    /// Change one of the new law's `[controller]` keys from its Table I value (repeatable).
    #[arg(long = "set", value_name = "controller.KEY=VALUE")]
    set: Vec<String>,
    /// Take effect at this seq (default: the next cycle).
    #[arg(long)]
    at_seq: Option<u64>,
    /// Blend the output from the old law's to the new law's over N cycles (at most 100000).
    #[arg(long, default_value_t = 0)]
    blend_cycles: u32,
    #[command(flatten)]
    request: RequestArgs,
}

#[derive(Debug, Args)]
struct HandoverArgs {
    /// The source to make active: the --source-id of a `torqueloop-controller --standby`.
    #[arg(long)]
    to_source: u32,
    /// The first seq the new source may be applied at (default: the next cycle).
    #[arg(long)]
    at_seq: Option<u64>,
    /// Cycles from the first seq to wait for a valid command of the new source.
    #[arg(long, default_value_t = 400)]
    window_cycles: u32,
    /// The standby's process id on the loop's host (a bound plant, e.g. under `torqueloop
    /// run`, hands over only to the process named).
    #[arg(long, value_name = "PID", default_value_t = 0)]
    pid: u32,
    #[command(flatten)]
    request: RequestArgs,
}

fn parse_timeout_s(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("--timeout-s takes a number of seconds, got `{text}`"))?;
    limits::check_timeout_s("--timeout-s", value)
}

fn parse_rate(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("--rate takes records per second, got `{text}`"))?;
    if value.is_finite() && (0.0..=10_000.0).contains(&value) {
        Ok(value)
    } else {
        Err(format!(
            "--rate {text}: records per second, 0 (none) to 10000"
        ))
    }
}

fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: `buf` is a valid, writable buffer of the length passed; gethostname writes at
    // most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "localhost".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).into_owned();
    if name.is_empty() {
        "localhost".into()
    } else {
        name
    }
}

fn serve(a: &ServeArgs) -> anyhow::Result<ExitCode> {
    let cfg = a.config.load()?;
    let opts = BridgeOptions {
        host: a.host.clone().unwrap_or_else(hostname),
        session: SessionOptions {
            listen: a.listen.clone(),
            connect: a.connect.clone(),
            scouting: a.scouting,
            auth_file: a.auth_file.clone(),
            control_users: a.control_users.clone(),
            allow_remote_control: a.allow_remote_control,
            zenoh_config: a.zenoh_config.clone(),
            bridge_users: a.bridge_users.clone(),
        },
        rate_hz: a.rate,
        instances: Filter::new(a.instances.clone()),
        loop_cores: cfg.loop_cores().to_vec(),
        default_period_s: cfg.r#loop.period_s,
        scan_every: Duration::from_secs(1),
        quiet: a.quiet,
    };
    let shutdown = torqueloop_rt::Shutdown::install()?;
    serve::run(&opts, &shutdown)?;
    Ok(ExitCode::SUCCESS)
}

fn command(c: &Command) -> anyhow::Result<ExitCode> {
    match c {
        Command::RouterAcl(a) => {
            let acl = security::router_acl(&a.control_users, &a.bridge_users)?;
            println!("{}", serde_json::to_string_pretty(&acl)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Fleet(a) => client::fleet(
            &a.conn.connection(),
            a.json,
            Duration::from_secs_f64(a.timeout_s),
        ),
        Command::Watch(a) => {
            client::watch(&a.conn.connection(), &a.host, &a.instance, a.json, a.count)
        }
        Command::Switch(a) => {
            let (_, instance) = a.request.resolve()?;
            let q = SwitchQuery {
                variant: a.variant.id().to_owned(),
                set: a.set.clone(),
                at_seq: a.at_seq,
                blend_cycles: a.blend_cycles,
                timeout_s: a.request.timeout_s,
            };
            client::switch(
                &a.request.conn.connection(),
                a.request.host.as_deref(),
                &instance,
                &q,
                a.request.json,
            )
        }
        Command::Handover(a) => {
            let (cfg, instance) = a.request.resolve()?;
            let q = HandoverQuery {
                to_source: a.to_source,
                at_seq: a.at_seq,
                window_cycles: a.window_cycles,
                timeout_s: a.request.timeout_s,
                pid: a.pid,
            };
            client::handover(
                &a.request.conn.connection(),
                a.request.host.as_deref(),
                &instance,
                &q,
                cfg.r#loop.period_s,
                cfg.max_window_cycles(),
                a.request.json,
            )
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (result, prefix) = match &cli.command {
        Some(c @ Command::RouterAcl(_)) => (command(c), "torqueloop-bridge"),
        // The commands answer as `torqueloop …`, which runs them.
        Some(c) => (command(c), "torqueloop"),
        None => (serve(&cli.serve), "torqueloop-bridge"),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{prefix}: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
