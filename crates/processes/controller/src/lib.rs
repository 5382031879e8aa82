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

pub use torqueloop_cycle::follow;

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Duration;
use torqueloop_config::{Config, WaitStrategy};
use torqueloop_cycle::driver::{ControllerDriver, ControllerLinks, ControllerPorts};
use torqueloop_cycle::swap::{PendingSwap, SwapEvent};
use torqueloop_proto::{ipc, nodes, ControllerStatus};
use torqueloop_rt::helpers::{Helpers, Started, StopFlag};
use torqueloop_rt::{monotonic_ns, Shutdown};
use torqueloop_transport::blackboard::{StatusRx, StatusTx};
use torqueloop_transport::{CommandWriter, SensorOptions, SensorReader};

pub mod cli;
pub mod journal;
pub mod switch;
pub mod wait;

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

/// The hard thread's ports, opened before it takes its core. Fields drop in order: the ports
/// before their node.
struct HardPorts {
    sensor: SensorReader,
    command: CommandWriter,
    status: Option<StatusTx>,
    incumbent: StatusRx,
    node: iceoryx2::node::Node<torqueloop_transport::Service>,
}

/// Opens the controller's node and its ports: the sensor board, its command board (the keyed
/// one of `role.key`), its status board and the sources' status boards.
fn open_ports(cfg: &Config, source_id: u32, role: &Role) -> anyhow::Result<HardPorts> {
    let instance = cfg.ipc.instance.as_str();
    let node_name = nodes::controller(source_id);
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
    let sensor = SensorReader::open(&node, instance, options)?;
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
    let command = opened?;
    // This controller's status: on its status board for the standbys that follow it (written
    // on this thread, no loan), and through a ring to the status thread, which publishes it on
    // the `status` pub/sub service for the supervisor and monitors.
    // After eight controllers of this source were killed its status board has no writer
    // generation left (iceoryx2 0.10 keeps a killed writer's entries, and the board lives while
    // a standby reads it): this controller then drives the arm without it, and only a standby
    // started afterwards (which makes the board anew) could follow its θ̂.
    let status = match StatusTx::open(&node, instance, source_id) {
        Ok(b) => Some(b),
        Err(e @ torqueloop_transport::TransportError::Port { .. }) => {
            torqueloop_rt::say!("controller: {e}; going on without a status board (no standby can follow this controller's estimate)");
            None
        }
        Err(e) => return Err(e.into()),
    };
    // A standby starts from the incumbent's θ̂, read from its status board; any controller that
    // is not the active one keeps its estimate the active one's (a backup, after a handover).
    let incumbent = StatusRx::open(&node, instance, &cfg.ipc.sources)?;
    Ok(HardPorts {
        sensor,
        command,
        status,
        incumbent,
        node,
    })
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
    // The arm, resolved once (a URDF read and its bounds computed), and its law checked.
    let rig = torqueloop_cycle::Rig::of(cfg)?;
    let mut driver = ControllerDriver::new(cfg, &rig, source_id, role.standby)?;
    for w in driver.cycle().core().conditions().warnings() {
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
            rig: rig.clone(),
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
    let (status_ring, status_out) = rtrb::RingBuffer::<ControllerStatus>::new(STATUS_RING);
    helpers.spawn_started("status", {
        let instance = instance.to_owned();
        move |stop, started| publish_statuses(&instance, status_out, &stop, started)
    })?;
    let HardPorts {
        mut sensor,
        mut command,
        mut status,
        incumbent,
        node: _node,
    } = open_ports(cfg, source_id, &role)?;
    let outcome = torqueloop_rt::enter_loop("controller", &cfg.controller_thread(core_id).into());
    torqueloop_report::artifacts::write_rt_grants(role.out.as_deref(), "controller", &outcome);
    torqueloop_rt::say!(
        "controller: {} as {}source {source_id} on instance `{instance}`, waiting for samples ({:?})",
        driver.cycle().core().law().variant().title(),
        if role.standby { "standby " } else { "" },
        cfg.ipc.wait
    );
    let mut links = Links {
        status_ring,
        swap_requests,
        swap_done,
        current_seq: &current_seq,
        cycles_sent: &cycles_sent,
        active_source: &active_source,
        allocations_mark: None,
        allocations_at_last_command: Default::default(),
    };
    // The wait is this shell's (wait.rs); what happens to a sample once it is in is the
    // driver's (torqueloop_cycle::driver::controller).
    let mut wait = wait::SampleWait::new(cfg);
    while let Some((sample, receive_ns)) = wait.next(
        &mut sensor,
        driver.lockstep(),
        driver.cycles() > 0,
        shutdown,
    ) {
        let ports = ControllerPorts {
            command: &mut command,
            status: &mut status,
            incumbent: &incumbent,
        };
        driver.serve(&sample, receive_ns, ports, &mut links);
    }
    let cycles = driver.cycles();
    let Links {
        allocations_mark,
        allocations_at_last_command,
        ..
    } = links;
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
        variant: driver.cycle().core().law().variant().id(),
        cycles,
        standby: role.standby,
        estimate_syncs: driver.estimate_syncs(),
        swaps: driver.swaps().to_vec(),
        publish_failures: driver.publish_failures(),
        loop_allocations,
    })
}

/// The controller's loop wired to its process: the status thread's ring, the swap-request
/// worker's channels and the atomics it reads. Every call is an atomic, a ring slot or a
/// channel's try.
struct Links<'a> {
    status_ring: rtrb::Producer<ControllerStatus>,
    swap_requests: Receiver<PendingSwap>,
    swap_done: SyncSender<SwapEvent>,
    current_seq: &'a AtomicU64,
    cycles_sent: &'a AtomicU64,
    active_source: &'a AtomicU32,
    /// Counted between the first and the last command sent: connecting to, and losing, a
    /// plant allocates, serving one does not.
    allocations_mark: Option<torqueloop_rt::AllocationCounts>,
    allocations_at_last_command: torqueloop_rt::AllocationCounts,
}

impl ControllerLinks for Links<'_> {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn active_source(&mut self, active: u32) {
        self.active_source.store(active, Relaxed);
    }
    fn serving(&mut self, seq: u64) {
        self.current_seq.store(seq, Relaxed);
    }
    /// A full ring (the status thread stalled) drops the status for the monitors only; in
    /// lockstep, which has no deadline, the loop waits for room instead, so a recording holds
    /// every status (what a replay compares against).
    fn status(&mut self, status: &ControllerStatus, lockstep: bool) -> bool {
        let mut pending = *status;
        loop {
            match self.status_ring.push(pending) {
                Ok(()) => return true,
                Err(rtrb::PushError::Full(back))
                    if lockstep && !self.status_ring.is_abandoned() =>
                {
                    pending = back;
                    std::thread::yield_now();
                }
                Err(_) => return false,
            }
        }
    }
    fn swap_request(&mut self) -> Option<PendingSwap> {
        self.swap_requests.try_recv().ok()
    }
    /// Requests wait for their event; scheduled swaps become notices.
    fn swap_done(&mut self, event: SwapEvent) {
        let _ = self.swap_done.try_send(event);
    }
    fn gave_up_following(&mut self) {
        torqueloop_rt::say!("controller: no status of the active source to follow; going on with this law's own estimate");
    }
    fn answered(&mut self, cycles: u64) {
        self.cycles_sent.store(cycles, Relaxed);
        self.allocations_at_last_command = torqueloop_rt::AllocationCounts::now();
        self.allocations_mark
            .get_or_insert(self.allocations_at_last_command);
    }
}
