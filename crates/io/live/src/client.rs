//! One connection's thread: the WebSocket handshake, then a loop that reads the client's
//! requests and writes its queued messages on a non-blocking socket.

use std::collections::VecDeque;
use std::io;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use serde::Deserialize;
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::handshake::HandshakeError;
use tungstenite::http::{header::SEC_WEBSOCKET_PROTOCOL, HeaderValue, StatusCode};
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tungstenite::{Error, Message, WebSocket};

use crate::{lock, Client, ClientState, Outgoing, Shared, SUBPROTOCOL};

/// A client that has not finished its handshake by then is dropped, so a silent TCP
/// connection cannot hold a thread.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// Read timeout while handshaking, so the deadline and stop are checked.
const HANDSHAKE_POLL: Duration = Duration::from_millis(100);
/// Longest wait for a queued message before the socket is read again; bounds how late a
/// client's request is seen and how long stop takes.
const POLL: Duration = Duration::from_millis(10);
/// A client whose socket accepts nothing for this long is dropped (gone without a FIN, or
/// stuck): its queue would otherwise only ever drop.
const STALL_TIMEOUT: Duration = Duration::from_secs(30);
/// Bytes taken from the queue per write; bounds what sits in tungstenite's buffer while the
/// socket is full.
const BATCH_BYTES: usize = 256 * 1024;
/// Client messages are small JSON requests; anything larger is refused.
const MAX_CLIENT_MESSAGE: usize = 1 << 20;
/// Client messages read per loop turn, so a chatty client cannot starve its writes.
const READS_PER_TURN: usize = 64;
/// Complaints about one client logged before the rest are only counted, so a misbehaving
/// client cannot flood the log.
const LOG_LIMIT: u32 = 5;
/// Message Data opcode and header length (opcode, u32 subscription, u64 time).
const MESSAGE_DATA: u8 = 0x01;
const MESSAGE_DATA_HEADER: usize = 1 + 4 + 8;

/// Status levels of the protocol's `status` message.
const WARNING: u8 = 1;
const ERROR: u8 = 2;

/// Serves one accepted connection until it closes or the server stops.
pub(crate) fn serve(
    stream: TcpStream,
    peer: SocketAddr,
    shared: &Shared,
    id: u64,
    give_up: &AtomicBool,
) {
    let ws = handshake(stream, peer, shared, give_up);
    shared.handshake_done(id);
    let Some(ws) = ws else {
        return;
    };
    // Counted until this function returns, whichever way.
    struct Connected<'a>(&'a Shared);
    impl Drop for Connected<'_> {
        fn drop(&mut self) {
            self.0.connected.fetch_sub(1, Ordering::AcqRel);
        }
    }
    let _connected = Connected(shared);
    let client = Arc::new(Client {
        state: Mutex::new(ClientState {
            by_channel: vec![None; shared.channels.len()],
            queue: VecDeque::new(),
        }),
        wake: std::sync::Condvar::new(),
    });
    lock(&shared.clients).push(Arc::clone(&client));
    let mut connection = Connection {
        ws,
        peer,
        shared,
        client: &client,
        complaints: 0,
        blocked_since: None,
        last_request: Instant::now(),
    };
    let end = connection.run();
    let complaints = connection.complaints;
    shared.remove(&client);
    if complaints > LOG_LIMIT {
        torqueloop_rt::say!("live: {peer}: {complaints} complaints in all");
    }
    if let Err(End::Failed(reason)) = end {
        torqueloop_rt::say!("live: {peer}: {reason}");
    }
}

/// Accepts the WebSocket handshake within [`HANDSHAKE_TIMEOUT`], then makes the socket
/// non-blocking for the loop.
fn handshake(
    stream: TcpStream,
    peer: SocketAddr,
    shared: &Shared,
    give_up: &AtomicBool,
) -> Option<WebSocket<TcpStream>> {
    let setup = |s: &TcpStream| -> io::Result<()> {
        // An accepted socket may inherit the listener's non-blocking mode on some systems.
        s.set_nonblocking(false)?;
        s.set_read_timeout(Some(HANDSHAKE_POLL))?;
        s.set_write_timeout(Some(HANDSHAKE_POLL))?;
        // Small frames at the loop's rate: send each at once.
        s.set_nodelay(true)
    };
    if let Err(e) = setup(&stream) {
        torqueloop_rt::say!("live: {peer}: cannot set up the socket: {e}");
        return None;
    }
    let config = WebSocketConfig::default()
        .read_buffer_size(16 * 1024)
        .max_message_size(Some(MAX_CLIENT_MESSAGE))
        .max_frame_size(Some(MAX_CLIENT_MESSAGE));
    let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    // A place among the connected clients is taken as the handshake is answered: past
    // MAX_CLIENTS the answer is 503 with the reason.
    let admit = |request: &Request, response: Response| -> Result<Response, ErrorResponse> {
        let response = negotiate(request, response)?;
        let taken = shared
            .connected
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < crate::MAX_CLIENTS).then_some(n + 1)
            });
        if taken.is_err() {
            let mut full = ErrorResponse::new(Some(format!(
                "server full: {} clients are connected to this live view; try again later",
                crate::MAX_CLIENTS
            )));
            *full.status_mut() = tungstenite::http::StatusCode::SERVICE_UNAVAILABLE;
            return Err(full);
        }
        Ok(response)
    };
    // The place taken is given back unless the handshake completes (then `serve` holds it).
    struct Place<'a> {
        shared: &'a Shared,
        taken: std::cell::Cell<bool>,
    }
    impl Drop for Place<'_> {
        fn drop(&mut self) {
            if self.taken.get() {
                self.shared.connected.fetch_sub(1, Ordering::AcqRel);
            }
        }
    }
    let place = Place {
        shared,
        taken: std::cell::Cell::new(false),
    };
    let mut attempt = tungstenite::accept_hdr_with_config(
        stream,
        |req: &Request, res: Response| {
            let r = admit(req, res);
            place.taken.set(r.is_ok());
            r
        },
        Some(config),
    );
    let ws = loop {
        match attempt {
            Ok(ws) => break ws,
            Err(HandshakeError::Interrupted(mid)) => {
                if shared.stop.load(std::sync::atomic::Ordering::Acquire) {
                    return None;
                }
                if give_up.load(Ordering::Acquire) {
                    // Newer connections wait: this one has had its chance.
                    return None;
                }
                if Instant::now() >= deadline {
                    torqueloop_rt::say!("live: {peer}: no WebSocket handshake within {HANDSHAKE_TIMEOUT:?}; dropped");
                    return None;
                }
                attempt = mid.handshake();
            }
            Err(HandshakeError::Failure(Error::Http(response))) => {
                torqueloop_rt::say!("live: {peer}: handshake refused ({})", response.status());
                return None;
            }
            Err(HandshakeError::Failure(e)) => {
                torqueloop_rt::say!("live: {peer}: handshake failed: {e}");
                return None;
            }
        }
    };
    let loop_mode = |s: &TcpStream| -> io::Result<()> {
        s.set_read_timeout(None)?;
        s.set_write_timeout(None)?;
        s.set_nonblocking(true)
    };
    if let Err(e) = loop_mode(ws.get_ref()) {
        torqueloop_rt::say!("live: {peer}: cannot set up the socket: {e}");
        return None;
    }
    // Handed over: `serve` gives the place back when the client goes.
    place.taken.set(false);
    Some(ws)
}

/// Accepts only clients that offer [`SUBPROTOCOL`], and names it in the response (the
/// Foxglove app refuses a server that does not).
fn negotiate(request: &Request, mut response: Response) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all(SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks only the {SUBPROTOCOL} WebSocket subprotocol; \
             ask for it in Sec-WebSocket-Protocol\n"
        )));
        *refusal.status_mut() = StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    response.headers_mut().insert(
        SEC_WEBSOCKET_PROTOCOL,
        HeaderValue::from_static(SUBPROTOCOL),
    );
    Ok(response)
}

/// Why a connection's loop ended.
enum End {
    /// Closed cleanly, by the client or at stop.
    Closed,
    /// Anything else, with what to log.
    Failed(String),
}

/// Sorts a tungstenite error that is not `WouldBlock`.
fn end_of(error: Error) -> End {
    match error {
        Error::ConnectionClosed | Error::AlreadyClosed => End::Closed,
        Error::Protocol(tungstenite::error::ProtocolError::ResetWithoutClosingHandshake) => {
            End::Failed("went away without closing".to_owned())
        }
        Error::Io(e)
            if matches!(
                e.kind(),
                io::ErrorKind::ConnectionReset
                    | io::ErrorKind::ConnectionAborted
                    | io::ErrorKind::BrokenPipe
                    | io::ErrorKind::UnexpectedEof
            ) =>
        {
            End::Failed(format!("went away without closing ({e})"))
        }
        e => End::Failed(format!("dropped: {e}")),
    }
}

fn would_block(error: &Error) -> bool {
    matches!(error, Error::Io(e) if e.kind() == io::ErrorKind::WouldBlock)
}

/// A client's request.
#[derive(Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientRequest {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

struct Connection<'a> {
    ws: WebSocket<TcpStream>,
    peer: SocketAddr,
    shared: &'a Shared,
    client: &'a Client,
    complaints: u32,
    /// Since when the socket has refused data that tungstenite holds; while set, nothing
    /// more is taken from the queue, so a slow client's backlog stays bounded and its queue
    /// drops.
    blocked_since: Option<Instant>,
    /// When the client last sent anything.
    last_request: Instant,
}

impl Connection<'_> {
    fn run(&mut self) -> Result<(), End> {
        self.write(Message::text(self.shared.server_info.clone()))?;
        self.write(Message::text(self.shared.advertise.clone()))?;
        self.flush()?;
        loop {
            if self.shared.stop.load(std::sync::atomic::Ordering::Acquire) {
                self.close_going_away();
                return Ok(());
            }
            let read = self.read_requests()?;
            if read {
                self.last_request = Instant::now();
            } else if self.last_request.elapsed() > self.shared.idle_timeout && !self.subscribed() {
                let frame = CloseFrame {
                    code: CloseCode::Policy,
                    reason: format!(
                        "idle: no subscription and no request for {:?}",
                        self.shared.idle_timeout
                    )
                    .into(),
                };
                if self.ws.close(Some(frame)).is_ok() {
                    let _ = self.ws.flush();
                }
                return Ok(());
            }
            if self.blocked_since.is_some() {
                self.flush()?;
            }
            if self
                .blocked_since
                .is_some_and(|since| since.elapsed() > STALL_TIMEOUT)
            {
                return Err(End::Failed(format!(
                    "took no data for {STALL_TIMEOUT:?}; dropped"
                )));
            }
            let wrote = self.write_queued()?;
            if !read && !wrote {
                self.wait();
            }
        }
    }

    /// Reads and handles what the client has sent; true if anything came.
    fn read_requests(&mut self) -> Result<bool, End> {
        let mut any = false;
        for _ in 0..READS_PER_TURN {
            let message = match self.ws.read() {
                Ok(message) => message,
                Err(e) if would_block(&e) => break,
                Err(e) => return Err(end_of(e)),
            };
            any = true;
            match message {
                Message::Text(text) => self.handle(text.as_str())?,
                Message::Binary(_) => {
                    self.complain(ERROR, "binary client messages are not supported; ignored")?
                }
                // Tungstenite queues the pong or the close reply itself; the next read or
                // flush sends it, and after a close the next read ends the loop.
                Message::Ping(_) | Message::Pong(_) | Message::Close(_) | Message::Frame(_) => {}
            }
        }
        Ok(any)
    }

    /// Handles one JSON request; malformed ones are logged, answered with a status and
    /// otherwise ignored.
    fn handle(&mut self, text: &str) -> Result<(), End> {
        let request = match serde_json::from_str::<ClientRequest>(text) {
            Ok(request) => request,
            Err(e) => {
                return self.complain(ERROR, &format!("cannot read client message ({e}); ignored"))
            }
        };
        let mut problems: Vec<(u8, String)> = Vec::new();
        {
            let channels = &self.shared.channels;
            let mut state = lock(&self.client.state);
            match request {
                ClientRequest::Subscribe { subscriptions } => {
                    for s in subscriptions {
                        let Some(index) = self.shared.channel_index(s.channel_id) else {
                            problems.push((ERROR, format!("no channel {}", s.channel_id)));
                            continue;
                        };
                        if state.by_channel.contains(&Some(s.id)) {
                            problems.push((ERROR, format!("subscription id {} is in use", s.id)));
                            continue;
                        }
                        if state.by_channel[index].is_some() {
                            problems.push((
                                ERROR,
                                format!("channel {} is already subscribed", s.channel_id),
                            ));
                            continue;
                        }
                        state.by_channel[index] = Some(s.id);
                        channels[index]
                            .subscribers
                            .fetch_add(1, std::sync::atomic::Ordering::AcqRel);
                    }
                }
                ClientRequest::Unsubscribe { subscription_ids } => {
                    for id in subscription_ids {
                        let Some(index) = state.by_channel.iter().position(|s| *s == Some(id))
                        else {
                            problems.push((WARNING, format!("no subscription {id}")));
                            continue;
                        };
                        state.by_channel[index] = None;
                        channels[index]
                            .subscribers
                            .fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
                        // Queued messages must not reach the client under an id it dropped.
                        state.queue.retain(|m| m.subscription != id);
                    }
                }
            }
        }
        for (level, problem) in problems {
            self.complain(level, &problem)?;
        }
        Ok(())
    }

    /// Logs (up to [`LOG_LIMIT`]) and tells the client, unless its socket is full.
    fn complain(&mut self, level: u8, message: &str) -> Result<(), End> {
        self.complaints += 1;
        if self.complaints <= LOG_LIMIT {
            torqueloop_rt::say!("live: {}: {message}", self.peer);
        }
        if self.complaints == LOG_LIMIT {
            torqueloop_rt::say!("live: {}: further complaints are not logged", self.peer);
        }
        if self.blocked_since.is_some() {
            return Ok(());
        }
        let status = serde_json::json!({ "op": "status", "level": level, "message": message });
        self.write(Message::text(status.to_string()))?;
        self.flush()
    }

    /// Writes a batch from the queue unless the socket is full; true if anything was taken.
    fn write_queued(&mut self) -> Result<bool, End> {
        if self.blocked_since.is_some() || !self.ws.can_write() {
            return Ok(false);
        }
        let batch: Vec<Outgoing> = {
            let mut state = lock(&self.client.state);
            let mut bytes = 0;
            let mut batch = Vec::new();
            while bytes < BATCH_BYTES {
                let Some(m) = state.queue.pop_front() else {
                    break;
                };
                bytes += MESSAGE_DATA_HEADER + m.payload.len();
                batch.push(m);
            }
            batch
        };
        if batch.is_empty() {
            return Ok(false);
        }
        for m in batch {
            let mut frame = Vec::with_capacity(MESSAGE_DATA_HEADER + m.payload.len());
            frame.push(MESSAGE_DATA);
            frame.extend_from_slice(&m.subscription.to_le_bytes());
            frame.extend_from_slice(&m.log_time_ns.to_le_bytes());
            frame.extend_from_slice(&m.payload);
            self.write(Message::binary(frame))?;
        }
        self.flush()?;
        Ok(true)
    }

    /// Waits for a queued message, or one poll interval.
    fn wait(&self) {
        if self.blocked_since.is_some() {
            // Only the socket can unblock this; publishes would wake it for nothing.
            thread::sleep(POLL);
            return;
        }
        let state = lock(&self.client.state);
        if state.queue.is_empty() && !self.shared.stop.load(std::sync::atomic::Ordering::Acquire) {
            // Spurious wake-ups and poisoning only shorten the wait.
            let _ = self.client.wake.wait_timeout(state, POLL);
        }
    }

    /// Queues a message; a full socket keeps it in tungstenite's buffer and marks the
    /// connection blocked.
    fn write(&mut self, message: Message) -> Result<(), End> {
        match self.ws.write(message) {
            Ok(()) => Ok(()),
            Err(e) if would_block(&e) => {
                self.blocked_since.get_or_insert_with(Instant::now);
                Ok(())
            }
            Err(e) => Err(end_of(e)),
        }
    }

    fn flush(&mut self) -> Result<(), End> {
        match self.ws.flush() {
            Ok(()) => {
                self.blocked_since = None;
                Ok(())
            }
            Err(e) if would_block(&e) => {
                self.blocked_since.get_or_insert_with(Instant::now);
                Ok(())
            }
            Err(e) => Err(end_of(e)),
        }
    }

    /// Tells the client the server is going away, best effort: the socket is not waited for.
    /// Whether the client is subscribed to any channel.
    fn subscribed(&self) -> bool {
        lock(&self.client.state)
            .by_channel
            .iter()
            .any(Option::is_some)
    }

    fn close_going_away(&mut self) {
        let frame = CloseFrame {
            code: CloseCode::Away,
            reason: "server stopping".into(),
        };
        if self.ws.close(Some(frame)).is_ok() {
            let _ = self.ws.flush();
        }
    }
}
