//! Python's PyPI `mcap` reader decodes a recording (what a user outside Rust gets).

mod common;

use std::collections::BTreeMap;

use common::*;
use torqueloop_record::*;
use torqueloop_system_tests::python;

/// Counts messages per topic with `mcap.reader.make_reader` (summary and chunk indexes: the
/// seeking path) and again with the stream reader (the linear path), decodes each payload with
/// PyPI `mcap-protobuf-support` from the schema in the file alone, and prints the counts, the
/// decoded messages' type names and the bits of the first sample's q[0].
const SCRIPT: &str = r#"
import json, struct, sys
from collections import Counter
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema
from mcap_protobuf.decoder import DecoderFactory

counts = Counter()
encodings = set()
types = {}
q0 = None
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        encodings.add((schema.encoding, channel.message_encoding))
        types[channel.topic] = decoded.DESCRIPTOR.full_name
        counts[channel.topic] += 1
        if channel.topic == "/sensor" and q0 is None:
            q0 = struct.unpack("<Q", struct.pack("<d", decoded.q[0]))[0]

streamed = Counter()
schemas, channels, decoders = {}, {}, {}
factory = DecoderFactory()
with open(sys.argv[1], "rb") as f:
    for record in StreamReader(f).records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            decoders[record.id] = factory.decoder_for(record.message_encoding, schemas[record.schema_id])
        elif isinstance(record, Message):
            decoders[record.channel_id](record.data)
            streamed[channels[record.channel_id].topic] += 1

print(json.dumps({"counts": counts, "streamed": streamed, "q0_bits": q0, "types": types,
                  "encodings": sorted(map(list, encodings))}))
"#;

#[test]
fn python_mcap_reads_the_recording() {
    let probe = python()
        .args(["-c", "import mcap, mcap_protobuf, zstandard, lz4"])
        .output()
        .expect("the tests' Python starts");
    assert!(
        probe.status.success(),
        "the tests' Python cannot import mcap/mcap_protobuf/zstandard/lz4 ({}): tests/python-env.sh installs tests/requirements.txt",
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    for compression in [Compression::Lz4, Compression::Zstd, Compression::None] {
        python_reads(compression);
    }
}

fn python_reads(compression: Compression) {
    let dir = TempDir::new("python");
    let path = dir.join("py.mcap");
    let options = RecordOptions {
        compression,
        ..RecordOptions::default()
    };
    let mut w = McapWriter::create(&path, options).unwrap();
    w.metadata(BUILD_METADATA, build_identity()).unwrap();
    let mut stages = CycleStages::new();
    let mut first = SensorMsg::new(&sample(0));
    first.q[0] = 0.1 + 0.2;
    for seq in 0..120u64 {
        let t = seq * PERIOD_NS;
        let s = if seq == 0 {
            first.clone()
        } else {
            SensorMsg::new(&sample(seq))
        };
        w.record(t, &s).unwrap();
        w.record(t, &CommandMsg::new(&command(seq, 1))).unwrap();
        if seq % 3 == 0 {
            w.record(t, &CommandMsg::new(&command(seq, 2))).unwrap();
        }
        w.record(t, &StatusMsg::from(&status(seq, 1))).unwrap();
        w.record(t, &stages.message(&cycle(seq))).unwrap();
        if seq % 40 == 39 {
            w.flush().unwrap();
        }
    }
    w.record(0, &EventMsg::from(&torqueloop_proto::SwapNotice::default()))
        .unwrap();
    w.finish().unwrap();

    let out = python().args(["-c", SCRIPT]).arg(&path).output().unwrap();
    assert!(
        out.status.success(),
        "python failed on {compression:?} chunks: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let expected: BTreeMap<String, u64> = [
        ("/sensor", 120),
        ("/source/1/command", 120),
        ("/source/2/command", 40),
        ("/controller/1/status", 120),
        ("/cycle", 120),
        ("/events", 1),
    ]
    .into_iter()
    .map(|(k, n)| (k.to_owned(), n))
    .collect();
    for key in ["counts", "streamed"] {
        let got: BTreeMap<String, u64> = serde_json::from_value(v[key].clone()).unwrap();
        assert_eq!(got, expected, "{key}, {compression:?}");
    }
    assert_eq!(v["q0_bits"], (0.1f64 + 0.2).to_bits());
    assert_eq!(
        v["encodings"],
        serde_json::json!([["protobuf", "protobuf"]])
    );
    for (topic, name) in [
        ("/sensor", "torqueloop.SensorMsg"),
        ("/source/1/command", "torqueloop.CommandMsg"),
        ("/controller/1/status", "torqueloop.StatusMsg"),
        ("/cycle", "torqueloop.CycleMsg"),
        ("/events", "torqueloop.EventMsg"),
    ] {
        assert_eq!(v["types"][topic], name, "{compression:?}");
    }
}
