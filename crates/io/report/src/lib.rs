//! Loop-timing figures as RT engineers read them, computed only from recorded cycles.
//!
//! * [`Stage`]: the loop stages and how each is read off a [`CycleRecord`];
//! * [`Percentiles`]: p50 … p99.99 and max of a stage's HdrHistogram;
//! * HdrHistogram files: interval logs ([`write_interval_log`]) and the percentile
//!   distribution in HdrHistogram's text format ([`write_percentile_distribution`]);
//! * [`artifacts`]: every file of a run directory typed (serde rows and summaries), written as
//!   the run goes and read back one row at a time;
//! * [`parts`]: files that grow with the run — rotated parts, retention, a full disk;
//! * [`rebuild`]: the report of a run directory, from its files, without rerunning anything.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod artifacts;
pub mod columns;
mod files;
pub mod parts;
mod rebuild;
pub mod run_report;

/// A fresh directory for one test, removed when dropped (the suite leaves nothing behind).
#[cfg(test)]
pub(crate) struct Scratch(std::path::PathBuf);

#[cfg(test)]
impl Scratch {
    pub(crate) fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("tl-report-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

#[cfg(test)]
impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

#[cfg(test)]
impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

#[cfg(test)]
impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub use files::{
    read_baseline_csv, read_cycles_csv, read_interval_log, write_baseline_csv, write_cycles_csv,
    write_interval_log, write_percentile_distribution, IntervalLogAppender,
};
pub use rebuild::{read_trajectory_csv, rebuild, rebuild_report, LoopCounts};
pub use run_report::RunReport;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use torqueloop_proto::{cycle_flags, CycleRecord};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The directory holds no run.
    #[error("{dir} holds no torqueloop run (no {missing}); a run writes its files with `torqueloop run --out DIR`")]
    NoRun {
        /// The directory.
        dir: String,
        /// The file that should be there.
        missing: &'static str,
    },
    /// A file is cut short or malformed.
    #[error("{path}:{line}: {what}; the file is truncated or not written by torqueloop")]
    Malformed {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A stage name nobody knows.
    #[error("unknown stage `{0}`; the stages are tick_lateness, period, sample_to_controller, compute, round_trip")]
    UnknownStage(String),
    /// An I/O failure.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// A loop stage the supervisor measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(
    feature = "cli",
    derive(clap::ValueEnum),
    value(rename_all = "snake_case")
)]
pub enum Stage {
    /// Actual wake-up − ideal tick (realtime only).
    TickLateness,
    /// Actual wake-up − previous actual wake-up (realtime only, consecutive seqs).
    Period,
    /// Controller receive − sample publish (applied commands).
    SampleToController,
    /// Controller send − controller receive (applied commands).
    Compute,
    /// Command arrival at the plant − sample publish: the delay the control law sees.
    RoundTrip,
}

impl Stage {
    /// Every stage, in report order.
    pub const ALL: [Stage; 5] = [
        Stage::TickLateness,
        Stage::Period,
        Stage::SampleToController,
        Stage::Compute,
        Stage::RoundTrip,
    ];

    /// Its name in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::TickLateness => "tick_lateness",
            Stage::Period => "period",
            Stage::SampleToController => "sample_to_controller",
            Stage::Compute => "compute",
            Stage::RoundTrip => "round_trip",
        }
    }

    /// Parses a name; the error lists the stages.
    pub fn from_name(name: &str) -> Result<Self, ReportError> {
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| ReportError::UnknownStage(name.to_owned()))
    }

    /// This stage's value in `r` (ns), given the record before it; `None` where `r` has none.
    pub fn value(self, r: &CycleRecord, previous: Option<&CycleRecord>) -> Option<u64> {
        let realtime = r.flags & cycle_flags::LOCKSTEP == 0;
        let applied = r.flags & cycle_flags::APPLIED != 0;
        match self {
            Stage::TickLateness => {
                realtime.then(|| r.actual_tick_ns.saturating_sub(r.ideal_tick_ns))
            }
            Stage::Period => previous
                .filter(|p| realtime && p.seq + 1 == r.seq)
                .map(|p| r.actual_tick_ns.saturating_sub(p.actual_tick_ns)),
            Stage::SampleToController => {
                applied.then(|| r.controller_receive_ns.saturating_sub(r.sample_publish_ns))
            }
            Stage::Compute => {
                applied.then(|| r.controller_send_ns.saturating_sub(r.controller_receive_ns))
            }
            Stage::RoundTrip => {
                applied.then(|| r.command_arrival_ns.saturating_sub(r.sample_publish_ns))
            }
        }
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A histogram for loop latencies: 1 ns to 60 s at 3 significant digits (27,648 counts,
/// 216 KiB), resident from the start.
///
/// Its counts are allocated zeroed, which the kernel maps as untouched zero pages: without the
/// clear below, each page became resident only when a rare value first landed in one of its
/// buckets, so a long run's RSS crept up for hours (about 0.6 kB/s in the plant) with its heap
/// flat. Writing every count once makes the pages resident now; the optimiser cannot drop the
/// writes (`black_box`: it cannot know the memory is zero).
pub fn histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
    std::hint::black_box(&mut h).clear();
    h
}

/// Records `v` (ns) clamped into the histogram's range (0 is recorded as 1 ns).
pub fn record(h: &mut Histogram<u64>, v: u64) {
    h.saturating_record(v.max(1));
}

/// The percentiles of one stage (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest value.
    pub max: u64,
    /// Values recorded.
    pub count: u64,
}

impl Percentiles {
    /// The percentiles of `h`.
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            p9999: h.value_at_quantile(0.9999),
            max: h.max(),
            count: h.len(),
        }
    }
}

/// One histogram per stage over `records` (in seq order).
pub fn stage_histograms(records: &[CycleRecord]) -> BTreeMap<Stage, Histogram<u64>> {
    let mut h = StageHistograms::new();
    for r in records {
        h.push(r);
    }
    h.into_map()
}

/// One histogram per stage, fed one record at a time (fixed memory however many records).
#[derive(Debug, Clone)]
pub struct StageHistograms {
    histograms: BTreeMap<Stage, Histogram<u64>>,
    previous: Option<CycleRecord>,
}

impl Default for StageHistograms {
    fn default() -> Self {
        Self::new()
    }
}

impl StageHistograms {
    /// Empty histograms for every stage.
    pub fn new() -> Self {
        Self {
            histograms: Stage::ALL.iter().map(|&s| (s, histogram())).collect(),
            previous: None,
        }
    }

    /// Records the next record's stage values.
    pub fn push(&mut self, r: &CycleRecord) {
        for (stage, h) in self.histograms.iter_mut() {
            if let Some(v) = stage.value(r, self.previous.as_ref()) {
                record(h, v);
            }
        }
        self.previous = Some(*r);
    }

    /// The histograms, by stage.
    pub fn into_map(self) -> BTreeMap<Stage, Histogram<u64>> {
        self.histograms
    }
}

/// Wake-up timing of a periodic thread: what the OS baseline and the loop are compared on.
#[derive(Debug, Clone)]
pub struct WakeTiming {
    /// Actual − ideal wake-up (ns).
    pub tick_lateness: Histogram<u64>,
    /// |actual period − nominal period| between consecutive wake-ups (ns).
    pub period_jitter: Histogram<u64>,
    /// Wake-ups.
    pub ticks: u64,
    /// Wake-ups that missed the deadline: for the baseline, woke after it (nothing could have
    /// been done in time); for the loop, had no valid command by it.
    pub misses: u64,
}

impl WakeTiming {
    /// Nothing recorded yet.
    pub fn new() -> Self {
        Self {
            tick_lateness: histogram(),
            period_jitter: histogram(),
            ticks: 0,
            misses: 0,
        }
    }

    /// From (ideal, actual) pairs of consecutive ticks; `deadline_ns` after the tick.
    pub fn of_ticks(ticks: &[(u64, u64)], period_ns: u64, deadline_ns: u64) -> Self {
        let mut t = WakeTimingBuilder::new(period_ns);
        for &(ideal, actual) in ticks {
            t.tick(ideal, actual, actual.saturating_sub(ideal) > deadline_ns);
        }
        t.finish()
    }

    /// From the loop's cycle records (realtime ones), their misses being deadline misses.
    pub fn of_records(records: &[CycleRecord], period_ns: u64) -> Self {
        let mut t = WakeTimingBuilder::new(period_ns);
        for r in records {
            t.record(r);
        }
        t.finish()
    }

    /// Misses per wake-up.
    pub fn miss_rate(&self) -> f64 {
        if self.ticks == 0 {
            0.0
        } else {
            self.misses as f64 / self.ticks as f64
        }
    }
}

impl Default for WakeTiming {
    fn default() -> Self {
        Self::new()
    }
}

/// [`WakeTiming`] fed one wake-up at a time (fixed memory however long the run).
#[derive(Debug, Clone)]
pub struct WakeTimingBuilder {
    timing: WakeTiming,
    period_ns: u64,
    previous: Option<(u64, u64)>,
}

impl WakeTimingBuilder {
    /// For a thread woken every `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            timing: WakeTiming::new(),
            period_ns,
            previous: None,
        }
    }

    /// One wake-up: when it should have woken, when it did, whether it missed its deadline.
    pub fn tick(&mut self, ideal: u64, actual: u64, missed: bool) {
        let t = &mut self.timing;
        t.ticks += 1;
        record(&mut t.tick_lateness, actual.saturating_sub(ideal));
        t.misses += u64::from(missed);
        if let Some((p_ideal, p_actual)) = self.previous {
            if ideal == p_ideal + self.period_ns {
                record(
                    &mut t.period_jitter,
                    actual.saturating_sub(p_actual).abs_diff(self.period_ns),
                );
            }
        }
        self.previous = Some((ideal, actual));
    }

    /// One of the loop's cycle records (lockstep ones are not wake-ups and are skipped).
    pub fn record(&mut self, r: &CycleRecord) {
        if r.flags & cycle_flags::LOCKSTEP == 0 {
            self.tick(
                r.ideal_tick_ns,
                r.actual_tick_ns,
                r.flags & cycle_flags::DEADLINE_MISSED != 0,
            );
        }
    }

    /// The figures so far.
    pub fn finish(self) -> WakeTiming {
        self.timing
    }
}

/// Loop minus baseline per percentile (ns, may be negative): what the loop adds on top of
/// what the OS gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Overhead {
    /// At p50.
    pub p50: i64,
    /// At p90.
    pub p90: i64,
    /// At p99.
    pub p99: i64,
    /// At p99.9.
    pub p999: i64,
    /// At p99.99.
    pub p9999: i64,
    /// At max.
    pub max: i64,
}

impl Overhead {
    /// `run` − `baseline`, percentile by percentile.
    pub fn between(run: &Percentiles, baseline: &Percentiles) -> Self {
        let d = |a: u64, b: u64| a as i64 - b as i64;
        Self {
            p50: d(run.p50, baseline.p50),
            p90: d(run.p90, baseline.p90),
            p99: d(run.p99, baseline.p99),
            p999: d(run.p999, baseline.p999),
            p9999: d(run.p9999, baseline.p9999),
            max: d(run.max, baseline.max),
        }
    }
}

/// `latency_ns` of a report: stage name → percentiles.
pub fn latency_report(
    histograms: &BTreeMap<Stage, Histogram<u64>>,
) -> BTreeMap<String, Percentiles> {
    histograms
        .iter()
        .map(|(s, h)| (s.name().to_owned(), Percentiles::of(h)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(seq: u64, late: u64, s2c: u64, compute: u64, back: u64, applied: bool) -> CycleRecord {
        let ideal = 1_000_000 + seq * 2_500_000;
        let actual = ideal + late;
        let publish = actual + 500;
        CycleRecord {
            seq,
            flags: if applied {
                cycle_flags::APPLIED
            } else {
                cycle_flags::DEADLINE_MISSED
            },
            ideal_tick_ns: ideal,
            actual_tick_ns: actual,
            sample_publish_ns: publish,
            controller_receive_ns: publish + s2c,
            controller_send_ns: publish + s2c + compute,
            command_arrival_ns: if applied {
                publish + s2c + compute + back
            } else {
                0
            },
            ..Default::default()
        }
    }

    #[test]
    fn stages_and_percentiles_come_from_the_records() {
        // 100 cycles: lateness k µs for k = 1..=100; cycle 50 missed its deadline.
        let records: Vec<_> = (0..100u64)
            .map(|k| rec(k, (k + 1) * 1000, 2000, 300 + k, 1500, k != 50))
            .collect();
        let h = stage_histograms(&records);
        let late = Percentiles::of(&h[&Stage::TickLateness]);
        assert_eq!(late.count, 100);
        // Percentiles are exact to HdrHistogram's resolution (3 significant digits).
        assert!(
            h[&Stage::TickLateness].equivalent(late.p50, 50_000),
            "{late:?}"
        );
        assert!(
            h[&Stage::TickLateness].equivalent(late.p90, 90_000),
            "{late:?}"
        );
        assert!(
            h[&Stage::TickLateness].equivalent(late.p99, 99_000),
            "{late:?}"
        );
        assert!(
            h[&Stage::TickLateness].equivalent(late.max, 100_000),
            "{late:?}"
        );
        let period = Percentiles::of(&h[&Stage::Period]);
        assert_eq!(period.count, 99, "the first cycle has no previous one");
        assert!(h[&Stage::Period].equivalent(period.p50, 2_501_000));
        let rtt = Percentiles::of(&h[&Stage::RoundTrip]);
        assert_eq!(rtt.count, 99, "a missed cycle has no round trip");
        assert!(h[&Stage::RoundTrip].equivalent(rtt.max, 2000 + 399 + 1500));
        let compute = Percentiles::of(&h[&Stage::Compute]);
        assert!(h[&Stage::Compute].equivalent(compute.p50, 349));
    }

    #[test]
    fn lockstep_records_have_no_clock_stages() {
        let mut r = rec(0, 5000, 1, 1, 1, true);
        r.flags |= cycle_flags::LOCKSTEP;
        let h = stage_histograms(&[r, CycleRecord { seq: 1, ..r }]);
        assert_eq!(h[&Stage::TickLateness].len(), 0);
        assert_eq!(h[&Stage::Period].len(), 0);
        assert_eq!(h[&Stage::RoundTrip].len(), 2);
    }

    #[test]
    fn unknown_stage_names_the_valid_ones() {
        let e = Stage::from_name("jitter").unwrap_err().to_string();
        assert!(
            e.contains("unknown stage `jitter`") && e.contains("round_trip"),
            "{e}"
        );
        assert_eq!(Stage::from_name("compute").unwrap(), Stage::Compute);
    }
}

#[cfg(test)]
mod file_tests {
    use super::*;

    #[test]
    fn percentile_distribution_is_hdrhistograms_text_format() {
        let mut h = histogram();
        for v in 1..=10_000u64 {
            record(&mut h, v * 1000); // 1 µs … 10 ms
        }
        let mut out = Vec::new();
        write_percentile_distribution(&h, &mut out, 1000.0).unwrap();
        let text = String::from_utf8(out).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
        assert_eq!(
            header,
            ["Value", "Percentile", "TotalCount", "1/(1-Percentile)"]
        );
        assert_eq!(lines.next(), Some(""));
        let rows: Vec<Vec<f64>> = text
            .lines()
            .skip(2)
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
            .collect();
        assert!(rows.len() > 50);
        assert!(rows
            .windows(2)
            .all(|w| w[0][0] <= w[1][0] && w[0][1] <= w[1][1] && w[0][2] <= w[1][2]));
        let last = rows.last().unwrap();
        assert_eq!(last[1], 1.0);
        assert_eq!(last[2], 10_000.0, "TotalCount is cumulative");
        let median = rows.iter().find(|r| r[1] >= 0.5).unwrap();
        assert!(
            (median[0] - 5000.0).abs() < 5.0,
            "p50 ≈ 5000 µs: {median:?}"
        );
        assert!(text.contains("Total count    =        10000]"), "{text}");
        assert!(text.contains("SubBuckets     =         2048]"), "{text}");
    }

    #[test]
    fn interval_logs_round_trip_and_cycles_csv_too() {
        let mut a = histogram();
        let mut b = histogram();
        record(&mut a, 1500);
        record(&mut b, 2500);
        record(&mut b, 3500);
        let mut log = Vec::new();
        let one = std::time::Duration::from_secs(1);
        write_interval_log(
            &mut log,
            "round_trip",
            &[(std::time::Duration::ZERO, one, a), (one, one, b)],
        )
        .unwrap();
        let dir = crate::Scratch::new("hlog");
        let path = dir.join("x.hlog");
        std::fs::write(&path, &log).unwrap();
        let back = read_interval_log(&path).unwrap();
        assert_eq!(back.iter().map(|h| h.len()).collect::<Vec<_>>(), [1, 2]);
        // The format as HdrHistogram's other implementations write it: version, StartTime and
        // BaseTime headers, the legend, and compressed V2 payloads (cookie 0x1c849314).
        let text = String::from_utf8(log.clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines.contains(&"#[Histogram log format version 1.3]"),
            "{text}"
        );
        assert!(
            lines.iter().any(|l| l.starts_with("#[StartTime: ")),
            "{text}"
        );
        assert!(
            lines.iter().any(|l| l.starts_with("#[BaseTime: ")),
            "{text}"
        );
        assert!(
            lines.iter().any(|l| l.starts_with("\"StartTimestamp\"")),
            "{text}"
        );
        let intervals: Vec<&&str> = lines.iter().filter(|l| l.starts_with("Tag=")).collect();
        assert_eq!(intervals.len(), 2, "{text}");
        assert!(intervals.iter().all(|l| l.contains(",HISTFAAA")), "{text}");
        // A cut log is refused, not half read.
        std::fs::write(&path, &log[..log.len() - 10]).unwrap();
        assert!(read_interval_log(&path).is_err());

        let records: Vec<CycleRecord> = (0..5u64)
            .map(|k| CycleRecord {
                seq: k,
                flags: cycle_flags::APPLIED,
                actual_tick_ns: k * 7,
                dof: 2,
                error: torqueloop_proto::padded(&[k as f64 * 0.1, -1.0 / 3.0]),
                ..Default::default()
            })
            .collect();
        let mut csv = Vec::new();
        write_cycles_csv(&records, &mut csv).unwrap();
        let path = dir.join("cycles.csv");
        std::fs::write(&path, &csv).unwrap();
        let back = read_cycles_csv(&path).unwrap();
        assert_eq!(back.len(), 5);
        for (r, b) in records.iter().zip(&back) {
            assert_eq!(
                (r.seq, r.flags, r.actual_tick_ns, r.error),
                (b.seq, b.flags, b.actual_tick_ns, b.error)
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(test)]
mod wake_tests {
    use super::*;

    #[test]
    fn baseline_timing_and_overhead_come_from_the_ticks() {
        let period = 2_500_000u64;
        // Ticks 0..1000 late by (k % 100) µs; tick 500 skipped (an overrun).
        let ticks: Vec<(u64, u64)> = (0..1000u64)
            .filter(|&k| k != 500)
            .map(|k| (k * period, k * period + (k % 100) * 1000))
            .collect();
        let t = WakeTiming::of_ticks(&ticks, period, 90_000);
        assert_eq!(t.ticks, 999);
        // Late by more than 90 µs: k % 100 ∈ 91..=99, nine per hundred, 90 in all.
        assert_eq!(t.misses, 90);
        let late = Percentiles::of(&t.tick_lateness);
        assert!(t.tick_lateness.equivalent(late.max, 99_000));
        assert!(
            t.tick_lateness.equivalent(late.p50, 49_000)
                || t.tick_lateness.equivalent(late.p50, 50_000)
        );
        // Jitter between consecutive ticks: 1 µs, except 99 µs at each wrap of k % 100; the
        // pair around the skipped tick is not a period.
        let jitter = Percentiles::of(&t.period_jitter);
        assert_eq!(jitter.count, 999 - 1 - 1);
        assert!(t.period_jitter.equivalent(jitter.p50, 1000));
        assert!(t.period_jitter.equivalent(jitter.max, 99_000));
        let run = Percentiles {
            p50: 5000,
            p90: 9000,
            p99: 20_000,
            p999: 50_000,
            p9999: 60_000,
            max: 70_000,
            count: 10,
        };
        let base = Percentiles {
            p50: 4000,
            p90: 9500,
            p99: 10_000,
            p999: 40_000,
            p9999: 50_000,
            max: 90_000,
            count: 10,
        };
        let o = Overhead::between(&run, &base);
        assert_eq!((o.p50, o.p90, o.p99, o.max), (1000, -500, 10_000, -20_000));
    }
}

/// Histograms over many swaps and handovers (the report's `swap_stats`): switch latency in
/// cycles, and the bump per joint (HdrHistograms of µN·m, integers), from the `swaps` list of
/// a report. Fallbacks are counted apart: nobody asked for them.
pub fn swap_stats(swaps: &[run_report::Switch]) -> run_report::SwapStats {
    let (fallbacks, swaps): (Vec<_>, Vec<_>) = swaps
        .iter()
        .partition(|s| s.kind() == torqueloop_proto::NoticeKind::Fallback);
    let mut latency = histogram();
    let joints = swaps
        .iter()
        .filter_map(|s| s.bump())
        .map(|b| b.len())
        .max()
        .unwrap_or(0);
    let mut bump: Vec<Histogram<u64>> = (0..joints).map(|_| histogram()).collect();
    let mut carried = 0u64;
    for s in swaps.iter().filter(|s| s.refused().is_none()) {
        carried += 1;
        if let Some(l) = s.latency_cycles() {
            latency.saturating_record(l);
        }
        for (h, b) in bump.iter_mut().zip(s.bump().iter().flat_map(|b| b.iter())) {
            h.saturating_record((b * 1e6).round() as u64);
        }
    }
    let micro = |h: &Histogram<u64>| {
        let p = Percentiles::of(h);
        run_report::BumpStats {
            p50: p.p50 as f64 * 1e-6,
            p99: p.p99 as f64 * 1e-6,
            max: p.max as f64 * 1e-6,
            count: p.count,
        }
    };
    run_report::SwapStats {
        carried_out: carried,
        refused: swaps.len() as u64 - carried,
        fallbacks: fallbacks.len() as u64,
        latency_cycles: Percentiles::of(&latency),
        bump_nm: bump.iter().map(micro).collect(),
    }
}

#[cfg(test)]
mod swap_tests {
    use crate::artifacts::{HandoverRow, SwapRow};
    use crate::run_report::{HandoverSwitch, RefusedSwap, Switch};
    use torqueloop_proto::NoticeKind;

    fn swap(k: u64) -> Switch {
        Switch::Swap(SwapRow {
            id: k,
            variant: "spsd".into(),
            from: "spd".into(),
            requested_seq: k,
            effective_seq: k + k % 2,
            latency_cycles: k % 2,
            bump: torqueloop_cycle::JointValues::pair(k as f64 * 0.01, 0.5),
            estimate_jump: 0.0,
            blend_cycles: 0,
            refused: None,
        })
    }

    fn refused() -> Switch {
        Switch::Refused(RefusedSwap {
            variant: "spd".into(),
            requested_seq: 3,
            effective_seq: None,
            latency_cycles: None,
            bump: None,
            refused: "(25) fails".into(),
        })
    }

    #[test]
    fn swap_stats_count_and_percentiles() {
        let fallback = Switch::Handover(HandoverSwitch {
            event: HandoverRow {
                id: 0,
                kind: NoticeKind::Fallback,
                from_source: 2,
                to_source: 1,
                requested_seq: 9,
                effective_seq: Some(16),
                latency_cycles: Some(7),
                bump: None,
                refused: None,
            },
            variant: None,
        });
        let swaps: Vec<Switch> = (0..100).map(swap).chain([refused(), fallback]).collect();
        let s = super::swap_stats(&swaps);
        assert_eq!(s.carried_out, 100);
        assert_eq!(s.refused, 1);
        assert_eq!(s.fallbacks, 1, "counted apart, not in the latency");
        assert_eq!(s.latency_cycles.max, 1);
        assert_eq!(s.latency_cycles.count, 100);
        assert!((s.bump_nm[0].max - 0.99).abs() < 0.001, "{:?}", s.bump_nm);
        assert!((s.bump_nm[1].p50 - 0.5).abs() < 0.001);
    }

    #[test]
    fn every_kind_of_switch_lists_the_same_fields_in_the_report() {
        let handover = Switch::Handover(HandoverSwitch {
            event: HandoverRow {
                id: 4,
                kind: NoticeKind::Handover,
                from_source: 1,
                to_source: 2,
                requested_seq: 390,
                effective_seq: Some(400),
                latency_cycles: Some(10),
                bump: Some(torqueloop_cycle::JointValues::pair(1e-4, 2e-5)),
                refused: None,
            },
            variant: Some("spd"),
        });
        for (s, kind) in [
            (swap(2), "swap"),
            (refused(), "swap"),
            (handover, "handover"),
        ] {
            let v = serde_json::to_value(&s).unwrap();
            assert_eq!(v["kind"], kind, "{v}");
            for key in [
                "requested_seq",
                "effective_seq",
                "latency_cycles",
                "bump",
                "variant",
                "refused",
            ] {
                assert!(v.get(key).is_some(), "{key} in {v}");
            }
        }
    }
}
