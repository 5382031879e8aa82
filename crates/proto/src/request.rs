//! The request-response client: one request, one answer, with deadlines.
//!
//! The CLI's `switch` and `handover` commands and the supervisor's request line send through
//! [`request_switch`] and [`request_handover`] (also reachable as `ipc::request_switch` and
//! `ipc::request_handover`). Requests travel off the hard threads; the client polls (every
//! 10 ms for a server, every 2 ms for the answer) and never blocks past its deadlines.

use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;

pub use crate::error::RequestError;
use crate::ipc;
use crate::{HandoverRequest, HandoverResponse, SwitchRequest, SwitchResponse};

/// Who serves a request-response service: named in [`RequestError::NoServer`] and the other
/// errors of [`request`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    /// The server process (`torqueloop-controller`, `torqueloop-plant`).
    pub server: &'static str,
    /// What it serves (`swap`, `handover`).
    pub requests: &'static str,
}

/// Swap requests, served by the active controller.
pub const SWITCH: Served = Served {
    server: "torqueloop-controller",
    requests: "swap",
};

/// Handover requests, served by the plant.
pub const HANDOVER: Served = Served {
    server: "torqueloop-plant",
    requests: "handover",
};

/// Sends `request` over a request-response service of `instance`: waits until `server_until`
/// for a server (else [`RequestError::NoServer`]), then until `answer_until` for its answer
/// (else [`RequestError::Timeout`]).
pub fn request<Req, Resp>(
    service: &ipc::ReqResp<Req, Resp>,
    request: Req,
    instance: &str,
    served: Served,
    server_until: Instant,
    answer_until: Instant,
) -> Result<Resp, RequestError>
where
    Req: core::fmt::Debug + ZeroCopySend + Copy,
    Resp: core::fmt::Debug + ZeroCopySend + Copy,
{
    use iceoryx2::service::port_factory::PortFactory as _;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| ipc::port_error("client", service.name(), e))?;
    while service.dynamic_config().number_of_servers() == 0 {
        if Instant::now() > server_until {
            return Err(RequestError::NoServer {
                server: served.server,
                service: served.requests,
                instance: instance.to_owned(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let pending = client.send_copy(request).map_err(|e| RequestError::Send {
        service: served.requests,
        detail: format!("{e:?}"),
    })?;
    loop {
        match pending.receive() {
            Ok(Some(r)) => return Ok(*r),
            Ok(None) => {}
            Err(e) => {
                return Err(RequestError::Receive {
                    service: served.requests,
                    detail: format!("{e:?}"),
                })
            }
        }
        if Instant::now() > answer_until {
            return Err(RequestError::Timeout {
                service: served.requests,
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Sends one swap request to the controllers of `instance` (the active one answers) from a
/// node named `node_name`, and waits until `until` for a server and its answer.
pub fn request_switch(
    instance: &str,
    node_name: &str,
    request: SwitchRequest,
    until: Instant,
) -> Result<SwitchResponse, RequestError> {
    let node = ipc::node(instance, node_name)?;
    let service = ipc::switch(&node, instance)?;
    self::request(&service, request, instance, SWITCH, until, until)
}

/// Sends one handover request to the plant of `instance` from a node named `node_name`:
/// waits until `server_until` for the plant, then until `answer_until` for its answer
/// (the plant answers once the handover took effect or its window ran out).
pub fn request_handover(
    instance: &str,
    node_name: &str,
    request: HandoverRequest,
    server_until: Instant,
    answer_until: Instant,
) -> Result<HandoverResponse, RequestError> {
    let node = ipc::node(instance, node_name)?;
    let service = ipc::handover(&node, instance)?;
    self::request(
        &service,
        request,
        instance,
        HANDOVER,
        server_until,
        answer_until,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With nothing serving the instance, a request says who should have served it, after the
    /// server deadline.
    #[test]
    fn no_server_names_the_missing_process() {
        let instance = format!("proto-request-{}", std::process::id());
        let until = Instant::now() + Duration::from_millis(50);
        let err = request_handover(
            &instance,
            "proto-test-client",
            HandoverRequest::default(),
            until,
            until,
        )
        .unwrap_err();
        assert!(
            matches!(
                &err,
                RequestError::NoServer {
                    server: "torqueloop-plant",
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains(&format!("instance `{instance}`")));
        let err = request_switch(
            &instance,
            "proto-test-client",
            SwitchRequest::default(),
            until,
        )
        .unwrap_err();
        assert!(
            matches!(
                &err,
                RequestError::NoServer {
                    service: "swap",
                    ..
                }
            ),
            "{err:?}"
        );
        ipc::remove_dead_nodes(&instance);
    }
}
