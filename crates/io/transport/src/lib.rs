//! The hard path's two hops — sensor sample plant → controllers, torque command controller →
//! plant — behind four small port traits, with two iceoryx2 0.10 implementations chosen by
//! `ipc.transport`:
//!
//! * [`blackboard`] (the default): iceoryx2's blackboard pattern. One board
//!   `torqueloop/<instance>/sensor` (key 0 → [`SensorSample`], the plant its only writer) and one
//!   board per command source `torqueloop/<instance>/command/<source>` (key 0 →
//!   [`TorqueCommand`], that source's controller its only writer). A reader polls the entry's
//!   generation counter (one atomic load) and copies the value only when it moved; a new value
//!   is one whose `(seq, stamp)` differs from the last one handed out. Measured on this machine
//!   at the loop's 400 Hz cadence: 1.2–1.4 µs round trip p50.
//! * [`pubsub`]: today's publish-subscribe services (`torqueloop/<instance>/sensor` and
//!   `…/command`, see `torqueloop_proto::ipc`), unchanged behaviour: 6.3–8.6 µs p50 at 400 Hz,
//!   and one heap allocation per loan (iceoryx2 0.10's `Rc`, upstream issue #101).
//!
//! For the `event` wait strategy both carry the `torqueloop/<instance>/sample-ready` event: the
//! plant's [`SensorTx::publish`] notifies it, a controller blocks in [`SensorRx::wait_event`].
//!
//! After construction no call of a port allocates, locks, prints or makes a system call other
//! than the event's notify/wait (see each call's cost; `tests/allocations.rs` counts). Ports are
//! single-threaded (`ipc::Service`): create them on the thread that uses them.
//!
//! The enums [`SensorWriter`], [`SensorReader`], [`CommandWriter`] and [`CommandReader`] pick
//! an implementation at run time with static dispatch (one `match` per call).
#![deny(missing_docs)]

use std::time::Duration;

use torqueloop_proto::{SensorSample, TorqueCommand};

pub mod blackboard;
pub mod pubsub;

/// The iceoryx2 service flavour of every port here.
pub use torqueloop_proto::ipc::Service;

/// Command sources one [`CommandRx`] may watch at once on the blackboard transport (the active
/// source, a handover target, the backup, one spare).
pub const MAX_WATCHED: usize = 4;

/// Which iceoryx2 pattern carries the hard path (`ipc.transport`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum Transport {
    /// iceoryx2 blackboard, one board per writer (the default).
    #[default]
    Blackboard,
    /// iceoryx2 publish-subscribe (the services of layout 2).
    PubSub,
}

impl Transport {
    /// The config spelling: `"blackboard"` or `"pubsub"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Blackboard => "blackboard",
            Self::PubSub => "pubsub",
        }
    }
}

impl core::fmt::Display for Transport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::str::FromStr for Transport {
    type Err = TransportError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "blackboard" => Ok(Self::Blackboard),
            "pubsub" => Ok(Self::PubSub),
            other => Err(TransportError::UnknownTransport(other.to_owned())),
        }
    }
}

impl From<torqueloop_config::TransportKind> for Transport {
    /// The transport `ipc.transport` names.
    fn from(kind: torqueloop_config::TransportKind) -> Self {
        match kind {
            torqueloop_config::TransportKind::Pubsub => Self::PubSub,
            torqueloop_config::TransportKind::Blackboard => Self::Blackboard,
        }
    }
}

/// What went wrong setting up a port. Every message says what to do.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// `ipc.transport` is neither spelling.
    #[error("unknown ipc.transport {0:?}: use \"blackboard\" or \"pubsub\"")]
    UnknownTransport(String),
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

/// Which port a command came through, for the plant's authority check
/// (`plant::authority::Bindings`).
///
/// * pub/sub: the publisher's `UniquePublisherId` value; any publisher may claim any source id,
///   so the plant binds the id to the first port that claims it.
/// * blackboard: the board of one source ([`PortId::board`]); iceoryx2 admits one writer per
///   board, so the port *is* the source: a command whose `source_id` is not
///   [`PortId::board_source`] is an impostor by construction, and no second process can write
///   the board while its controller lives (its writer creation fails: [`TransportError::WriterTaken`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PortId(u128);

/// The tag bit of blackboard port ids (iceoryx2's unique ids never set it in practice: they
/// are generated from a 64-bit-ish counter and pid; the tag keeps the two spaces apart).
const BOARD_TAG: u128 = 1 << 127;

impl PortId {
    /// A pub/sub publisher's id value.
    pub fn publisher(value: u128) -> Self {
        Self(value & !BOARD_TAG)
    }
    /// The (plain) command board of `source`.
    pub fn board(source: u32) -> Self {
        Self::board_at(source, 0)
    }
    /// Board `index` of `source`: its keyed board of controller start `index`
    /// (`torqueloop_proto::bind`); index 0 is also the plain board.
    pub fn board_at(source: u32, index: u32) -> Self {
        Self(BOARD_TAG | (u128::from(index) << 32) | u128::from(source))
    }
    /// The board index of a board port ([`PortId::board_at`]); `None` for a pub/sub publisher.
    pub fn board_index(self) -> Option<u32> {
        (self.0 & BOARD_TAG != 0).then_some((self.0 >> 32) as u32)
    }
    /// The raw value (what `Bindings::admit` takes as `port`).
    pub fn value(self) -> u128 {
        self.0
    }
    /// The source whose board this is; `None` for a pub/sub publisher.
    pub fn board_source(self) -> Option<u32> {
        (self.0 & BOARD_TAG != 0).then_some(self.0 as u32)
    }
}

/// The plant's end of the sensor hop.
pub trait SensorTx {
    /// Publishes sample k and, with the event enabled, notifies `sample-ready`. `false` if it
    /// was lost (pub/sub: no loan). Cost: blackboard: one copy into the board (lock-free, no
    /// allocation); pub/sub: a loan (one heap allocation, unless [`SensorTx::prepare`] took it)
    /// and a send; event: + one `notify` (a datagram per listener, 8–22 µs measured).
    fn publish(&mut self, sample: &SensorSample) -> bool;
    /// Warms the next publish (the plant calls it in its spin margin): pub/sub loans the next
    /// sample now; blackboard does nothing.
    fn prepare(&mut self) {}
    /// Controllers (and monitors) reading samples now. A few atomic loads.
    fn readers(&self) -> usize;
    /// Makes connections to readers that joined (pub/sub `update_connections`, which allocates);
    /// blackboard readers need none. Call at start-up, off the hard path.
    fn connect(&mut self) {}
}

/// A controller's end of the sensor hop.
pub trait SensorRx {
    /// The newest sample, if it is not the one handed out last (by `(seq, publish_ns)`); never
    /// blocks. Cost: blackboard: one atomic load when nothing is new, else a 72-byte copy;
    /// pub/sub: drains the subscriber's queue (no allocation).
    fn receive(&mut self) -> Option<SensorSample>;
    /// With the event enabled: blocks until the plant notifies or `timeout` passes (whole
    /// milliseconds, as iceoryx2 rounds); `true` if notified. Without it: returns `false` at once.
    fn wait_event(&self, timeout: Duration) -> bool;
    /// Makes connections to the publisher (pub/sub only); call at start-up.
    fn connect(&mut self) {}
    /// Whether a plant is writing samples (a writer/publisher exists). A few atomic loads.
    fn plant_present(&self) -> bool;
}

/// A controller's end of the command hop.
pub trait CommandTx {
    /// Publishes the command (its `source_id` should be [`CommandTx::source`]). `false` if lost.
    /// Cost as [`SensorTx::publish`] without the event.
    fn publish(&mut self, command: &TorqueCommand) -> bool;
    /// Warms the next publish (pub/sub loans the next sample).
    fn prepare(&mut self) {}
    /// The source id this port writes for.
    fn source(&self) -> u32;
    /// Makes connections to the plant (pub/sub only); call at start-up.
    fn connect(&mut self) {}
}

/// The plant's end of the command hop.
pub trait CommandRx {
    /// Hands every command that arrived since the last call to `f`, with the port it came
    /// through, and returns how many. Never blocks. Cost: blackboard: one atomic load per
    /// watched source, plus a 112-byte copy per new command; pub/sub: drains the queue.
    fn drain(&mut self, f: impl FnMut(&TorqueCommand, PortId)) -> usize;
    /// [`CommandRx::drain`], reading of each watched source only the boards whose bit is set in
    /// `boards(source)` (bit i: board i, [`PortId::board_at`]; a bound plant skips boards nobody
    /// may write yet, and retired ones). Pub/sub has no boards: all of it. Cost: blackboard: one
    /// call of `boards` per source and one atomic load per board read.
    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize {
        let _ = boards;
        self.drain(f)
    }
    /// Controllers able to send now: blackboard: watched boards with a writer; pub/sub:
    /// publishers on the command service. A few atomic loads per source.
    fn writers(&self) -> usize;
    /// Starts watching `source`'s commands (blackboard: opens, or creates, its board and a
    /// reader; the value on the board now counts as seen). Allocates and makes system calls:
    /// call at start-up or off the hard path. Pub/sub: every source is always heard; no-op.
    fn watch(&mut self, source: u32) -> Result<(), TransportError>;
    /// Stops watching `source` (drops its reader). Pub/sub: no-op.
    fn unwatch(&mut self, source: u32);
    /// Whether `source` is watched (pub/sub: always `true`).
    fn watches(&self, source: u32) -> bool;
    /// Makes connections to publishers (pub/sub only); call at start-up.
    fn connect(&mut self) {}
}

/// Options of the sensor ports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorOptions {
    /// Create the `sample-ready` notifier (plant) or listener (controller): `ipc.wait = "event"`.
    pub event: bool,
}

macro_rules! dispatch {
    ($self:ident, $x:ident => $e:expr) => {
        match $self {
            Self::Blackboard($x) => $e,
            Self::PubSub($x) => $e,
        }
    };
}

/// The plant's sensor port of either transport.
// One per process, made once at start-up; boxing the larger variant would add a pointer
// chase (a cold cache line at 400 Hz) to every hard-path call.
#[allow(clippy::large_enum_variant)]
pub enum SensorWriter {
    /// [`blackboard::SensorTx`].
    Blackboard(blackboard::SensorTx),
    /// [`pubsub::SensorTx`].
    PubSub(pubsub::SensorTx),
}

impl SensorWriter {
    /// Opens the plant's sensor port of `transport` on `node`.
    pub fn open(
        transport: Transport,
        node: &iceoryx2::node::Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        Ok(match transport {
            Transport::Blackboard => {
                Self::Blackboard(blackboard::SensorTx::open(node, instance, options)?)
            }
            Transport::PubSub => Self::PubSub(pubsub::SensorTx::open(node, instance, options)?),
        })
    }
}

impl SensorTx for SensorWriter {
    #[inline]
    fn publish(&mut self, sample: &SensorSample) -> bool {
        dispatch!(self, p => p.publish(sample))
    }
    #[inline]
    fn prepare(&mut self) {
        dispatch!(self, p => p.prepare())
    }
    fn readers(&self) -> usize {
        dispatch!(self, p => p.readers())
    }
    fn connect(&mut self) {
        dispatch!(self, p => p.connect())
    }
}

/// A controller's sensor port of either transport.
// One per process, made once at start-up; boxing the larger variant would add a pointer
// chase (a cold cache line at 400 Hz) to every hard-path call.
#[allow(clippy::large_enum_variant)]
pub enum SensorReader {
    /// [`blackboard::SensorRx`].
    Blackboard(blackboard::SensorRx),
    /// [`pubsub::SensorRx`].
    PubSub(pubsub::SensorRx),
}

impl SensorReader {
    /// Opens a controller's sensor port of `transport` on `node`.
    pub fn open(
        transport: Transport,
        node: &iceoryx2::node::Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        Ok(match transport {
            Transport::Blackboard => {
                Self::Blackboard(blackboard::SensorRx::open(node, instance, options)?)
            }
            Transport::PubSub => Self::PubSub(pubsub::SensorRx::open(node, instance, options)?),
        })
    }
}

impl SensorRx for SensorReader {
    #[inline]
    fn receive(&mut self) -> Option<SensorSample> {
        dispatch!(self, p => p.receive())
    }
    fn wait_event(&self, timeout: Duration) -> bool {
        dispatch!(self, p => p.wait_event(timeout))
    }
    fn connect(&mut self) {
        dispatch!(self, p => p.connect())
    }
    fn plant_present(&self) -> bool {
        dispatch!(self, p => p.plant_present())
    }
}

/// A controller's command port of either transport.
// One per process, made once at start-up; boxing the larger variant would add a pointer
// chase (a cold cache line at 400 Hz) to every hard-path call.
#[allow(clippy::large_enum_variant)]
pub enum CommandWriter {
    /// [`blackboard::CommandTx`].
    Blackboard(blackboard::CommandTx),
    /// [`pubsub::CommandTx`].
    PubSub(pubsub::CommandTx),
}

impl CommandWriter {
    /// Opens the command port of source `source` of `transport` on `node`.
    pub fn open(
        transport: Transport,
        node: &iceoryx2::node::Node<Service>,
        instance: &str,
        source: u32,
    ) -> Result<Self, TransportError> {
        Ok(match transport {
            Transport::Blackboard => {
                Self::Blackboard(blackboard::CommandTx::open(node, instance, source)?)
            }
            Transport::PubSub => Self::PubSub(pubsub::CommandTx::open(node, instance, source)?),
        })
    }

    /// Opens the keyed command board `name` of `source` (`torqueloop_proto::bind`): blackboard
    /// only, since a publish-subscribe service cannot be bound to one writer.
    pub fn open_keyed(
        transport: Transport,
        node: &iceoryx2::node::Node<Service>,
        instance: &str,
        source: u32,
        name: &str,
    ) -> Result<Self, TransportError> {
        match transport {
            Transport::Blackboard => Ok(Self::Blackboard(blackboard::CommandTx::open_keyed(
                node, instance, source, name,
            )?)),
            Transport::PubSub => Err(TransportError::Service {
                service: name.to_owned(),
                reason: "a run key binds a controller to a board of its own, which needs ipc.transport = \"blackboard\" (the default)".into(),
            }),
        }
    }
}

impl CommandTx for CommandWriter {
    #[inline]
    fn publish(&mut self, command: &TorqueCommand) -> bool {
        dispatch!(self, p => p.publish(command))
    }
    #[inline]
    fn prepare(&mut self) {
        dispatch!(self, p => p.prepare())
    }
    fn source(&self) -> u32 {
        dispatch!(self, p => p.source())
    }
    fn connect(&mut self) {
        dispatch!(self, p => p.connect())
    }
}

/// The plant's command port of either transport.
// One per process, made once at start-up; boxing the larger variant would add a pointer
// chase (a cold cache line at 400 Hz) to every hard-path call.
#[allow(clippy::large_enum_variant)]
pub enum CommandReader {
    /// [`blackboard::CommandRx`].
    Blackboard(blackboard::CommandRx),
    /// [`pubsub::CommandRx`].
    PubSub(pubsub::CommandRx),
}

impl CommandReader {
    /// Opens the plant's command port of `transport`: pub/sub on `node`; blackboard on a node of
    /// its own ([`blackboard::CommandRx::NODE`]), watching nothing yet: call
    /// [`CommandRx::watch`] for the active source.
    pub fn open(
        transport: Transport,
        node: &iceoryx2::node::Node<Service>,
        instance: &str,
    ) -> Result<Self, TransportError> {
        Ok(match transport {
            Transport::Blackboard => Self::Blackboard(blackboard::CommandRx::new(instance)?),
            Transport::PubSub => Self::PubSub(pubsub::CommandRx::open(node, instance)?),
        })
    }

    /// Watches `source` on its keyed boards ([`blackboard::CommandRx::watch_keyed`]);
    /// blackboard only.
    pub fn watch_keyed(&mut self, source: u32, names: &[String]) -> Result<(), TransportError> {
        match self {
            Self::Blackboard(b) => b.watch_keyed(source, names),
            Self::PubSub(_) => Err(TransportError::Service {
                service: names.first().cloned().unwrap_or_default(),
                reason: "a run key binds a controller to a board of its own, which needs ipc.transport = \"blackboard\" (the default)".into(),
            }),
        }
    }
}

impl CommandRx for CommandReader {
    #[inline]
    fn drain(&mut self, f: impl FnMut(&TorqueCommand, PortId)) -> usize {
        dispatch!(self, p => p.drain(f))
    }
    #[inline]
    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize {
        dispatch!(self, p => p.drain_where(boards, f))
    }
    fn writers(&self) -> usize {
        dispatch!(self, p => p.writers())
    }
    fn watch(&mut self, source: u32) -> Result<(), TransportError> {
        dispatch!(self, p => p.watch(source))
    }
    fn unwatch(&mut self, source: u32) {
        dispatch!(self, p => p.unwatch(source))
    }
    fn watches(&self, source: u32) -> bool {
        dispatch!(self, p => p.watches(source))
    }
    fn connect(&mut self) {
        dispatch!(self, p => p.connect())
    }
}

/// `torqueloop/<instance>/sample-ready`, the event of `ipc.wait = "event"` (both transports).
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
