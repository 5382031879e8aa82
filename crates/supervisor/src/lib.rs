//! The supervisor process: subscribes to the plant's cycle records and the controllers' status,
//! keeps an HdrHistogram per loop stage, prints one summary line per second, notices dead peers,
//! and at the end writes the histograms as HdrHistogram interval logs, the cycles as CSV and a
//! JSON report. It is never on the loop's path: it only reads (safe-overflow subscribers), so if
//! it stalls, dies or restarts, the loop goes on.
#![deny(missing_docs)]

use anyhow::Context;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2Serializer;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime};
use torqueloop_config::Config;
use torqueloop_proto::{cycle_flags, ipc, nodes, CycleRecord};
use torqueloop_rt::Shutdown;

/// The loop stages the supervisor measures, in report order.
pub const STAGES: [&str; 5] = [
    "tick_lateness",
    "period",
    "sample_to_controller",
    "compute",
    "round_trip",
];

/// Percentiles of one stage (ns).
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq)]
pub struct StageSummary {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest value.
    pub max: u64,
    /// Values recorded.
    pub count: u64,
}

/// Summarises a histogram.
pub fn summarize(h: &Histogram<u64>) -> StageSummary {
    StageSummary {
        p50: h.value_at_quantile(0.5),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
        count: h.len(),
    }
}

/// The values each stage takes from one record (`None` where the record has no such value).
pub fn stage_values(r: &CycleRecord, previous: Option<&CycleRecord>) -> [Option<u64>; 5] {
    let lockstep = r.flags & cycle_flags::LOCKSTEP != 0;
    let lateness = (!lockstep).then(|| r.actual_tick_ns.saturating_sub(r.ideal_tick_ns));
    let period = previous
        .filter(|p| p.seq + 1 == r.seq && !lockstep)
        .map(|p| r.actual_tick_ns.saturating_sub(p.actual_tick_ns));
    let applied = r.flags & cycle_flags::APPLIED != 0;
    let to_ctl = applied.then(|| r.controller_receive_ns.saturating_sub(r.sample_publish_ns));
    let compute = applied.then(|| r.controller_send_ns.saturating_sub(r.controller_receive_ns));
    let rtt = applied.then(|| r.command_arrival_ns.saturating_sub(r.sample_publish_ns));
    [lateness, period, to_ctl, compute, rtt]
}

/// The supervisor's report (`supervisor.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SupervisorReport {
    /// Records received.
    pub cycles_seen: u64,
    /// Records lost (seq gaps: the supervisor fell behind by more than the buffer).
    pub records_lost: u64,
    /// Cycles with a deadline miss.
    pub deadline_misses: u64,
    /// Commands refused.
    pub rejected_commands: u64,
    /// Cycles where some |u_i| ≥ T_i.
    pub saturated_cycles: u64,
    /// Cycles at safe torque.
    pub safe_torque_cycles: u64,
    /// Per stage percentiles (ns).
    pub latency_ns: BTreeMap<String, StageSummary>,
    /// Peers seen dying.
    pub dead_peers: Vec<String>,
    /// Heap allocations after the first record, all of them: the per-second work (interval
    /// histograms, peer listing, the live line) allocates.
    pub loop_allocations: torqueloop_rt::AllocationCounts,
    /// Of those, the ones made while receiving and recording cycle records (none).
    pub record_path_allocations: torqueloop_rt::AllocationCounts,
}

struct Stage {
    total: Histogram<u64>,
    interval: Histogram<u64>,
    intervals: Vec<(Duration, Histogram<u64>)>,
}

impl Stage {
    fn new() -> Self {
        let h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
        Self {
            total: h.clone(),
            interval: h,
            intervals: Vec::new(),
        }
    }
    fn record(&mut self, v: u64) {
        let v = v.max(1);
        let _ = self.total.record(v);
        let _ = self.interval.record(v);
    }
}

/// Runs until a shutdown request; writes its files into `out` if given.
pub fn run(
    cfg: &Config,
    shutdown: &Shutdown,
    quiet: bool,
    out: Option<&Path>,
) -> anyhow::Result<SupervisorReport> {
    let instance = cfg.ipc.instance.as_str();
    let node = ipc::node(instance, nodes::SUPERVISOR).map_err(anyhow::Error::msg)?;
    // Status first: the launcher's plant starts once the cycle subscriber exists, and a
    // subscriber that appears after the loop has started makes the publisher build a connection
    // (and allocate) on its next send.
    let status = ipc::status(&node, instance).map_err(anyhow::Error::msg)?;
    let status_sub = status
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to status: {e:?}"))?;
    let cycle = ipc::cycle(&node, instance).map_err(anyhow::Error::msg)?;
    let cycle_sub = cycle
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to cycle records: {e:?}"))?;
    if cfg.rt.supervisor_core >= 0 {
        let outcome = torqueloop_rt::apply(&torqueloop_rt::RtRequest {
            core: usize::try_from(cfg.rt.supervisor_core).ok(),
            ..Default::default()
        });
        eprintln!("supervisor: {outcome}");
    }

    let mut stages: Vec<Stage> = STAGES.iter().map(|_| Stage::new()).collect();
    let mut records: Vec<CycleRecord> = Vec::with_capacity(cfg.cycles() as usize);
    let mut previous: Option<CycleRecord> = None;
    let (mut seen, mut lost, mut misses, mut rejected, mut saturated, mut safe) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let mut second_misses = 0u64;
    let started = Instant::now();
    let mut next_second = started + Duration::from_secs(1);
    let mut peers_seen = [false; 2];
    let mut dead_peers = Vec::new();
    let mut last_error = 0.0f64;
    let mut stop_requested_at: Option<Instant> = None;
    let mut allocations_mark = None;
    let mut record_path = torqueloop_rt::AllocationCounts::default();
    loop {
        let mut got = 0;
        // Counted from the batch after the first record: connecting to the plant allocates.
        let counting = allocations_mark.is_some();
        let before = torqueloop_rt::AllocationCounts::now();
        while let Ok(Some(r)) = cycle_sub.receive() {
            let r = *r;
            got += 1;
            seen += 1;
            if let Some(p) = &previous {
                if r.seq > p.seq + 1 {
                    lost += r.seq - p.seq - 1;
                }
            }
            for (stage, v) in stages.iter_mut().zip(stage_values(&r, previous.as_ref())) {
                if let Some(v) = v {
                    stage.record(v);
                }
            }
            if r.flags & cycle_flags::DEADLINE_MISSED != 0 {
                misses += 1;
                second_misses += 1;
            }
            if r.flags & cycle_flags::SAFE_TORQUE != 0 {
                safe += 1;
            }
            if r.saturated != 0 {
                saturated += 1;
            }
            rejected += u64::from(r.rejected_count);
            last_error = r.error[0].hypot(r.error[1]);
            records.push(r);
            previous = Some(r);
            allocations_mark.get_or_insert_with(torqueloop_rt::AllocationCounts::now);
        }
        if counting {
            let spent = before.elapsed();
            record_path.requests += spent.requests;
            record_path.system += spent.system;
        }
        while let Ok(Some(_)) = status_sub.receive() {}
        let now = Instant::now();
        if now >= next_second {
            let at = next_second - Duration::from_secs(1) - started;
            for s in stages.iter_mut() {
                s.intervals.push((at, s.interval.clone()));
                s.interval.reset();
            }
            if !quiet {
                let lat = &stages[0].intervals.last().map(|(_, h)| summarize(h));
                let rtt = &stages[4].intervals.last().map(|(_, h)| summarize(h));
                println!(
                    "T+{:>4}s cycles {:>7} | tick late p99 {:>7} max {:>7} us | rtt p99 {:>7} max {:>7} us | misses {:>4} (+{}) rejected {:>4} | ‖q̄‖ {:.5} rad",
                    at.as_secs() + 1,
                    seen,
                    lat.map_or(0.0, |s| s.p99 as f64 / 1e3),
                    lat.map_or(0.0, |s| s.max as f64 / 1e3),
                    rtt.map_or(0.0, |s| s.p99 as f64 / 1e3),
                    rtt.map_or(0.0, |s| s.max as f64 / 1e3),
                    misses,
                    second_misses,
                    rejected,
                    last_error
                );
            }
            second_misses = 0;
            next_second += Duration::from_secs(1);
            for (i, name) in [nodes::PLANT, nodes::CONTROLLER].iter().enumerate() {
                let alive = ipc::node_alive(instance, name);
                if alive {
                    peers_seen[i] = true;
                } else if peers_seen[i] {
                    peers_seen[i] = false;
                    eprintln!("supervisor: {name} is gone (its node is dead or was removed)");
                    dead_peers.push(name.to_string());
                }
            }
        }
        if shutdown.requested() {
            // Drain what is still queued, then stop.
            let at = *stop_requested_at.get_or_insert(now);
            if got == 0 || now - at > Duration::from_millis(500) {
                break;
            }
            continue;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let at = next_second - Duration::from_secs(1) - started;
    for s in stages.iter_mut() {
        if !s.interval.is_empty() {
            s.intervals.push((at, s.interval.clone()));
        }
    }
    let report = SupervisorReport {
        cycles_seen: seen,
        records_lost: lost,
        deadline_misses: misses,
        rejected_commands: rejected,
        saturated_cycles: saturated,
        safe_torque_cycles: safe,
        latency_ns: STAGES
            .iter()
            .zip(&stages)
            .map(|(n, s)| (n.to_string(), summarize(&s.total)))
            .collect(),
        dead_peers,
        loop_allocations: allocations_mark
            .map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed),
        record_path_allocations: record_path,
    };
    if let Some(dir) = out {
        write_files(dir, &stages, &records, &report)?;
    }
    Ok(report)
}

fn write_files(
    dir: &Path,
    stages: &[Stage],
    records: &[CycleRecord],
    report: &SupervisorReport,
) -> anyhow::Result<()> {
    let hist_dir = dir.join("latency");
    std::fs::create_dir_all(&hist_dir)
        .with_context(|| format!("cannot create {}", hist_dir.display()))?;
    for (name, stage) in STAGES.iter().zip(stages) {
        let mut file = std::io::BufWriter::new(std::fs::File::create(
            hist_dir.join(format!("{name}.hlog")),
        )?);
        let mut serializer = V2Serializer::new();
        let mut writer = IntervalLogWriterBuilder::new()
            .add_comment(&format!(
                "torqueloop stage {name}, values in ns, one interval per second"
            ))
            .with_start_time(SystemTime::now())
            .begin_log_with(&mut file, &mut serializer)?;
        for (at, h) in &stage.intervals {
            writer
                .write_histogram(h, *at, Duration::from_secs(1), Tag::new(name))
                .map_err(|e| anyhow::anyhow!("cannot write {name}.hlog: {e:?}"))?;
        }
        drop(writer);
        file.flush()?;
    }
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("cycles.csv"))?);
    writeln!(csv, "seq,ideal_tick_ns,actual_tick_ns,sample_publish_ns,command_arrival_ns,controller_receive_ns,controller_send_ns,flags,rejected,rejected_count,saturated,active_source,variant,q1,q2,e1,e2,u1,u2,tau1,tau2")?;
    for r in records {
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.seq,
            r.ideal_tick_ns,
            r.actual_tick_ns,
            r.sample_publish_ns,
            r.command_arrival_ns,
            r.controller_receive_ns,
            r.controller_send_ns,
            r.flags,
            r.rejected,
            r.rejected_count,
            r.saturated,
            r.active_source,
            r.variant,
            r.q[0],
            r.q[1],
            r.error[0],
            r.error[1],
            r.u[0],
            r.u[1],
            r.tau[0],
            r.tau[1]
        )?;
    }
    csv.flush()?;
    std::fs::write(
        dir.join("supervisor.json"),
        serde_json::to_string_pretty(report)? + "\n",
    )?;
    Ok(())
}
