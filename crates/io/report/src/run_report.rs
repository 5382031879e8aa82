//! The final report of a run, defined once: what `torqueloop report DIR` rebuilds from a run's
//! files ([`crate::rebuild_report`]), and what `torqueloop run` prints, writes to report.json
//! and merges from its processes ([`RunReport::launched`]). Its JSON is its serde form; every
//! optional part is absent from the JSON when the run has nothing for it.

use crate::artifacts::{
    Allocations, ForeignWriter, HandoverRow, LawChange, SourceTally, SwapRow, UncontrolledSpan,
};
use crate::parts::WriteLoss;
use crate::{Overhead, Percentiles};
use serde::Serialize;
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use torqueloop_cycle::{JointValues, Metrics};

/// The report of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The closed-loop figures; `variant` is the law that ended the run, as applied.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// The arm the run drove: its name and joints, base to tip (the URDF's for a `[robot]`).
    pub arm: Arm,
    /// The loop's event counts and latency percentiles.
    #[serde(flatten)]
    pub counts: Counts,
    /// The plant's own wake-ups against the loop's (a run with `plant.baseline`).
    #[serde(flatten)]
    pub timing: Option<TimingComparison>,
    /// Who drove the arm, and how (from plant.json).
    #[serde(flatten)]
    pub control: Option<Control>,
    /// The plant.json is missing or not complete: the plant was killed or the host stopped.
    pub cut_short: bool,
    /// Why, when cut short.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cut_short_reason: Option<String>,
    /// CSV rows cut off by a kill (at most one per file).
    pub torn_rows: u64,
    /// What the disk refused, per file.
    pub lost_writes: BTreeMap<String, WriteLoss>,
    /// What retention kept and deleted.
    pub retention: Retention,
    /// What the OS granted each process of its real-time settings (its `rt-*.json`).
    pub rt: Map<String, Value>,
    /// Histograms over the swaps and handovers.
    pub swap_stats: SwapStats,
    /// Every swap, handover and fallback, in one list (`kind` says which).
    pub swaps: Vec<Switch>,
    /// What only the launched processes know (absent from `report DIR`).
    #[serde(flatten)]
    pub launched: Option<Launched>,
}

/// The arm of a run, as its report names it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Arm {
    /// The URDF's robot name (`paper-2dof` for the paper's arm).
    pub name: String,
    /// Joints N.
    pub dof: usize,
    /// The joint names, base to tip (the columns `q1` … `qN` are these joints).
    pub joints: Vec<String>,
    /// The laws' parameters P.
    pub params: usize,
    /// The paper's arm as built in (Table I's gains), not an arm from a URDF.
    pub builtin: bool,
}

impl Arm {
    /// The arm of `rig`.
    pub fn of(rig: &torqueloop_cycle::Rig) -> Self {
        Self {
            name: rig.name().to_owned(),
            dof: rig.dof(),
            joints: rig.joint_names().to_vec(),
            params: rig.params(),
            builtin: rig.is_paper(),
        }
    }
}

/// One entry of the report's `swaps`: a law swap carried out, a swap refused, or a handover
/// or fallback between sources. Its JSON has `kind` (`swap`, `handover`, `fallback`),
/// `requested_seq`, `effective_seq`, `latency_cycles`, `bump`, `variant` and `refused` in every
/// case, and the fields of its own kind beside them.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Switch {
    /// A law swap as controller.json lists it.
    Swap(SwapRow),
    /// A law swap the controller refused (controller.json's `refused_swaps`).
    Refused(RefusedSwap),
    /// A handover or fallback as plant.json lists it.
    Handover(HandoverSwitch),
}

/// A law swap the controller refused: what was asked, when, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename = "swap")]
pub struct RefusedSwap {
    /// The law asked for.
    pub variant: String,
    /// The cycle the loop was at.
    pub requested_seq: u64,
    /// Always `None`: nothing took effect.
    pub effective_seq: Option<u64>,
    /// Always `None`.
    pub latency_cycles: Option<u64>,
    /// Always `None`.
    pub bump: Option<[f64; 2]>,
    /// Why.
    pub refused: String,
}

/// A handover or fallback, with the law of the command applied on its effective cycle (from
/// cycles.csv, when the run has one).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandoverSwitch {
    /// The event as plant.json lists it.
    #[serde(flatten)]
    pub event: HandoverRow,
    /// The law applied on its effective cycle, if known.
    pub variant: Option<&'static str>,
}

impl Switch {
    /// Which kind of switch it is.
    pub fn kind(&self) -> torqueloop_proto::NoticeKind {
        match self {
            Switch::Swap(_) | Switch::Refused(_) => torqueloop_proto::NoticeKind::Swap,
            Switch::Handover(h) => h.event.kind,
        }
    }

    /// Why it was refused; `None`: carried out.
    pub fn refused(&self) -> Option<&str> {
        match self {
            Switch::Swap(s) => s.refused.as_deref(),
            Switch::Refused(r) => Some(&r.refused),
            Switch::Handover(h) => h.event.refused.as_deref(),
        }
    }

    /// Cycles from request to effect, when it took effect.
    pub fn latency_cycles(&self) -> Option<u64> {
        match self {
            Switch::Swap(s) => Some(s.latency_cycles),
            Switch::Refused(_) => None,
            Switch::Handover(h) => h.event.latency_cycles,
        }
    }

    /// The torque step per joint at the switch, where both sides answered.
    pub fn bump(&self) -> Option<JointValues> {
        match self {
            Switch::Swap(s) => Some(s.bump),
            Switch::Refused(_) => None,
            Switch::Handover(h) => h.event.bump,
        }
    }
}

/// Histograms over the switches of a run (the report's `swap_stats`,
/// [`crate::swap_stats`]): fallbacks are counted apart, since nobody asked for them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SwapStats {
    /// Swaps and handovers carried out.
    pub carried_out: u64,
    /// Swaps and handovers refused.
    pub refused: u64,
    /// Fallbacks.
    pub fallbacks: u64,
    /// Request to effect, in cycles, over those carried out.
    pub latency_cycles: crate::Percentiles,
    /// The bump per joint (N·m), over those carried out.
    pub bump_nm: Vec<BumpStats>,
}

/// The bump at the switches of one joint (N·m; recorded in µN·m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BumpStats {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Bumps recorded.
    pub count: u64,
}

/// The loop's event counts and latency percentiles: from cycles.csv (a supervised run),
/// else the counts the plant kept.
#[derive(Debug, Clone, Serialize)]
pub struct Counts {
    /// Cycles without a valid command by the deadline.
    pub deadline_misses: u64,
    /// Commands refused.
    pub rejected_commands: u64,
    /// Cycles at safe (zero) torque.
    pub safe_torque_cycles: u64,
    /// Cycles where the last valid torque was held.
    pub held_cycles: u64,
    /// Seqs missing between records (only from cycles.csv).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub records_lost: Option<u64>,
    /// Cycles with an impostor's command refused (only from cycles.csv).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub impostor_cycles: Option<u64>,
    /// Cycles with an unbound command refused (only from cycles.csv).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unbound_cycles: Option<u64>,
    /// Per stage (`torqueloop_report::Stage`), in ns; empty without cycles.csv.
    pub latency_ns: BTreeMap<String, Percentiles>,
}

/// One side of the wake-up comparison.
#[derive(Debug, Clone, Serialize)]
pub struct WakeSide {
    /// Actual − ideal wake-up (ns).
    pub tick_lateness: Percentiles,
    /// |actual − nominal period| (ns).
    pub period_jitter: Percentiles,
    /// Wake-ups.
    pub ticks: u64,
    /// Wake-ups past the deadline.
    pub deadline_misses: u64,
    /// Their share of the wake-ups.
    pub deadline_miss_rate: f64,
}

/// The loop's cost over the OS's own periodic wake-up.
#[derive(Debug, Clone, Serialize)]
pub struct OverheadNs {
    /// On the tick lateness.
    pub tick_lateness: Overhead,
    /// On the period jitter.
    pub period_jitter: Overhead,
}

/// The plant's empty wake-ups before the loop against the loop's own.
#[derive(Debug, Clone, Serialize)]
pub struct TimingComparison {
    /// The empty wake-ups.
    pub baseline: WakeSide,
    /// The loop's.
    pub loop_timing: WakeSide,
    /// Loop minus baseline.
    pub overhead_ns: OverheadNs,
}

/// Who drove the arm and every period without control (plant.json).
#[derive(Debug, Clone, Serialize)]
pub struct Control {
    /// Commands refused as impostors.
    pub impostor_commands: u64,
    /// Records the recorder could not keep.
    pub records_dropped: u64,
    /// Whether the plant was bound to its controllers (a run key, expected pids).
    pub bound: bool,
    /// Commands refused as unbound.
    pub unbound_commands: u64,
    /// Processes that wrote a command board without being bound.
    pub foreign_writers: Vec<ForeignWriter>,
    /// Periods without control.
    pub uncontrolled: Vec<UncontrolledSpan>,
    /// Those past the listed ones.
    pub uncontrolled_not_listed: u64,
    /// How many periods without control.
    pub uncontrolled_periods: u64,
    /// Cycles without control.
    pub uncontrolled_cycles: u64,
    /// Whether the last cycle was under control.
    pub ended_in_control: bool,
    /// The law the configuration named (the report's `variant` is the one applied last).
    pub configured_variant: String,
    /// The source active at the end.
    pub final_source: u32,
    /// Each source's commands.
    pub sources: Vec<SourceTally>,
    /// Every change of the applied law.
    pub law_changes: Vec<LawChange>,
    /// Those past the listed ones.
    pub law_changes_not_listed: u64,
    /// The sources driven by an external controller.
    pub external_sources: Vec<u32>,
}

/// What retention kept and deleted.
#[derive(Debug, Clone, Serialize)]
pub struct Retention {
    /// `record.keep_mib`.
    pub keep_mib: u64,
    /// `record.keep_hours`.
    pub keep_hours: f64,
    /// Parts deleted.
    pub deleted_parts: u64,
    /// Their bytes.
    pub deleted_bytes: u64,
    /// Per family whose oldest parts are gone, the first part kept.
    pub first_kept_part: BTreeMap<String, u32>,
    /// Where the whole-run figures come from: `plant.json` or `trajectory.csv`.
    pub figures_from: String,
}

/// What only the launcher and its processes know.
#[derive(Debug, Clone, Serialize)]
pub struct Launched {
    /// The plant's end figures.
    #[serde(flatten)]
    pub plant: Option<PlantEnd>,
    /// Stopped before its duration (by the plant's word, or the launcher's interrupt).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<bool>,
    /// The supervisor's share of a core.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supervisor_cpu_share: Option<f64>,
    /// Heap allocations each process's loop made after its first cycle.
    pub loop_allocations: LoopAllocations,
    /// Every restart the launcher made or declined.
    pub restarts: Vec<Restart>,
    /// Why the plant failed, when it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant_failure: Option<String>,
    /// Why the run lost control of the arm, when it did (it then exits non-zero).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control_lost: Option<String>,
    /// The run directory (`null` once a scratch directory was removed).
    pub out_dir: Option<String>,
    /// The scratch directory removed after the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scratch_removed: Option<String>,
}

/// One restart the launcher made (or declined).
#[derive(Debug, Clone, Serialize)]
pub struct Restart {
    /// The process that stopped.
    pub process: &'static str,
    /// Seconds since the launcher started the children.
    pub at_s: f64,
    /// How it stopped (`killed by signal 9`, `exit status 2`).
    pub status: String,
    /// Whether a new one was started.
    pub restarted: bool,
    /// Why not, when it was not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_restarted_because: Option<String>,
    /// Seconds waited before the new one was started (the restart backoff).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backoff_s: Option<f64>,
}

/// The plant's end figures (plant.json).
#[derive(Debug, Clone, Serialize)]
pub struct PlantEnd {
    /// τ at the end, per joint (zero: the drives end at zero torque).
    pub final_tau: Vec<f64>,
    /// Cycles per second of loop time.
    pub cycles_per_s: f64,
    /// Ticks skipped by the clock.
    pub overruns: u64,
    /// Publications that failed.
    pub publish_failures: u64,
    /// Lockstep samples sent again.
    pub sample_resends: u64,
}

/// Heap allocations in each process's loop (`null`: that process left no figures).
#[derive(Debug, Clone, Serialize)]
pub struct LoopAllocations {
    /// The plant's hard thread.
    pub plant: Option<Allocations>,
    /// The controller's hard thread.
    pub controller: Option<Allocations>,
    /// The supervisor's loop.
    pub supervisor: Option<Allocations>,
    /// The supervisor's record path.
    pub supervisor_record_path: Option<Allocations>,
}

impl RunReport {
    /// Its JSON.
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }
}
