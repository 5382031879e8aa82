//! `loopbench ladder`: the floor ladder at the loop's own cadence.
//!
//! For each rate, three bare two-process ping-pongs, all with the same cadence, cores and
//! priority as the loop (the initiator sleeps to an absolute tick with
//! `clock_nanosleep(TIMER_ABSTIME)` on `CLOCK_MONOTONIC`, pinned to the plant's core, `SCHED_FIFO`
//! where permitted; the responder, a second `loopbench` process, spins on the controller's
//! core):
//!
//! * **raw shm**: two counters on one shared page (the existing `roundtrip` floor, at cadence);
//! * **bare pub/sub**: an iceoryx2 0.10 publish-subscribe ping-pong of a 112-byte payload
//!   (`send_copy` / `receive` polled for the echoed seq);
//! * **bare blackboard**: an iceoryx2 0.10 blackboard ping-pong of the same payload (writer
//!   `entry().update_with_copy`, reader `entry().get()` polled for a new seq);
//!
//! then the loop itself (`torqueloop run --mode realtime --set ipc.wait=spin`, over its one hard
//! path, the blackboards) at that rate. Last, the highest rate at which the loop's
//! deadline-miss rate stays within the OS baseline's (`torqueloop run --baseline`, the plant's own
//! empty wake-ups on the same core, priority and period, then the loop, one run per rate).

use anyhow::{bail, Context};
use hdrhistogram::Histogram;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;
use torqueloop_rt::{monotonic_ns, PeriodicClock};

/// Words of the ping-pong payload: the size of the loop's larger hop, its torque command (816
/// bytes since layout 4 sized it for 8 joints).
const PAYLOAD_WORDS: usize = core::mem::size_of::<torqueloop_proto::TorqueCommand>() / 8;

/// The ping-pong payload. Word 0 is the seq.
pub type Payload = [u64; PAYLOAD_WORDS];

/// Seq that tells a responder to stop.
const STOP: u64 = u64::MAX;

/// How long an initiator waits for one answer before it gives up on the responder (ns).
/// 2 s; tests on a loaded host raise it.
static ANSWER_TIMEOUT_NS: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(2_000_000_000);

fn answer_timeout_ns() -> u64 {
    ANSWER_TIMEOUT_NS.load(Ordering::Relaxed)
}

/// Back-to-back round trips before the measured ones (start-up, connections, first faults).
const WARMUP_PINGS: u64 = 200;

/// The `ladder` subcommand's arguments.
#[derive(Debug, clap::Args)]
pub struct LadderArgs {
    /// Rates of the ladder (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "400,1000,4000")]
    pub rates: Vec<f64>,
    /// Seconds per floor and per loop run at each rate.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Rates stepped through for the highest rate whose loop deadline-miss rate stays within the
    /// OS baseline's (Hz), comma-separated; `none` skips the search.
    #[arg(long, value_delimiter = ',', default_value = "400,1000,2000,4000,8000")]
    pub max_rates: Vec<String>,
    /// Seconds of baseline, and then of loop, per rate of the search (default: --seconds).
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// Core of the initiator and of the plant.
    #[arg(long, default_value_t = 0)]
    pub initiator_core: usize,
    /// Core of the responder and of the controller.
    #[arg(long, default_value_t = 1)]
    pub responder_core: usize,
    /// SCHED_FIFO priority of the initiator and of the plant, where permitted (0 = SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// The initiator's and the plant's spin margin (µs): wake this much before the tick and
    /// spin to it (0 = sleep to the tick, the cold path).
    #[arg(long, default_value_t = 0)]
    pub spin_margin_us: u64,
}

/// The hidden responder subcommand's arguments.
#[derive(Debug, clap::Args)]
pub struct PongArgs {
    /// `shm`, `pubsub` or `blackboard`.
    pub floor: String,
    /// The shared page (shm) or the iceoryx2 instance (pubsub, blackboard).
    pub endpoint: String,
    /// Core to spin on.
    #[arg(long)]
    pub core: Option<usize>,
}

/// One rung of bare ping-pong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Floor {
    /// Two counters on one shared page.
    Shm,
    /// iceoryx2 publish-subscribe, 112-byte payload.
    PubSub,
    /// iceoryx2 blackboard, 112-byte payload.
    Blackboard,
}

impl Floor {
    const ALL: [Floor; 3] = [Floor::Shm, Floor::PubSub, Floor::Blackboard];

    fn key(self) -> &'static str {
        match self {
            Floor::Shm => "shm",
            Floor::PubSub => "pubsub",
            Floor::Blackboard => "blackboard",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Floor::Shm => "raw shm spin",
            Floor::PubSub => "bare iox2 pub/sub",
            Floor::Blackboard => "bare iox2 blackboard",
        }
    }

    fn parse(s: &str) -> anyhow::Result<Self> {
        Floor::ALL
            .into_iter()
            .find(|f| f.key() == s)
            .with_context(|| format!("unknown floor {s:?}: expected shm, pubsub or blackboard"))
    }
}

/// Where and how the initiator runs.
#[derive(Debug, Clone)]
pub struct Cadence {
    /// Ticks per second.
    pub rate_hz: f64,
    /// Wake this much before each tick and spin to it (ns).
    pub spin_margin_ns: u64,
}

impl Cadence {
    fn period_ns(&self) -> u64 {
        period_ns(self.rate_hz)
    }
}

fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round().max(1.0) as u64
}

/// A started responder: a second process, or (in tests) a thread.
pub enum Responder {
    /// A `loopbench ladder-pong` process.
    Process(std::process::Child),
    /// A thread of this process.
    #[cfg_attr(not(test), allow(dead_code))]
    Thread(std::thread::JoinHandle<anyhow::Result<()>>),
}

impl Responder {
    fn join(self) -> anyhow::Result<()> {
        match self {
            Responder::Process(mut c) => {
                let status = c.wait()?;
                if !status.success() {
                    bail!("the responder process failed: {status}");
                }
                Ok(())
            }
            Responder::Thread(t) => t
                .join()
                .map_err(|_| anyhow::anyhow!("the responder thread panicked"))?,
        }
    }

    /// Whether it is still running.
    fn running(&mut self) -> bool {
        match self {
            Responder::Process(c) => matches!(c.try_wait(), Ok(None)),
            Responder::Thread(t) => !t.is_finished(),
        }
    }

    fn kill(self) {
        match self {
            Responder::Process(mut c) => {
                let _ = c.kill();
                let _ = c.wait();
            }
            // A thread cannot be killed; it stops at the STOP seq or with the process.
            Responder::Thread(_) => {}
        }
    }
}

/// The calling thread's CPU affinity mask.
fn current_affinity() -> anyhow::Result<libc::cpu_set_t> {
    // SAFETY: an all-zero cpu_set_t is a valid empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `set` is valid writable storage of the size passed.
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        bail!("sched_getaffinity: {}", std::io::Error::last_os_error());
    }
    Ok(set)
}

/// Starts the responder of `floor` on `endpoint` as a second `loopbench` process on `core`.
///
/// The initiator's thread is pinned and may be SCHED_FIFO, and a child inherits both: the child
/// starts on `mask` (the process's mask before any pinning) with SCHED_OTHER instead, so it
/// never competes with the initiator on its core at its priority.
fn spawn_process(
    floor: Floor,
    endpoint: &str,
    core: usize,
    mask: libc::cpu_set_t,
) -> anyhow::Result<Responder> {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(["ladder-pong", floor.key(), endpoint, "--core"])
        .arg(core.to_string());
    torqueloop_rt::process::die_with_parent(&mut cmd);
    // SAFETY: the hook runs in the forked child before exec and makes only two
    // async-signal-safe system calls on its own copy of `mask` and a local sched_param; it
    // allocates nothing and takes no lock. Their results are ignored: the responder pins itself.
    unsafe {
        cmd.pre_exec(move || {
            let param = libc::sched_param { sched_priority: 0 };
            libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mask);
            Ok(())
        });
    }
    Ok(Responder::Process(
        cmd.spawn().context("cannot start the responder")?,
    ))
}

/// The responder side (`loopbench ladder-pong`): pin, then echo until told to stop.
pub fn pong_main(args: &PongArgs) -> anyhow::Result<()> {
    if let Some(core) = args.core {
        if let Err(e) = torqueloop_rt::host::set_affinity(&[core]) {
            eprintln!("loopbench ladder-pong: cannot pin to core {core}: {e}");
        }
    }
    respond(Floor::parse(&args.floor)?, &args.endpoint)
}

/// Echoes pings of `floor` on `endpoint` until the STOP seq.
pub fn respond(floor: Floor, endpoint: &str) -> anyhow::Result<()> {
    match floor {
        Floor::Shm => super::pong(Path::new(endpoint)),
        Floor::PubSub => respond_pubsub(endpoint),
        Floor::Blackboard => respond_blackboard(endpoint),
    }
}

/// An iceoryx2 node on a benchmark-private instance (its own file prefix).
fn node(instance: &str) -> anyhow::Result<Node<ipc::Service>> {
    set_log_level(LogLevel::Error);
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(format!("tlb_{instance}_").as_bytes())
        .map_err(|e| anyhow::anyhow!("bad instance name {instance:?}: {e:?}"))?;
    NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create an iceoryx2 node on {instance}: {e:?}"))
}

fn service_name(which: &str) -> anyhow::Result<ServiceName> {
    format!("loopbench/ladder/{which}")
        .as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("service name: {e:?}"))
}

type PubSubService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Payload, ()>;

fn pubsub_service(node: &Node<ipc::Service>, which: &str) -> anyhow::Result<PubSubService> {
    node.service_builder(&service_name(which)?)
        .publish_subscribe::<Payload>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(2)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("pub/sub service {which}: {e:?}"))
}

type BlackboardService =
    iceoryx2::service::port_factory::blackboard::PortFactory<ipc::Service, u64>;

/// Both blackboards (`ping`, `pong`), one entry (key 0) each; the initiator creates them.
fn blackboard_create(
    node: &Node<ipc::Service>,
) -> anyhow::Result<(BlackboardService, BlackboardService)> {
    let make = |which: &str| {
        node.service_builder(&service_name(which)?)
            .blackboard_creator::<u64>()
            .max_readers(1)
            .add::<Payload>(0, [0; PAYLOAD_WORDS])
            .create()
            .map_err(|e| anyhow::anyhow!("blackboard {which}: {e:?}"))
    };
    Ok((make("bb-ping")?, make("bb-pong")?))
}

fn blackboard_open(
    node: &Node<ipc::Service>,
) -> anyhow::Result<(BlackboardService, BlackboardService)> {
    let open = |which: &str| {
        node.service_builder(&service_name(which)?)
            .blackboard_opener::<u64>()
            .max_readers(1)
            .open()
            .map_err(|e| anyhow::anyhow!("blackboard {which}: {e:?}"))
    };
    Ok((open("bb-ping")?, open("bb-pong")?))
}

fn respond_pubsub(instance: &str) -> anyhow::Result<()> {
    let node = node(instance)?;
    let ping = pubsub_service(&node, "ping")?;
    let pong = pubsub_service(&node, "pong")?;
    let sub = ping
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber: {e:?}"))?;
    let publisher = pong
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))?;
    let _ = publisher.update_connections();
    let _ = sub.update_connections();
    let mut spins = 0u32;
    loop {
        match sub
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            Some(sample) => {
                let value = *sample.payload();
                drop(sample);
                if value[0] == STOP {
                    return Ok(());
                }
                publisher
                    .send_copy(value)
                    .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
            }
            None => {
                std::hint::spin_loop();
                // Now and then, connect to an initiator that came (back) since.
                spins = spins.wrapping_add(1);
                if spins % (1 << 20) == 0 {
                    let _ = publisher.update_connections();
                }
            }
        }
    }
}

fn respond_blackboard(instance: &str) -> anyhow::Result<()> {
    let node = node(instance)?;
    let (ping, pong) = blackboard_open(&node)?;
    let reader = ping
        .reader_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("reader: {e:?}"))?;
    let writer = pong
        .writer_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("writer: {e:?}"))?;
    let input = reader
        .entry::<Payload>(&0)
        .map_err(|e| anyhow::anyhow!("reader entry: {e:?}"))?;
    let output = writer
        .entry::<Payload>(&0)
        .map_err(|e| anyhow::anyhow!("writer entry: {e:?}"))?;
    let mut last = 0;
    loop {
        let value = *input.get();
        if value[0] == STOP {
            return Ok(());
        }
        if value[0] != last {
            last = value[0];
            output.update_with_copy(value);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Pins the initiator and asks for SCHED_FIFO; returns what was granted, for the header.
fn initiator_setup(core: usize, priority: i32) -> String {
    let outcome = torqueloop_rt::apply(&torqueloop_rt::RtRequest {
        core: Some(core),
        fifo_priority: (priority > 0).then_some(priority),
        ..Default::default()
    });
    let _ = torqueloop_rt::set_timer_slack_ns(1);
    outcome.to_string().replace('\n', "; ")
}

/// Spins on `poll` until it returns true; fails after [`answer_timeout_ns`].
#[inline(always)]
fn spin_for(mut poll: impl FnMut() -> anyhow::Result<bool>, what: &str) -> anyhow::Result<()> {
    let mut spins = 0u32;
    let mut since = 0;
    loop {
        if poll()? {
            return Ok(());
        }
        std::hint::spin_loop();
        spins = spins.wrapping_add(1);
        if spins % 4096 == 0 {
            let now = monotonic_ns();
            if since == 0 {
                since = now;
            } else if now - since > answer_timeout_ns() {
                bail!(
                    "{what}: no answer from the responder for {} s",
                    answer_timeout_ns() / 1_000_000_000
                );
            }
        }
    }
}

/// One side of a ping-pong, as the initiator drives it.
trait Ping {
    /// Sends ping `seq`.
    fn send(&mut self, seq: u64) -> anyhow::Result<()>;
    /// Whether pong `seq` has come back (consumes older answers).
    fn answered(&mut self, seq: u64) -> anyhow::Result<bool>;
}

struct ShmPing {
    page: super::Page,
}

impl Ping for ShmPing {
    fn send(&mut self, seq: u64) -> anyhow::Result<()> {
        self.page.slot(0).store(seq, Ordering::Release);
        Ok(())
    }

    fn answered(&mut self, seq: u64) -> anyhow::Result<bool> {
        Ok(self.page.slot(1).load(Ordering::Acquire) == seq)
    }
}

struct PubSubPing {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, Payload, ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, Payload, ()>,
    payload: Payload,
}

impl Ping for PubSubPing {
    fn send(&mut self, seq: u64) -> anyhow::Result<()> {
        self.payload[0] = seq;
        self.payload[1] = seq.wrapping_mul(3);
        self.publisher
            .send_copy(self.payload)
            .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        Ok(())
    }

    fn answered(&mut self, seq: u64) -> anyhow::Result<bool> {
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            let p = sample.payload();
            if p[0] == seq {
                if p[1] != seq.wrapping_mul(3) {
                    bail!("pub/sub pong {seq} came back with a corrupted payload");
                }
                return Ok(true);
            }
        }
        Ok(false)
    }
}

struct BlackboardPing {
    output: iceoryx2::port::writer::EntryHandleMut<ipc::Service, u64, Payload>,
    input: iceoryx2::port::reader::EntryHandle<ipc::Service, u64, Payload>,
    payload: Payload,
}

impl Ping for BlackboardPing {
    fn send(&mut self, seq: u64) -> anyhow::Result<()> {
        self.payload[0] = seq;
        self.payload[1] = seq.wrapping_mul(3);
        self.output.update_with_copy(self.payload);
        Ok(())
    }

    fn answered(&mut self, seq: u64) -> anyhow::Result<bool> {
        let p = *self.input.get();
        if p[0] == seq && p[1] != seq.wrapping_mul(3) {
            bail!("blackboard pong {seq} came back with a corrupted payload");
        }
        Ok(p[0] == seq)
    }
}

/// Warm-up pings back to back, then `pings` round trips, one per tick of `cadence`; stops the
/// responder at the end. The first ping is resent every 10 ms until the responder (which may
/// still be starting) answers, or fails if the responder stops first.
fn drive(
    ping: &mut dyn Ping,
    responder: &mut Responder,
    cadence: &Cadence,
    pings: u64,
) -> anyhow::Result<Histogram<u64>> {
    let give_up = monotonic_ns() + 5 * answer_timeout_ns();
    'first: loop {
        ping.send(1)?;
        let resend = monotonic_ns() + 10_000_000;
        // Sleep between polls: the responder may be starting on this core, below our priority.
        while monotonic_ns() < resend {
            if ping.answered(1)? {
                break 'first;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        if !responder.running() {
            bail!("the responder never answered: it stopped");
        }
        if monotonic_ns() > give_up {
            bail!(
                "the responder never answered ({} s)",
                5 * answer_timeout_ns() / 1_000_000_000
            );
        }
    }
    let mut seq = 1;
    while seq < WARMUP_PINGS {
        seq += 1;
        ping.send(seq)?;
        spin_for(|| ping.answered(seq), "warm-up")?;
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    let mut clock = PeriodicClock::new(
        cadence.period_ns(),
        monotonic_ns() + cadence.period_ns(),
        cadence.spin_margin_ns,
    );
    for _ in 0..pings {
        clock.wait_next();
        seq += 1;
        let t0 = monotonic_ns();
        ping.send(seq)?;
        spin_for(|| ping.answered(seq), "ping-pong")?;
        h.record((monotonic_ns() - t0).max(1))?;
    }
    ping.send(STOP)?;
    Ok(h)
}

/// The round trips of `pings` pings of `floor` at `cadence`, with the responder that `start`
/// starts on the endpoint it is given (a shared page path or an iceoryx2 instance).
pub fn run_floor(
    floor: Floor,
    cadence: &Cadence,
    pings: u64,
    tag: &str,
    start: impl FnOnce(&str) -> anyhow::Result<Responder>,
) -> anyhow::Result<Histogram<u64>> {
    let result = run_floor_once(floor, cadence, pings, tag, start);
    remove_floor_files(tag);
    result
}

/// Removes what a floor's private iceoryx2 instance left once both ends are gone (iceoryx2 0.10
/// keeps its management file, and a dead responder's node): nothing of a benchmark stays.
fn remove_floor_files(tag: &str) {
    let prefix = format!("tlb_{tag}_");
    let root = Path::new("/tmp/iceoryx2");
    for dir in [
        Path::new("/dev/shm"),
        &root.join("nodes"),
        &root.join("services"),
    ] {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let path = e.path();
                let _ = if path.is_dir() {
                    std::fs::remove_dir_all(&path)
                } else {
                    std::fs::remove_file(&path)
                };
            }
        }
    }
}

fn run_floor_once(
    floor: Floor,
    cadence: &Cadence,
    pings: u64,
    tag: &str,
    start: impl FnOnce(&str) -> anyhow::Result<Responder>,
) -> anyhow::Result<Histogram<u64>> {
    match floor {
        Floor::Shm => {
            let path = std::env::temp_dir().join(format!("loopbench-ladder-{tag}"));
            let page = super::Page::map(&path, true)?;
            let endpoint = path.display().to_string();
            let mut responder = start(&endpoint)?;
            let mut ping = ShmPing { page };
            let result = drive(&mut ping, &mut responder, cadence, pings);
            finish(result, responder, || {
                let _ = std::fs::remove_file(&path);
            })
        }
        Floor::PubSub => {
            let node = node(tag)?;
            let ping_service = pubsub_service(&node, "ping")?;
            let pong_service = pubsub_service(&node, "pong")?;
            let publisher = ping_service
                .publisher_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))?;
            let subscriber = pong_service
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("subscriber: {e:?}"))?;
            let mut responder = start(tag)?;
            // Connect before the loop, as the processes do, so no measured ping pays for it.
            let connected = spin_for(
                || {
                    let _ = publisher.update_connections();
                    Ok(ping_service.dynamic_config().number_of_subscribers() > 0
                        && pong_service.dynamic_config().number_of_publishers() > 0)
                },
                "connecting",
            );
            if let Err(e) = connected {
                responder.kill();
                return Err(e);
            }
            let _ = publisher.update_connections();
            let _ = subscriber.update_connections();
            let mut ping = PubSubPing {
                publisher,
                subscriber,
                payload: [7; PAYLOAD_WORDS],
            };
            let result = drive(&mut ping, &mut responder, cadence, pings);
            finish(result, responder, || {})
        }
        Floor::Blackboard => {
            let node = node(tag)?;
            let (ping_service, pong_service) = blackboard_create(&node)?;
            let writer = ping_service
                .writer_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("writer: {e:?}"))?;
            let reader = pong_service
                .reader_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("reader: {e:?}"))?;
            let output = writer
                .entry::<Payload>(&0)
                .map_err(|e| anyhow::anyhow!("writer entry: {e:?}"))?;
            let input = reader
                .entry::<Payload>(&0)
                .map_err(|e| anyhow::anyhow!("reader entry: {e:?}"))?;
            let mut responder = start(tag)?;
            let mut ping = BlackboardPing {
                output,
                input,
                payload: [7; PAYLOAD_WORDS],
            };
            let result = drive(&mut ping, &mut responder, cadence, pings);
            finish(result, responder, || {})
        }
    }
}

fn finish(
    result: anyhow::Result<Histogram<u64>>,
    responder: Responder,
    cleanup: impl FnOnce(),
) -> anyhow::Result<Histogram<u64>> {
    let out = match result {
        Ok(h) => responder.join().map(|()| h),
        Err(e) => {
            responder.kill();
            Err(e)
        }
    };
    cleanup();
    out
}

/// One row of the ladder table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Rate (Hz).
    pub rate_hz: f64,
    /// What was measured.
    pub label: String,
    /// Round-trip percentiles p50, p90, p99 and max (ns).
    pub ns: [u64; 4],
    /// Round trips measured.
    pub count: u64,
    /// Deadline misses per cycle (loop rows).
    pub miss_rate: Option<f64>,
}

impl Row {
    fn of_floor(rate_hz: f64, floor: Floor, h: &Histogram<u64>) -> Self {
        Self {
            rate_hz,
            label: floor.label().into(),
            ns: [
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.max(),
            ],
            count: h.len(),
            miss_rate: None,
        }
    }

    /// A loop row from `torqueloop run --json`.
    pub fn of_loop(rate_hz: f64, label: String, j: &Value) -> Self {
        let rtt = &j["latency_ns"]["round_trip"];
        let g = |k: &str| rtt[k].as_u64().unwrap_or(0);
        let cycles = j["cycles"].as_u64().unwrap_or(0);
        let misses = j["deadline_misses"].as_u64().unwrap_or(0);
        Self {
            rate_hz,
            label,
            ns: [g("p50"), g("p90"), g("p99"), g("max")],
            count: g("count"),
            miss_rate: (cycles > 0).then(|| misses as f64 / cycles as f64),
        }
    }

    /// The table line.
    pub fn line(&self) -> String {
        let us = |ns: u64| format!("{:>9.2}", ns as f64 / 1e3);
        format!(
            "  {:>6} Hz  {:<30} {} {} {} {} {:>9} {:>10}",
            self.rate_hz,
            self.label,
            us(self.ns[0]),
            us(self.ns[1]),
            us(self.ns[2]),
            us(self.ns[3]),
            self.count,
            self.miss_rate
                .map_or("-".into(), |r| format!("{:.3} %", r * 100.0))
        )
    }
}

/// Whether a loop that missed `loop_misses` of `loop_ticks` deadlines stays within a baseline
/// that missed `base_misses` of `base_ticks` wake-up deadlines: at most the baseline's count
/// scaled to the loop's ticks, plus three Poisson standard deviations of it, plus one.
pub fn within_baseline(
    loop_misses: u64,
    loop_ticks: u64,
    base_misses: u64,
    base_ticks: u64,
) -> bool {
    let expected = if base_ticks == 0 {
        0.0
    } else {
        base_misses as f64 * loop_ticks as f64 / base_ticks as f64
    };
    loop_misses as f64 <= expected + 3.0 * expected.sqrt() + 1.0
}

/// The highest rate of `rates` (ascending) up to which every rate passed.
pub fn highest_passing(results: &[(f64, bool)]) -> Option<f64> {
    let mut best = None;
    for &(rate, pass) in results {
        if !pass {
            break;
        }
        best = Some(rate);
    }
    best
}

/// `a / b` as "3.1x" (b = 0 gives "-").
fn ratio(a: u64, b: u64) -> String {
    if b == 0 {
        "-".into()
    } else {
        format!("{:.1}x", a as f64 / b as f64)
    }
}

fn torqueloop() -> anyhow::Result<PathBuf> {
    super::torqueloop()
}

/// The `--set` arguments every loop run of the ladder shares.
fn loop_sets(args: &LadderArgs, rate_hz: f64) -> Vec<String> {
    let mut sets = vec![
        format!("loop.period_s={}", 1.0 / rate_hz),
        "ipc.wait=spin".into(),
        format!("rt.plant_core={}", args.initiator_core),
        format!("rt.controller_core={}", args.responder_core),
        format!("rt.plant_priority={}", args.priority.max(0)),
        format!("plant.spin_margin_us={}", args.spin_margin_us),
    ];
    // Unused with spin, but validated: it must be shorter than the period.
    let period_us = 1e6 / rate_hz;
    if period_us <= 200.0 {
        sets.push(format!("ipc.hybrid_margin_us={}", (period_us / 2.0) as u64));
    }
    sets.into_iter()
        .flat_map(|s| ["--set".to_string(), s])
        .collect()
}

fn run_loop(args: &[String]) -> anyhow::Result<Value> {
    super::run_json(args)
}

/// `loopbench ladder`.
pub fn ladder(args: &LadderArgs) -> anyhow::Result<()> {
    if args.rates.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        bail!("--rates must be positive numbers (Hz), e.g. --rates 400,1000,4000");
    }
    if !args.seconds.is_finite() || args.seconds <= 0.0 {
        bail!("--seconds must be > 0");
    }
    let max_rates: Vec<f64> = if args.max_rates.iter().any(|r| r == "none") {
        Vec::new()
    } else {
        let mut v = args
            .max_rates
            .iter()
            .map(|r| r.parse::<f64>().ok().filter(|r| r.is_finite() && *r > 0.0))
            .collect::<Option<Vec<f64>>>()
            .context("--max-rates must be positive numbers (Hz) or `none`")?;
        v.sort_by(f64::total_cmp);
        v
    };
    let exe = torqueloop()?;
    let me = std::env::current_exe()?;
    let pid = std::process::id();
    // The initiator runs on a thread of its own, pinned and SCHED_FIFO; this thread stays as it
    // was, so the `torqueloop run` children inherit neither.
    let mask = current_affinity()?;
    let on_initiator = |f: &(dyn Fn() -> anyhow::Result<Histogram<u64>> + Sync)| {
        std::thread::scope(|s| {
            s.spawn(|| {
                initiator_setup(args.initiator_core, args.priority);
                f()
            })
            .join()
            .map_err(|_| anyhow::anyhow!("the initiator thread panicked"))?
        })
    };
    let rt = std::thread::scope(|s| {
        s.spawn(|| initiator_setup(args.initiator_core, args.priority))
            .join()
            .unwrap_or_default()
    });

    println!(
        "floor ladder at the loop's cadence, {} s per rung",
        args.seconds
    );
    println!(
        "  initiator / plant: core {}, {rt}, spin margin {} µs; responder / controller: core {}, spinning",
        args.initiator_core, args.spin_margin_us, args.responder_core
    );
    println!(
        "  floors:  {} ladder-pong <shm|pubsub|blackboard> ... --core {} (responder process); raw shm = one u64 counter each way, iceoryx2 = 112-byte payload",
        me.display(),
        args.responder_core
    );
    let example_rate = args.rates.first().copied().unwrap_or(400.0);
    println!(
        "  loop:    {} run --mode realtime --duration {} --json --quiet {} --set ipc.instance=ladder<pid>…   (here at {example_rate} Hz)",
        exe.display(),
        args.seconds,
        loop_sets(args, example_rate).join(" ")
    );
    println!();

    let mut rows: Vec<Row> = Vec::new();
    let mut ratio_lines = Vec::new();
    let mut n = 0;
    for &rate in &args.rates {
        let cadence = Cadence {
            rate_hz: rate,
            spin_margin_ns: args.spin_margin_us * 1000,
        };
        let pings = ((args.seconds * rate).round() as u64).max(1);
        let mut floor_p50 = [0u64; 3];
        for (i, floor) in Floor::ALL.into_iter().enumerate() {
            n += 1;
            let tag = format!("{pid}x{n}");
            let h = on_initiator(&|| {
                run_floor(floor, &cadence, pings, &tag, |endpoint| {
                    spawn_process(floor, endpoint, args.responder_core, mask)
                })
            })
            .with_context(|| format!("{} at {rate} Hz", floor.label()))?;
            let row = Row::of_floor(rate, floor, &h);
            floor_p50[i] = row.ns[0];
            eprintln!("{}", row.line());
            rows.push(row);
        }
        {
            n += 1;
            let mut a: Vec<String> = [
                "run",
                "--mode",
                "realtime",
                "--duration",
                &args.seconds.to_string(),
                "--json",
                "--quiet",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            a.extend(loop_sets(args, rate));
            a.extend(["--set".into(), format!("ipc.instance=ladder{pid}x{n}")]);
            let label = "loop, spin".to_string();
            let j = run_loop(&a).with_context(|| format!("{label} at {rate} Hz"))?;
            let row = Row::of_loop(rate, label, &j);
            eprintln!("{}", row.line());
            ratio_lines.push(format!(
                "  {:>6} Hz  {:<30} p50 {:>6} of raw shm   {:>6} of bare blackboard   {:>6} of bare pub/sub",
                rate,
                row.label,
                ratio(row.ns[0], floor_p50[0]),
                ratio(row.ns[0], floor_p50[2]),
                ratio(row.ns[0], floor_p50[1]),
            ));
            rows.push(row);
        }
    }

    println!("round trip (µs)                                       p50       p90       p99       max     count  miss rate");
    for r in &rows {
        println!("{}", r.line());
    }
    println!();
    println!("loop / floor (targets at 400 Hz, spin: ≤ 4x raw shm, ≤ 1.5x bare blackboard)");
    for l in &ratio_lines {
        println!("{l}");
    }

    if max_rates.is_empty() {
        return Ok(());
    }
    let secs = args.max_seconds.unwrap_or(args.seconds);
    println!();
    println!(
        "highest rate whose loop deadline-miss rate stays within the OS baseline's ({secs} s of baseline, then {secs} s of loop, per rate)"
    );
    println!(
        "  {} run --baseline --json --quiet --duration {secs} --set plant.baseline_s={secs} {} --set ipc.instance=ladderbl<pid>…",
        exe.display(),
        loop_sets(args, max_rates[0]).join(" ")
    );
    println!(
        "  pass: loop misses ≤ b + 3√b + 1, b = the baseline's misses scaled to the loop's ticks"
    );
    println!("     rate   baseline misses / ticks      loop misses / ticks   verdict");
    let mut results = Vec::new();
    for &rate in &max_rates {
        n += 1;
        let mut a: Vec<String> = [
            "run",
            "--baseline",
            "--json",
            "--quiet",
            "--duration",
            &secs.to_string(),
            "--set",
            &format!("plant.baseline_s={secs}"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(loop_sets(args, rate));
        a.extend(["--set".into(), format!("ipc.instance=ladderbl{pid}x{n}")]);
        let j = match run_loop(&a) {
            Ok(j) => j,
            Err(e) => {
                println!("  {rate:>7} Hz   run failed: {e:#}");
                results.push((rate, false));
                continue;
            }
        };
        let side = |k: &str| {
            (
                j[k]["deadline_misses"].as_u64().unwrap_or(0),
                j[k]["ticks"].as_u64().unwrap_or(0),
            )
        };
        let (bm, bt) = side("baseline");
        let (lm, lt) = side("loop_timing");
        let pass = lt > 0 && within_baseline(lm, lt, bm, bt);
        println!(
            "  {rate:>7} Hz   {bm:>8} / {bt:<10} ({:.3} %)   {lm:>8} / {lt:<10} ({:.3} %)   {}",
            100.0 * bm as f64 / bt.max(1) as f64,
            100.0 * lm as f64 / lt.max(1) as f64,
            if pass { "within" } else { "above" }
        );
        results.push((rate, pass));
    }
    match highest_passing(&results) {
        Some(r) => println!("  highest rate within the OS baseline: {r} Hz"),
        None => println!(
            "  highest rate within the OS baseline: none (the loop misses more than the baseline already at {} Hz)",
            max_rates[0]
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thread_responder(floor: Floor) -> impl FnOnce(&str) -> anyhow::Result<Responder> {
        move |endpoint: &str| {
            let endpoint = endpoint.to_string();
            Ok(Responder::Thread(std::thread::spawn(move || {
                respond(floor, &endpoint)
            })))
        }
    }

    fn check_floor(floor: Floor) {
        // Spinning threads on a loaded 2-core host can be starved for seconds.
        ANSWER_TIMEOUT_NS.store(60_000_000_000, Ordering::Relaxed);
        let cadence = Cadence {
            rate_hz: 4000.0,
            spin_margin_ns: 0,
        };
        let tag = format!("t{}{}", std::process::id(), floor.key());
        let h = run_floor(floor, &cadence, 200, &tag, thread_responder(floor)).unwrap();
        assert_eq!(h.len(), 200, "one round trip per tick");
        assert!(h.min() >= 1 && h.max() < 2_000_000_000);
    }

    #[test]
    fn shm_floor_answers_every_ping() {
        check_floor(Floor::Shm);
    }

    #[test]
    fn pubsub_floor_answers_every_ping() {
        check_floor(Floor::PubSub);
    }

    #[test]
    fn blackboard_floor_answers_every_ping() {
        check_floor(Floor::Blackboard);
    }

    #[test]
    fn a_dead_responder_is_an_error_not_a_hang() {
        let cadence = Cadence {
            rate_hz: 1000.0,
            spin_margin_ns: 0,
        };
        let tag = format!("dead{}", std::process::id());
        // A responder that opens nothing and returns at once.
        let err = run_floor(Floor::Blackboard, &cadence, 10, &tag, |_| {
            Ok(Responder::Thread(std::thread::spawn(|| Ok(()))))
        })
        .unwrap_err();
        assert!(err.to_string().contains("never answered"), "{err:#}");
    }

    #[test]
    fn baseline_rule() {
        // No baseline misses: one loop miss is allowed, two are not.
        assert!(within_baseline(1, 4000, 0, 4000));
        assert!(!within_baseline(2, 4000, 0, 4000));
        // Scaled to the loop's ticks: 10 misses in 1000 ticks allow 20 + 3√20 + 1 ≈ 34 in 2000.
        assert!(within_baseline(34, 2000, 10, 1000));
        assert!(!within_baseline(35, 2000, 10, 1000));
        // An empty baseline allows one miss.
        assert!(within_baseline(1, 100, 0, 0));
        assert!(!within_baseline(2, 100, 0, 0));
    }

    #[test]
    fn highest_passing_stops_at_the_first_failure() {
        assert_eq!(
            highest_passing(&[
                (400.0, true),
                (1000.0, true),
                (2000.0, false),
                (4000.0, true)
            ]),
            Some(1000.0)
        );
        assert_eq!(highest_passing(&[(400.0, false), (1000.0, true)]), None);
        assert_eq!(highest_passing(&[]), None);
    }

    #[test]
    fn loop_row_reads_the_run_report() {
        let j = serde_json::json!({
            "cycles": 1000,
            "deadline_misses": 5,
            "latency_ns": {"round_trip": {"p50": 3333, "p90": 8039, "p99": 40415, "max": 437759, "count": 994}}
        });
        let r = Row::of_loop(1000.0, "loop, spin".into(), &j);
        assert_eq!(r.ns, [3333, 8039, 40415, 437759]);
        assert_eq!(r.count, 994);
        assert_eq!(r.miss_rate, Some(0.005));
        assert!(r.line().contains("3.33") && r.line().contains("0.500 %"));
        assert_eq!(ratio(4000, 1000), "4.0x");
        assert_eq!(ratio(1, 0), "-");
    }

    #[test]
    fn loop_sets_name_period_wait_and_cores() {
        let args = LadderArgs {
            rates: vec![400.0],
            seconds: 1.0,
            max_rates: vec!["none".into()],
            max_seconds: None,
            initiator_core: 0,
            responder_core: 1,
            priority: 80,
            spin_margin_us: 0,
        };
        let s = loop_sets(&args, 400.0).join(" ");
        assert!(s.contains("--set loop.period_s=0.0025"), "{s}");
        assert!(s.contains("--set ipc.wait=spin"));
        assert!(s.contains("--set rt.plant_core=0") && s.contains("--set rt.controller_core=1"));
        assert!(!s.contains("transport"), "{s}");
    }
}
