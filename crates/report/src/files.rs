//! The files a run leaves: cycles.csv, HdrHistogram interval logs and percentile distributions.

use crate::ReportError;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2Serializer};
use hdrhistogram::Histogram;
use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, SystemTime};
use torqueloop_proto::CycleRecord;

/// The header of cycles.csv.
pub const CYCLES_CSV_HEADER: &str = "seq,ideal_tick_ns,actual_tick_ns,sample_publish_ns,command_arrival_ns,controller_receive_ns,controller_send_ns,flags,rejected,rejected_count,saturated,active_source,variant,q1,q2,e1,e2,u1,u2,tau1,tau2,standby_commands";

/// Writes cycle records as CSV (every field the reports use, at full precision).
pub fn write_cycles_csv(records: &[CycleRecord], w: &mut impl Write) -> io::Result<()> {
    writeln!(w, "{CYCLES_CSV_HEADER}")?;
    for r in records {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            r.tau[1],
            r.standby_commands
        )?;
    }
    Ok(())
}

fn malformed(path: &Path, line: usize, what: impl Into<String>) -> ReportError {
    ReportError::Malformed {
        path: path.display().to_string(),
        line,
        what: what.into(),
    }
}

/// Reads cycles.csv back into records.
pub fn read_cycles_csv(path: &Path) -> Result<Vec<CycleRecord>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let mut lines = text.lines();
    if lines.next() != Some(CYCLES_CSV_HEADER) {
        return Err(malformed(path, 1, "not the cycles.csv header"));
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != 22 {
            return Err(malformed(
                path,
                n,
                format!("{} fields, expected 22", cells.len()),
            ));
        }
        let int = |k: usize| -> Result<u64, ReportError> {
            cells[k].parse::<u64>().map_err(|_| {
                malformed(
                    path,
                    n,
                    format!("field {} = {:?} is not an integer", k + 1, cells[k]),
                )
            })
        };
        let real = |k: usize| -> Result<f64, ReportError> {
            cells[k].parse::<f64>().map_err(|_| {
                malformed(
                    path,
                    n,
                    format!("field {} = {:?} is not a number", k + 1, cells[k]),
                )
            })
        };
        let small = |k: usize| -> Result<u32, ReportError> {
            u32::try_from(int(k)?)
                .map_err(|_| malformed(path, n, format!("field {} out of range", k + 1)))
        };
        out.push(CycleRecord {
            layout_version: torqueloop_proto::LAYOUT_VERSION,
            seq: int(0)?,
            ideal_tick_ns: int(1)?,
            actual_tick_ns: int(2)?,
            sample_publish_ns: int(3)?,
            command_arrival_ns: int(4)?,
            controller_receive_ns: int(5)?,
            controller_send_ns: int(6)?,
            flags: small(7)?,
            rejected: small(8)?,
            rejected_count: small(9)?,
            saturated: small(10)?,
            active_source: small(11)?,
            variant: small(12)?,
            standby_commands: small(21)?,
            q: [real(13)?, real(14)?],
            error: [real(15)?, real(16)?],
            u: [real(17)?, real(18)?],
            tau: [real(19)?, real(20)?],
            theta_hat: [0.0; 7],
        });
    }
    Ok(out)
}

/// Writes `intervals` (start offset, histogram of that interval) as an HdrHistogram interval
/// log tagged `tag`, values in ns.
pub fn write_interval_log(
    w: &mut impl Write,
    tag: &str,
    intervals: &[(Duration, Duration, Histogram<u64>)],
) -> io::Result<()> {
    let mut serializer = V2Serializer::new();
    let mut log = IntervalLogWriterBuilder::new()
        .add_comment(&format!("torqueloop stage {tag}, values in ns"))
        .with_start_time(SystemTime::now())
        .begin_log_with(w, &mut serializer)?;
    for (start, length, h) in intervals {
        log.write_histogram(h, *start, *length, Tag::new(tag))
            .map_err(|e| io::Error::other(format!("cannot write interval of {tag}: {e:?}")))?;
    }
    Ok(())
}

/// Reads an interval log back: the histograms of its intervals, in order.
pub fn read_interval_log(path: &Path) -> Result<Vec<Histogram<u64>>, ReportError> {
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

/// The header of baseline.csv.
pub const BASELINE_CSV_HEADER: &str = "tick,ideal_tick_ns,actual_tick_ns";

/// Writes the OS baseline's ticks (ideal, actual) as CSV.
pub fn write_baseline_csv(ticks: &[(u64, u64)], w: &mut impl Write) -> io::Result<()> {
    writeln!(w, "{BASELINE_CSV_HEADER}")?;
    for (k, (ideal, actual)) in ticks.iter().enumerate() {
        writeln!(w, "{k},{ideal},{actual}")?;
    }
    Ok(())
}

/// Reads baseline.csv back: (ideal, actual) per tick.
pub fn read_baseline_csv(path: &Path) -> Result<Vec<(u64, u64)>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let mut lines = text.lines();
    if lines.next() != Some(BASELINE_CSV_HEADER) {
        return Err(malformed(path, 1, "not the baseline.csv header"));
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let cells: Vec<u64> = line
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| malformed(path, i + 2, "not three integers"))?;
        if cells.len() != 3 {
            return Err(malformed(
                path,
                i + 2,
                format!("{} fields, expected 3", cells.len()),
            ));
        }
        out.push((cells[1], cells[2]));
    }
    Ok(out)
}
