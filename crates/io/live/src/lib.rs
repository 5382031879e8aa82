//! Serves live data to the Foxglove app over the Foxglove WebSocket protocol
//! (`foxglove.websocket.v1`), on plain std threads, off the hard threads.
//!
//! A [`LiveServer`] advertises a fixed set of channels ([`ChannelSpec`]: protobuf messages with
//! their `FileDescriptorSet`, or JSON with a JSON Schema); the Foxglove app (for instance its
//! Plot panel) subscribes to some of them and the caller [`publish`](LiveServer::publish)es
//! encoded messages, which reach every subscribed client as Message Data frames. Publishing never blocks: each client has a bounded queue and a client
//! that cannot keep up loses messages (counted by [`LiveServer::dropped`]).
//!
//! Threads: one acceptor (`live-accept`) and one per connection (`live-client`). Dropping the
//! server stops and joins all of them. Connections that do not watch cannot crowd out those
//! that do: at most [`MAX_CLIENTS`] connected (the next refused with 503 and the reason), at
//! most [`MAX_HANDSHAKING`] handshaking (a new one closes the oldest), idle clients closed
//! after [`LiveOptions::idle_timeout`].

#![deny(missing_docs)]

mod client;

use std::collections::VecDeque;
use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The WebSocket subprotocol this server speaks.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Connected clients beyond this are refused with HTTP 503 and a reason ("server full"), so a
/// flood of clients cannot spawn unbounded threads.
pub const MAX_CLIENTS: usize = 64;

/// Connections still handshaking at once: a new one past this closes the oldest of them (a
/// half-open or slowloris connection holds nothing a client that handshakes at once needs).
pub const MAX_HANDSHAKING: usize = 16;

/// How long the acceptor sleeps when no connection is pending; also bounds how long drop waits
/// for it.
const ACCEPT_POLL: Duration = Duration::from_millis(20);

/// One channel the server advertises: its topic, and the schema and encoding of its messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelSpec {
    /// The topic name shown in the Foxglove app, e.g. `/cycle`. Unique within a server.
    pub topic: String,
    /// The schema's name, e.g. `torqueloop.CycleMsg` (for protobuf, the message's full name).
    pub schema_name: String,
    /// The messages' schema, which also says how they are encoded.
    pub schema: Schema,
}

/// How a channel's messages are encoded, with the schema that describes them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Schema {
    /// JSON messages (`encoding: "json"`) described by a JSON Schema, as JSON text (checked to
    /// be valid JSON at bind; `schemaEncoding: "jsonschema"`).
    Json(String),
    /// Protobuf messages (`encoding: "protobuf"`) of the message `schema_name` in this
    /// serialized `FileDescriptorSet` (sent base64-encoded; `schemaEncoding: "protobuf"`).
    Protobuf(Vec<u8>),
}

impl Schema {
    /// The `encoding`, `schemaEncoding` and `schema` fields of the channel's advertisement.
    fn advertised(&self) -> (&'static str, &'static str, String) {
        use base64::Engine as _;
        match self {
            Schema::Json(text) => ("json", "jsonschema", text.clone()),
            Schema::Protobuf(set) => (
                "protobuf",
                "protobuf",
                base64::engine::general_purpose::STANDARD.encode(set),
            ),
        }
    }
}

/// How a [`LiveServer`] behaves.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LiveOptions {
    /// The name sent in `serverInfo`, shown by the Foxglove app.
    pub server_name: String,
    /// Whether a non-loopback address may be bound (live data then reaches other hosts, with
    /// no authentication).
    pub allow_remote: bool,
    /// Messages buffered per client before new ones are dropped (at least 1 is used).
    pub client_queue: usize,
    /// A connected client that subscribes to nothing and sends nothing this long is closed
    /// (its place is for a client that watches).
    pub idle_timeout: Duration,
}

impl Default for LiveOptions {
    /// `torqueloop`, loopback only, 1024 messages per client, idle clients closed after 60 s.
    fn default() -> Self {
        Self {
            server_name: "torqueloop".to_owned(),
            allow_remote: false,
            client_queue: 1024,
            idle_timeout: Duration::from_secs(60),
        }
    }
}

/// A channel's id, as advertised to clients (see [`LiveServer::channel`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ChannelId(pub u32);

/// Why the live server could not start, or a listen address could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The listening socket could not be bound.
    #[error("live server: cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The system's reason.
        #[source]
        source: io::Error,
    },
    /// A non-loopback address was asked for without `allow_remote`.
    #[error(
        "live server: {addr} is not a loopback address, so live data would reach other hosts \
         unauthenticated; bind 127.0.0.1 (or localhost), or set allow_remote \
         (LiveOptions::allow_remote) to serve it anyway"
    )]
    NotLoopback {
        /// The address refused.
        addr: SocketAddr,
    },
    /// Two channels have the same topic.
    #[error("live server: topic {topic:?} is given twice")]
    DuplicateTopic {
        /// The repeated topic.
        topic: String,
    },
    /// A channel's schema is not valid JSON.
    #[error("live server: the schema of {topic:?} is not valid JSON: {source}")]
    Schema {
        /// The channel's topic.
        topic: String,
        /// Where the JSON is wrong.
        #[source]
        source: serde_json::Error,
    },
    /// A protobuf channel's `FileDescriptorSet` is empty.
    #[error("live server: the protobuf schema of {topic:?} is empty (give the serialized FileDescriptorSet that holds its message)")]
    EmptyDescriptors {
        /// The channel's topic.
        topic: String,
    },
    /// A listen address could not be read (see [`parse_listen`]).
    #[error(
        "live server: cannot read listen address {text:?}: {reason} \
         (expected IP:PORT, localhost:PORT or :PORT)"
    )]
    Listen {
        /// The text given.
        text: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A thread could not be started.
    #[error("live server: cannot start a thread: {0}")]
    Spawn(#[source] io::Error),
}

/// Reads a listen address: `IP:PORT` (`127.0.0.1:8765`, `[::1]:8765`), `localhost:PORT`, or
/// `:PORT` (meaning 127.0.0.1). `localhost` is taken as 127.0.0.1 without asking a resolver.
pub fn parse_listen(text: &str) -> Result<SocketAddr, LiveError> {
    let error = |reason: String| LiveError::Listen {
        text: text.to_owned(),
        reason,
    };
    let trimmed = text.trim();
    if let Ok(addr) = trimmed.parse::<SocketAddr>() {
        return Ok(addr);
    }
    let Some((host, port)) = trimmed.rsplit_once(':') else {
        return Err(error("no port".to_owned()));
    };
    let ip = match host {
        "" | "localhost" => IpAddr::V4(Ipv4Addr::LOCALHOST),
        _ => match host.parse::<IpAddr>() {
            // An IPv6 address needs brackets, or its colons are ambiguous with the port's.
            Ok(IpAddr::V6(_)) => return Err(error("an IPv6 address needs brackets".to_owned())),
            _ => return Err(error(format!("{host:?} is not an IP address or localhost"))),
        },
    };
    let port = port
        .parse::<u16>()
        .map_err(|e| error(format!("port {port:?}: {e}")))?;
    Ok(SocketAddr::new(ip, port))
}

/// A message waiting in a client's queue.
struct Outgoing {
    subscription: u32,
    log_time_ns: u64,
    payload: Arc<[u8]>,
}

/// A client's state shared between its thread and [`LiveServer::publish`].
#[derive(Default)]
struct ClientState {
    /// Per channel index, this client's subscription id on it (one per channel, per the spec).
    by_channel: Vec<Option<u32>>,
    queue: VecDeque<Outgoing>,
}

/// One connected client, as the server sees it.
struct Client {
    state: Mutex<ClientState>,
    /// Wakes the client's thread when a message is queued or the server stops.
    wake: Condvar,
}

/// A channel with its live subscriber count.
struct Channel {
    spec: ChannelSpec,
    /// Clients subscribed now; `wanted()` reads it.
    subscribers: AtomicUsize,
}

/// What the acceptor, the client threads and the [`LiveServer`] handle share.
struct Shared {
    stop: AtomicBool,
    channels: Vec<Channel>,
    clients: Mutex<Vec<Arc<Client>>>,
    /// Connected clients (past the handshake).
    connected: AtomicUsize,
    /// The connections still handshaking, oldest first: (id, told to give up).
    handshaking: Mutex<VecDeque<(u64, Arc<AtomicBool>)>>,
    next_id: AtomicU64,
    dropped: AtomicU64,
    queue_limit: usize,
    idle_timeout: Duration,
    server_info: String,
    advertise: String,
}

/// Locks `mutex`, going on with the data if a thread panicked holding it: every update under
/// these locks leaves the state consistent, and the live view is not worth a second panic.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Shared {
    /// Connection `id` has finished its handshake (either way).
    fn handshake_done(&self, id: u64) {
        lock(&self.handshaking).retain(|(i, _)| *i != id);
    }

    /// The index of the channel with wire id `id`.
    fn channel_index(&self, id: u32) -> Option<usize> {
        let index = usize::try_from(id.checked_sub(1)?).ok()?;
        (index < self.channels.len()).then_some(index)
    }

    /// Removes `client` and its subscriptions (at disconnect).
    /// Subscriptions go first, so that once `clients()` no longer counts it, `wanted()` no
    /// longer does either.
    fn remove(&self, client: &Arc<Client>) {
        {
            let mut state = lock(&client.state);
            for (index, sub) in state.by_channel.iter_mut().enumerate() {
                if sub.take().is_some() {
                    self.channels[index]
                        .subscribers
                        .fetch_sub(1, Ordering::AcqRel);
                }
            }
            state.queue.clear();
        }
        lock(&self.clients).retain(|c| !Arc::ptr_eq(c, client));
    }
}

/// A running Foxglove WebSocket server. See the crate documentation.
pub struct LiveServer {
    shared: Arc<Shared>,
    local_addr: SocketAddr,
    acceptor: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("local_addr", &self.local_addr)
            .field("clients", &self.clients())
            .field("dropped", &self.dropped())
            .finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Binds `addr` and starts serving `channels` (advertised with ids 1, 2, … in this order).
    /// Refuses a non-loopback address unless `options.allow_remote`, with an error that says
    /// so and how to allow it; also refuses repeated topics, JSON Schemas that are not JSON and
    /// empty protobuf schemas.
    pub fn bind(
        addr: SocketAddr,
        channels: Vec<ChannelSpec>,
        options: LiveOptions,
    ) -> Result<Self, LiveError> {
        if !addr.ip().is_loopback() && !options.allow_remote {
            return Err(LiveError::NotLoopback { addr });
        }
        for (i, spec) in channels.iter().enumerate() {
            if channels[..i].iter().any(|c| c.topic == spec.topic) {
                return Err(LiveError::DuplicateTopic {
                    topic: spec.topic.clone(),
                });
            }
            match &spec.schema {
                Schema::Json(text) => {
                    if let Err(source) = serde_json::from_str::<serde_json::Value>(text) {
                        return Err(LiveError::Schema {
                            topic: spec.topic.clone(),
                            source,
                        });
                    }
                }
                Schema::Protobuf(set) if set.is_empty() => {
                    return Err(LiveError::EmptyDescriptors {
                        topic: spec.topic.clone(),
                    })
                }
                Schema::Protobuf(_) => {}
            }
        }
        let listener =
            TcpListener::bind(addr).map_err(|source| LiveError::Bind { addr, source })?;
        let bind_error = |source| LiveError::Bind { addr, source };
        let local_addr = listener.local_addr().map_err(bind_error)?;
        // Polled, so that drop can stop the acceptor without a wake-up connection.
        listener.set_nonblocking(true).map_err(bind_error)?;

        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            server_info: server_info(&options.server_name),
            advertise: advertise(&channels),
            channels: channels
                .into_iter()
                .map(|spec| Channel {
                    spec,
                    subscribers: AtomicUsize::new(0),
                })
                .collect(),
            clients: Mutex::new(Vec::new()),
            connected: AtomicUsize::new(0),
            handshaking: Mutex::new(VecDeque::new()),
            next_id: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            queue_limit: options.client_queue.max(1),
            idle_timeout: options.idle_timeout,
        });
        let acceptor = {
            let shared = Arc::clone(&shared);
            thread::Builder::new()
                .name("live-accept".to_owned())
                .spawn(move || accept_loop(&listener, &shared))
                .map_err(LiveError::Spawn)?
        };
        Ok(Self {
            shared,
            local_addr,
            acceptor: Some(acceptor),
        })
    }

    /// The address bound (with the actual port when port 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The id of the channel on `topic`, if the server has one.
    pub fn channel(&self, topic: &str) -> Option<ChannelId> {
        let index = self
            .shared
            .channels
            .iter()
            .position(|c| c.spec.topic == topic)?;
        u32::try_from(index + 1).ok().map(ChannelId)
    }

    /// Whether any client subscribes to `channel` now (cheap: an atomic load), so callers can
    /// skip serialising messages nobody wants. False for an unknown channel.
    pub fn wanted(&self, channel: ChannelId) -> bool {
        self.shared
            .channel_index(channel.0)
            .is_some_and(|i| self.shared.channels[i].subscribers.load(Ordering::Acquire) > 0)
    }

    /// Queues `payload` (one message, in its channel's encoding) for every client subscribed to `channel`, stamped
    /// `log_time_ns`. Never blocks on a socket: a client whose queue is full loses the message
    /// (counted by [`dropped`](Self::dropped)). An unknown channel is ignored.
    pub fn publish(&self, channel: ChannelId, log_time_ns: u64, payload: &[u8]) {
        if !self.wanted(channel) {
            return;
        }
        let Some(index) = self.shared.channel_index(channel.0) else {
            return;
        };
        // One copy, shared by every client's queue.
        let payload: Arc<[u8]> = Arc::from(payload);
        for client in lock(&self.shared.clients).iter() {
            let mut state = lock(&client.state);
            let Some(subscription) = state.by_channel.get(index).copied().flatten() else {
                continue;
            };
            if state.queue.len() >= self.shared.queue_limit {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            state.queue.push_back(Outgoing {
                subscription,
                log_time_ns,
                payload: Arc::clone(&payload),
            });
            drop(state);
            client.wake.notify_one();
        }
    }

    /// Clients connected now (past the WebSocket handshake).
    pub fn clients(&self) -> usize {
        lock(&self.shared.clients).len()
    }

    /// Messages lost to full client queues since bind, all clients together.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for LiveServer {
    /// Stops the acceptor and every client thread (clients get a close frame, best effort)
    /// and joins them; takes about one poll interval (tens of milliseconds).
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        for client in lock(&self.shared.clients).iter() {
            // Taking the lock orders the notify after the client's check of `stop`.
            drop(lock(&client.state));
            client.wake.notify_all();
        }
        if let Some(acceptor) = self.acceptor.take() {
            // The acceptor joins the client threads before it ends; a panic there has been
            // reported by the panic hook already.
            let _ = acceptor.join();
        }
    }
}

/// The acceptor: takes connections until stop, then joins the client threads it started.
fn accept_loop(listener: &TcpListener, shared: &Arc<Shared>) {
    let mut threads: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, peer)) => {
                threads.retain(|t| !t.is_finished());
                start_client(stream, peer, shared, &mut threads);
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => thread::sleep(ACCEPT_POLL),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                // E.g. out of file descriptors: wait rather than spin, and go on.
                torqueloop_rt::say!("live: accept failed: {e}");
                thread::sleep(ACCEPT_POLL * 10);
            }
        }
    }
    for t in threads {
        let _ = t.join();
    }
}

fn start_client(
    stream: TcpStream,
    peer: SocketAddr,
    shared: &Arc<Shared>,
    threads: &mut Vec<JoinHandle<()>>,
) {
    // Too many still handshaking: the oldest gives up its place to this one.
    let give_up = Arc::new(AtomicBool::new(false));
    let id = shared.next_id.fetch_add(1, Ordering::Relaxed);
    {
        let mut handshaking = lock(&shared.handshaking);
        while handshaking.len() >= MAX_HANDSHAKING {
            if let Some((_, oldest)) = handshaking.pop_front() {
                oldest.store(true, Ordering::Release);
            }
        }
        handshaking.push_back((id, Arc::clone(&give_up)));
    }
    let thread_shared = Arc::clone(shared);
    let spawned = thread::Builder::new()
        .name("live-client".to_owned())
        .spawn(move || client::serve(stream, peer, &thread_shared, id, &give_up));
    match spawned {
        Ok(t) => threads.push(t),
        Err(e) => {
            shared.handshake_done(id);
            torqueloop_rt::say!("live: {peer}: refused, cannot start its thread: {e}");
        }
    }
}

/// The `serverInfo` message: no optional capabilities (clients only subscribe).
fn server_info(name: &str) -> String {
    // Distinguishes server instances, so the app knows a reconnection reached a new one.
    let since_epoch = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    serde_json::json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": format!("{}-{}", std::process::id(), since_epoch.as_nanos()),
    })
    .to_string()
}

/// The `advertise` message for all channels.
fn advertise(channels: &[ChannelSpec]) -> String {
    let channels: Vec<_> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (encoding, schema_encoding, schema) = c.schema.advertised();
            serde_json::json!({
                "id": i + 1,
                "topic": c.topic,
                "encoding": encoding,
                "schemaName": c.schema_name,
                "schema": schema,
                "schemaEncoding": schema_encoding,
            })
        })
        .collect();
    serde_json::json!({ "op": "advertise", "channels": channels }).to_string()
}

#[cfg(test)]
mod tests;
