//! Swap requests, served off the hard thread: `torqueloop/<instance>/switch` (iceoryx2
//! request-response). A request is parsed, its law built and checked against the paper's
//! conditions here; only a ready law crosses to the hard thread (a bounded channel, no
//! allocation, no lock on that side), and the answer waits for the swap's record to come back.
//!
//! A request is bounded before anything is built, whoever sent it: `at_seq` at most
//! [`limits::MAX_SCHEDULE_AHEAD_S`] of cycles ahead of the controller's seq, `blend_cycles` at
//! most [`limits::MAX_BLEND_CYCLES`]; a refusal names the limit. Every wait here looks at the
//! stop flag at least every [`STOP_POLL`], so the controller's join of this thread never waits
//! longer than that.

use iceoryx2::port::update_connections::UpdateConnections;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_config::{limits, Config, VariantId};
use torqueloop_control::Variant;
use torqueloop_cycle::swap::{PendingSwap, SwapEvent};
use torqueloop_cycle::ControllerCore;
use torqueloop_proto::{
    get_text, ipc, notice_kind, put_text, SwapNotice, SwitchRequest, SwitchResponse, LAYOUT_VERSION,
};
use torqueloop_rt::monotonic_ns;

/// The longest a wait of the worker goes without looking at the stop flag.
pub const STOP_POLL: Duration = Duration::from_millis(50);

/// Why `req` cannot be carried out by a controller at `now` running at `period_s`, if it
/// cannot: `at_seq` (other than `u64::MAX`, "the next cycle") more than one hour of cycles
/// ahead, or a blend longer than [`limits::MAX_BLEND_CYCLES`].
pub fn out_of_bounds(req: &SwitchRequest, now: u64, period_s: f64) -> Option<String> {
    let max_ahead = limits::max_schedule_ahead_cycles(period_s);
    if req.at_seq != u64::MAX && req.at_seq.saturating_sub(now) > max_ahead {
        return Some(format!(
            "at_seq {} is {} cycles ahead of the controller's seq {now}; the limit is {max_ahead} cycles ({} s at the {period_s} s period)",
            req.at_seq,
            req.at_seq - now,
            limits::MAX_SCHEDULE_AHEAD_S
        ));
    }
    if req.blend_cycles > limits::MAX_BLEND_CYCLES {
        return Some(format!(
            "blend_cycles {} is more than the limit of {} cycles",
            req.blend_cycles,
            limits::MAX_BLEND_CYCLES
        ));
    }
    None
}

/// Request ids start here (schedule entries use their index).
pub const REQUEST_ID: u64 = 1 << 32;

/// [`Worker::active`] before the first cycle record: no plant seen yet.
pub const ACTIVE_UNKNOWN: u32 = u32::MAX;

/// A swap request refused (controller.json's `refused_swaps` lists them as they are).
pub use torqueloop_report::artifacts::RefusedSwapRow as RefusedSwap;

/// The worker's side of the hand-over.
pub struct Worker {
    /// The configuration the controller runs (swaps change its `[controller]`).
    pub cfg: Config,
    /// Its arm, resolved once: every new law is built on it.
    pub rig: torqueloop_cycle::Rig,
    /// Ready laws → hard thread.
    pub to_loop: SyncSender<PendingSwap>,
    /// Swap records ← hard thread.
    pub from_loop: Receiver<SwapEvent>,
    /// The hard thread's current seq.
    pub seq: Arc<AtomicU64>,
    /// Set when the controller stops.
    pub stop: Arc<AtomicBool>,
    /// This controller's source id.
    pub source_id: u32,
    /// The plant's active source as the last sample named it ([`ACTIVE_UNKNOWN`] before the
    /// first), stored by the hard thread.
    pub active: Arc<AtomicU32>,
    /// Started as a standby: until a sample names the active source, it is not this one.
    pub standby: bool,
    /// controller.json, kept current from here (`--out`).
    pub journal: Option<crate::journal::Journal>,
    /// Commands the hard thread has sent, for the journal.
    pub cycles: Arc<AtomicU64>,
}

/// The notice of a swap carried out by `source` (`latency_ns` from the request, 0 for a
/// scheduled swap). Its message is the law it replaced, then the new law's `--set` overrides a
/// line each, and its blend: what a replay needs to swap the same way at the same seq.
fn notice(e: &SwapEvent, source: u32, latency_ns: u64, overrides: &str) -> SwapNotice {
    let mut n = SwapNotice {
        kind: notice_kind::SWAP,
        requested_seq: e.requested_seq,
        effective_seq: e.effective_seq,
        latency_ns,
        variant: Variant::from_id(e.variant).map_or(u32::MAX, |v| u32::from(v.wire_id())),
        accepted: 1,
        from_source: source,
        to_source: source,
        dof: e.bump.len() as u32,
        bump: torqueloop_proto::padded(&e.bump),
        blend_cycles: e.blend_cycles,
        ..Default::default()
    };
    let message = if overrides.is_empty() {
        e.from.to_owned()
    } else {
        format!("{}\n{overrides}", e.from)
    };
    n.message_len = put_text(&mut n.message, &message);
    n
}

/// A request's `--set` overrides, one per line, trimmed, blank lines dropped.
fn normalized_overrides(text: &str) -> Vec<String> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect()
}

fn respond(
    accepted: bool,
    message: &str,
    event: Option<&SwapEvent>,
    latency_ns: u64,
) -> SwitchResponse {
    let mut r = SwitchResponse {
        layout_version: LAYOUT_VERSION,
        accepted: u32::from(accepted),
        latency_ns,
        ..Default::default()
    };
    if let Some(e) = event {
        r.requested_seq = e.requested_seq;
        r.effective_seq = e.effective_seq;
        r.dof = e.bump.len() as u32;
        r.bump = torqueloop_proto::padded(&e.bump);
    }
    r.message_len = put_text(&mut r.message, message);
    r
}

impl Worker {
    /// Serves requests until `stop`; returns the refused ones (the first
    /// [`crate::journal::MAX_LISTED`]). Says `started` once its server and notice publisher
    /// are open, or why they could not be (the controller then does not start: a controller
    /// nobody can swap would be a silent half of what was asked for).
    pub fn run(mut self, started: torqueloop_rt::helpers::Started) -> Vec<RefusedSwap> {
        let journal = std::cell::RefCell::new(self.journal.take());
        let instance = self.cfg.ipc.instance.clone();
        let mut refused = Vec::new();
        let ports = ipc::node(&instance, "torqueloop-controller-switch").and_then(|node| {
            let server = ipc::server(&ipc::switch(&node, &instance)?)?;
            let notices = ipc::publisher(&ipc::swap_events(&node, &instance)?)?;
            Ok((node, server, notices))
        });
        let (_node, server, notices) = match ports {
            Ok(p) => p,
            Err(e) => {
                started.failed(format!("cannot serve swap requests: {e}"));
                return refused;
            }
        };
        started.ok();
        // The overrides of the request being served (its id and text), for its notice.
        let serving = std::cell::RefCell::new((u64::MAX, String::new()));
        let publish = |e: &SwapEvent, latency_ns: u64| {
            let overrides = match usize::try_from(e.id)
                .ok()
                .and_then(|i| self.cfg.swap.get(i))
            {
                Some(entry) if e.id < REQUEST_ID => entry.set.join("\n"),
                _ => {
                    let serving = serving.borrow();
                    if serving.0 == e.id {
                        serving.1.clone()
                    } else {
                        String::new()
                    }
                }
            };
            let _ = ipc::publish(&notices, notice(e, self.source_id, latency_ns, &overrides));
            if let Some(j) = journal.borrow_mut().as_mut() {
                j.swap(e);
            }
        };
        let mut next_id = REQUEST_ID;
        let mut told_standby = false;
        while !self.stop.load(Ordering::Relaxed) {
            while let Ok(e) = self.from_loop.try_recv() {
                publish(&e, 0);
            }
            while let Ok(Some(active)) = server.receive() {
                // Requests go to every controller of the instance; the active one answers.
                let active_source = self.active.load(Ordering::Relaxed);
                let serves = if active_source == ACTIVE_UNKNOWN {
                    !self.standby
                } else {
                    active_source == self.source_id
                };
                if !serves {
                    if !told_standby {
                        torqueloop_rt::say!(
                            "controller: source {} is not the active one: swap requests are left to it",
                            self.source_id
                        );
                        told_standby = true;
                    }
                    continue;
                }
                let req: SwitchRequest = *active;
                let received = monotonic_ns();
                *serving.borrow_mut() = (
                    next_id,
                    normalized_overrides(&get_text(&req.overrides, req.overrides_len)).join("\n"),
                );
                let (accepted, message, event) = self.handle(&req, next_id, &publish);
                next_id += 1;
                if !accepted {
                    let variant = u8::try_from(req.variant)
                        .ok()
                        .and_then(Variant::from_wire_id)
                        .map_or(format!("#{}", req.variant), |v| v.id().to_owned());
                    let mut n = SwapNotice {
                        kind: notice_kind::SWAP,
                        requested_seq: self.seq.load(Ordering::Relaxed),
                        variant: req.variant,
                        from_source: self.source_id,
                        to_source: self.source_id,
                        ..Default::default()
                    };
                    n.message_len = put_text(&mut n.message, &message);
                    let _ = ipc::publish(&notices, n);
                    let r = RefusedSwap {
                        variant,
                        requested_seq: n.requested_seq,
                        refused: message.clone(),
                    };
                    if let Some(j) = journal.borrow_mut().as_mut() {
                        j.refused(&r);
                    }
                    if refused.len() < crate::journal::MAX_LISTED {
                        refused.push(r);
                    }
                }
                let latency = event.map_or(0, |_| monotonic_ns() - received);
                if let Some(e) = &event {
                    publish(e, latency);
                }
                let _ = active.send_copy(respond(accepted, &message, event.as_ref(), latency));
            }
            // Hands the kept notices to a supervisor that subscribed since.
            let _ = notices.update_connections();
            if let Some(j) = journal.borrow_mut().as_mut() {
                j.tick(self.cycles.load(Ordering::Relaxed));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        refused
    }

    fn handle(
        &self,
        req: &SwitchRequest,
        id: u64,
        publish: &dyn Fn(&SwapEvent, u64),
    ) -> (bool, String, Option<SwapEvent>) {
        if req.layout_version != LAYOUT_VERSION {
            return (
                false,
                format!(
                    "request layout version {} is not {LAYOUT_VERSION}",
                    req.layout_version
                ),
                None,
            );
        }
        let period = self.cfg.r#loop.period_s;
        if let Some(why) = out_of_bounds(req, self.seq.load(Ordering::Relaxed), period) {
            return (false, why, None);
        }
        let Some(variant) = u8::try_from(req.variant)
            .ok()
            .and_then(Variant::from_wire_id)
        else {
            return (false, format!("unknown variant #{}", req.variant), None);
        };
        let overrides = normalized_overrides(&get_text(&req.overrides, req.overrides_len));
        let swap_cfg = match self.cfg.for_swap(VariantId::from(variant), &overrides) {
            Ok(c) => c,
            Err(e) => return (false, e.to_string(), None),
        };
        let core = match ControllerCore::new(&swap_cfg, &self.rig) {
            Ok(c) => c,
            Err(e) => return (false, e.to_string(), None),
        };
        let warnings: Vec<String> = core
            .conditions()
            .warnings()
            .map(|w| format!("warning: {w}"))
            .collect();
        let at_seq = (req.at_seq != u64::MAX).then_some(req.at_seq);
        // Counted from the first cycle after the request reached the controller.
        let requested_seq = at_seq.unwrap_or(self.seq.load(Ordering::Relaxed) + 1);
        let mut pending = PendingSwap {
            id,
            law: *core.law(),
            at_seq,
            blend_cycles: req.blend_cycles,
            requested_seq: Some(requested_seq),
        };
        let give_up = Instant::now() + Duration::from_secs(5);
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return (false, "the controller is stopping".into(), None);
            }
            match self.to_loop.try_send(pending) {
                Ok(()) => break,
                Err(TrySendError::Full(p)) if Instant::now() < give_up => {
                    pending = p;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(_) => return (false, "another swap is in progress; try again".into(), None),
            }
        }
        // Wait for the loop to carry it out: at the next cycle, or at `at_seq` (at most an hour
        // of loop time ahead, checked above).
        let ahead = at_seq.map_or(0, |s| s.saturating_sub(self.seq.load(Ordering::Relaxed)));
        let wait_s = (ahead as f64 * period + 10.0).min(2.0 * limits::MAX_SCHEDULE_AHEAD_S);
        let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return (false, "the controller is stopping".into(), None);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return (
                    false,
                    "accepted but not carried out in time (is the plant running?)".into(),
                    None,
                );
            }
            match self.from_loop.recv_timeout(left.min(STOP_POLL)) {
                Ok(e) if e.id == id => return (true, warnings.join("\n"), Some(e)),
                Ok(other) => publish(&other, 0),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return (false, "the controller is stopping".into(), None)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_past_the_limits_are_refused_naming_the_limit() {
        let req = |at_seq, blend_cycles| SwitchRequest {
            layout_version: LAYOUT_VERSION,
            at_seq,
            blend_cycles,
            ..Default::default()
        };
        let why = out_of_bounds(&req(u64::MAX - 1, 0), 50, 0.0025).unwrap();
        assert!(
            why.contains("at_seq 18446744073709551614") && why.contains("limit is 1440000 cycles"),
            "{why}"
        );
        let why = out_of_bounds(&req(u64::MAX, u32::MAX), 50, 0.0025).unwrap();
        assert!(why.contains("limit of 100000 cycles"), "{why}");
        assert!(out_of_bounds(&req(50 + 1_440_000, 100_000), 50, 0.0025).is_none());
        assert!(out_of_bounds(&req(51 + 1_440_000, 0), 50, 0.0025).is_some());
        assert!(
            out_of_bounds(&req(u64::MAX, 0), 50, 0.0025).is_none(),
            "next cycle"
        );
    }
}
