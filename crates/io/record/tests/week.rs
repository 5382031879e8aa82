//! A week on one disk: the run's growing files — the MCAP recording and the CSV rows, written
//! by the same writers the plant and supervisor use — over 7 simulated days (one cycle a
//! second of loop time) stay within `record.keep_mib` at every rotation, keep the newest data,
//! and the parts kept read back.
mod common;

use common::*;
use torqueloop_config::RecordSection;
use torqueloop_record::*;
use torqueloop_report::artifacts::{read_csv, CsvAppender, CycleRow};
use torqueloop_report::parts::{self, PartPolicy, Retention};

#[test]
fn seven_simulated_days_stay_within_keep_mib_and_keep_the_newest_parts() {
    let dir = TempDir::new("week");
    let record = RecordSection {
        keep_mib: 2,
        chunk_kib: 16,
        ..RecordSection::default()
    };
    let families = parts::run_families(dir.path());
    let keep = record.keep_mib * 1024 * 1024;
    let policy = PartPolicy::of(&record);
    assert_eq!(policy.rotate_bytes, Some(keep / parts::PARTS_PER_BUDGET));
    let retention = Retention::of(&record, families.clone()).unwrap();
    let mcap_path = dir.join("run.mcap");
    let mut mcap = McapWriter::create(
        &mcap_path,
        RecordOptions {
            chunk_size: record.chunk_kib * 1024,
            rotate_bytes: policy.rotate_bytes,
            retention: Some(retention.clone()),
            ..RecordOptions::default()
        },
    )
    .unwrap();
    let cycles_path = dir.join("cycles.csv");
    let mut cycles =
        CsvAppender::<CycleRow>::growing(&cycles_path, policy, Some(retention.clone())).unwrap();

    const DAY: u64 = 86_400;
    let seconds = 7 * DAY;
    let mut most = 0u64;
    let mut checks = 0u32;
    let mut last_part = 0;
    for k in 0..seconds {
        let log_ns = 1_000_000_000 * k;
        mcap.record(log_ns, &SensorMsg::new(&sample(k))).unwrap();
        cycles.write(&CycleRow::from(&cycle(k)), k as f64).unwrap();
        if k % 3_600 == 0 {
            // Once a simulated hour, as the writers' once-a-second flush would.
            mcap.flush().unwrap();
            cycles.flush();
        }
        // Measured at each new part of the recording: the moment retention acts.
        if mcap.part_count() != last_part {
            last_part = mcap.part_count();
            most = most.max(retention.bytes_on_disk());
            checks += 1;
        }
    }
    mcap.finish().unwrap();
    cycles.flush();
    most = most.max(retention.bytes_on_disk());
    assert!(
        most <= keep,
        "{most} bytes on disk at the most, budget {keep}"
    );
    assert!(
        checks > 100,
        "only {checks} rotations: the test proves nothing"
    );
    // The open parts' room is kept free: what is kept is half the budget, less a part at most.
    assert!(
        retention.bytes_on_disk() >= keep / 2 - keep / parts::PARTS_PER_BUDGET,
        "retention kept {} bytes of a {keep}-byte budget",
        retention.bytes_on_disk()
    );
    assert!(mcap.deleted().parts > 100 && cycles.deleted().parts > 100);
    assert!(mcap.loss().is_empty() && cycles.loss().is_empty());

    // What is kept is the newest, contiguous, and reads: the last rows are the week's last.
    let rows: Vec<CycleRow> = read_csv(&cycles_path)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(rows.last().unwrap().seq, seconds - 1);
    let first_seq = rows[0].seq;
    assert!(first_seq > 6 * DAY, "kept from seq {first_seq}");
    assert_eq!(
        rows.len() as u64,
        seconds - first_seq,
        "a gap in what was kept"
    );

    // The recording's first file is gone: opening it says why, and the parts kept are whole.
    let Err(err) = RecordingReader::open(&mcap_path) else {
        panic!("the recording's first file was kept");
    };
    let err = err.to_string();
    assert!(err.contains("deleted by retention"), "{err}");
    let kept = parts::readable_parts(&mcap_path);
    let newest = RecordingReader::open(kept.last().unwrap()).unwrap();
    let messages: Vec<Recorded> = newest.collect();
    assert_eq!(
        messages.last().unwrap().log_time_ns,
        1_000_000_000 * (seconds - 1)
    );
}
