//! The torqueloop protocol: the fixed-size samples the processes exchange through iceoryx2,
//! the names and QoS of the services that carry them, and the iceoryx2 set-up every process
//! shares.
//!
//! One module per job:
//!
//! * [`wire`]: the `#[repr(C)]`, `ZeroCopySend` payloads and [`LAYOUT_VERSION`], their layouts
//!   pinned at compile time and documented byte for byte in `docs/protocol.md`;
//! * [`flags`]: the bits of the wire's `u32` fields ([`cycle_flags`], [`reject_reason`], …) and
//!   typed views over them ([`CycleFlags`], [`RejectReasons`], …);
//! * [`services`]: service names and their QoS; [`nodes`]: process (node) names;
//! * [`ipc`]: nodes, services and ports with that QoS, the zero-copy publish helpers, the
//!   listing of live nodes; [`access`]: the owner-only check of an instance's files;
//! * [`request`]: the request-response client (swap and handover requests);
//! * [`error`]: [`IpcError`] and [`RequestError`], what failed and what to do.
//!
//! Everything a caller used before the split stays at its old path: the wire types, flags and
//! text helpers are re-exported here, `ipc::request_switch` and `ipc::request_handover` in
//! [`ipc`].
#![deny(missing_docs)]

pub mod access;
pub mod bind;
pub mod clean;
pub mod error;
pub mod ipc;
pub mod layouts;
pub mod nodes;
pub mod request;
pub mod services;

pub use error::{IpcError, RequestError, ServiceKind};
// The wire types and flags are the pure `torqueloop-wire` crate's, sent here with
// iceoryx2 (its `zero-copy` feature).
pub use flags::{
    command_flags, cycle_flags, notice_kind, reject_reason, sensor_status, CommandFlags,
    CycleFlags, NoticeKind, RejectReasons, SensorStatus,
};
pub use layouts::{FieldLayout, TypeLayout};
pub use torqueloop_wire::{flags, wire};
pub use wire::*;
