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
use torqueloop_cycle::{CycleSample, Metrics, JOINTS};
use torqueloop_proto::{CycleRecord, MAX_PARAMS};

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
/// ([`crate::columns`]): a joint vector is a column per joint of the arm (`q1` … `qN`).
#[derive(Debug, Clone, Copy, PartialEq)]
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
    /// The arm's joints: the entries of the joint vectors in use (not a column: the header
    /// has one per joint).
    pub dof: u32,
    pub q: [f64; JOINTS],
    /// q̄ = q − qd (rad): the columns `e1`, `e2`, ….
    pub e: [f64; JOINTS],
    pub u: [f64; JOINTS],
    pub tau: [f64; JOINTS],
    pub standby_commands: u32,
}

impl Default for CycleRow {
    /// A row of the paper's arm, all zero.
    fn default() -> Self {
        Self::zero(2)
    }
}

impl CycleRow {
    /// An all-zero row of an arm of `dof` joints.
    pub fn zero(dof: usize) -> Self {
        Self {
            seq: 0,
            ideal_tick_ns: 0,
            actual_tick_ns: 0,
            sample_publish_ns: 0,
            command_arrival_ns: 0,
            controller_receive_ns: 0,
            controller_send_ns: 0,
            flags: 0,
            rejected: 0,
            rejected_count: 0,
            saturated: 0,
            active_source: 0,
            variant: 0,
            dof: dof.min(JOINTS) as u32,
            q: [0.0; JOINTS],
            e: [0.0; JOINTS],
            u: [0.0; JOINTS],
            tau: [0.0; JOINTS],
            standby_commands: 0,
        }
    }

    fn joints(&self) -> usize {
        (self.dof as usize).min(JOINTS)
    }
}

impl Serialize for CycleRow {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct as _;
        let n = self.joints();
        let mut row = s.serialize_struct("CycleRow", 18)?;
        row.serialize_field("seq", &self.seq)?;
        row.serialize_field("ideal_tick_ns", &self.ideal_tick_ns)?;
        row.serialize_field("actual_tick_ns", &self.actual_tick_ns)?;
        row.serialize_field("sample_publish_ns", &self.sample_publish_ns)?;
        row.serialize_field("command_arrival_ns", &self.command_arrival_ns)?;
        row.serialize_field("controller_receive_ns", &self.controller_receive_ns)?;
        row.serialize_field("controller_send_ns", &self.controller_send_ns)?;
        row.serialize_field("flags", &self.flags)?;
        row.serialize_field("rejected", &self.rejected)?;
        row.serialize_field("rejected_count", &self.rejected_count)?;
        row.serialize_field("saturated", &self.saturated)?;
        row.serialize_field("active_source", &self.active_source)?;
        row.serialize_field("variant", &self.variant)?;
        row.serialize_field("q", &Entries(&self.q[..n]))?;
        row.serialize_field("e", &Entries(&self.e[..n]))?;
        row.serialize_field("u", &Entries(&self.u[..n]))?;
        row.serialize_field("tau", &Entries(&self.tau[..n]))?;
        row.serialize_field("standby_commands", &self.standby_commands)?;
        row.end()
    }
}

/// The first entries of a joint or parameter vector, one column each.
struct Entries<'a>(&'a [f64]);

impl Serialize for Entries<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple as _;
        let mut t = s.serialize_tuple(self.0.len())?;
        for x in self.0 {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

/// How many columns of `header` are `name` followed by a number (`q1`, `q2`, …): the length
/// of the vector a row type writes as `name`.
fn numbered(header: &csv::StringRecord, name: &str) -> usize {
    header
        .iter()
        .filter(|c| {
            c.strip_prefix(name)
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .count()
}

/// A record's fields read in order, each parsed as the row type declares it.
struct Fields<'a> {
    record: &'a csv::StringRecord,
    next: usize,
}

impl<'a> Fields<'a> {
    fn of(record: &'a csv::StringRecord) -> Self {
        Self { record, next: 0 }
    }

    fn value<T: std::str::FromStr>(&mut self) -> Result<T, String>
    where
        T::Err: std::fmt::Display,
    {
        let i = self.next;
        self.next += 1;
        let field = self.record.get(i).ok_or_else(|| {
            format!(
                "the row has {} fields, fewer than its header",
                self.record.len()
            )
        })?;
        field
            .parse()
            .map_err(|e| format!("field {} (`{field}`): {e}", i + 1))
    }

    fn fill(&mut self, into: &mut [f64]) -> Result<(), String> {
        for x in into {
            *x = self.value()?;
        }
        Ok(())
    }

    fn end(self) -> Result<(), String> {
        if self.next == self.record.len() {
            Ok(())
        } else {
            Err(format!(
                "the row has {} fields and its header {}",
                self.record.len(),
                self.next
            ))
        }
    }
}

impl CsvRow for CycleRow {
    fn template() -> Self {
        Self::default()
    }

    fn shaped_like(header: &csv::StringRecord) -> Self {
        Self::zero(numbered(header, "q"))
    }

    fn parse(template: &Self, record: &csv::StringRecord) -> Result<Self, String> {
        let mut f = Fields::of(record);
        let mut r = Self::zero(template.joints());
        let n = r.joints();
        r.seq = f.value()?;
        r.ideal_tick_ns = f.value()?;
        r.actual_tick_ns = f.value()?;
        r.sample_publish_ns = f.value()?;
        r.command_arrival_ns = f.value()?;
        r.controller_receive_ns = f.value()?;
        r.controller_send_ns = f.value()?;
        r.flags = f.value()?;
        r.rejected = f.value()?;
        r.rejected_count = f.value()?;
        r.saturated = f.value()?;
        r.active_source = f.value()?;
        r.variant = f.value()?;
        f.fill(&mut r.q[..n])?;
        f.fill(&mut r.e[..n])?;
        f.fill(&mut r.u[..n])?;
        f.fill(&mut r.tau[..n])?;
        r.standby_commands = f.value()?;
        f.end()?;
        Ok(r)
    }
}

impl CsvRow for CycleSample {
    fn template() -> Self {
        Self::default()
    }

    fn shaped_like(header: &csv::StringRecord) -> Self {
        Self::zero(numbered(header, "q"), numbered(header, "theta_hat"))
    }

    fn parse(template: &Self, record: &csv::StringRecord) -> Result<Self, String> {
        let mut f = Fields::of(record);
        let mut s = Self::zero(template.joints(), template.estimate().len());
        let (n, p) = (s.joints(), s.estimate().len());
        s.seq = f.value()?;
        s.t = f.value()?;
        f.fill(&mut s.q[..n])?;
        f.fill(&mut s.qd[..n])?;
        f.fill(&mut s.error[..n])?;
        f.fill(&mut s.u[..n])?;
        f.fill(&mut s.tau[..n])?;
        f.fill(&mut s.theta_hat[..p])?;
        s.saturated = f.value()?;
        f.end()?;
        Ok(s)
    }
}

impl From<&CycleRecord> for CycleRow {
    fn from(r: &CycleRecord) -> Self {
        let mut row = Self::zero(r.dof as usize);
        let n = row.joints();
        row.q[..n].copy_from_slice(&r.q[..n]);
        row.e[..n].copy_from_slice(&r.error[..n]);
        row.u[..n].copy_from_slice(&r.u[..n]);
        row.tau[..n].copy_from_slice(&r.tau[..n]);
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
            standby_commands: r.standby_commands,
            ..row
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
            dof: r.dof,
            params: 0,
            q: r.q,
            error: r.e,
            u: r.u,
            tau: r.tau,
            theta_hat: [0.0; MAX_PARAMS],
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
    /// The torque written to the drives when the plant stopped, per joint (always zero).
    pub final_tau: Vec<f64>,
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
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => ReportError::Malformed {
            path: path.display().to_string(),
            line,
            what: format!("the row has {len} fields and its header {expected_len}"),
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
    /// A row of the shape the current part's header names.
    template: Option<R>,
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

impl<R: CsvRow> CsvRows<R> {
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
        if has_header {
            let template = R::shaped_like(&self.record);
            let expected = crate::columns::columns(&template).unwrap_or_default();
            if self.record.iter().ne(expected.iter().map(String::as_str)) {
                let wanted = crate::columns::columns(&R::template()).unwrap_or_default();
                return Err(ReportError::Malformed {
                    path: self.path.display().to_string(),
                    line: 1,
                    what: format!(
                        "its header is `{}`, and this build reads rows of the columns `{}` (a joint vector one column per joint): it is another kind of file, or of another format",
                        self.record.iter().collect::<Vec<_>>().join(","),
                        wanted.join(","),
                    ),
                });
            }
            self.template = Some(template);
        }
        self.rows = Some(rows);
        Ok(true)
    }
}

impl<R: CsvRow> Iterator for CsvRows<R> {
    type Item = Result<R, ReportError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(rows) = &mut self.rows {
                match rows.read_record(&mut self.record) {
                    Ok(true) => {
                        // Positional: the header was checked, and gave the row's shape.
                        let line = self.record.position().map_or(0, |p| p.line() as usize);
                        let template = self.template.get_or_insert_with(R::template);
                        return Some(R::parse(template, &self.record).map_err(|what| {
                            ReportError::Malformed {
                                path: self.path.display().to_string(),
                                line,
                                what,
                            }
                        }));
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
    crate::columns::columns(&R::template()).map_err(|e| ReportError::Malformed {
        path: path.display().to_string(),
        line: 1,
        what: e.to_string(),
    })?;
    let mut rows = CsvRows {
        parts: parts.into(),
        rows: None,
        record: csv::StringRecord::new(),
        template: None,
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

/// Writes `rows` as CSV with a header to any writer (e.g. `torqueloop sim --out`); the header
/// is the first row's columns (a template row's when there is none).
pub fn write_rows<'a, R: CsvRow + 'a>(
    mut w: impl Write,
    rows: impl IntoIterator<Item = &'a R>,
) -> std::io::Result<()> {
    let mut rows = rows.into_iter().peekable();
    let header = match rows.peek() {
        Some(first) => crate::columns::header_line(*first),
        None => crate::columns::header_line(&R::template()),
    }
    .map_err(std::io::Error::other)?;
    w.write_all(header.as_bytes())?;
    let mut csv = csv::WriterBuilder::new().has_headers(false).from_writer(w);
    for r in rows {
        csv.serialize(r).map_err(std::io::Error::other)?;
    }
    csv.flush()
}

/// A row of a CSV file: its columns are derived from its serde shape ([`crate::columns`]). A
/// row type whose vectors have the arm's length reads the shape from a file's header.
pub trait CsvRow: Serialize + Sized {
    /// A row to derive the columns from when there is none to look at.
    fn template() -> Self;
    /// A row of the shape `header` names (the template's, for a row type of one shape); the
    /// reader refuses a header that is not exactly this row's columns.
    fn shaped_like(header: &csv::StringRecord) -> Self {
        let _ = header;
        Self::template()
    }
    /// The row in `record`, of `template`'s shape; the error says what is wrong.
    fn parse(template: &Self, record: &csv::StringRecord) -> Result<Self, String>;
}

/// A row of one shape, read by serde positionally (an array takes as many fields as it has
/// elements).
macro_rules! serde_row {
    ($($row:ty),*) => {$(
        impl CsvRow for $row {
            fn template() -> Self {
                Self::default()
            }
            fn parse(_: &Self, record: &csv::StringRecord) -> Result<Self, String> {
                record
                    .deserialize::<DeserializedRow<$row>>(None)
                    .map(|r| r.0)
                    .map_err(|e| format!("{:?}", e.kind()))
            }
        }
    )*};
}

/// serde's view of a plain row.
#[derive(Deserialize)]
#[serde(transparent)]
struct DeserializedRow<R>(R);

serde_row!(BaselineRow);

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
        let mut sample = CycleSample::zero(2, 7);
        sample.seq = 7;
        sample.t = 0.0175;
        sample.q[..2].copy_from_slice(&[0.1 + 0.2, -1e-300]);
        sample.qd[..2].copy_from_slice(&[f64::MIN_POSITIVE, 3.0]);
        sample.error[..2].copy_from_slice(&[1.0 / 3.0, -2.0 / 3.0]);
        sample.u[..2].copy_from_slice(&[149.99999999999997, -15.0]);
        sample.tau[..2].copy_from_slice(&[150.0, -15.0]);
        sample.theta_hat[..7].copy_from_slice(&[
            1.0,
            2.0,
            3.0,
            4.0,
            5.0,
            6.0,
            std::f64::consts::PI,
        ]);
        sample.saturated = 2;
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
        use torqueloop_proto::padded;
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

    /// A 6-joint arm's rows have a column per joint (and θ̂ one per parameter): written and read
    /// back bit for bit, the shape taken from the header; a row cut short of its header is
    /// refused naming its line.
    #[test]
    fn rows_of_a_six_joint_arm_have_its_columns_and_round_trip() {
        let d = dir("rows6");
        let mut sample = CycleSample::zero(6, 66);
        sample.seq = 3;
        for i in 0..6 {
            sample.q[i] = 0.1 * i as f64 + 1e-17;
            sample.tau[i] = -(i as f64);
        }
        sample.theta_hat[65] = std::f64::consts::E;
        let path = d.join(TRAJECTORY_CSV);
        write_all(&path, &[sample, CycleSample { seq: 4, ..sample }]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let header = text.lines().next().unwrap();
        assert!(
            header.starts_with("seq,t,q1,q2,q3,q4,q5,q6,qd1,")
                && header.ends_with(",tau6,theta_hat1,theta_hat2,theta_hat3,theta_hat4,theta_hat5,theta_hat6,theta_hat7,theta_hat8,theta_hat9,theta_hat10,theta_hat11,theta_hat12,theta_hat13,theta_hat14,theta_hat15,theta_hat16,theta_hat17,theta_hat18,theta_hat19,theta_hat20,theta_hat21,theta_hat22,theta_hat23,theta_hat24,theta_hat25,theta_hat26,theta_hat27,theta_hat28,theta_hat29,theta_hat30,theta_hat31,theta_hat32,theta_hat33,theta_hat34,theta_hat35,theta_hat36,theta_hat37,theta_hat38,theta_hat39,theta_hat40,theta_hat41,theta_hat42,theta_hat43,theta_hat44,theta_hat45,theta_hat46,theta_hat47,theta_hat48,theta_hat49,theta_hat50,theta_hat51,theta_hat52,theta_hat53,theta_hat54,theta_hat55,theta_hat56,theta_hat57,theta_hat58,theta_hat59,theta_hat60,theta_hat61,theta_hat62,theta_hat63,theta_hat64,theta_hat65,theta_hat66,saturated"),
            "{header}"
        );
        let back: Vec<TrajectoryRow> = read_all(&path).unwrap();
        assert_eq!(back, vec![sample, CycleSample { seq: 4, ..sample }]);

        let mut record = CycleRecord {
            seq: 9,
            dof: 6,
            ..CycleRecord::default()
        };
        record.u[5] = 28.0;
        let cycles = d.join(CYCLES_CSV);
        write_all(&cycles, &[CycleRow::from(&record)]).unwrap();
        let back: Vec<CycleRow> = read_all(&cycles).unwrap();
        assert_eq!((back[0].dof, back[0].u[5]), (6, 28.0));

        let cut = d.join("cut.csv");
        let mut lines: Vec<&str> = text.lines().collect();
        let short = lines[1].rsplit_once(',').unwrap().0.to_owned();
        lines[1] = &short;
        std::fs::write(&cut, lines.join("\n") + "\n").unwrap();
        let err = read_all::<TrajectoryRow>(&cut).unwrap_err().to_string();
        assert!(
            err.contains("cut.csv:2") && err.contains("the row has 98 fields and its header 99"),
            "{err}"
        );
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
