//! The run directory's files, typed: one serde row struct per CSV file, one struct per JSON
//! summary, the appending CSV writer the processes stream with, and the streaming readers
//! [`crate::rebuild`] uses.
//!
//! Every file is written as the run goes — rows as they arrive, flushed at least once a
//! second; the JSON summaries rewritten whole (write to a temporary file, then rename) once a
//! second with `complete: false`, and a last time with `complete: true` — so a process killed
//! with SIGKILL leaves everything but its last second on disk, and the reader skips a row the
//! kill cut in half.

use crate::parts::{Deleted, GrowingFile, PartPolicy, Retention, WriteLoss};
use crate::{LoopCounts, Percentiles, ReportError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use torqueloop_cycle::{CycleSample, Metrics};
use torqueloop_proto::{padded, CycleRecord};

/// The joints of the rows of cycles.csv: the loop's arm (the paper's) has two.
const JOINTS: usize = 2;

/// The first [`JOINTS`] entries of a wire vector.
fn joints(v: &[f64]) -> [f64; JOINTS] {
    // The loop's arm is the paper's; a record of another one cannot reach this file yet.
    let mut a = [0.0; JOINTS];
    a.copy_from_slice(&v[..JOINTS]);
    a
}

/// The plant's closed-loop samples.
pub const TRAJECTORY_CSV: &str = "trajectory.csv";
/// The supervisor's cycle records.
pub const CYCLES_CSV: &str = "cycles.csv";
/// The OS baseline's ticks.
pub const BASELINE_CSV: &str = "baseline.csv";
/// The plant's summary.
pub const PLANT_JSON: &str = "plant.json";
/// The supervisor's summary.
pub const SUPERVISOR_JSON: &str = "supervisor.json";
/// The (launched) controller's summary.
pub const CONTROLLER_JSON: &str = "controller.json";

/// `rt-<process>.json`: what the OS granted and refused of a process's real-time settings
/// (`torqueloop_rt::RtOutcome`), written once when its loop thread set itself up.
pub fn rt_json(process: &str) -> String {
    format!("rt-{process}.json")
}

/// Writes `outcome` as `rt-<process>.json` in `dir` (when the process has one); a failure is
/// reported to stderr and costs nothing else (the run goes on).
pub fn write_rt_grants(dir: Option<&Path>, process: &str, outcome: &impl Serialize) {
    if let Some(dir) = dir {
        let path = dir.join(rt_json(process));
        if let Err(e) = write_json_atomic(&path, outcome) {
            eprintln!("{process}: cannot write {}: {e}", path.display());
        }
    }
}

/// One row of trajectory.csv: one control instant as the plant recorded it, the loop's own
/// [`CycleSample`] (its columns: `seq, t, q1, q2, qd1, qd2, e1, e2, u1, u2, tau1, tau2,
/// theta_hat1` … `theta_hat7, saturated`, derived from it by [`crate::columns`]).
pub type TrajectoryRow = CycleSample;

/// One row of cycles.csv: a [`CycleRecord`] as the supervisor received it, without its layout
/// version and θ̂ (which is in trajectory.csv). Its columns are derived from it
/// ([`crate::columns`]): an array is a column per joint (`q1`, `q2`, …).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // The fields are CycleRecord's (docs/protocol.md).
pub struct CycleRow {
    pub seq: u64,
    pub ideal_tick_ns: u64,
    pub actual_tick_ns: u64,
    pub sample_publish_ns: u64,
    pub command_arrival_ns: u64,
    pub controller_receive_ns: u64,
    pub controller_send_ns: u64,
    pub flags: u32,
    pub rejected: u32,
    pub rejected_count: u32,
    pub saturated: u32,
    pub active_source: u32,
    pub variant: u32,
    pub q: [f64; JOINTS],
    /// q̄ = q − qd (rad): the columns `e1`, `e2`, ….
    pub e: [f64; JOINTS],
    pub u: [f64; JOINTS],
    pub tau: [f64; JOINTS],
    pub standby_commands: u32,
}

impl From<&CycleRecord> for CycleRow {
    fn from(r: &CycleRecord) -> Self {
        Self {
            seq: r.seq,
            ideal_tick_ns: r.ideal_tick_ns,
            actual_tick_ns: r.actual_tick_ns,
            sample_publish_ns: r.sample_publish_ns,
            command_arrival_ns: r.command_arrival_ns,
            controller_receive_ns: r.controller_receive_ns,
            controller_send_ns: r.controller_send_ns,
            flags: r.flags,
            rejected: r.rejected,
            rejected_count: r.rejected_count,
            saturated: r.saturated,
            active_source: r.active_source,
            variant: r.variant,
            q: joints(&r.q),
            e: joints(&r.error),
            u: joints(&r.u),
            tau: joints(&r.tau),
            standby_commands: r.standby_commands,
        }
    }
}

impl From<CycleRow> for CycleRecord {
    fn from(r: CycleRow) -> Self {
        Self {
            layout_version: torqueloop_proto::LAYOUT_VERSION,
            flags: r.flags,
            seq: r.seq,
            ideal_tick_ns: r.ideal_tick_ns,
            actual_tick_ns: r.actual_tick_ns,
            sample_publish_ns: r.sample_publish_ns,
            command_arrival_ns: r.command_arrival_ns,
            controller_receive_ns: r.controller_receive_ns,
            controller_send_ns: r.controller_send_ns,
            active_source: r.active_source,
            variant: r.variant,
            rejected: r.rejected,
            rejected_count: r.rejected_count,
            saturated: r.saturated,
            standby_commands: r.standby_commands,
            dof: JOINTS as u32,
            params: 0,
            q: padded(&r.q),
            error: padded(&r.e),
            u: padded(&r.u),
            tau: padded(&r.tau),
            theta_hat: [0.0; torqueloop_proto::MAX_PARAMS],
        }
    }
}

/// One row of baseline.csv: one empty wake-up of the OS baseline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BaselineRow {
    /// Wake-up number.
    pub tick: u64,
    /// When it should have woken (CLOCK_MONOTONIC ns).
    pub ideal_tick_ns: u64,
    /// When it woke.
    pub actual_tick_ns: u64,
}

/// Heap allocation counts of a loop (the processes' `loop_allocations`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Allocations {
    /// Allocation requests (`torqueloop_rt::AllocationCounts`; files written before the
    /// allocator was a plain counted `System` also carry `system`, which is ignored).
    pub requests: u64,
}

/// A process that wrote a command board the plant watches (or, for a plant bound to a run
/// key, the plain board of one of its sources) without being a controller the plant is bound
/// to: its commands were never applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForeignWriter {
    /// The board (iceoryx2 service name).
    pub board: String,
    /// The source the board belongs to.
    pub source: u32,
    /// Its node's name (`?` if its node was not found alive).
    pub name: String,
    /// Its process id.
    pub pid: u32,
    /// Seconds after the plant started when it was first seen.
    pub first_seen_s: f64,
}

/// A run of cycles in which no valid command was applied (the board held the last torque,
/// then applied zero torque): a period without control.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct UncontrolledSpan {
    /// Its first cycle.
    pub from_seq: u64,
    /// Its last cycle (so far, while `open`).
    pub to_seq: u64,
    /// Of its cycles, those that held the last torque.
    pub held_cycles: u64,
    /// Of its cycles, those at safe (zero) torque.
    pub safe_torque_cycles: u64,
    /// Why, as far as the plant could tell: `no command from the active source`, or the
    /// reasons the commands that came were refused (`unbound`, `late`, …).
    pub cause: String,
    /// Whether the run ended (or the file was written) inside it.
    pub open: bool,
}

/// What the plant did with one source's commands.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceTally {
    /// The source id (`None`: the sources past [`PlantFile::MAX_SOURCES`], together).
    pub source: Option<u32>,
    /// Cycles that applied its command.
    pub applied: u64,
    /// Its commands refused (by the source id they claimed).
    pub refused: u64,
    /// The law of its last applied command (`external` for a law outside torqueloop).
    pub law: Option<String>,
}

/// The plant began applying another law or source at `seq`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LawChange {
    /// The first cycle applied under the new law or source.
    pub seq: u64,
    /// The source applied from then on.
    pub source: u32,
    /// The law before (`None` for the run's first applied command).
    pub from: Option<String>,
    /// The law from then on.
    pub to: String,
}

/// A handover (carried out or refused) or a fallback, as plant.json lists it: the loop's own
/// event with its refusal as text.
pub type HandoverRow = torqueloop_cycle::sources::HandoverEvent<String>;

/// plant.json: what the plant knows of the run, rewritten every second while it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantFile {
    /// `false` while the run goes on (or if the plant was killed); `true` once it stopped and
    /// wrote everything.
    pub complete: bool,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Closed-loop figures of the cycles recorded so far.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Cycles without a valid command by the deadline.
    pub deadline_misses: u64,
    /// Commands refused (late, stale, foreign, impostor, non-finite, wrong version).
    pub rejected_commands: u64,
    /// Of those, commands claiming a source id bound to another port.
    #[serde(default)]
    pub impostor_commands: u64,
    /// Of those, commands from a board whose writer is not a process the plant is bound to
    /// (`reject_reason::UNBOUND`).
    #[serde(default)]
    pub unbound_commands: u64,
    /// The processes that wrote a watched board without being bound to it (the first
    /// [`PlantFile::MAX_LISTED`]); none of their commands was applied.
    #[serde(default)]
    pub foreign_writers: Vec<ForeignWriter>,
    /// Whether the plant was bound (a run key or expected controllers): only bound
    /// controllers' commands are applied.
    #[serde(default)]
    pub bound: bool,
    /// The periods without control, in seq order: all of them up to
    /// [`PlantFile::MAX_UNCONTROLLED`]; past that the shortest give way, so the longest and the
    /// latest stay listed.
    #[serde(default)]
    pub uncontrolled: Vec<UncontrolledSpan>,
    /// Periods without control that gave way in `uncontrolled` (counted only).
    #[serde(default)]
    pub uncontrolled_not_listed: u64,
    /// Periods without control in the run, listed or not.
    #[serde(default)]
    pub uncontrolled_periods: u64,
    /// Cycles without a valid command in the run (held or at safe torque).
    #[serde(default)]
    pub uncontrolled_cycles: u64,
    /// `false` when the run ended without control: at safe torque, at the end of at least
    /// 0.1 s without a valid command. A few late commands at the end (held over, or a cycle or
    /// two at safe torque on a loaded host) do not count.
    #[serde(default)]
    pub ended_in_control: bool,
    /// Commands from standby or backup sources (not applied, not refused).
    pub standby_commands: u64,
    /// Applied and refused commands per source (the first [`PlantFile::MAX_SOURCES`] sources
    /// one by one, in the order seen; any others together, `source: null`).
    #[serde(default)]
    pub sources: Vec<SourceTally>,
    /// The law of the last applied command (`spd`, …, or `external`); `None` if none was.
    #[serde(default)]
    pub final_variant: Option<String>,
    /// Every change of the applied law or source, as the plant saw it (the first
    /// [`PlantFile::MAX_HANDOVERS`]): the first applied command, swaps, handovers, restarts.
    #[serde(default)]
    pub law_changes: Vec<LawChange>,
    /// Changes after the first [`PlantFile::MAX_HANDOVERS`] (counted only).
    #[serde(default)]
    pub law_changes_not_listed: u64,
    /// Handovers (carried out or refused) and fallbacks, in order (the first
    /// [`PlantFile::MAX_HANDOVERS`]).
    pub handovers: Vec<HandoverRow>,
    /// Handovers and fallbacks after the first [`PlantFile::MAX_HANDOVERS`] (counted only).
    #[serde(default)]
    pub handovers_not_listed: u64,
    /// The source applied last.
    pub final_source: u32,
    /// Cycles where zero torque was applied after the hold ran out.
    pub safe_torque_cycles: u64,
    /// Cycles where the last valid torque was held.
    pub held_cycles: u64,
    /// Wake-ups more than one period late (ticks skipped).
    pub overruns: u64,
    /// The torque written to the drives when the plant stopped (always zero).
    pub final_tau: [f64; 2],
    /// Cycles per second of wall time.
    pub cycles_per_s: f64,
    /// Whether the run stopped early (signal).
    pub interrupted: bool,
    /// Samples or cycle records that could not be loaned or sent (lost, never waited for).
    pub publish_failures: u64,
    /// Cycles whose trajectory row the hard thread could not hand to the recorder (its ring
    /// was full; realtime only — lockstep waits for the recorder).
    #[serde(default)]
    pub records_dropped: u64,
    /// Lockstep samples sent again because their answer was slow (each one more publish).
    #[serde(default)]
    pub sample_resends: u64,
    /// Allocation requests in the loop after its first cycle.
    pub loop_allocations: Allocations,
    /// Heap bytes the process had in use (requested, not freed) when this was written: flat
    /// over a long run means no leak (RSS also counts the allocator's fragmentation).
    #[serde(default)]
    pub heap_live_bytes: u64,
    /// The MCAP recording, if one was written: its first file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<String>,
    /// Bytes of the recording on disk (all its files).
    #[serde(default)]
    pub recording_bytes: u64,
    /// Why the recording stopped before the run did (the run went on without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_error: Option<String>,
    /// What the disk refused (full, quota, I/O error) per file — `trajectory.csv`, `run.mcap`,
    /// `plant.json` — dropped and counted while the run went on.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lost_writes: BTreeMap<String, WriteLoss>,
    /// What retention (`record.keep_mib`, `record.keep_hours`) deleted of the files this
    /// process writes.
    #[serde(default)]
    pub retention_deleted: Deleted,
}

impl PlantFile {
    /// Sources counted one by one in [`PlantFile::sources`].
    pub const MAX_SOURCES: usize = 16;

    /// The tally of `source` (`None`: the sources past [`PlantFile::MAX_SOURCES`]), added if new.
    pub fn tally(&mut self, source: Option<u32>) -> &mut SourceTally {
        let key = match source {
            Some(s)
                if self.sources.iter().filter(|t| t.source.is_some()).count()
                    < Self::MAX_SOURCES
                    || self.sources.iter().any(|t| t.source == Some(s)) =>
            {
                Some(s)
            }
            _ => None,
        };
        let i = match self.sources.iter().position(|t| t.source == key) {
            Some(i) => i,
            None => {
                self.sources.push(SourceTally {
                    source: key,
                    applied: 0,
                    refused: 0,
                    law: None,
                });
                self.sources.len() - 1
            }
        };
        &mut self.sources[i]
    }

    /// Notes that from `seq` on the plant applied `law` from `source`.
    pub fn law_change(&mut self, seq: u64, source: u32, law: &str) {
        if self.law_changes.len() < Self::MAX_HANDOVERS {
            self.law_changes.push(LawChange {
                seq,
                source,
                from: self.final_variant.clone(),
                to: law.to_owned(),
            });
        } else {
            self.law_changes_not_listed += 1;
        }
        self.final_variant = Some(law.to_owned());
        self.tally(Some(source)).law = Some(law.to_owned());
    }

    /// Handovers and fallbacks listed one by one; more are counted.
    pub const MAX_HANDOVERS: usize = 1024;
    /// Foreign writers listed one by one.
    pub const MAX_LISTED: usize = 1024;
    /// Periods without control listed one by one (the report stays small on a noisy host).
    pub const MAX_UNCONTROLLED: usize = 64;
}

/// supervisor.json: the supervisor's view, rewritten every second while it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SupervisorFile {
    /// `false` while it runs (or if it was killed); `true` once it stopped and wrote everything.
    pub complete: bool,
    /// How many supervisors wrote into this directory before this one (`--resume`).
    #[serde(default)]
    pub resumed: u32,
    /// Records received (by this supervisor).
    pub cycles_seen: u64,
    /// Counts over the records received.
    #[serde(flatten)]
    pub counts: LoopCounts,
    /// Per stage percentiles (ns) over the records received.
    pub latency_ns: BTreeMap<String, Percentiles>,
    /// Peers seen dying (the first [`SupervisorFile::MAX_LISTED`]).
    pub dead_peers: Vec<String>,
    /// Swap, handover and fallback notices as the live view printed them (the first
    /// [`SupervisorFile::MAX_LISTED`]).
    pub swap_notices: Vec<String>,
    /// Notices and dead peers after the first [`SupervisorFile::MAX_LISTED`] (counted only).
    #[serde(default)]
    pub not_listed: u64,
    /// Heap allocations after the first record, all of them.
    pub loop_allocations: Allocations,
    /// Of those, the ones made while receiving and recording cycle records.
    pub record_path_allocations: Allocations,
    /// CPU time the supervisor used (s).
    pub cpu_s: f64,
    /// Wall time it ran (s).
    pub wall_s: f64,
    /// cpu_s / wall_s: its share of one core.
    pub cpu_share: f64,
    /// Heap bytes the process had in use (requested, not freed) when this was written: flat
    /// over a long run means no leak (RSS also counts the allocator's fragmentation).
    #[serde(default)]
    pub heap_live_bytes: u64,
    /// What the disk refused per file (`cycles.csv`, `latency/<stage>.hlog`,
    /// `supervisor.json`), dropped and counted while the supervisor went on.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lost_writes: BTreeMap<String, WriteLoss>,
    /// What retention deleted of the files the supervisor writes.
    #[serde(default)]
    pub retention_deleted: Deleted,
}

impl SupervisorFile {
    /// Notices and dead peers listed one by one; more are counted.
    pub const MAX_LISTED: usize = 1024;
}

/// A swap the controller carried out, as controller.json lists it: the loop's own event with
/// its texts owned.
pub type SwapRow = torqueloop_cycle::swap::SwapEvent<String>;

/// A swap request the controller refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefusedSwapRow {
    /// The variant asked for.
    pub variant: String,
    /// The cycle the loop was at.
    pub requested_seq: u64,
    /// Why.
    pub refused: String,
}

/// controller.json: the launched controller's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerFile {
    /// `false` while it runs (or if it was killed); `true` once it stopped.
    #[serde(default)]
    pub complete: bool,
    /// Its command source id.
    pub source_id: u32,
    /// The law it started with.
    pub variant: String,
    /// Commands sent.
    pub cycles: u64,
    /// Started as a standby.
    pub standby: bool,
    /// Times a standby took θ̂ from the incumbent's status.
    pub estimate_syncs: u64,
    /// Swaps carried out, in order.
    pub swaps: Vec<SwapRow>,
    /// Swap requests refused.
    pub refused_swaps: Vec<RefusedSwapRow>,
    /// Commands or status samples that could not be loaned or sent.
    pub publish_failures: u64,
    /// Allocation requests between the first and the last command.
    pub loop_allocations: Allocations,
    /// Heap bytes the process had in use (requested, not freed) when this was written: flat
    /// over a long run means no leak (RSS also counts the allocator's fragmentation).
    #[serde(default)]
    pub heap_live_bytes: u64,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn csv_error(path: &Path, e: csv::Error) -> ReportError {
    let line = e.position().map_or(0, |p| p.line() as usize);
    match e.into_kind() {
        csv::ErrorKind::Io(source) => ReportError::Io {
            path: path.display().to_string(),
            source,
        },
        kind => ReportError::Malformed {
            path: path.display().to_string(),
            line,
            what: format!("{kind:?}"),
        },
    }
}

/// Writes `value` as pretty JSON to `path` atomically: a reader (or a crash) sees the old file
/// or the new one, never half of one.
pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> Result<(), ReportError> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(value).map_err(|e| ReportError::Malformed {
        path: path.display().to_string(),
        line: 0,
        what: format!("cannot serialise: {e}"),
    })? + "\n";
    std::fs::write(&tmp, text).map_err(io_error(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_error(path))
}

/// Reads a JSON summary of a run.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, ReportError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    serde_json::from_str(&text).map_err(|e| ReportError::Malformed {
        path: path.display().to_string(),
        line: e.line(),
        what: e.to_string(),
    })
}

/// Reads a JSON summary if the run left one.
pub fn read_json_if_present<T: DeserializeOwned>(path: &Path) -> Result<Option<T>, ReportError> {
    if path.is_file() {
        read_json(path).map(Some)
    } else {
        Ok(None)
    }
}

/// A CSV file of rows `R` written as the run goes, as a [`GrowingFile`]: rotated into parts
/// (each with the header), old parts deleted by retention, rows the disk refuses dropped and
/// counted ([`CsvAppender::loss`]) while the run goes on. One row per call, handed to the
/// kernel by [`CsvAppender::flush`] (call it at least once a second), so a crash of the writer
/// loses at most the rows since.
pub struct CsvAppender<R> {
    file: GrowingFile,
    rows: csv::Writer<LineBuffer>,
    line: LineBuffer,
    path: PathBuf,
    _row: PhantomData<R>,
}

impl<R: Serialize> CsvAppender<R> {
    /// Creates (or truncates) `path`, one part, no retention; the header goes out with the
    /// first row.
    pub fn create(path: &Path) -> Result<Self, ReportError> {
        Self::growing(path, PartPolicy::default(), None)
    }

    /// Creates `path` (removing the parts an earlier run left) as a growing file under
    /// `policy` and `retention`.
    pub fn growing(
        path: &Path,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> Result<Self, ReportError> {
        let file = GrowingFile::create(path, None, policy, retention).map_err(io_error(path))?;
        Ok(Self::over(file, path))
    }

    /// Opens `path` to append to the rows an earlier writer left (a restarted process), in its
    /// newest part; a row cut in half by that writer's crash is cut off first. Creates the
    /// file if missing.
    pub fn append(path: &Path) -> Result<Self, ReportError> {
        Self::append_growing(path, PartPolicy::default(), None)
    }

    /// [`CsvAppender::append`] as a growing file under `policy` and `retention`.
    pub fn append_growing(
        path: &Path,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> Result<Self, ReportError> {
        let file = GrowingFile::append(path, None, policy, retention, complete_length)
            .map_err(io_error(path))?;
        Ok(Self::over(file, path))
    }

    fn over(file: GrowingFile, path: &Path) -> Self {
        let line = LineBuffer::default();
        let rows = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(line.clone());
        Self {
            file,
            rows,
            line,
            path: path.to_path_buf(),
            _row: PhantomData,
        }
    }

    /// Appends one row (buffered) of loop time `at_s` (s since the loop began), which rotation
    /// by time and the loss counts go by.
    pub fn write(&mut self, row: &R, at_s: f64) -> Result<(), ReportError> {
        if !self.file.has_header() {
            let header = crate::columns::header_line(row).map_err(|e| ReportError::Malformed {
                path: self.path.display().to_string(),
                line: 1,
                what: e.to_string(),
            })?;
            self.file.set_header(header.into_bytes());
        }
        self.rows
            .serialize(row)
            .and_then(|()| self.rows.flush().map_err(csv::Error::from))
            .map_err(|e| csv_error(&self.path, e))?;
        let mut line = self.line.0.lock().unwrap_or_else(|e| e.into_inner());
        self.file.push(&line, at_s);
        line.clear();
        Ok(())
    }

    /// Hands the buffered rows to the kernel: they survive a crash of this process. Rows the
    /// disk refuses are dropped and counted, never an error.
    pub fn flush(&mut self) {
        self.file.flush();
    }

    /// The rows the disk refused so far.
    pub fn loss(&self) -> &WriteLoss {
        self.file.loss()
    }

    /// What retention deleted of this file so far.
    pub fn deleted(&self) -> Deleted {
        self.file.deleted()
    }
}

/// Where the CSV writer serializes one row, for the appender to take it (the writer owns its
/// sink; this is the appender's handle on it). Locked only by the writer's thread.
#[derive(Clone, Default)]
struct LineBuffer(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl Write for LineBuffer {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut line = self.0.lock().unwrap_or_else(|e| e.into_inner());
        line.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The length of `file` up to and including its last newline: what a killed writer left whole.
pub(crate) fn complete_length(file: &mut File) -> std::io::Result<u64> {
    let len = file.metadata()?.len();
    let mut end = len;
    let mut buf = [0u8; 4096];
    while end > 0 {
        let start = end.saturating_sub(buf.len() as u64);
        let chunk = &mut buf[..(end - start) as usize];
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(chunk)?;
        if let Some(i) = chunk.iter().rposition(|&b| b == b'\n') {
            return Ok(start + i as u64 + 1);
        }
        end = start;
    }
    Ok(0)
}

/// The rows of a CSV file of `R` and its rotated parts, read one at a time (O(1) memory in
/// the file's length), from the oldest part retention kept. A last row without its newline —
/// cut in half by a killed writer — is skipped and counted in [`CsvRows::torn_rows`].
pub struct CsvRows<R> {
    parts: std::collections::VecDeque<PathBuf>,
    rows: Option<csv::Reader<std::io::Take<File>>>,
    record: csv::StringRecord,
    /// The header `R` makes ([`crate::columns`]), which every part must have.
    header: csv::StringRecord,
    path: PathBuf,
    torn: u64,
    first_index: u32,
    _row: PhantomData<R>,
}

impl<R> CsvRows<R> {
    /// Rows skipped because a killed writer cut them in half.
    pub fn torn_rows(&self) -> u64 {
        self.torn
    }

    /// The index of the oldest part read: more than 0 when retention deleted older ones.
    pub fn first_part_index(&self) -> u32 {
        self.first_index
    }
}

impl<R: DeserializeOwned> CsvRows<R> {
    /// Opens the next part and checks its header against `R`'s columns.
    fn open_next(&mut self) -> Result<bool, ReportError> {
        let Some(path) = self.parts.pop_front() else {
            return Ok(false);
        };
        let mut file = File::open(&path).map_err(io_error(&path))?;
        let len = file.metadata().map_err(io_error(&path))?.len();
        let whole = complete_length(&mut file).map_err(io_error(&path))?;
        file.seek(SeekFrom::Start(0)).map_err(io_error(&path))?;
        self.torn += u64::from(whole < len);
        let mut rows = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(file.take(whole));
        self.path = path;
        let has_header = rows
            .read_record(&mut self.record)
            .map_err(|e| csv_error(&self.path, e))?;
        if has_header && self.record != self.header {
            return Err(ReportError::Malformed {
                path: self.path.display().to_string(),
                line: 1,
                what: format!(
                    "its header is `{}`, and this build reads rows of the columns `{}`: it is another kind of file, or of another format",
                    self.record.iter().collect::<Vec<_>>().join(","),
                    self.header.iter().collect::<Vec<_>>().join(","),
                ),
            });
        }
        self.rows = Some(rows);
        Ok(true)
    }
}

impl<R: DeserializeOwned> Iterator for CsvRows<R> {
    type Item = Result<R, ReportError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(rows) = &mut self.rows {
                match rows.read_record(&mut self.record) {
                    Ok(true) => {
                        // Positional: the header was checked, and an array takes as many
                        // fields as it has elements.
                        return Some(
                            self.record
                                .deserialize(None)
                                .map_err(|e| csv_error(&self.path, e)),
                        );
                    }
                    Ok(false) => {}
                    Err(e) => return Some(Err(csv_error(&self.path, e))),
                }
            }
            match self.open_next() {
                Ok(true) => {}
                Ok(false) => return None,
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Opens `path` (and the parts rotated after it) for reading rows of `R`; each part's header
/// must be the columns of `R` ([`crate::columns`]). When retention deleted `path`, the
/// reading starts at the oldest part kept.
pub fn read_csv<R: CsvRow>(path: &Path) -> Result<CsvRows<R>, ReportError> {
    let parts = crate::parts::readable_parts(path);
    let first_index = crate::parts::first_kept_index(path).unwrap_or(0);
    if parts.is_empty() {
        // Not there at all: say so, with the path asked for.
        File::open(path).map_err(io_error(path))?;
    }
    let header = crate::columns::columns(&R::default()).map_err(|e| ReportError::Malformed {
        path: path.display().to_string(),
        line: 1,
        what: e.to_string(),
    })?;
    let mut rows = CsvRows {
        parts: parts.into(),
        rows: None,
        record: csv::StringRecord::new(),
        header: csv::StringRecord::from(header),
        path: path.to_path_buf(),
        torn: 0,
        first_index,
        _row: PhantomData,
    };
    if !rows.open_next()? {
        // Opened above but gone since: read as empty.
        rows.parts.clear();
    }
    Ok(rows)
}

/// Reads every row of `path` into memory (for files that stay small, and for tests).
pub fn read_all<R: CsvRow>(path: &Path) -> Result<Vec<R>, ReportError> {
    read_csv(path)?.collect()
}

/// Writes `rows` to `path` as a new CSV file.
pub fn write_all<'a, R: CsvRow + 'a>(
    path: &Path,
    rows: impl IntoIterator<Item = &'a R>,
) -> Result<(), ReportError> {
    let file = File::create(path).map_err(io_error(path))?;
    write_rows(std::io::BufWriter::new(file), rows).map_err(io_error(path))
}

/// Writes `rows` as CSV with a header to any writer (e.g. `torqueloop sim --out`).
pub fn write_rows<'a, R: CsvRow + 'a>(
    mut w: impl Write,
    rows: impl IntoIterator<Item = &'a R>,
) -> std::io::Result<()> {
    let header = crate::columns::header_line(&R::default()).map_err(std::io::Error::other)?;
    w.write_all(header.as_bytes())?;
    let mut csv = csv::WriterBuilder::new().has_headers(false).from_writer(w);
    for r in rows {
        csv.serialize(r).map_err(std::io::Error::other)?;
    }
    csv.flush()
}

/// A row of a CSV file: its columns are derived from its serde shape ([`crate::columns`]),
/// from a default row when there is none to look at.
pub trait CsvRow: Serialize + DeserializeOwned + Default {}

impl<R: Serialize + DeserializeOwned + Default> CsvRow for R {}

#[cfg(test)]
mod tests {
    use super::*;

    /// plant.json's handovers and controller.json's swaps as the files before the loop's own
    /// events listed them (their own row types): they still load, and write back the same.
    #[test]
    fn handover_and_swap_rows_of_earlier_files_load_and_write_back_the_same() {
        let handover = r#"{"id":7,"kind":"handover","from_source":1,"to_source":2,"requested_seq":390,"effective_seq":400,"latency_cycles":10,"bump":[0.0001,0.00002],"refused":null}"#;
        let fallback = r#"{"id":0,"kind":"fallback","from_source":2,"to_source":1,"requested_seq":12,"effective_seq":null,"latency_cycles":null,"bump":null,"refused":"the backup had not answered"}"#;
        for text in [handover, fallback] {
            let row: HandoverRow = serde_json::from_str(text).unwrap();
            assert_eq!(serde_json::to_string(&row).unwrap(), text);
        }
        let row: HandoverRow = serde_json::from_str(handover).unwrap();
        assert_eq!(row.kind, torqueloop_proto::NoticeKind::Handover);
        let bad = handover.replace("\"handover\"", "\"teleport\"");
        let err = serde_json::from_str::<HandoverRow>(&bad).unwrap_err();
        assert!(
            err.to_string().contains("`teleport` is not a notice kind"),
            "{err}"
        );
        let swap = r#"{"kind":"swap","id":3,"variant":"spsd","from":"spd","requested_seq":800,"effective_seq":800,"latency_cycles":0,"bump":[0.5,0.01],"estimate_jump":0.0,"blend_cycles":0,"refused":null}"#;
        let row: SwapRow = serde_json::from_str(swap).unwrap();
        assert_eq!(serde_json::to_string(&row).unwrap(), swap);
        assert_eq!((row.variant.as_str(), row.from.as_str()), ("spsd", "spd"));
    }

    fn dir(tag: &str) -> crate::Scratch {
        crate::Scratch::new(&format!("artifacts-{tag}"))
    }

    fn row(seq: u64) -> BaselineRow {
        BaselineRow {
            tick: seq,
            ideal_tick_ns: seq * 10,
            actual_tick_ns: seq * 10 + 3,
        }
    }

    #[test]
    fn a_row_cut_in_half_by_a_crash_is_skipped_on_read_and_cut_off_on_append() {
        let d = dir("torn");
        let path = d.join("b.csv");
        let mut w = CsvAppender::create(&path).unwrap();
        for k in 0..3 {
            w.write(&row(k), k as f64).unwrap();
        }
        w.flush();
        drop(w);
        // A writer killed mid-row.
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        f.write_all(b"3,30").unwrap();
        drop(f);
        let mut rows = read_csv::<BaselineRow>(&path).unwrap();
        let got: Vec<_> = rows.by_ref().map(Result::unwrap).collect();
        assert_eq!(got, vec![row(0), row(1), row(2)]);
        assert_eq!(rows.torn_rows(), 1);

        // A restarted writer appends after the last whole row, without a second header.
        let mut w = CsvAppender::append(&path).unwrap();
        w.write(&row(3), 3.0).unwrap();
        w.flush();
        let mut rows = read_csv::<BaselineRow>(&path).unwrap();
        let got: Vec<_> = rows.by_ref().map(Result::unwrap).collect();
        assert_eq!(got, (0..4).map(row).collect::<Vec<_>>());
        assert_eq!(rows.torn_rows(), 0);
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.matches("tick,").count(), 1, "{text}");
    }

    #[test]
    fn rows_round_trip_bit_for_bit_and_a_foreign_header_is_refused() {
        let d = dir("rows");
        let sample = CycleSample {
            seq: 7,
            t: 0.0175,
            q: [0.1 + 0.2, -1e-300],
            qd: [f64::MIN_POSITIVE, 3.0],
            error: [1.0 / 3.0, -2.0 / 3.0],
            u: [149.99999999999997, -15.0],
            tau: [150.0, -15.0],
            theta_hat: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, std::f64::consts::PI],
            saturated: 2,
        };
        let path = d.join(TRAJECTORY_CSV);
        write_all(&path, &[sample]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        // The columns the files had when the rows were written field by field.
        assert!(text.starts_with("seq,t,q1,q2,qd1,qd2,e1,e2,u1,u2,tau1,tau2,theta_hat1,theta_hat2,theta_hat3,theta_hat4,theta_hat5,theta_hat6,theta_hat7,saturated\n"), "{text}");
        let back: Vec<TrajectoryRow> = read_all(&path).unwrap();
        assert_eq!(back, vec![sample]);
        assert_eq!(back[0].q[0].to_bits(), sample.q[0].to_bits());

        let err = read_all::<CycleRow>(&path).unwrap_err().to_string();
        assert!(
            err.contains("trajectory.csv")
                && err.contains("ideal_tick_ns")
                && err.contains("theta_hat7"),
            "{err}"
        );

        let cycles = d.join(CYCLES_CSV);
        let record = CycleRecord {
            seq: 3,
            dof: 2,
            q: padded(&[0.1, 0.2]),
            error: padded(&[-1.0, 1.0]),
            u: padded(&[5.0, -5.0]),
            tau: padded(&[4.0, -4.0]),
            standby_commands: 1,
            ..CycleRecord::default()
        };
        write_all(&cycles, &[CycleRow::from(&record)]).unwrap();
        let text = std::fs::read_to_string(&cycles).unwrap();
        assert!(text.starts_with("seq,ideal_tick_ns,actual_tick_ns,sample_publish_ns,command_arrival_ns,controller_receive_ns,controller_send_ns,flags,rejected,rejected_count,saturated,active_source,variant,q1,q2,e1,e2,u1,u2,tau1,tau2,standby_commands\n"), "{text}");
        let back: Vec<CycleRow> = read_all(&cycles).unwrap();
        assert_eq!(CycleRecord::from(back[0]).error, record.error);
    }

    #[test]
    fn json_summaries_are_replaced_whole() {
        let d = dir("json");
        let path = d.join("x.json");
        write_json_atomic(&path, &Allocations { requests: 1 }).unwrap();
        write_json_atomic(&path, &Allocations { requests: 2 }).unwrap();
        let back: Allocations = read_json(&path).unwrap();
        assert_eq!(back, Allocations { requests: 2 });
        assert!(!d.join("x.json.tmp").exists());
    }
}
