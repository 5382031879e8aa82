//! Real-time host plumbing for torqueloop: the one crate that talks to the OS.
//!
//! Everything a control process needs before its loop starts, on the calling thread:
//!
//! - **pin** the thread to one CPU core (via `core_affinity`),
//! - switch it to **`SCHED_FIFO`** at a given priority,
//! - **`mlockall`**`(MCL_CURRENT | MCL_FUTURE)` so no page is ever swapped or faulted lazily,
//! - **prefault the stack** so its pages are mapped (and locked) before the first deadline,
//!
//! all through [`apply`], which never fails hard: each item is granted or refused with a reason
//! ([`RtOutcome`]), so the same binary runs on a tuned rig and on a laptop.
//!
//! Then the loop itself: an **absolute periodic clock** on `CLOCK_MONOTONIC`
//! ([`PeriodicClock`], `clock_nanosleep(TIMER_ABSTIME)` plus an optional busy-spin margin, with
//! overrun skipping instead of catch-up bursts), and **shutdown signals** (SIGINT and SIGTERM set
//! a flag, [`Shutdown`]). [`set_timer_slack_ns`] trims the kernel's timer slack for the thread.
//!
//! [`process`] holds the launcher's child plumbing: children that die with it
//! ([`process::die_with_parent`]) and the per-instance run lock ([`process::InstanceLock`]).
//!
//! [`helpers::Helpers`] owns a process's helper threads: spawned by name off the loop's cores,
//! stopped and joined within a bound on every exit path.
//!
//! [`CountingAllocator`] lets each binary count the allocations its loop makes (none).
//!
//! Linux only.
#![deny(missing_docs)]

mod alloc;
mod clock;
pub mod helpers;
pub mod host;
pub mod process;
mod setup;
mod shutdown;

pub use alloc::{allocations, live_heap_bytes, AllocationCounts, CountingAllocator};
pub use clock::{
    monotonic_ns, relax, sleep_until_ns, spin_until_ns, CycleClock, CycleStart, PeriodicClock, Tick,
};
pub use setup::{apply, enter_loop, set_timer_slack_ns, RtItem, RtOutcome, RtRequest};
pub use shutdown::{signal_process, Shutdown};
/// The clock's trait, which [`CycleClock`] implements (the loop drivers take it).
pub use torqueloop_ports::LoopClock;

#[cfg(test)]
mod tests;
