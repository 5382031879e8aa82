//! Which controller's command the plant applies: the active source, a handover to a standby
//! at a named seq, and the fallback to the backup (the source a handover replaced) when the
//! active one misses its deadline.
//!
//! Pure state, no I/O: the loop asks [`Sources::wanted`] which sources to collect this cycle,
//! gathers their commands until the deadline, and lets [`Sources::decide`] pick. Nothing here
//! allocates.

use torqueloop_proto::{command_flags, TorqueCommand};

/// A handover asked for, waiting for its cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandoverPlan {
    /// Echoed in the event.
    pub id: u64,
    /// The source to make active.
    pub to_source: u32,
    /// The first seq the new source may be applied at.
    pub at_seq: u64,
    /// Cycles from `at_seq` to wait for a valid command of the new source before refusing.
    pub window_cycles: u32,
    /// The seq the request reached the plant at (for the latency).
    pub requested_seq: u64,
}

/// What happened to a handover, or a fallback.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HandoverEvent {
    /// The plan's id (0 for a fallback).
    pub id: u64,
    /// `handover` or `fallback`.
    pub kind: &'static str,
    /// The source that was active.
    pub from_source: u32,
    /// The source asked for (handover) or fallen back to (fallback).
    pub to_source: u32,
    /// The seq it was requested for (a fallback: the seq of the miss).
    pub requested_seq: u64,
    /// The first seq whose applied command came from `to_source`; `None` if refused.
    pub effective_seq: Option<u64>,
    /// effective − requested.
    pub latency_cycles: Option<u64>,
    /// |u_new − u_old| per joint on the effective cycle; `None` where the old source had not
    /// answered that seq.
    pub bump: Option<[f64; 2]>,
    /// Why it was refused; `None`: carried out.
    pub refused: Option<&'static str>,
}

/// Which commands the loop collects this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wanted {
    /// The source whose valid command is applied (and ends the wait).
    pub primary: u32,
    /// The source whose valid command is kept as the alternative, if any.
    pub secondary: Option<u32>,
    /// Wait for both (the handover cycle, to measure the bump), not just the primary.
    pub both: bool,
}

/// Sources heard from that the plant remembers (the oldest is forgotten first).
const HEARD_SLOTS: usize = 8;
/// A source counts as present if it sent a command within this many cycles.
pub const PRESENT_CYCLES: u64 = 1000;

/// The plant's sources.
#[derive(Debug, Clone)]
pub struct Sources {
    active: u32,
    backup: Option<u32>,
    plan: Option<HandoverPlan>,
    /// (source, the plant's seq when its last command arrived).
    heard: [(u32, u64); HEARD_SLOTS],
}

/// Why [`Sources::offer`] refused a plan.
pub const REFUSED_IN_PROGRESS: &str = "another handover is in progress; try again";
/// The source asked for is already the active one.
pub const REFUSED_ALREADY_ACTIVE: &str = "that source is already the active one";
/// The new source sent no valid command within the window.
pub const REFUSED_NO_COMMAND: &str =
    "the new source sent no valid command for any seq of the window (is the standby running with this --source-id?)";

impl Sources {
    /// `active` is applied; no backup yet.
    pub fn new(active: u32) -> Self {
        Self {
            active,
            backup: None,
            plan: None,
            heard: [(u32::MAX, 0); HEARD_SLOTS],
        }
    }

    /// Notes that a command from `source` arrived while the plant was at `seq`.
    pub fn heard(&mut self, source: u32, seq: u64) {
        let slot = match self.heard.iter().position(|h| h.0 == source) {
            Some(i) => i,
            None => (0..HEARD_SLOTS)
                .min_by_key(|&i| (self.heard[i].0 != u32::MAX, self.heard[i].1))
                .unwrap_or(0),
        };
        self.heard[slot] = (source, seq);
    }

    /// Whether `source` sent a command within [`PRESENT_CYCLES`] before `seq`: a lockstep plant
    /// waits for a source that is present, never for one that is not.
    pub fn present(&self, source: u32, seq: u64) -> bool {
        self.heard
            .iter()
            .any(|&(s, at)| s == source && seq.saturating_sub(at) <= PRESENT_CYCLES)
    }

    /// The active source.
    pub fn active(&self) -> u32 {
        self.active
    }

    /// The backup source (the one the last handover replaced), if any.
    pub fn backup(&self) -> Option<u32> {
        self.backup
    }

    /// Takes a handover plan, or says why not.
    pub fn offer(&mut self, plan: HandoverPlan) -> Result<(), &'static str> {
        if self.plan.is_some() {
            Err(REFUSED_IN_PROGRESS)
        } else if plan.to_source == self.active {
            Err(REFUSED_ALREADY_ACTIVE)
        } else {
            self.plan = Some(plan);
            Ok(())
        }
    }

    /// Whether a command from `source` that is not applied is a standby's (counted apart, not
    /// refused): the backup, the handover's target, or any command flagged `STANDBY`.
    pub fn is_standby(&self, cmd: &TorqueCommand) -> bool {
        cmd.source_id != self.active
            && (Some(cmd.source_id) == self.backup
                || self.plan.is_some_and(|p| p.to_source == cmd.source_id)
                || cmd.flags & command_flags::STANDBY != 0)
    }

    /// The sources to collect for `seq`.
    pub fn wanted(&self, seq: u64) -> Wanted {
        match self.plan {
            Some(p) if seq >= p.at_seq => Wanted {
                primary: p.to_source,
                secondary: Some(self.active),
                both: true,
            },
            _ => Wanted {
                primary: self.active,
                secondary: self.backup,
                both: false,
            },
        }
    }

    /// Picks the command to apply for `seq` from the valid ones collected (`primary`,
    /// `secondary` as [`Sources::wanted`] named them), and moves the state on. Returns the
    /// command, whether it came from a handover or a fallback (cycle flags), and the event.
    pub fn decide(
        &mut self,
        seq: u64,
        primary: Option<TorqueCommand>,
        secondary: Option<TorqueCommand>,
    ) -> (Option<TorqueCommand>, Option<HandoverEvent>) {
        let bump = |a: &TorqueCommand, b: Option<TorqueCommand>| {
            b.map(|b| [(a.u[0] - b.u[0]).abs(), (a.u[1] - b.u[1]).abs()])
        };
        match self.plan {
            Some(p) if seq >= p.at_seq => {
                if let Some(new) = primary {
                    let event = HandoverEvent {
                        id: p.id,
                        kind: "handover",
                        from_source: self.active,
                        to_source: p.to_source,
                        requested_seq: p.requested_seq,
                        effective_seq: Some(seq),
                        latency_cycles: Some(seq - p.requested_seq),
                        bump: bump(&new, secondary),
                        refused: None,
                    };
                    self.backup = Some(self.active);
                    self.active = p.to_source;
                    self.plan = None;
                    return (Some(new), Some(event));
                }
                let event = (seq >= p.at_seq + u64::from(p.window_cycles)).then(|| {
                    self.plan = None;
                    HandoverEvent {
                        id: p.id,
                        kind: "handover",
                        from_source: self.active,
                        to_source: p.to_source,
                        requested_seq: p.requested_seq,
                        effective_seq: None,
                        latency_cycles: None,
                        bump: None,
                        refused: Some(REFUSED_NO_COMMAND),
                    }
                });
                // The incumbent still answers this seq: nothing is lost while we wait.
                (secondary, event)
            }
            _ => match (primary, secondary, self.backup) {
                (Some(cmd), _, _) => (Some(cmd), None),
                (None, Some(backup_cmd), Some(backup)) => {
                    let event = HandoverEvent {
                        id: 0,
                        kind: "fallback",
                        from_source: self.active,
                        to_source: backup,
                        requested_seq: seq,
                        effective_seq: Some(seq),
                        latency_cycles: Some(0),
                        bump: None,
                        refused: None,
                    };
                    self.backup = Some(self.active);
                    self.active = backup;
                    (Some(backup_cmd), Some(event))
                }
                _ => (None, None),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_proto::LAYOUT_VERSION;

    fn cmd(source: u32, seq: u64, u0: f64) -> TorqueCommand {
        TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: source,
            seq,
            u: [u0, 0.0],
            ..Default::default()
        }
    }

    fn plan(to: u32, at: u64) -> HandoverPlan {
        HandoverPlan {
            id: 7,
            to_source: to,
            at_seq: at,
            window_cycles: 3,
            requested_seq: at - 2,
        }
    }

    #[test]
    fn the_standby_is_never_applied_before_the_handover_seq() {
        let mut s = Sources::new(1);
        s.offer(plan(2, 10)).unwrap();
        for seq in 0..10 {
            let w = s.wanted(seq);
            assert_eq!((w.primary, w.secondary), (1, None), "seq {seq}");
            let (applied, event) = s.decide(seq, Some(cmd(1, seq, 1.0)), None);
            assert_eq!(applied.unwrap().source_id, 1);
            assert!(event.is_none());
        }
        let w = s.wanted(10);
        assert_eq!((w.primary, w.secondary, w.both), (2, Some(1), true));
        let (applied, event) = s.decide(10, Some(cmd(2, 10, 1.5)), Some(cmd(1, 10, 1.0)));
        assert_eq!(applied.unwrap().source_id, 2);
        let e = event.unwrap();
        assert_eq!(
            (e.effective_seq, e.latency_cycles, e.bump),
            (Some(10), Some(2), Some([0.5, 0.0]))
        );
        assert_eq!((s.active(), s.backup()), (2, Some(1)));
    }

    #[test]
    fn without_the_new_source_the_incumbent_goes_on_and_the_handover_is_refused_after_the_window() {
        let mut s = Sources::new(1);
        s.offer(plan(2, 10)).unwrap();
        for seq in 10..13 {
            let (applied, event) = s.decide(seq, None, Some(cmd(1, seq, 1.0)));
            assert_eq!(applied.unwrap().source_id, 1, "seq {seq}");
            assert!(event.is_none());
        }
        let (applied, event) = s.decide(13, None, Some(cmd(1, 13, 1.0)));
        assert_eq!(applied.unwrap().source_id, 1);
        assert_eq!(event.unwrap().refused, Some(REFUSED_NO_COMMAND));
        assert_eq!((s.active(), s.backup()), (1, None));
        assert_eq!(s.wanted(14).primary, 1);
    }

    #[test]
    fn a_late_new_source_falls_back_to_the_backup_and_roles_swap() {
        let mut s = Sources::new(1);
        s.offer(plan(2, 10)).unwrap();
        s.decide(10, Some(cmd(2, 10, 0.0)), Some(cmd(1, 10, 0.0)));
        let w = s.wanted(11);
        assert_eq!((w.primary, w.secondary, w.both), (2, Some(1), false));
        let (applied, event) = s.decide(11, None, Some(cmd(1, 11, 3.0)));
        assert_eq!(applied.unwrap().source_id, 1);
        let e = event.unwrap();
        assert_eq!((e.kind, e.from_source, e.to_source), ("fallback", 2, 1));
        assert_eq!((s.active(), s.backup()), (1, Some(2)));
        // Neither answering: nothing to apply (the board holds, then goes to zero torque).
        assert_eq!(s.decide(12, None, None), (None, None));
    }

    #[test]
    fn a_source_is_present_while_it_was_heard_recently() {
        let mut s = Sources::new(1);
        assert!(!s.present(2, 0));
        s.heard(2, 10);
        assert!(s.present(2, 10 + PRESENT_CYCLES));
        assert!(!s.present(2, 11 + PRESENT_CYCLES));
        for source in 10..20 {
            s.heard(source, 100 + u64::from(source));
        }
        assert!(s.present(19, 200), "the newest are kept");
        assert!(!s.present(2, 200), "the oldest is forgotten");
    }

    #[test]
    fn refusals_and_standby_classification() {
        let mut s = Sources::new(1);
        assert_eq!(s.offer(plan(1, 5)), Err(REFUSED_ALREADY_ACTIVE));
        let mut flagged = cmd(3, 0, 0.0);
        assert!(!s.is_standby(&flagged), "a stranger is foreign");
        flagged.flags = command_flags::STANDBY;
        assert!(s.is_standby(&flagged));
        s.offer(plan(2, 5)).unwrap();
        assert_eq!(s.offer(plan(3, 5)), Err(REFUSED_IN_PROGRESS));
        assert!(s.is_standby(&cmd(2, 0, 0.0)), "the handover's target");
        assert!(
            !s.is_standby(&cmd(1, 0, 0.0)),
            "the active source is judged"
        );
    }
}
