//! `torqueloop switch`: ask a running controller to swap its law, and say what happened.
//! With `--connect`, the request goes through a Zenoh bridge instead (`torqueloop-bridge
//! switch`, which says it in the same words: [`torqueloop_proto::request::switch_answer`]).

use anyhow::bail;
use clap::Args;
use std::process::ExitCode;
use torqueloop_control::Variant;
use torqueloop_proto::{ipc, put_text, SwitchRequest, LAYOUT_VERSION, SWITCH_TEXT};

/// `torqueloop switch` arguments.
#[derive(Debug, Args)]
pub struct SwitchArgs {
    /// The new law.
    #[arg(long, value_enum)]
    pub variant: torqueloop_config::VariantId,
    /// Change one of the new law's `[controller]` keys from its Table I value (repeatable).
    #[arg(long = "set", value_name = "controller.KEY=VALUE")]
    pub set: Vec<String>,
    /// Take effect at this seq (default: the next cycle; at most one hour of cycles ahead of
    /// the controller).
    #[arg(long)]
    pub at_seq: Option<u64>,
    /// Blend the output from the old law's to the new law's over N cycles (at most 100000).
    #[arg(long, default_value_t = 0)]
    pub blend_cycles: u32,
    #[command(flatten)]
    pub client: crate::client::ClientArgs,
}

pub fn run(args: &SwitchArgs) -> anyhow::Result<ExitCode> {
    if args.client.remote.connect.is_some() {
        return crate::remote::exec_bridge();
    }
    let variant = Variant::from(args.variant);
    let (_, instance) = args.client.resolve()?;
    let text = args.set.join("\n");
    if text.len() > SWITCH_TEXT {
        bail!(
            "the --set arguments take {} bytes; a request carries at most {SWITCH_TEXT}",
            text.len()
        );
    }
    let mut req = SwitchRequest {
        layout_version: LAYOUT_VERSION,
        variant: u32::from(variant.wire_id()),
        at_seq: crate::client::check_at_seq(args.at_seq)?,
        blend_cycles: args.blend_cycles,
        ..Default::default()
    };
    req.overrides_len = put_text(&mut req.overrides, &text);
    let response =
        ipc::request_switch(&instance, "torqueloop-switch", req, args.client.deadline())?;
    let answer = torqueloop_proto::request::switch_answer(variant.id(), variant.title(), &response);
    answer.print(args.client.json);
    Ok(ExitCode::from(answer.exit_code()))
}
