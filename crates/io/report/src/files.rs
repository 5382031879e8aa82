//! The files a run leaves: cycles.csv and baseline.csv (over [`crate::artifacts`]), HdrHistogram
//! interval logs and percentile distributions.

use crate::artifacts::{complete_length, read_csv, write_rows, BaselineRow, CycleRow};
use crate::parts::{Deleted, GrowingFile, PartPolicy, Retention, WriteLoss};
use crate::ReportError;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};
use hdrhistogram::Histogram;
use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, SystemTime};
use torqueloop_proto::CycleRecord;

/// Writes cycle records as cycles.csv ([`crate::artifacts::CycleRow`]).
pub fn write_cycles_csv(records: &[CycleRecord], w: &mut impl Write) -> io::Result<()> {
    let rows: Vec<CycleRow> = records.iter().map(CycleRow::from).collect();
    write_rows(w, &rows)
}

fn malformed(path: &Path, line: usize, what: impl Into<String>) -> ReportError {
    ReportError::Malformed {
        path: path.display().to_string(),
        line,
        what: what.into(),
    }
}

/// Reads cycles.csv back into records (all in memory: for plots and tests; the report
/// streams it).
pub fn read_cycles_csv(path: &Path) -> Result<Vec<CycleRecord>, ReportError> {
    read_csv::<CycleRow>(path)?
        .map(|r| r.map(CycleRecord::from))
        .collect()
}

/// Writes `intervals` (start offset, histogram of that interval) as an HdrHistogram interval
/// log tagged `tag`, values in ns.
pub fn write_interval_log(
    w: &mut impl Write,
    tag: &str,
    intervals: &[(Duration, Duration, Histogram<u64>)],
) -> io::Result<()> {
    let mut serializer = V2DeflateSerializer::new();
    let mut header = Vec::new();
    write_log_header(&mut header, tag, SystemTime::now())?;
    w.write_all(&header)?;
    let mut log = IntervalLogWriterBuilder::new().begin_log_with(w, &mut serializer)?;
    for (start, length, h) in intervals {
        log.write_histogram(h, *start, *length, Tag::new(tag))
            .map_err(|e| io::Error::other(format!("cannot write interval of {tag}: {e:?}")))?;
    }
    Ok(())
}

/// The header of an interval log as HdrHistogram's own implementations write it: the format
/// version, `StartTime` and `BaseTime` (both the run's start, so interval timestamps are seconds
/// since it), and the column legend. The intervals that follow carry compressed V2 payloads
/// (`HISTFAAA…`, what every HdrHistogram reader decodes).
fn write_log_header(w: &mut impl Write, tag: &str, start_time: SystemTime) -> io::Result<()> {
    let secs = start_time
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    writeln!(w, "#[torqueloop stage {tag}, values in ns]")?;
    writeln!(w, "#[Histogram log format version 1.3]")?;
    writeln!(w, "#[StartTime: {secs:.3} (seconds since epoch)]")?;
    writeln!(w, "#[BaseTime: {secs:.3} (seconds since epoch)]")?;
    writeln!(
        w,
        "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""
    )
}

/// An HdrHistogram interval log written as the run goes, as a [`GrowingFile`]: the log header
/// at the start of every part, then one interval line per [`IntervalLogAppender::write`], each
/// handed to the kernel at once (a crash loses nothing already closed); lines the disk refuses
/// are dropped and counted. Memory stays fixed however many intervals are written.
pub struct IntervalLogAppender {
    file: GrowingFile,
    tag: String,
    serializer: V2DeflateSerializer,
    start_time: SystemTime,
    line: Vec<u8>,
}

fn log_header(tag: &str, start_time: SystemTime) -> Vec<u8> {
    let mut header = Vec::new();
    write_log_header(&mut header, tag, start_time).expect("writing to memory");
    header
}

impl IntervalLogAppender {
    /// Creates (or truncates) `path`, tagged `tag`, its intervals counted from `start_time`:
    /// one part, no retention.
    pub fn create(path: &Path, tag: &str, start_time: SystemTime) -> Result<Self, ReportError> {
        Self::growing(path, tag, start_time, PartPolicy::default(), None)
    }

    /// Creates `path` (removing the parts an earlier run left) as a growing file under
    /// `policy` and `retention`.
    pub fn growing(
        path: &Path,
        tag: &str,
        start_time: SystemTime,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> Result<Self, ReportError> {
        let io = |source| ReportError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut file =
            GrowingFile::create(path, Some(log_header(tag, start_time)), policy, retention)
                .map_err(io)?;
        // The header reaches the disk at once: a log with no interval yet is still a log.
        file.flush();
        Ok(Self::over(file, tag, start_time))
    }

    fn over(file: GrowingFile, tag: &str, start_time: SystemTime) -> Self {
        Self {
            file,
            tag: tag.to_owned(),
            serializer: V2DeflateSerializer::new(),
            start_time,
            line: Vec::new(),
        }
    }

    /// Appends to the log an earlier writer left at `path` (a restarted supervisor), keeping
    /// its start time; creates it with `start_time` if there is none.
    pub fn append(path: &Path, tag: &str, start_time: SystemTime) -> Result<Self, ReportError> {
        Self::append_growing(path, tag, start_time, PartPolicy::default(), None)
    }

    /// [`IntervalLogAppender::append`] as a growing file under `policy` and `retention`.
    pub fn append_growing(
        path: &Path,
        tag: &str,
        start_time: SystemTime,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> Result<Self, ReportError> {
        // The start time from the newest part that has its header (each part has the same).
        let recorded = crate::parts::all_parts(path)
            .iter()
            .rev()
            .find_map(|(_, part)| {
                let existing = std::fs::read_to_string(part).unwrap_or_default();
                existing.lines().find_map(|l| {
                    l.strip_prefix("#[StartTime: ")
                        .and_then(|rest| rest.split_whitespace().next())
                        .and_then(|secs| secs.parse::<f64>().ok())
                })
            });
        let Some(secs) = recorded else {
            return Self::growing(path, tag, start_time, policy, retention);
        };
        // A start time no clock could have written (NaN, huge) is replaced by ours.
        let start_time = Duration::try_from_secs_f64(secs)
            .ok()
            .and_then(|d| SystemTime::UNIX_EPOCH.checked_add(d))
            .unwrap_or(start_time);
        let header = Some(log_header(tag, start_time));
        // The killed writer's last line, if it was cut, is cut off.
        let file = GrowingFile::append(path, header, policy, retention, complete_length).map_err(
            |source| ReportError::Io {
                path: path.display().to_string(),
                source,
            },
        )?;
        Ok(Self::over(file, tag, start_time))
    }

    /// The time the intervals' start offsets count from.
    pub fn start_time(&self) -> SystemTime {
        self.start_time
    }

    /// Appends one interval (`start` after the log's start time, `length` long) and hands it
    /// to the kernel; an interval the disk refuses is dropped and counted ([`Self::loss`]).
    pub fn write(
        &mut self,
        start: Duration,
        length: Duration,
        h: &Histogram<u64>,
    ) -> io::Result<()> {
        self.line.clear();
        // A builder without comments or times writes no header: just the interval line.
        let mut log =
            IntervalLogWriterBuilder::new().begin_log_with(&mut self.line, &mut self.serializer)?;
        log.write_histogram(h, start, length, Tag::new(&self.tag))
            .map_err(|e| {
                io::Error::other(format!("cannot write interval of {}: {e:?}", self.tag))
            })?;
        self.file.push(&self.line, start.as_secs_f64());
        self.file.flush();
        Ok(())
    }

    /// The intervals the disk refused so far.
    pub fn loss(&self) -> &WriteLoss {
        self.file.loss()
    }

    /// What retention deleted of this log so far.
    pub fn deleted(&self) -> Deleted {
        self.file.deleted()
    }
}

/// Reads an interval log back (its rotated parts after it): the histograms of its intervals,
/// in order.
pub fn read_interval_log(path: &Path) -> Result<Vec<Histogram<u64>>, ReportError> {
    let parts = crate::parts::readable_parts(path);
    if parts.is_empty() {
        return read_interval_log_part(path);
    }
    let mut out = Vec::new();
    for part in parts {
        out.extend(read_interval_log_part(&part)?);
    }
    Ok(out)
}

fn read_interval_log_part(path: &Path) -> Result<Vec<Histogram<u64>>, ReportError> {
    let bytes = std::fs::read(path).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let mut out = Vec::new();
    let mut deserializer = Deserializer::new();
    for (i, entry) in IntervalLogIterator::new(&bytes).enumerate() {
        match entry {
            Ok(LogEntry::Interval(h)) => {
                let raw = decode_base64(h.encoded_histogram())
                    .ok_or_else(|| malformed(path, i + 1, "interval histogram is not base64"))?;
                let hist: Histogram<u64> = deserializer
                    .deserialize(&mut raw.as_slice())
                    .map_err(|e| malformed(path, i + 1, format!("interval histogram: {e:?}")))?;
                out.push(hist);
            }
            Ok(_) => {}
            Err(e) => return Err(malformed(path, i + 1, format!("{e:?}"))),
        }
    }
    Ok(out)
}

fn decode_base64(s: &str) -> Option<Vec<u8>> {
    use base64::Engine as _;
    base64::engine::general_purpose::STANDARD.decode(s).ok()
}

/// Writes `h` in HdrHistogram's percentile-distribution text format (the `.hgrm` files
/// HistogramLogProcessor and the online plotter read), values divided by `value_scale`
/// (1000 for µs from ns).
pub fn write_percentile_distribution(
    h: &Histogram<u64>,
    w: &mut impl Write,
    value_scale: f64,
) -> io::Result<()> {
    writeln!(
        w,
        "{:>12} {:>14} {:>10} {:>14}",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    writeln!(w)?;
    let mut total = 0u64;
    for v in h.iter_quantiles(5) {
        total += v.count_since_last_iteration();
        let q = v.quantile_iterated_to();
        let value = h.highest_equivalent(v.value_iterated_to()) as f64 / value_scale;
        if q < 1.0 {
            writeln!(
                w,
                "{value:>12.3} {q:>14.12} {total:>10} {:>14.2}",
                1.0 / (1.0 - q)
            )?;
        } else {
            writeln!(w, "{value:>12.3} {q:>14.12} {total:>10}")?;
        }
    }
    writeln!(
        w,
        "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
        h.mean() / value_scale,
        h.stdev() / value_scale
    )?;
    writeln!(
        w,
        "#[Max     = {:>12.3}, Total count    = {:>12}]",
        h.max() as f64 / value_scale,
        h.len()
    )?;
    writeln!(
        w,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        // HdrHistogram's sub-bucket count: 2^ceil(log2(2·10^digits)).
        (2.0 * 10f64.powi(i32::from(h.sigfig())))
            .log2()
            .ceil()
            .exp2() as u64
    )
}

/// Writes the OS baseline's ticks (ideal, actual) as baseline.csv.
pub fn write_baseline_csv(ticks: &[(u64, u64)], w: &mut impl Write) -> io::Result<()> {
    let rows: Vec<BaselineRow> = ticks
        .iter()
        .enumerate()
        .map(|(k, &(ideal_tick_ns, actual_tick_ns))| BaselineRow {
            tick: k as u64,
            ideal_tick_ns,
            actual_tick_ns,
        })
        .collect();
    write_rows(w, &rows)
}

/// Reads baseline.csv back: (ideal, actual) per tick.
pub fn read_baseline_csv(path: &Path) -> Result<Vec<(u64, u64)>, ReportError> {
    read_csv::<BaselineRow>(path)?
        .map(|r| r.map(|r| (r.ideal_tick_ns, r.actual_tick_ns)))
        .collect()
}
