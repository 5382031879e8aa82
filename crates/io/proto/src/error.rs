//! Why an iceoryx2 operation of this protocol failed, and what to do about it.
//!
//! [`IpcError`] covers setting up (nodes, services, ports); [`RequestError`] covers one
//! request-response exchange ([`crate::request`]). Both are `Send + Sync + 'static`, so
//! binaries take them with `?` into `anyhow`. iceoryx2's own error is kept as text (its
//! `Debug` form, which names the variant): its types differ per call and carry no more.

use crate::access::AccessError;

/// Which kind of iceoryx2 service an [`IpcError::Service`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceKind {
    /// A publish-subscribe service.
    PublishSubscribe,
    /// A request-response service.
    RequestResponse,
    /// An event service.
    Event,
}

impl core::fmt::Display for ServiceKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::PublishSubscribe => "publish-subscribe service",
            Self::RequestResponse => "request-response service",
            Self::Event => "event service",
        })
    }
}

/// Setting up this protocol's iceoryx2 node, services or ports failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The instance's iceoryx2 files may not be used by this process (another user's, or unsafe).
    #[error(transparent)]
    Access(#[from] AccessError),
    /// The node name is not one iceoryx2 accepts.
    #[error(
        "invalid iceoryx2 node name {name:?} ({detail}); node names are short UTF-8 text, \
         use the names in torqueloop_proto::nodes"
    )]
    NodeName {
        /// The name asked for.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// iceoryx2 could not create the node.
    #[error(
        "cannot create iceoryx2 node {name} on instance `{instance}`: {detail}; check that \
         /dev/shm is writable and not full, and that no other user owns the instance's files \
         under /tmp/iceoryx2 (or pick another ipc.instance)"
    )]
    Node {
        /// The node's name.
        name: String,
        /// The instance.
        instance: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service name is not one iceoryx2 accepts (an `ipc.instance` with odd characters?).
    #[error(
        "invalid iceoryx2 service name {name:?} ({detail}); pick an ipc.instance of letters, \
         digits, `-` and `_`"
    )]
    ServiceName {
        /// The name asked for.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// iceoryx2 could neither open nor create the service.
    #[error(
        "cannot open or create the {kind} {name}: {detail}; a service that exists with other \
         limits or another payload layout was made by a different torqueloop build (every \
         process of an instance must come from one build, layout version {version}), else \
         stop the instance's processes and start again",
        version = crate::LAYOUT_VERSION
    )]
    Service {
        /// The kind of service.
        kind: ServiceKind,
        /// Its name.
        name: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// iceoryx2 could not create a port (publisher, subscriber, client, notifier, …).
    #[error(
        "cannot create a {port} on {service}: {detail}; the service allows only so many ports \
         of each kind (docs/protocol.md, Services): stop the extra process (a second plant, a \
         fifth controller, a ninth monitor)"
    )]
    Port {
        /// What port ("publisher", "subscriber", "client", "notifier", "listener", …).
        port: &'static str,
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// One request-response exchange ([`crate::request`]) failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RequestError {
    /// Setting up the client's node, service or port failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// No process served the request's service before the deadline.
    #[error(
        "no {server} serves {service} requests on instance `{instance}`; is {server} running \
         with this instance (ipc.instance)?"
    )]
    NoServer {
        /// Who should have served it (`torqueloop-controller`, `torqueloop-plant`).
        server: &'static str,
        /// Which requests (`swap`, `handover`).
        service: &'static str,
        /// The instance.
        instance: String,
    },
    /// The request could not be sent.
    #[error(
        "cannot send the {service} request: {detail}; the server may have just stopped, try again"
    )]
    Send {
        /// Which requests.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// Receiving the answer failed.
    #[error(
        "cannot receive the answer to the {service} request: {detail}; the server may have \
         stopped, check that it is still running"
    )]
    Receive {
        /// Which requests.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A server took the request but did not answer before the deadline.
    #[error(
        "no answer to the {service} request in time; the server may be busy or stopping: \
         wait longer (a later deadline) or check the server's log"
    )]
    Timeout {
        /// Which requests.
        service: &'static str,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync_static<T: std::error::Error + Send + Sync + 'static>() {}

    #[test]
    fn errors_go_into_anyhow() {
        assert_send_sync_static::<IpcError>();
        assert_send_sync_static::<RequestError>();
        let no_server = || RequestError::NoServer {
            server: "torqueloop-plant",
            service: "handover",
            instance: "lab1".into(),
        };
        // What callers did with the String errors still compiles and keeps the message ...
        let any = anyhow::Error::msg(no_server());
        assert!(any
            .to_string()
            .contains("no torqueloop-plant serves handover requests on instance `lab1`"));
        // ... and `?` works too, keeping the typed error reachable.
        let with_question_mark = || -> anyhow::Result<()> { Err(no_server())? };
        let any = with_question_mark().unwrap_err();
        assert!(matches!(
            any.downcast_ref::<RequestError>(),
            Some(RequestError::NoServer { .. })
        ));
        assert!(any.to_string().contains("is torqueloop-plant running"));
    }

    #[test]
    fn ipc_errors_say_what_and_what_to_do() {
        let e = IpcError::Service {
            kind: ServiceKind::PublishSubscribe,
            name: "torqueloop/lab1/sensor".into(),
            detail: "IncompatibleTypes".into(),
        };
        let text = e.to_string();
        assert!(text.contains("publish-subscribe service torqueloop/lab1/sensor"));
        assert!(text.contains("IncompatibleTypes"));
        assert!(text.contains(&format!("layout version {}", crate::LAYOUT_VERSION)));
        let e: RequestError = e.into();
        assert!(matches!(e, RequestError::Ipc(IpcError::Service { .. })));
    }
}
