//! The report of a run directory, rebuilt from the files the run left.

use crate::artifacts::{
    read_csv, read_json_if_present, BaselineRow, ControllerFile, CycleRow, PlantFile,
    SupervisorFile, TrajectoryRow, BASELINE_CSV, CONTROLLER_JSON, CYCLES_CSV, PLANT_JSON,
    SUPERVISOR_JSON, TRAJECTORY_CSV,
};
use crate::run_report::{
    Control, Counts, HandoverSwitch, OverheadNs, RefusedSwap, Retention, RunReport, Switch,
    TimingComparison, WakeSide,
};
use crate::{
    latency_report, Overhead, Percentiles, ReportError, StageHistograms, WakeTiming,
    WakeTimingBuilder,
};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::Path;
use std::path::PathBuf;
use torqueloop_config::Config;
use torqueloop_cycle::{CycleSample, MetricsAccumulator};
use torqueloop_proto::{cycle_flags, CycleRecord};

/// The loop's event counts over recorded cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct LoopCounts {
    /// Records.
    pub cycles: u64,
    /// Cycles without a valid command by the deadline.
    pub deadline_misses: u64,
    /// Commands refused.
    pub rejected_commands: u64,
    /// Cycles where some |u_i| ≥ T_i.
    pub saturated_cycles: u64,
    /// Cycles at safe (zero) torque.
    pub safe_torque_cycles: u64,
    /// Cycles where the last valid torque was held.
    pub held_cycles: u64,
    /// Seqs missing between records (the recorder fell behind).
    pub records_lost: u64,
    /// Cycles where a command was refused as an impostor (a source id claimed from a port
    /// that is not that source's).
    #[serde(default)]
    pub impostor_cycles: u64,
    /// Cycles where a command was refused as unbound (its board's writer is not a process the
    /// plant is bound to).
    #[serde(default)]
    pub unbound_cycles: u64,
}

impl LoopCounts {
    /// Counts over `records` (in seq order).
    pub fn of(records: &[CycleRecord]) -> Self {
        let mut c = Self::default();
        let mut previous = None;
        for r in records {
            c.push(r, previous);
            previous = Some(r.seq);
        }
        c
    }

    /// Counts one more record; `previous_seq` is the seq of the record before it, if any.
    pub fn push(&mut self, r: &CycleRecord, previous_seq: Option<u64>) {
        self.cycles += 1;
        self.deadline_misses += u64::from(r.flags & cycle_flags::DEADLINE_MISSED != 0);
        self.safe_torque_cycles += u64::from(r.flags & cycle_flags::SAFE_TORQUE != 0);
        self.held_cycles += u64::from(r.flags & cycle_flags::HELD != 0);
        self.saturated_cycles += u64::from(r.saturated != 0);
        self.rejected_commands += u64::from(r.rejected_count);
        self.impostor_cycles +=
            u64::from(r.rejected & torqueloop_proto::reject_reason::IMPOSTOR != 0);
        self.unbound_cycles +=
            u64::from(r.rejected & torqueloop_proto::reject_reason::UNBOUND != 0);
        if let Some(p) = previous_seq {
            self.records_lost += r.seq.saturating_sub(p + 1);
        }
    }
}

fn require(dir: &Path, name: &'static str) -> Result<PathBuf, ReportError> {
    let path = dir.join(name);
    // A growing file whose first part retention deleted is still there, from a later part.
    if path.is_file() || !crate::parts::readable_parts(&path).is_empty() {
        Ok(path)
    } else {
        Err(ReportError::NoRun {
            dir: dir.display().to_string(),
            missing: name,
        })
    }
}

/// Reads a trajectory.csv ([`TrajectoryRow`]) into memory (for plots; the report streams it).
pub fn read_trajectory_csv(path: &Path) -> Result<Vec<CycleSample>, ReportError> {
    read_csv::<TrajectoryRow>(path)?.collect()
}

/// Rebuilds the report of the run in `dir` from its files, streaming them (fixed memory
/// however long the run): the closed-loop figures from trajectory.csv, the counts and latency
/// percentiles from cycles.csv (when the run had a supervisor; else the counts the plant
/// recorded in plant.json), under the run's config.toml.
///
/// A run cut short — its plant killed, or the machine gone — has a plant.json that is not
/// `complete` (or none): the report says so (`cut_short: true`, `cut_short_reason`) and is
/// built from whatever rows reached the disk.
pub fn rebuild_report(dir: &Path) -> Result<RunReport, ReportError> {
    let config_path = require(dir, "config.toml")?;
    let cfg = Config::load(&config_path, &[]).map_err(|e| ReportError::Malformed {
        path: config_path.display().to_string(),
        line: 0,
        what: e.to_string(),
    })?;
    let trajectory_path = require(dir, TRAJECTORY_CSV)?;
    // The arm's torque limits: the paper's board, or the `[robot]` URDF's (which must still
    // be where the run's config.toml names it).
    let rig = torqueloop_cycle::Rig::of(&cfg).map_err(|e| ReportError::Malformed {
        path: config_path.display().to_string(),
        line: 0,
        what: e.to_string(),
    })?;
    let mut metrics = MetricsAccumulator::new(rig.torque_limit(), &cfg.metrics);
    let mut samples = read_csv::<TrajectoryRow>(&trajectory_path)?;
    for row in samples.by_ref() {
        metrics.push(&row?);
    }
    let mut torn_rows = samples.torn_rows();
    let trajectory_first_part = samples.first_part_index();
    let metrics = metrics.metrics(cfg.controller.variant.id(), cfg.r#loop.period_s);
    let plant: Option<PlantFile> = read_json_if_present(&dir.join(PLANT_JSON))?;
    // Retention deleted the oldest rows: the plant's own figures (kept as the run went)
    // cover the whole run, the rows only what is left.
    let whole_run_metrics = plant
        .as_ref()
        .filter(|p| trajectory_first_part > 0 || p.lost_writes.contains_key(TRAJECTORY_CSV))
        .map(|p| &p.metrics);
    let mut metrics = whole_run_metrics.unwrap_or(&metrics).clone();
    let mode = match cfg.plant.mode {
        torqueloop_config::RunMode::Realtime => "realtime",
        torqueloop_config::RunMode::Lockstep => "lockstep",
    };
    let supervisor: Option<SupervisorFile> = read_json_if_present(&dir.join(SUPERVISOR_JSON))?;
    let controller: Option<ControllerFile> = read_json_if_present(&dir.join(CONTROLLER_JSON))?;
    // Handovers name the law applied on their effective cycle, read off cycles.csv below.
    let mut handover_variants: BTreeMap<u64, Option<u32>> = plant
        .iter()
        .flat_map(|p| p.handovers.iter())
        .filter_map(|h| h.effective_seq)
        .map(|seq| (seq, None))
        .collect();
    let cycles_path = dir.join(CYCLES_CSV);
    let (counts, timing) = if cycles_path.is_file() {
        let period_ns = cfg.timing().period_ns;
        let mut counts = LoopCounts::default();
        let mut stages = StageHistograms::new();
        let mut wake = WakeTimingBuilder::new(period_ns);
        let mut previous = None;
        let mut rows = read_csv::<CycleRow>(&cycles_path)?;
        let cycles_first_part = rows.first_part_index();
        for row in rows.by_ref() {
            let r = CycleRecord::from(row?);
            counts.push(&r, previous);
            stages.push(&r);
            wake.record(&r);
            if let Some(v) = handover_variants.get_mut(&r.seq) {
                *v = Some(r.variant);
            }
            previous = Some(r.seq);
        }
        torn_rows += rows.torn_rows();
        let mut latency = latency_report(&stages.into_map());
        let rows_missing = |sup: &SupervisorFile| {
            cycles_first_part > 0 || sup.lost_writes.contains_key(CYCLES_CSV)
        };
        if let Some(sup) = supervisor.as_ref().filter(|s| rows_missing(s)) {
            // Retention deleted the oldest rows, or the disk refused some: the supervisor's
            // own counts and percentiles (kept as it went) cover the whole run.
            counts = sup.counts;
            latency = sup.latency_ns.clone();
        }
        let baseline_path = dir.join(BASELINE_CSV);
        let timing = if baseline_path.is_file() {
            let deadline_ns = cfg.timing().deadline_ns;
            let mut base = WakeTimingBuilder::new(period_ns);
            for row in read_csv::<BaselineRow>(&baseline_path)? {
                let row = row?;
                let late = row.actual_tick_ns.saturating_sub(row.ideal_tick_ns);
                base.tick(row.ideal_tick_ns, row.actual_tick_ns, late > deadline_ns);
            }
            let (base, run) = (base.finish(), wake.finish());
            let side = |t: &WakeTiming| WakeSide {
                tick_lateness: Percentiles::of(&t.tick_lateness),
                period_jitter: Percentiles::of(&t.period_jitter),
                ticks: t.ticks,
                deadline_misses: t.misses,
                deadline_miss_rate: t.miss_rate(),
            };
            let (baseline, loop_timing) = (side(&base), side(&run));
            let overhead_ns = OverheadNs {
                tick_lateness: Overhead::between(
                    &loop_timing.tick_lateness,
                    &baseline.tick_lateness,
                ),
                period_jitter: Overhead::between(
                    &loop_timing.period_jitter,
                    &baseline.period_jitter,
                ),
            };
            Some(TimingComparison {
                baseline,
                loop_timing,
                overhead_ns,
            })
        } else {
            None
        };
        let counts = Counts {
            deadline_misses: counts.deadline_misses,
            rejected_commands: counts.rejected_commands,
            safe_torque_cycles: counts.safe_torque_cycles,
            held_cycles: counts.held_cycles,
            records_lost: Some(counts.records_lost),
            impostor_cycles: Some(counts.impostor_cycles),
            unbound_cycles: Some(counts.unbound_cycles),
            latency_ns: latency,
        };
        (counts, timing)
    } else {
        let plant = plant.as_ref().ok_or_else(|| ReportError::NoRun {
            dir: dir.display().to_string(),
            missing: PLANT_JSON,
        })?;
        let counts = Counts {
            deadline_misses: plant.deadline_misses,
            rejected_commands: plant.rejected_commands,
            safe_torque_cycles: plant.safe_torque_cycles,
            held_cycles: plant.held_cycles,
            records_lost: None,
            impostor_cycles: None,
            unbound_cycles: None,
            latency_ns: BTreeMap::new(),
        };
        (counts, None)
    };
    // Who drove the arm, and every period without control. The law that ended the run, as
    // applied (a swap, a handover or an external controller changes it), is the report's
    // `variant`; the configured one stays as `configured_variant`.
    let control = plant.as_ref().map(|p| {
        if let Some(law) = &p.final_variant {
            metrics.variant.clone_from(law);
        }
        Control {
            impostor_commands: p.impostor_commands,
            records_dropped: p.records_dropped,
            bound: p.bound,
            unbound_commands: p.unbound_commands,
            foreign_writers: p.foreign_writers.clone(),
            uncontrolled: p.uncontrolled.clone(),
            uncontrolled_not_listed: p.uncontrolled_not_listed,
            uncontrolled_periods: p.uncontrolled_periods,
            uncontrolled_cycles: p.uncontrolled_cycles,
            ended_in_control: p.ended_in_control,
            configured_variant: cfg.controller.variant.id().to_owned(),
            final_source: p.final_source,
            sources: p.sources.clone(),
            law_changes: p.law_changes.clone(),
            law_changes_not_listed: p.law_changes_not_listed,
            external_sources: p
                .sources
                .iter()
                .filter(|t| t.law.as_deref() == Some(torqueloop_control::Variant::EXTERNAL_NAME))
                .filter_map(|t| t.source)
                .collect(),
        }
    });
    let cut_short = match &plant {
        None => Some("the run left no plant.json: the plant was killed before its first second"),
        Some(p) if !p.complete => Some(
            "plant.json is not complete: the plant was killed or the host stopped; the figures cover the rows that reached the disk",
        ),
        Some(_) => None,
    };
    // What the disk refused and what retention deleted, per file.
    let mut lost = BTreeMap::new();
    let mut deleted = crate::parts::Deleted::default();
    if let Some(p) = &plant {
        lost.extend(p.lost_writes.clone());
        deleted.parts += p.retention_deleted.parts;
        deleted.bytes += p.retention_deleted.bytes;
    }
    if let Some(s) = &supervisor {
        lost.extend(s.lost_writes.clone());
        deleted.parts += s.retention_deleted.parts;
        deleted.bytes += s.retention_deleted.bytes;
    }
    let first_kept_part: BTreeMap<String, u32> = crate::parts::run_families(dir)
        .iter()
        .filter_map(|f| {
            let i = crate::parts::first_kept_index(f).filter(|&i| i > 0)?;
            let name = f.strip_prefix(dir).unwrap_or(f).display().to_string();
            Some((name, i))
        })
        .collect();
    let retention = Retention {
        keep_mib: cfg.record.keep_mib,
        keep_hours: cfg.record.keep_hours,
        deleted_parts: deleted.parts,
        deleted_bytes: deleted.bytes,
        first_kept_part,
        figures_from: if whole_run_metrics.is_some() {
            PLANT_JSON
        } else {
            TRAJECTORY_CSV
        }
        .to_owned(),
    };
    // What the OS granted each process of its real-time settings.
    let mut rt = Map::new();
    for process in ["plant", "controller", "supervisor"] {
        let path = dir.join(crate::artifacts::rt_json(process));
        if let Ok(Some(v)) = read_json_if_present::<Value>(&path) {
            rt.insert(process.into(), v);
        }
    }
    let swaps = swaps(controller.as_ref(), plant.as_ref(), &handover_variants);
    Ok(RunReport {
        metrics,
        mode: mode.to_owned(),
        arm: crate::run_report::Arm::of(&rig),
        counts,
        timing,
        control,
        cut_short: cut_short.is_some(),
        cut_short_reason: cut_short.map(str::to_owned),
        torn_rows,
        lost_writes: lost,
        retention,
        rt,
        swap_stats: crate::swap_stats(&swaps),
        swaps,
        launched: None,
    })
}

/// [`rebuild_report`] as JSON.
pub fn rebuild(dir: &Path) -> Result<Value, ReportError> {
    rebuild_report(dir).map(|r| r.to_json())
}

/// Every swap (controller.json: carried out and refused), handover and fallback (plant.json)
/// of the run, in one list. A handover's `variant` is the law of the command applied on its
/// effective cycle (from cycles.csv, when the run has one).
fn swaps(
    controller: Option<&ControllerFile>,
    plant: Option<&PlantFile>,
    handover_variants: &BTreeMap<u64, Option<u32>>,
) -> Vec<Switch> {
    let mut swaps = Vec::new();
    if let Some(controller) = controller {
        swaps.extend(controller.swaps.iter().cloned().map(Switch::Swap));
        swaps.extend(controller.refused_swaps.iter().map(|r| {
            Switch::Refused(RefusedSwap {
                variant: r.variant.clone(),
                requested_seq: r.requested_seq,
                effective_seq: None,
                latency_cycles: None,
                bump: None,
                refused: r.refused.clone(),
            })
        }));
    }
    if let Some(plant) = plant {
        swaps.extend(plant.handovers.iter().map(|h| {
            let variant = h
                .effective_seq
                .and_then(|seq| handover_variants.get(&seq).copied().flatten())
                .and_then(torqueloop_control::Variant::wire_name);
            Switch::Handover(HandoverSwitch {
                event: h.clone(),
                variant,
            })
        }));
    }
    swaps
}
