//! iceoryx2 set-up shared by the processes: one isolated configuration per instance, the node,
//! the services with this protocol's QoS ([`crate::services`]), their ports, the zero-copy
//! publish helpers and the listing of live nodes.
//!
//! The request-response client lives in [`crate::request`]; [`request_switch`] and
//! [`request_handover`] are re-exported here, where callers have always found them.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

pub use crate::error::{IpcError, ServiceKind};
pub use crate::request::{request, request_handover, request_switch};
use crate::services::{self, PubSubQos};

/// The iceoryx2 service flavour every torqueloop process uses (single-threaded ports).
pub type Service = iceoryx2::service::ipc::Service;

/// The iceoryx2 configuration of `instance`: default values with the instance's file prefix,
/// so instances never see each other's nodes, services or shared memory.
pub fn config(instance: &str) -> Config {
    let mut cfg = Config::default();
    if let Ok(prefix) = FileName::new(services::prefix(instance).as_bytes()) {
        cfg.global.prefix = prefix;
    }
    cfg
}

/// A node named `name` on `instance`. Signal handling is left to the process (signal-hook):
/// iceoryx2 would otherwise install its own SIGINT/SIGTERM handlers on the first wait.
///
/// Owner-only (see [`crate::access`]): refuses an instance whose iceoryx2 files another user
/// owns or may write, and makes the management file iceoryx2 creates world-writable
/// owner-only; a failure caused by another user's files is [`IpcError::Access`] ("permission
/// denied: …").
pub fn node(instance: &str, name: &str) -> Result<Node<Service>, IpcError> {
    set_log_level(LogLevel::Error);
    let node_name: NodeName = name.try_into().map_err(|e| IpcError::NodeName {
        name: name.to_owned(),
        detail: format!("{e:?}"),
    })?;
    let cfg = config(instance);
    crate::access::check(&cfg)?;
    // Creating a node lists the dead ones to clean them up (iceoryx2's default), which would
    // hang on a segment a killed process left at size zero.
    remove_abandoned_segments(instance);
    let created = NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Service>();
    let tightened = crate::access::tighten(&cfg);
    match created {
        Ok(node) => tightened.map(|()| node).map_err(IpcError::from),
        Err(e) => Err(match crate::access::explain(&cfg) {
            Some(why) => why.into(),
            None => IpcError::Node {
                name: name.to_owned(),
                instance: instance.to_owned(),
                detail: format!("{e:?}"),
            },
        }),
    }
}

/// The error of a failed service open: the permission problem behind it if there is one
/// (see [`crate::access::explain`]), else iceoryx2's error.
fn service_error(
    node: &Node<Service>,
    kind: ServiceKind,
    name: &str,
    e: impl core::fmt::Debug,
) -> IpcError {
    match crate::access::explain(node.config()) {
        Some(why) => why.into(),
        None => IpcError::Service {
            kind,
            name: name.to_owned(),
            detail: format!("{e:?}"),
        },
    }
}

/// A service name, or [`IpcError::ServiceName`] saying why it is not one.
pub fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    name.try_into().map_err(|e| IpcError::ServiceName {
        name: name.to_owned(),
        detail: format!("{e:?}"),
    })
}

/// A publish-subscribe service of this protocol.
pub type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, ()>;

/// Opens (or creates) the publish-subscribe service `qos` describes on `instance`.
fn open<T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<Service>,
    instance: &str,
    qos: &PubSubQos,
) -> Result<PubSub<T>, IpcError> {
    let name = services::name(instance, qos.leaf);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .subscriber_max_buffer_size(qos.subscriber_buffer)
        .history_size(qos.history)
        .enable_safe_overflow(qos.safe_overflow)
        .open_or_create()
        .map_err(|e| service_error(node, ServiceKind::PublishSubscribe, &name, e))
}

/// A publisher of this protocol.
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<Service, T, ()>;

/// A subscriber of this protocol.
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Service, T, ()>;

/// A publisher on `service` ([`IpcError::Port`] when the service has all it allows).
pub fn publisher<T: core::fmt::Debug + ZeroCopySend>(
    service: &PubSub<T>,
) -> Result<Publisher<T>, IpcError> {
    service
        .publisher_builder()
        .create()
        .map_err(|e| port_error("publisher", service.name(), e))
}

/// A subscriber on `service` ([`IpcError::Port`] when the service has all it allows).
pub fn subscriber<T: core::fmt::Debug + ZeroCopySend>(
    service: &PubSub<T>,
) -> Result<Subscriber<T>, IpcError> {
    service
        .subscriber_builder()
        .create()
        .map_err(|e| port_error("subscriber", service.name(), e))
}

/// A request-response service of this protocol.
pub type ReqResp<Req, Resp> =
    iceoryx2::service::port_factory::request_response::PortFactory<Service, Req, (), Resp, ()>;

/// A server on a request-response service ([`Switch`], [`Handover`]).
pub type Server<Req, Resp> = iceoryx2::port::server::Server<Service, Req, (), Resp, ()>;

/// A server on `service` ([`IpcError::Port`] when the service has all the servers it allows).
pub fn server<Req, Resp>(service: &ReqResp<Req, Resp>) -> Result<Server<Req, Resp>, IpcError>
where
    Req: core::fmt::Debug + ZeroCopySend,
    Resp: core::fmt::Debug + ZeroCopySend,
{
    service
        .server_builder()
        .create()
        .map_err(|e| port_error("server", service.name(), e))
}

/// [`IpcError::Port`] for a `port` on the service named `service`.
pub fn port_error(port: &'static str, service: &ServiceName, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Port {
        port,
        service: service.as_str().to_owned(),
        detail: format!("{e:?}"),
    }
}

/// Loans a sample, writes `value` in place and sends it: the fan-out's publish, on helper
/// threads. `false` when the loan or the send failed (the sample is lost, nothing blocks).
#[inline]
pub fn publish<T: core::fmt::Debug + ZeroCopySend>(publisher: &Publisher<T>, value: T) -> bool {
    match publisher.loan_uninit() {
        Ok(sample) => sample.write_payload(value).send().is_ok(),
        Err(_) => false,
    }
}

/// `torqueloop/<instance>/cycle` ([`services::CYCLE`]): deep buffer with safe overflow, so a
/// slow supervisor loses the oldest records instead of blocking the plant.
pub fn cycle(node: &Node<Service>, instance: &str) -> Result<PubSub<crate::CycleRecord>, IpcError> {
    open(node, instance, &services::CYCLE)
}

/// `torqueloop/<instance>/status` ([`services::STATUS`]): like the cycle service, one
/// publisher per controller.
pub fn status(
    node: &Node<Service>,
    instance: &str,
) -> Result<PubSub<crate::ControllerStatus>, IpcError> {
    open(node, instance, &services::STATUS)
}

/// `torqueloop/<instance>/swap-events` ([`services::SWAP_EVENTS`]): every controller and the
/// plant publish, the supervisor subscribes; safe overflow, so nobody blocks. Each publisher
/// keeps its last [`services::NOTICE_HISTORY`] notices for a supervisor that subscribes late
/// (its publisher must update its connections to deliver them).
pub fn swap_events(
    node: &Node<Service>,
    instance: &str,
) -> Result<PubSub<crate::SwapNotice>, IpcError> {
    open(node, instance, &services::SWAP_EVENTS)
}

/// The swap request-response service.
pub type Switch = ReqResp<crate::SwitchRequest, crate::SwitchResponse>;

/// The handover request-response service.
pub type Handover = ReqResp<crate::HandoverRequest, crate::HandoverResponse>;

/// `torqueloop/<instance>/handover`, served by the plant.
pub fn handover(node: &Node<Service>, instance: &str) -> Result<Handover, IpcError> {
    let name = services::handover(instance);
    node.service_builder(&service_name(&name)?)
        .request_response::<crate::HandoverRequest, crate::HandoverResponse>()
        .max_servers(services::MAX_HANDOVER_SERVERS)
        .max_clients(services::MAX_CLIENTS)
        .open_or_create()
        .map_err(|e| service_error(node, ServiceKind::RequestResponse, &name, e))
}

/// `torqueloop/<instance>/switch`, served by the controllers.
pub fn switch(node: &Node<Service>, instance: &str) -> Result<Switch, IpcError> {
    let name = services::switch(instance);
    node.service_builder(&service_name(&name)?)
        .request_response::<crate::SwitchRequest, crate::SwitchResponse>()
        .max_servers(services::MAX_SWITCH_SERVERS)
        .max_clients(services::MAX_CLIENTS)
        .open_or_create()
        .map_err(|e| service_error(node, ServiceKind::RequestResponse, &name, e))
}

/// The "sample ready" event of the `event` wait strategy.
pub fn sample_event(
    node: &Node<Service>,
    instance: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, IpcError> {
    let name = services::sample_event(instance);
    node.service_builder(&service_name(&name)?)
        .event()
        .open_or_create()
        .map_err(|e| service_error(node, ServiceKind::Event, &name, e))
}

/// Removes the resources of every dead node of `instance` (what a node start does anyway;
/// for tools and tests that kill processes and start none after). Returns how many.
pub fn remove_dead_nodes(instance: &str) -> usize {
    remove_abandoned_segments(instance);
    // Removing a dead node's resources logs iceoryx2's own warnings (a default config loaded):
    // the caller says what was removed.
    set_log_level(LogLevel::Error);
    let mut removed = 0;
    let _ = Node::<Service>::list(&config(instance), |state| {
        if let NodeState::Dead(view) = state {
            removed += usize::from(view.try_remove_stale_resources().is_ok());
        }
        CallbackProgression::Continue
    });
    removed
}

/// Whether a live node named `name`, or `name/…` (a controller's node is
/// `torqueloop-controller/source-<id>`, see [`crate::nodes::controller`]), exists on
/// `instance` (dead ones are cleaned up as seen).
pub fn node_alive(instance: &str, name: &str) -> bool {
    !live_nodes(instance, |n| {
        n == name
            || n.strip_prefix(name)
                .is_some_and(|rest| rest.starts_with('/'))
    })
    .is_empty()
}

/// A live node of an instance, as [`live_nodes`] lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveNode {
    /// Its name.
    pub name: String,
    /// The process it lives in.
    pub pid: u32,
    /// iceoryx2's id of it (`UniqueNodeId::value`).
    pub id: u128,
}

impl core::fmt::Display for LiveNode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} (pid {})", self.name, self.pid)
    }
}

/// The live nodes of `instance` whose name `matches` (dead ones are cleaned up as seen).
pub fn live_nodes(instance: &str, mut matches: impl FnMut(&str) -> bool) -> Vec<LiveNode> {
    remove_abandoned_segments(instance);
    let mut found = Vec::new();
    let _ = Node::<Service>::list(&config(instance), |state| {
        match state {
            NodeState::Alive(view) => {
                if let Some(d) = view.details().as_ref() {
                    if matches(d.name().as_str()) {
                        found.push(LiveNode {
                            name: d.name().as_str().to_owned(),
                            pid: d.process_id().value() as u32,
                            id: view.id().value(),
                        });
                    }
                }
            }
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    found
}

/// Who holds the publisher ports of `service`: one "name (pid N)" per publisher, its node
/// looked up on `instance` (a node that is not alive reads "a dead node (pid N)").
pub fn publisher_holders<T: core::fmt::Debug + ZeroCopySend>(
    service: &PubSub<T>,
    instance: &str,
) -> Vec<String> {
    let mut owners = Vec::new();
    service.dynamic_config().list_publishers(|p| {
        let pid = p
            .node_id
            .pid::<Service>()
            .map_or(0, |pid| pid.value() as u32);
        owners.push((p.node_id.value(), pid));
        CallbackProgression::Continue
    });
    let nodes = live_nodes(instance, |_| true);
    owners
        .into_iter()
        .map(|(id, pid)| match nodes.iter().find(|n| n.id == id) {
            Some(n) => n.to_string(),
            None => format!("a dead node (pid {pid})"),
        })
        .collect()
}

/// How long a creator may leave a new shared-memory segment at size zero before it counts as
/// abandoned. A live creator sizes it right after creating it (microseconds).
pub const ABANDONED_AFTER: std::time::Duration = std::time::Duration::from_secs(2);

/// Removes the instance's shared-memory segments that a killed process left at size zero: a
/// process killed between creating a segment and sizing it leaves one, and iceoryx2 0.10 waits
/// without end to open it (`posix_shared_memory::open` retries a zero-size mapping with no
/// timeout), so the next listing of the dead node's services — by `clean`, the launcher, the
/// supervisor, a node being created — would hang. A live creator sizes its segment right after
/// creating it (iceoryx2 refuses size zero), so a segment still at size zero at
/// [`ABANDONED_AFTER`] old is abandoned; a younger one (a restart right after the crash) is
/// waited for until it is that old, then removed if still empty. Our own files only.
pub fn remove_abandoned_segments(instance: &str) {
    use std::os::unix::fs::MetadataExt;
    let prefix = config(instance).global.prefix.to_string();
    let Ok(entries) = std::fs::read_dir(crate::access::SHM_DIR) else {
        return;
    };
    let me = crate::access::euid();
    let empty_and_ours = |path: &std::path::Path| {
        // symlink_metadata: a planted link is left alone.
        std::fs::symlink_metadata(path)
            .ok()
            .filter(|m| m.is_file() && m.len() == 0 && m.uid() == me)
    };
    for entry in entries.flatten() {
        if !crate::access::is_instance_shm_file(&entry.file_name().to_string_lossy(), &prefix) {
            continue;
        }
        let path = entry.path();
        let Some(meta) = empty_and_ours(&path) else {
            continue;
        };
        let age = meta
            .modified()
            .ok()
            .and_then(|t| t.elapsed().ok())
            .unwrap_or_default();
        if let Some(wait) = ABANDONED_AFTER.checked_sub(age) {
            std::thread::sleep(wait);
        }
        if empty_and_ours(&path).is_some() {
            let _ = std::fs::remove_file(&path);
        }
    }
}
