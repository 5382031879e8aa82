//! Which controller's command the plant applies: the active source, a handover to a standby
//! at a named seq, and the fallback to the backup (the source a handover replaced) when the
//! active one misses its deadline.
//!
//! A handover goes only to a source that has proven itself ([`HandoverRules`]): at least
//! `min_valid` valid commands in a row (see [`Sources::observe`]), its command at the handover
//! seq valid, and within `max_bump` of the incumbent's for the same seq. Where the incumbent has
//! not answered that seq the bump cannot be checked, and the handover waits (the incumbent's
//! miss is held like any other) until both answer one seq of the window, or is refused at its
//! end: nothing unchecked reaches the drives through a handover.
//!
//! Pure state, no I/O: the loop asks [`Sources::wanted`] which sources to collect this cycle,
//! gathers their commands until the deadline, and lets [`Sources::decide`] pick. Nothing here
//! allocates.

use crate::rig::{JointValues, Rig, JOINTS};
use std::fmt;
use torqueloop_wire::{command_flags, NoticeKind, TorqueCommand};

/// What a new source must have shown before a handover makes it active.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandoverRules {
    /// Valid commands in a row (`ipc.handover_min_valid_cycles`).
    pub min_valid: u32,
    /// The largest |u_new − u_old| per joint on the handover cycle (`ipc.handover_max_bump`
    /// on the paper's arm, T_i / 30 on a `[robot]` arm: the paper's ratio), N·m.
    pub max_bump: JointValues,
}

impl HandoverRules {
    /// The rules of a configuration, for its arm `rig`.
    pub fn of(cfg: &torqueloop_config::Config, rig: &Rig) -> Self {
        let max_bump = if rig.is_paper() {
            JointValues::new(&cfg.ipc.handover_max_bump)
        } else {
            let limits: Vec<f64> = rig.torque_limit().iter().map(|t| t / 30.0).collect();
            JointValues::new(&limits)
        };
        Self {
            min_valid: cfg.ipc.handover_min_valid_cycles,
            max_bump,
        }
    }
}

/// |u_a − u_b| on the joints of `a`'s arm.
fn bump_between(a: &TorqueCommand, b: &TorqueCommand) -> JointValues {
    let n = (a.dof as usize).min(JOINTS);
    let mut v = [0.0; JOINTS];
    for (i, x) in v.iter_mut().enumerate().take(n) {
        *x = (a.u[i] - b.u[i]).abs();
    }
    JointValues::new(&v[..n])
}

/// `(a, b, …)` of `values`, each as [`num`] writes it.
struct Listed<'a>(&'a [f64]);

impl fmt::Display for Listed<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("(")?;
        for (i, x) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{}", num(*x))?;
        }
        f.write_str(")")
    }
}

/// Why a handover was refused. `Copy` and allocation-free on the loop; the text is made where it
/// is shown (the handover thread, the summary).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// A fixed reason (the `REFUSED_*` texts).
    Text(&'static str),
    /// The new source had not sent enough valid commands in a row by the end of the window.
    TooFewValid {
        /// The new source.
        source: u32,
        /// Its valid commands in a row at the last cycle of the window.
        valid: u64,
        /// What [`HandoverRules::min_valid`] asks.
        needed: u32,
    },
    /// |u_new − u_old| exceeded [`HandoverRules::max_bump`].
    Bump {
        /// The bump per joint (N·m).
        bump: JointValues,
        /// The limit per joint (N·m).
        max: JointValues,
    },
    /// The incumbent answered no seq of the window that the new source answered too, so the
    /// bump could not be checked.
    IncumbentSilent {
        /// The active source.
        incumbent: u32,
        /// The source asked for.
        source: u32,
    },
}

impl From<&'static str> for Refusal {
    fn from(text: &'static str) -> Self {
        Refusal::Text(text)
    }
}

/// A number as a person reads it: plain when moderate, in e-notation when huge or tiny.
fn num(x: f64) -> String {
    if x != 0.0 && !(1e-2..1e4).contains(&x.abs()) {
        format!("{x:.1e}")
    } else {
        let s = format!("{x:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Refusal::Text(t) => f.write_str(t),
            Refusal::TooFewValid {
                source,
                valid,
                needed,
            } => write!(
                f,
                "source {source} sent valid commands for {valid} of the {needed} cycles a handover needs (ipc.handover_min_valid_cycles; is a standby running with --source-id {source}? let it run longer, then ask again)"
            ),
            Refusal::Bump { bump, max } => write!(
                f,
                "bump |Δu| = {} exceeds ipc.handover_max_bump {} N·m: the new source's command is not the incumbent's (does the standby follow the same law and estimate?)",
                Listed(bump.as_slice()),
                Listed(max.as_slice())
            ),
            Refusal::IncumbentSilent { incumbent, source } => write!(
                f,
                "the active source {incumbent} answered no seq of the window together with source {source}, so the bump could not be checked (is source {incumbent} still running? a handover needs both answering the same sample)"
            ),
        }
    }
}

impl serde::Serialize for Refusal {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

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

/// A notice kind as its name (`handover`, `fallback`).
mod kind_name {
    use torqueloop_wire::NoticeKind;

    pub fn serialize<S: serde::Serializer>(kind: &NoticeKind, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(kind.name())
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<NoticeKind, D::Error> {
        let name = <std::borrow::Cow<'de, str> as serde::Deserialize>::deserialize(d)?;
        NoticeKind::from_name(&name)
            .ok_or_else(|| serde::de::Error::custom(format!("`{name}` is not a notice kind")))
    }
}

/// What happened to a handover, or a fallback: one definition for the loop (`R` =
/// [`Refusal`], `Copy`, no allocation) and for the files that list it (`R` = `String`,
/// plant.json's `handovers`, [`HandoverEvent::to_row`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HandoverEvent<R = Refusal> {
    /// The plan's id (0 for a fallback).
    pub id: u64,
    /// A handover or a fallback (serialised by its name).
    #[serde(with = "kind_name")]
    pub kind: NoticeKind,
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
    pub bump: Option<JointValues>,
    /// Why it was refused; `None`: carried out.
    pub refused: Option<R>,
}

impl HandoverEvent {
    /// The event as a file lists it: the refusal as its text.
    pub fn to_row(&self) -> HandoverEvent<String> {
        HandoverEvent {
            id: self.id,
            kind: self.kind,
            from_source: self.from_source,
            to_source: self.to_source,
            requested_seq: self.requested_seq,
            effective_seq: self.effective_seq,
            latency_cycles: self.latency_cycles,
            bump: self.bump,
            refused: self.refused.map(|r| r.to_string()),
        }
    }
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

/// A source's run of valid commands (see [`Sources::observe`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Streak {
    source: u32,
    /// Valid commands in a row.
    count: u64,
    /// The seq the last one answered.
    last_cmd_seq: u64,
    /// The plant's seq when it arrived.
    last_plant_seq: u64,
}

const NO_STREAK: Streak = Streak {
    source: u32::MAX,
    count: 0,
    last_cmd_seq: 0,
    last_plant_seq: 0,
};

/// The plant's sources.
#[derive(Debug, Clone)]
pub struct Sources {
    active: u32,
    backup: Option<u32>,
    plan: Option<HandoverPlan>,
    /// (source, the plant's seq when its last command arrived).
    heard: [(u32, u64); HEARD_SLOTS],
    rules: HandoverRules,
    streaks: [Streak; HEARD_SLOTS],
}

/// Why [`Sources::offer`] refused a plan.
pub const REFUSED_IN_PROGRESS: &str = "another handover is in progress; try again";
/// The source asked for is already the active one.
pub const REFUSED_ALREADY_ACTIVE: &str = "that source is already the active one";

impl Sources {
    /// `active` is applied; no backup yet; handovers follow `rules`.
    pub fn new(active: u32, rules: HandoverRules) -> Self {
        Self {
            active,
            backup: None,
            plan: None,
            heard: [(u32::MAX, 0); HEARD_SLOTS],
            rules,
            streaks: [NO_STREAK; HEARD_SLOTS],
        }
    }

    /// Notes a command from `source` for `cmd_seq` that arrived while the plant was at
    /// `plant_seq` (from the port bound to that source: impostors are not observed), `valid`
    /// when judged as that source's own it had nothing wrong but lateness (right layout, finite
    /// u, not from the future). A valid command lengthens the source's run (a repeated seq does
    /// not count twice); an invalid one ends it, and so does a silence of more than
    /// [`PRESENT_CYCLES`]. Late commands count: a standby's command is often read in the next
    /// cycle, the loop having stopped waiting when the active one answered.
    pub fn observe(&mut self, source: u32, cmd_seq: u64, plant_seq: u64, valid: bool) {
        let slot = match self.streaks.iter().position(|s| s.source == source) {
            Some(i) => i,
            None => (0..HEARD_SLOTS)
                .min_by_key(|&i| {
                    let s = &self.streaks[i];
                    (s.source != u32::MAX, s.last_plant_seq)
                })
                .unwrap_or(0),
        };
        let s = &mut self.streaks[slot];
        if s.source != source {
            *s = Streak {
                source,
                ..NO_STREAK
            };
        }
        if !valid {
            s.count = 0;
        } else if s.count > 0 && plant_seq.saturating_sub(s.last_plant_seq) > PRESENT_CYCLES {
            s.count = 1;
            s.last_cmd_seq = cmd_seq;
        } else if s.count == 0 || cmd_seq > s.last_cmd_seq {
            s.count += 1;
            s.last_cmd_seq = cmd_seq;
        }
        s.last_plant_seq = plant_seq;
    }

    /// `source`'s valid commands in a row as of `plant_seq` (0 after a silence of more than
    /// [`PRESENT_CYCLES`]).
    pub fn valid_run(&self, source: u32, plant_seq: u64) -> u64 {
        self.streaks
            .iter()
            .find(|s| s.source == source)
            .filter(|s| plant_seq.saturating_sub(s.last_plant_seq) <= PRESENT_CYCLES)
            .map_or(0, |s| s.count)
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
        let bump = |a: &TorqueCommand, b: Option<TorqueCommand>| b.map(|b| bump_between(a, &b));
        match self.plan {
            Some(p) if seq >= p.at_seq => {
                let run = self.valid_run(p.to_source, seq);
                let proven = run >= u64::from(self.rules.min_valid);
                let refusal =
                    |why: Refusal, bump: Option<JointValues>, active: u32| HandoverEvent {
                        id: p.id,
                        kind: NoticeKind::Handover,
                        from_source: active,
                        to_source: p.to_source,
                        requested_seq: p.requested_seq,
                        effective_seq: None,
                        latency_cycles: None,
                        bump,
                        refused: Some(why),
                    };
                if let (Some(new), Some(old), true) = (primary, secondary, proven) {
                    let b = bump_between(&new, &old);
                    if b.iter().zip(self.rules.max_bump.iter()).any(|(b, m)| b > m) {
                        self.plan = None;
                        let why = Refusal::Bump {
                            bump: b,
                            max: self.rules.max_bump,
                        };
                        return (secondary, Some(refusal(why, Some(b), self.active)));
                    }
                }
                if let (Some(new), Some(_), true) = (primary, secondary, proven) {
                    let event = HandoverEvent {
                        id: p.id,
                        kind: NoticeKind::Handover,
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
                let event =
                    (seq >= p.at_seq.saturating_add(u64::from(p.window_cycles))).then(|| {
                        self.plan = None;
                        let why = if primary.is_some() && proven {
                            Refusal::IncumbentSilent {
                                incumbent: self.active,
                                source: p.to_source,
                            }
                        } else {
                            Refusal::TooFewValid {
                                source: p.to_source,
                                valid: run,
                                needed: self.rules.min_valid,
                            }
                        };
                        refusal(why, None, self.active)
                    });
                // The incumbent still answers this seq: nothing is lost while we wait.
                (secondary, event)
            }
            _ => match (primary, secondary, self.backup) {
                (Some(cmd), _, _) => (Some(cmd), None),
                (None, Some(backup_cmd), Some(backup)) => {
                    let event = HandoverEvent {
                        id: 0,
                        kind: NoticeKind::Fallback,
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
    use torqueloop_wire::LAYOUT_VERSION;

    fn cmd(source: u32, seq: u64, u0: f64) -> TorqueCommand {
        TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: source,
            seq,
            dof: 2,
            u: torqueloop_wire::padded(&[u0, 0.0]),
            ..Default::default()
        }
    }

    /// No proof asked: the role logic alone.
    const LENIENT: HandoverRules = HandoverRules {
        min_valid: 0,
        max_bump: JointValues::pair(f64::INFINITY, f64::INFINITY),
    };
    const RULES: HandoverRules = HandoverRules {
        min_valid: 5,
        max_bump: JointValues::pair(5.0, 0.5),
    };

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
        let mut s = Sources::new(1, LENIENT);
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
            (Some(10), Some(2), Some(JointValues::pair(0.5, 0.0)))
        );
        assert_eq!((s.active(), s.backup()), (2, Some(1)));
    }

    #[test]
    fn without_the_new_source_the_incumbent_goes_on_and_the_handover_is_refused_after_the_window() {
        let mut s = Sources::new(1, LENIENT);
        s.offer(plan(2, 10)).unwrap();
        for seq in 10..13 {
            let (applied, event) = s.decide(seq, None, Some(cmd(1, seq, 1.0)));
            assert_eq!(applied.unwrap().source_id, 1, "seq {seq}");
            assert!(event.is_none());
        }
        let (applied, event) = s.decide(13, None, Some(cmd(1, 13, 1.0)));
        assert_eq!(applied.unwrap().source_id, 1);
        assert_eq!(
            event.unwrap().refused,
            Some(Refusal::TooFewValid {
                source: 2,
                valid: 0,
                needed: 0
            })
        );
        assert_eq!((s.active(), s.backup()), (1, None));
        assert_eq!(s.wanted(14).primary, 1);
    }

    #[test]
    fn a_late_new_source_falls_back_to_the_backup_and_roles_swap() {
        let mut s = Sources::new(1, LENIENT);
        s.offer(plan(2, 10)).unwrap();
        s.decide(10, Some(cmd(2, 10, 0.0)), Some(cmd(1, 10, 0.0)));
        let w = s.wanted(11);
        assert_eq!((w.primary, w.secondary, w.both), (2, Some(1), false));
        let (applied, event) = s.decide(11, None, Some(cmd(1, 11, 3.0)));
        assert_eq!(applied.unwrap().source_id, 1);
        let e = event.unwrap();
        assert_eq!(
            (e.kind, e.from_source, e.to_source),
            (NoticeKind::Fallback, 2, 1)
        );
        assert_eq!((s.active(), s.backup()), (1, Some(2)));
        // Neither answering: nothing to apply (the board holds, then goes to zero torque).
        assert_eq!(s.decide(12, None, None), (None, None));
    }

    #[test]
    fn a_source_is_present_while_it_was_heard_recently() {
        let mut s = Sources::new(1, LENIENT);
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
        let mut s = Sources::new(1, LENIENT);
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

    /// `source` answers seqs `from..to`, each read while the plant is at its seq.
    fn run_valid(s: &mut Sources, source: u32, from: u64, to: u64) {
        for seq in from..to {
            s.observe(source, seq, seq, true);
        }
    }

    #[test]
    fn a_run_of_valid_commands_counts_each_seq_once_and_ends_on_a_bad_one_or_a_silence() {
        let mut s = Sources::new(1, RULES);
        assert_eq!(s.valid_run(2, 0), 0, "never heard");
        run_valid(&mut s, 2, 0, 10);
        assert_eq!(s.valid_run(2, 9), 10);
        // A repeated seq (a lockstep resend) and a late one (read a cycle later) count once.
        s.observe(2, 9, 10, true);
        s.observe(2, 10, 11, true);
        assert_eq!(s.valid_run(2, 11), 11);
        // A skipped sample does not end the run; a NaN does.
        s.observe(2, 13, 13, true);
        assert_eq!(s.valid_run(2, 13), 12);
        s.observe(2, 14, 14, false);
        assert_eq!(s.valid_run(2, 14), 0);
        s.observe(2, 15, 15, true);
        assert_eq!(s.valid_run(2, 15), 1);
        // Silent for longer than PRESENT_CYCLES: gone, and a new run starts.
        assert_eq!(s.valid_run(2, 16 + PRESENT_CYCLES), 0);
        s.observe(2, 16 + PRESENT_CYCLES, 16 + PRESENT_CYCLES, true);
        assert_eq!(s.valid_run(2, 16 + PRESENT_CYCLES), 1);
        // Other sources are kept apart.
        run_valid(&mut s, 3, 2000, 2003);
        assert_eq!(s.valid_run(3, 2002), 3);
        assert_eq!(s.valid_run(1, 2002), 0);
    }

    #[test]
    fn a_handover_to_a_source_that_never_sent_is_refused_at_the_window_end_naming_the_counts() {
        let mut s = Sources::new(1, RULES);
        s.offer(plan(9, 10)).unwrap();
        for seq in 10..13 {
            let (applied, event) = s.decide(seq, None, Some(cmd(1, seq, 1.0)));
            assert_eq!(applied.unwrap().source_id, 1);
            assert!(event.is_none());
        }
        let (applied, event) = s.decide(13, None, Some(cmd(1, 13, 1.0)));
        assert_eq!(applied.unwrap().source_id, 1, "the incumbent goes on");
        let why = event.unwrap().refused.unwrap();
        assert_eq!(
            why.to_string(),
            "source 9 sent valid commands for 0 of the 5 cycles a handover needs (ipc.handover_min_valid_cycles; is a standby running with --source-id 9? let it run longer, then ask again)"
        );
        assert_eq!(s.active(), 1);
    }

    #[test]
    fn a_source_that_ran_too_briefly_waits_within_the_window_and_is_taken_once_proven() {
        let mut s = Sources::new(1, RULES);
        run_valid(&mut s, 2, 7, 10);
        s.offer(HandoverPlan {
            window_cycles: 10,
            ..plan(2, 10)
        })
        .unwrap();
        // At seq 10 and 11 it has 4 and 5 valid commands: 5 are needed.
        s.observe(2, 10, 10, true);
        let (applied, event) = s.decide(10, Some(cmd(2, 10, 1.0)), Some(cmd(1, 10, 1.0)));
        assert_eq!((applied.unwrap().source_id, event), (1, None), "not yet");
        s.observe(2, 11, 11, true);
        let (applied, event) = s.decide(11, Some(cmd(2, 11, 1.0)), Some(cmd(1, 11, 1.0)));
        assert_eq!(applied.unwrap().source_id, 2);
        let e = event.unwrap();
        assert_eq!((e.refused, e.effective_seq), (None, Some(11)));
    }

    #[test]
    fn a_bump_past_the_limit_is_refused_at_once_and_the_incumbent_is_applied() {
        let mut s = Sources::new(1, RULES);
        run_valid(&mut s, 2, 0, 11);
        s.offer(plan(2, 10)).unwrap();
        let mut rogue = cmd(2, 10, 1.0e6);
        rogue.u[1] = 3.2;
        let (applied, event) = s.decide(10, Some(rogue), Some(cmd(1, 10, 0.0)));
        assert_eq!(applied.unwrap().source_id, 1);
        let e = event.unwrap();
        assert_eq!(e.bump.as_deref(), Some(&[1.0e6, 3.2][..]));
        assert_eq!(
            e.refused.unwrap().to_string(),
            "bump |Δu| = (1.0e6, 3.2) exceeds ipc.handover_max_bump (5, 0.5) N·m: the new source's command is not the incumbent's (does the standby follow the same law and estimate?)"
        );
        assert_eq!((s.active(), s.backup()), (1, None));
        // Within the limit on the second joint too: carried out.
        s.offer(plan(2, 12)).unwrap();
        s.observe(2, 12, 12, true);
        let (applied, event) = s.decide(12, Some(cmd(2, 12, 4.9)), Some(cmd(1, 12, 0.0)));
        assert_eq!(applied.unwrap().source_id, 2);
        assert_eq!(event.unwrap().refused, None);
    }

    #[test]
    fn without_the_incumbents_command_the_bump_cannot_be_checked_and_nothing_new_is_applied() {
        let mut s = Sources::new(1, RULES);
        run_valid(&mut s, 2, 0, 10);
        s.offer(plan(2, 10)).unwrap();
        for seq in 10..13 {
            s.observe(2, seq, seq, true);
            let (applied, event) = s.decide(seq, Some(cmd(2, seq, 0.0)), None);
            assert_eq!((applied, event), (None, None), "seq {seq}: the board holds");
        }
        s.observe(2, 13, 13, true);
        let (applied, event) = s.decide(13, Some(cmd(2, 13, 0.0)), None);
        assert!(applied.is_none());
        assert_eq!(
            event.unwrap().refused,
            Some(Refusal::IncumbentSilent {
                incumbent: 1,
                source: 2
            })
        );
        assert_eq!(s.active(), 1);
    }

    #[test]
    fn refusals_serialize_as_their_text() {
        let text = serde_json::to_string(&Refusal::Text(REFUSED_IN_PROGRESS)).unwrap();
        assert_eq!(text, format!("{REFUSED_IN_PROGRESS:?}"));
        assert_eq!(num(0.0), "0");
        assert_eq!(num(1.25), "1.25");
        assert_eq!(num(1.0e-4), "1.0e-4");
    }
}
