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
        w.record(k * PERIOD_NS, &SensorMsg::new(&sample(k)))
            .unwrap();
        w.record(k * PERIOD_NS, &CommandMsg::new(&command(k, 1)))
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

/// A rotating recording of `run` (its `config` metadata's run identity), `parts` parts or more.
fn rotating(dir: &TempDir, name: &str, run: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    let mut w = McapWriter::create(
        &path,
        RecordOptions {
            chunk_size: 2048,
            rotate_bytes: Some(8 * 1024),
            ..RecordOptions::default()
        },
    )
    .unwrap();
    w.metadata(
        CONFIG_METADATA,
        [(RUN_KEY.to_owned(), run.to_owned())].into_iter().collect(),
    )
    .unwrap();
    for k in 0..1500 {
        w.record(k * PERIOD_NS, &SensorMsg::new(&sample(k)))
            .unwrap();
    }
    w.finish().unwrap();
    assert!(w.part_count() >= 4, "{} parts", w.part_count());
    path
}

fn read(path: &Path) -> (usize, Option<Damage>) {
    let mut r = RecordingReader::open(path).unwrap();
    let n = r.by_ref().count();
    let mut v = RecordingReader::open(path).unwrap();
    v.visit(|_| true, |_| Ok::<(), ()>(())).unwrap();
    assert_eq!(
        r.damage().map(|d| d.torn),
        v.damage().map(|d| d.torn),
        "the iterator and the visitor disagree: {:?} / {:?}",
        r.damage(),
        v.damage()
    );
    (n, v.damage().cloned())
}

#[test]
fn a_killed_run_is_told_apart_from_damage_and_damage_names_its_offset() {
    let dir = TempDir::new("hostile-torn");
    let good = recording(&dir);
    let bytes = std::fs::read(&good).unwrap();
    // Cut short, as a kill leaves it: torn, not damaged.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 7 / 10]).unwrap();
    let (n, d) = read(&cut);
    let d = d.expect("a cut file is not whole");
    assert!(d.torn && n > 0, "{d:?}");
    // One bit flipped inside a chunk: damage, with the byte where it is.
    let chunk = records(&bytes)
        .iter()
        .filter(|r| r.1 == op::CHUNK)
        .nth(2)
        .unwrap()
        .0;
    let mut flipped = bytes.clone();
    flipped[chunk + 80] ^= 0x10;
    let bad = dir.join("flipped.mcap");
    std::fs::write(&bad, &flipped).unwrap();
    let (_, d) = read(&bad);
    let d = d.expect("a flipped bit is found");
    assert!(!d.torn, "{d:?}");
    let v = RecordingReader::open(&bad).unwrap();
    let mut v = v;
    v.visit(|_| true, |_| Ok::<(), ()>(())).unwrap();
    let reason = &v.damage().unwrap().reason;
    assert!(
        reason.contains(&format!("the record at byte {chunk}")),
        "{reason}"
    );
}

#[test]
fn rotated_parts_must_be_contiguous_and_of_one_run() {
    let dir = TempDir::new("hostile-parts");
    let first = rotating(&dir, "run.mcap", "run-a");
    let whole = read(&first);
    assert!(whole.1.is_none(), "{:?}", whole.1);
    // A gap: the parts after it are not read, and it is damage, not a kill.
    let third = part_path(&first, 2);
    let saved = std::fs::read(&third).unwrap();
    std::fs::remove_file(&third).unwrap();
    let (n, d) = read(&first);
    let d = d.expect("a gap is found");
    assert!(!d.torn && d.reason.contains("a gap in the parts"), "{d:?}");
    assert!(n < whole.0);
    // A part of another run in its place.
    let other = rotating(&dir, "other.mcap", "run-b");
    std::fs::copy(part_path(&other, 2), &third).unwrap();
    let (n, d) = read(&first);
    let d = d.expect("a foreign part is found");
    assert!(
        !d.torn && d.reason.contains("not a part of the same run"),
        "{d:?}"
    );
    assert!(n < whole.0);
    std::fs::write(&third, saved).unwrap();
    assert_eq!(read(&first), whole);
}
