//! Real sockets on 127.0.0.1, tungstenite as the client. No test asserts a duration: waits
//! poll with a generous deadline, which only bounds how long a failure takes to show.

use std::net::{Shutdown, TcpStream};
use std::thread;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

use super::*;

const DEADLINE: Duration = Duration::from_secs(10);

type Ws = WebSocket<TcpStream>;

const CYCLE_SCHEMA: &str = r#"{"type":"object","properties":{"seq":{"type":"integer"},"q":{"type":"array","items":{"type":"number"}}}}"#;
const STATUS_SCHEMA: &str = r#"{"type":"object","properties":{"active":{"type":"string"}}}"#;

fn channels() -> Vec<ChannelSpec> {
    vec![
        ChannelSpec {
            topic: "/cycle".to_owned(),
            schema_name: "torqueloop.Cycle".to_owned(),
            schema: Schema::Json(CYCLE_SCHEMA.to_owned()),
        },
        ChannelSpec {
            topic: "/status".to_owned(),
            schema_name: "torqueloop.Status".to_owned(),
            schema: Schema::Json(STATUS_SCHEMA.to_owned()),
        },
    ]
}

fn server_with_queue(client_queue: usize) -> LiveServer {
    let options = LiveOptions {
        server_name: "test rig".to_owned(),
        client_queue,
        ..LiveOptions::default()
    };
    LiveServer::bind("127.0.0.1:0".parse().unwrap(), channels(), options).unwrap()
}

fn server() -> LiveServer {
    server_with_queue(LiveOptions::default().client_queue)
}

fn tcp(server: &LiveServer) -> TcpStream {
    let stream = TcpStream::connect(server.local_addr()).unwrap();
    // A read that never comes fails the test instead of hanging it.
    stream.set_read_timeout(Some(DEADLINE)).unwrap();
    stream
}

/// Connects as the Foxglove app does, asking for the subprotocol.
fn connect(server: &LiveServer) -> Ws {
    let mut request = format!("ws://{}/", server.local_addr())
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
    let (ws, response) = tungstenite::client(request, tcp(server)).unwrap();
    assert_eq!(response.headers()["Sec-WebSocket-Protocol"], SUBPROTOCOL);
    ws
}

/// Connects and reads the greeting, returning `serverInfo` and `advertise`.
fn connect_hello(server: &LiveServer) -> (Ws, Value, Value) {
    let mut ws = connect(server);
    let info = read_json(&mut ws);
    let advertise = read_json(&mut ws);
    (ws, info, advertise)
}

fn read_json(ws: &mut Ws) -> Value {
    loop {
        match ws.read().unwrap() {
            Message::Text(text) => return serde_json::from_str(text.as_str()).unwrap(),
            Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("expected a JSON message, got {other:?}"),
        }
    }
}

/// The next Message Data frame, skipping status messages: (subscription, time, payload).
fn next_data(ws: &mut Ws) -> (u32, u64, Vec<u8>) {
    loop {
        match ws.read().unwrap() {
            Message::Binary(frame) => {
                assert!(frame.len() >= 13, "short frame {frame:?}");
                assert_eq!(frame[0], 0x01, "Message Data opcode");
                let sub = u32::from_le_bytes(frame[1..5].try_into().unwrap());
                let time = u64::from_le_bytes(frame[5..13].try_into().unwrap());
                return (sub, time, frame[13..].to_vec());
            }
            Message::Text(text) => {
                let v: Value = serde_json::from_str(text.as_str()).unwrap();
                assert_eq!(v["op"], "status", "unexpected {v}");
            }
            Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("expected Message Data, got {other:?}"),
        }
    }
}

fn send(ws: &mut Ws, value: Value) {
    ws.send(Message::text(value.to_string())).unwrap();
}

fn subscribe(ws: &mut Ws, id: u32, channel: ChannelId) {
    send(
        ws,
        json!({"op": "subscribe", "subscriptions": [{"id": id, "channelId": channel.0}]}),
    );
}

fn unsubscribe(ws: &mut Ws, id: u32) {
    send(ws, json!({"op": "unsubscribe", "subscriptionIds": [id]}));
}

/// Returns once the server has handled every request `ws` sent before: requests are
/// handled in order, and an unknown unsubscribe is answered with a status.
fn sync(ws: &mut Ws) {
    unsubscribe(ws, u32::MAX);
    loop {
        let status = read_json(ws);
        assert_eq!(status["op"], "status", "{status}");
        if status["message"]
            .as_str()
            .unwrap()
            .contains(&u32::MAX.to_string())
        {
            return;
        }
    }
}

/// Polls `done` until it holds; panics after [`DEADLINE`].
fn eventually(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + DEADLINE;
    while !done() {
        assert!(Instant::now() < deadline, "{what}: not within {DEADLINE:?}");
        thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn greets_with_server_info_then_advertise() {
    let server = server();
    let (_ws, info, advertise) = connect_hello(&server);
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["name"], "test rig");
    assert_eq!(info["capabilities"], json!([]));
    assert_eq!(info["supportedEncodings"], json!([]));
    assert_eq!(info["metadata"], json!({}));
    assert!(info["sessionId"].as_str().is_some_and(|s| !s.is_empty()));

    assert_eq!(advertise["op"], "advertise");
    let advertised = advertise["channels"].as_array().unwrap();
    assert_eq!(advertised.len(), 2);
    for (c, spec) in advertised.iter().zip(channels()) {
        let id = server.channel(&spec.topic).unwrap();
        assert_eq!(c["id"], id.0);
        assert_eq!(c["topic"], spec.topic);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaName"], spec.schema_name);
        assert_eq!(c["schemaEncoding"], "jsonschema");
        // The schema travels as a string holding JSON.
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        let Schema::Json(text) = &spec.schema else {
            panic!("the test's channels are JSON")
        };
        assert_eq!(schema, serde_json::from_str::<Value>(text).unwrap());
    }
    assert_eq!(server.channel("/nope"), None);
    assert_eq!(server.clients(), 1);
}

#[test]
fn subscribed_channel_gets_message_data() {
    let server = server();
    let cycle = server.channel("/cycle").unwrap();
    let (mut ws, _, _) = connect_hello(&server);
    assert!(!server.wanted(cycle));
    subscribe(&mut ws, 7, cycle);
    eventually("subscription seen", || server.wanted(cycle));

    let payload = br#"{"seq":1,"q":[0.5,-0.25]}"#;
    server.publish(cycle, 1_234_567_890_123, payload);
    assert_eq!(next_data(&mut ws), (7, 1_234_567_890_123, payload.to_vec()));

    // Pings are answered while subscribed.
    ws.send(Message::Ping(b"hi".to_vec().into())).unwrap();
    match ws.read().unwrap() {
        Message::Pong(data) => assert_eq!(&data[..], b"hi"),
        other => panic!("expected a pong, got {other:?}"),
    }
    assert_eq!(server.dropped(), 0);
}

#[test]
fn only_subscribed_channels_are_sent_and_wanted_follows() {
    let server = server();
    let cycle = server.channel("/cycle").unwrap();
    let status = server.channel("/status").unwrap();
    let (mut ws, _, _) = connect_hello(&server);

    subscribe(&mut ws, 1, cycle);
    eventually("cycle wanted", || server.wanted(cycle));
    assert!(!server.wanted(status));
    // Frames arrive in publish order, so had /status been sent it would come first.
    server.publish(status, 1, b"{\"active\":\"a\"}");
    server.publish(cycle, 2, b"{\"seq\":2}");
    assert_eq!(next_data(&mut ws), (1, 2, b"{\"seq\":2}".to_vec()));

    unsubscribe(&mut ws, 1);
    eventually("cycle no longer wanted", || !server.wanted(cycle));
    server.publish(cycle, 3, b"{\"seq\":3}");
    subscribe(&mut ws, 2, status);
    eventually("status wanted", || server.wanted(status));
    server.publish(status, 4, b"{\"active\":\"b\"}");
    assert_eq!(next_data(&mut ws), (2, 4, b"{\"active\":\"b\"}".to_vec()));

    // A second client keeps /cycle wanted when the first leaves.
    let (mut other, _, _) = connect_hello(&server);
    subscribe(&mut ws, 3, cycle);
    subscribe(&mut other, 9, cycle);
    sync(&mut other);
    assert_eq!(server.clients(), 2);
    ws.close(None).unwrap();
    eventually("first client gone", || server.clients() == 1);
    assert!(server.wanted(cycle), "the other client still subscribes");
    assert!(
        !server.wanted(status),
        "only the first client subscribed to /status"
    );
    drop(other);
    eventually("all gone", || {
        server.clients() == 0 && !server.wanted(cycle)
    });
}

#[test]
fn malformed_requests_are_answered_and_ignored() {
    let server = server();
    let cycle = server.channel("/cycle").unwrap();
    let (mut ws, _, _) = connect_hello(&server);
    ws.send(Message::text("not json")).unwrap();
    ws.send(Message::text(r#"{"op":"subscribe"}"#)).unwrap();
    ws.send(Message::text(r#"{"op":"fly","to":"moon"}"#))
        .unwrap();
    ws.send(Message::text(r#"[1,2,3]"#)).unwrap();
    ws.send(Message::binary(vec![1, 0, 0, 0, 0])).unwrap();
    subscribe(&mut ws, 1, ChannelId(99));
    unsubscribe(&mut ws, 42);
    for _ in 0..7 {
        let status = read_json(&mut ws);
        assert_eq!(status["op"], "status", "{status}");
        assert!(status["message"].as_str().is_some_and(|m| !m.is_empty()));
    }
    subscribe(&mut ws, 5, cycle);
    // A second subscription to the same channel, or a reused id, is refused.
    subscribe(&mut ws, 6, cycle);
    subscribe(&mut ws, 5, server.channel("/status").unwrap());
    assert_eq!(read_json(&mut ws)["level"], 2);
    assert_eq!(read_json(&mut ws)["level"], 2);
    assert!(server.wanted(cycle));
    assert!(!server.wanted(server.channel("/status").unwrap()));
    server.publish(cycle, 10, b"{}");
    assert_eq!(next_data(&mut ws), (5, 10, b"{}".to_vec()));
    // The server goes on serving others.
    let (_other, info, _) = connect_hello(&server);
    assert_eq!(info["op"], "serverInfo");
}

#[test]
fn remote_bind_needs_allow_remote() {
    let addr: SocketAddr = "0.0.0.0:0".parse().unwrap();
    let error = LiveServer::bind(addr, channels(), LiveOptions::default()).unwrap_err();
    assert!(matches!(error, LiveError::NotLoopback { .. }), "{error:?}");
    let message = error.to_string();
    assert!(message.contains("not a loopback address"), "{message}");
    assert!(message.contains("allow_remote"), "{message}");

    let options = LiveOptions {
        allow_remote: true,
        ..LiveOptions::default()
    };
    let server = LiveServer::bind(addr, channels(), options).unwrap();
    assert_ne!(server.local_addr().port(), 0);
}

#[test]
fn bind_refuses_bad_channels_and_busy_ports() {
    let loopback: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let mut twice = channels();
    twice.push(twice[0].clone());
    let error = LiveServer::bind(loopback, twice, LiveOptions::default()).unwrap_err();
    assert!(matches!(error, LiveError::DuplicateTopic { ref topic } if topic == "/cycle"));

    let mut bad = channels();
    bad[1].schema = Schema::Json("{not json".to_owned());
    let error = LiveServer::bind(loopback, bad, LiveOptions::default()).unwrap_err();
    assert!(matches!(error, LiveError::Schema { ref topic, .. } if topic == "/status"));

    let first = server();
    let error =
        LiveServer::bind(first.local_addr(), channels(), LiveOptions::default()).unwrap_err();
    assert!(matches!(error, LiveError::Bind { .. }), "{error:?}");
}

#[test]
fn abrupt_disconnect_is_noticed() {
    let server = server();
    let cycle = server.channel("/cycle").unwrap();
    let (mut ws, _, _) = connect_hello(&server);
    subscribe(&mut ws, 1, cycle);
    eventually("subscribed", || server.wanted(cycle));
    // No close frame: the TCP connection just ends.
    ws.get_ref().shutdown(Shutdown::Both).unwrap();
    drop(ws);
    eventually("client removed", || {
        server.clients() == 0 && !server.wanted(cycle)
    });
    // Publishing to nobody is fine.
    server.publish(cycle, 1, b"{}");
    assert_eq!(server.dropped(), 0);
}

#[test]
fn full_queue_drops_and_counts_instead_of_blocking() {
    let server = server_with_queue(8);
    let cycle = server.channel("/cycle").unwrap();
    let (mut ws, _, _) = connect_hello(&server);
    subscribe(&mut ws, 3, cycle);
    eventually("subscribed", || server.wanted(cycle));

    // The client reads nothing, so once the socket buffers fill the queue must drop.
    let mut payload = vec![b' '; 16 * 1024];
    let mut published: u64 = 0;
    while server.dropped() == 0 {
        assert!(
            published < 50_000,
            "nothing dropped after {published} messages"
        );
        payload[..8].copy_from_slice(&published.to_le_bytes());
        server.publish(cycle, published, &payload);
        published += 1;
    }
    let dropped = server.dropped();
    assert!(dropped > 0);
    // Everything not dropped still arrives, in order and intact.
    let mut last = None;
    for _ in 0..published - dropped {
        let (sub, time, data) = next_data(&mut ws);
        assert_eq!(sub, 3);
        assert_eq!(data.len(), payload.len());
        assert_eq!(u64::from_le_bytes(data[..8].try_into().unwrap()), time);
        assert!(
            last.is_none_or(|l| time > l),
            "out of order: {time} after {last:?}"
        );
        last = Some(time);
    }
    assert_eq!(server.clients(), 1);
}

#[test]
fn silent_tcp_client_does_not_block_others_or_drop() {
    let server = server();
    // Connects, never sends a handshake.
    let _silent = tcp(&server);
    let (_ws, info, _) = connect_hello(&server);
    assert_eq!(info["op"], "serverInfo");
    // Drop must return although a connection is mid-handshake.
    drop(server);
}

#[test]
fn client_without_subprotocol_is_refused() {
    let server = server();
    let request = format!("ws://{}/", server.local_addr());
    match tungstenite::client(request, tcp(&server)) {
        Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            assert_eq!(response.status(), 400);
        }
        other => panic!("expected a refusal, got {:?}", other.map(|_| ())),
    }
    assert_eq!(server.clients(), 0);
}

#[test]
fn drop_closes_clients_with_going_away() {
    let server = server();
    let (mut ws, _, _) = connect_hello(&server);
    eventually("connected", || server.clients() == 1);
    drop(server);
    loop {
        match ws.read() {
            Ok(Message::Close(Some(frame))) => break assert_eq!(frame.code, CloseCode::Away),
            Ok(Message::Ping(_) | Message::Pong(_)) => {}
            other => panic!("expected a close frame, got {other:?}"),
        }
    }
}

#[test]
fn parse_listen_forms() {
    let v4 = |port| SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port);
    assert_eq!(parse_listen("127.0.0.1:8765").unwrap(), v4(8765));
    assert_eq!(parse_listen("localhost:8765").unwrap(), v4(8765));
    assert_eq!(parse_listen(":8765").unwrap(), v4(8765));
    assert_eq!(parse_listen(" :0 ").unwrap(), v4(0));
    assert_eq!(
        parse_listen("[::1]:8765").unwrap(),
        "[::1]:8765".parse::<SocketAddr>().unwrap()
    );
    assert_eq!(
        parse_listen("0.0.0.0:8765").unwrap(),
        "0.0.0.0:8765".parse::<SocketAddr>().unwrap()
    );
    for (text, says) in [
        ("8765", "no port"),
        ("localhost", "no port"),
        ("example.com:8765", "not an IP address"),
        (":http", "port"),
        (":70000", "port"),
        ("::1:8765", "brackets"),
        ("", "no port"),
    ] {
        let message = parse_listen(text).unwrap_err().to_string();
        assert!(message.contains(says), "{text:?}: {message}");
        assert!(message.contains("expected IP:PORT"), "{text:?}: {message}");
    }
}

/// Messages the probe publishes per scenario (2 s at 400 Hz; the probe's queue holds them all).
const PROBE_MESSAGES: u64 = 800;

/// Connects a well-behaved client to /cycle, publishes [`PROBE_MESSAGES`] at 400 Hz, and
/// returns how many of them the client got.
fn probe(server: &Arc<LiveServer>) -> u64 {
    let cycle = server.channel("/cycle").unwrap();
    let (mut ws, info, _) = connect_hello(server);
    assert_eq!(info["op"], "serverInfo");
    subscribe(&mut ws, 1, cycle);
    sync(&mut ws);
    let publisher = {
        let server = Arc::clone(server);
        thread::spawn(move || {
            for seq in 0..PROBE_MESSAGES {
                server.publish(cycle, seq, format!("{{\"seq\":{seq}}}").as_bytes());
                thread::sleep(Duration::from_micros(2500));
            }
        })
    };
    let mut got = 0;
    let deadline = Instant::now() + DEADLINE;
    while Instant::now() < deadline {
        let (_, time, _) = next_data(&mut ws);
        got += 1;
        if time == PROBE_MESSAGES - 1 {
            break;
        }
    }
    publisher.join().unwrap();
    got
}

/// Clients that behave (subscribed, reading) until `stop`.
fn readers(server: &LiveServer, n: usize, stop: &Arc<AtomicBool>) -> Vec<thread::JoinHandle<()>> {
    let cycle = server.channel("/cycle").unwrap();
    (0..n)
        .map(|_| {
            let (mut ws, _, _) = connect_hello(server);
            subscribe(&mut ws, 1, cycle);
            ws.get_ref()
                .set_read_timeout(Some(Duration::from_millis(50)))
                .unwrap();
            let stop = Arc::clone(stop);
            thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let _ = ws.read();
                }
            })
        })
        .collect()
}

/// A client that watches gets its stream whatever the other connections do: 50 other clients
/// streaming, 40 half-open connections (TCP only, no handshake: the slowloris case) held, 32
/// clients idle after their handshake — each time at least 95 % of what it gets alone.
#[test]
fn a_watching_client_gets_its_stream_beside_50_clients_40_half_open_and_32_idle() {
    let server = Arc::new(server());
    let alone = probe(&server);
    assert!(alone >= PROBE_MESSAGES * 95 / 100, "alone it got {alone}");

    let stop = Arc::new(AtomicBool::new(false));
    let others = readers(&server, 50, &stop);
    let beside_50 = probe(&server);
    stop.store(true, Ordering::Relaxed);
    for t in others {
        t.join().unwrap();
    }
    eventually("the 50 others gone", || server.clients() == 0);

    // Half-open: these never handshake; the oldest give their place to newer connections.
    let half_open: Vec<TcpStream> = (0..40).map(|_| tcp(&server)).collect();
    let beside_half_open = probe(&server);
    drop(half_open);

    let idle: Vec<Ws> = (0..32).map(|_| connect_hello(&server).0).collect();
    let beside_idle = probe(&server);
    drop(idle);

    for (what, got) in [
        ("50 clients", beside_50),
        ("40 half-open", beside_half_open),
        ("32 idle", beside_idle),
    ] {
        assert!(
            got * 100 >= alone * 95,
            "beside {what} it got {got} of {PROBE_MESSAGES} (alone {alone})"
        );
    }
}

/// Past [`MAX_CLIENTS`] a new client is refused at its handshake with 503 and the reason; once
/// one leaves, the next is taken.
#[test]
fn past_the_client_limit_a_client_is_refused_with_the_reason() {
    let server = server();
    let held: Vec<Ws> = (0..MAX_CLIENTS).map(|_| connect(&server)).collect();
    let mut request = format!("ws://{}/", server.local_addr())
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
    match tungstenite::client(request, tcp(&server)) {
        Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            assert_eq!(response.status(), 503);
            let body = String::from_utf8_lossy(response.body().as_deref().unwrap_or_default())
                .into_owned();
            assert!(
                body.contains("server full") && body.contains("64 clients"),
                "{body}"
            );
        }
        other => panic!("client {} was not refused: {other:?}", MAX_CLIENTS + 1),
    }
    drop(held);
    eventually("a place free again", || server.clients() == 0);
    let (_ws, info, _) = connect_hello(&server);
    assert_eq!(info["op"], "serverInfo");
}

/// A client that subscribes to nothing and sends nothing is closed after the idle timeout,
/// with the reason; one that watches is not.
#[test]
fn an_idle_client_is_closed_with_the_reason_and_a_watching_one_is_not() {
    let options = LiveOptions {
        idle_timeout: Duration::from_millis(300),
        ..LiveOptions::default()
    };
    let server = LiveServer::bind("127.0.0.1:0".parse().unwrap(), channels(), options).unwrap();
    let cycle = server.channel("/cycle").unwrap();
    let (mut watching, _, _) = connect_hello(&server);
    subscribe(&mut watching, 1, cycle);
    sync(&mut watching);
    let (mut idle, _, _) = connect_hello(&server);
    let closed = loop {
        match idle.read() {
            Ok(Message::Close(frame)) => break frame,
            Ok(_) => {}
            Err(e) => panic!("no close frame: {e}"),
        }
    };
    let frame = closed.expect("a close frame with a reason");
    assert_eq!(frame.code, CloseCode::Policy);
    assert!(frame.reason.contains("idle"), "{}", frame.reason);
    server.publish(cycle, 7, b"{}");
    let (_, time, _) = next_data(&mut watching);
    assert_eq!(time, 7);
}
