//! Recordings damaged on purpose: every length in the file is checked before it is used, so a
//! length near 2^64 (which once wrapped and spun the reader for ever, or made it grow to
//! gigabytes) and a chunk that claims a huge decompressed size (a zstd bomb) end the reading
//! with the damage named, at once and in bounded memory.
mod common;

use common::*;
use mcap::records::op;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;
use torqueloop_record::*;

/// A recording of a few hundred cycles in several chunks, with its summary.
fn recording(dir: &TempDir) -> std::path::PathBuf {
    let path = dir.join("run.mcap");
    let mut w = McapWriter::create(
        &path,
        RecordOptions {
            chunk_size: 4096,
            ..RecordOptions::default()
        },
    )
    .unwrap();
    for k in 0..400 {
        w.record(k * PERIOD_NS, &SensorMsg::new(&sample(k), PERIOD_S))
            .unwrap();
        w.record(k * PERIOD_NS, &CommandMsg::new(&command(k, 1), true))
            .unwrap();
    }
    w.finish().unwrap();
    path
}

/// (offset, opcode) of every top-level record of the file.
fn records(bytes: &[u8]) -> Vec<(usize, u8)> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= bytes.len() - 8 {
        let op = bytes[i];
        let n = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        out.push((i, op));
        i += 9 + n;
    }
    out
}

/// Reads `path` every way the tools do — metadata, the message iterator, the visitor — on a
/// thread, failing the test if that takes longer than 20 s; the reasons each gave.
fn read_within_bounds(path: &Path) -> Vec<String> {
    let path = path.to_path_buf();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut said = Vec::new();
        if let Err(e) = metadata(&path) {
            said.push(e.to_string());
        }
        if let Ok(mut r) = RecordingReader::open(&path) {
            let n = r.by_ref().count();
            said.push(format!("{n} messages"));
            if let Some(d) = r.damage() {
                said.push(d.reason.clone());
            }
        }
        if let Ok(mut r) = RecordingReader::open(&path) {
            let mut n = 0u64;
            let result = r.visit(
                |_| true,
                |_| {
                    n += 1;
                    Ok::<(), ()>(())
                },
            );
            said.push(format!("visited {n}: {result:?}"));
            if let Some(d) = r.damage() {
                said.push(d.reason.clone());
            }
        }
        let _ = tx.send(said);
    });
    rx.recv_timeout(Duration::from_secs(20))
        .expect("reading a damaged recording did not end within 20 s")
}

#[test]
fn lengths_near_two_to_the_64_end_the_reading_instead_of_wrapping() {
    let dir = TempDir::new("hostile-lengths");
    let good = recording(&dir);
    let bytes = std::fs::read(&good).unwrap();
    let recs = records(&bytes);
    let index = recs.iter().find(|r| r.1 == op::MESSAGE_INDEX).unwrap().0;
    let summary = recs.iter().find(|r| r.1 == op::DATA_END).unwrap().0;
    let after_summary = recs.iter().find(|r| r.0 > summary).unwrap().0;
    let mut cases = 0;
    for at in [index, after_summary] {
        for length in [u64::MAX - 8, u64::MAX, u64::MAX - at as u64, 1 << 62] {
            let mut bad = bytes.clone();
            bad[at + 1..at + 9].copy_from_slice(&length.to_le_bytes());
            let path = dir.join(&format!("bad-{at}-{length}.mcap"));
            std::fs::write(&path, &bad).unwrap();
            let said = read_within_bounds(&path);
            assert!(!said.is_empty(), "{path:?}");
            cases += 1;
        }
    }
    assert_eq!(cases, 8);
}

#[test]
fn a_chunk_claiming_a_huge_decompressed_size_is_refused_as_damage() {
    let dir = TempDir::new("hostile-bomb");
    let good = recording(&dir);
    let bytes = std::fs::read(&good).unwrap();
    let chunk = records(&bytes).iter().find(|r| r.1 == op::CHUNK).unwrap().0;
    // Chunk body: start, end, uncompressed size, crc, compression, compressed size, data.
    let mut bad = bytes.clone();
    let size_at = chunk + 9 + 16;
    bad[size_at..size_at + 8].copy_from_slice(&(4u64 << 30).to_le_bytes());
    let path = dir.join("bomb.mcap");
    std::fs::write(&path, &bad).unwrap();
    let said = read_within_bounds(&path).join(" | ");
    assert!(
        said.contains("a chunk of 4294967296 bytes") && said.contains("more than the 32 MiB"),
        "{said}"
    );
}
