//! The plant's recorder: what leaves the hard thread each cycle, and the non-RT thread that
//! streams it to disk.
//!
//! The hard thread pushes one [`Recorded`] per cycle into a preallocated wait-free SPSC ring
//! ([`rtrb`]): a push is a few atomic loads and one store, never allocates, never blocks. The
//! recorder thread also publishes each cycle's [`CycleRecord`] on the `cycle` pub/sub service
//! (the supervisor's and any monitor's feed), so a subscriber that joins or leaves mid-run costs
//! the hard thread nothing: the publisher and its connections live here. In
//! realtime a full ring drops the cycle's row and counts it (`records_dropped`); lockstep has no
//! deadline, so there the hard thread waits for room instead and nothing is lost. The recorder
//! thread appends each row to trajectory.csv, keeps the run's figures incrementally
//! ([`MetricsAccumulator`], counts, the first handovers), flushes the rows and rewrites
//! plant.json once a second — so memory stays fixed however long the run and a SIGKILL of the
//! plant loses at most the last second.

use crate::recording::Recording;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_cycle::{MetricsAccumulator, Rig};
use torqueloop_proto::{cycle_flags, ipc, CycleRecord};
use torqueloop_report::artifacts::{
    write_json_atomic, Allocations, CsvAppender, PlantFile, TrajectoryRow, UncontrolledSpan,
    PLANT_JSON, TRAJECTORY_CSV,
};
use torqueloop_report::parts::{Deleted, PartPolicy, Retention, WriteLoss};
use torqueloop_report::ReportError;

/// The recording's subscriptions: controller statuses and swap notices.
type Feeds = (
    ipc::Subscriber<torqueloop_proto::ControllerStatus>,
    ipc::Subscriber<torqueloop_proto::SwapNotice>,
);

/// Rows the ring holds: 20 s at 400 Hz, so a recorder stalled by a slow disk for seconds
/// loses nothing.
pub const RING_ROWS: usize = 8192;
/// Rows the recorder takes from the ring between two drains of its status and notice
/// subscribers: far below their buffer (`services::LOG_BUFFER`), so a recorder busy with a full
/// ring still takes every status.
const FEED_BATCH: usize = 1024;
// The statuses may run a full ring and a batch ahead of the rows taken: their buffer must hold
// that many.
const _: () = assert!(RING_ROWS + FEED_BATCH < torqueloop_proto::services::LOG_BUFFER);
/// Whether cycle `row`'s θ̂ is left to its law's status: a command was applied and its source
/// publishes statuses (`newest_status`: the newest status seen per source), which carry it. A
/// held or safe-torque cycle keeps the θ̂ it holds, and so does a law without statuses.
fn estimate_in_status(row: &Recorded, newest_status: &std::collections::HashMap<u32, u64>) -> bool {
    row.record.flags & cycle_flags::APPLIED != 0
        && row
            .applied_source
            .is_some_and(|s| newest_status.contains_key(&s))
}

/// The furthest a status can lead the row being written: a full ring and a batch.
const MAX_LEAD: u64 = (RING_ROWS + FEED_BATCH) as u64;

/// Controller statuses waiting for their cycle to be written, in arrival order, bounded.
struct StatusQueue {
    queue: std::collections::VecDeque<torqueloop_proto::ControllerStatus>,
}

impl StatusQueue {
    fn with_capacity(capacity: usize) -> Self {
        Self {
            queue: std::collections::VecDeque::with_capacity(capacity),
        }
    }

    /// Queues `s`; when the queue is full, gives back the oldest to write now (so it never
    /// grows past its capacity).
    fn push(
        &mut self,
        s: torqueloop_proto::ControllerStatus,
    ) -> Option<torqueloop_proto::ControllerStatus> {
        let oldest = (self.queue.len() == self.queue.capacity())
            .then(|| self.queue.pop_front())
            .flatten();
        self.queue.push_back(s);
        oldest
    }

    /// The oldest status if it answers `seq` or an earlier sample, or if it claims a sample
    /// further ahead than a status can lead the rows ([`MAX_LEAD`]: a foreign or damaged
    /// publisher's), which would otherwise hold back every status behind it.
    fn pop_through(&mut self, seq: u64) -> Option<torqueloop_proto::ControllerStatus> {
        let front = self.queue.front()?.seq;
        if front <= seq || front > seq.saturating_add(MAX_LEAD) {
            self.queue.pop_front()
        } else {
            None
        }
    }
}

/// How long a stopping recorder waits for the status of the loop's last cycle.
const STATUS_TAIL_WAIT: Duration = Duration::from_millis(500);
/// How often the recorder flushes rows and rewrites plant.json.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// One cycle as the hard thread hands it over (plain data, copied into the ring): the plant
/// driver's outcome of the cycle.
pub type Recorded = torqueloop_cycle::driver::PlantOutcome;

/// Counters only the hard thread knows, read by the recorder for plant.json.
#[derive(Debug, Default)]
pub struct HardCounters {
    /// Wake-ups more than one period late.
    pub overruns: AtomicU64,
    /// Samples or records that could not be sent.
    pub publish_failures: AtomicU64,
    /// Rows dropped because the ring was full (realtime only).
    pub records_dropped: AtomicU64,
    /// Set by the hard thread when the run stopped on a signal.
    pub interrupted: AtomicBool,
    /// Lockstep samples sent again because their answer was slow.
    pub sample_resends: AtomicU64,
}

impl HardCounters {
    /// Publishes the loop's counters (a few relaxed stores; plant.json reads them).
    pub fn store(&self, counts: &torqueloop_cycle::driver::LoopCounts) {
        self.overruns.store(counts.overruns, Ordering::Relaxed);
        self.publish_failures
            .store(counts.publish_failures, Ordering::Relaxed);
        self.sample_resends
            .store(counts.sample_resends, Ordering::Relaxed);
    }
}

/// The hard thread's end of the ring.
pub struct RecordSender {
    producer: rtrb::Producer<Recorded>,
    counters: Arc<HardCounters>,
    wait_for_room: bool,
}

impl RecordSender {
    /// Hands over one cycle. Realtime: never waits (a full ring drops the row, counted).
    /// Lockstep: waits for room, yielding.
    ///
    /// Cost: one atomic load of the reader's index, a copy of ~300 bytes and one release store;
    /// no allocation, no lock, no system call (lockstep's wait yields only when the ring is
    /// full).
    pub fn send(&mut self, row: Recorded) {
        let mut row = row;
        loop {
            if self.producer.is_abandoned() {
                // The recorder stopped (it said why): the loop goes on, the rows are lost.
                self.counters
                    .records_dropped
                    .fetch_add(1, Ordering::Relaxed);
                return;
            }
            match self.producer.push(row) {
                Ok(()) => return,
                Err(rtrb::PushError::Full(back)) if self.wait_for_room => {
                    row = back;
                    std::thread::yield_now();
                }
                Err(rtrb::PushError::Full(_)) => {
                    self.counters
                        .records_dropped
                        .fetch_add(1, Ordering::Relaxed);
                    return;
                }
            }
        }
    }

    /// The counters the hard thread updates.
    pub fn counters(&self) -> &HardCounters {
        &self.counters
    }

    /// The same, shared.
    pub fn counters_arc(&self) -> &Arc<HardCounters> {
        &self.counters
    }
}

/// What the recorder knows of the run: the summary without the hard thread's final words.
pub struct Recorder {
    fan_out_failures: u64,
    consumer: rtrb::Consumer<Recorded>,
    counters: Arc<HardCounters>,
    trajectory: Option<CsvAppender<TrajectoryRow>>,
    out: Option<PathBuf>,
    summary: PlantFile,
    metrics: MetricsAccumulator,
    variant: String,
    period_s: f64,
    started: Instant,
    recording: Option<Recording>,
    /// A bound plant's foreign writers, as its trust thread names them.
    foreign: Option<Arc<std::sync::Mutex<crate::trust::ForeignLog>>>,
    /// The refusal reasons seen during the open period without control.
    span_rejected: u32,
    /// Whether the last cycle taken had no valid command (a period without control is open).
    in_span: bool,
    /// The source and law (wire id) of the last applied command.
    last_applied: Option<(u32, u32)>,
    /// The first seq of the open period without control.
    span_start: u64,
    /// plant.json rewrites the disk refused, and whether the last one was.
    summary_loss: WriteLoss,
    summary_refused: bool,
}

/// Puts `loss` of `file` in `lost` if anything was lost.
fn note_loss(
    lost: &mut std::collections::BTreeMap<String, WriteLoss>,
    file: &str,
    loss: &WriteLoss,
) {
    if !loss.is_empty() {
        lost.insert(file.to_owned(), loss.clone());
    }
}

/// A run that ends at safe torque after at least this long without a valid command ended
/// without control (`PlantFile::ended_in_control`).
pub const LOST_CONTROL_S: f64 = 0.1;

/// The two ends: the sender for the hard thread, the recorder for its own thread.
pub fn channel(
    cfg: &torqueloop_config::Config,
    rig: &Rig,
    out: Option<&Path>,
    lockstep: bool,
) -> Result<(RecordSender, Recorder), ReportError> {
    channel_recording(cfg, rig, out, None, lockstep)
}

/// [`channel`], also writing the MCAP recording to `record` (see [`crate::recording::path_of`]).
pub fn channel_recording(
    cfg: &torqueloop_config::Config,
    rig: &Rig,
    out: Option<&Path>,
    record: Option<&Path>,
    lockstep: bool,
) -> Result<(RecordSender, Recorder), ReportError> {
    let (producer, consumer) = rtrb::RingBuffer::new(RING_ROWS);
    let counters = Arc::new(HardCounters::default());
    let trajectory = out
        .map(|dir| {
            CsvAppender::growing(
                &dir.join(TRAJECTORY_CSV),
                PartPolicy::of(&cfg.record),
                Retention::of(&cfg.record, torqueloop_report::parts::run_families(dir)),
            )
        })
        .transpose()?;
    let recording = record
        .map(|path| {
            Recording::create(path, cfg, rig, lockstep).map_err(|e| ReportError::Io {
                path: path.display().to_string(),
                source: std::io::Error::other(e.to_string()),
            })
        })
        .transpose()?;
    let variant = cfg.controller.variant.id().to_owned();
    let metrics = MetricsAccumulator::new(rig.torque_limit(), &cfg.metrics);
    let summary = PlantFile {
        complete: false,
        mode: if lockstep { "lockstep" } else { "realtime" }.into(),
        metrics: metrics.metrics(&variant, cfg.r#loop.period_s),
        deadline_misses: 0,
        rejected_commands: 0,
        impostor_commands: 0,
        standby_commands: 0,
        handovers: Vec::new(),
        handovers_not_listed: 0,
        final_source: cfg.ipc.active_source,
        safe_torque_cycles: 0,
        held_cycles: 0,
        overruns: 0,
        final_tau: vec![0.0; rig.dof()],
        cycles_per_s: 0.0,
        interrupted: false,
        publish_failures: 0,
        records_dropped: 0,
        sample_resends: 0,
        loop_allocations: Allocations::default(),
        heap_live_bytes: 0,
        recording: record.map(|p| p.display().to_string()),
        recording_bytes: 0,
        recording_error: None,
        unbound_commands: 0,
        foreign_writers: Vec::new(),
        bound: false,
        uncontrolled: Vec::with_capacity(PlantFile::MAX_UNCONTROLLED),
        uncontrolled_not_listed: 0,
        uncontrolled_periods: 0,
        uncontrolled_cycles: 0,
        ended_in_control: false,
        sources: Vec::with_capacity(PlantFile::MAX_SOURCES + 1),
        final_variant: None,
        law_changes: Vec::new(),
        law_changes_not_listed: 0,
        lost_writes: Default::default(),
        retention_deleted: Default::default(),
    };
    Ok((
        RecordSender {
            producer,
            counters: counters.clone(),
            wait_for_room: lockstep,
        },
        Recorder {
            fan_out_failures: 0,
            consumer,
            counters,
            trajectory,
            out: out.map(Path::to_path_buf),
            summary,
            metrics,
            variant,
            period_s: cfg.r#loop.period_s,
            started: Instant::now(),
            recording,
            foreign: None,
            span_rejected: 0,
            in_span: false,
            last_applied: None,
            span_start: 0,
            summary_loss: WriteLoss::default(),
            summary_refused: false,
        },
    ))
}

/// Why a period without control happened, from the refusal reasons of its cycles.
fn uncontrolled_cause(rejected: u32) -> String {
    if rejected == 0 {
        "no command from the active source".into()
    } else {
        format!(
            "commands refused: {}",
            torqueloop_proto::RejectReasons::from(rejected)
        )
    }
}

impl Recorder {
    /// Streams rows until the hard thread drops its sender, then returns the summary so far
    /// (`complete: false`; [`Recorder::finish`] completes it).
    pub fn run(self) -> Result<Self, ReportError> {
        self.run_publishing(None)
    }

    /// [`Recorder::run`], also publishing every record on `instance`'s `cycle` service from
    /// this thread: the publisher is created here first and `ready` says whether it could be.
    pub fn run_publishing(
        self,
        fan_out: Option<(String, std::sync::mpsc::SyncSender<Result<(), String>>)>,
    ) -> Result<Self, ReportError> {
        // Kept for the whole run, on this thread (iceoryx2 ports are not `Send`).
        let mut _node = None;
        let mut publisher = None;
        let mut feeds = None;
        if let Some((instance, ready)) = fan_out {
            let opened = ipc::node(&instance, "torqueloop-plant-records")
                .map_err(|e| e.to_string())
                .and_then(|node| {
                    let service = ipc::cycle(&node, &instance).map_err(|e| e.to_string())?;
                    let publisher = service.publisher_builder().create().map_err(|e| {
                        format!(
                            "cannot publish cycle records on instance `{instance}`: its one publisher slot is held by {} ({e:?}); stop that process, or give this plant another ipc.instance",
                            ipc::publisher_holders(&service, &instance).join(", ")
                        )
                    })?;
                    Ok((node, publisher))
                });
            match opened {
                Ok((node, p)) => {
                    publisher = Some(p);
                    // A recording also takes every controller's status and every notice
                    // (fan-out services: a subscriber more costs the loop nothing), subscribed
                    // before the loop starts so that the first statuses are not lost.
                    if self.recording.is_some() {
                        feeds = Self::subscribe_feeds(&node, &instance);
                    }
                    _node = Some(node);
                    let _ = ready.send(Ok(()));
                }
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return Ok(self);
                }
            }
        }
        self.stream(publisher.as_ref(), feeds.as_ref())
            .inspect_err(|e| {
                torqueloop_rt::say!(
                    "plant: the recorder stopped: {e}; the loop goes on without its files"
                );
            })
    }

    fn subscribe_feeds(node: &iceoryx2::node::Node<ipc::Service>, instance: &str) -> Option<Feeds> {
        let opened = ipc::status(node, instance)
            .and_then(|s| ipc::subscriber(&s))
            .and_then(|status| {
                let notices = ipc::subscriber(&ipc::swap_events(node, instance)?)?;
                Ok((status, notices))
            });
        opened
            .inspect_err(|e| {
                torqueloop_rt::say!(
                    "plant: the recording gets no controller status or notices: {e}"
                )
            })
            .ok()
    }

    fn stream(
        mut self,
        fan_out: Option<&ipc::Publisher<CycleRecord>>,
        feeds: Option<&Feeds>,
    ) -> Result<Self, ReportError> {
        let mut next_flush = Instant::now() + FLUSH_EVERY;
        // plant.json is written at the loop's first cycle, not a second later: the launcher
        // tells a loop that ran from one that never began by it, and a lockstep run can hand
        // over and stop its first controller within that second.
        let mut began = false;
        // The last cycle taken, and the newest status seen of the source applied on it.
        let mut last_cycle: Option<(u64, u32)> = None;
        let mut newest_status = std::collections::HashMap::<u32, u64>::new();
        // Statuses wait here until the recorder has written their cycle, so that a cycle's
        // messages lie side by side in the file (where the compressor finds what they share)
        // and a reader meets a status after its sample, as it happened. Allocated once: it
        // holds at most what the subscriber buffers.
        let mut pending = StatusQueue::with_capacity(torqueloop_proto::services::LOG_BUFFER);
        let drain_feeds = |this: &mut Self,
                           newest: &mut std::collections::HashMap<u32, u64>,
                           pending: &mut StatusQueue| {
            if let Some((status, notices)) = feeds {
                while let Ok(Some(s)) = status.receive() {
                    let s = *s;
                    newest.insert(s.source_id, s.seq);
                    if let Some(oldest) = pending.push(s) {
                        this.recorded(|r| r.status(&oldest));
                    }
                }
                while let Ok(Some(n)) = notices.receive() {
                    let n = *n;
                    this.recorded(|r| r.notice(&n));
                }
            }
        };
        loop {
            let abandoned = self.consumer.is_abandoned();
            // The statuses wait in a subscriber buffer of `services::LOG_BUFFER` that drops its
            // oldest when full: drain it between batches of rows, never only once the ring is
            // empty (a lockstep plant that keeps the ring full would keep it from emptying, and
            // the recording would lose statuses the replay compares against).
            let mut batch = 0;
            while let Ok(row) = self.consumer.pop() {
                last_cycle = Some((row.record.seq, row.record.active_source));
                let law_has_status = estimate_in_status(&row, &newest_status);
                self.take(&row, law_has_status, fan_out)?;
                self.release(&mut pending, row.record.seq);
                if !began {
                    began = true;
                    self.checkpoint()?;
                }
                batch += 1;
                if batch == FEED_BATCH {
                    batch = 0;
                    drain_feeds(&mut self, &mut newest_status, &mut pending);
                }
            }
            drain_feeds(&mut self, &mut newest_status, &mut pending);
            if let Some((seq, _)) = last_cycle {
                self.release(&mut pending, seq);
            }
            if abandoned && self.consumer.is_empty() {
                // The controllers publish their statuses from a thread of their own, a moment
                // after the commands: wait (briefly) for the status of the last cycle, so a
                // recording ends with every step the loop took.
                let give_up = Instant::now() + STATUS_TAIL_WAIT;
                while let (Some((seq, source)), true) = (last_cycle, feeds.is_some()) {
                    if newest_status.get(&source).is_some_and(|&s| s >= seq)
                        || Instant::now() > give_up
                    {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                    drain_feeds(&mut self, &mut newest_status, &mut pending);
                }
                self.release(&mut pending, u64::MAX);
                break;
            }
            if Instant::now() >= next_flush {
                self.checkpoint()?;
                next_flush += FLUSH_EVERY;
                if next_flush < Instant::now() {
                    next_flush = Instant::now() + FLUSH_EVERY;
                }
            }
            // Drained: sleep whether or not there was work, so the recorder wakes in batches
            // (~500 times a second) instead of staying runnable beside two spinning hard
            // threads; the ring holds 8192 rows, 50 ms of the fastest lockstep run.
            std::thread::sleep(Duration::from_millis(2));
        }
        self.refresh();
        Ok(self)
    }

    /// Writes the statuses of `pending` whose cycle (`seq` and before) has been written.
    fn release(&mut self, pending: &mut StatusQueue, seq: u64) {
        while let Some(s) = pending.pop_through(seq) {
            self.recorded(|r| r.status(&s));
        }
    }

    /// Writes to the recording; a failure (a full disk) ends the recording, said once and in
    /// plant.json, and the run goes on.
    fn recorded(
        &mut self,
        write: impl FnOnce(&mut Recording) -> Result<(), torqueloop_record::RecordError>,
    ) {
        if let Some(r) = &mut self.recording {
            if let Err(e) = write(r) {
                torqueloop_rt::say!(
                    "plant: the recording stopped: {e}; the run goes on without it"
                );
                self.summary.recording_bytes = r.bytes_written();
                self.summary.recording_error = Some(e.to_string());
                self.recording = None;
            }
        }
    }

    /// One row: fanned out, recorded (`law_has_status`: its applied source publishes statuses,
    /// which the recording holds), summed into plant.json's figures.
    fn take(
        &mut self,
        row: &Recorded,
        law_has_status: bool,
        fan_out: Option<&ipc::Publisher<CycleRecord>>,
    ) -> Result<(), ReportError> {
        if let Some(p) = fan_out {
            self.fan_out_failures += u64::from(!ipc::publish(p, row.record));
        }
        self.recorded(|r| r.cycle(row, law_has_status));
        self.metrics.push(&row.sample);
        let s = &mut self.summary;
        let r = &row.record;
        s.deadline_misses += u64::from(r.flags & cycle_flags::DEADLINE_MISSED != 0);
        s.safe_torque_cycles += u64::from(r.flags & cycle_flags::SAFE_TORQUE != 0);
        s.held_cycles += u64::from(r.flags & cycle_flags::HELD != 0);
        s.rejected_commands += u64::from(r.rejected_count);
        s.impostor_commands += u64::from(row.impostor_count);
        s.unbound_commands += u64::from(row.unbound_count);
        s.standby_commands += u64::from(r.standby_commands);
        // Who drove the arm with which law, and whose commands were refused.
        if let Some(source) = row.applied_source {
            s.tally(Some(source)).applied += 1;
            if self.last_applied != Some((source, r.variant)) {
                self.last_applied = Some((source, r.variant));
                let law = torqueloop_control::Variant::wire_name(r.variant).unwrap_or("?");
                s.law_change(r.seq, source, law);
            }
        }
        for &(source, n) in &row.refused_by {
            if n > 0 {
                let key = (source != crate::collect::OTHER_SOURCES).then_some(source);
                s.tally(key).refused += u64::from(n);
            }
        }
        // Periods without control, one entry each, the open one updated in place.
        let applied = r.flags & cycle_flags::APPLIED != 0;
        if applied {
            if let Some(u) = s.uncontrolled.last_mut().filter(|u| u.open) {
                u.open = false;
            }
            self.in_span = false;
        } else {
            if !self.in_span {
                self.in_span = true;
                self.span_start = r.seq;
                self.span_rejected = 0;
                // A bounded list that keeps what matters on a long run: when it is full the
                // shortest period listed gives way (counted), so the longest outages and the
                // latest period stay listed, in seq order.
                if s.uncontrolled.len() >= PlantFile::MAX_UNCONTROLLED {
                    let shortest = (0..s.uncontrolled.len())
                        .min_by_key(|&i| {
                            let u = &s.uncontrolled[i];
                            u.to_seq - u.from_seq
                        })
                        .unwrap_or(0);
                    s.uncontrolled.remove(shortest);
                    s.uncontrolled_not_listed += 1;
                }
                s.uncontrolled.push(UncontrolledSpan {
                    from_seq: r.seq,
                    to_seq: r.seq,
                    held_cycles: 0,
                    safe_torque_cycles: 0,
                    cause: uncontrolled_cause(0),
                    open: true,
                });
                s.uncontrolled_periods += 1;
            }
            s.uncontrolled_cycles += 1;
            if let Some(u) = s.uncontrolled.last_mut().filter(|u| u.open) {
                u.to_seq = r.seq;
                u.held_cycles += u64::from(r.flags & cycle_flags::HELD != 0);
                u.safe_torque_cycles += u64::from(r.flags & cycle_flags::SAFE_TORQUE != 0);
                if self.span_rejected | r.rejected != self.span_rejected {
                    self.span_rejected |= r.rejected;
                    u.cause = uncontrolled_cause(self.span_rejected);
                }
            }
        }
        // A few late commands on a loaded host are held over (the board's hold) or even reach
        // safe torque for a cycle or two; the run ended without control when it ended at safe
        // torque inside a period without control of at least [`LOST_CONTROL_S`].
        let span_cycles = if self.in_span {
            r.seq.saturating_sub(self.span_start) + 1
        } else {
            0
        };
        s.ended_in_control = !(r.flags & cycle_flags::SAFE_TORQUE != 0
            && span_cycles as f64 * self.period_s >= LOST_CONTROL_S);
        s.final_source = r.active_source;
        for e in row.refused_plan.iter().chain(&row.event) {
            if s.handovers.len() < PlantFile::MAX_HANDOVERS {
                s.handovers.push(e.to_row());
            } else {
                s.handovers_not_listed += 1;
            }
        }
        if let Some(w) = &mut self.trajectory {
            w.write(&row.sample, row.sample.t)?;
        }
        Ok(())
    }

    /// Makes plant.json name the foreign writers that `log` collects (a bound plant).
    pub fn bind(&mut self, log: Arc<std::sync::Mutex<crate::trust::ForeignLog>>) {
        self.summary.bound = true;
        self.foreign = Some(log);
    }

    fn refresh(&mut self) {
        if let Some(log) = &self.foreign {
            let log = log.lock().unwrap_or_else(|e| e.into_inner());
            if log.listed.len() != self.summary.foreign_writers.len() {
                self.summary.foreign_writers = log.listed.clone();
            }
        }
        let c = &self.counters;
        let s = &mut self.summary;
        s.metrics = self.metrics.metrics(&self.variant, self.period_s);
        s.overruns = c.overruns.load(Ordering::Relaxed);
        s.publish_failures = c.publish_failures.load(Ordering::Relaxed) + self.fan_out_failures;
        s.records_dropped = c.records_dropped.load(Ordering::Relaxed);
        s.sample_resends = c.sample_resends.load(Ordering::Relaxed);
        s.interrupted = c.interrupted.load(Ordering::Relaxed);
        s.heap_live_bytes = torqueloop_rt::live_heap_bytes();
        let mut deleted = Deleted::default();
        if let Some(w) = &self.trajectory {
            note_loss(&mut s.lost_writes, TRAJECTORY_CSV, w.loss());
            deleted.parts += w.deleted().parts;
            deleted.bytes += w.deleted().bytes;
        }
        if let Some(r) = &self.recording {
            s.recording_bytes = r.bytes_written();
            note_loss(&mut s.lost_writes, crate::recording::RUN_MCAP, r.loss());
            deleted.parts += r.deleted().parts;
            deleted.bytes += r.deleted().bytes;
        }
        note_loss(&mut s.lost_writes, PLANT_JSON, &self.summary_loss);
        s.retention_deleted = deleted;
        let wall_s = self.started.elapsed().as_secs_f64();
        s.cycles_per_s = if wall_s > 0.0 {
            s.metrics.cycles as f64 / wall_s
        } else {
            0.0
        };
    }

    /// Flushes the rows and rewrites plant.json (`complete: false`). A rewrite the disk
    /// refuses is counted (`lost_writes["plant.json"]`) and tried again a second later.
    fn checkpoint(&mut self) -> Result<(), ReportError> {
        self.recorded(Recording::flush);
        if let Some(w) = &mut self.trajectory {
            w.flush();
        }
        self.refresh();
        if let Some(dir) = &self.out {
            if let Err(e) = write_json_atomic(&dir.join(PLANT_JSON), &self.summary) {
                let t = self.summary.metrics.cycles as f64 * self.period_s;
                let loss = &mut self.summary_loss;
                if !self.summary_refused {
                    loss.episodes += 1;
                }
                loss.add(1, 0, t, t);
                loss.last_error = Some(e.to_string());
                self.summary_refused = true;
            } else {
                self.summary_refused = false;
            }
        }
        Ok(())
    }

    /// Flushes the rows and leaves plant.json as of now, not complete: the run failed.
    pub fn abandon(mut self) -> Result<(), ReportError> {
        self.checkpoint()
    }

    /// Restarts the wall clock behind `cycles_per_s` (at the loop's first tick).
    pub fn restart_clock(&mut self) {
        self.started = Instant::now();
    }

    /// The hard thread's final words: drives at `final_tau`, its loop allocations. Flushes
    /// everything and writes the complete plant.json.
    pub fn finish(
        mut self,
        final_tau: &[f64],
        loop_allocations: Allocations,
    ) -> Result<PlantFile, ReportError> {
        self.recorded(Recording::finish);
        self.refresh();
        self.summary.final_tau = final_tau.to_vec();
        self.summary.loop_allocations = loop_allocations;
        self.summary.complete = true;
        if let Some(w) = &mut self.trajectory {
            w.flush();
        }
        self.refresh();
        if let Some(dir) = &self.out {
            write_json_atomic(&dir.join(PLANT_JSON), &self.summary)?;
        }
        Ok(self.summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_cycle::CycleSample;
    use torqueloop_proto::SensorSample;

    fn row(seq: u64, flags: u32) -> Recorded {
        Recorded {
            record: CycleRecord {
                seq,
                flags,
                rejected_count: 1,
                active_source: 1,
                ..Default::default()
            },
            sample: {
                let mut s = CycleSample::zero(2, 7);
                s.seq = seq;
                s.t = seq as f64 * 0.0025;
                s.error[0] = 0.1;
                s.u[..2].copy_from_slice(&[1.0, 2.0]);
                s.tau[..2].copy_from_slice(&[1.0, 2.0]);
                s
            },
            sensor: SensorSample {
                seq,
                ..Default::default()
            },
            commands: [None; 2],
            applied_source: None,
            impostor_count: 0,
            unbound_count: 0,
            refused_by: [(crate::collect::OTHER_SOURCES, 0); crate::collect::REFUSED_SLOTS],
            event: None,
            refused_plan: None,
        }
    }

    fn cfg() -> torqueloop_config::Config {
        torqueloop_config::Config::load_or_builtin(None, &[]).unwrap()
    }

    fn rig() -> Rig {
        Rig::of(&cfg()).unwrap()
    }

    fn status(source_id: u32, seq: u64) -> torqueloop_proto::ControllerStatus {
        torqueloop_proto::ControllerStatus {
            source_id,
            seq,
            ..Default::default()
        }
    }

    #[test]
    fn a_status_waits_for_its_cycle_and_none_blocks_the_queue_or_outgrows_it() {
        let mut q = StatusQueue::with_capacity(4);
        assert!(q.push(status(1, 10)).is_none());
        assert!(q.push(status(2, 10)).is_none());
        assert!(q.push(status(1, 11)).is_none());
        // Cycle 9 written: nothing answers it yet.
        assert!(q.pop_through(9).is_none());
        // Cycle 10: both sources' statuses of 10, in arrival order; 11 waits.
        let through_10: Vec<_> = std::iter::from_fn(|| q.pop_through(10))
            .map(|s| (s.source_id, s.seq))
            .collect();
        assert_eq!(through_10, [(1, 10), (2, 10)]);
        // A status claiming a sample beyond any lead is not held: behind it, 12 and 13 would
        // otherwise wait for good.
        assert!(q.push(status(3, 10 + MAX_LEAD + 100)).is_none());
        assert!(q.push(status(1, 12)).is_none());
        assert!(q.push(status(1, 13)).is_none());
        let through_11: Vec<_> = std::iter::from_fn(|| q.pop_through(11))
            .map(|s| s.seq)
            .collect();
        assert_eq!(through_11, [11, 10 + MAX_LEAD + 100]);
        // Full: the oldest comes back to be written now, and the queue never grows.
        let cap = q.queue.capacity();
        let mut evicted = Vec::new();
        for k in 0..cap as u64 {
            evicted.extend(q.push(status(1, 14 + k)).map(|s| s.seq));
        }
        assert_eq!(evicted, [12, 13]);
        assert_eq!(q.queue.capacity(), cap);
    }

    /// The ring holds 8,192 rows: each row's size is what the loop copies every cycle and
    /// what the ring keeps warm. A command rides in it without its θ̂ (104 bytes, not 816).
    /// The row holds the cycle's record and its sample at the wire's capacity (8 joints, 88
    /// parameters): 3.1 KB, 25 MB of ring.
    #[test]
    fn a_ring_row_carries_its_commands_without_their_estimates() {
        let row = std::mem::size_of::<Recorded>();
        assert!(row <= 3200, "a ring row is {row} bytes");
        let commands = std::mem::size_of::<[Option<torqueloop_proto::KeptCommand>; 2]>();
        assert!(
            commands <= 2 * 112,
            "its two commands take {commands} bytes"
        );
    }

    #[test]
    fn the_applied_command_is_its_cycle_and_every_other_command_is_on_its_sources_channel() {
        use torqueloop_proto::KeptCommand;
        let dir = std::env::temp_dir().join(format!("torqueloop-rec-cmds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let command = |source_id, u: [f64; 2]| KeptCommand {
            source_id,
            seq: 7,
            dof: 2,
            u: torqueloop_proto::padded(&u),
            ..Default::default()
        };
        // The active source's command applied, a standby's collected beside it.
        let mut cycle = Recorded {
            commands: [Some(command(1, [1.0, 2.0])), Some(command(2, [3.0, 4.0]))],
            applied_source: Some(1),
            ..row(7, cycle_flags::APPLIED)
        };
        cycle.record.dof = 2;
        cycle.record.params = 7;
        cycle.record.u = torqueloop_proto::padded(&[1.0, 2.0]);
        cycle.record.theta_hat = torqueloop_proto::padded(&[0.5; 7]);
        let mut rec = Recording::create(&path, &cfg(), &rig(), true).unwrap();
        rec.cycle(&cycle, true).unwrap();
        // The same cycle, its law without statuses: the cycle keeps θ̂.
        cycle.record.seq = 8;
        rec.cycle(&cycle, false).unwrap();
        rec.finish().unwrap();
        let messages: Vec<_> = torqueloop_record::RecordingReader::open(&path)
            .unwrap()
            .filter(|m| m.topic() != torqueloop_record::LATENCY_TOPIC)
            .collect();
        let topics: Vec<&str> = messages.iter().map(|m| m.topic()).collect();
        assert_eq!(
            topics,
            [
                "/sensor",
                "/source/2/command",
                "/cycle",
                "/sensor",
                "/source/2/command",
                "/cycle"
            ]
        );
        let standby: torqueloop_record::CommandMsg = messages[1].decode().unwrap();
        assert_eq!(
            (standby.source_id, standby.u.as_slice()),
            (2, &[3.0, 4.0][..])
        );
        let cycles: Vec<torqueloop_record::CycleMsg> = [&messages[2], &messages[5]]
            .iter()
            .map(|m| m.decode().unwrap())
            .collect();
        assert_eq!(cycles[0].u, [1.0, 2.0]);
        assert_eq!(cycles[0].active_source, 1);
        assert!(cycles[0].theta_hat.is_empty(), "in the law's status");
        assert_eq!(cycles[1].theta_hat, [0.5; 7]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cycles_estimate_is_left_to_the_status_only_when_its_applied_law_publishes_them() {
        let with_status: std::collections::HashMap<u32, u64> = [(1, 5)].into();
        let applied = |source: Option<u32>| Recorded {
            applied_source: source,
            ..row(5, cycle_flags::APPLIED)
        };
        assert!(estimate_in_status(&applied(Some(1)), &with_status));
        // An external law that publishes no status: the cycle is where θ̂ is recorded.
        assert!(!estimate_in_status(&applied(Some(2)), &with_status));
        // Held and safe-torque cycles keep the θ̂ they hold, whoever is active.
        let held = Recorded {
            applied_source: None,
            ..row(5, cycle_flags::HELD)
        };
        assert!(!estimate_in_status(&held, &with_status));
        assert!(!estimate_in_status(
            &row(5, cycle_flags::SAFE_TORQUE),
            &with_status
        ));
    }

    /// The complete summary a lockstep recorder makes of `rows`.
    fn summary_of(rows: Vec<Recorded>) -> PlantFile {
        let (mut tx, rx) = channel(&cfg(), &rig(), None, true).unwrap();
        let recorder = std::thread::spawn(move || rx.run());
        for r in rows {
            tx.send(r);
        }
        drop(tx);
        recorder
            .join()
            .unwrap()
            .unwrap()
            .finish(&[0.0; 2], Allocations::default())
            .unwrap()
    }

    #[test]
    fn a_stopped_recorder_never_blocks_even_a_lockstep_loop() {
        let (mut tx, rx) = channel(&cfg(), &rig(), None, true).unwrap();
        drop(rx);
        for k in 0..(2 * RING_ROWS as u64) {
            tx.send(row(k, cycle_flags::APPLIED));
        }
        assert_eq!(
            tx.counters().records_dropped.load(Ordering::Relaxed),
            2 * RING_ROWS as u64
        );
    }

    #[test]
    fn every_period_without_control_is_listed_with_its_seqs_and_cause_and_an_open_one_at_the_end() {
        let held = cycle_flags::HELD | cycle_flags::DEADLINE_MISSED;
        let safe = cycle_flags::SAFE_TORQUE | cycle_flags::DEADLINE_MISSED;
        let mut rows = Vec::new();
        // The last period lasts 0.1 s (40 cycles at 2.5 ms): the run ended without control.
        for k in 0..60u64 {
            let mut r = match k {
                3..=5 => row(k, held),
                6..=7 => row(k, safe),
                20 => row(k, held),
                21..=59 => row(k, safe),
                _ => row(k, cycle_flags::APPLIED),
            };
            r.record.rejected = if (20..=59).contains(&k) {
                torqueloop_proto::reject_reason::UNBOUND
            } else {
                0
            };
            rows.push(r);
        }
        let s = summary_of(rows);
        assert_eq!(s.uncontrolled.len(), 2, "{:?}", s.uncontrolled);
        let first = &s.uncontrolled[0];
        assert_eq!((first.from_seq, first.to_seq), (3, 7));
        assert_eq!((first.held_cycles, first.safe_torque_cycles), (3, 2));
        assert_eq!(first.cause, "no command from the active source");
        assert!(!first.open);
        let last = &s.uncontrolled[1];
        assert_eq!((last.from_seq, last.to_seq, last.open), (20, 59, true));
        assert_eq!((last.held_cycles, last.safe_torque_cycles), (1, 39));
        assert_eq!(last.cause, "commands refused: unbound");
        assert!(
            !s.ended_in_control,
            "the run ended inside a period without control"
        );
    }

    #[test]
    fn a_long_run_lists_its_longest_periods_without_control_and_counts_them_all() {
        let held = cycle_flags::HELD | cycle_flags::DEADLINE_MISSED;
        // 300 one-cycle misses, one 10-cycle outage among them, then more misses.
        let mut rows = Vec::new();
        for i in 0..300u64 {
            let len = if i == 100 { 10 } else { 1 };
            for _ in 0..len {
                rows.push(row(rows.len() as u64, held));
            }
            rows.push(row(rows.len() as u64, cycle_flags::APPLIED));
        }
        let s = summary_of(rows);
        assert_eq!(s.uncontrolled.len(), PlantFile::MAX_UNCONTROLLED);
        assert_eq!(s.uncontrolled_periods, 300);
        assert_eq!(s.uncontrolled_cycles, 309);
        assert_eq!(
            s.uncontrolled_not_listed,
            300 - PlantFile::MAX_UNCONTROLLED as u64
        );
        assert!(
            s.uncontrolled.iter().any(|u| u.to_seq - u.from_seq == 9),
            "the long outage stays listed"
        );
        assert!(
            s.uncontrolled
                .windows(2)
                .all(|w| w[0].from_seq < w[1].from_seq),
            "in seq order"
        );
        assert!(s.ended_in_control);
    }

    #[test]
    fn a_full_realtime_ring_drops_and_counts_and_never_blocks() {
        let (mut tx, rx) = channel(&cfg(), &rig(), None, false).unwrap();
        for k in 0..(RING_ROWS as u64 + 10) {
            tx.send(row(k, cycle_flags::APPLIED));
        }
        assert_eq!(tx.counters().records_dropped.load(Ordering::Relaxed), 10);
        drop(tx);
        let summary = rx
            .run()
            .unwrap()
            .finish(&[0.0; 2], Allocations::default())
            .unwrap();
        assert_eq!(summary.metrics.cycles, RING_ROWS as u64);
        assert_eq!(summary.records_dropped, 10);
        assert_eq!(summary.rejected_commands, RING_ROWS as u64);
    }

    #[test]
    fn lockstep_waits_for_the_recorder_and_the_files_hold_every_row_as_it_goes() {
        let dir = std::env::temp_dir().join(format!("torqueloop-recorder-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (mut tx, rx) = channel(&cfg(), &rig(), Some(&dir), true).unwrap();
        let recorder = std::thread::spawn(move || rx.run());
        let n = 3 * RING_ROWS as u64;
        for k in 0..n {
            let flags = if k % 100 == 0 {
                cycle_flags::DEADLINE_MISSED | cycle_flags::HELD
            } else {
                cycle_flags::APPLIED
            };
            tx.send(row(k, flags));
        }
        drop(tx);
        let summary = recorder
            .join()
            .unwrap()
            .unwrap()
            .finish(&[0.0; 2], Allocations::default())
            .unwrap();
        assert_eq!(summary.metrics.cycles, n);
        assert_eq!(summary.records_dropped, 0);
        assert_eq!(summary.deadline_misses, n.div_ceil(100));
        assert_eq!(summary.held_cycles, n.div_ceil(100));
        let rows: Vec<TrajectoryRow> =
            torqueloop_report::artifacts::read_all(&dir.join(TRAJECTORY_CSV)).unwrap();
        assert_eq!(rows.len() as u64, n);
        assert!(rows.iter().enumerate().all(|(k, r)| r.seq == k as u64));
        let file: PlantFile =
            torqueloop_report::artifacts::read_json(&dir.join(PLANT_JSON)).unwrap();
        assert!(file.complete);
        assert_eq!(file, summary);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
