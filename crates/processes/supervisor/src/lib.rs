//! The supervisor process: subscribes to the plant's cycle records and the controllers' status,
//! keeps an HdrHistogram per loop stage (`torqueloop_report::Stage`), prints one summary line
//! per second, notices dead peers, and writes as the run goes: per stage an HdrHistogram interval
//! log (one interval per second, appended as each second closes) and the percentile distribution
//! in HdrHistogram's text format, the cycles as CSV (each row as it arrives, flushed every
//! second) and a JSON report (rewritten every second). Its memory is fixed however long the run:
//! a histogram per stage for the run and one for the current second, nothing per cycle. A
//! restarted supervisor (`--resume`) appends to the files the one before it left. It is never on the loop's path: it only reads (safe-overflow
//! subscribers), so if it stalls, dies or restarts, the loop goes on.
#![deny(missing_docs)]

pub mod cli;
pub mod commands;
pub mod live;

use anyhow::Context;
use hdrhistogram::Histogram;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};
use torqueloop_config::Config;
use torqueloop_control::Variant;
use torqueloop_proto::{cycle_flags, get_text, ipc, nodes, notice_kind, CycleRecord, SwapNotice};
use torqueloop_report::artifacts::{
    read_json_if_present, write_json_atomic, Allocations, CsvAppender, CycleRow, CYCLES_CSV,
    SUPERVISOR_JSON,
};
use torqueloop_report::parts::{PartPolicy, Retention, WriteLoss};
use torqueloop_report::{histogram, record, IntervalLogAppender, LoopCounts, Percentiles, Stage};
use torqueloop_rt::Shutdown;

/// The supervisor's report (`supervisor.json`).
pub type SupervisorReport = torqueloop_report::artifacts::SupervisorFile;

/// The live view's line for one swap, handover or fallback: when requested, when effective,
/// the switch latency in cycles and µs, the bump, or the refusal and its reason.
pub fn notice_line(n: &SwapNotice, period_s: f64) -> String {
    let text = get_text(&n.message, n.message_len);
    // A swap carried out says the law it replaced on its first line (its overrides follow).
    let message = match (n.kind, n.accepted == 1) {
        (notice_kind::SWAP, true) => text.lines().next().unwrap_or_default().to_owned(),
        _ => text,
    };
    let variant =
        Variant::wire_name(n.variant).map_or_else(|| format!("#{}", n.variant), str::to_owned);
    let bump = torqueloop_proto::used(&n.bump, n.dof);
    let bump = if !bump.is_empty() && bump.iter().all(|b| b.is_finite()) {
        let each: Vec<String> = bump.iter().map(|b| format!("{b:.3e}")).collect();
        format!("bump |Δu| = ({}) N·m", each.join(", "))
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
fn keep_off_the_loop_cores(cfg: &Config) -> serde_json::Value {
    let rt = &cfg.rt;
    let loop_cores: Vec<usize> = [rt.plant_core, rt.controller_core]
        .into_iter()
        .filter_map(|c| usize::try_from(c).ok())
        .collect();
    let item = |label: String, result: Result<(), String>| {
        let granted = result.is_ok();
        serde_json::json!({"items": [{
            "what": "pin",
            "label": label,
            "granted": granted,
            "detail": result.err().unwrap_or_default(),
        }]})
    };
    if let Ok(core) = usize::try_from(rt.supervisor_core) {
        let outcome = torqueloop_rt::apply(&torqueloop_rt::RtRequest {
            core: Some(core),
            ..Default::default()
        });
        torqueloop_rt::say!("supervisor: {outcome}");
        return serde_json::to_value(&outcome).unwrap_or_default();
    }
    if loop_cores.is_empty() {
        return serde_json::json!({"items": []});
    }
    let cores = torqueloop_rt::host::online_cores();
    let free: Vec<usize> = cores
        .into_iter()
        .filter(|c| !loop_cores.contains(c))
        .collect();
    let label = format!(
        "on cores {}, off the loop's",
        torqueloop_rt::host::format_cpu_list(&free)
    );
    match torqueloop_rt::host::set_affinity(&free) {
        Ok(()) => {
            torqueloop_rt::say!(
                "supervisor: running on cores {free:?}, off the loop's {loop_cores:?}"
            );
            item(label, Ok(()))
        }
        Err(e) => {
            let why = format!("{e}; set rt.supervisor_core to a housekeeping core");
            torqueloop_rt::say!(
                "supervisor: cannot keep off the loop's cores {loop_cores:?} ({why})"
            );
            item(label, Err(why))
        }
    }
}

/// One stage's histograms: the whole run and the current second; each closed second goes to
/// the stage's interval log and is forgotten (only its percentiles stay, for the live line).
struct StageRecorder {
    stage: Stage,
    total: Histogram<u64>,
    interval: Histogram<u64>,
    last_second: Percentiles,
    log: Option<IntervalLogAppender>,
}

impl StageRecorder {
    fn new(stage: Stage, log: Option<IntervalLogAppender>) -> Self {
        Self {
            stage,
            total: histogram(),
            interval: histogram(),
            last_second: Percentiles::default(),
            log,
        }
    }

    fn record(&mut self, v: u64) {
        record(&mut self.total, v);
        record(&mut self.interval, v);
    }

    /// Closes the current second, which began at wall time `start`.
    fn close_interval(&mut self, start: SystemTime, length: Duration) -> std::io::Result<()> {
        self.last_second = Percentiles::of(&self.interval);
        if let Some(log) = &mut self.log {
            let offset = start.duration_since(log.start_time()).unwrap_or_default();
            log.write(offset, length, &self.interval)?;
        }
        self.interval.reset();
        Ok(())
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
    let last = |i: usize| stages[i].last_second;
    let all = |i: usize| Percentiles::of(&stages[i].total);
    let (late_s, late_a, rtt_s, rtt_a) = (last(0), all(0), last(4), all(4));
    let variant = Variant::wire_name(variant).unwrap_or("—");
    format!(
        "T+{:>4}s {variant:<11} | late p99/max {:>6.1}/{:>7.1} us (run {:>6.1}/{:>7.1}) | rtt p99/max {:>6.1}/{:>7.1} us (run {:>6.1}/{:>7.1}) | misses {:>3} (run {:>4}) rejected {:>3} (run {:>4}, impostor {}, unbound {}) | ‖q̄‖ {:.5} rad",
        at.as_secs(),
        us(late_s.p99), us(late_s.max), us(late_a.p99), us(late_a.max),
        us(rtt_s.p99), us(rtt_s.max), us(rtt_a.p99), us(rtt_a.max),
        second.deadline_misses, counts.deadline_misses,
        second.rejected_commands, counts.rejected_commands, counts.impostor_cycles,
        counts.unbound_cycles,
        error
    )
}

/// The processes the plant (in the same run directory) found writing its boards without
/// being bound to them, for the live line: ` | NOT APPLIED: <board> by <name> (pid N), …`.
fn foreign_writers_note(dir: &Path) -> String {
    let Ok(Some(plant)) = torqueloop_report::artifacts::read_json_if_present::<
        torqueloop_report::artifacts::PlantFile,
    >(&dir.join(torqueloop_report::artifacts::PLANT_JSON)) else {
        return String::new();
    };
    if plant.foreign_writers.is_empty() {
        return String::new();
    }
    let named: Vec<String> = plant
        .foreign_writers
        .iter()
        .take(3)
        .map(|w| format!("{} by {} (pid {})", w.board, w.name, w.pid))
        .collect();
    let more = plant.foreign_writers.len().saturating_sub(3);
    format!(
        " | NOT APPLIED (not bound): {}{}",
        named.join(", "),
        if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        }
    )
}

/// The files the supervisor streams into its `--out` directory.
struct Files {
    dir: PathBuf,
    cycles: CsvAppender<CycleRow>,
    resumed: u32,
    /// Checkpoints (supervisor.json, *.hgrm) the disk refused, and whether the last one was.
    summary_loss: WriteLoss,
    summary_refused: bool,
    period_s: f64,
}

impl Files {
    /// Creates the files, or with `resume` appends to those an earlier supervisor left.
    fn open(
        dir: &Path,
        resume: bool,
        record: &torqueloop_config::RecordSection,
        period_s: f64,
    ) -> anyhow::Result<(Self, Vec<Option<IntervalLogAppender>>)> {
        let policy = PartPolicy::of(record);
        let retention = || Retention::of(record, torqueloop_report::parts::run_families(dir));
        let hist_dir = dir.join("latency");
        std::fs::create_dir_all(&hist_dir)
            .with_context(|| format!("cannot create {}", hist_dir.display()))?;
        let now = SystemTime::now();
        let mut logs = Vec::new();
        for stage in Stage::ALL {
            let path = hist_dir.join(format!("{}.hlog", stage.name()));
            logs.push(Some(if resume {
                IntervalLogAppender::append_growing(&path, stage.name(), now, policy, retention())?
            } else {
                IntervalLogAppender::growing(&path, stage.name(), now, policy, retention())?
            }));
        }
        let cycles_path = dir.join(CYCLES_CSV);
        let cycles = if resume {
            CsvAppender::append_growing(&cycles_path, policy, retention())?
        } else {
            CsvAppender::growing(&cycles_path, policy, retention())?
        };
        let resumed = if resume {
            read_json_if_present::<SupervisorReport>(&dir.join(SUPERVISOR_JSON))
                .ok()
                .flatten()
                .map_or(1, |r| r.resumed + 1)
        } else {
            0
        };
        Ok((
            Self {
                dir: dir.to_path_buf(),
                cycles,
                resumed,
                summary_loss: WriteLoss::default(),
                summary_refused: false,
                period_s,
            },
            logs,
        ))
    }

    /// Puts what the disk refused and what retention deleted into `report`.
    fn annotate(&self, report: &mut SupervisorReport, stages: &[StageRecorder]) {
        let mut note = |file: String, loss: &WriteLoss| {
            if !loss.is_empty() {
                report.lost_writes.insert(file, loss.clone());
            }
        };
        note(CYCLES_CSV.to_owned(), self.cycles.loss());
        note(SUPERVISOR_JSON.to_owned(), &self.summary_loss);
        let mut deleted = self.cycles.deleted();
        for s in stages {
            if let Some(log) = &s.log {
                note(format!("latency/{}.hlog", s.stage.name()), log.loss());
                deleted.parts += log.deleted().parts;
                deleted.bytes += log.deleted().bytes;
            }
        }
        report.retention_deleted = deleted;
    }

    /// Flushes the rows, rewrites the percentile distributions and supervisor.json. A
    /// rewrite the disk refuses is counted (`lost_writes["supervisor.json"]`) and tried again
    /// at the next checkpoint; only the last one (`last`) is an error then.
    fn checkpoint(
        &mut self,
        stages: &[StageRecorder],
        report: &mut SupervisorReport,
        last: bool,
    ) -> anyhow::Result<()> {
        self.cycles.flush();
        self.annotate(report, stages);
        match self.write_summaries(stages, report) {
            Ok(()) => {
                self.summary_refused = false;
                Ok(())
            }
            Err(e) if !last => {
                let t = report.counts.cycles as f64 * self.period_s;
                if !self.summary_refused {
                    self.summary_loss.episodes += 1;
                }
                self.summary_loss.add(1, 0, t, t);
                self.summary_loss.last_error = Some(format!("{e:#}"));
                self.summary_refused = true;
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    fn write_summaries(
        &self,
        stages: &[StageRecorder],
        report: &SupervisorReport,
    ) -> anyhow::Result<()> {
        for s in stages {
            let path = self
                .dir
                .join("latency")
                .join(format!("{}.hgrm", s.stage.name()));
            let tmp = path.with_extension("hgrm.tmp");
            let mut file = std::io::BufWriter::new(
                std::fs::File::create(&tmp)
                    .with_context(|| format!("cannot write {}", tmp.display()))?,
            );
            torqueloop_report::write_percentile_distribution(&s.total, &mut file, 1000.0)?;
            file.flush()?;
            drop(file);
            std::fs::rename(&tmp, &path)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        write_json_atomic(&self.dir.join(SUPERVISOR_JSON), report)?;
        Ok(())
    }
}

/// Runs until a shutdown request; streams its files into `out` if given (appending to what an
/// earlier supervisor left there with `resume`).
pub fn run(
    cfg: &Config,
    shutdown: &Shutdown,
    quiet: bool,
    out: Option<&Path>,
    resume: bool,
    live: Option<std::net::SocketAddr>,
) -> anyhow::Result<SupervisorReport> {
    let instance = cfg.ipc.instance.as_str();
    // The live view first: a port already taken is refused before anything is subscribed.
    let mut live = live
        .map(|addr| live::LiveView::bind(addr, cfg))
        .transpose()?;
    if let Some(l) = &live {
        torqueloop_rt::say!(
            "supervisor: live view (Foxglove WebSocket) on ws://{}",
            l.local_addr()
        );
    }
    let node = ipc::node(instance, nodes::SUPERVISOR)?;
    // Status first: the launcher's plant starts once the cycle subscriber exists, and a
    // subscriber that appears after the loop has started makes the publisher build a connection
    // (and allocate) on its next send.
    let status = ipc::status(&node, instance)?;
    let status_sub = ipc::subscriber(&status)?;
    let cycle = ipc::cycle(&node, instance)?;
    let cycle_sub = ipc::subscriber(&cycle)?;
    // Swap notices come from the controllers' and the plant's helper threads, never from a
    // hard thread, so this subscriber may appear at any time.
    let notice_sub = ipc::subscriber(&ipc::swap_events(&node, instance)?)?;
    let rt_grants = keep_off_the_loop_cores(cfg);
    torqueloop_report::artifacts::write_rt_grants(out, "supervisor", &rt_grants);
    let mut swap_notices = Vec::new();
    let mut dead_peers = Vec::new();
    let mut not_listed = 0u64;

    let (mut files, logs) = match out {
        Some(dir) => {
            let (f, logs) = Files::open(dir, resume, &cfg.record, cfg.r#loop.period_s)?;
            (Some(f), logs)
        }
        None => (None, Stage::ALL.iter().map(|_| None).collect()),
    };
    let mut stages: Vec<StageRecorder> = Stage::ALL
        .into_iter()
        .zip(logs)
        .map(|(stage, log)| StageRecorder::new(stage, log))
        .collect();
    let mut previous: Option<CycleRecord> = None;
    let mut counts = LoopCounts::default();
    let mut second = LoopCounts::default();
    let mut variant = u32::MAX;
    let started = Instant::now();
    let started_wall = SystemTime::now();
    let mut next_second = started + Duration::from_secs(1);
    let mut peers_seen = [false; 2];
    let mut last_error = 0.0f64;
    let mut stop_requested_at: Option<Instant> = None;
    let mut allocations_mark = None;
    let mut record_path = torqueloop_rt::AllocationCounts::default();
    let mut disk_path = torqueloop_rt::AllocationCounts::default();
    let report_now = |counts: &LoopCounts,
                      stages: &[StageRecorder],
                      swap_notices: &[String],
                      dead_peers: &[String],
                      not_listed: u64,
                      allocations: torqueloop_rt::AllocationCounts,
                      record_path: torqueloop_rt::AllocationCounts,
                      resumed: u32,
                      complete: bool| {
        let wall_s = started.elapsed().as_secs_f64();
        let cpu_s = torqueloop_rt::host::process_cpu_s();
        SupervisorReport {
            complete,
            resumed,
            cycles_seen: counts.cycles,
            counts: *counts,
            latency_ns: stages
                .iter()
                .map(|s| (s.stage.name().to_owned(), Percentiles::of(&s.total)))
                .collect(),
            dead_peers: dead_peers.to_vec(),
            swap_notices: swap_notices.to_vec(),
            not_listed,
            loop_allocations: Allocations {
                requests: allocations.requests,
            },
            record_path_allocations: Allocations {
                requests: record_path.requests,
            },
            cpu_s,
            wall_s,
            cpu_share: cpu_s / wall_s.max(1e-9),
            heap_live_bytes: torqueloop_rt::live_heap_bytes(),
            lost_writes: Default::default(),
            retention_deleted: Default::default(),
        }
    };
    loop {
        let mut got = 0;
        // Counted from the batch after the first record: connecting to the plant allocates.
        let counting = allocations_mark.is_some();
        let before = torqueloop_rt::AllocationCounts::now();
        // The live view's record of this batch, sent after the record path is counted.
        let mut live_cycle: Option<(CycleRecord, Option<CycleRecord>)> = None;
        while let Ok(Some(r)) = cycle_sub.receive() {
            let r = *r;
            got += 1;
            if live.is_some() {
                live_cycle = Some((r, previous));
            }
            for s in stages.iter_mut() {
                if let Some(v) = s.stage.value(&r, previous.as_ref()) {
                    s.record(v);
                }
            }
            counts.push(&r, previous.map(|p| p.seq));
            second.push(&r, previous.map(|p| p.seq));
            if r.flags & cycle_flags::APPLIED != 0 {
                variant = r.variant;
            }
            last_error = torqueloop_proto::norm(torqueloop_proto::used(&r.error, r.dof));
            previous = Some(r);
            if let Some(f) = &mut files {
                // The row goes to the file's buffer (the disk path, counted apart).
                let mark = torqueloop_rt::AllocationCounts::now();
                f.cycles
                    .write(&CycleRow::from(&r), r.seq as f64 * cfg.r#loop.period_s)?;
                let spent = mark.elapsed();
                disk_path.requests += spent.requests;
            }
            allocations_mark.get_or_insert_with(torqueloop_rt::AllocationCounts::now);
        }
        if counting {
            let spent = before.elapsed();
            record_path.requests += spent.requests.saturating_sub(disk_path.requests);
        }
        disk_path = torqueloop_rt::AllocationCounts::default();
        if let (Some(l), Some((r, p))) = (&mut live, &live_cycle) {
            l.cycle(r, p.as_ref());
        }
        while let Ok(Some(st)) = status_sub.receive() {
            if let Some(l) = &mut live {
                l.status(&st);
            }
        }
        while let Ok(Some(n)) = notice_sub.receive() {
            if let Some(l) = &mut live {
                l.notice(&n);
            }
            let line = notice_line(&n, cfg.r#loop.period_s);
            if !quiet {
                torqueloop_rt::say_out!("{line}");
            }
            if swap_notices.len() < SupervisorReport::MAX_LISTED {
                swap_notices.push(line);
            } else {
                not_listed += 1;
            }
        }
        let now = Instant::now();
        if now >= next_second {
            let at = next_second - Duration::from_secs(1) - started;
            for s in stages.iter_mut() {
                if let Some(l) = &mut live {
                    l.latency(s.stage, started_wall + at, &s.interval);
                }
                s.close_interval(started_wall + at, Duration::from_secs(1))?;
            }
            if !quiet {
                torqueloop_rt::say_out!(
                    "{}{}",
                    live_line(
                        at + Duration::from_secs(1),
                        &stages,
                        &counts,
                        &second,
                        variant,
                        last_error
                    ),
                    out.map(foreign_writers_note).unwrap_or_default()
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
                    torqueloop_rt::say!(
                        "supervisor: {name} is gone (its node is dead or was removed)"
                    );
                    if dead_peers.len() < SupervisorReport::MAX_LISTED {
                        dead_peers.push(name.to_string());
                    } else {
                        not_listed += 1;
                    }
                }
            }
            if let Some(f) = &mut files {
                let mut report = report_now(
                    &counts,
                    &stages,
                    &swap_notices,
                    &dead_peers,
                    not_listed,
                    allocations_mark
                        .map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed),
                    record_path,
                    f.resumed,
                    false,
                );
                f.checkpoint(&stages, &mut report, false)?;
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
            s.close_interval(started_wall + at, partial)?;
        }
    }
    let mut report = report_now(
        &counts,
        &stages,
        &swap_notices,
        &dead_peers,
        not_listed,
        allocations_mark.map_or_else(Default::default, torqueloop_rt::AllocationCounts::elapsed),
        record_path,
        files.as_ref().map_or(0, |f| f.resumed),
        true,
    );
    if let Some(f) = &mut files {
        f.checkpoint(&stages, &mut report, true)?;
    }
    Ok(report)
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
            dof: 2,
            bump: torqueloop_proto::padded(&[0.25, 0.0]),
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
        handover.bump = [f64::NAN; torqueloop_proto::MAX_JOINTS];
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
