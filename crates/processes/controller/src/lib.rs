//! The hard-loop controller process, a thin shell around [`torqueloop_cycle::ControllerCycle`]:
//! wait for sample k, compute u with the configured law, write the command for seq k on its command
//! board, write the status on its status board for standbys
//! and hand it to the status thread, which publishes it for monitors.
//!
//! Waiting is a setting (`ipc.wait`): `spin` polls, `hybrid` sleeps until `ipc.hybrid_margin_us`
//! before the next sample is due and then polls, `event` blocks on the plant's "sample ready"
//! event. If the plant goes away the controller says so once and waits; when a plant comes back
//! it resumes. After start-up the loop allocates nothing, locks nothing and prints nothing but
//! those two transitions.
#![deny(missing_docs)]

use std::time::Duration;
use torqueloop_config::{Config, WaitStrategy};
use torqueloop_control::ControlLaw;
use torqueloop_cycle::swap::SwapEvent;
use torqueloop_cycle::{Admission, ControllerCycle};
use torqueloop_proto::{ipc, nodes, ControllerStatus};
use torqueloop_rt::helpers::{Helpers, Started, StopFlag};
use torqueloop_rt::{monotonic_ns, RtRequest, Shutdown};
use torqueloop_transport::blackboard::{StatusRx, StatusTx};
use torqueloop_transport::{
    CommandTx as _, CommandWriter, SensorOptions, SensorReader, SensorRx as _,
};

pub mod cli;
pub mod follow;
pub mod journal;
pub mod switch;

/// How long without a sample before the plant counts as gone.
const PLANT_SILENCE_NS: u64 = 500_000_000;

/// How long a standby waits for the incumbent's status of the previous seq (ns).
const STANDBY_STATUS_WAIT_NS: u64 = 200_000;

/// How a controller process runs.
#[derive(Debug, Clone, Default)]
pub struct Role {
    /// Its command source id (`None`: `ipc.source_id`).
    pub source_id: Option<u32>,
    /// Start as a standby: flag the commands `STANDBY`, and take θ̂ from the incumbent's
    /// status (again after any missed sample) until the plant makes this source active.
    pub standby: bool,
    /// The core of its hard thread (`None`: `rt.controller_core`).
    pub core: Option<i64>,
    /// Keep controller.json current in this directory while it runs.
    pub out: Option<std::path::PathBuf>,
    /// Write the keyed board of this run key instead of the plain board
    /// (`torqueloop_proto::bind`): what a plant bound to the key reads. With the index of this
    /// controller start (0 for the first; the launcher counts its restarts).
    pub key: Option<(torqueloop_proto::bind::RunKey, u32)>,
}

fn rt_request(cfg: &Config, core: i64) -> RtRequest {
    RtRequest {
        core: usize::try_from(core).ok(),
        fifo_priority: (cfg.rt.controller_priority > 0).then_some(cfg.rt.controller_priority),
        lock_memory: cfg.rt.lock_memory,
        prefault_stack_bytes: (cfg.rt.prefault_stack_kib * 1024) as usize,
    }
}

/// What the controller reports when it stops (`controller.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ControllerSummary {
    /// Its command source id.
    pub source_id: u32,
    /// The law's id.
    pub variant: &'static str,
    /// Commands sent.
    pub cycles: u64,
    /// Started as a standby.
    pub standby: bool,
    /// Times a standby took θ̂ from the incumbent's status (the first, and after each missed
    /// sample while not active).
    pub estimate_syncs: u64,
    /// The swaps carried out, in order.
    pub swaps: Vec<SwapEvent>,
    /// The swap requests refused.
    pub refused_swaps: Vec<switch::RefusedSwap>,
    /// Commands or status samples that could not be loaned or sent (lost, never waited for).
    pub publish_failures: u64,
    /// Allocation requests between the first and the last command: none (the hard path's
    /// boards copy, they never loan).
    pub loop_allocations: torqueloop_rt::AllocationCounts,
}

/// Statuses the hard thread may hand the status thread ahead of it (2.5 s at 400 Hz).
const STATUS_RING: usize = 1024;

/// The status thread: publishes every status the hard thread pushes into `ring` on the
/// instance's `status` service until `stop` (then drains what is left).
fn publish_statuses(
    instance: &str,
    mut ring: rtrb::Consumer<ControllerStatus>,
    stop: &StopFlag,
    started: Started,
) {
    let ports = ipc::node(instance, "torqueloop-controller-status").and_then(|node| {
        let publisher = ipc::publisher(&ipc::status(&node, instance)?)?;
        Ok((node, publisher))
    });
    let (_node, publisher) = match ports {
        Ok(p) => {
            started.ok();
            p
        }
        Err(e) => {
            started.failed(format!("cannot publish status: {e}"));
            return;
        }
    };
    loop {
        let stopping = stop.requested();
        while let Ok(st) = ring.pop() {
            let _ = ipc::publish(&publisher, st);
        }
        if stopping {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The refusal of a second controller with a source id that a live one has.
fn id_taken(source_id: u32, instance: &str, pid: u32) -> String {
    format!(
        "source id {source_id} is already driving instance `{instance}` ({} pid {pid}); give this controller another --source-id, or stop the other",
        nodes::CONTROLLER
    )
}

/// Runs the controller until a shutdown request.
pub fn run(cfg: &Config, shutdown: &Shutdown, role: Role) -> anyhow::Result<ControllerSummary> {
    let instance = cfg.ipc.instance.as_str();
    let source_id = role.source_id.unwrap_or(cfg.ipc.source_id);
    let core_id = role.core.unwrap_or(cfg.rt.controller_core);
    if role.standby && source_id == cfg.ipc.active_source {
        anyhow::bail!(
            "a standby needs a source id other than the active one ({source_id} is ipc.active_source); start it with another --source-id"
        );
    }
    // One live controller per source id: refused before any port exists.
    let node_name = nodes::controller(source_id);
    if let Some(other) = ipc::live_nodes(instance, |n| n == node_name).first() {
        anyhow::bail!(id_taken(source_id, instance, other.pid));
    }
    let mut cycle = ControllerCycle::new(cfg, source_id, role.standby)?;
    for w in cycle.core().conditions().warnings() {
        torqueloop_rt::say!("controller: warning: {w}");
    }
    // The helpers (docs/architecture.md, "Helpers"), spawned before this thread takes its core
    // and SCHED_FIFO, off the loop's cores, stopped and joined on every way out of this
    // function. Swap requests are parsed, built and checked on the swap-requests thread;
    // ready laws reach the loop through a one-slot channel, and the loop sends back what each
    // swap did. The status thread publishes the statuses the hard thread hands it, so a
    // monitor joining or leaving the status service costs the hard thread nothing.
    let mut helpers = Helpers::new("controller", &cfg.loop_cores());
    let (to_loop, swap_requests) =
        std::sync::mpsc::sync_channel::<torqueloop_cycle::swap::PendingSwap>(1);
    let (swap_done, from_loop) = std::sync::mpsc::sync_channel::<SwapEvent>(16);
    let current_seq = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let cycles_sent = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let active_source =
        std::sync::Arc::new(std::sync::atomic::AtomicU32::new(switch::ACTIVE_UNKNOWN));
    let worker = helpers.spawn_started("swap-requests", {
        let w = switch::Worker {
            cfg: cfg.clone(),
            to_loop,
            from_loop,
            seq: current_seq.clone(),
            stop: helpers.stop_flag().shared(),
            source_id,
            active: active_source.clone(),
            standby: role.standby,
            journal: role.out.as_deref().map(|dir| {
                journal::Journal::new(dir, source_id, cfg.controller.variant.id(), role.standby)
            }),
            cycles: cycles_sent.clone(),
        };
        move |_, started| w.run(started)
    })?;
    let (mut status_ring, status_out) = rtrb::RingBuffer::<ControllerStatus>::new(STATUS_RING);
    helpers.spawn_started("status", {
        let instance = instance.to_owned();
        move |stop, started| publish_statuses(&instance, status_out, &stop, started)
    })?;
    let node = ipc::node(instance, &node_name).map_err(anyhow::Error::msg)?;
    // Started at the same moment as another with this id: both see each other and both stop.
    let own = node.id().value();
    if let Some(other) = ipc::live_nodes(instance, |n| n == node_name)
        .iter()
        .find(|n| n.id != own)
    {
        anyhow::bail!(id_taken(source_id, instance, other.pid));
    }
    // The hard path's two hops: the samples in from the sensor board, this source's commands
    // out on its own board.
    let options = SensorOptions {
        event: cfg.ipc.wait == WaitStrategy::Event,
    };
    let mut sensor_rx = SensorReader::open(&node, instance, options)?;
    let opened = match &role.key {
        Some((key, board)) => {
            let name = torqueloop_proto::bind::keyed_command_board_name(
                instance,
                source_id,
                &key.board_tag(source_id, *board),
            );
            CommandWriter::open_keyed(&node, instance, source_id, &name)
        }
        None => CommandWriter::open(&node, instance, source_id),
    };
    let mut command_tx = opened?;
    // This controller's status: on its status board for the standbys that follow it (written
    // on this thread, no loan), and through a ring to the status thread, which publishes it on
    // the `status` pub/sub service for the supervisor and monitors.
    // After eight controllers of this source were killed its status board has no writer
    // generation left (iceoryx2 0.10 keeps a killed writer's entries, and the board lives while
    // a standby reads it): this controller then drives the arm without it, and only a standby
    // started afterwards (which makes the board anew) could follow its θ̂.
    let mut status_board = match StatusTx::open(&node, instance, source_id) {
        Ok(b) => Some(b),
        Err(e @ torqueloop_transport::TransportError::Port { .. }) => {
            torqueloop_rt::say!("controller: {e}; going on without a status board (no standby can follow this controller's estimate)");
            None
        }
        Err(e) => return Err(e.into()),
    };
    // A standby starts from the incumbent's θ̂, read from its status board; any controller that
    // is not the active one keeps its estimate the active one's (a backup, after a handover).
    let status_rx = StatusRx::open(&node, instance, &cfg.ipc.sources)?;

    let outcome = torqueloop_rt::apply(&rt_request(cfg, core_id));
    torqueloop_rt::say!("controller: {outcome}");
    torqueloop_report::artifacts::write_rt_grants(role.out.as_deref(), "controller", &outcome);
    // The default 50 µs timer slack would be added to every sleep of the loop.
    if let Err(e) = torqueloop_rt::set_timer_slack_ns(1) {
        torqueloop_rt::say!("controller: timer slack 1 ns: refused: {e}");
    }
    torqueloop_rt::say!(
        "controller: {} as {}source {source_id} on instance `{instance}`, waiting for samples ({:?})",
        cycle.core().law().variant().title(),
        if role.standby { "standby " } else { "" },
        cfg.ipc.wait
    );
    // A standby steps its law only once its estimate is the incumbent's (follow.rs).
    let mut follow = follow::Follow::new(role.standby);

    let timing = cfg.timing();
    let (period_ns, margin_ns) = (timing.period_ns, timing.hybrid_margin_ns);
    let mut swaps: Vec<SwapEvent> = Vec::with_capacity(cycle.schedule_len() + 1024);
    let mut last_sample_ns = 0u64;
    let mut lockstep = false;
    let mut plant_present = false;
    let mut cycles = 0u64;
    let mut publish_failures = 0u64;
    let mut spins = 0u32;
    // Counted between the first and the last command sent: connecting to, and losing, a
    // plant allocates, serving one does not.
    let mut allocations_mark = None;
    let mut allocations_at_last_command = torqueloop_rt::AllocationCounts::default();
    while !shutdown.requested() {
        // Wait for the next sample as configured.
        let mut latest = None;
        match cfg.ipc.wait {
            // In lockstep the next sample follows the command at once: nothing to sleep for.
            WaitStrategy::Hybrid if plant_present && !lockstep => {
                let wake = last_sample_ns + period_ns - margin_ns.min(period_ns);
                if monotonic_ns() < wake {
                    torqueloop_rt::sleep_until_ns(wake);
                }
            }
            WaitStrategy::Event => {
                let _ = sensor_rx.wait_event(Duration::from_millis(50));
            }
            _ => {}
        }
        loop {
            if let Some(s) = sensor_rx.receive() {
                latest = Some(s);
            }
            if latest.is_some() || shutdown.requested() {
                break;
            }
            let now = monotonic_ns();
            if plant_present && now.saturating_sub(last_sample_ns) > PLANT_SILENCE_NS {
                plant_present = false;
                torqueloop_rt::say!("controller: the plant went away (no sample for 0.5 s); waiting for it to come back");
            }
            if !plant_present {
                // Nobody to serve: sleep instead of spinning.
                std::thread::sleep(Duration::from_millis(1));
            } else {
                torqueloop_rt::relax(&mut spins);
            }
        }
        let Some(sample) = latest else { break };
        let receive_ns = monotonic_ns();
        if !plant_present {
            plant_present = true;
            if cycles > 0 {
                torqueloop_rt::say!("controller: a plant is back (seq {}); resuming", sample.seq);
            }
        }
        last_sample_ns = sample.publish_ns.min(receive_ns);
        lockstep = sample.status & torqueloop_proto::sensor_status::LOCKSTEP != 0;
        // Cycle step 1: a sample of another layout, or a repeat of the seq just answered (a
        // lockstep plant resends when its answer is slow), is not answered.
        let missed_sample = match cycle.admit(&sample) {
            Admission::Answer { missed } => missed,
            Admission::WrongLayout | Admission::Repeat => continue,
        };
        // The plant names its active source in every sample; the request thread reads it too.
        let active = sample.active_source;
        active_source.store(active, std::sync::atomic::Ordering::Relaxed);
        let follower = active != source_id;
        if follower {
            // Not applied: keep the estimate the incumbent's (a missed sample would leave
            // this law one adaptation step behind): its θ̂ before step k is in its status of
            // k − 1, on its status board (two entries by parity: still there while the
            // incumbent computes k).
            let want = sample.seq.wrapping_sub(1);
            let mut previous = status_rx.of(active, want);
            if follow.needs_status(missed_sample) {
                // The incumbent writes its status for k − 1 just after its command, so it may
                // trail sample k by a few µs: while its k − 2 is there and k − 1 is not, look
                // again briefly before giving up on this seq (a lockstep plant sends the sample
                // again later).
                let look_until = monotonic_ns() + STANDBY_STATUS_WAIT_NS;
                while previous.is_none()
                    && status_rx.of(active, want.wrapping_sub(1)).is_some()
                    && monotonic_ns() < look_until
                {
                    std::hint::spin_loop();
                    previous = status_rx.of(active, want);
                }
            }
            let followed = follow.on_sample(previous.as_ref());
            if let Some(theta_hat) = followed.adopt {
                cycle.adopt_estimate(&theta_hat);
            }
            if followed.gave_up {
                torqueloop_rt::say!("controller: no status of the active source to follow; going on with this law's own estimate");
            }
            if !followed.answer {
                continue;
            }
        }
        current_seq.store(sample.seq, std::sync::atomic::Ordering::Relaxed);
        // Cycle step 2: the law's step, the command and the status.
        let (cmd, st) = cycle.step(&sample, receive_ns, monotonic_ns);
        publish_failures += u64::from(!command_tx.publish(&cmd));
        if let Some(b) = &mut status_board {
            b.publish(&st);
        }
        // A full ring (the status thread stalled) drops the status for the monitors only; in
        // lockstep, which has no deadline, the loop waits for room instead, so a recording
        // holds every status (what a replay compares against).
        let mut pending = st;
        loop {
            match status_ring.push(pending) {
                Ok(()) => break,
                Err(rtrb::PushError::Full(back)) if lockstep && !status_ring.is_abandoned() => {
                    pending = back;
                    std::thread::yield_now();
                }
                Err(_) => {
                    publish_failures += 1;
                    break;
                }
            }
        }
        // Swap bookkeeping waits until the command is out: handing the event to the request
        // thread may wake it (a syscall), and preparing the next swap touches a cold law.
        // Cycle step 4.
        if let Some(e) = cycle.after_send(|| swap_requests.try_recv().ok()) {
            if swaps.len() < swaps.capacity() {
                swaps.push(e);
            }
            // Requests wait for their event; scheduled swaps become notices.
            let _ = swap_done.try_send(e);
        }
        cycles += 1;
        cycles_sent.store(cycles, std::sync::atomic::Ordering::Relaxed);
        allocations_at_last_command = torqueloop_rt::AllocationCounts::now();
        allocations_mark.get_or_insert(allocations_at_last_command);
    }
    let loop_allocations =
        allocations_mark.map_or_else(Default::default, |m| torqueloop_rt::AllocationCounts {
            requests: allocations_at_last_command.requests - m.requests,
        });
    torqueloop_rt::say!(
        "controller: stopped after {cycles} cycles ({} allocation requests in the loop)",
        loop_allocations.requests
    );
    helpers.stop_all();
    let refused_swaps = worker.wait(Duration::ZERO).unwrap_or_default();
    Ok(ControllerSummary {
        refused_swaps,
        source_id,
        variant: cycle.core().law().variant().id(),
        cycles,
        standby: role.standby,
        estimate_syncs: follow.estimate_syncs(),
        swaps,
        publish_failures,
        loop_allocations,
    })
}
