//! `torqueloop handover`: ask the plant to apply another controller process's commands from a
//! named seq, and say what happened.

use clap::Args;
use std::process::ExitCode;
use std::time::Duration;
use torqueloop_proto::{get_text, ipc, HandoverRequest, LAYOUT_VERSION};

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
    #[command(flatten)]
    pub client: crate::client::ClientArgs,
}

pub fn run(args: &HandoverArgs) -> anyhow::Result<ExitCode> {
    let (cfg, instance) = args.client.resolve()?;
    let req = HandoverRequest {
        layout_version: LAYOUT_VERSION,
        to_source: args.to_source,
        at_seq: crate::client::check_at_seq(args.at_seq)?,
        window_cycles: args.window_cycles,
        reserved: 0,
    };
    let until = args.client.deadline();
    // The plant answers once the handover took effect or the window ran out; it refuses a
    // window past the limit at once, so the wait is never longer than the limit's.
    let window = args.window_cycles.min(cfg.max_window_cycles());
    let answer_until = until + Duration::from_secs_f64(f64::from(window) * cfg.r#loop.period_s);
    let response =
        ipc::request_handover(&instance, "torqueloop-handover", req, until, answer_until)?;
    let message = get_text(&response.message, response.message_len);
    let accepted = response.accepted == 1;
    let bump = response
        .bump
        .iter()
        .all(|b| b.is_finite())
        .then_some(response.bump);
    if args.client.json {
        println!(
            "{}",
            serde_json::json!({
                "to_source": args.to_source,
                "accepted": accepted,
                "refused": (!accepted).then_some(&message),
                "from_source": accepted.then_some(response.from_source),
                "requested_seq": accepted.then_some(response.requested_seq),
                "effective_seq": accepted.then_some(response.effective_seq),
                "latency_cycles": accepted.then(|| response.effective_seq.saturating_sub(response.requested_seq)),
                "latency_ns": accepted.then_some(response.latency_ns),
                "bump": if accepted { bump } else { None },
            })
        );
    } else if accepted {
        let bump = bump.map_or("the old source had not answered that seq".into(), |b| {
            format!("bump |Δu| = ({:.4}, {:.4}) N·m", b[0], b[1])
        });
        println!(
            "source {} is active from seq {} (requested at seq {}, {:.1} ms after the request); source {} is its backup; {bump}",
            response.to_source,
            response.effective_seq,
            response.requested_seq,
            response.latency_ns as f64 / 1e6,
            response.from_source,
        );
    } else {
        eprintln!(
            "torqueloop: handover to source {} refused: {message}",
            args.to_source
        );
    }
    Ok(if accepted {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}
