//! The plant process: the rig's DSP board and the arm it drives, and the loop's clock master.
//!
//! A thin shell around [`torqueloop_cycle::PlantCycle`]: every period it samples the encoders,
//! publishes `SensorSample{seq: k}` on the sensor board, collects
//! `TorqueCommand{seq: k}` from the active source until the deadline ([`collect`]), writes the
//! DAC, integrates the arm over the period, and hands the `CycleRecord` to its recorder thread,
//! which publishes it and streams the files ([`recorder`]). A command that is late, answers
//! another seq, comes from another source or holds NaN/∞ is never applied: the board holds the
//! last valid torque for `board.hold_periods`, then applies zero torque and flags it.
//!
//! `realtime` paces itself on CLOCK_MONOTONIC; `lockstep` waits for each command and simulates
//! time, which makes a run reproduce `torqueloop sim` bit for bit. Which of the two is a value,
//! a [`torqueloop_rt::CycleClock`]: when cycle k starts and until when its command may come.
#![deny(missing_docs)]

pub mod cli;
pub mod handover;
pub mod recorder;
pub mod recording;
pub mod startup;
pub mod trust;

pub use torqueloop_cycle::{collect, sources};

use anyhow::{bail, Context};
use iceoryx2::prelude::PortFactory as _;
use sources::{HandoverEvent, HandoverPlan};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, SyncSender};
use torqueloop_config::{Config, RunMode, WaitStrategy};
use torqueloop_cycle::driver::{
    LoopCounts, PlantDriver, PlantEnd, PlantLinks, PlantOutcome, PlantPorts,
};
use torqueloop_cycle::Rig;
use torqueloop_proto::{ipc, nodes};
use torqueloop_rt::helpers::Helpers;
use torqueloop_rt::{monotonic_ns, CycleClock, PeriodicClock, Shutdown};
use torqueloop_transport::{
    CommandReader, CommandRx as _, SensorOptions, SensorTx as _, SensorWriter, TransportError,
};

/// What the plant reports (`plant.json`, rewritten every second while it runs).
pub type PlantSummary = torqueloop_report::artifacts::PlantFile;

pub use torqueloop_cycle::{judge, Decision, TorqueHold};

/// Why the plant could not take the sensor's one writer slot, naming who holds it.
fn sensor_slot_taken(instance: &str, e: TransportError) -> anyhow::Error {
    let holders: Vec<String> = match &e {
        TransportError::WriterTaken { holders, .. } => {
            holders.split(", ").map(str::to_owned).collect()
        }
        _ => Vec::new(),
    };
    if holders.is_empty() {
        return e.into();
    }
    if holders
        .iter()
        .all(|h| h.starts_with(&format!("{} (", nodes::PLANT)))
    {
        anyhow::anyhow!(
            "another torqueloop-plant is already running on instance `{instance}` ({}; {e}): only one plant may drive an arm; stop it, or give this one another ipc.instance",
            holders.join(", ")
        )
    } else {
        anyhow::anyhow!(
            "the sensor board's writer slot of instance `{instance}` is held by {}, not a torqueloop-plant ({e}): stop that process, or give this plant another ipc.instance",
            holders.join(", ")
        )
    }
}

fn lockstep_mode(cfg: &Config) -> bool {
    cfg.plant.mode == RunMode::Lockstep
}

/// The OS baseline: the plant's own periodic wake-up (same clock, period, spin margin, core,
/// policy and priority, already applied to this thread) doing nothing else, for
/// `plant.baseline_s`. The ticks go to `baseline.csv`; the report compares them with the loop's.
fn run_baseline(cfg: &Config, shutdown: &Shutdown, out: Option<&Path>) -> anyhow::Result<()> {
    let period_ns = cfg.timing().period_ns;
    let ticks = (cfg.plant.baseline_s / cfg.r#loop.period_s).round() as usize;
    let mut recorded: Vec<(u64, u64)> = Vec::with_capacity(ticks);
    torqueloop_rt::say!(
        "plant: OS baseline: {ticks} empty wake-ups at {} µs period before the loop",
        period_ns / 1000
    );
    let mut clock = PeriodicClock::new(
        period_ns,
        monotonic_ns() + period_ns,
        cfg.plant.spin_margin_us * 1000,
    );
    while recorded.len() < ticks && !shutdown.requested() {
        let tick = clock.wait_next();
        recorded.push((tick.ideal_ns, tick.actual_ns));
    }
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("baseline.csv"))?);
        torqueloop_report::write_baseline_csv(&recorded, &mut w)?;
        std::io::Write::flush(&mut w)?;
    }
    Ok(())
}

/// The plant's exit status when its run ended without control of the arm (at safe torque,
/// 0.1 s or more without a valid command): the launcher, which judges that itself from
/// plant.json, takes it as a run that finished.
pub const LOST_CONTROL_EXIT: u8 = 3;

/// Runs the plant until the configured number of cycles or a shutdown request; writes
/// `plant.json` and `trajectory.csv` into `out` if given, and the MCAP recording to `record`
/// (default: `run.mcap` in `out`, see [`recording::path_of`]).
///
/// A `binding` that is [`trust::Binding::enabled`] makes the plant apply only the boards whose
/// writer is a process it is bound to (the run key's keyed boards, expected pids, the
/// launcher's children, standbys admitted by an authorised handover); see [`trust`].
pub fn run(
    cfg: &Config,
    shutdown: &Shutdown,
    wait_for_supervisor: bool,
    out: Option<&Path>,
    record: Option<&Path>,
    binding: &trust::Binding,
) -> anyhow::Result<PlantSummary> {
    let instance = cfg.ipc.instance.as_str();
    // The arm, resolved once (a URDF read and its bounds computed) before any port opens.
    let rig = Rig::of(cfg)?;
    let HardPorts {
        mut sensor_tx,
        mut command_rx,
        node,
    } = open_ports(cfg, binding)?;
    // Whose boards are applied: a helper verifies each board's writer; the loop reads one
    // atomic per board.
    let admitted: trust::Admissions = Default::default();
    let foreign: std::sync::Arc<std::sync::Mutex<trust::ForeignLog>> = Default::default();
    let trust_table = binding
        .enabled()
        .then(|| std::sync::Arc::new(trust::TrustTable::new(binding, instance, &cfg.ipc.sources)));
    // The helpers (docs/architecture.md, "Helpers"): spawned before this thread takes its core
    // and SCHED_FIFO, off the loop's cores, stopped and joined on every way out of this
    // function — the trust watch, the handover worker and the recorder.
    let mut helpers = Helpers::new("plant", &cfg.loop_cores());
    if let Some(table) = &trust_table {
        trust::spawn_watch(
            &mut helpers,
            instance,
            binding.clone(),
            table.clone(),
            admitted.clone(),
            foreign.clone(),
        )?;
    }
    // The cycle records go out from the recorder thread (its own node and publisher); the
    // hard thread only looks at who subscribes, before the loop.
    let cycle = ipc::cycle(&node, instance)?;
    let (plans_to_loop, plans) = std::sync::mpsc::sync_channel(1);
    let (events_to_worker, events) = std::sync::mpsc::sync_channel::<HandoverEvent>(16);
    let current_seq = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    helpers.spawn_started("handover", {
        let w = handover::Worker {
            instance: instance.to_owned(),
            period_s: cfg.r#loop.period_s,
            dof: rig.dof() as u32,
            to_loop: plans_to_loop,
            from_loop: events,
            seq: current_seq.clone(),
            stop: helpers.stop_flag().shared(),
            authority: binding.enabled().then(|| handover::Authority {
                owner_token: binding.key.as_ref().map(|k| k.owner_token()),
                admitted: admitted.clone(),
            }),
        };
        move |_, started| w.run(started)
    })?;
    // The recorder streams rows to disk from its own helper thread.
    let foreign_log = binding.enabled().then(|| foreign.clone());
    let recorder = spawn_recorder(cfg, &rig, out, record, foreign_log, &mut helpers)?;
    let counters = std::sync::Arc::clone(recorder.rows.counters_arc());
    let outcome = torqueloop_rt::enter_loop("plant", &cfg.plant_thread().into());
    torqueloop_report::artifacts::write_rt_grants(out, "plant", &outcome);

    if cfg.plant.baseline && !lockstep_mode(cfg) {
        run_baseline(cfg, shutdown, out)?;
    }

    // Wait for a controller (and the supervisor, when the launcher asks), so that no cycle is
    // published into the void.
    let peers = |table: Option<&trust::TrustTable>| {
        let counted = startup::Peers {
            controllers: command_rx.writers(),
            sample_readers: sensor_tx.readers(),
            record_subscribers: cycle.dynamic_config().number_of_subscribers(),
        };
        table.map_or(counted, |t| trust::peers(t, cfg.ipc.active_source, counted))
    };
    startup::wait_for_peers(
        cfg,
        shutdown,
        wait_for_supervisor,
        peers,
        trust_table.as_deref(),
        &foreign,
    )?;
    let _ = recorder.start.send(true);
    match recorder.fan_out.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!(e),
        Err(_) => bail!("the recorder thread stopped before it could publish cycle records"),
    }
    let RecorderThread {
        rows: recorded,
        thread: recorder_thread,
        ..
    } = recorder;

    // The loop itself is the driver's (torqueloop_cycle::driver::plant): this shell hands it
    // the ports, the clock, whom to trust and its links to the helpers.
    let mut clock = plant_clock(cfg);
    let mut driver = PlantDriver::new(cfg, &rig);
    let mut links = Links {
        shutdown,
        current_seq: &current_seq,
        plans,
        events: events_to_worker,
        recorded,
        counters: &counters,
        spins: 0,
        allocations_mark: None,
    };
    let ports = PlantPorts {
        sensor: &mut sensor_tx,
        commands: &mut command_rx,
        clock: &mut clock,
        trust: &trust_table.as_deref(),
    };
    let end = driver.run(ports, &mut links);
    // What the last cycle counted (a cycle cut short by a stop or a stall has no record).
    counters.store(&driver.counts());
    let Links {
        recorded,
        allocations_mark,
        ..
    } = links;
    let loop_allocations =
        allocations_mark.map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed);
    // The drives end at zero torque whatever happened.
    let final_tau = driver.stop_torque();
    counters
        .interrupted
        .store(end == PlantEnd::Interrupted, Relaxed);
    drop(recorded);
    // The recorder ends once it has written what the loop handed it (its channel closed).
    let recorder = recorder_thread
        .join()
        .ok_or_else(|| anyhow::anyhow!("the recorder thread panicked"))??;
    helpers.stop_all();
    if let PlantEnd::NoCommand { seq } = end {
        // Rows and plant.json (`complete: false`) are on disk; the report says it was cut short.
        recorder.abandon()?;
        bail!(
            "lockstep: no valid command for seq {seq} within {} s (ipc.lockstep_timeout_s); is the controller on instance `{instance}` still running?",
            cfg.ipc.lockstep_timeout_s
        );
    }
    let summary = recorder.finish(
        &final_tau[..rig.dof()],
        torqueloop_report::artifacts::Allocations {
            requests: loop_allocations.requests,
        },
    )?;
    torqueloop_rt::say!(
        "plant: stopped after {} cycles ({} deadline misses, {} rejected commands); drives at zero torque",
        summary.metrics.cycles, summary.deadline_misses, summary.rejected_commands
    );
    Ok(summary)
}

/// The plant's clock for `plant.mode`: lockstep (cycle k at k · Ts, its command may take
/// `ipc.lockstep_timeout_s`) or realtime from the next period on (its command due by
/// `plant.deadline_fraction` of it).
fn plant_clock(cfg: &Config) -> CycleClock {
    let timing = cfg.timing();
    if lockstep_mode(cfg) {
        CycleClock::Lockstep {
            period_ns: timing.period_ns,
            timeout_ns: timing.lockstep_timeout_ns,
        }
    } else {
        CycleClock::Realtime {
            clock: PeriodicClock::new(
                timing.period_ns,
                monotonic_ns() + timing.period_ns,
                cfg.plant.spin_margin_us * 1000,
            ),
            deadline_ns: timing.deadline_ns,
        }
    }
}

/// The hard thread's ports, opened before it takes its core. Fields drop in order: the ports
/// before their node.
struct HardPorts {
    sensor_tx: SensorWriter,
    command_rx: CommandReader,
    node: iceoryx2::node::Node<torqueloop_transport::Service>,
}

/// Opens the plant's node and its two hops: the sample out on the sensor board (its one
/// writer slot), the commands in from the configured sources' boards (a bound plant: their
/// keyed boards, one per controller start, all opened now).
fn open_ports(cfg: &Config, binding: &trust::Binding) -> anyhow::Result<HardPorts> {
    let instance = cfg.ipc.instance.as_str();
    let node = ipc::node(instance, nodes::PLANT).map_err(anyhow::Error::msg)?;
    let event = cfg.ipc.wait == WaitStrategy::Event;
    let sensor_tx = SensorWriter::open(&node, instance, SensorOptions { event })
        .map_err(|e| sensor_slot_taken(instance, e))?;
    let mut command_rx = CommandReader::new(instance)?;
    for &source in &cfg.ipc.sources {
        if binding.key.is_some() {
            command_rx.watch_keyed(source, &binding.boards(instance, source))?;
        } else {
            command_rx.watch(source)?;
        }
    }
    Ok(HardPorts {
        sensor_tx,
        command_rx,
        node,
    })
}

/// The recorder helper, spawned but not yet streaming: the hard thread's end of its ring, the
/// word that starts it (`false`, or a dropped sender, means it never will), and its answer
/// once its cycle-record publisher is up.
struct RecorderThread {
    rows: recorder::RecordSender,
    thread:
        torqueloop_rt::helpers::Outcome<Result<recorder::Recorder, torqueloop_report::ReportError>>,
    start: SyncSender<bool>,
    fan_out: Receiver<Result<(), String>>,
}

/// Creates the run's directories and files and spawns the recorder on `helpers`.
fn spawn_recorder(
    cfg: &Config,
    rig: &Rig,
    out: Option<&Path>,
    record: Option<&Path>,
    foreign: Option<std::sync::Arc<std::sync::Mutex<trust::ForeignLog>>>,
    helpers: &mut Helpers,
) -> anyhow::Result<RecorderThread> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let record = recording::path_of(cfg, out, record);
    if let Some(dir) = record.as_deref().and_then(Path::parent) {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
    }
    let (rows, mut recorder) =
        recorder::channel_recording(cfg, rig, out, record.as_deref(), lockstep_mode(cfg))?;
    if let Some(foreign) = foreign {
        recorder.bind(foreign);
    }
    let (start, go) = std::sync::mpsc::sync_channel::<bool>(1);
    let (fan_out_ready, fan_out) = std::sync::mpsc::sync_channel(1);
    let thread = helpers.spawn("recorder", {
        let instance = cfg.ipc.instance.clone();
        move |_| {
            let mut recorder = recorder;
            if go.recv() != Ok(true) {
                return Ok(recorder);
            }
            recorder.restart_clock();
            recorder.run_publishing(Some((instance, fan_out_ready)))
        }
    })?;
    Ok(RecorderThread {
        rows,
        thread,
        start,
        fan_out,
    })
}

/// The plant's loop wired to its process: the stop flag, the handover worker, the recorder's
/// ring and the counters plant.json reads. Every call is a few atomics or a ring slot.
struct Links<'a> {
    shutdown: &'a Shutdown,
    current_seq: &'a AtomicU64,
    plans: Receiver<HandoverPlan>,
    events: SyncSender<HandoverEvent>,
    recorded: recorder::RecordSender,
    counters: &'a recorder::HardCounters,
    spins: u32,
    /// Counted from the end of cycle 0: the first send may set up connections lazily.
    allocations_mark: Option<torqueloop_rt::AllocationCounts>,
}

impl PlantLinks for Links<'_> {
    fn stop_requested(&self) -> bool {
        self.shutdown.requested()
    }
    fn serving(&mut self, seq: u64) {
        self.current_seq.store(seq, Relaxed);
    }
    fn handover_plan(&mut self) -> Option<HandoverPlan> {
        self.plans.try_recv().ok()
    }
    fn handover_event(&mut self, event: HandoverEvent) {
        // A full queue loses the notice, never the cycle.
        let _ = self.events.try_send(event);
    }
    fn waiting(&mut self) {
        torqueloop_rt::relax(&mut self.spins);
    }
    fn counted(&mut self, counts: &LoopCounts) {
        self.counters.store(counts);
    }
    fn record(&mut self, outcome: &PlantOutcome, counts: &LoopCounts) {
        self.counters.store(counts);
        self.recorded.send(*outcome);
        self.allocations_mark
            .get_or_insert_with(torqueloop_rt::AllocationCounts::now);
    }
}
