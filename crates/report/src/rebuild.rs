//! The report of a run directory, rebuilt from the files the run left.

use crate::{
    latency_report, read_baseline_csv, read_cycles_csv, stage_histograms, Overhead, Percentiles,
    ReportError, WakeTiming,
};
use serde::Serialize;
use serde_json::{json, Map, Value};
use std::path::Path;
use torqueloop_config::Config;
use torqueloop_model::Vector;
use torqueloop_proto::{cycle_flags, CycleRecord};
use torqueloop_sim::{CycleSample, Metrics};

/// The loop's event counts over recorded cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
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
}

impl LoopCounts {
    /// Counts over `records` (in seq order).
    pub fn of(records: &[CycleRecord]) -> Self {
        let mut c = Self::default();
        let mut previous: Option<u64> = None;
        for r in records {
            c.cycles += 1;
            c.deadline_misses += u64::from(r.flags & cycle_flags::DEADLINE_MISSED != 0);
            c.safe_torque_cycles += u64::from(r.flags & cycle_flags::SAFE_TORQUE != 0);
            c.held_cycles += u64::from(r.flags & cycle_flags::HELD != 0);
            c.saturated_cycles += u64::from(r.saturated != 0);
            c.rejected_commands += u64::from(r.rejected_count);
            if let Some(p) = previous {
                c.records_lost += r.seq.saturating_sub(p + 1);
            }
            previous = Some(r.seq);
        }
        c
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn require<'a>(
    dir: &Path,
    name: &'static str,
    buf: &'a mut std::path::PathBuf,
) -> Result<&'a Path, ReportError> {
    *buf = dir.join(name);
    if buf.is_file() {
        Ok(buf.as_path())
    } else {
        Err(ReportError::NoRun {
            dir: dir.display().to_string(),
            missing: name,
        })
    }
}

/// Reads a trajectory.csv (`torqueloop_sim::CycleSample::CSV_HEADER`).
pub fn read_trajectory_csv(path: &Path) -> Result<Vec<CycleSample>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let malformed = |line: usize, what: String| ReportError::Malformed {
        path: path.display().to_string(),
        line,
        what,
    };
    let mut lines = text.lines();
    if lines.next() != Some(CycleSample::CSV_HEADER) {
        return Err(malformed(1, "not the trajectory.csv header".into()));
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != 20 {
            return Err(malformed(n, format!("{} fields, expected 20", cells.len())));
        }
        let mut x = [0.0f64; 17];
        for (k, slot) in x.iter_mut().enumerate() {
            *slot = cells[k + 2].parse().map_err(|_| {
                malformed(
                    n,
                    format!("field {} = {:?} is not a number", k + 3, cells[k + 2]),
                )
            })?;
        }
        let seq = cells[0]
            .parse()
            .map_err(|_| malformed(n, format!("seq {:?} is not an integer", cells[0])))?;
        let t = cells[1]
            .parse()
            .map_err(|_| malformed(n, format!("t {:?} is not a number", cells[1])))?;
        let saturated = cells[19]
            .parse()
            .map_err(|_| malformed(n, format!("saturated {:?} is not an integer", cells[19])))?;
        let mut theta_hat = [0.0; 7];
        theta_hat.copy_from_slice(&x[10..17]);
        out.push(CycleSample {
            seq,
            t,
            q: [x[0], x[1]],
            qd: [x[2], x[3]],
            error: [x[4], x[5]],
            u: [x[6], x[7]],
            tau: [x[8], x[9]],
            theta_hat,
            saturated,
        });
    }
    Ok(out)
}

/// Rebuilds the JSON report of the run in `dir` from its files: the closed-loop figures from
/// trajectory.csv, the counts and latency percentiles from cycles.csv (when the run had a
/// supervisor; else the counts the plant recorded in plant.json), under the run's config.toml.
pub fn rebuild(dir: &Path) -> Result<Value, ReportError> {
    let mut buf = std::path::PathBuf::new();
    let config_path = require(dir, "config.toml", &mut buf)?.to_path_buf();
    let cfg = Config::load(&config_path, &[]).map_err(|e| ReportError::Malformed {
        path: config_path.display().to_string(),
        line: 0,
        what: e.to_string(),
    })?;
    let trajectory_path = require(dir, "trajectory.csv", &mut buf)?.to_path_buf();
    let samples = read_trajectory_csv(&trajectory_path)?;
    let metrics = Metrics::from_samples(
        &samples,
        cfg.controller.variant.id(),
        cfg.r#loop.period_s,
        Vector::<2>::from(cfg.board.torque_limit),
        &cfg.metrics,
    );
    let mut report: Map<String, Value> = match serde_json::to_value(&metrics) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    };
    let mode = match cfg.plant.mode {
        torqueloop_config::RunMode::Realtime => "realtime",
        torqueloop_config::RunMode::Lockstep => "lockstep",
    };
    report.insert("mode".into(), json!(mode));
    let cycles_path = dir.join("cycles.csv");
    let mut records = Vec::new();
    if cycles_path.is_file() {
        records = read_cycles_csv(&cycles_path)?;
        let counts = LoopCounts::of(&records);
        report.insert("deadline_misses".into(), json!(counts.deadline_misses));
        report.insert("rejected_commands".into(), json!(counts.rejected_commands));
        report.insert(
            "safe_torque_cycles".into(),
            json!(counts.safe_torque_cycles),
        );
        report.insert("held_cycles".into(), json!(counts.held_cycles));
        report.insert("records_lost".into(), json!(counts.records_lost));
        report.insert(
            "latency_ns".into(),
            json!(latency_report(&stage_histograms(&records))),
        );
        let period_ns = (cfg.r#loop.period_s * 1e9).round() as u64;
        let baseline_path = dir.join("baseline.csv");
        if baseline_path.is_file() {
            let deadline_ns = (cfg.r#loop.period_s * cfg.plant.deadline_fraction * 1e9) as u64;
            let base =
                WakeTiming::of_ticks(&read_baseline_csv(&baseline_path)?, period_ns, deadline_ns);
            let run = WakeTiming::of_records(&records, period_ns);
            let side = |t: &WakeTiming| {
                json!({
                    "tick_lateness": Percentiles::of(&t.tick_lateness),
                    "period_jitter": Percentiles::of(&t.period_jitter),
                    "ticks": t.ticks,
                    "deadline_misses": t.misses,
                    "deadline_miss_rate": t.miss_rate(),
                })
            };
            report.insert("baseline".into(), side(&base));
            report.insert("loop_timing".into(), side(&run));
            report.insert(
                "overhead_ns".into(),
                json!({
                    "tick_lateness": Overhead::between(
                        &Percentiles::of(&run.tick_lateness),
                        &Percentiles::of(&base.tick_lateness)
                    ),
                    "period_jitter": Overhead::between(
                        &Percentiles::of(&run.period_jitter),
                        &Percentiles::of(&base.period_jitter)
                    ),
                }),
            );
        }
    } else {
        let plant_path = require(dir, "plant.json", &mut buf)?.to_path_buf();
        let text = std::fs::read_to_string(&plant_path).map_err(io(&plant_path))?;
        let plant: Value = serde_json::from_str(&text).map_err(|e| ReportError::Malformed {
            path: plant_path.display().to_string(),
            line: e.line(),
            what: e.to_string(),
        })?;
        for key in [
            "deadline_misses",
            "rejected_commands",
            "safe_torque_cycles",
            "held_cycles",
        ] {
            report.insert(key.into(), plant.get(key).cloned().unwrap_or(json!(0)));
        }
        report.insert("latency_ns".into(), json!({}));
    }
    let swaps = swaps(dir, &records)?;
    report.insert("swap_stats".into(), crate::swap_stats(&swaps));
    report.insert("swaps".into(), Value::Array(swaps));
    Ok(Value::Object(report))
}

/// A JSON file of the run, if it left one.
fn optional_json(dir: &Path, name: &str) -> Result<Option<Value>, ReportError> {
    let path = dir.join(name);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| ReportError::Malformed {
            path: path.display().to_string(),
            line: e.line(),
            what: e.to_string(),
        })
}

/// Every swap (controller.json: carried out and refused), handover and fallback (plant.json)
/// of the run, in one list; each entry's `kind` says which. A handover's `variant` is the law
/// of the command applied on its effective cycle (from cycles.csv, when the run has one).
fn swaps(dir: &Path, records: &[CycleRecord]) -> Result<Vec<Value>, ReportError> {
    let mut swaps = Vec::new();
    if let Some(controller) = optional_json(dir, "controller.json")? {
        swaps.extend(
            controller["swaps"]
                .as_array()
                .into_iter()
                .flatten()
                .cloned(),
        );
        for r in controller["refused_swaps"].as_array().into_iter().flatten() {
            swaps.push(json!({
                "kind": "swap",
                "variant": r["variant"],
                "requested_seq": r["requested_seq"],
                "effective_seq": null,
                "latency_cycles": null,
                "bump": null,
                "refused": r["refused"],
            }));
        }
    }
    if let Some(plant) = optional_json(dir, "plant.json")? {
        for h in plant["handovers"].as_array().into_iter().flatten() {
            let mut h = h.clone();
            let variant = h["effective_seq"]
                .as_u64()
                .and_then(|seq| records.iter().find(|r| r.seq == seq))
                .and_then(|r| u8::try_from(r.variant).ok())
                .and_then(torqueloop_control::Variant::from_wire_id)
                .map(|v| v.id());
            h["variant"] = json!(variant);
            swaps.push(h);
        }
    }
    Ok(swaps)
}
