//! The plant's side of the loop, whole: [`PlantDriver::run`] owns the order of every cycle —
//! start (the clock), measure, publish, take a handover plan, collect the commands until the
//! deadline (arbitrating the sources, resending the sample in lockstep), decide, hold or safe
//! torque, the DAC, the arm over the period, and the cycle's outcome to the recorder. The
//! process hands it iceoryx2 ports and CLOCK_MONOTONIC; `simulate()` hands it in-memory ports
//! and virtual time, with the controller's turn as the plant's wait, so a lockstep run and the
//! offline simulation are the same code.
//!
//! What the process does around the loop (its helpers, who is trusted) comes in through
//! [`PlantLinks`], each call of which must keep the hard path's rules: no allocation, no lock,
//! no print (the process's recorder ring yields for room in lockstep only).

use crate::collect::{port_verdict, Collection, WriterTrust, REFUSED_SLOTS};
use crate::sources::{HandoverEvent, HandoverPlan, HandoverRules, Sources};
use crate::{CycleSample, PlantCycle, PlantStep, Rig, Stamps, Verdict};
use torqueloop_config::Config;
use torqueloop_ports::{CommandRx, LoopClock, SensorTx};
use torqueloop_wire::{cycle_flags, CycleRecord, KeptCommand, NoticeKind, SensorSample};

/// Lockstep: how long the plant waits for command k before sending sample k again.
pub const LOCKSTEP_RESEND_NS: u64 = 50_000_000;

/// One cycle as the plant ends it: what the recorder files and publishes.
#[derive(Debug, Clone, Copy)]
pub struct PlantOutcome {
    /// The record for the supervisor and monitors.
    pub record: CycleRecord,
    /// The closed-loop sample.
    pub sample: CycleSample,
    /// The sensor sample as published (what the controllers computed on).
    pub sensor: SensorSample,
    /// The commands kept from the wanted sources this cycle (the active one, and a standby or
    /// a handover's new source), applied or not; without their θ̂ (the record has the applied
    /// one's).
    pub commands: [Option<KeptCommand>; 2],
    /// The source whose command was applied, if one was.
    pub applied_source: Option<u32>,
    /// Of the commands refused this cycle (`record.rejected_count`), impostors (a source id
    /// claimed from another port).
    pub impostor_count: u32,
    /// Of those, commands from boards whose writer the plant is not bound to.
    pub unbound_count: u32,
    /// The refused commands by the source they claimed ([`Collection::refused_by`]).
    pub refused_by: [(u32, u32); REFUSED_SLOTS],
    /// A handover or fallback decided this cycle.
    pub event: Option<HandoverEvent>,
    /// A handover request refused as it reached the loop this cycle.
    pub refused_plan: Option<HandoverEvent>,
}

/// What only the loop counts, handed to [`PlantLinks::record`] with every cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopCounts {
    /// Ticks skipped because a wake-up was more than a period late.
    pub overruns: u64,
    /// Samples that could not be published.
    pub publish_failures: u64,
    /// Lockstep samples sent again because their answer was slow.
    pub sample_resends: u64,
}

/// How a plant's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantEnd {
    /// Every configured cycle ran.
    Completed,
    /// A stop request ended it (the cycle being collected is not one of the run).
    Interrupted,
    /// Lockstep: no valid command for `seq` within the timeout; nothing was decided for it.
    NoCommand {
        /// The seq left unanswered.
        seq: u64,
    },
}

/// The process around the plant's loop.
pub trait PlantLinks {
    /// Whether a stop was requested (checked before each cycle and while waiting).
    fn stop_requested(&self) -> bool;
    /// Cycle `seq`'s sample is out: the seq being served now (the handover worker reads it).
    fn serving(&mut self, _seq: u64) {}
    /// A handover plan that reached the loop, if one did (taken once per cycle).
    fn handover_plan(&mut self) -> Option<HandoverPlan> {
        None
    }
    /// A handover or fallback decided, or a plan refused, this cycle (for its requester).
    fn handover_event(&mut self, _event: HandoverEvent) {}
    /// Between two polls for commands: spin, yield — or, in one thread, the controller's turn.
    fn waiting(&mut self);
    /// The loop's counters moved (an overrun, a resend) before the cycle's record: for whoever
    /// shows them while a cycle lasts long (a lockstep stall resends for seconds).
    fn counted(&mut self, _counts: &LoopCounts) {}
    /// The cycle is done: file it. `counts` are the loop's counters so far.
    fn record(&mut self, outcome: &PlantOutcome, counts: &LoopCounts);
}

/// What the plant's loop runs over: samples out on `sensor`, commands in from `commands`
/// (applied only where `trust` admits their board), time from `clock`.
pub struct PlantPorts<'a, S, C, K, T> {
    /// The sensor board's writer.
    pub sensor: &'a mut S,
    /// The command boards' reader.
    pub commands: &'a mut C,
    /// When cycles start and until when their commands may come.
    pub clock: &'a mut K,
    /// Whose boards may speak for their source.
    pub trust: &'a T,
}

/// The plant's loop: its cycle core and whose commands it applies.
#[derive(Debug, Clone)]
pub struct PlantDriver {
    cycle: PlantCycle,
    sources: Sources,
    cycles: u64,
    next_seq: u64,
    counts: LoopCounts,
}

impl PlantDriver {
    /// The board and sources of `cfg` in front of `rig`'s arm, before cycle 0.
    pub fn new(cfg: &Config, rig: &Rig) -> Self {
        Self {
            cycle: PlantCycle::new(cfg, rig),
            sources: Sources::new(cfg.ipc.active_source, HandoverRules::of(cfg, rig)),
            cycles: cfg.cycles(),
            next_seq: 0,
            counts: LoopCounts::default(),
        }
    }

    /// The loop's counters so far.
    pub fn counts(&self) -> LoopCounts {
        self.counts
    }

    /// The torque the drives end at: zero, whatever happened.
    pub fn stop_torque(&self) -> [f64; torqueloop_wire::MAX_JOINTS] {
        self.cycle.stop_torque()
    }

    /// The seq the next cycle will have.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Runs the configured cycles over `ports`. Allocates nothing, locks nothing, prints
    /// nothing.
    pub fn run(
        &mut self,
        ports: PlantPorts<'_, impl SensorTx, impl CommandRx, impl LoopClock, impl WriterTrust>,
        links: &mut impl PlantLinks,
    ) -> PlantEnd {
        self.run_to(self.cycles, ports, links)
    }

    /// [`PlantDriver::run`], from the next seq up to (not including) `end`, or the configured
    /// end if that is sooner; `Completed` once there. A replay re-simulates in steps this way.
    pub fn run_to(
        &mut self,
        end: u64,
        ports: PlantPorts<'_, impl SensorTx, impl CommandRx, impl LoopClock, impl WriterTrust>,
        links: &mut impl PlantLinks,
    ) -> PlantEnd {
        let PlantPorts {
            sensor,
            commands,
            clock,
            trust,
        } = ports;
        let lockstep = clock.is_lockstep();
        while self.next_seq < end.min(self.cycles) {
            let seq = self.next_seq;
            if links.stop_requested() {
                return PlantEnd::Interrupted;
            }
            let started = clock.start(seq);
            if started.overruns > 0 {
                self.counts.overruns += started.overruns;
                links.counted(&self.counts);
            }
            // Step 1: the encoders, the sample.
            let mut sample = self
                .cycle
                .measure(seq, started.ideal_ns, self.sources.active());
            let publish_ns = clock.now_ns();
            sample.publish_ns = publish_ns;
            self.counts.publish_failures += u64::from(!sensor.publish(&sample));
            let wait_until = clock.command_deadline(&started, publish_ns);
            links.serving(seq);
            let refused_plan = links.handover_plan().and_then(|plan| self.offer(plan));
            if let Some(refusal) = refused_plan {
                links.handover_event(refusal);
            }
            // Step 2: the commands for seq k, until the deadline.
            let mut collected = Collection::new(seq, self.sources.wanted(seq), self.cycle.dof());
            let mut last_sent_ns = publish_ns;
            loop {
                commands.drain_where(
                    |source| trust.readable(source),
                    |cmd, port| {
                        let verdict = port_verdict(cmd, port, trust);
                        collected.take(cmd, verdict, &mut self.sources, clock.now_ns());
                    },
                );
                if collected.complete() {
                    break;
                }
                let now = clock.now_ns();
                if now > collected.until(wait_until, lockstep, &self.sources)
                    || links.stop_requested()
                {
                    break;
                }
                // Lockstep has no next tick to bring a new sample: if the active controller was
                // not reading yet when sample k went out, send sample k again. A controller
                // answers each seq once.
                if lockstep && now - last_sent_ns > LOCKSTEP_RESEND_NS {
                    last_sent_ns = now;
                    self.counts.publish_failures += u64::from(!sensor.publish(&sample));
                    self.counts.sample_resends += 1;
                    links.counted(&self.counts);
                }
                links.waiting();
            }
            if links.stop_requested() && !collected.complete() {
                // The stop cut this cycle's wait short: it is not a cycle of the run.
                return PlantEnd::Interrupted;
            }
            let (valid, event) = self.sources.decide(
                seq,
                collected.primary.map(|p| p.0),
                collected.secondary.map(|s| s.0),
            );
            let mut source_change = 0;
            if let Some(e) = event {
                if e.refused.is_none() {
                    source_change = if e.kind == NoticeKind::Fallback {
                        cycle_flags::FALLBACK
                    } else {
                        cycle_flags::HANDOVER
                    };
                }
                links.handover_event(e);
            }
            if valid.is_none() && lockstep && !links.stop_requested() {
                return PlantEnd::NoCommand { seq };
            }
            // Step 3: hold or safe torque, the DAC, the arm over the period, the record.
            let verdict = Verdict {
                valid,
                active_source: self.sources.active(),
                rejected: collected.rejected,
                rejected_count: collected.rejected_count,
                standby: collected.standby,
                source_change,
            };
            let stamps = Stamps {
                ideal_tick_ns: started.ideal_ns,
                actual_tick_ns: started.actual_ns,
                sample_publish_ns: publish_ns,
                command_arrival_ns: collected.arrival_ns(valid.as_ref()),
            };
            let PlantStep {
                record,
                sample: row,
            } = self.cycle.finish(seq, &verdict, stamps);
            let outcome = PlantOutcome {
                record,
                sample: row,
                sensor: sample,
                commands: [
                    collected.primary.map(|p| KeptCommand::from(&p.0)),
                    collected.secondary.map(|s| KeptCommand::from(&s.0)),
                ],
                applied_source: valid.map(|v| v.source_id),
                impostor_count: collected.impostors,
                unbound_count: collected.unbound,
                refused_by: collected.refused_by,
                event,
                refused_plan,
            };
            links.record(&outcome, &self.counts);
            self.next_seq += 1;
        }
        PlantEnd::Completed
    }

    /// Offers a handover plan to the sources; the refusal to send back, if refused.
    fn offer(&mut self, plan: HandoverPlan) -> Option<HandoverEvent> {
        let from_source = self.sources.active();
        self.sources.offer(plan).err().map(|why| HandoverEvent {
            id: plan.id,
            kind: NoticeKind::Handover,
            from_source,
            to_source: plan.to_source,
            requested_seq: plan.requested_seq,
            effective_seq: None,
            latency_cycles: None,
            bump: None,
            refused: Some(why.into()),
        })
    }
}
