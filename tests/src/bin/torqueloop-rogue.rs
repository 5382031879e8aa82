//! A hostile or mistaken client of a torqueloop instance, written from docs/protocol.md alone
//! (iceoryx2 0.10 and the documented layouts; none of torqueloop's crates), for the system
//! tests of who drives the arm.
//!
//! `torqueloop-rogue MODE INSTANCE [SOURCE] [U0 U1]` — modes:
//!
//! * `squat`: take the writer of `torqueloop/<instance>/command/<source>` (waiting while
//!   another process holds it) and answer every sample on the sensor board with u = (U0, U1)
//!   as that source; prints `writing` once it holds the board;
//! * `copy`: like `squat`, but answer with the command the active source's controller wrote
//!   for the same seq (found by listing the instance's command boards: the plain or keyed board
//!   of source 1 that has a writer), flagged STANDBY — a process that would pass a handover's
//!   valid-cycle and bump gates;
//! * `race`: list the instance's keyed boards of the source (`command/<source>/<tag>`) and take
//!   the writer of every one that has none (the boards restarted controllers would write), then
//!   answer every sample with u = (U0, U1) on all of them.
//!
//! Every line it prints is `writing` or `sent N` (at the end: SIGTERM/SIGINT).

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// docs/protocol.md: `torqueloop::SensorSample` (168 bytes).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::SensorSample")]
struct SensorSample {
    layout_version: u32,
    status: u32,
    seq: u64,
    sample_time_ns: u64,
    publish_ns: u64,
    active_source: u32,
    dof: u32,
    q: [f64; 8],
    dq: [f64; 8],
}

/// docs/protocol.md: `torqueloop::TorqueCommand` (816 bytes).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::TorqueCommand")]
struct TorqueCommand {
    layout_version: u32,
    source_id: u32,
    seq: u64,
    variant: u32,
    flags: u32,
    receive_ns: u64,
    send_ns: u64,
    dof: u32,
    params: u32,
    u: [f64; 8],
    theta_hat: [f64; 88],
}

impl Default for TorqueCommand {
    fn default() -> Self {
        // SAFETY: u32, u64 and f64 arrays only: all-zero bytes are a valid value of each.
        unsafe { std::mem::zeroed() }
    }
}

const LAYOUT_VERSION: u32 = 4;
const STANDBY: u32 = 1;
/// docs/protocol.md: boards have u64 keys, max_nodes 16; sensor 8 readers, command 4, and one
/// entry per writer generation (8).
const MAX_NODES: usize = 16;
const SENSOR_READERS: usize = 8;
const COMMAND_READERS: usize = 4;
const GENERATIONS: u64 = 8;

type Board = iceoryx2::service::port_factory::blackboard::PortFactory<ipc::Service, u64>;

fn config(instance: &str) -> Config {
    let mut c = Config::default();
    c.global.prefix =
        iceoryx2::prelude::FileName::new(format!("tl_{instance}_").as_bytes()).expect("prefix");
    c
}

fn open_or_create<T: ZeroCopySend + Copy + Default + core::fmt::Debug + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    readers: usize,
    keys: u64,
) -> Board {
    let service: ServiceName = name.try_into().expect("service name");
    loop {
        if let Ok(b) = node
            .service_builder(&service)
            .blackboard_opener::<u64>()
            .max_readers(readers)
            .max_nodes(MAX_NODES)
            .open()
        {
            return b;
        }
        let mut creator = node
            .service_builder(&service)
            .blackboard_creator::<u64>()
            .max_readers(readers)
            .max_nodes(MAX_NODES);
        for key in 0..keys {
            creator = creator.add_with_default::<T>(key);
        }
        if let Ok(b) = creator.create() {
            return b;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The command boards of `source` that exist on the instance (plain and keyed), by listing.
fn boards_of(instance: &str, source: u32) -> Vec<String> {
    let prefix = format!("torqueloop/{instance}/command/{source}");
    let mut found = Vec::new();
    let _ = ipc::Service::list(&config(instance), |s| {
        let c = &s.static_details;
        let name = c.name().as_str();
        if matches!(c.messaging_pattern(), MessagingPattern::Blackboard(_))
            && (name == prefix || name.starts_with(&format!("{prefix}/")))
        {
            found.push(name.to_owned());
        }
        CallbackProgression::Continue
    });
    found
}

/// Every entry key a board of that name has: keyed boards one, plain boards eight.
fn keys_of(name: &str, instance: &str) -> u64 {
    let plain = name.matches('/').count()
        == format!("torqueloop/{instance}/command/1")
            .matches('/')
            .count();
    if plain {
        GENERATIONS
    } else {
        1
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("");
    let instance = args
        .get(2)
        .expect("usage: torqueloop-rogue MODE INSTANCE [SOURCE] [U0 U1]");
    let source: u32 = args.get(3).map_or(1, |s| s.parse().expect("source"));
    let u = [
        args.get(4).map_or(123.456, |s| s.parse().expect("u0")),
        args.get(5).map_or(12.3456, |s| s.parse().expect("u1")),
    ];
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [libc::SIGINT, libc::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).expect("signal handler");
    }
    let node = NodeBuilder::new()
        .config(&config(instance))
        .name(&"rogue".try_into().expect("node name"))
        .create::<ipc::Service>()
        .expect("node");
    let sensor = open_or_create::<SensorSample>(
        &node,
        &format!("torqueloop/{instance}/sensor"),
        SENSOR_READERS,
        GENERATIONS,
    );
    let sensor_reader = sensor.reader_builder().create().expect("sensor reader");
    let samples: Vec<_> = (0..GENERATIONS)
        .map(|k| {
            sensor_reader
                .entry::<SensorSample>(&k)
                .expect("sensor entry")
        })
        .collect();
    // The boards it writes, each with its writer and entry.
    let mut held = Vec::new();
    if mode == "race" {
        let until = std::time::Instant::now() + Duration::from_secs(10);
        while held.is_empty() && std::time::Instant::now() < until {
            for name in boards_of(instance, source) {
                if keys_of(&name, instance) != 1 {
                    continue;
                }
                let b = open_or_create::<TorqueCommand>(&node, &name, COMMAND_READERS, 1);
                if b.dynamic_config().number_of_writers() > 0 {
                    continue;
                }
                if let Ok(w) = b.writer_builder().create() {
                    if let Ok(e) = w.entry::<TorqueCommand>(&0) {
                        held.push((e, w, b));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    } else {
        let board = open_or_create::<TorqueCommand>(
            &node,
            &format!("torqueloop/{instance}/command/{source}"),
            COMMAND_READERS,
            GENERATIONS,
        );
        // Take the board's writer as soon as it is free, and the first free generation's entry.
        loop {
            if stop.load(Ordering::Relaxed) {
                println!("sent 0");
                return;
            }
            let _ = node.try_cleanup_dead_nodes();
            if let Ok(w) = board.writer_builder().create() {
                if let Some(e) = (0..GENERATIONS).find_map(|g| w.entry::<TorqueCommand>(&g).ok()) {
                    held.push((e, w, board));
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    println!("writing");
    // The incumbent's board (the one of source 1 with a writer), to copy from.
    let incumbent = (mode == "copy").then(|| loop {
        let live = boards_of(instance, 1).into_iter().find_map(|name| {
            let keys = keys_of(&name, instance);
            let b = open_or_create::<TorqueCommand>(&node, &name, COMMAND_READERS, keys);
            (b.dynamic_config().number_of_writers() > 0).then_some((b, keys))
        });
        if let Some((b, keys)) = live {
            let r = b.reader_builder().create().expect("reader");
            let entries: Vec<_> = (0..keys)
                .filter_map(|k| r.entry::<TorqueCommand>(&k).ok())
                .collect();
            break (entries, r, b);
        }
        std::thread::sleep(Duration::from_millis(10));
    });
    let mut last = (0, 0);
    let mut sent = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let newest = samples
            .iter()
            .map(|e| *e.get())
            .max_by_key(|s| s.publish_ns)
            .unwrap_or_default();
        if newest.publish_ns != 0 && (newest.seq, newest.publish_ns) != last {
            let mut cmd = TorqueCommand {
                layout_version: LAYOUT_VERSION,
                source_id: source,
                seq: newest.seq,
                variant: 255,
                // As many joints as the plant's arm has: a command of another shape would be
                // refused for that alone.
                dof: newest.dof,
                u: {
                    let mut wide = [0.0; 8];
                    wide[..2].copy_from_slice(&u);
                    wide
                },
                send_ns: newest.publish_ns + 1,
                ..Default::default()
            };
            let mut ready = true;
            if let Some((entries, _, _)) = &incumbent {
                match entries
                    .iter()
                    .map(|e| *e.get())
                    .find(|c| c.seq == newest.seq)
                {
                    Some(c) => {
                        cmd.u = c.u;
                        cmd.theta_hat = c.theta_hat;
                        cmd.params = c.params;
                        cmd.variant = c.variant;
                        cmd.flags = STANDBY;
                    }
                    None => ready = false,
                }
            }
            if ready {
                last = (newest.seq, newest.publish_ns);
                for (entry, _, _) in &held {
                    entry.update_with_copy(cmd);
                    sent += 1;
                }
            }
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    // Entry handles drop before their writers, writers before their boards.
    drop(incumbent);
    drop(held);
    println!("sent {sent}");
}
