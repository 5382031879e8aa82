//! What a loop driver runs over, and nothing else: the hard path's four ports (the sensor hop
//! plant → controllers, the command hop controller → plant), the status boards a standby
//! follows its incumbent by, and the clock that says when a cycle starts and until when its
//! command may come. No IPC and no OS here: `torqueloop-transport` implements the ports over
//! iceoryx2 blackboards, `torqueloop-rt` the clock on CLOCK_MONOTONIC, and [`memory`] both
//! in one thread, so the offline simulation runs the same driver code as the processes.
//!
//! The contract every implementation keeps (the drivers rely on it): after construction no
//! call allocates, locks or blocks, except [`SensorRx::wait_event`] and [`CommandRx::watch`],
//! which say so; a reader hands out each new value once.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

use std::time::Duration;

use torqueloop_wire::{ControllerStatus, SensorSample, TorqueCommand};

pub mod memory;

/// Which board a command came through, for the plant's checks: board `index` of command
/// source `source` (index 0 is the plain board `command/<source>`, and a bound plant's keyed
/// board of the first controller start; `torqueloop_proto::bind`). A board admits one writer,
/// so the port *is* the source: a command whose `source_id` is not [`PortId::source`] is an
/// impostor by construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PortId {
    source: u32,
    index: u32,
}

impl PortId {
    /// The (plain) command board of `source`.
    pub fn board(source: u32) -> Self {
        Self::board_at(source, 0)
    }
    /// Board `index` of `source`: its keyed board of controller start `index`
    /// (`torqueloop_proto::bind`); index 0 is also the plain board.
    pub fn board_at(source: u32, index: u32) -> Self {
        Self { source, index }
    }
    /// The board's index among its source's boards ([`PortId::board_at`]).
    pub fn board_index(self) -> u32 {
        self.index
    }
    /// The source whose board this is.
    pub fn source(self) -> u32 {
        self.source
    }
}

/// The plant's end of the sensor hop.
pub trait SensorTx {
    /// Publishes sample k (and, where the port has one, notifies its event). `false` if it was
    /// lost.
    fn publish(&mut self, sample: &SensorSample) -> bool;
    /// Controllers (and monitors) reading samples now.
    fn readers(&self) -> usize;
}

/// A controller's end of the sensor hop.
pub trait SensorRx {
    /// The newest sample, if it is not the one handed out last (by `(seq, publish_ns)`); never
    /// blocks.
    fn receive(&mut self) -> Option<SensorSample>;
    /// With an event: blocks until the plant notifies or `timeout` passes; `true` if
    /// notified. Without one: returns `false` at once.
    fn wait_event(&self, timeout: Duration) -> bool;
    /// Whether a plant is writing samples.
    fn plant_present(&self) -> bool;
}

/// A controller's end of the command hop.
pub trait CommandTx {
    /// Publishes the command (its `source_id` should be [`CommandTx::source`]). `false` if lost.
    fn publish(&mut self, command: &TorqueCommand) -> bool;
    /// The source id this port writes for.
    fn source(&self) -> u32;
}

/// The plant's end of the command hop.
pub trait CommandRx {
    /// Why [`CommandRx::watch`] failed.
    type Error;
    /// Hands every command that arrived since the last call to `f`, with the board it came
    /// through, and returns how many. Never blocks.
    fn drain(&mut self, f: impl FnMut(&TorqueCommand, PortId)) -> usize {
        self.drain_where(|_| u64::MAX, f)
    }
    /// [`CommandRx::drain`], reading of each watched source only the boards whose bit is set in
    /// `boards(source)` (bit i: board i, [`PortId::board_at`]; a bound plant skips boards nobody
    /// may write yet, and retired ones).
    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize;
    /// Controllers able to send now: watched boards with a writer.
    fn writers(&self) -> usize;
    /// Starts watching `source`'s commands (the value on its board now counts as seen). May
    /// allocate and make system calls: call at start-up or off the hard path.
    fn watch(&mut self, source: u32) -> Result<(), Self::Error>;
    /// Stops watching `source`.
    fn unwatch(&mut self, source: u32);
    /// Whether `source` is watched.
    fn watches(&self, source: u32) -> bool;
}

/// A controller's status board, where the standbys that follow it read its θ̂.
pub trait StatusBoardTx {
    /// Writes the status of the seq just answered.
    fn publish(&mut self, status: &ControllerStatus);
}

/// No status board: a controller that no standby can follow (nothing is written).
impl<T: StatusBoardTx> StatusBoardTx for Option<T> {
    fn publish(&mut self, status: &ControllerStatus) {
        if let Some(board) = self {
            board.publish(status);
        }
    }
}

/// The status boards of the configured sources, as a follower reads them.
pub trait StatusBoardRx {
    /// `source`'s status of `seq`, if its board still holds it.
    fn of(&self, source: u32, seq: u64) -> Option<ControllerStatus>;
}

/// When one cycle started, as [`LoopClock::start`] gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleStart {
    /// When the cycle was due: k · period (lockstep) or its tick.
    pub ideal_ns: u64,
    /// When it started.
    pub actual_ns: u64,
    /// Ticks skipped before it because the wake-up was that late (0 in lockstep).
    pub overruns: u64,
}

/// The plant's clock: when cycle k starts, until when its command may come, and now.
pub trait LoopClock {
    /// Whether time is simulated (a lockstep run: the plant waits for every command).
    fn is_lockstep(&self) -> bool;
    /// Starts cycle `seq` (at once in lockstep, at its tick in real time).
    fn start(&mut self, seq: u64) -> CycleStart;
    /// Until when the plant waits for the command of the cycle that `started` and whose
    /// sample went out at `publish_ns`.
    fn command_deadline(&self, started: &CycleStart, publish_ns: u64) -> u64;
    /// The time now, on the clock's time base (ns).
    fn now_ns(&self) -> u64;
}
