//! Remote `switch` and `handover`: Zenoh queryables at `torqueloop/<host>/*/switch` and
//! `…/handover` (declared only with `--allow-remote-control`) that forward each request to the
//! instance's own request-response service through `torqueloop_proto::ipc::request_switch` /
//! `request_handover`, exactly as the local `torqueloop switch` does, so the controller or the
//! plant validates and answers it the same way; the reply carries the response's fields.
//!
//! Who may send them is Zenoh's business (authentication and access control, see
//! [`crate::security`]). The bridge adds: a request must name one instance exactly (no
//! wildcard), one the bridge serves; at most [`MAX_IN_FLIGHT`] at once; every one is logged.

use crate::keys;
use crate::serve::Shared;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use torqueloop_config::limits;
use torqueloop_control::Variant;
use torqueloop_proto::{
    get_text, ipc, put_text, HandoverRequest, HandoverResponse, SwitchRequest, SwitchResponse,
    LAYOUT_VERSION, SWITCH_TEXT,
};
use zenoh::bytes::Encoding;
use zenoh::query::Query;
use zenoh::Wait;

/// Remote requests forwarded at once (iceoryx2 admits 8 clients per request service; the local
/// tools keep the rest).
pub const MAX_IN_FLIGHT: usize = 4;

/// A remote swap request, as `torqueloop switch --connect` sends it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchQuery {
    /// The law's short name.
    pub variant: String,
    /// `controller.KEY=VALUE` overrides.
    #[serde(default)]
    pub set: Vec<String>,
    /// The seq to take effect at; none: the next cycle.
    #[serde(default)]
    pub at_seq: Option<u64>,
    /// Blend cycles.
    #[serde(default)]
    pub blend_cycles: u32,
    /// How long to wait for a server (s).
    pub timeout_s: f64,
}

/// A remote handover request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverQuery {
    /// The source to make active.
    pub to_source: u32,
    /// The first seq it may be applied at; none: the next cycle.
    #[serde(default)]
    pub at_seq: Option<u64>,
    /// Cycles to wait for a valid command of the new source.
    pub window_cycles: u32,
    /// How long to wait for the plant to take the request (s).
    pub timeout_s: f64,
    /// The standby's process id on the loop's host (a bound plant hands over only to it).
    #[serde(default)]
    pub pid: u32,
}

/// The answer's fields (a `SwitchResponse` or `HandoverResponse`, without the byte buffers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Answered {
    /// 1 carried out, 0 refused.
    pub accepted: u32,
    /// The seq it was requested for.
    pub requested_seq: u64,
    /// The first seq under the new law or source.
    pub effective_seq: u64,
    /// Server-side latency (ns).
    pub latency_ns: u64,
    /// |Δu| per joint of the arm (`null`: unknown).
    pub bump: Vec<Option<f64>>,
    /// The refusal, or the warnings.
    pub message: String,
    /// Handover: the source that was active.
    #[serde(default)]
    pub from_source: u32,
    /// Handover: the source now active.
    #[serde(default)]
    pub to_source: u32,
}

/// The first `dof` entries of a wire bump, a non-finite one as `null`.
fn bump_out(b: &[f64], dof: u32) -> Vec<Option<f64>> {
    torqueloop_proto::used(b, dof)
        .iter()
        .map(|x| x.is_finite().then_some(*x))
        .collect()
}

/// A bump back on the wire: its joint count and its entries (`null` as NaN).
fn bump_in(b: &[Option<f64>]) -> (u32, [f64; torqueloop_proto::MAX_JOINTS]) {
    let mut wire = [f64::NAN; torqueloop_proto::MAX_JOINTS];
    let n = b.len().min(wire.len());
    for (w, x) in wire.iter_mut().zip(&b[..n]) {
        *w = x.unwrap_or(f64::NAN);
    }
    (n as u32, wire)
}

impl Answered {
    /// From the controller's answer.
    pub fn of_switch(r: &SwitchResponse) -> Self {
        Self {
            accepted: r.accepted,
            requested_seq: r.requested_seq,
            effective_seq: r.effective_seq,
            latency_ns: r.latency_ns,
            bump: bump_out(&r.bump, r.dof),
            message: get_text(&r.message, r.message_len),
            from_source: 0,
            to_source: 0,
        }
    }

    /// From the plant's answer.
    pub fn of_handover(r: &HandoverResponse) -> Self {
        Self {
            accepted: r.accepted,
            requested_seq: r.requested_seq,
            effective_seq: r.effective_seq,
            latency_ns: r.latency_ns,
            bump: bump_out(&r.bump, r.dof),
            message: get_text(&r.message, r.message_len),
            from_source: r.from_source,
            to_source: r.to_source,
        }
    }

    /// Back to the controller's answer, as the local command would have had it.
    pub fn to_switch(&self) -> SwitchResponse {
        let mut r = SwitchResponse {
            layout_version: LAYOUT_VERSION,
            accepted: self.accepted,
            requested_seq: self.requested_seq,
            effective_seq: self.effective_seq,
            latency_ns: self.latency_ns,
            dof: bump_in(&self.bump).0,
            bump: bump_in(&self.bump).1,
            ..Default::default()
        };
        r.message_len = put_text(&mut r.message, &self.message);
        r
    }

    /// Back to the plant's answer.
    pub fn to_handover(&self) -> HandoverResponse {
        let mut r = HandoverResponse {
            layout_version: LAYOUT_VERSION,
            accepted: self.accepted,
            requested_seq: self.requested_seq,
            effective_seq: self.effective_seq,
            from_source: self.from_source,
            to_source: self.to_source,
            latency_ns: self.latency_ns,
            dof: bump_in(&self.bump).0,
            bump: bump_in(&self.bump).1,
            ..Default::default()
        };
        r.message_len = put_text(&mut r.message, &self.message);
        r
    }
}

/// An error reply: `{"error": "…"}`, printed by the client as `torqueloop: error: …`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failed {
    /// What went wrong, as the local command says it.
    pub error: String,
}

/// `--at-seq` as the local command checks it.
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

/// The swap request the local command would send for `q`.
pub fn switch_request(q: &SwitchQuery) -> anyhow::Result<(Variant, SwitchRequest)> {
    let variant = Variant::from_id(&q.variant)?;
    let text = q.set.join("\n");
    if text.len() > SWITCH_TEXT {
        anyhow::bail!(
            "the --set arguments take {} bytes; a request carries at most {SWITCH_TEXT}",
            text.len()
        );
    }
    let mut req = SwitchRequest {
        layout_version: LAYOUT_VERSION,
        variant: u32::from(variant.wire_id()),
        at_seq: check_at_seq(q.at_seq)?,
        blend_cycles: q.blend_cycles,
        ..Default::default()
    };
    req.overrides_len = put_text(&mut req.overrides, &text);
    Ok((variant, req))
}

/// The handover request the local command would send for `q`.
/// `owner_token`: the instance owner's ([`launcher_owner_token`] on the loop's host).
pub fn handover_request(
    q: &HandoverQuery,
    owner_token: [u8; 16],
) -> anyhow::Result<HandoverRequest> {
    Ok(HandoverRequest {
        layout_version: LAYOUT_VERSION,
        to_source: q.to_source,
        at_seq: check_at_seq(q.at_seq)?,
        window_cycles: q.window_cycles,
        standby_pid: q.pid,
        owner_token,
    })
}

/// The owner token of the run key `torqueloop run` keeps for `instance` on this host (the
/// bridge runs as the loop's user, so it asks as the owner); all zero when no launcher runs it.
pub fn launcher_owner_token(instance: &str) -> anyhow::Result<[u8; 16]> {
    let path = torqueloop_rt::process::InstanceLock::key_path(instance);
    if !path.exists() {
        return Ok([0; 16]);
    }
    Ok(torqueloop_proto::bind::RunKey::read(&path)?.owner_token())
}

/// When a wait of `timeout_s` (checked as the local `--timeout-s`) ends.
fn deadline(timeout_s: f64) -> anyhow::Result<Instant> {
    let s = limits::check_timeout_s("--timeout-s", timeout_s).map_err(anyhow::Error::msg)?;
    Ok(Instant::now() + Duration::from_secs_f64(s))
}

/// What the control queryables share with the bridge.
#[derive(Clone)]
pub struct ControlContext {
    /// This host.
    pub host: String,
    /// The instances served and their periods.
    pub shared: Arc<Mutex<Shared>>,
    /// The period of an instance whose records have not told it yet (s).
    pub default_period_s: f64,
    /// Requests being forwarded.
    pub in_flight: Arc<AtomicUsize>,
    /// No log line per request.
    pub quiet: bool,
}

fn reply_error(query: &Query, error: String) {
    let body = serde_json::to_string(&Failed { error }).unwrap_or_default();
    let _ = query
        .reply_err(body)
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

/// Checks what every control request must be: one instance named exactly, served here, a
/// free slot. Returns the instance and its period.
fn admit(ctx: &ControlContext, query: &Query, leaf: &str) -> Result<(String, f64), String> {
    let key = query.key_expr().as_str();
    if keys::has_wildcard(key) {
        return Err(format!(
            "a remote {leaf} must name one instance exactly ({}), not `{key}`",
            keys::instance_key(&ctx.host, "<instance>", leaf)
        ));
    }
    let Some((_, instance, _)) = keys::parse(key) else {
        return Err(format!("`{key}` is not a torqueloop key"));
    };
    let s = ctx.shared.lock().unwrap_or_else(|p| p.into_inner());
    let Some(view) = s.instances.get(instance) else {
        let known: Vec<&str> = s.instances.keys().map(String::as_str).collect();
        return Err(format!(
            "no torqueloop instance `{instance}` runs on host {} (it serves: {})",
            ctx.host,
            if known.is_empty() {
                "none".to_owned()
            } else {
                known.join(", ")
            }
        ));
    };
    Ok((
        instance.to_owned(),
        view.period_s.unwrap_or(ctx.default_period_s),
    ))
}

fn forward(ctx: &ControlContext, query: Query, leaf: &'static str) {
    let (instance, period_s) = match admit(ctx, &query, leaf) {
        Ok(x) => x,
        Err(e) => return reply_error(&query, e),
    };
    if ctx.in_flight.fetch_add(1, Ordering::SeqCst) >= MAX_IN_FLIGHT {
        ctx.in_flight.fetch_sub(1, Ordering::SeqCst);
        return reply_error(
            &query,
            format!(
                "the bridge of host {} is already forwarding {MAX_IN_FLIGHT} requests; try again",
                ctx.host
            ),
        );
    }
    let in_flight = ctx.in_flight.clone();
    let ctx = ctx.clone();
    let spawned = std::thread::Builder::new()
        .name(format!("remote-{leaf}"))
        .spawn(move || {
            let payload = query
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let outcome = match leaf {
                "switch" => do_switch(&instance, &payload),
                _ => do_handover(&instance, &payload, period_s),
            };
            match outcome {
                Ok((answered, what)) => {
                    if !ctx.quiet {
                        eprintln!(
                            "torqueloop-bridge: remote {what} on instance {instance}: {}",
                            if answered.accepted == 1 {
                                format!("carried out at seq {}", answered.effective_seq)
                            } else {
                                format!("refused: {}", answered.message)
                            }
                        );
                    }
                    let body = serde_json::to_string(&answered).unwrap_or_default();
                    let _ = query
                        .reply(query.key_expr().clone(), body)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait();
                }
                Err(e) => {
                    if !ctx.quiet {
                        eprintln!("torqueloop-bridge: remote {leaf} on instance {instance}: {e:#}");
                    }
                    reply_error(&query, format!("{e:#}"));
                }
            }
            ctx.shared
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .stats
                .control_requests += 1;
            ctx.in_flight.fetch_sub(1, Ordering::SeqCst);
        });
    if spawned.is_err() {
        // The closure (and the query in it) is gone with the failed spawn; the client sees no
        // reply and says so.
        in_flight.fetch_sub(1, Ordering::SeqCst);
    }
}

fn do_switch(instance: &str, payload: &[u8]) -> anyhow::Result<(Answered, String)> {
    let q: SwitchQuery = serde_json::from_slice(payload)
        .map_err(|e| anyhow::anyhow!("not a switch request: {e}"))?;
    let (variant, req) = switch_request(&q)?;
    let until = deadline(q.timeout_s)?;
    let r = ipc::request_switch(instance, "torqueloop-bridge-switch", req, until)?;
    Ok((
        Answered::of_switch(&r),
        format!("switch to {}", variant.id()),
    ))
}

fn do_handover(
    instance: &str,
    payload: &[u8],
    period_s: f64,
) -> anyhow::Result<(Answered, String)> {
    let q: HandoverQuery = serde_json::from_slice(payload)
        .map_err(|e| anyhow::anyhow!("not a handover request: {e}"))?;
    let req = handover_request(&q, launcher_owner_token(instance)?)?;
    let until = deadline(q.timeout_s)?;
    // As the local command: the plant answers once the handover took effect or its window
    // (bounded by the limit it enforces) ran out.
    let window = q.window_cycles.min(limits::max_window_cycles(period_s));
    let answer_until = until + Duration::from_secs_f64(f64::from(window) * period_s);
    let r = ipc::request_handover(
        instance,
        "torqueloop-bridge-handover",
        req,
        until,
        answer_until,
    )?;
    Ok((
        Answered::of_handover(&r),
        format!("handover to source {}", q.to_source),
    ))
}

/// Declares the switch and handover queryables of this host.
pub fn declare(
    session: &zenoh::Session,
    ctx: &ControlContext,
) -> anyhow::Result<Vec<zenoh::query::Queryable<()>>> {
    let mut out = Vec::new();
    for leaf in keys::CONTROL_LEAVES {
        let c = ctx.clone();
        let q = session
            .declare_queryable(keys::instance_key(&ctx.host, "*", leaf))
            .callback(move |query| forward(&c, query, leaf))
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare the {leaf} queryable: {e}"))?;
        out.push(q);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_cross_the_wire_and_come_back_as_the_local_response() {
        let mut r = SwitchResponse {
            accepted: 1,
            requested_seq: 5,
            effective_seq: 6,
            latency_ns: 1234,
            dof: 2,
            bump: torqueloop_proto::padded(&[0.5, f64::NAN]),
            ..Default::default()
        };
        r.message_len = put_text(&mut r.message, "(11) warns");
        let a = Answered::of_switch(&r);
        let text = serde_json::to_string(&a).unwrap();
        let back: Answered = serde_json::from_str(&text).unwrap();
        let r2 = back.to_switch();
        assert_eq!(r2.accepted, 1);
        assert_eq!(r2.bump[0], 0.5);
        assert!(r2.bump[1].is_nan());
        assert_eq!(r2.dof, 2, "the joint count crosses too");
        assert_eq!(get_text(&r2.message, r2.message_len), "(11) warns");
        let local = torqueloop_proto::request::switch_answer("spd", "t", &r);
        let remote = torqueloop_proto::request::switch_answer("spd", "t", &r2);
        assert_eq!(local.json(), remote.json());
        assert_eq!((local.stdout, local.stderr), (remote.stdout, remote.stderr));
    }

    #[test]
    fn requests_are_checked_as_the_local_command_checks_them() {
        let q = SwitchQuery {
            variant: "nope".into(),
            set: vec![],
            at_seq: None,
            blend_cycles: 0,
            timeout_s: 1.0,
        };
        assert!(switch_request(&q).is_err());
        let q = SwitchQuery {
            variant: "spdhc".into(),
            at_seq: Some(u64::MAX),
            ..q
        };
        assert!(switch_request(&q)
            .unwrap_err()
            .to_string()
            .contains("reserved"));
        assert!(deadline(f64::NAN).is_err());
        assert!(deadline(1e30).is_err());
    }
}
