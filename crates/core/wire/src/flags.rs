//! The bit fields of the wire and typed views over them.
//!
//! The wire keeps plain `u32` fields (what a client in another language reads) and the
//! constants below name their bits; [`SensorStatus`], [`CommandFlags`], [`CycleFlags`] and
//! [`RejectReasons`] wrap a field's value so that code reads `record.flags().is_applied()`
//! instead of masking by hand, and list the bits set by name (for logs and reports).

use crate::wire::{CycleRecord, SensorSample, SwapNotice, TorqueCommand};

/// Status bits of a [`SensorSample`].
pub mod sensor_status {
    /// The clock is simulated (lockstep): `sample_time_ns` is k · Ts, not wall time.
    pub const LOCKSTEP: u32 = 1 << 0;
    /// The torque applied in the previous period was the safe (zero) torque.
    pub const SAFE_TORQUE: u32 = 1 << 1;
    /// The previous period reused a held torque (no valid command in time).
    pub const HELD: u32 = 1 << 2;
}

/// Bits of [`TorqueCommand::flags`].
pub mod command_flags {
    /// Sent by a standby controller (`torqueloop-controller --standby`): while its source is not
    /// the active one the plant counts it as a standby command, not as a foreign one.
    pub const STANDBY: u32 = 1 << 0;
}

/// Bits of [`CycleRecord::flags`].
pub mod cycle_flags {
    /// No valid command by the deadline.
    pub const DEADLINE_MISSED: u32 = 1 << 0;
    /// The last valid torque was held.
    pub const HELD: u32 = 1 << 1;
    /// Zero torque was applied after `board.hold_periods` without a valid command.
    pub const SAFE_TORQUE: u32 = 1 << 2;
    /// A valid command was applied.
    pub const APPLIED: u32 = 1 << 3;
    /// The clock is simulated (lockstep).
    pub const LOCKSTEP: u32 = 1 << 4;
    /// A handover took effect: the first cycle whose applied command came from the new source.
    pub const HANDOVER: u32 = 1 << 5;
    /// The active source missed its deadline and the backup's command was applied instead.
    pub const FALLBACK: u32 = 1 << 6;
}

/// Bits of [`CycleRecord::rejected`]: why commands seen this cycle were not applied.
///
/// A command answers the sample whose seq it carries. Seen by the plant in cycle k, a command
/// for an older seq (k' < k) is [`LATE`](reject_reason::LATE): it arrived after its own cycle (after that cycle's
/// deadline). One for a newer seq (k' > k) is [`AHEAD`](reject_reason::AHEAD): no sample k' has been published yet,
/// so it comes from a controller that is not following this plant (or carries a corrupt seq).
pub mod reject_reason {
    /// It answers a newer seq than the plant's current cycle (k' > k): a sample not published
    /// yet.
    pub const AHEAD: u32 = 1 << 0;
    /// The former name of [`AHEAD`] (bit 0). "Stale" means old, but this bit is set for a
    /// command that answers a *newer* seq; an older seq is [`LATE`].
    #[deprecated(
        note = "bit 0 means the command answers a newer seq: use reject_reason::AHEAD (an older seq is reject_reason::LATE)"
    )]
    pub const STALE: u32 = AHEAD;
    /// Its source is not the active one.
    pub const FOREIGN: u32 = 1 << 1;
    /// u held NaN or ∞.
    pub const NON_FINITE: u32 = 1 << 2;
    /// It answers an older seq than the plant's current cycle (k' < k): it arrived after its
    /// own cycle's deadline.
    pub const LATE: u32 = 1 << 3;
    /// Its layout version is not ours.
    pub const VERSION: u32 = 1 << 4;
    /// Its source id is bound to another iceoryx2 port (the publisher that claimed it first in
    /// this run), or its port is bound to another source id.
    pub const IMPOSTOR: u32 = 1 << 5;
    /// It came from a board whose writer is not a process the plant is bound to (a plant
    /// started with a run key or an expected controller: the launched controllers and the
    /// standbys an authorised handover named), or whose writer is not verified yet.
    pub const UNBOUND: u32 = 1 << 6;
    /// Its `dof` is not the plant's arm's, or its `params` exceeds the wire's room: it was
    /// computed for another arm.
    pub const SHAPE: u32 = 1 << 7;
}

/// What a [`SwapNotice`] reports.
pub mod notice_kind {
    /// A controller swapped its law (or refused to).
    pub const SWAP: u32 = 0;
    /// The plant handed the loop to another source (or refused to).
    pub const HANDOVER: u32 = 1;
    /// The plant fell back to the backup source after the active one missed its deadline.
    pub const FALLBACK: u32 = 2;
}

/// Defines a `Copy` newtype over a `u32` bit field, with one `is_…` test per named bit, the
/// names of the bits set, and `Debug`/`Display` that print them.
macro_rules! flag_view {
    (
        $(#[$meta:meta])*
        $name:ident {
            $( $(#[$bit_meta:meta])* $is:ident = $bit:path, $text:literal; )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Default, PartialEq, Eq, Hash)]
        pub struct $name(pub u32);

        impl $name {
            /// Every named bit with its name, lowest bit first.
            pub const NAMED: &'static [(u32, &'static str)] = &[$(($bit, $text)),*];

            /// The raw bits (the wire's value).
            pub const fn bits(self) -> u32 {
                self.0
            }

            /// Whether every bit of `mask` is set.
            pub const fn contains(self, mask: u32) -> bool {
                self.0 & mask == mask
            }

            /// Whether no bit is set.
            pub const fn is_empty(self) -> bool {
                self.0 == 0
            }

            /// The set bits that have no name here (from a newer peer, or corrupt).
            pub const fn unknown(self) -> u32 {
                let mut known = 0;
                let mut i = 0;
                while i < Self::NAMED.len() {
                    known |= Self::NAMED[i].0;
                    i += 1;
                }
                self.0 & !known
            }

            /// The names of the named bits that are set, lowest bit first.
            pub fn names(self) -> impl Iterator<Item = &'static str> {
                Self::NAMED
                    .iter()
                    .filter(move |(bit, _)| self.0 & bit != 0)
                    .map(|(_, text)| *text)
            }

            $(
                $(#[$bit_meta])*
                pub const fn $is(self) -> bool {
                    self.0 & $bit != 0
                }
            )*
        }

        impl From<u32> for $name {
            fn from(bits: u32) -> Self {
                Self(bits)
            }
        }

        impl From<$name> for u32 {
            fn from(view: $name) -> u32 {
                view.0
            }
        }

        /// The names of the set bits joined by `|`, then any unnamed bits in hex; `-` if none.
        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                let mut first = true;
                for text in self.names() {
                    if !first {
                        f.write_str("|")?;
                    }
                    f.write_str(text)?;
                    first = false;
                }
                let unknown = self.unknown();
                if unknown != 0 {
                    if !first {
                        f.write_str("|")?;
                    }
                    write!(f, "{unknown:#x}")?;
                    first = false;
                }
                if first {
                    f.write_str("-")?;
                }
                Ok(())
            }
        }

        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                write!(f, "{}({self})", stringify!($name))
            }
        }
    };
}

flag_view! {
    /// A view of [`SensorSample::status`] ([`sensor_status`] bits).
    SensorStatus {
        /// [`sensor_status::LOCKSTEP`].
        is_lockstep = sensor_status::LOCKSTEP, "lockstep";
        /// [`sensor_status::SAFE_TORQUE`].
        is_safe_torque = sensor_status::SAFE_TORQUE, "safe-torque";
        /// [`sensor_status::HELD`].
        is_held = sensor_status::HELD, "held";
    }
}

flag_view! {
    /// A view of [`TorqueCommand::flags`] ([`command_flags`] bits).
    CommandFlags {
        /// [`command_flags::STANDBY`].
        is_standby = command_flags::STANDBY, "standby";
    }
}

flag_view! {
    /// A view of [`CycleRecord::flags`] ([`cycle_flags`] bits).
    CycleFlags {
        /// [`cycle_flags::DEADLINE_MISSED`].
        is_deadline_missed = cycle_flags::DEADLINE_MISSED, "deadline-missed";
        /// [`cycle_flags::HELD`].
        is_held = cycle_flags::HELD, "held";
        /// [`cycle_flags::SAFE_TORQUE`].
        is_safe_torque = cycle_flags::SAFE_TORQUE, "safe-torque";
        /// [`cycle_flags::APPLIED`].
        is_applied = cycle_flags::APPLIED, "applied";
        /// [`cycle_flags::LOCKSTEP`].
        is_lockstep = cycle_flags::LOCKSTEP, "lockstep";
        /// [`cycle_flags::HANDOVER`].
        is_handover = cycle_flags::HANDOVER, "handover";
        /// [`cycle_flags::FALLBACK`].
        is_fallback = cycle_flags::FALLBACK, "fallback";
    }
}

flag_view! {
    /// A view of [`CycleRecord::rejected`] ([`reject_reason`] bits).
    RejectReasons {
        /// [`reject_reason::AHEAD`]: a command answered a newer seq.
        is_ahead = reject_reason::AHEAD, "ahead";
        /// [`reject_reason::FOREIGN`].
        is_foreign = reject_reason::FOREIGN, "foreign";
        /// [`reject_reason::NON_FINITE`].
        is_non_finite = reject_reason::NON_FINITE, "non-finite";
        /// [`reject_reason::LATE`]: a command answered an older seq.
        is_late = reject_reason::LATE, "late";
        /// [`reject_reason::VERSION`].
        is_version = reject_reason::VERSION, "version";
        /// [`reject_reason::IMPOSTOR`].
        is_impostor = reject_reason::IMPOSTOR, "impostor";
        /// [`reject_reason::UNBOUND`].
        is_unbound = reject_reason::UNBOUND, "unbound";
        /// [`reject_reason::SHAPE`].
        is_shape = reject_reason::SHAPE, "shape";
    }
}

/// What a [`SwapNotice`] reports, as [`SwapNotice::kind`] carries it ([`notice_kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NoticeKind {
    /// [`notice_kind::SWAP`].
    Swap,
    /// [`notice_kind::HANDOVER`].
    Handover,
    /// [`notice_kind::FALLBACK`].
    Fallback,
}

impl NoticeKind {
    /// The kind `value` names; `None` for a value this build does not know.
    pub const fn from_wire(value: u32) -> Option<Self> {
        match value {
            notice_kind::SWAP => Some(Self::Swap),
            notice_kind::HANDOVER => Some(Self::Handover),
            notice_kind::FALLBACK => Some(Self::Fallback),
            _ => None,
        }
    }

    /// Its wire value.
    pub const fn to_wire(self) -> u32 {
        match self {
            Self::Swap => notice_kind::SWAP,
            Self::Handover => notice_kind::HANDOVER,
            Self::Fallback => notice_kind::FALLBACK,
        }
    }

    /// The kind named `name` ([`NoticeKind::name`]); `None` for any other text.
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Swap, Self::Handover, Self::Fallback]
            .into_iter()
            .find(|k| k.name() == name)
    }

    /// Its name: `swap`, `handover` or `fallback`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Swap => "swap",
            Self::Handover => "handover",
            Self::Fallback => "fallback",
        }
    }
}

impl SensorSample {
    /// [`Self::status`], typed.
    pub const fn status(&self) -> SensorStatus {
        SensorStatus(self.status)
    }
}

impl TorqueCommand {
    /// [`Self::flags`], typed.
    pub const fn flags(&self) -> CommandFlags {
        CommandFlags(self.flags)
    }
}

impl CycleRecord {
    /// [`Self::flags`], typed.
    pub const fn flags(&self) -> CycleFlags {
        CycleFlags(self.flags)
    }

    /// [`Self::rejected`], typed.
    pub const fn rejected(&self) -> RejectReasons {
        RejectReasons(self.rejected)
    }
}

impl SwapNotice {
    /// [`Self::kind`], typed; `None` for a kind this build does not know.
    pub const fn kind(&self) -> Option<NoticeKind> {
        NoticeKind::from_wire(self.kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_flags_read_their_bits() {
        let record = CycleRecord {
            flags: cycle_flags::APPLIED | cycle_flags::LOCKSTEP,
            ..Default::default()
        };
        let flags = record.flags();
        assert!(flags.is_applied());
        assert!(flags.is_lockstep());
        assert!(!flags.is_deadline_missed());
        assert!(!flags.is_held());
        assert!(!flags.is_safe_torque());
        assert!(!flags.is_handover());
        assert!(!flags.is_fallback());
        assert!(flags.contains(cycle_flags::APPLIED | cycle_flags::LOCKSTEP));
        assert!(!flags.contains(cycle_flags::APPLIED | cycle_flags::HELD));
        assert_eq!(flags.names().collect::<Vec<_>>(), ["applied", "lockstep"]);
        assert_eq!(flags.to_string(), "applied|lockstep");
        assert_eq!(u32::from(flags), record.flags);
    }

    #[test]
    fn every_named_bit_is_one_distinct_bit() {
        for named in [
            SensorStatus::NAMED,
            CommandFlags::NAMED,
            CycleFlags::NAMED,
            RejectReasons::NAMED,
        ] {
            let mut all = 0;
            for (bit, name) in named {
                assert_eq!(bit.count_ones(), 1, "{name}");
                assert_eq!(all & bit, 0, "{name} reuses a bit");
                all |= bit;
            }
        }
        assert_eq!(CycleFlags(u32::MAX).names().count(), 7);
        assert_eq!(RejectReasons(u32::MAX).names().count(), 8);
    }

    #[test]
    fn reject_reasons_name_late_for_older_and_ahead_for_newer_seqs() {
        assert_eq!(reject_reason::LATE, 1 << 3, "the wire's bit 3");
        assert_eq!(reject_reason::AHEAD, 1 << 0, "the wire's bit 0");
        #[allow(deprecated)]
        let stale = reject_reason::STALE;
        assert_eq!(stale, reject_reason::AHEAD);
        let r = RejectReasons(reject_reason::LATE | reject_reason::FOREIGN);
        assert!(r.is_late() && r.is_foreign() && !r.is_ahead());
        assert_eq!(r.names().collect::<Vec<_>>(), ["foreign", "late"]);
    }

    #[test]
    fn unknown_bits_are_kept_and_shown() {
        let r = RejectReasons(reject_reason::IMPOSTOR | 1 << 20);
        assert_eq!(r.unknown(), 1 << 20);
        assert_eq!(r.to_string(), "impostor|0x100000");
        assert_eq!(format!("{r:?}"), "RejectReasons(impostor|0x100000)");
        assert_eq!(RejectReasons::default().to_string(), "-");
        assert!(RejectReasons::default().is_empty());
    }

    #[test]
    fn sensor_status_and_command_flags_views() {
        let s = SensorSample {
            status: sensor_status::HELD,
            ..Default::default()
        };
        assert!(s.status().is_held() && !s.status().is_lockstep());
        let c = TorqueCommand {
            flags: command_flags::STANDBY,
            ..Default::default()
        };
        assert!(c.flags().is_standby());
        assert!(!TorqueCommand::default().flags().is_standby());
    }

    #[test]
    fn notice_kinds_round_trip() {
        for kind in [NoticeKind::Swap, NoticeKind::Handover, NoticeKind::Fallback] {
            assert_eq!(NoticeKind::from_wire(kind.to_wire()), Some(kind));
        }
        assert_eq!(NoticeKind::from_wire(3), None);
        let notice = SwapNotice {
            kind: notice_kind::FALLBACK,
            ..Default::default()
        };
        assert_eq!(notice.kind().map(NoticeKind::name), Some("fallback"));
        for kind in [NoticeKind::Swap, NoticeKind::Handover, NoticeKind::Fallback] {
            assert_eq!(NoticeKind::from_name(kind.name()), Some(kind));
        }
        assert_eq!(NoticeKind::from_name("swaps"), None);
    }
}
