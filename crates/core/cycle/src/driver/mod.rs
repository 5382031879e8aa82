//! The loop drivers: each side's whole cycle order, over the port and clock traits of
//! `torqueloop_ports`. The processes hand them iceoryx2 ports and CLOCK_MONOTONIC and wire
//! their helpers in through the `…Links` traits; [`crate::simulate`] hands them in-memory
//! ports and virtual time in one thread. Lockstep equals the offline simulation because both
//! run this code.

pub mod controller;
pub mod plant;

pub use controller::{ControllerDriver, ControllerLinks, ControllerPorts, Served};
pub use plant::{LoopCounts, PlantDriver, PlantEnd, PlantLinks, PlantOutcome, PlantPorts};
