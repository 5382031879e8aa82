//! The Zenoh bridge: a fourth process on each host that takes each torqueloop instance beyond
//! the host. It subscribes to every instance's `cycle`, `status` and `swap-events` services
//! (fan-out services: a subscriber never disturbs the loop) and publishes them on Zenoh under
//! `torqueloop/<host>/<instance>/…` as JSON ([`keys`]), with per-second latency summaries and a
//! live line per instance ([`monitor`]); it serves remote `switch` and `handover` only with
//! `--allow-remote-control`, only to sessions Zenoh authenticated and its access control
//! admits ([`security`], [`control`]). The same binary carries the command line that talks to
//! bridges ([`client`]: `fleet`, `watch`, `switch --connect`, `handover --connect`).
//!
//! See docs/fleet.md.
#![deny(missing_docs)]

pub mod client;
pub mod control;
pub mod discover;
pub mod keys;
pub mod monitor;
pub mod security;
pub mod serve;
