//! The hard-loop controller process: wait for sample k, compute u with the configured law,
//! publish the command for seq k and the status.
//!
//! Waiting is a setting (`ipc.wait`): `spin` polls, `hybrid` sleeps until `ipc.hybrid_margin_us`
//! before the next sample is due and then polls, `event` blocks on the plant's "sample ready"
//! event. If the plant goes away the controller says so once and waits; when a plant comes back
//! it resumes. After start-up the loop allocates nothing, locks nothing and prints nothing but
//! those two transitions.
#![deny(missing_docs)]

use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Duration;
use torqueloop_board::Measurement;
use torqueloop_config::{Config, WaitStrategy};
use torqueloop_control::ControlLaw;
use torqueloop_model::Vector;
use torqueloop_proto::{ipc, nodes, ControllerStatus, TorqueCommand, LAYOUT_VERSION};
use torqueloop_rt::{monotonic_ns, RtRequest, Shutdown};
use torqueloop_sim::swap::{feed, scheduled_swaps, SwapEvent, Swapper};
use torqueloop_sim::ControllerCore;

pub mod switch;

/// How long without a sample before the plant counts as gone.
const PLANT_SILENCE_NS: u64 = 500_000_000;

fn rt_request(cfg: &Config) -> RtRequest {
    RtRequest {
        core: usize::try_from(cfg.rt.controller_core).ok(),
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
    /// The swaps carried out, in order.
    pub swaps: Vec<SwapEvent>,
    /// The swap requests refused.
    pub refused_swaps: Vec<switch::RefusedSwap>,
    /// Commands or status samples that could not be loaned or sent (lost, never waited for).
    pub publish_failures: u64,
    /// Allocation requests between the first and the last command: none reach `malloc`; iceoryx2
    /// asks for one small block per loaned sample, recycled by `CountingAllocator`.
    pub loop_allocations: torqueloop_rt::AllocationCounts,
}

/// Runs the controller until a shutdown request. `source_id` overrides `ipc.source_id`.
pub fn run(
    cfg: &Config,
    shutdown: &Shutdown,
    source_id: Option<u32>,
) -> anyhow::Result<ControllerSummary> {
    let instance = cfg.ipc.instance.as_str();
    let source_id = source_id.unwrap_or(cfg.ipc.source_id);
    let mut core = ControllerCore::new(cfg)?;
    for w in core.conditions().warnings() {
        eprintln!("controller: warning: {w}");
    }
    let node = ipc::node(instance, nodes::CONTROLLER).map_err(anyhow::Error::msg)?;
    let sensor = ipc::sensor(&node, instance).map_err(anyhow::Error::msg)?;
    let sample_sub = sensor
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to samples: {e:?}"))?;
    let command = ipc::command(&node, instance).map_err(anyhow::Error::msg)?;
    let command_pub = command
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot publish commands on instance `{instance}`: {e:?}"))?;
    let status = ipc::status(&node, instance).map_err(anyhow::Error::msg)?;
    let status_pub = status
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot publish status: {e:?}"))?;
    let listener = match cfg.ipc.wait {
        WaitStrategy::Event => Some(
            ipc::sample_event(&node, instance)
                .map_err(anyhow::Error::msg)?
                .listener_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("cannot listen for samples: {e:?}"))?,
        ),
        _ => None,
    };
    let _ = command_pub.update_connections();
    let _ = status_pub.update_connections();
    let _ = sample_sub.update_connections();

    // The worker thread is spawned before this thread takes its core and SCHED_FIFO, so it
    // inherits neither.
    let schedule = scheduled_swaps(cfg)?;
    // Swap requests are parsed, built and checked on a worker thread; ready laws reach the
    // loop through a one-slot channel, and the loop sends back what each swap did.
    let (to_loop, swap_requests) =
        std::sync::mpsc::sync_channel::<torqueloop_sim::swap::PendingSwap>(1);
    let (swap_done, from_loop) = std::sync::mpsc::sync_channel::<SwapEvent>(16);
    let current_seq = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let stop_worker = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let worker = std::thread::Builder::new()
        .name("swap-requests".into())
        .spawn({
            let w = switch::Worker {
                cfg: cfg.clone(),
                to_loop,
                from_loop,
                seq: current_seq.clone(),
                stop: stop_worker.clone(),
            };
            move || w.run()
        })?;
    let outcome = torqueloop_rt::apply(&rt_request(cfg));
    eprintln!("controller: {outcome}");
    // The default 50 µs timer slack would be added to every sleep of the loop.
    if let Err(e) = torqueloop_rt::set_timer_slack_ns(1) {
        eprintln!("controller: timer slack 1 ns: refused: {e}");
    }
    eprintln!(
        "controller: {} as source {source_id} on instance `{instance}`, waiting for samples ({:?})",
        core.law().variant().title(),
        cfg.ipc.wait
    );

    let period_ns = (cfg.r#loop.period_s * 1e9).round() as u64;
    let margin_ns = cfg.ipc.hybrid_margin_us * 1000;
    let mut next_swap = 0;
    let mut swapper = Swapper::default();
    let mut swaps: Vec<SwapEvent> = Vec::with_capacity(schedule.len() + 1024);
    let mut last_sample_ns = 0u64;
    let mut lockstep = false;
    let mut plant_present = false;
    let mut cycles = 0u64;
    let mut last_answered_seq = 0u64;
    let mut publish_failures = 0u64;
    let mut pending_command: Option<ipc::Loan<TorqueCommand>> = None;
    let mut pending_status: Option<ipc::Loan<ControllerStatus>> = None;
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
                if let Some(l) = &listener {
                    let _ = l.timed_wait(|_| {}, Duration::from_millis(50));
                }
            }
            _ => {}
        }
        loop {
            // While waiting, hold the loans the answer will be written into: the publishers'
            // structures stay warm and the answer costs no loan after the sample arrives.
            if pending_command.is_none() {
                pending_command = command_pub.loan_uninit().ok();
            }
            if pending_status.is_none() {
                pending_status = status_pub.loan_uninit().ok();
            }
            while let Ok(Some(s)) = sample_sub.receive() {
                latest = Some(*s);
            }
            if latest.is_some() || shutdown.requested() {
                break;
            }
            let now = monotonic_ns();
            if plant_present && now.saturating_sub(last_sample_ns) > PLANT_SILENCE_NS {
                plant_present = false;
                eprintln!("controller: the plant went away (no sample for 0.5 s); waiting for it to come back");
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
                eprintln!("controller: a plant is back (seq {}); resuming", sample.seq);
            }
        }
        last_sample_ns = sample.publish_ns.min(receive_ns);
        lockstep = sample.status & torqueloop_proto::sensor_status::LOCKSTEP != 0;
        if sample.layout_version != LAYOUT_VERSION {
            continue;
        }
        // A lockstep plant sends a sample again when its answer is slow to come; the law must
        // step once per seq, so a repeat of the seq just answered is ignored.
        if cycles > 0 && sample.seq == last_answered_seq {
            continue;
        }
        last_answered_seq = sample.seq;
        let m = Measurement {
            q: Vector::<2>::from(sample.q),
            dq: Vector::<2>::from(sample.dq),
        };
        current_seq.store(sample.seq, std::sync::atomic::Ordering::Relaxed);
        if !swapper.busy() {
            if let Ok(request) = swap_requests.try_recv() {
                swapper.offer(request);
            }
        }
        feed(&mut swapper, &schedule, &mut next_swap);
        let (step, event) = swapper.step(&mut core, sample.seq, &m);
        if let Some(e) = event {
            if swaps.len() < swaps.capacity() {
                swaps.push(e);
            }
            if e.id >= switch::REQUEST_ID {
                let _ = swap_done.try_send(e);
            }
        }
        let variant = u32::from(core.law().variant().wire_id());
        let theta_hat = core.law().adaptation().theta_hat;
        let mut th = [0.0; 7];
        th.copy_from_slice(theta_hat.as_slice());
        let send_ns = monotonic_ns();
        let cmd = TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id,
            seq: sample.seq,
            variant,
            flags: 0,
            u: [step.u[0], step.u[1]],
            theta_hat: th,
            receive_ns,
            send_ns,
        };
        let sent = match pending_command.take() {
            Some(loan) => ipc::send_loaned(loan, cmd),
            None => ipc::publish(&command_pub, cmd),
        };
        publish_failures += u64::from(!sent);
        let st = ControllerStatus {
            layout_version: LAYOUT_VERSION,
            variant,
            seq: sample.seq,
            source_id,
            reserved: 0,
            compute_ns: send_ns - receive_ns,
            error: [step.error[0], step.error[1]],
            u: cmd.u,
            theta_hat: th,
        };
        let sent = match pending_status.take() {
            Some(loan) => ipc::send_loaned(loan, st),
            None => ipc::publish(&status_pub, st),
        };
        publish_failures += u64::from(!sent);
        cycles += 1;
        allocations_at_last_command = torqueloop_rt::AllocationCounts::now();
        allocations_mark.get_or_insert(allocations_at_last_command);
    }
    let loop_allocations =
        allocations_mark.map_or_else(Default::default, |m| torqueloop_rt::AllocationCounts {
            requests: allocations_at_last_command.requests - m.requests,
            system: allocations_at_last_command.system - m.system,
        });
    eprintln!(
        "controller: stopped after {cycles} cycles ({} allocation requests in the loop, {} reaching malloc)",
        loop_allocations.requests, loop_allocations.system
    );
    stop_worker.store(true, std::sync::atomic::Ordering::Relaxed);
    let refused_swaps = worker.join().unwrap_or_default();
    Ok(ControllerSummary {
        refused_swaps,
        source_id,
        variant: core.law().variant().id(),
        cycles,
        swaps,
        publish_failures,
        loop_allocations,
    })
}
