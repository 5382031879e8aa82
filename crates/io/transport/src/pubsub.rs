//! The hard path over today's publish-subscribe services, behaviour unchanged:
//! `torqueloop/<instance>/sensor` (one publisher, the plant; subscriber buffer
//! `CONTROL_BUFFER`) and `torqueloop/<instance>/command` (up to `MAX_COMMAND_PUBLISHERS`
//! publishers; the plant subscribes). Both are opened-or-created by whoever comes first, with
//! the QoS of `torqueloop_proto::ipc::{sensor, command}`.
//!
//! Costs: a publish loans a sample (iceoryx2 0.10 heap-allocates an `Rc` per loan, upstream
//! issue #101; `send_copy` loans too, so it does not avoid it) unless `prepare` loaned it
//! beforehand, then sends; a receive drains the subscriber's queue without allocating. A
//! subscriber that joins later is connected lazily inside the next send (which allocates):
//! call `connect` at start-up.

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::PortFactory as _;
use torqueloop_proto::ipc::{self, Loan, PubSub, Publisher};
use torqueloop_proto::{services, SensorSample, TorqueCommand};

use crate::{PortId, SensorOptions, Service, TransportError};

fn service_error(service: String, e: impl core::fmt::Display) -> TransportError {
    TransportError::Service {
        service,
        reason: e.to_string(),
    }
}

fn publisher<T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    service: &PubSub<T>,
    instance: &str,
    name: String,
) -> Result<Publisher<T>, TransportError> {
    service.publisher_builder().create().map_err(|e| {
        let mut ids = Vec::new();
        service.dynamic_config().list_publishers(|p| {
            ids.push(p.node_id.value());
            iceoryx2::prelude::CallbackProgression::Continue
        });
        if ids.is_empty() {
            TransportError::Port {
                port: "publisher",
                service: name.clone(),
                reason: format!("{e:?}"),
            }
        } else {
            TransportError::WriterTaken {
                service: name.clone(),
                holders: crate::holders(instance, &ids),
            }
        }
    })
}

/// Loans (if none is pending) and sends `value`.
#[inline]
fn send<T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    publisher: &Publisher<T>,
    pending: &mut Option<Loan<T>>,
    value: T,
) -> bool {
    match pending.take() {
        Some(loan) => ipc::send_loaned(loan, value),
        None => ipc::publish(publisher, value),
    }
}

/// The plant's publisher on `torqueloop/<instance>/sensor`.
pub struct SensorTx {
    pending: Option<Loan<SensorSample>>,
    notifier: Option<Notifier<Service>>,
    publisher: Publisher<SensorSample>,
    service: PubSub<SensorSample>,
}

impl SensorTx {
    /// Opens (or creates) the sensor service and its one publisher; a second plant on the
    /// instance gets [`TransportError::WriterTaken`].
    pub fn open(
        node: &Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        let name = services::sensor(instance);
        let service = ipc::sensor(node, instance).map_err(|e| service_error(name.clone(), e))?;
        let publisher = publisher(&service, instance, name)?;
        Ok(Self {
            pending: None,
            notifier: crate::notifier(node, instance, options)?,
            publisher,
            service,
        })
    }
}

impl crate::SensorTx for SensorTx {
    #[inline]
    fn publish(&mut self, sample: &SensorSample) -> bool {
        let sent = send(&self.publisher, &mut self.pending, *sample);
        if let Some(n) = &self.notifier {
            let _ = n.notify();
        }
        sent
    }
    #[inline]
    fn prepare(&mut self) {
        if self.pending.is_none() {
            self.pending = self.publisher.loan_uninit().ok();
        }
    }
    fn readers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
    fn connect(&mut self) {
        let _ = self.publisher.update_connections();
    }
}

/// A controller's subscriber on `torqueloop/<instance>/sensor`.
pub struct SensorRx {
    last: Option<(u64, u64)>,
    listener: Option<Listener<Service>>,
    subscriber: Subscriber<Service, SensorSample, ()>,
    service: PubSub<SensorSample>,
}

impl SensorRx {
    /// Opens (or creates) the sensor service and subscribes.
    pub fn open(
        node: &Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        let name = services::sensor(instance);
        let service = ipc::sensor(node, instance).map_err(|e| service_error(name.clone(), e))?;
        let subscriber =
            service
                .subscriber_builder()
                .create()
                .map_err(|e| TransportError::Port {
                    port: "subscriber",
                    service: name,
                    reason: format!("{e:?}"),
                })?;
        Ok(Self {
            last: None,
            listener: crate::listener(node, instance, options)?,
            subscriber,
            service,
        })
    }
}

impl crate::SensorRx for SensorRx {
    #[inline]
    fn receive(&mut self) -> Option<SensorSample> {
        let mut latest = None;
        while let Ok(Some(s)) = self.subscriber.receive() {
            latest = Some(*s);
        }
        let s = latest?;
        let key = (s.seq, s.publish_ns);
        if self.last == Some(key) {
            return None;
        }
        self.last = Some(key);
        Some(s)
    }
    fn wait_event(&self, timeout: Duration) -> bool {
        crate::wait_on(self.listener.as_ref(), timeout)
    }
    fn connect(&mut self) {
        let _ = self.subscriber.update_connections();
    }
    fn plant_present(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }
}

/// A controller's publisher on `torqueloop/<instance>/command`.
pub struct CommandTx {
    source: u32,
    pending: Option<Loan<TorqueCommand>>,
    publisher: Publisher<TorqueCommand>,
    _service: PubSub<TorqueCommand>,
}

impl CommandTx {
    /// Opens (or creates) the command service and a publisher for `source` (any of
    /// `MAX_COMMAND_PUBLISHERS` slots: the plant's authority check binds ids to publishers).
    pub fn open(node: &Node<Service>, instance: &str, source: u32) -> Result<Self, TransportError> {
        let name = services::command(instance);
        let service = ipc::command(node, instance).map_err(|e| service_error(name.clone(), e))?;
        let publisher = publisher(&service, instance, name)?;
        Ok(Self {
            source,
            pending: None,
            publisher,
            _service: service,
        })
    }
}

impl crate::CommandTx for CommandTx {
    #[inline]
    fn publish(&mut self, command: &TorqueCommand) -> bool {
        send(&self.publisher, &mut self.pending, *command)
    }
    #[inline]
    fn prepare(&mut self) {
        if self.pending.is_none() {
            self.pending = self.publisher.loan_uninit().ok();
        }
    }
    fn source(&self) -> u32 {
        self.source
    }
    fn connect(&mut self) {
        let _ = self.publisher.update_connections();
    }
}

/// The plant's subscriber on `torqueloop/<instance>/command`.
pub struct CommandRx {
    subscriber: Subscriber<Service, TorqueCommand, ()>,
    service: PubSub<TorqueCommand>,
}

impl CommandRx {
    /// Opens (or creates) the command service and subscribes.
    pub fn open(node: &Node<Service>, instance: &str) -> Result<Self, TransportError> {
        let name = services::command(instance);
        let service = ipc::command(node, instance).map_err(|e| service_error(name.clone(), e))?;
        let subscriber =
            service
                .subscriber_builder()
                .create()
                .map_err(|e| TransportError::Port {
                    port: "subscriber",
                    service: name,
                    reason: format!("{e:?}"),
                })?;
        Ok(Self {
            subscriber,
            service,
        })
    }
}

impl crate::CommandRx for CommandRx {
    #[inline]
    fn drain(&mut self, mut f: impl FnMut(&TorqueCommand, PortId)) -> usize {
        let mut n = 0;
        while let Ok(Some(received)) = self.subscriber.receive() {
            let port = PortId::publisher(received.header().publisher_id().value());
            f(&received, port);
            n += 1;
        }
        n
    }
    fn writers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
    fn watch(&mut self, _source: u32) -> Result<(), TransportError> {
        Ok(())
    }
    fn unwatch(&mut self, _source: u32) {}
    fn watches(&self, _source: u32) -> bool {
        true
    }
    fn connect(&mut self) {
        let _ = self.subscriber.update_connections();
    }
}
