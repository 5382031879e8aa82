//! Which iceoryx2 port may speak for which command source: the plant binds each source id to
//! the publisher that first sent a well-formed command for it in this run, and refuses that id
//! from any other publisher (`reject_reason::IMPOSTOR`), and any other id from that publisher.
//!
//! A binding ends when its publisher is gone from the command service (a controller that
//! stopped, or died and was cleaned up by iceoryx2's dead-node detection): the next claimant
//! binds the id. The hard thread learns that from [`LivePorts`], a snapshot of the service's
//! publishers that a helper thread takes every [`WATCH_PERIOD`] (see [`watch`]); it reads a few
//! atomics, and only when a port claims an id bound to another one.
//!
//! [`Bindings`] is pure state: a fixed array, no allocation, no lock, no I/O.

use iceoryx2::prelude::PortFactory as _;
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use torqueloop_rt::helpers::{HelperError, Helpers, StopFlag};

/// Bindings kept (the command service allows 4 publishers; dead bindings are reused).
pub const BINDING_SLOTS: usize = 8;
/// Publishers a [`LivePorts`] snapshot holds; more mark it incomplete (nothing counts as gone).
pub const LIVE_SLOTS: usize = 16;
/// How often [`watch`] lists the command service's publishers.
pub const WATCH_PERIOD: Duration = Duration::from_millis(50);

/// Another port claiming a bound id stops being an impostor suspect after this long without a
/// claim; its next claim starts a new check.
pub const CONFLICT_GAP_NS: u64 = 200_000_000;

/// One source id bound to one port.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Binding {
    source: u32,
    port: u128,
    /// CLOCK_MONOTONIC when it was bound: only a snapshot taken later can show the port gone.
    bound_ns: u64,
    /// (first, last) CLOCK_MONOTONIC of the current run of claims from other ports.
    conflict: Option<(u64, u64)>,
}

/// What [`Bindings::admit`] decided about a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Its port may speak for its source: judge it.
    Admit,
    /// Its source is bound to another port that is still on the service (listed after this
    /// claim began), or its port is bound to another source: refused as `IMPOSTOR`.
    Impostor,
    /// Its source is bound to another port that may have gone (a restarted controller, before
    /// the next snapshot of the publishers): not applied, not refused; the next snapshot
    /// decides.
    Unverified,
    /// It came from a board whose writer is not a process the plant is bound to
    /// (`crate::trust`): refused as `UNBOUND`, never applied.
    Unbound,
}

/// Whether a port is still on the service, as far as the plant knows.
pub trait PortLiveness {
    /// The latest complete, consistent snapshot of the service's publishers: when it was taken
    /// and whether it lists `port`; `None` if there is none (yet, or being written).
    fn lookup(&self, port: u128) -> Option<(u64, bool)>;

    /// `true` only if the port is known to be gone: a complete snapshot taken after `since_ns`
    /// lacks it.
    fn gone(&self, port: u128, since_ns: u64) -> bool {
        self.lookup(port)
            .is_some_and(|(taken, listed)| taken > since_ns && !listed)
    }
}

/// The source ↔ port bindings of a run.
#[derive(Debug, Clone, Default)]
pub struct Bindings {
    slots: [Option<Binding>; BINDING_SLOTS],
}

impl Bindings {
    /// No bindings.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a command claiming `source` from `port` at `now_ns` may be judged.
    ///
    /// * `source` bound to `port`: [`Verdict::Admit`].
    /// * `source` bound to another port: if that port is gone the binding ends (and the claim
    ///   goes on below); if a snapshot taken after this run of claims began still lists it,
    ///   [`Verdict::Impostor`]; before such a snapshot, [`Verdict::Unverified`].
    /// * `port` bound to another source: [`Verdict::Impostor`] (one source per port).
    /// * Neither bound: [`Verdict::Admit`]; if `claims` (a well-formed command: right layout,
    ///   finite u) the pair is bound. If every slot holds a live binding: impostor.
    pub fn admit(
        &mut self,
        source: u32,
        port: u128,
        claims: bool,
        live: &impl PortLiveness,
        now_ns: u64,
    ) -> Verdict {
        let by_source = self
            .slots
            .iter()
            .position(|b| b.is_some_and(|b| b.source == source));
        if let Some(i) = by_source {
            let Some(b) = self.slots[i].as_mut() else {
                unreachable!()
            };
            if b.port == port {
                return Verdict::Admit;
            }
            let first = match b.conflict {
                Some((first, last)) if now_ns.saturating_sub(last) <= CONFLICT_GAP_NS => first,
                _ => now_ns,
            };
            b.conflict = Some((first, now_ns));
            match live.lookup(b.port) {
                Some((taken, false)) if taken > b.bound_ns => self.slots[i] = None,
                Some((taken, true)) if taken > first => return Verdict::Impostor,
                _ => return Verdict::Unverified,
            }
        }
        if self.slots.iter().flatten().any(|b| b.port == port) {
            return Verdict::Impostor;
        }
        if !claims {
            return Verdict::Admit;
        }
        let free = self.slots.iter().position(Option::is_none).or_else(|| {
            self.slots
                .iter()
                .position(|b| b.is_some_and(|b| live.gone(b.port, b.bound_ns)))
        });
        match free {
            Some(i) => {
                self.slots[i] = Some(Binding {
                    source,
                    port,
                    bound_ns: now_ns,
                    conflict: None,
                });
                Verdict::Admit
            }
            None => Verdict::Impostor,
        }
    }

    /// The port `source` is bound to, if any.
    pub fn port_of(&self, source: u32) -> Option<u128> {
        self.slots
            .iter()
            .flatten()
            .find(|b| b.source == source)
            .map(|b| b.port)
    }
}

/// The publishers of the command service as last listed, written by one thread ([`watch`]) and
/// read by the hard thread without a lock (a sequence lock over atomics: a reader that sees a
/// write in progress, or one that happened while it read, treats the snapshot as unknown).
#[derive(Debug)]
pub struct LivePorts {
    /// Even: stable; odd: being written.
    generation: AtomicU64,
    /// CLOCK_MONOTONIC just before the listing began; 0: none yet.
    taken_ns: AtomicU64,
    /// Ports in the snapshot; more than [`LIVE_SLOTS`]: incomplete.
    count: AtomicU64,
    ports: [[AtomicU64; 2]; LIVE_SLOTS],
}

impl Default for LivePorts {
    fn default() -> Self {
        Self {
            generation: AtomicU64::new(0),
            taken_ns: AtomicU64::new(0),
            count: AtomicU64::new(0),
            ports: std::array::from_fn(|_| [AtomicU64::new(0), AtomicU64::new(0)]),
        }
    }
}

impl LivePorts {
    /// No snapshot yet: no port counts as gone.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores a snapshot: `ports` listed after `taken_ns`. One writer only.
    pub fn publish(&self, taken_ns: u64, ports: &[u128]) {
        let g = self.generation.load(Ordering::Relaxed);
        self.generation.store(g.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        self.taken_ns.store(taken_ns, Ordering::Relaxed);
        self.count.store(ports.len() as u64, Ordering::Relaxed);
        for (slot, &p) in self.ports.iter().zip(ports) {
            slot[0].store(p as u64, Ordering::Relaxed);
            slot[1].store((p >> 64) as u64, Ordering::Relaxed);
        }
        self.generation.store(g.wrapping_add(2), Ordering::Release);
    }
}

impl PortLiveness for LivePorts {
    fn lookup(&self, port: u128) -> Option<(u64, bool)> {
        let g1 = self.generation.load(Ordering::Acquire);
        if g1 % 2 == 1 {
            return None;
        }
        let taken_ns = self.taken_ns.load(Ordering::Relaxed);
        let count = self.count.load(Ordering::Relaxed);
        let mut present = false;
        if count as usize <= LIVE_SLOTS {
            for slot in &self.ports[..count as usize] {
                let p = u128::from(slot[0].load(Ordering::Relaxed))
                    | (u128::from(slot[1].load(Ordering::Relaxed)) << 64);
                present |= p == port;
            }
        }
        fence(Ordering::Acquire);
        let consistent = self.generation.load(Ordering::Relaxed) == g1;
        (consistent && taken_ns > 0 && count as usize <= LIVE_SLOTS).then_some((taken_ns, present))
    }
}

/// Lists the command service's publishers into `live` every [`WATCH_PERIOD`] until `stop`,
/// first removing the resources of dead nodes (iceoryx2's dead-node detection: a killed
/// controller's publisher leaves the service), from a helper thread of its own.
pub fn watch(instance: &str, live: &LivePorts, stop: &StopFlag) {
    let ports = torqueloop_proto::ipc::node(instance, "torqueloop-plant-ports").and_then(|node| {
        let command = torqueloop_proto::ipc::command(&node, instance)?;
        Ok((node, command))
    });
    let (node, command) = match ports {
        Ok(p) => p,
        Err(e) => {
            torqueloop_rt::say!(
                "plant: {e}; a source bound to a controller that went away stays bound"
            );
            return;
        }
    };
    let mut listed = [0u128; LIVE_SLOTS + 1];
    while !stop.requested() {
        let _ = node.try_cleanup_dead_nodes();
        let taken_ns = torqueloop_rt::monotonic_ns();
        let mut n = 0;
        command.dynamic_config().list_publishers(|p| {
            if n < listed.len() {
                listed[n] = p.publisher_id.value();
            }
            n += 1;
            iceoryx2::prelude::CallbackProgression::Continue
        });
        if n > LIVE_SLOTS {
            // Incomplete: nothing may count as gone.
            live.publish(taken_ns, &listed);
        } else {
            live.publish(taken_ns, &listed[..n]);
        }
        std::thread::sleep(WATCH_PERIOD);
    }
}

/// Starts the `ports` helper among the plant's `helpers`; returns what it keeps up to date.
pub fn spawn_watch(helpers: &mut Helpers, instance: &str) -> Result<Arc<LivePorts>, HelperError> {
    let live = Arc::new(LivePorts::new());
    helpers.spawn("ports", {
        let (live, instance) = (live.clone(), instance.to_owned());
        move |stop| watch(&instance, &live, &stop)
    })?;
    Ok(live)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;
    use Verdict::{Admit, Impostor, Unverified};

    const P1: u128 = 0x1111_0000_0000_0000_0000_0000_0000_0001;
    const P2: u128 = 0x2222_0000_0000_0000_0000_0000_0000_0002;
    const P3: u128 = 3;

    #[test]
    fn the_first_port_to_claim_a_source_keeps_it_and_others_are_impostors() {
        let live = LivePorts::new();
        let mut b = Bindings::new();
        assert_eq!(b.admit(1, P1, true, &live, 10), Admit);
        assert_eq!(b.port_of(1), Some(P1));
        assert_eq!(b.admit(1, P1, true, &live, 11), Admit, "its own port");
        // Listed after the other port's claim began: an impostor, malformed or not.
        assert_eq!(
            b.admit(1, P2, true, &live, 12),
            Unverified,
            "no snapshot yet"
        );
        live.publish(13, &[P1, P2]);
        assert_eq!(b.admit(1, P2, true, &live, 14), Impostor);
        assert_eq!(b.admit(1, P2, false, &live, 15), Impostor);
        assert_eq!(b.port_of(1), Some(P1));
        // A second source from its own port binds; the bound port cannot take another id.
        assert_eq!(b.admit(2, P2, true, &live, 16), Admit);
        assert_eq!(
            b.admit(3, P1, true, &live, 17),
            Impostor,
            "one source per port"
        );
        assert_eq!(b.port_of(3), None);
    }

    #[test]
    fn a_malformed_command_does_not_claim_a_source() {
        let live = LivePorts::new();
        let mut b = Bindings::new();
        assert_eq!(b.admit(1, P3, false, &live, 1), Admit, "judged, not bound");
        assert_eq!(b.port_of(1), None);
        assert_eq!(b.admit(1, P1, true, &live, 2), Admit);
        assert_eq!(b.port_of(1), Some(P1));
    }

    #[test]
    fn a_source_is_freed_only_by_a_snapshot_taken_after_its_binding_that_lacks_the_port() {
        let live = LivePorts::new();
        let mut b = Bindings::new();
        assert_eq!(b.admit(1, P1, true, &live, 100), Admit);
        // No snapshot yet, or one from before the binding: the old port may be alive.
        assert_eq!(b.admit(1, P2, true, &live, 150), Unverified);
        live.publish(90, &[]);
        assert_eq!(b.admit(1, P2, true, &live, 151), Unverified);
        // Listed after the binding but before the claims began: not yet decided.
        live.publish(120, &[P2, P1]);
        assert_eq!(b.admit(1, P2, true, &live, 152), Unverified);
        // Gone: the next claimant binds it.
        live.publish(300, &[P2]);
        assert_eq!(b.admit(1, P2, true, &live, 350), Admit);
        assert_eq!(b.port_of(1), Some(P2));
        assert_eq!(b.admit(1, P1, true, &live, 360), Unverified);
        live.publish(400, &[P2]);
        assert_eq!(b.admit(1, P1, true, &live, 410), Impostor);
    }

    #[test]
    fn a_new_run_of_claims_after_a_pause_is_checked_afresh() {
        // A rogue claimed source 1 once and was found out; much later the controller dies and
        // is restarted: the restarted one is not taken for the old rogue.
        let live = LivePorts::new();
        let mut b = Bindings::new();
        assert_eq!(b.admit(1, P1, true, &live, 1_000), Admit);
        assert_eq!(b.admit(1, P3, true, &live, 2_000), Unverified);
        live.publish(3_000, &[P1, P3]);
        assert_eq!(b.admit(1, P3, true, &live, 4_000), Impostor);
        let later = 4_000 + CONFLICT_GAP_NS + 1;
        assert_eq!(b.admit(1, P2, true, &live, later), Unverified);
        live.publish(later + 1, &[P2, P3]);
        assert_eq!(b.admit(1, P2, true, &live, later + 2), Admit);
        assert_eq!(b.port_of(1), Some(P2));
    }

    #[test]
    fn an_incomplete_snapshot_frees_nothing() {
        let live = LivePorts::new();
        let mut b = Bindings::new();
        assert_eq!(b.admit(1, P1, true, &live, 1), Admit);
        let many: Vec<u128> = (100..100 + LIVE_SLOTS as u128 + 1).collect();
        live.publish(10, &many);
        assert!(!live.gone(P1, 1));
        assert_eq!(live.lookup(P1), None);
        assert_eq!(b.admit(1, P2, true, &live, 11), Unverified);
    }

    #[test]
    fn a_full_table_reuses_dead_bindings_and_refuses_while_all_are_live() {
        let live = LivePorts::new();
        let mut b = Bindings::new();
        for i in 0..BINDING_SLOTS as u32 {
            assert_eq!(b.admit(i, u128::from(i) + 1000, true, &live, 5), Admit);
        }
        assert_eq!(b.admit(99, 9999, true, &live, 6), Impostor, "no room");
        // Every port but source 3's still listed.
        let listed: Vec<u128> = (0..BINDING_SLOTS as u128)
            .filter(|&i| i != 3)
            .map(|i| i + 1000)
            .collect();
        live.publish(7, &listed);
        assert_eq!(b.admit(99, 9999, true, &live, 8), Admit);
        assert_eq!((b.port_of(99), b.port_of(3)), (Some(9999), None));
    }

    #[test]
    fn ports_round_trip_through_the_snapshot_in_both_halves() {
        let live = LivePorts::new();
        assert_eq!(live.lookup(P1), None, "no snapshot yet");
        live.publish(5, &[P1, P2]);
        assert!(!live.gone(P1, 4) && !live.gone(P2, 4));
        assert!(live.gone(P1 ^ 1, 4), "the low half counts");
        assert!(live.gone(P1 ^ (1 << 100), 4), "the high half counts");
        assert!(!live.gone(P3, 5), "not after the binding");
    }

    #[test]
    fn a_reader_never_sees_a_torn_snapshot() {
        // The writer alternates two snapshots; any consistent read finds P1 in both.
        let live = Arc::new(LivePorts::new());
        live.publish(1, &[P1]);
        let stop = Arc::new(AtomicBool::new(false));
        let writer = std::thread::spawn({
            let (live, stop) = (live.clone(), stop.clone());
            move || {
                let mut t = 10;
                while !stop.load(Ordering::Relaxed) {
                    live.publish(t, &[P1, P2, P3]);
                    live.publish(t + 1, &[P3, P2, P1]);
                    t += 2;
                }
            }
        });
        for _ in 0..200_000 {
            if let Some((_, listed)) = live.lookup(P1) {
                assert!(listed);
            }
        }
        stop.store(true, Ordering::Relaxed);
        writer.join().unwrap();
    }
}
