//! `loopbench files`: what rotation and retention cost the writer threads. The same rows go,
//! round after round in one process, to a CSV file that never rotates (the writer before
//! issue 18) and to a growing file that rotates at `keep_mib / 32` and deletes its oldest
//! parts; the report is ns per row of each and their ratio, and what retention kept.

use clap::Args;
use serde_json::json;
use std::path::Path;
use std::time::Instant;
use torqueloop_config::RecordSection;
use torqueloop_proto::CycleRecord;
use torqueloop_report::artifacts::{CsvAppender, CycleRow};
use torqueloop_report::parts::{self, PartPolicy, Retention};

/// `loopbench files` options.
#[derive(Debug, Args)]
pub struct FilesArgs {
    /// Rows per round and writer.
    #[arg(long, default_value_t = 200_000)]
    pub rows: u64,
    /// Rounds (alternating the two writers).
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// `record.keep_mib` of the growing writer.
    #[arg(long, default_value_t = 8)]
    pub keep_mib: u64,
}

fn row(seq: u64) -> CycleRow {
    let mut r = CycleRecord {
        seq,
        ..CycleRecord::default()
    };
    r.dof = 2;
    r.tau = torqueloop_proto::padded(&[seq as f64 * 1e-3, -(seq as f64) * 2e-3]);
    r.error = torqueloop_proto::padded(&[1e-4, -2e-4]);
    CycleRow::from(&r)
}

/// Writes `rows` rows from `first` with `w`, flushing every 400 (once a second at 400 Hz);
/// ns per row.
fn write_rows(w: &mut CsvAppender<CycleRow>, first: u64, rows: u64) -> anyhow::Result<f64> {
    let started = Instant::now();
    for seq in first..first + rows {
        w.write(&row(seq), seq as f64 * 0.0025)?;
        if seq % 400 == 0 {
            w.flush();
        }
    }
    w.flush();
    Ok(started.elapsed().as_nanos() as f64 / rows as f64)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: &FilesArgs, scratch: &Path) -> anyhow::Result<()> {
    let plain_dir = scratch.join("plain");
    let growing_dir = scratch.join("growing");
    std::fs::create_dir_all(&plain_dir)?;
    std::fs::create_dir_all(&growing_dir)?;
    let record = RecordSection {
        keep_mib: args.keep_mib,
        chunk_kib: 16,
        ..RecordSection::default()
    };
    let retention = Retention::of(&record, parts::run_families(&growing_dir));
    let mut plain = CsvAppender::<CycleRow>::create(&plain_dir.join("cycles.csv"))?;
    let mut growing = CsvAppender::<CycleRow>::growing(
        &growing_dir.join("cycles.csv"),
        PartPolicy::of(&record),
        retention.clone(),
    )?;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut most_kept = 0u64;
    for round in 0..args.rounds {
        let first = round as u64 * args.rows;
        a.push(write_rows(&mut plain, first, args.rows)?);
        b.push(write_rows(&mut growing, first, args.rows)?);
        if let Some(r) = &retention {
            most_kept = most_kept.max(r.bytes_on_disk());
        }
    }
    let plain_ns = median(a);
    let growing_ns = median(b);
    let written = std::fs::metadata(plain_dir.join("cycles.csv"))?.len();
    let out = json!({
        "rows": args.rows * args.rounds as u64,
        "plain_ns_per_row": plain_ns,
        "growing_ns_per_row": growing_ns,
        "ratio": growing_ns / plain_ns,
        "bytes_written": written,
        "keep_bytes": args.keep_mib * 1024 * 1024,
        "most_kept_bytes": most_kept,
        "parts_deleted": growing.deleted().parts,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    println!(
        "cycles.csv rows: plain {plain_ns:.0} ns/row, rotating with retention {growing_ns:.0} ns/row ({:.2}×); {} MiB written, at most {:.2} MiB kept of {} MiB, {} parts deleted",
        growing_ns / plain_ns,
        written / (1024 * 1024),
        most_kept as f64 / (1024.0 * 1024.0),
        args.keep_mib,
        growing.deleted().parts
    );
    Ok(())
}
