//! Handover requests, served off the hard thread: `torqueloop/<instance>/handover` (iceoryx2
//! request-response). A request becomes a [`HandoverPlan`] for the loop (a bounded channel: no
//! allocation, no lock on the loop's side); the answer waits for the loop's event. Every
//! handover and fallback is also published as a [`SwapNotice`] for the supervisor's live view.

use crate::sources::{HandoverEvent, HandoverPlan};
use iceoryx2::port::update_connections::UpdateConnections;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_proto::{
    ipc, notice_kind, put_text, HandoverRequest, HandoverResponse, SwapNotice, LAYOUT_VERSION,
};
use torqueloop_rt::monotonic_ns;

/// The worker's side of the channels to the loop.
pub struct Worker {
    /// The instance served.
    pub instance: String,
    /// The loop's period (s), to size how long an answer may take.
    pub period_s: f64,
    /// Plans → loop.
    pub to_loop: SyncSender<HandoverPlan>,
    /// Events ← loop (handovers carried out or refused, fallbacks).
    pub from_loop: Receiver<HandoverEvent>,
    /// The loop's current seq.
    pub seq: Arc<AtomicU64>,
    /// Set when the plant stops.
    pub stop: Arc<AtomicBool>,
    /// The loop's cores, to keep off.
    pub loop_cores: Vec<i64>,
}

/// The notice of `e` (`latency_ns` from the request, 0 for a fallback).
fn notice(e: &HandoverEvent, latency_ns: u64) -> SwapNotice {
    let mut n = SwapNotice {
        kind: if e.kind == "fallback" {
            notice_kind::FALLBACK
        } else {
            notice_kind::HANDOVER
        },
        requested_seq: e.requested_seq,
        effective_seq: e.effective_seq.unwrap_or(u64::MAX),
        latency_ns,
        accepted: u32::from(e.refused.is_none()),
        from_source: e.from_source,
        to_source: e.to_source,
        bump: e.bump.unwrap_or([f64::NAN; 2]),
        ..Default::default()
    };
    n.message_len = put_text(&mut n.message, e.refused.unwrap_or(""));
    n
}

impl Worker {
    /// Serves requests until `stop`.
    pub fn run(self) {
        if torqueloop_rt::host::keep_off(&self.loop_cores).is_err() {
            eprintln!("plant: no core off the loop's for the handover thread");
        }
        let ports = ipc::node(&self.instance, "torqueloop-plant-handover").and_then(|node| {
            let server = ipc::handover(&node, &self.instance)?
                .server_builder()
                .create()
                .map_err(|e| format!("cannot serve handover requests: {e:?}"))?;
            let notices = ipc::swap_events(&node, &self.instance)?
                .publisher_builder()
                .create()
                .map_err(|e| format!("cannot publish swap notices: {e:?}"))?;
            Ok((node, server, notices))
        });
        let (_node, server, notices) = match ports {
            Ok(p) => p,
            Err(e) => {
                eprintln!("plant: {e}; handover requests will not be served");
                return;
            }
        };
        let publish = |e: &HandoverEvent, latency_ns: u64| {
            let _ = ipc::publish(&notices, notice(e, latency_ns));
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
        // The loop answers within the window, or refuses at its end.
        let cycles = (at_seq - now) + u64::from(plan.window_cycles);
        let deadline =
            Instant::now() + Duration::from_secs_f64(cycles as f64 * self.period_s + 10.0);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.from_loop.recv_timeout(left) {
                Ok(e) if e.id == id => {
                    publish(&e, monotonic_ns() - received);
                    let mut r = HandoverResponse {
                        accepted: u32::from(e.refused.is_none()),
                        requested_seq: e.requested_seq,
                        effective_seq: e.effective_seq.unwrap_or(u64::MAX),
                        from_source: e.from_source,
                        to_source: e.to_source,
                        bump: e.bump.unwrap_or([f64::NAN; 2]),
                        ..Default::default()
                    };
                    r.message_len = put_text(&mut r.message, e.refused.unwrap_or(""));
                    return r;
                }
                Ok(other) => publish(&other, 0),
                Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                    return refuse("the plant did not carry it out in time (is it still running?)")
                }
            }
        }
    }
}
