//! Round trips, rotation, crash tolerance and compression of recordings.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::*;
use hdrhistogram::Histogram;
use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use prost::Message as _;
use torqueloop_proto::{notice_kind, put_text, SwapNotice, NOTICE_MESSAGE};
use torqueloop_record::*;
use torqueloop_report::Stage;

fn config_metadata() -> BTreeMap<String, String> {
    BTreeMap::from([(
        CONFIG_TOML_KEY.to_owned(),
        "[loop]\nperiod_s = 0.0025\n".to_owned(),
    )])
}

fn notice(kind: u32, accepted: bool) -> SwapNotice {
    let mut n = SwapNotice {
        kind,
        requested_seq: 400,
        effective_seq: if accepted { 401 } else { u64::MAX },
        latency_ns: 12_345,
        variant: 2,
        accepted: u32::from(accepted),
        from_source: 1,
        to_source: 2,
        dof: 2,
        ..Default::default()
    };
    n.message_len = put_text(&mut n.message[..NOTICE_MESSAGE], "refused: (11) fails");
    n
}

/// Every message of the recording at `first`, with the reader's verdict.
fn read_all(first: &std::path::Path) -> (Vec<Recorded>, bool) {
    let mut r = RecordingReader::open(first).unwrap();
    let all: Vec<Recorded> = r.by_ref().collect();
    (all, r.truncated())
}

#[test]
fn every_message_type_round_trips_bit_exact() {
    let dir = TempDir::new("roundtrip");
    let path = dir.join("run.mcap");
    let mut w = McapWriter::create(&path, RecordOptions::default()).unwrap();
    w.metadata(BUILD_METADATA, build_identity()).unwrap();
    w.metadata(CONFIG_METADATA, config_metadata()).unwrap();

    let mut s = SensorMsg::new(&sample(7));
    s.q = vec![0.1 + 0.2, 1e-300];
    s.dq = vec![-0.0, f64::MIN_POSITIVE / 4.0]; // a subnormal too
    let mut c = CommandMsg::new(&command(7, 3));
    c.u = vec![-0.0, 1e300];
    let st = StatusMsg::from(&status(7, 3));
    let mut stages = CycleStages::new();
    let _ = stages.message(&cycle(6));
    let mut cy = stages.message(&cycle(7));
    cy.tau = vec![0.1 + 0.2, -1e-300];
    let ev = EventMsg::from(&notice(notice_kind::HANDOVER, true));
    let mut h = Histogram::<u64>::new(3).unwrap();
    for v in [1000, 2000, 3000, 50_000] {
        h.record(v).unwrap();
    }
    let lat = LatencyMsg::from_histogram(Stage::RoundTrip, 1_000_000_000, &h);

    w.record(10, &s).unwrap();
    w.record(11, &c).unwrap();
    w.record(12, &st).unwrap();
    w.record(13, &cy).unwrap();
    w.record(14, &ev).unwrap();
    w.record(15, &lat).unwrap();
    w.write("/sensor/copy", 99, 16, &s).unwrap();
    assert_eq!(w.messages_written(), 7);
    w.finish().unwrap();
    assert!(
        w.record(17, &s).is_err(),
        "a finished writer refuses writes"
    );

    let (mut all, truncated) = read_all(&path);
    assert!(!truncated);
    // In the file, every topic shares the chunk: the messages come in the order written.
    let topics: Vec<&str> = all.iter().map(Recorded::topic).collect();
    let written = [
        "/sensor",
        "/source/3/command",
        "/controller/3/status",
        "/cycle",
        "/events",
        "/latency",
        "/sensor/copy",
    ];
    assert_eq!(topics, written);
    // The visitor hands out the same messages in the same order.
    let mut visited = Vec::new();
    let mut r = RecordingReader::open(&path).unwrap();
    r.visit(
        |_| true,
        |m| {
            visited.push((
                m.topic.to_owned(),
                m.sequence,
                m.log_time_ns,
                m.payload.to_vec(),
            ));
            Ok::<(), ()>(())
        },
    )
    .unwrap();
    assert!(!r.truncated(), "{:?}", r.damage());
    let iterated: Vec<_> = all
        .iter()
        .map(|m| {
            (
                m.topic().to_owned(),
                m.sequence,
                m.log_time_ns,
                m.payload.clone(),
            )
        })
        .collect();
    assert_eq!(visited, iterated);
    // In log-time order (what Foxglove and `make_reader` show), as written.
    all.sort_by_key(|m| m.log_time_ns);
    let topics: Vec<&str> = all.iter().map(Recorded::topic).collect();
    assert_eq!(topics, written);
    assert_eq!(
        all.iter().map(|m| m.log_time_ns).collect::<Vec<_>>(),
        [10, 11, 12, 13, 14, 15, 16]
    );
    assert_eq!(all[0].sequence, 7);
    assert_eq!(all[6].sequence, 99);
    assert_eq!(all[0].schema_name(), Some("torqueloop.SensorMsg"));

    let s2: SensorMsg = all[0].decode().unwrap();
    assert_eq!(s2, s);
    let sample = SensorMsg::decode_sample(&all[0].payload).unwrap();
    assert_eq!(sample.dof, 2);
    assert_eq!(bits(&sample.q[..2]), bits(&s.q));
    assert_eq!(bits(&sample.dq[..2]), bits(&s.dq));
    assert!(sample.q[2..].iter().all(|x| *x == 0.0), "zero beyond dof");
    assert_eq!(sample.seq, 7);
    assert_eq!(bits(&s2.q), bits(&s.q));
    assert_eq!(bits(&s2.dq), bits(&s.dq));
    assert_eq!(s2.q[0], 0.30000000000000004);
    assert!(s2.dq[0].is_sign_negative() && s2.dq[0] == 0.0);
    let c2: CommandMsg = all[1].decode().unwrap();
    assert_eq!(c2, c);
    assert_eq!(bits(&c2.u), bits(&c.u));
    assert_eq!(c2.variant_name, "spd");
    let st2: StatusMsg = all[2].decode().unwrap();
    assert_eq!(st2, st);
    assert_eq!(
        StatusStep::decode(&all[2].payload).unwrap(),
        StatusStep::of(&st).unwrap()
    );
    assert_eq!(st2.gap, 1);
    assert_eq!(st2.variant_name, "spdhc");
    let cy2: CycleMsg = all[3].decode().unwrap();
    assert_eq!(cy2, cy);
    assert_eq!(bits(&cy2.tau), bits(&cy.tau));
    assert_eq!(
        cy2.stage(Stage::Period),
        Some(cycle(7).actual_tick_ns - cycle(6).actual_tick_ns)
    );
    assert_eq!(cy2.stage(Stage::RoundTrip), Some(17_000));
    // Every stage by its name: the cycle's stages are distinct here, so a mix-up shows.
    let distinct: BTreeSet<Option<u64>> = Stage::ALL.iter().map(|&st| cy2.stage(st)).collect();
    assert_eq!(distinct.len(), Stage::ALL.len(), "{:?}", cy2.latency_ns);
    for stage in Stage::ALL {
        assert_eq!(
            cy2.stage(stage),
            stage.value(&cycle(7), Some(&cycle(6))),
            "{}",
            stage.name()
        );
    }
    let ev2: EventMsg = all[4].decode().unwrap();
    // NaN ≠ NaN: the bump (NaN: the old source had not answered) compares by its bits.
    assert_eq!(bits(&ev2.bump), bits(&ev.bump));
    assert_eq!(
        EventMsg {
            bump: Vec::new(),
            ..ev2.clone()
        },
        EventMsg {
            bump: Vec::new(),
            ..ev.clone()
        }
    );
    assert_eq!(ev2.kind, "handover");
    assert_eq!(ev2.effective_seq, Some(401));
    let lat2: LatencyMsg = all[5].decode().unwrap();
    assert_eq!(lat2, lat);
    assert_eq!(lat2.count, 4);
    assert!(lat2.max.unwrap() >= 50_000);

    let meta = metadata(&path).unwrap();
    assert_eq!(meta[BUILD_METADATA], build_identity());
    assert_eq!(meta[CONFIG_METADATA], config_metadata());
}

#[test]
fn non_finite_floats_read_back_bit_for_bit_and_absent_values_stay_absent() {
    let ev = EventMsg::from(&SwapNotice {
        dof: 2,
        ..SwapNotice::default()
    }); // bump NaN: unknown
    assert_eq!(ev.bump.len(), 2);
    assert!(ev.bump.iter().all(|b| b.is_nan()), "{:?}", ev.bump);
    assert_eq!(ev.effective_seq, None, "refused: no effective seq");

    let mut cy = CycleMsg::new(&cycle(3), None);
    cy.error = vec![f64::NAN, f64::INFINITY];
    cy.u = vec![f64::NEG_INFINITY, -f64::NAN];
    // Period needs the previous record: none here.
    assert_eq!(cy.stage(Stage::Period), None);

    let dir = TempDir::new("nan");
    let path = dir.join("nan.mcap");
    let mut w = McapWriter::create(&path, RecordOptions::default()).unwrap();
    w.record(1, &ev).unwrap();
    w.record(2, &cy).unwrap();
    drop(w); // Drop finishes the file
    let (all, truncated) = read_all(&path);
    assert!(!truncated);
    let ev2: EventMsg = all[0].decode().unwrap();
    assert_eq!(bits(&ev2.bump), bits(&ev.bump));
    assert_eq!(ev2.effective_seq, None);
    let cy2: CycleMsg = all[1].decode().unwrap();
    assert_eq!(bits(&cy2.error), bits(&cy.error));
    assert_eq!(bits(&cy2.u), bits(&cy.u));
    assert_eq!(cy2.stage(Stage::Period), None);
    assert_eq!(cy2.stage(Stage::RoundTrip), cy.stage(Stage::RoundTrip));
}

/// The descriptor of message `name` in the recording's FileDescriptorSet.
fn descriptor(name: &str) -> prost_types::DescriptorProto {
    use prost::Message as _;
    let set = prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).unwrap();
    let short = name.strip_prefix("torqueloop.").unwrap();
    set.file[0]
        .message_type
        .iter()
        .find(|m| m.name() == short)
        .unwrap_or_else(|| panic!("{name} is in the descriptor set"))
        .clone()
}

#[test]
fn every_channel_carries_the_descriptor_set_and_names_its_message() {
    let dir = TempDir::new("schemas");
    let path = dir.join("run.mcap");
    let mut w = McapWriter::create(&path, RecordOptions::default()).unwrap();
    w.record(1, &SensorMsg::new(&sample(1))).unwrap();
    w.record(1, &CommandMsg::new(&command(1, 1))).unwrap();
    w.record(1, &StatusMsg::from(&status(1, 1))).unwrap();
    w.record(1, &CycleMsg::new(&cycle(1), None)).unwrap();
    w.record(1, &EventMsg::from(&notice(notice_kind::SWAP, true)))
        .unwrap();
    let empty = Histogram::new(3).unwrap();
    w.record(1, &LatencyMsg::from_histogram(Stage::Compute, 0, &empty))
        .unwrap();
    w.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), 6);
    for channel in summary.channels.values() {
        assert_eq!(channel.message_encoding, "protobuf", "{}", channel.topic);
        let schema = channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(&*schema.data, FILE_DESCRIPTOR_SET, "{}", channel.topic);
        // The name is the message's full protobuf name, and the set holds it.
        let _ = descriptor(&schema.name);
    }

    // The stages of a cycle are the report's stages, by name.
    let stages: BTreeSet<String> = descriptor("torqueloop.StageLatencies")
        .field
        .iter()
        .map(|f| f.name().to_owned())
        .collect();
    let names: BTreeSet<String> = Stage::ALL.iter().map(|s| s.name().to_owned()).collect();
    assert_eq!(stages, names);
    // A recorded array has the arm's length.
    let m = SensorMsg::new(&sample(1));
    assert_eq!((m.q.len(), m.dq.len()), (2, 2));
}

#[test]
fn a_recording_of_the_json_format_is_refused_naming_both_formats() {
    let dir = TempDir::new("format1");
    let path = dir.join("old.mcap");
    // As this crate wrote format 1: its channel records outside the chunks.
    let mut w = mcap::WriteOptions::new()
        .library("torqueloop-record/0.1.0 (channels outside chunks)")
        .use_chunks(false)
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let schema = w
        .add_schema("torqueloop.SensorMsg", "jsonschema", b"{}")
        .unwrap();
    let channel = w
        .add_channel(schema, SENSOR_TOPIC, "json", &BTreeMap::new())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        },
        br#"{"seq":0}"#,
    )
    .unwrap();
    w.finish().unwrap();
    drop(w);

    let e = match RecordingReader::open(&path) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a JSON recording was opened"),
    };
    assert!(
        e.contains("old.mcap")
            && e.contains("\"/sensor\"")
            && e.contains("format 1 (JSON messages")
            && e.contains("this build reads formats 2 and 3 (protobuf"),
        "{e}"
    );
    assert!(matches!(
        check_format(&path),
        Err(RecordError::Format { found: 1, .. })
    ));
}

#[test]
fn names_of_variants_kinds_and_empty_intervals() {
    assert_eq!(variant_name(0), "spsd");
    assert_eq!(variant_name(1), "spd");
    assert_eq!(variant_name(6), "de99");
    assert_eq!(variant_name(7), "—");
    assert_eq!(variant_name(u32::MAX), "—");
    assert_eq!(
        EventMsg::from(&notice(notice_kind::SWAP, true)).kind,
        "swap"
    );
    assert_eq!(
        EventMsg::from(&notice(notice_kind::FALLBACK, true)).kind,
        "fallback"
    );
    assert_eq!(EventMsg::from(&notice(77, true)).kind, "—");
    let refused = EventMsg::from(&notice(notice_kind::SWAP, false));
    assert!(!refused.accepted);
    assert_eq!(refused.effective_seq, None);
    assert_eq!(refused.message, "refused: (11) fails");
    let empty = LatencyMsg::from_histogram(Stage::Period, 5, &Histogram::new(3).unwrap());
    assert_eq!(
        (empty.count, empty.min, empty.p99, empty.max),
        (0, None, None, None)
    );
    assert_eq!(command_topic(4), "/source/4/command");
    assert_eq!(status_topic(4), "/controller/4/status");
    let id = build_identity();
    assert_eq!(id["version"], env!("CARGO_PKG_VERSION"));
    assert!(id["target"].contains(std::env::consts::OS));
}

#[test]
fn rotation_by_bytes_gives_parts_that_each_open_alone() {
    let dir = TempDir::new("rotate");
    let path = dir.join("run.mcap");
    // A stale part of an earlier, longer recording must not join this one.
    std::fs::write(dir.join("run-0001.mcap"), b"stale").unwrap();
    std::fs::write(dir.join("run-0002.mcap"), b"stale").unwrap();
    let options = RecordOptions {
        chunk_size: 4 * 1024,
        rotate_bytes: Some(16 * 1024),
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    assert!(!dir.join("run-0001.mcap").exists() && !dir.join("run-0002.mcap").exists());
    w.metadata(BUILD_METADATA, build_identity()).unwrap();
    w.metadata(CONFIG_METADATA, config_metadata()).unwrap();
    let n = 3000u64;
    for seq in 0..n {
        let t = seq * PERIOD_NS;
        w.record(t, &SensorMsg::new(&sample(seq))).unwrap();
        w.record(t, &CommandMsg::new(&command(seq, 1 + (seq % 2) as u32)))
            .unwrap();
        if seq % 400 == 399 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    let files = parts(&path);
    assert!(files.len() >= 3, "{files:?}");
    assert_eq!(files.len() as u32, w.part_count());
    assert_eq!(files[1], dir.join("run-0001.mcap"));
    assert_eq!(files[2], dir.join("run-0002.mcap"));
    let on_disk: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).unwrap().len())
        .sum();
    assert_eq!(on_disk, w.bytes_written());

    let mut total = 0;
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        // A complete MCAP on its own: summary and footer, and every message readable.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let count = mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(
            summary.stats.as_ref().unwrap().message_count,
            count as u64,
            "{f:?}"
        );
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.message_encoding, "protobuf");
            assert_eq!(m.channel.schema.as_ref().unwrap().encoding, "protobuf");
        }
        total += count;
        let meta = metadata(f).unwrap();
        assert_eq!(meta[CONFIG_METADATA], config_metadata(), "{f:?}");
        assert_eq!(meta[BUILD_METADATA], build_identity(), "{f:?}");
    }
    assert_eq!(total as u64, 2 * n);

    let (all, truncated) = read_all(&path);
    assert!(!truncated);
    let seqs: Vec<u64> = all
        .iter()
        .filter(|m| m.topic() == SENSOR_TOPIC)
        .map(|m| m.decode::<SensorMsg>().unwrap().seq)
        .collect();
    assert_eq!(seqs, (0..n).collect::<Vec<_>>());
    let commands = all
        .iter()
        .filter(|m| m.topic() == "/source/2/command")
        .count();
    assert_eq!(commands as u64, n / 2);
}

#[test]
fn rotation_by_log_time() {
    let dir = TempDir::new("rotate-secs");
    let path = dir.join("timed.mcap");
    let options = RecordOptions {
        rotate_secs: Some(1),
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    for seq in 0..1000u64 {
        w.record(seq * PERIOD_NS, &SensorMsg::new(&sample(seq)))
            .unwrap();
    }
    w.finish().unwrap();
    let files = parts(&path);
    assert_eq!(files.len(), 3, "{files:?}"); // 400 + 400 + 200 messages
    let (all, truncated) = read_all(&path);
    assert!(!truncated);
    assert_eq!(all.len(), 1000);
    let first_of_second: SensorMsg = {
        let mut r = RecordingReader::open(&files[1]).unwrap();
        r.next().unwrap().decode().unwrap()
    };
    assert_eq!(first_of_second.seq, 400);
}

#[test]
fn a_file_cut_short_reads_back_what_was_flushed() {
    let dir = TempDir::new("cut");
    let path = dir.join("live.mcap");
    let options = RecordOptions {
        chunk_size: 1 << 20,
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    w.metadata(BUILD_METADATA, build_identity()).unwrap();
    // (file length, messages flushed) after each flush: one "second" of 50 cycles each.
    let mut marks = vec![(w.bytes_written(), 0u64)];
    let mut seq = 0u64;
    for _ in 0..6 {
        for _ in 0..50 {
            w.record(seq * PERIOD_NS, &SensorMsg::new(&sample(seq)))
                .unwrap();
            seq += 1;
        }
        w.flush().unwrap();
        marks.push((w.bytes_written(), seq));
    }
    // Written but not flushed: still in the open chunk, as a kill would leave it.
    for _ in 0..30 {
        w.record(seq * PERIOD_NS, &SensorMsg::new(&sample(seq)))
            .unwrap();
        seq += 1;
    }
    let live = std::fs::read(&path).unwrap(); // what a kill -9 now leaves on disk
    assert_eq!(live.len() as u64, marks.last().unwrap().0);
    drop(w);

    let mut cuts: Vec<usize> = vec![0, 3, 8, 20];
    for pair in marks.windows(2) {
        let (a, b) = (pair[0].0 as usize, pair[1].0 as usize);
        cuts.extend([a, a + 1, a + 30, (a + b) / 2, b - 1]);
    }
    cuts.push(live.len());
    cuts.sort_unstable();
    cuts.dedup();
    for cut in cuts {
        let cut_path = dir.join("cut.mcap");
        std::fs::write(&cut_path, &live[..cut]).unwrap();
        let (all, truncated) = read_all(&cut_path);
        assert!(truncated, "cut at {cut}");
        // Every message of every flush that ended at or before the cut, nothing torn.
        let flushed = marks
            .iter()
            .filter(|(len, _)| *len as usize <= cut)
            .map(|(_, n)| *n)
            .max()
            .unwrap_or(0);
        let next = marks
            .iter()
            .map(|(_, n)| *n)
            .find(|&n| n > flushed)
            .unwrap_or(flushed);
        let n = all.len() as u64;
        assert!(
            n == flushed || n == next,
            "cut at {cut}: {n} messages, flushed {flushed}"
        );
        for (i, m) in all.iter().enumerate() {
            assert_eq!(m.decode::<SensorMsg>().unwrap().seq, i as u64);
        }
        if cut == live.len() {
            assert_eq!(n, 300, "a kill loses only what was not flushed");
        }
        let r = RecordingReader::open(&cut_path).unwrap();
        let _ = r.count();
        if cut as u64 >= marks[0].0 {
            let meta = metadata(&cut_path).unwrap();
            assert_eq!(meta[BUILD_METADATA], build_identity(), "cut at {cut}");
        }
    }

    // The finished file (Drop finished it) reads whole.
    let (all, truncated) = read_all(&path);
    assert!(!truncated);
    assert_eq!(all.len() as u64, seq);
}

#[test]
fn truncation_in_a_later_part_keeps_the_earlier_parts() {
    let dir = TempDir::new("cut-part");
    let path = dir.join("run.mcap");
    let options = RecordOptions {
        rotate_secs: Some(1),
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    for seq in 0..500u64 {
        w.record(seq * PERIOD_NS, &SensorMsg::new(&sample(seq)))
            .unwrap();
    }
    w.flush().unwrap();
    let second = w.current_path();
    let live = std::fs::read(&second).unwrap();
    drop(w);
    // Cut inside the second part's only chunk (just past its header records).
    std::fs::write(&second, &live[..100]).unwrap();
    let mut r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.parts().len(), 2);
    let n = r.by_ref().count();
    assert_eq!(
        n, 400,
        "the first part whole, the torn chunk of the second dropped"
    );
    assert!(r.truncated());
    assert_eq!(r.damage().unwrap().path, second);
}

/// Compression named in each chunk header of `bytes`.
fn chunk_compressions(bytes: &[u8]) -> Vec<String> {
    // Every CRC checked: the chunks', the data section's, the summary's.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut fed = 0;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.unwrap() {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(bytes.len() - fed);
                reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            LinearReadEvent::Record { opcode, data } => {
                if opcode == op::CHUNK {
                    if let Record::Chunk { header, .. } = mcap::parse_record(opcode, data).unwrap()
                    {
                        out.push(header.compression);
                    }
                }
            }
        }
    }
    out
}

#[test]
fn chunks_are_compressed_as_asked_zstd_by_default() {
    let dir = TempDir::new("compression");
    assert_eq!(RecordOptions::default().compression, Compression::Zstd);
    // The file's size as a percentage of the messages' bytes, at most (the cycle records'
    // doubles compress less than text did; their low bits are noise).
    for (compression, name, percent) in [
        (Compression::Lz4, "lz4", 80),
        (Compression::Zstd, "zstd", 60),
        (Compression::None, "", 0),
    ] {
        let path = dir.join(&format!("{}.mcap", compression.name()));
        let options = RecordOptions {
            compression,
            ..RecordOptions::default()
        };
        let mut w = McapWriter::create(&path, options).unwrap();
        let mut stages = CycleStages::new();
        let mut encoded = 0usize;
        let mut written = Vec::new();
        for seq in 0..4000u64 {
            let m = stages.message(&cycle(seq));
            encoded += m.encoded_len();
            w.record(seq * PERIOD_NS, &m).unwrap();
            written.push(m);
            if seq % 400 == 399 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        let file = std::fs::metadata(&path).unwrap().len() as usize;
        eprintln!("{name:?}: {encoded} bytes of protobuf in a {file}-byte file");
        assert!(
            percent == 0 || file * 100 < encoded * percent,
            "{name:?}: file {file} bytes for {encoded} bytes of protobuf"
        );
        if percent == 0 {
            assert!(
                file > encoded,
                "uncompressed: {file} bytes for {encoded} of protobuf"
            );
        }
        let bytes = std::fs::read(&path).unwrap();
        let compressions = chunk_compressions(&bytes);
        assert_eq!(compressions.len(), 10, "{name:?}");
        // The summary, as the mcap crate's indexed reader reads it.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, 4000);
        assert_eq!(stats.chunk_count, 10);
        assert_eq!(stats.message_start_time, 0);
        assert_eq!(stats.message_end_time, 3999 * PERIOD_NS);
        assert_eq!(summary.chunk_indexes.len(), 10);
        assert_eq!(summary.channels.len(), 1);
        assert_eq!(summary.channels.values().next().unwrap().topic, CYCLE_TOPIC);
        let mut indexed = 0;
        for index in &summary.chunk_indexes {
            for m in summary.stream_chunk(&bytes, index).unwrap() {
                m.unwrap();
                indexed += 1;
            }
            let offsets = summary.read_message_indexes(&bytes, index).unwrap();
            assert_eq!(offsets.len(), 1);
        }
        assert_eq!(indexed, 4000);
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 4000);
        assert!(compressions.iter().all(|c| c == name), "{compressions:?}");
        // Read back by both readers, bit for bit.
        let (all, truncated) = read_all(&path);
        assert!(!truncated);
        let back: Vec<CycleMsg> = all.iter().map(|m| m.decode().unwrap()).collect();
        assert_eq!(back, written, "{name:?}");
        let mut seen = Vec::new();
        let mut r = RecordingReader::open(&path).unwrap();
        r.visit(
            |_| true,
            |m| {
                seen.push(decode::<CycleMsg>(m.payload).unwrap());
                Ok::<(), ()>(())
            },
        )
        .unwrap();
        assert!(!r.truncated(), "{:?}", r.damage());
        assert_eq!(seen, written, "{name:?}");
    }
}

#[test]
fn a_part_holds_at_most_max_chunks_per_part_chunks() {
    let dir = TempDir::new("chunk-cap");
    let path = dir.join("capped.mcap");
    let options = RecordOptions {
        chunk_size: 2048,
        max_chunks_per_part: 4,
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    for seq in 0..600u64 {
        w.record(seq, &SensorMsg::new(&sample(seq))).unwrap();
        w.record(seq, &CommandMsg::new(&command(seq, 1 + (seq % 3) as u32)))
            .unwrap();
        if seq % 50 == 49 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    let files = parts(&path);
    assert!(files.len() > 3, "{files:?}");
    for (i, f) in files.iter().enumerate() {
        let chunks = chunk_compressions(&std::fs::read(f).unwrap()).len();
        // Every part but the last is full, none over.
        assert!(chunks <= 4, "{f:?}: {chunks} chunks");
        if i + 1 < files.len() {
            assert_eq!(chunks, 4, "{f:?}");
        }
    }
    let (all, truncated) = read_all(&path);
    assert!(!truncated);
    assert_eq!(all.len(), 1200);
}

#[test]
fn tiny_rotation_limits_still_put_a_message_in_each_part() {
    let dir = TempDir::new("tiny");
    let path = dir.join("tiny.mcap");
    let options = RecordOptions {
        rotate_bytes: Some(1),
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    for seq in 0..5u64 {
        w.record(seq, &SensorMsg::new(&sample(seq))).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(parts(&path).len(), 5);
    assert_eq!(read_all(&path).0.len(), 5);
}

#[test]
fn the_writer_can_move_to_a_recorder_thread() {
    fn send<T: Send>() {}
    send::<McapWriter>();
    send::<RecordingReader>();
}

/// Writes a recording with every kind of message, the way the plant does (a flush every 50
/// cycles, a second source, an event).
fn a_run(w: &mut McapWriter, cycles: u64) {
    let mut stages = CycleStages::new();
    for seq in 0..cycles {
        let t = seq * PERIOD_NS;
        w.record(t, &SensorMsg::new(&sample(seq))).unwrap();
        w.record(t, &CommandMsg::new(&command(seq, 1))).unwrap();
        if seq % 3 == 0 {
            w.record(t, &CommandMsg::new(&command(seq, 2))).unwrap();
        }
        w.record(t, &StatusMsg::from(&status(seq, 1))).unwrap();
        w.record(t, &stages.message(&cycle(seq))).unwrap();
        if seq == 70 {
            w.record(t, &EventMsg::from(&notice(notice_kind::SWAP, true)))
                .unwrap();
        }
        if seq % 50 == 49 {
            w.flush().unwrap();
        }
    }
}

/// (topic, sequence, log time, payload) of what the visitor hands out for `wants`, and whether
/// it found the file truncated.
type Seen = Vec<(String, u32, u64, Vec<u8>)>;

fn visited(path: &std::path::Path, wants: &(dyn Fn(&str) -> bool + Sync)) -> (Seen, bool) {
    let mut out = Vec::new();
    let mut r = RecordingReader::open(path).unwrap();
    r.visit(wants, |m| {
        out.push((
            m.topic.to_owned(),
            m.sequence,
            m.log_time_ns,
            m.payload.to_vec(),
        ));
        Ok::<(), ()>(())
    })
    .unwrap();
    (out, r.truncated())
}

fn iterated(path: &std::path::Path, wants: &(dyn Fn(&str) -> bool + Sync)) -> (Seen, bool) {
    let mut r = RecordingReader::open(path).unwrap();
    let out = r
        .by_ref()
        .filter(|m| wants(m.topic()))
        .map(|m| (m.topic().to_owned(), m.sequence, m.log_time_ns, m.payload))
        .collect();
    (out, r.truncated())
}

/// The visitor against the streaming reader (the mcap crate's), on `bytes` cut at many points:
/// the same messages and the same verdict, whatever the topics asked for.
fn visitor_matches_the_streaming_reader(dir: &TempDir, bytes: &[u8], step: usize) {
    let wanted: [&(dyn Fn(&str) -> bool + Sync); 4] = [
        &|_| true,
        &|t| t == SENSOR_TOPIC || t == "/controller/1/status",
        &|t| t == EVENTS_TOPIC,
        &|t| t == CYCLE_TOPIC,
    ];
    let path = dir.join("cut.mcap");
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(step).collect();
    cuts.extend([bytes.len() - 1, bytes.len()]);
    for cut in cuts {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        for (k, wants) in wanted.iter().enumerate() {
            let (a, ta) = visited(&path, wants);
            let (b, tb) = iterated(&path, wants);
            assert_eq!(
                ta,
                tb,
                "cut at {cut} of {}, filter {k}: truncated",
                bytes.len()
            );
            assert_eq!(
                a.len(),
                b.len(),
                "cut at {cut} of {}, filter {k}",
                bytes.len()
            );
            assert!(a == b, "cut at {cut}, filter {k}: different messages");
        }
        assert_eq!(cut == bytes.len(), !iterated(&path, &|_| true).1);
    }
}

#[test]
fn the_visitor_reads_what_the_streaming_reader_reads_from_cut_files() {
    let dir = TempDir::new("visit");
    let path = dir.join("run.mcap");
    for compression in [Compression::Lz4, Compression::Zstd, Compression::None] {
        let options = RecordOptions {
            compression,
            chunk_size: 8 * 1024,
            ..RecordOptions::default()
        };
        let mut w = McapWriter::create(&path, options).unwrap();
        w.metadata(BUILD_METADATA, build_identity()).unwrap();
        a_run(&mut w, 200);
        w.finish().unwrap();
        drop(w);
        let bytes = std::fs::read(&path).unwrap();
        let step = (bytes.len() / 300).max(1);
        visitor_matches_the_streaming_reader(&dir, &bytes, step);
    }
}

/// A recording as the mcap crate's writer makes it (channels inside the chunks, one chunk
/// group): what earlier builds wrote. The visitor reads it too, and skips chunks only where the
/// summary has named every channel.
#[test]
fn the_visitor_reads_files_of_the_mcap_crates_writer() {
    let dir = TempDir::new("visit-old");
    let path = dir.join("old.mcap");
    for compression in [
        Some(mcap::Compression::Zstd),
        Some(mcap::Compression::Lz4),
        None,
    ] {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(8 * 1024))
            .disable_seeking(true)
            .compression_threads(0)
            .create(NoSeek(file, 0))
            .unwrap();
        let mut ids = std::collections::HashMap::new();
        let mut mine =
            McapWriter::create(dir.join("scratch.mcap"), RecordOptions::default()).unwrap();
        // Messages as this crate serializes them, written through the mcap crate.
        let mut put = |w: &mut mcap::Writer<NoSeek>,
                       topic: &str,
                       name: &str,
                       seq: u64,
                       t: u64,
                       payload: Vec<u8>| {
            let id = *ids.entry(topic.to_owned()).or_insert_with(|| {
                let s = w
                    .add_schema(name, SCHEMA_ENCODING, FILE_DESCRIPTOR_SET)
                    .unwrap();
                w.add_channel(s, topic, MESSAGE_ENCODING, &BTreeMap::new())
                    .unwrap()
            });
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &payload).unwrap();
        };
        let mut stages = CycleStages::new();
        for seq in 0..200u64 {
            let t = seq * PERIOD_NS;
            let s = SensorMsg::new(&sample(seq)).encode_to_vec();
            put(&mut w, SENSOR_TOPIC, "torqueloop.SensorMsg", seq, t, s);
            let c = stages.message(&cycle(seq)).encode_to_vec();
            put(&mut w, CYCLE_TOPIC, "torqueloop.CycleMsg", seq, t, c);
            let st = StatusMsg::from(&status(seq, 1)).encode_to_vec();
            put(
                &mut w,
                "/controller/1/status",
                "torqueloop.StatusMsg",
                seq,
                t,
                st,
            );
            if seq == 120 {
                let e = EventMsg::from(&notice(notice_kind::SWAP, true)).encode_to_vec();
                put(&mut w, EVENTS_TOPIC, "torqueloop.EventMsg", 0, t, e);
            }
            if seq % 50 == 49 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        drop(w);
        mine.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let step = (bytes.len() / 200).max(1);
        visitor_matches_the_streaming_reader(&dir, &bytes, step);
    }
}

/// A `Write + Seek` that only tells its position (the mcap writer with buffered chunks never
/// seeks).
struct NoSeek(std::io::BufWriter<std::fs::File>, u64);

impl std::io::Write for NoSeek {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let n = self.0.write(b)?;
        self.1 += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

impl std::io::Seek for NoSeek {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        match pos {
            std::io::SeekFrom::Current(0) => Ok(self.1),
            _ => Err(std::io::Error::other("no seeking")),
        }
    }
}
