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
//! `torqueloop_ports`', what a loop driver needs of its ports, so that the same driver runs
//! over in-memory ports (`torqueloop_ports::memory`). Here `CommandRx::Error` is
//! [`TransportError`]. Each call's cost is on its implementation in [`blackboard`].
#![deny(missing_docs)]

use std::time::Duration;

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

pub use torqueloop_ports::{
    CommandRx, CommandTx, PortId, SensorRx, SensorTx, StatusBoardRx, StatusBoardTx,
};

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
