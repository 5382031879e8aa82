//! The hard path's two hops — sensor sample plant → controllers, torque command controller →
//! plant — over iceoryx2 0.10's blackboard pattern ([`blackboard`]), behind four small port
//! traits: one board `torqueloop/<instance>/sensor` (the plant its only writer) and one board
//! per command source `torqueloop/<instance>/command/<source>` (that source's controller its
//! only writer). A reader polls the entry's generation counter (one atomic load) and copies the
//! value only when it moved; a new value is one whose `(seq, stamp)` differs from the last one
//! handed out. Measured on this machine at the loop's 400 Hz cadence: 1.2–1.5 µs round trip p50
//! (docs/benchmarks.md).
//!
//! This is the one hard path. Publish-subscribe carries only the fan-out to monitors (cycle
//! records, status, notices: `torqueloop_proto::ipc`) and stays a rung of `loopbench ladder`;
//! it is not a transport of the loop (it allocated per loan in iceoryx2 0.10, and cannot tell
//! whose commands it carries).
//!
//! For the `event` wait strategy the plant's [`SensorTx::publish`] also notifies the
//! `torqueloop/<instance>/sample-ready` event and a controller blocks in
//! [`SensorRx::wait_event`].
//!
//! After construction no call of a port allocates, locks, prints or makes a system call other
//! than the event's notify/wait (see each call's cost; `tests/allocations.rs` counts). Ports are
//! single-threaded (`ipc::Service`): create them on the thread that uses them. The traits are
//! what a loop needs of its ports, so that the same loop runs over in-memory ports.
#![deny(missing_docs)]

use std::time::Duration;

use torqueloop_proto::{SensorSample, TorqueCommand};

pub mod blackboard;

pub use blackboard::{CommandReader, CommandWriter, SensorReader, SensorWriter};

/// The iceoryx2 service flavour of every port here.
pub use torqueloop_proto::ipc::Service;

/// Command sources one [`CommandRx`] may watch at once on the blackboard transport (the active
/// source, a handover target, the backup, one spare).
pub const MAX_WATCHED: usize = 4;

/// What went wrong setting up a port. Every message says what to do.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// A service could not be opened or created.
    #[error("cannot open {service}: {reason}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's (or proto's) error.
        reason: String,
    },
    /// A port could not be created on an open service.
    #[error("cannot create the {port} port of {service}: {reason}")]
    Port {
        /// Which port (writer, reader, publisher, subscriber, notifier, listener).
        port: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// The service's single writer (or publisher) slot is held by a live process: on a command
    /// board that is another controller with this source id, on the sensor another plant.
    #[error("the writer slot of {service} is held by {holders}: only one process may write it; stop that process, or use another source id / ipc.instance")]
    WriterTaken {
        /// The service name.
        service: String,
        /// "name (pid N)" of each holder.
        holders: String,
    },
    /// [`MAX_WATCHED`] sources are watched already.
    #[error("cannot watch command source {source_id}: {max} sources are watched already; unwatch one first")]
    TooManySources {
        /// The source asked for.
        source_id: u32,
        /// [`MAX_WATCHED`].
        max: usize,
    },
}

/// Which board a command came through, for the plant's checks: board `index` of command
/// source `source` (index 0 is the plain board `command/<source>`, and a bound plant's keyed
/// board of the first controller start; `torqueloop_proto::bind`). iceoryx2 admits one writer
/// per board, so the port *is* the source: a command whose `source_id` is not
/// [`PortId::source`] is an impostor by construction, and no second process can write the
/// board while its controller lives (its writer creation fails: [`TransportError::WriterTaken`]).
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
    /// Publishes sample k and, with the event enabled, notifies `sample-ready`. `false` if it
    /// was lost. Cost: one copy into the board (lock-free, no allocation); event: + one
    /// `notify` (a datagram per listener, 8–22 µs measured).
    fn publish(&mut self, sample: &SensorSample) -> bool;
    /// Controllers (and monitors) reading samples now. A few atomic loads.
    fn readers(&self) -> usize;
}

/// A controller's end of the sensor hop.
pub trait SensorRx {
    /// The newest sample, if it is not the one handed out last (by `(seq, publish_ns)`); never
    /// blocks. Cost: one atomic load per writer generation when nothing is new, else a 72-byte
    /// copy.
    fn receive(&mut self) -> Option<SensorSample>;
    /// With the event enabled: blocks until the plant notifies or `timeout` passes (whole
    /// milliseconds, as iceoryx2 rounds); `true` if notified. Without it: returns `false` at once.
    fn wait_event(&self, timeout: Duration) -> bool;
    /// Whether a plant is writing samples (the board has a writer). A few atomic loads.
    fn plant_present(&self) -> bool;
}

/// A controller's end of the command hop.
pub trait CommandTx {
    /// Publishes the command (its `source_id` should be [`CommandTx::source`]). `false` if lost.
    /// Cost as [`SensorTx::publish`] without the event.
    fn publish(&mut self, command: &TorqueCommand) -> bool;
    /// The source id this port writes for.
    fn source(&self) -> u32;
}

/// The plant's end of the command hop.
pub trait CommandRx {
    /// Hands every command that arrived since the last call to `f`, with the board it came
    /// through, and returns how many. Never blocks. Cost: one atomic load per watched board
    /// and writer generation, plus a 112-byte copy per new command.
    fn drain(&mut self, f: impl FnMut(&TorqueCommand, PortId)) -> usize {
        self.drain_where(|_| u64::MAX, f)
    }
    /// [`CommandRx::drain`], reading of each watched source only the boards whose bit is set in
    /// `boards(source)` (bit i: board i, [`PortId::board_at`]; a bound plant skips boards nobody
    /// may write yet, and retired ones). Cost: one call of `boards` per source and one atomic
    /// load per board read.
    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize;
    /// Controllers able to send now: watched boards with a writer. A few atomic loads per
    /// source.
    fn writers(&self) -> usize;
    /// Starts watching `source`'s commands (opens, or creates, its board and a reader; the
    /// value on the board now counts as seen). Allocates and makes system calls: call at
    /// start-up or off the hard path.
    fn watch(&mut self, source: u32) -> Result<(), TransportError>;
    /// Stops watching `source` (drops its reader).
    fn unwatch(&mut self, source: u32);
    /// Whether `source` is watched.
    fn watches(&self, source: u32) -> bool;
}

/// Options of the sensor ports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorOptions {
    /// Create the `sample-ready` notifier (plant) or listener (controller): `ipc.wait = "event"`.
    pub event: bool,
}

/// `torqueloop/<instance>/sample-ready`, the event of `ipc.wait = "event"`.
fn sample_event(
    node: &iceoryx2::node::Node<Service>,
    instance: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, TransportError> {
    torqueloop_proto::ipc::sample_event(node, instance).map_err(|e| TransportError::Service {
        service: torqueloop_proto::services::sample_event(instance),
        reason: e.to_string(),
    })
}

/// The plant's `sample-ready` notifier, if `options.event`.
fn notifier(
    node: &iceoryx2::node::Node<Service>,
    instance: &str,
    options: SensorOptions,
) -> Result<Option<iceoryx2::port::notifier::Notifier<Service>>, TransportError> {
    if !options.event {
        return Ok(None);
    }
    sample_event(node, instance)?
        .notifier_builder()
        .create()
        .map(Some)
        .map_err(|e| TransportError::Port {
            port: "notifier",
            service: torqueloop_proto::services::sample_event(instance),
            reason: format!("{e:?}"),
        })
}

/// A controller's `sample-ready` listener, if `options.event`.
fn listener(
    node: &iceoryx2::node::Node<Service>,
    instance: &str,
    options: SensorOptions,
) -> Result<Option<iceoryx2::port::listener::Listener<Service>>, TransportError> {
    if !options.event {
        return Ok(None);
    }
    sample_event(node, instance)?
        .listener_builder()
        .create()
        .map(Some)
        .map_err(|e| TransportError::Port {
            port: "listener",
            service: torqueloop_proto::services::sample_event(instance),
            reason: format!("{e:?}"),
        })
}

/// Blocks on `listener` up to `timeout`; `true` if notified.
fn wait_on(
    listener: Option<&iceoryx2::port::listener::Listener<Service>>,
    timeout: Duration,
) -> bool {
    match listener {
        Some(l) => l.timed_wait(|_| {}, timeout).is_ok_and(|n| n > 0),
        None => false,
    }
}

/// "name (pid N)" of the live nodes among `ids` (node id values) on `instance`, else "a dead
/// node" per unknown id.
fn holders(instance: &str, ids: &[u128]) -> String {
    let nodes = torqueloop_proto::ipc::live_nodes(instance, |_| true);
    let named: Vec<String> = ids
        .iter()
        .map(|id| match nodes.iter().find(|n| n.id == *id) {
            Some(n) => n.to_string(),
            None => "a node that is not alive (it is cleaned up at the next start)".to_owned(),
        })
        .collect();
    if named.is_empty() {
        "an unknown process".to_owned()
    } else {
        named.join(", ")
    }
}
