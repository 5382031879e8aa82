//! `torqueloop handover`: ask the plant to apply another controller process's commands from a
//! named seq, and say what happened. With `--connect`, through a Zenoh bridge instead
//! (`torqueloop-bridge handover`, same words: [`torqueloop_proto::request::handover_answer`]).

use clap::Args;
use std::process::ExitCode;
use std::time::Duration;
use torqueloop_proto::{ipc, HandoverRequest, LAYOUT_VERSION};

/// `torqueloop handover` arguments.
#[derive(Debug, Args)]
pub struct HandoverArgs {
    /// The source to make active: the --source-id of a `torqueloop-controller --standby`.
    #[arg(long)]
    pub to_source: u32,
    /// The first seq the new source may be applied at (default: the next cycle; at most one
    /// hour of cycles ahead of the plant). The plant switches at the first seq from here for
    /// which the new source's command is valid.
    #[arg(long)]
    pub at_seq: Option<u64>,
    /// Cycles from the first seq to wait for a valid command of the new source before refusing
    /// (at most one minute of cycles at the plant's period).
    #[arg(long, default_value_t = 400)]
    pub window_cycles: u32,
    /// The standby's process id: a plant bound to its controllers (`torqueloop run`, or
    /// --key-file/--expect-controller) hands over only to the process named here.
    #[arg(long, value_name = "PID")]
    pub pid: Option<u32>,
    /// The run key to ask with, as the instance owner (default: the one `torqueloop run` keeps
    /// for the instance, if it runs).
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub client: crate::client::ClientArgs,
}

pub fn run(args: &HandoverArgs) -> anyhow::Result<ExitCode> {
    if args.client.remote.connect.is_some() {
        return crate::remote::exec_bridge();
    }
    let (cfg, instance) = args.client.resolve()?;
    let req = HandoverRequest {
        layout_version: LAYOUT_VERSION,
        to_source: args.to_source,
        at_seq: crate::client::check_at_seq(args.at_seq)?,
        window_cycles: args.window_cycles,
        standby_pid: args.pid.unwrap_or(0),
        owner_token: owner_token(&instance, args.key_file.as_deref())?,
    };
    let until = args.client.deadline();
    // The plant answers once the handover took effect or the window ran out; it refuses a
    // window past the limit at once, so the wait is never longer than the limit's.
    let window = args.window_cycles.min(cfg.max_window_cycles());
    let answer_until = until + Duration::from_secs_f64(f64::from(window) * cfg.r#loop.period_s);
    let response =
        ipc::request_handover(&instance, "torqueloop-handover", req, until, answer_until)?;
    let answer = torqueloop_proto::request::handover_answer(args.to_source, &response);
    answer.print(args.client.json);
    Ok(ExitCode::from(answer.exit_code()))
}

/// The owner token of the run key in `key_file`, or of the launcher's key for `instance` if it
/// runs; all zero without either (a plant that is not bound to a key needs none).
pub fn owner_token(instance: &str, key_file: Option<&std::path::Path>) -> anyhow::Result<[u8; 16]> {
    let path = match key_file {
        Some(p) => p.to_path_buf(),
        None => {
            let p = torqueloop_rt::process::InstanceLock::key_path(instance);
            if !p.exists() {
                return Ok([0; 16]);
            }
            p
        }
    };
    Ok(torqueloop_proto::bind::RunKey::read(&path)?.owner_token())
}
