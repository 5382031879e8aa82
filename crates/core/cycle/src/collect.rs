//! One cycle's command collection, pure: which commands that arrive for seq k are kept (the
//! wanted sources' valid ones), counted as standby, or refused (and why), and until when the
//! plant keeps collecting. The plant's shell feeds it what its command port drains and asks it
//! when to stop; nothing here allocates or reads a clock (times come in as arguments).

use crate::judge;
use crate::sources::{Sources, Wanted};
use torqueloop_ports::PortId;
use torqueloop_wire::{reject_reason, TorqueCommand, LAYOUT_VERSION};

/// Lockstep: once one of the two sources collected has answered, how long the other gets if it
/// is present (a lockstep run has no deadline to fall back at).
pub const LOCKSTEP_SECOND_SOURCE_NS: u64 = 500_000_000;

/// Where a command board's writer stands with a plant that is bound to its controllers (the
/// plant's `trust` module decides; the loop only reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum BoardState {
    /// No writer verified yet: not applied.
    Unknown = 0,
    /// Its writer is a process the plant is bound to: applied.
    Trusted = 1,
    /// Its writer is not allowed: not applied, named.
    Foreign = 2,
    /// A keyed board whose bound writer has gone: never applied again.
    Retired = 3,
}

/// Whose boards a plant applies: what the loop asks of a bound plant's trust table, once per
/// command and once per source and poll. Both calls must be lock-free and allocate nothing.
pub trait WriterTrust {
    /// Where board `port`'s writer stands now.
    fn state(&self, port: PortId) -> BoardState;
    /// The boards of `source` worth reading now, as a bit mask for `CommandRx::drain_where`.
    fn readable(&self, source: u32) -> u64;
}

/// A plant that is not bound (no run key, no expected pid): every board's writer may speak for
/// its source, and every board is read.
#[derive(Debug, Clone, Copy, Default)]
pub struct AnyWriter;

impl WriterTrust for AnyWriter {
    fn state(&self, _port: PortId) -> BoardState {
        BoardState::Trusted
    }
    fn readable(&self, _source: u32) -> u64 {
        u64::MAX
    }
}

/// Bound when there is a table, [`AnyWriter`] when there is none.
impl<T: WriterTrust> WriterTrust for Option<&T> {
    fn state(&self, port: PortId) -> BoardState {
        self.map_or(BoardState::Trusted, |t| t.state(port))
    }
    fn readable(&self, source: u32) -> u64 {
        self.map_or(u64::MAX, |t| t.readable(source))
    }
}

/// What [`port_verdict`] decided about a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Its board may speak for its source: judge it.
    Admit,
    /// It came through another source's board: refused as `IMPOSTOR`.
    Impostor,
    /// Its board's writer is not verified yet (a bound plant, before its trust thread saw who
    /// took the board): not applied, not refused.
    Unverified,
    /// It came from a board whose writer is not a process the plant is bound to
    /// (`crate::trust`): refused as `UNBOUND`, never applied.
    Unbound,
}

/// Whether a command that came through board `port` may speak for its `source_id`: the board
/// is its source's port (iceoryx2 admits one writer per board), so any other id is an
/// impostor, and a bound plant (`trust`) applies a board only while its writer is a process it
/// is bound to. Pure: one comparison, and one atomic load when bound.
pub fn port_verdict(cmd: &TorqueCommand, port: PortId, trust: &impl WriterTrust) -> Verdict {
    match trust.state(port) {
        BoardState::Trusted => {}
        // A controller that just took its board, before the trust thread saw who it is (at
        // most the plant's trust watch period): not applied, not refused.
        BoardState::Unknown => return Verdict::Unverified,
        BoardState::Foreign | BoardState::Retired => return Verdict::Unbound,
    }
    if cmd.layout_version != LAYOUT_VERSION || port.source() == cmd.source_id {
        // A wrong layout is judged (and refused) as one below; it claims nothing.
        Verdict::Admit
    } else {
        Verdict::Impostor
    }
}

/// What one cycle collected.
#[derive(Debug, Clone, Copy)]
pub struct Collection {
    seq: u64,
    wanted: Wanted,
    dof: u32,
    /// The wanted primary source's valid command, and when it arrived.
    pub primary: Option<(TorqueCommand, u64)>,
    /// The wanted secondary source's valid command, and when it arrived.
    pub secondary: Option<(TorqueCommand, u64)>,
    /// [`reject_reason`] bits of the refused commands.
    pub rejected: u32,
    /// Commands refused.
    pub rejected_count: u32,
    /// Commands of standby or backup sources (and unverified claims): not applied, not refused.
    pub standby: u32,
    /// Of the refused, impostors.
    pub impostors: u32,
    /// Of the refused, commands from boards whose writer the plant is not bound to.
    pub unbound: u32,
    /// The refused commands by the source id they claimed: `(source, count)`, the first
    /// [`REFUSED_SLOTS`] − 1 sources of the cycle one by one, any further ones together under
    /// [`OTHER_SOURCES`].
    pub refused_by: [(u32, u32); REFUSED_SLOTS],
}

/// Sources whose refusals one cycle counts apart ([`Collection::refused_by`]).
pub const REFUSED_SLOTS: usize = 4;
/// The key of [`Collection::refused_by`] that gathers the sources beyond the slots, and of an
/// unused slot's count of 0.
pub const OTHER_SOURCES: u32 = u32::MAX;

impl Collection {
    /// Nothing collected yet for `seq`, wanting what [`Sources::wanted`] named, for an arm of
    /// `dof` joints.
    pub fn new(seq: u64, wanted: Wanted, dof: u32) -> Self {
        Self {
            seq,
            wanted,
            dof,
            primary: None,
            secondary: None,
            rejected: 0,
            rejected_count: 0,
            standby: 0,
            impostors: 0,
            unbound: 0,
            refused_by: [(OTHER_SOURCES, 0); REFUSED_SLOTS],
        }
    }

    /// Counts one refused command claiming `source`.
    fn refuse(&mut self, why: u32, source: u32) {
        self.rejected |= why;
        self.rejected_count += 1;
        let slot = self
            .refused_by
            .iter()
            .position(|&(s, n)| s == source || n == 0)
            .filter(|&i| i < REFUSED_SLOTS - 1)
            .unwrap_or(REFUSED_SLOTS - 1);
        let entry = &mut self.refused_by[slot];
        if slot < REFUSED_SLOTS - 1 {
            entry.0 = source;
        }
        entry.1 += 1;
    }

    /// Takes one command that arrived at `now_ns`, with its port's `verdict`; tells `sources`
    /// what it heard.
    pub fn take(
        &mut self,
        cmd: &TorqueCommand,
        verdict: Verdict,
        sources: &mut Sources,
        now_ns: u64,
    ) {
        match verdict {
            Verdict::Admit => {}
            // An id bound to another port (or a port bound to another id) is refused whatever
            // it holds, and tells the sources nothing.
            Verdict::Impostor => {
                self.refuse(reject_reason::IMPOSTOR, cmd.source_id);
                self.impostors += 1;
                return;
            }
            // A restarted controller before its old port is seen gone: not applied, not
            // refused (counted with the standby commands).
            Verdict::Unverified => {
                self.standby += 1;
                return;
            }
            // Never applied. A standby's run of valid commands still counts (a handover that
            // admits it keeps the valid-cycle gate); anything else unbound is refused.
            Verdict::Unbound => {
                if cmd.layout_version == LAYOUT_VERSION && cmd.source_id != self.wanted.primary {
                    let own = judge(cmd, self.seq, cmd.source_id, self.dof) & !reject_reason::LATE;
                    sources.observe(cmd.source_id, cmd.seq, self.seq, own == 0);
                }
                if cmd.flags & torqueloop_wire::command_flags::STANDBY != 0
                    && cmd.source_id != sources.active()
                {
                    self.standby += 1;
                } else {
                    self.refuse(reject_reason::UNBOUND, cmd.source_id);
                    self.unbound += 1;
                }
                return;
            }
        }
        let seq = self.seq;
        sources.heard(cmd.source_id, seq);
        let own = judge(cmd, seq, cmd.source_id, self.dof) & !reject_reason::LATE;
        sources.observe(cmd.source_id, cmd.seq, seq, own == 0);
        let slot = if cmd.source_id == self.wanted.primary {
            Some(&mut self.primary)
        } else if Some(cmd.source_id) == self.wanted.secondary {
            Some(&mut self.secondary)
        } else {
            None
        };
        let why = judge(
            cmd,
            seq,
            slot.as_ref().map_or(self.wanted.primary, |_| cmd.source_id),
            self.dof,
        );
        match slot {
            Some(slot) if why == 0 => {
                if slot.is_none() {
                    *slot = Some((*cmd, now_ns));
                }
            }
            _ if sources.is_standby(cmd) => self.standby += 1,
            _ => self.refuse(why, cmd.source_id),
        }
    }

    /// Whether everything wanted came (the primary, and the secondary on a handover cycle).
    pub fn complete(&self) -> bool {
        self.primary.is_some() && (!self.wanted.both || self.secondary.is_some())
    }

    /// Until when to keep collecting: `deadline_ns`, but in lockstep (which has no deadline),
    /// once one of two sources answered, the other gets [`LOCKSTEP_SECOND_SOURCE_NS`] if it is
    /// present and nothing if it is not.
    pub fn until(&self, deadline_ns: u64, lockstep: bool, sources: &Sources) -> u64 {
        let first_arrival = match (self.primary, self.secondary) {
            (Some((_, a)), Some((_, b))) => Some(a.min(b)),
            (Some((_, a)), None) | (None, Some((_, a))) => Some(a),
            (None, None) => None,
        };
        let missing = if self.primary.is_none() {
            Some(self.wanted.primary)
        } else {
            self.wanted.secondary
        };
        match (first_arrival, missing) {
            (Some(a), Some(m)) if lockstep => {
                if sources.present(m, self.seq) {
                    deadline_ns.min(a + LOCKSTEP_SECOND_SOURCE_NS)
                } else {
                    a
                }
            }
            _ => deadline_ns,
        }
    }

    /// When the command `valid` (the one [`Sources::decide`] picked) arrived; 0 for none.
    pub fn arrival_ns(&self, valid: Option<&TorqueCommand>) -> u64 {
        match (valid, self.primary, self.secondary) {
            (Some(v), Some((p, at)), _) if p.source_id == v.source_id => at,
            (Some(_), _, Some((_, at))) => at,
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sources::HandoverRules;

    fn cmd(seq: u64, source: u32) -> TorqueCommand {
        TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: source,
            seq,
            dof: 2,
            params: 7,
            u: torqueloop_wire::padded(&[1.0, 2.0]),
            ..Default::default()
        }
    }

    fn sources() -> Sources {
        let cfg = torqueloop_config::Config::builtin(&[]).unwrap();
        Sources::new(1, HandoverRules::of(&cfg, &crate::Rig::of(&cfg).unwrap()))
    }

    #[test]
    fn the_first_valid_command_of_the_wanted_source_is_kept_and_the_rest_refused_with_reasons() {
        let mut s = sources();
        let mut c = Collection::new(7, s.wanted(7), 2);
        assert!(!c.complete());
        c.take(&cmd(6, 1), Verdict::Admit, &mut s, 10);
        c.take(&cmd(8, 1), Verdict::Admit, &mut s, 11);
        c.take(&cmd(7, 5), Verdict::Admit, &mut s, 12);
        assert!(!c.complete());
        c.take(&cmd(7, 1), Verdict::Admit, &mut s, 13);
        c.take(&cmd(7, 1), Verdict::Admit, &mut s, 14);
        assert!(c.complete());
        assert_eq!(c.primary.map(|p| p.1), Some(13), "the first one counts");
        assert_eq!(c.rejected_count, 3);
        assert_eq!(
            c.rejected,
            reject_reason::LATE | reject_reason::AHEAD | reject_reason::FOREIGN
        );
        assert_eq!(c.arrival_ns(c.primary.map(|p| p.0).as_ref()), 13);
    }

    #[test]
    fn refusals_are_counted_per_claimed_source_and_the_sources_past_the_slots_together() {
        let mut s = sources();
        let mut c = Collection::new(7, s.wanted(7), 2);
        c.take(&cmd(6, 1), Verdict::Admit, &mut s, 10);
        c.take(&cmd(5, 1), Verdict::Admit, &mut s, 10);
        for source in [9, 10, 11, 12, 13] {
            c.take(&cmd(7, source), Verdict::Unbound, &mut s, 11);
        }
        assert_eq!(c.rejected_count, 7);
        assert_eq!(
            c.refused_by,
            [(1, 2), (9, 1), (10, 1), (OTHER_SOURCES, 3)],
            "three sources one by one, then the rest together"
        );
    }

    #[test]
    fn impostors_are_refused_and_unverified_claims_wait_without_telling_the_sources() {
        let mut s = sources();
        let mut c = Collection::new(3, s.wanted(3), 2);
        c.take(&cmd(3, 1), Verdict::Impostor, &mut s, 1);
        c.take(&cmd(3, 1), Verdict::Unverified, &mut s, 2);
        assert!(!c.complete());
        assert_eq!((c.rejected_count, c.impostors, c.standby), (1, 1, 1));
        assert_eq!(c.rejected, reject_reason::IMPOSTOR);
        assert!(!s.present(1, 3), "neither claim was heard");
    }

    #[test]
    fn a_board_speaks_only_for_its_own_source() {
        let board = PortId::board(3);
        assert_eq!(port_verdict(&cmd(0, 3), board, &AnyWriter), Verdict::Admit);
        assert_eq!(
            port_verdict(&cmd(0, 1), board, &AnyWriter),
            Verdict::Impostor
        );
        let mut old = cmd(0, 1);
        old.layout_version = LAYOUT_VERSION - 1;
        assert_eq!(
            port_verdict(&old, board, &AnyWriter),
            Verdict::Admit,
            "judged, and refused, as a wrong layout"
        );
    }

    /// A bound plant's table that holds every board in one state.
    struct Every(BoardState);

    impl WriterTrust for Every {
        fn state(&self, _port: PortId) -> BoardState {
            self.0
        }
        fn readable(&self, _source: u32) -> u64 {
            1
        }
    }

    #[test]
    fn a_bound_plant_refuses_every_command_of_a_board_it_does_not_trust_and_applies_none() {
        let board = PortId::board(1);
        let v = port_verdict(&cmd(3, 1), board, &Every(BoardState::Unknown));
        assert_eq!(
            v,
            Verdict::Unverified,
            "not verified yet: neither applied nor refused"
        );
        for state in [BoardState::Foreign, BoardState::Retired] {
            let v = port_verdict(&cmd(3, 1), board, &Every(state));
            assert_eq!(v, Verdict::Unbound, "its writer is not bound ({state:?})");
        }
        let mut s = sources();
        let mut c = Collection::new(3, s.wanted(3), 2);
        c.take(&cmd(3, 1), Verdict::Unbound, &mut s, 1);
        assert!(!c.complete(), "never applied");
        assert_eq!((c.rejected_count, c.unbound), (1, 1));
        assert_eq!(c.rejected, reject_reason::UNBOUND);
        // A standby's unbound commands are counted apart and still prove its valid run.
        let mut standby = cmd(3, 2);
        standby.flags = torqueloop_wire::command_flags::STANDBY;
        c.take(&standby, Verdict::Unbound, &mut s, 2);
        assert_eq!((c.rejected_count, c.standby), (1, 1));
        assert_eq!(s.valid_run(2, 3), 1);
    }

    #[test]
    fn lockstep_gives_a_present_second_source_a_bounded_wait_and_an_absent_one_none() {
        let s = sources();
        let mut c = Collection::new(9, s.wanted(9), 2);
        c.primary = Some((cmd(9, 1), 1_000));
        // Nothing wanted is missing: the deadline.
        assert_eq!(c.until(u64::MAX, true, &s), u64::MAX);
        assert_eq!(c.until(5_000, false, &s), 5_000);
        let wanted = Wanted {
            primary: 2,
            secondary: Some(1),
            both: true,
        };
        let mut c = Collection::new(9, wanted, 2);
        c.secondary = Some((cmd(9, 1), 1_000));
        assert_eq!(
            c.until(u64::MAX, true, &s),
            1_000,
            "source 2 was never heard"
        );
        assert_eq!(
            c.until(u64::MAX, false, &s),
            u64::MAX,
            "realtime waits to its deadline"
        );
    }
}
