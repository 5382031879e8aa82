//! The writer's memory does not grow with the length of a recording: a service records for
//! days, one chunk a second per group.

mod common;

use common::*;
use torqueloop_record::*;

#[global_allocator]
static ALLOCATOR: torqueloop_rt::CountingAllocator = torqueloop_rt::CountingAllocator;

/// Writes `chunks` seconds of samples, closing the chunks every second as the plant does.
fn write_seconds(w: &mut McapWriter, from: u64, seconds: u64) {
    for s in from..from + seconds {
        let seq = s * 400;
        w.record(seq * PERIOD_NS, &SensorMsg::new(&sample(seq)))
            .unwrap();
        w.record(seq * PERIOD_NS, &CommandMsg::new(&command(seq, 1)))
            .unwrap();
        w.flush().unwrap();
    }
}

#[test]
fn the_writers_heap_stays_flat_however_many_chunks_a_part_holds_and_the_summary_indexes_them_all() {
    let dir = TempDir::new("memory");
    let path = dir.join("run.mcap");
    let mut w = McapWriter::create(&path, RecordOptions::default()).unwrap();
    // Warm up: every channel registered, every buffer at its size.
    write_seconds(&mut w, 0, 100);
    let before = torqueloop_rt::live_heap_bytes();
    write_seconds(&mut w, 100, 5000);
    let after = torqueloop_rt::live_heap_bytes();
    // 5,000 more chunks: a chunk index kept in memory per chunk (what the writer did before)
    // would be ~0.5 MB here.
    let growth = after.saturating_sub(before);
    assert!(
        growth < 16 * 1024,
        "heap grew {growth} bytes over 5,000 chunks"
    );
    w.finish().unwrap();
    // Another implementation's reader (the `mcap` crate) finds every chunk in the summary.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(
        summary.chunk_indexes.len(),
        5100,
        "one chunk a second, every topic in it"
    );
    let messages = mcap::MessageStream::new(&bytes).unwrap().count();
    assert_eq!(messages, 2 * 5100);
    // The spill file beside the part is gone.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("run.mcap")]);
}
