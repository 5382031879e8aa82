//! The wire types of torqueloop and their flag bits: the fixed-size, `#[repr(C)]` samples,
//! commands, statuses, records and notices the processes exchange, with their layouts pinned
//! at compile time and documented in docs/protocol.md. No IPC here: the pure core (the cycle,
//! the offline simulation) uses these types as plain values; with the `zero-copy` feature
//! (torqueloop-proto turns it on) each derives iceoryx2's `ZeroCopySend` with its type name.
#![deny(missing_docs)]

pub mod flags;
pub mod wire;

pub use flags::{
    command_flags, cycle_flags, notice_kind, reject_reason, sensor_status, CommandFlags,
    CycleFlags, NoticeKind, RejectReasons, SensorStatus,
};
pub use wire::*;
