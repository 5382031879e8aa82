//! Handover requests, served off the hard thread: `torqueloop/<instance>/handover` (iceoryx2
//! request-response). A request becomes a [`HandoverPlan`] for the loop (a bounded channel: no
//! allocation, no lock on the loop's side); the answer waits for the loop's event. Every
//! handover and fallback is also published as a [`SwapNotice`] for the supervisor's live view.
//!
//! A request is bounded before it reaches the loop, whoever sent it: `at_seq` at most
//! [`limits::MAX_SCHEDULE_AHEAD_S`] of cycles ahead of the plant's seq, `window_cycles` at most
//! [`limits::MAX_WINDOW_S`] of cycles, both at the configured period; a refusal names the limit.
//! Every wait here looks at the stop flag at least every [`STOP_POLL`], so the plant's join of
//! this thread never waits longer than that.

use crate::sources::{HandoverEvent, HandoverPlan};
use iceoryx2::port::update_connections::UpdateConnections;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_config::limits;
use torqueloop_cycle::JointValues;
use torqueloop_proto::{
    ipc, put_text, HandoverRequest, HandoverResponse, SwapNotice, LAYOUT_VERSION,
};
use torqueloop_rt::monotonic_ns;

/// The longest a wait of the worker goes without looking at the stop flag.
pub const STOP_POLL: Duration = Duration::from_millis(50);

/// Why `req` cannot be carried out by a plant at `now` running at `period_s`, if it cannot:
/// `at_seq` (other than `u64::MAX`, "the next cycle") more than one hour of cycles ahead, or a
/// window longer than one minute of cycles.
pub fn out_of_bounds(req: &HandoverRequest, now: u64, period_s: f64) -> Option<String> {
    let max_ahead = limits::max_schedule_ahead_cycles(period_s);
    if req.at_seq != u64::MAX && req.at_seq.saturating_sub(now) > max_ahead {
        return Some(format!(
            "at_seq {} is {} cycles ahead of the plant's seq {now}; the limit is {max_ahead} cycles ({} s at the {period_s} s period)",
            req.at_seq,
            req.at_seq - now,
            limits::MAX_SCHEDULE_AHEAD_S
        ));
    }
    let max_window = limits::max_window_cycles(period_s);
    if req.window_cycles > max_window {
        return Some(format!(
            "window_cycles {} is more than the limit of {max_window} cycles ({} s at the {period_s} s period)",
            req.window_cycles,
            limits::MAX_WINDOW_S
        ));
    }
    None
}

/// The worker's side of the channels to the loop.
pub struct Worker {
    /// The instance served.
    pub instance: String,
    /// The loop's period (s), to size how long an answer may take.
    pub period_s: f64,
    /// The arm's joints (the bumps' entries).
    pub dof: u32,
    /// Plans → loop.
    pub to_loop: SyncSender<HandoverPlan>,
    /// Events ← loop (handovers carried out or refused, fallbacks).
    pub from_loop: Receiver<HandoverEvent>,
    /// The loop's current seq.
    pub seq: Arc<AtomicU64>,
    /// Set when the plant stops.
    pub stop: Arc<AtomicBool>,
    /// A bound plant's rules for handovers (`None`: unbound, any request of the protocol).
    pub authority: Option<Authority>,
}

/// Who may ask a bound plant for a handover, and to whom.
#[derive(Debug, Clone)]
pub struct Authority {
    /// The owner token requests must carry (`RunKey::owner_token`); `None`: the plant has no
    /// run key (only expected pids), so any request that names a pid.
    pub owner_token: Option<[u8; 16]>,
    /// Where an accepted request admits its standby (source, pid) for the trust thread.
    pub admitted: crate::trust::Admissions,
}

/// Refuses a request a bound plant may not carry out: one without the instance owner's token,
/// or one that names no process for the new source.
pub fn unauthorised(req: &HandoverRequest, authority: &Authority) -> Option<String> {
    if let Some(token) = authority.owner_token {
        if req.owner_token != token {
            return Some(
                "refused: this plant is bound to a run key and the request does not carry its owner token; ask as the user who started the run (`torqueloop handover` reads the key the launcher left for the instance, or give --key-file)".into(),
            );
        }
    }
    if req.standby_pid == 0 {
        return Some(format!(
            "refused: a bound plant hands over only to a process the operator names; give the standby's pid (torqueloop handover --pid PID, the controller started with --source-id {})",
            req.to_source
        ));
    }
    None
}

/// A handover's bump as the wire carries it: the arm's joints, NaN on each where the old
/// source had not answered that seq.
fn wire_bump(bump: Option<JointValues>, dof: u32) -> (u32, [f64; torqueloop_proto::MAX_JOINTS]) {
    let mut wire = [f64::NAN; torqueloop_proto::MAX_JOINTS];
    if let Some(b) = bump {
        wire[..b.len()].copy_from_slice(&b);
    }
    (dof, wire)
}

/// The notice of `e` (`latency_ns` from the request, 0 for a fallback).
fn notice(e: &HandoverEvent, latency_ns: u64, dof: u32) -> SwapNotice {
    let mut n = SwapNotice {
        kind: e.kind.to_wire(),
        requested_seq: e.requested_seq,
        effective_seq: e.effective_seq.unwrap_or(u64::MAX),
        latency_ns,
        accepted: u32::from(e.refused.is_none()),
        from_source: e.from_source,
        to_source: e.to_source,
        dof,
        bump: wire_bump(e.bump, dof).1,
        ..Default::default()
    };
    n.message_len = put_text(
        &mut n.message,
        &e.refused.map(|r| r.to_string()).unwrap_or_default(),
    );
    n
}

impl Worker {
    /// Serves requests until `stop`. Says `started` once its server and notice publisher are
    /// open, or why they could not be (the plant then does not start: a plant that cannot hand
    /// over, or cannot tell the supervisor of a fallback, would be a silent half of itself).
    pub fn run(self, started: torqueloop_rt::helpers::Started) {
        let ports = ipc::node(&self.instance, "torqueloop-plant-handover").and_then(|node| {
            let server = ipc::server(&ipc::handover(&node, &self.instance)?)?;
            let notices = ipc::publisher(&ipc::swap_events(&node, &self.instance)?)?;
            Ok((node, server, notices))
        });
        let (_node, server, notices) = match ports {
            Ok(p) => p,
            Err(e) => {
                started.failed(format!("cannot serve handover requests: {e}"));
                return;
            }
        };
        started.ok();
        let publish = |e: &HandoverEvent, latency_ns: u64| {
            let _ = ipc::publish(&notices, notice(e, latency_ns, self.dof));
        };
        let mut next_id = 1;
        while !self.stop.load(Ordering::Relaxed) {
            while let Ok(e) = self.from_loop.try_recv() {
                publish(&e, 0);
            }
            while let Ok(Some(active)) = server.receive() {
                let req: HandoverRequest = *active;
                let received = monotonic_ns();
                let response = self.handle(&req, next_id, &publish);
                next_id += 1;
                let latency = if response.accepted == 1 {
                    monotonic_ns() - received
                } else {
                    0
                };
                let _ = active.send_copy(HandoverResponse {
                    latency_ns: latency,
                    ..response
                });
            }
            // Hands the kept notices to a supervisor that subscribed since.
            let _ = notices.update_connections();
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn handle(
        &self,
        req: &HandoverRequest,
        id: u64,
        publish: &dyn Fn(&HandoverEvent, u64),
    ) -> HandoverResponse {
        if let Some(why) = self.authority.as_ref().and_then(|a| unauthorised(req, a)) {
            let mut r = HandoverResponse {
                to_source: req.to_source,
                ..Default::default()
            };
            r.message_len = put_text(&mut r.message, &why);
            return r;
        }
        let r = self.carry_out(req, id, publish);
        if r.accepted == 0 {
            // A refused handover admits nobody: its standby is never applied, not even by a
            // later fallback.
            if let Some(authority) = &self.authority {
                let mut admitted = authority.admitted.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(i) = admitted
                    .iter()
                    .rposition(|&a| a == (req.to_source, req.standby_pid))
                {
                    admitted.remove(i);
                }
            }
        }
        r
    }

    fn carry_out(
        &self,
        req: &HandoverRequest,
        id: u64,
        publish: &dyn Fn(&HandoverEvent, u64),
    ) -> HandoverResponse {
        let refuse = |why: &str| {
            let mut r = HandoverResponse {
                to_source: req.to_source,
                ..Default::default()
            };
            r.message_len = put_text(&mut r.message, why);
            r
        };
        if req.layout_version != LAYOUT_VERSION {
            return refuse(&format!(
                "request layout version {} is not {LAYOUT_VERSION}",
                req.layout_version
            ));
        }
        let received = monotonic_ns();
        let now = self.seq.load(Ordering::Relaxed);
        if let Some(why) = out_of_bounds(req, now, self.period_s) {
            return refuse(&why);
        }
        if let Some(authority) = &self.authority {
            // The standby's board is applied only once the trust thread sees this process
            // write it; until then its commands prove its valid run but are never applied.
            authority
                .admitted
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((req.to_source, req.standby_pid));
        }
        let at_seq = if req.at_seq == u64::MAX {
            now + 1
        } else {
            req.at_seq.max(now + 1)
        };
        let plan = HandoverPlan {
            id,
            to_source: req.to_source,
            at_seq,
            window_cycles: req.window_cycles.max(1),
            requested_seq: at_seq,
        };
        match self.to_loop.try_send(plan) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => return refuse(crate::sources::REFUSED_IN_PROGRESS),
            Err(TrySendError::Disconnected(_)) => return refuse("the plant is stopping"),
        }
        // The loop answers within the window, or refuses at its end (both bounded above, so
        // this is at most an hour and a minute of loop time, plus a margin).
        let cycles = (at_seq - now).saturating_add(u64::from(plan.window_cycles));
        let wait_s = (cycles as f64 * self.period_s + 10.0).min(2.0 * limits::MAX_SCHEDULE_AHEAD_S);
        let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return refuse("the plant is stopping");
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return refuse("the plant did not carry it out in time (is it still running?)");
            }
            match self.from_loop.recv_timeout(left.min(STOP_POLL)) {
                Ok(e) if e.id == id => {
                    publish(&e, monotonic_ns() - received);
                    let mut r = HandoverResponse {
                        accepted: u32::from(e.refused.is_none()),
                        requested_seq: e.requested_seq,
                        effective_seq: e.effective_seq.unwrap_or(u64::MAX),
                        from_source: e.from_source,
                        to_source: e.to_source,
                        dof: self.dof,
                        bump: wire_bump(e.bump, self.dof).1,
                        ..Default::default()
                    };
                    r.message_len = put_text(
                        &mut r.message,
                        &e.refused.map(|r| r.to_string()).unwrap_or_default(),
                    );
                    return r;
                }
                Ok(other) => publish(&other, 0),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return refuse("the plant is stopping"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(at_seq: u64, window_cycles: u32) -> HandoverRequest {
        HandoverRequest {
            layout_version: LAYOUT_VERSION,
            to_source: 2,
            at_seq,
            window_cycles,
            ..Default::default()
        }
    }

    #[test]
    fn requests_past_the_limits_are_refused_naming_the_limit() {
        let period = 0.0025;
        let why = out_of_bounds(&req(u64::MAX, u32::MAX), 100, period).unwrap();
        assert!(
            why.contains("window_cycles 4294967295") && why.contains("limit of 24000 cycles"),
            "{why}"
        );
        let why = out_of_bounds(&req(u64::MAX - 1, 400), 100, period).unwrap();
        assert!(
            why.contains("at_seq 18446744073709551614") && why.contains("limit is 1440000 cycles"),
            "{why}"
        );
        assert!(out_of_bounds(&req(100 + 1_440_000, 24_000), 100, period).is_none());
        assert!(out_of_bounds(&req(101 + 1_440_000, 400), 100, period).is_some());
        assert!(
            out_of_bounds(&req(u64::MAX, 400), 100, period).is_none(),
            "next cycle"
        );
        assert!(
            out_of_bounds(&req(3, 400), 100, period).is_none(),
            "in the past: next cycle"
        );
    }
}
