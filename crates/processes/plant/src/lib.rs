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
pub mod collect;
pub mod handover;
pub mod recorder;
pub mod recording;
pub mod sources;
pub mod startup;
pub mod trust;

use anyhow::{bail, Context};
use collect::Collection;
use iceoryx2::prelude::PortFactory as _;
use sources::{HandoverEvent, Sources};
use std::path::Path;
use torqueloop_config::{Config, RunMode, WaitStrategy};
use torqueloop_cycle::{PlantCycle, PlantStep, Stamps, Verdict};
use torqueloop_proto::{cycle_flags, ipc, nodes, NoticeKind};
use torqueloop_rt::helpers::Helpers;
use torqueloop_rt::{monotonic_ns, CycleClock, PeriodicClock, RtRequest, Shutdown};
use torqueloop_transport::{
    CommandReader, CommandRx as _, SensorOptions, SensorTx as _, SensorWriter, TransportError,
};

/// Lockstep: how long the plant waits for command k before sending sample k again.
const LOCKSTEP_RESEND_NS: u64 = 50_000_000;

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

fn rt_request(cfg: &Config) -> RtRequest {
    RtRequest {
        core: usize::try_from(cfg.rt.plant_core).ok(),
        fifo_priority: (cfg.rt.plant_priority > 0).then_some(cfg.rt.plant_priority),
        lock_memory: cfg.rt.lock_memory,
        prefault_stack_bytes: (cfg.rt.prefault_stack_kib * 1024) as usize,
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
    let node = ipc::node(instance, nodes::PLANT).map_err(anyhow::Error::msg)?;
    // The hard path's two hops: the sample out on the sensor board, the commands in from one
    // board per source.
    let event = cfg.ipc.wait == WaitStrategy::Event;
    let mut sensor_tx = SensorWriter::open(&node, instance, SensorOptions { event })
        .map_err(|e| sensor_slot_taken(instance, e))?;
    let mut command_rx = CommandReader::new(instance)?;
    // The plant reads the configured sources' boards (a bound plant: their keyed boards, one
    // per controller start, all opened now).
    for &source in &cfg.ipc.sources {
        if binding.key.is_some() {
            command_rx.watch_keyed(source, &binding.boards(instance, source))?;
        } else {
            command_rx.watch(source)?;
        }
    }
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
    let lockstep = lockstep_mode(cfg);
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
    let (mut recorded, mut recorder) =
        recorder::channel_recording(cfg, out, record.as_deref(), lockstep)?;
    if binding.enabled() {
        recorder.bind(foreign.clone());
    }
    let counters = std::sync::Arc::clone(recorded.counters_arc());
    // It starts streaming (and creates its cycle-record publisher) once the loop is about to
    // start; `false`, or a dropped sender, means it never will.
    let (start_recorder, recorder_go) = std::sync::mpsc::sync_channel::<bool>(1);
    let (fan_out_ready, fan_out) = std::sync::mpsc::sync_channel(1);
    let recorder_thread = helpers.spawn("recorder", {
        let instance = instance.to_owned();
        move |_| {
            let mut recorder = recorder;
            if recorder_go.recv() != Ok(true) {
                return Ok(recorder);
            }
            recorder.restart_clock();
            recorder.run_publishing(Some((instance, fan_out_ready)))
        }
    })?;
    let outcome = torqueloop_rt::apply(&rt_request(cfg));
    torqueloop_rt::say!("plant: {outcome}");
    torqueloop_report::artifacts::write_rt_grants(out, "plant", &outcome);
    // The default 50 µs timer slack would be added to every sleep of the loop.
    if let Err(e) = torqueloop_rt::set_timer_slack_ns(1) {
        torqueloop_rt::say!("plant: timer slack 1 ns: refused: {e}");
    }

    if cfg.plant.baseline && !lockstep_mode(cfg) {
        run_baseline(cfg, shutdown, out)?;
    }

    // Wait for a controller (and the supervisor, when the launcher asks), so that no cycle is
    // published into the void.
    let startup_deadline = monotonic_ns() + cfg.timing().startup_timeout_ns;
    loop {
        let mut peers = startup::Peers {
            controllers: command_rx.writers(),
            sample_readers: sensor_tx.readers(),
            record_subscribers: cycle.dynamic_config().number_of_subscribers(),
        };
        if let Some(table) = &trust_table {
            peers = trust::peers(table, cfg.ipc.active_source, peers);
        }
        let Some(missing) = peers.missing(wait_for_supervisor) else {
            break;
        };
        if shutdown.requested() {
            bail!("stopped before the loop started ({missing})");
        }
        if monotonic_ns() > startup_deadline {
            let foreign = foreign.lock().unwrap_or_else(|e| e.into_inner());
            let named: Vec<String> = foreign
                .listed
                .iter()
                .map(|w| format!("{} by {} (pid {})", w.board, w.name, w.pid))
                .collect();
            if trust_table.is_some() && !named.is_empty() {
                bail!(
                    "no controller this plant is bound to connected to instance `{instance}` within {} s (ipc.startup_timeout_s); never applied, written by processes it is not bound to: {}",
                    cfg.ipc.startup_timeout_s,
                    named.join("; ")
                );
            }
            bail!(
                "no controller connected to instance `{instance}` within {} s (ipc.startup_timeout_s; {missing}); start torqueloop-controller with the same config{}",
                cfg.ipc.startup_timeout_s,
                if trust_table.is_some() { " and the plant's run key (--key-file) or an expected pid" } else { "" }
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let _ = start_recorder.send(true);
    match fan_out.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!(e),
        Err(_) => bail!("the recorder thread stopped before it could publish cycle records"),
    }

    let timing = cfg.timing();
    let (period_ns, deadline_ns) = (timing.period_ns, timing.deadline_ns);
    let cycles = cfg.cycles();
    let mut sources = Sources::new(cfg.ipc.active_source, sources::HandoverRules::of(cfg));

    let mut cycle = PlantCycle::new(cfg);
    let mut clock = if lockstep {
        CycleClock::Lockstep {
            period_ns,
            timeout_ns: timing.lockstep_timeout_ns,
        }
    } else {
        CycleClock::Realtime {
            clock: PeriodicClock::new(
                period_ns,
                monotonic_ns() + period_ns,
                cfg.plant.spin_margin_us * 1000,
            ),
            deadline_ns,
        }
    };
    let mut interrupted = false;
    let mut spins = 0u32;
    let mut publish_failures = 0u64;
    let mut overruns = 0u64;
    let mut failure: Option<anyhow::Error> = None;
    // Counted from the end of cycle 0: the first send may set up connections lazily.
    let mut allocations_mark = None;

    for seq in 0..cycles {
        if shutdown.requested() {
            interrupted = true;
            break;
        }
        let started = clock.start(seq);
        let (ideal_ns, actual_ns) = (started.ideal_ns, started.actual_ns);
        if started.overruns > 0 {
            overruns += started.overruns;
            counters
                .overruns
                .store(overruns, std::sync::atomic::Ordering::Relaxed);
        }
        // Cycle step 1: the encoders, the sample.
        let mut sample = cycle.measure(seq, ideal_ns, sources.active());
        let publish_ns = monotonic_ns();
        sample.publish_ns = publish_ns;
        // Publishes (the loan prepared in the spin margin) and, with `event`, notifies.
        publish_failures += u64::from(!sensor_tx.publish(&sample));

        let mut last_sent_ns = publish_ns;
        let wait_until = clock.command_deadline(&started, publish_ns);
        current_seq.store(seq, std::sync::atomic::Ordering::Relaxed);
        let mut refused_plan = None;
        if let Ok(plan) = plans.try_recv() {
            if let Err(why) = sources.offer(plan) {
                let refusal = HandoverEvent {
                    id: plan.id,
                    kind: NoticeKind::Handover,
                    from_source: sources.active(),
                    to_source: plan.to_source,
                    requested_seq: plan.requested_seq,
                    effective_seq: None,
                    latency_cycles: None,
                    bump: None,
                    refused: Some(why.into()),
                };
                refused_plan = Some(refusal);
                let _ = events_to_worker.try_send(refusal);
            }
        }
        let mut collected = Collection::new(seq, sources.wanted(seq));
        loop {
            let boards = |source| {
                trust_table
                    .as_ref()
                    .map_or(u64::MAX, |t| t.readable(source))
            };
            command_rx.drain_where(boards, |cmd, port| {
                let verdict = collect::port_verdict(cmd, port, trust_table.as_deref());
                collected.take(cmd, verdict, &mut sources, monotonic_ns());
            });
            if collected.complete() {
                break;
            }
            let now = monotonic_ns();
            let until = collected.until(wait_until, lockstep, &sources);
            if now > until || shutdown.requested() {
                break;
            }
            // Lockstep has no next tick to bring a new sample: if the active controller was not
            // yet subscribed when sample k went out (another publisher on the command service
            // satisfied the start-up check), send sample k again. The controller answers each
            // seq once.
            if lockstep && now - last_sent_ns > LOCKSTEP_RESEND_NS {
                last_sent_ns = now;
                publish_failures += u64::from(!sensor_tx.publish(&sample));
                counters
                    .sample_resends
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            torqueloop_rt::relax(&mut spins);
        }
        if shutdown.requested() && !collected.complete() {
            // The stop cut this cycle's wait short: it is not a cycle of the run (nothing was
            // decided, the drives go to zero torque below).
            interrupted = true;
            break;
        }
        let (valid, event) = sources.decide(
            seq,
            collected.primary.map(|p| p.0),
            collected.secondary.map(|s| s.0),
        );
        let arrival_ns = collected.arrival_ns(valid.as_ref());
        let commands = [
            collected.primary.map(|p| p.0),
            collected.secondary.map(|s| s.0),
        ];
        let applied_source = valid.map(|v| v.source_id);
        let Collection {
            rejected,
            rejected_count,
            standby,
            impostors,
            unbound,
            refused_by,
            ..
        } = collected;
        let mut source_change = 0;
        if let Some(e) = event {
            if e.refused.is_none() {
                source_change = if e.kind == NoticeKind::Fallback {
                    cycle_flags::FALLBACK
                } else {
                    cycle_flags::HANDOVER
                };
            }
            let _ = events_to_worker.try_send(e);
        }
        if valid.is_none() && lockstep && !shutdown.requested() {
            // The files still get every cycle before this one (the run is not complete).
            failure = Some(anyhow::anyhow!(
                "lockstep: no valid command for seq {seq} within {} s (ipc.lockstep_timeout_s); is the controller on instance `{instance}` still running?",
                cfg.ipc.lockstep_timeout_s
            ));
            break;
        }
        // Cycle step 3: hold or safe torque, the DAC, the arm over the period, the record.
        let verdict = Verdict {
            valid,
            active_source: sources.active(),
            rejected,
            rejected_count,
            standby,
            source_change,
        };
        let stamps = Stamps {
            ideal_tick_ns: ideal_ns,
            actual_tick_ns: actual_ns,
            sample_publish_ns: publish_ns,
            command_arrival_ns: arrival_ns,
        };
        let PlantStep {
            record,
            sample: row,
        } = cycle.finish(seq, &verdict, stamps);
        counters
            .publish_failures
            .store(publish_failures, std::sync::atomic::Ordering::Relaxed);
        recorded.send(recorder::Recorded {
            record,
            sample: row,
            sensor: sample,
            commands,
            applied_source,
            impostor_count: impostors,
            unbound_count: unbound,
            refused_by,
            event,
            refused_plan,
        });
        allocations_mark.get_or_insert_with(torqueloop_rt::AllocationCounts::now);
    }
    let loop_allocations =
        allocations_mark.map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed);
    // The drives end at zero torque whatever happened.
    let final_tau = cycle.stop_torque();
    counters
        .interrupted
        .store(interrupted, std::sync::atomic::Ordering::Relaxed);
    drop(recorded);
    // The recorder ends once it has written what the loop handed it (its channel closed).
    let recorder = recorder_thread
        .join()
        .ok_or_else(|| anyhow::anyhow!("the recorder thread panicked"))??;
    helpers.stop_all();
    if let Some(e) = failure {
        // Rows and plant.json (`complete: false`) are on disk; the report says it was cut short.
        recorder.abandon()?;
        return Err(e);
    }
    let summary = recorder.finish(
        [final_tau[0], final_tau[1]],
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
