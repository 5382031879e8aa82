//! The supervisor process: subscribes to the plant's cycle records and the controllers' status,
//! keeps an HdrHistogram per loop stage (`torqueloop_report::Stage`), prints one summary line
//! per second, notices dead peers, and at the end writes per stage an HdrHistogram interval log
//! (one interval per second) and the percentile distribution in HdrHistogram's text format, the
//! cycles as CSV and a JSON report. It is never on the loop's path: it only reads (safe-overflow
//! subscribers), so if it stalls, dies or restarts, the loop goes on.
#![deny(missing_docs)]

pub mod commands;

use anyhow::Context;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use torqueloop_config::Config;
use torqueloop_control::Variant;
use torqueloop_proto::{cycle_flags, get_text, ipc, nodes, notice_kind, CycleRecord, SwapNotice};
use torqueloop_report::{histogram, record, LoopCounts, Percentiles, Stage};
use torqueloop_rt::Shutdown;

/// The supervisor's report (`supervisor.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SupervisorReport {
    /// Records received.
    pub cycles_seen: u64,
    /// Counts over the records received.
    #[serde(flatten)]
    pub counts: LoopCounts,
    /// Per stage percentiles (ns).
    pub latency_ns: BTreeMap<String, Percentiles>,
    /// Peers seen dying.
    pub dead_peers: Vec<String>,
    /// Every swap, handover and fallback notice received, as the live view printed it.
    pub swap_notices: Vec<String>,
    /// Heap allocations after the first record, all of them: the per-second work (interval
    /// histograms, peer listing, the live line) allocates.
    pub loop_allocations: torqueloop_rt::AllocationCounts,
    /// Of those, the ones made while receiving and recording cycle records (none).
    pub record_path_allocations: torqueloop_rt::AllocationCounts,
    /// CPU time the supervisor used (s).
    pub cpu_s: f64,
    /// Wall time it ran (s).
    pub wall_s: f64,
    /// cpu_s / wall_s: its share of one core.
    pub cpu_share: f64,
}

/// The live view's line for one swap, handover or fallback: when requested, when effective,
/// the switch latency in cycles and µs, the bump, or the refusal and its reason.
pub fn notice_line(n: &SwapNotice, period_s: f64) -> String {
    let message = get_text(&n.message, n.message_len);
    let variant = u8::try_from(n.variant)
        .ok()
        .and_then(Variant::from_wire_id)
        .map_or_else(|| format!("#{}", n.variant), |v| v.id().to_owned());
    let bump = if n.bump.iter().all(|b| b.is_finite()) {
        format!("bump |Δu| = ({:.3e}, {:.3e}) N·m", n.bump[0], n.bump[1])
    } else {
        "bump unknown (the old source had not answered)".to_owned()
    };
    let latency = |n: &SwapNotice| {
        let cycles = n.effective_seq.saturating_sub(n.requested_seq);
        format!(
            "latency {cycles} cycles ({:.0} µs of loop time; {:.1} µs from the request)",
            cycles as f64 * period_s * 1e6,
            n.latency_ns as f64 / 1e3
        )
    };
    match (n.kind, n.accepted == 1) {
        (notice_kind::SWAP, true) => format!(
            "swap: source {} {message} → {variant}, requested at seq {}, effective at seq {}, {}, {bump}",
            n.to_source,
            n.requested_seq,
            n.effective_seq,
            latency(n)
        ),
        (notice_kind::SWAP, false) => format!(
            "swap: source {} to {variant} refused at seq {}: {message}",
            n.to_source, n.requested_seq
        ),
        (notice_kind::HANDOVER, true) => format!(
            "handover: source {} → {}, requested at seq {}, effective at seq {}, {}, {bump}",
            n.from_source,
            n.to_source,
            n.requested_seq,
            n.effective_seq,
            latency(n)
        ),
        (notice_kind::HANDOVER, false) => format!(
            "handover: source {} → {} refused (requested at seq {}): {message}",
            n.from_source, n.to_source, n.requested_seq
        ),
        _ => format!(
            "fallback: source {} missed its deadline at seq {}; the backup, source {}, answered and is active",
            n.from_source, n.effective_seq, n.to_source
        ),
    }
}

/// Pins the supervisor to `rt.supervisor_core`, or, unpinned, to every core the loop does not
/// use, so its histograms, files and printing never run on a loop core.
fn keep_off_the_loop_cores(cfg: &Config) {
    let rt = &cfg.rt;
    let loop_cores: Vec<usize> = [rt.plant_core, rt.controller_core]
        .into_iter()
        .filter_map(|c| usize::try_from(c).ok())
        .collect();
    if let Ok(core) = usize::try_from(rt.supervisor_core) {
        let outcome = torqueloop_rt::apply(&torqueloop_rt::RtRequest {
            core: Some(core),
            ..Default::default()
        });
        eprintln!("supervisor: {outcome}");
        return;
    }
    if loop_cores.is_empty() {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let free: Vec<usize> = (0..cores).filter(|c| !loop_cores.contains(c)).collect();
    match torqueloop_rt::host::set_affinity(&free) {
        Ok(()) => eprintln!("supervisor: running on cores {free:?}, off the loop's {loop_cores:?}"),
        Err(e) => eprintln!(
            "supervisor: cannot keep off the loop's cores {loop_cores:?} ({e}); set rt.supervisor_core to a housekeeping core"
        ),
    }
}

/// One stage's histograms: the whole run, the current second, and the closed seconds.
struct StageRecorder {
    stage: Stage,
    total: Histogram<u64>,
    interval: Histogram<u64>,
    intervals: Vec<(Duration, Duration, Histogram<u64>)>,
}

impl StageRecorder {
    fn new(stage: Stage) -> Self {
        Self {
            stage,
            total: histogram(),
            interval: histogram(),
            intervals: Vec::new(),
        }
    }

    fn record(&mut self, v: u64) {
        record(&mut self.total, v);
        record(&mut self.interval, v);
    }

    fn close_interval(&mut self, start: Duration, length: Duration) {
        self.intervals.push((start, length, self.interval.clone()));
        self.interval.reset();
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// The live line: last second and run so far.
fn live_line(
    at: Duration,
    stages: &[StageRecorder],
    counts: &LoopCounts,
    second: &LoopCounts,
    variant: u32,
    error: f64,
) -> String {
    let last = |i: usize| {
        stages[i]
            .intervals
            .last()
            .map(|(_, _, h)| Percentiles::of(h))
            .unwrap_or_default()
    };
    let all = |i: usize| Percentiles::of(&stages[i].total);
    let (late_s, late_a, rtt_s, rtt_a) = (last(0), all(0), last(4), all(4));
    let variant = u8::try_from(variant)
        .ok()
        .and_then(Variant::from_wire_id)
        .map_or("—", |v| v.id());
    format!(
        "T+{:>4}s {variant:<11} | late p99/max {:>6.1}/{:>7.1} us (run {:>6.1}/{:>7.1}) | rtt p99/max {:>6.1}/{:>7.1} us (run {:>6.1}/{:>7.1}) | misses {:>3} (run {:>4}) rejected {:>3} (run {:>4}) | ‖q̄‖ {:.5} rad",
        at.as_secs(),
        us(late_s.p99), us(late_s.max), us(late_a.p99), us(late_a.max),
        us(rtt_s.p99), us(rtt_s.max), us(rtt_a.p99), us(rtt_a.max),
        second.deadline_misses, counts.deadline_misses,
        second.rejected_commands, counts.rejected_commands,
        error
    )
}

fn count(c: &mut LoopCounts, r: &CycleRecord, previous: Option<&CycleRecord>) {
    *c = LoopCounts {
        cycles: c.cycles + 1,
        deadline_misses: c.deadline_misses + u64::from(r.flags & cycle_flags::DEADLINE_MISSED != 0),
        rejected_commands: c.rejected_commands + u64::from(r.rejected_count),
        saturated_cycles: c.saturated_cycles + u64::from(r.saturated != 0),
        safe_torque_cycles: c.safe_torque_cycles
            + u64::from(r.flags & cycle_flags::SAFE_TORQUE != 0),
        held_cycles: c.held_cycles + u64::from(r.flags & cycle_flags::HELD != 0),
        records_lost: c.records_lost + previous.map_or(0, |p| r.seq.saturating_sub(p.seq + 1)),
    };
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
    // Swap notices come from the controllers' and the plant's helper threads, never from a
    // hard thread, so this subscriber may appear at any time.
    let notice_sub = ipc::swap_events(&node, instance)
        .map_err(anyhow::Error::msg)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to swap notices: {e:?}"))?;
    keep_off_the_loop_cores(cfg);
    let mut swap_notices = Vec::new();

    let mut stages: Vec<StageRecorder> = Stage::ALL.into_iter().map(StageRecorder::new).collect();
    let mut records: Vec<CycleRecord> = Vec::with_capacity(cfg.cycles() as usize);
    let mut previous: Option<CycleRecord> = None;
    let mut counts = LoopCounts::default();
    let mut second = LoopCounts::default();
    let mut variant = u32::MAX;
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
            for s in stages.iter_mut() {
                if let Some(v) = s.stage.value(&r, previous.as_ref()) {
                    s.record(v);
                }
            }
            count(&mut counts, &r, previous.as_ref());
            count(&mut second, &r, previous.as_ref());
            if r.flags & cycle_flags::APPLIED != 0 {
                variant = r.variant;
            }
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
        while let Ok(Some(n)) = notice_sub.receive() {
            let line = notice_line(&n, cfg.r#loop.period_s);
            if !quiet {
                println!("{line}");
            }
            swap_notices.push(line);
        }
        let now = Instant::now();
        if now >= next_second {
            let at = next_second - Duration::from_secs(1) - started;
            for s in stages.iter_mut() {
                s.close_interval(at, Duration::from_secs(1));
            }
            if !quiet {
                println!(
                    "{}",
                    live_line(
                        at + Duration::from_secs(1),
                        &stages,
                        &counts,
                        &second,
                        variant,
                        last_error
                    )
                );
            }
            second = LoopCounts::default();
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
    let partial = started.elapsed().saturating_sub(at);
    for s in stages.iter_mut() {
        if !s.interval.is_empty() {
            s.close_interval(at, partial);
        }
    }
    let report = SupervisorReport {
        cycles_seen: counts.cycles,
        counts,
        latency_ns: stages
            .iter()
            .map(|s| (s.stage.name().to_owned(), Percentiles::of(&s.total)))
            .collect(),
        dead_peers,
        swap_notices,
        loop_allocations: allocations_mark
            .map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed),
        record_path_allocations: record_path,
        cpu_s: torqueloop_rt::host::process_cpu_s(),
        wall_s: started.elapsed().as_secs_f64(),
        cpu_share: torqueloop_rt::host::process_cpu_s() / started.elapsed().as_secs_f64().max(1e-9),
    };
    if let Some(dir) = out {
        write_files(dir, &stages, &records, &report)?;
    }
    Ok(report)
}

fn write_files(
    dir: &Path,
    stages: &[StageRecorder],
    records: &[CycleRecord],
    report: &SupervisorReport,
) -> anyhow::Result<()> {
    let hist_dir = dir.join("latency");
    std::fs::create_dir_all(&hist_dir)
        .with_context(|| format!("cannot create {}", hist_dir.display()))?;
    for s in stages {
        let name = s.stage.name();
        let path = hist_dir.join(format!("{name}.hlog"));
        let mut file = std::io::BufWriter::new(
            std::fs::File::create(&path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        );
        torqueloop_report::write_interval_log(&mut file, name, &s.intervals)?;
        file.flush()?;
        let path = hist_dir.join(format!("{name}.hgrm"));
        let mut file = std::io::BufWriter::new(
            std::fs::File::create(&path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        );
        torqueloop_report::write_percentile_distribution(&s.total, &mut file, 1000.0)?;
        file.flush()?;
    }
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("cycles.csv"))?);
    torqueloop_report::write_cycles_csv(records, &mut csv)?;
    csv.flush()?;
    std::fs::write(
        dir.join("supervisor.json"),
        serde_json::to_string_pretty(report)? + "\n",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_proto::put_text;

    fn notice(kind: u32, accepted: bool, message: &str) -> SwapNotice {
        let mut n = SwapNotice {
            kind,
            accepted: u32::from(accepted),
            requested_seq: 100,
            effective_seq: if accepted { 102 } else { u64::MAX },
            latency_ns: 4_500,
            variant: u32::from(Variant::Spdhc.wire_id()),
            from_source: 1,
            to_source: 2,
            bump: [0.25, 0.0],
            ..Default::default()
        };
        n.message_len = put_text(&mut n.message, message);
        n
    }

    #[test]
    fn each_kind_of_notice_reads_as_requested_effective_latency_and_bump_or_reason() {
        let swap = notice_line(&notice(notice_kind::SWAP, true, "spd"), 0.0025);
        assert_eq!(
            swap,
            "swap: source 2 spd → spdhc, requested at seq 100, effective at seq 102, latency 2 cycles (5000 µs of loop time; 4.5 µs from the request), bump |Δu| = (2.500e-1, 0.000e0) N·m"
        );
        let refused = notice_line(
            &notice(
                notice_kind::SWAP,
                false,
                "(25) MP1 + MD1 < T1 − BΘa_D1 fails",
            ),
            0.0025,
        );
        assert_eq!(
            refused,
            "swap: source 2 to spdhc refused at seq 100: (25) MP1 + MD1 < T1 − BΘa_D1 fails"
        );
        let mut handover = notice(notice_kind::HANDOVER, true, "");
        handover.bump = [f64::NAN; 2];
        let line = notice_line(&handover, 0.0025);
        assert!(line.starts_with("handover: source 1 → 2, requested at seq 100, effective at seq 102, latency 2 cycles"), "{line}");
        assert!(
            line.ends_with("bump unknown (the old source had not answered)"),
            "{line}"
        );
        let fallback = notice_line(&notice(notice_kind::FALLBACK, true, ""), 0.0025);
        assert_eq!(fallback, "fallback: source 1 missed its deadline at seq 102; the backup, source 2, answered and is active");
    }
}
