//! Recordings the ecosystem opens, checked with someone else's readers: run.mcap with PyPI
//! `mcap`, the interval logs with PyPI `hdrhistogram`, the live view with a WebSocket client
//! speaking the Foxglove protocol; and `torqueloop replay` reproducing the recorded commands.

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};
use torqueloop_system_tests::{
    binary, config, free_port, json, python_json, read_json_file, run, run_json, temp_dir,
    wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// A decoded protobuf message as a dict of every field its descriptor lists (an absent optional
/// as None, a non-finite double as None so that the JSON printed is JSON): what the tests look
/// at, and what Foxglove's message paths address.
const PROTO_TO_DICT: &str = r#"
import math
def to_dict(m):
    out = {}
    for f in m.DESCRIPTOR.fields:
        if f.is_repeated:
            v = [to_dict(x) if f.message_type else x for x in getattr(m, f.name)]
        elif f.has_presence and not m.HasField(f.name):
            v = None
        else:
            v = getattr(m, f.name)
            v = to_dict(v) if f.message_type else v
        out[f.name] = v
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else
                [None if isinstance(x, float) and not math.isfinite(x) else x for x in v]
                if isinstance(v, list) else v) for k, v in out.items()}
"#;

/// Per topic: message count and the first message; the metadata records; a check that every
/// channel is protobuf with its FileDescriptorSet in the file, decoded by PyPI
/// `mcap-protobuf-support` from the file alone (what Foxglove shows natively); and the cycles
/// that applied a command (flag APPLIED), with how many of them carry, bit for bit, the u of
/// their source's status for the same seq.
const MCAP_SUMMARY: &str = r#"
import json, sys, collections
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
counts, first, seqs = collections.Counter(), {}, collections.defaultdict(list)
applied_u, status_u = {}, {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        assert channel.message_encoding == "protobuf", channel
        assert schema.encoding == "protobuf", schema
        assert decoded.DESCRIPTOR.full_name == schema.name, (schema.name, decoded.DESCRIPTOR.full_name)
        msg = to_dict(decoded)
        counts[channel.topic] += 1
        first.setdefault(channel.topic, msg)
        if "seq" in msg and channel.topic in ("/sensor", "/cycle"):
            seqs[channel.topic].append(msg["seq"])
        if channel.topic == "/cycle" and decoded.flags & 8:
            applied_u[(decoded.active_source, decoded.seq)] = list(decoded.u)
        if channel.topic.endswith("/status"):
            status_u[(decoded.source_id, decoded.seq)] = list(decoded.u)
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
in_order = {t: s == list(range(s[0], s[0] + len(s))) for t, s in seqs.items()}
print(json.dumps({"counts": counts, "first": first, "metadata": meta, "in_order": in_order,
    "applied_cycles": len(applied_u),
    "applied_u_is_status_u": sum(status_u.get(k) == u for k, u in applied_u.items())}))
"#;

/// Per interval log in a directory: intervals and the total count, as HdrHistogram's Python
/// implementation decodes them.
const HLOG_TOTALS: &str = r#"
import glob, json, os, sys
from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader
out = {}
for path in sorted(glob.glob(os.path.join(sys.argv[1], "*.hlog"))):
    reader = HistogramLogReader(path, HdrHistogram(1, 3600 * 10**9, 3))
    intervals, total = 0, 0
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        intervals += 1
        total += h.get_total_count()
    out[os.path.basename(path)[:-5]] = {"intervals": intervals, "total": total}
print(json.dumps(out))
"#;

fn mcap_summary(path: &Path) -> serde_json::Value {
    python_json(
        &format!("{PROTO_TO_DICT}{MCAP_SUMMARY}"),
        &[path.to_str().unwrap()],
    )
}

fn replay(args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = run(binary("torqueloop").arg("replay").args(args).arg("--json"));
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), json(&out))
}

/// Every path the shipped Foxglove layout plots names a recorded topic and a field its
/// messages have (a message path: `/topic{filter}.field.sub[i]`), so the layout cannot drift
/// from the recording.
fn layout_paths_resolve(summary: &serde_json::Value) {
    let layout = read_json_file(
        &torqueloop_system_tests::workspace_root().join("docs/foxglove-layout.json"),
    );
    let mut checked = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        let paths: Vec<String> = match panel["paths"].as_array() {
            Some(p) => p
                .iter()
                .map(|p| p["value"].as_str().unwrap().to_owned())
                .collect(),
            None => vec![panel["topicPath"].as_str().unwrap().to_owned()],
        };
        for path in paths {
            let topic_end = path.find(['.', '{']).unwrap_or(path.len());
            let topic = &path[..topic_end];
            let mut msg = summary["first"][topic].clone();
            if msg.is_null() && topic == "/events" {
                // Recorded only when something happens; this run swapped nothing.
                continue;
            }
            assert!(!msg.is_null(), "{id}: `{path}` names no recorded topic");
            let rest = path[topic_end..]
                .split_once('}')
                .map_or(&path[topic_end..], |(_, r)| r);
            for part in rest.split('.').filter(|p| !p.is_empty()) {
                let (field, index) = match part.split_once('[') {
                    Some((f, i)) => (f, Some(i.trim_end_matches(']').parse::<usize>().unwrap())),
                    None => (part, None),
                };
                assert!(
                    msg.as_object().is_some_and(|o| o.contains_key(field)),
                    "{id}: `{path}`: no `{field}` in the recorded {topic} message {msg}"
                );
                msg = msg[field].clone();
                if let Some(i) = index {
                    assert!(
                        msg.as_array().is_some_and(|a| i < a.len()),
                        "{id}: `{path}`: `{field}` has no element {i}"
                    );
                    msg = msg[i].clone();
                }
            }
            checked += 1;
        }
    }
    assert!(checked >= 20, "the layout plots {checked} paths");
}

fn lockstep_run(dir: &Path, inst: &str, cfg: &Path, extra: &[&str]) -> serde_json::Value {
    run_json(
        binary("torqueloop")
            .args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
            .arg(cfg)
            .args(["--set", &format!("ipc.instance={inst}"), "--out"])
            .arg(dir)
            .args(extra),
    )
}

#[test]
fn a_lockstep_recording_opens_in_pypi_mcap_with_a_message_per_cycle_and_replays_bit_for_bit() {
    let dir = temp_dir("rec-lockstep");
    let report = lockstep_run(&dir, &instance("rl"), &config("paper-spd.toml"), &[]);
    let cycles = report["cycles"].as_u64().unwrap();
    assert_eq!(cycles, 4000, "10 s at 400 Hz");
    let mcap = dir.join("run.mcap");
    let s = mcap_summary(&mcap);
    for topic in ["/sensor", "/cycle", "/controller/1/status"] {
        assert_eq!(s["counts"][topic], cycles, "{topic}: {}", s["counts"]);
    }
    // Every command was applied, so each is recorded once, as its cycle: the cycle's u is the
    // law's (its status's), and no command channel repeats it.
    assert_eq!(s["applied_cycles"], cycles, "{s}");
    assert_eq!(s["applied_u_is_status_u"], cycles, "{s}");
    assert!(
        s["counts"]["/source/1/command"].is_null(),
        "{}",
        s["counts"]
    );
    assert_eq!(s["in_order"]["/sensor"], true);
    assert_eq!(s["in_order"]["/cycle"], true);
    // One latency summary per stage and second of loop time.
    assert_eq!(s["counts"]["/latency"], 5 * 10, "{}", s["counts"]);
    assert_eq!(s["first"]["/cycle"]["variant_name"], "spd");
    assert!(s["first"]["/cycle"]["latency_ns"]["round_trip"].is_u64());
    assert_eq!(s["first"]["/controller/1/status"]["gap"], 0);
    let recorded_cfg = s["metadata"]["config"]["toml"].as_str().unwrap();
    assert!(recorded_cfg.contains("variant = \"spd\""), "{recorded_cfg}");
    assert_eq!(s["metadata"]["config"]["mode"], "lockstep");
    assert!(
        s["metadata"]["build"]["version"].is_string(),
        "{}",
        s["metadata"]
    );
    assert_eq!(
        s["metadata"]["build"]["recording_format"], "3",
        "{}",
        s["metadata"]
    );
    // The arm it is of, for a reader that plots per joint: the paper's.
    assert_eq!(s["metadata"]["arm"]["dof"], "2", "{}", s["metadata"]);
    assert_eq!(s["metadata"]["arm"]["joints"], "q1,q2");
    assert_eq!(s["metadata"]["arm"]["params"], "7");
    let plant = read_json_file(&dir.join("plant.json"));
    assert!(plant["recording_bytes"].as_u64().unwrap() > 0, "{plant}");
    layout_paths_resolve(&s);
    // The run's own layout lies beside its recording: the paper's arm's, the shipped one.
    assert_eq!(
        std::fs::read_to_string(dir.join("foxglove-layout.json")).unwrap(),
        std::fs::read_to_string(
            torqueloop_system_tests::workspace_root().join("docs/foxglove-layout.json")
        )
        .unwrap()
    );

    // The recorded law on the recorded samples: every command, bit for bit.
    let (code, r) = replay(&[dir.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["mode"], "same-law");
    assert_eq!(r["bit_for_bit"], true, "{r}");
    assert_eq!(r["differences"]["compared"], cycles);
    assert_eq!(r["differences"]["identical"], cycles);
    assert_eq!(r["skipped"], 0);
    assert_eq!(r["truncated"], false);

    // Closed loop with the recorded law re-simulates the same run: the same commands.
    let (code, r) = replay(&[mcap.to_str().unwrap(), "--closed-loop"]);
    assert_eq!((code, &r["bit_for_bit"]), (Some(0), &true.into()), "{r}");

    // What SPDhc+ would have commanded on the same samples: other commands, told apart.
    let written = dir.join("what-if.mcap");
    let (code, r) = replay(&[
        mcap.to_str().unwrap(),
        "--variant",
        "spdhc",
        "--write",
        written.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "a what-if is not a failure: {r}");
    assert_eq!(r["mode"], "open-loop");
    assert_eq!(r["variant"], "spdhc");
    assert_eq!(r["bit_for_bit"], false);
    assert_eq!(r["differences"]["compared"], cycles);
    assert_eq!(r["differences"]["first_divergent_seq"], 0);
    let max = r["differences"]["max_abs_du"].as_array().unwrap();
    assert!(max.iter().all(|d| d.as_f64().unwrap() > 0.0), "{r}");
    assert!(
        max.iter().all(|d| d.as_f64().unwrap() < 200.0),
        "within the torque bounds' reach: {r}"
    );
    let w = mcap_summary(&written);
    assert_eq!(w["counts"]["/replay/command"], cycles, "{}", w["counts"]);
    assert_eq!(w["first"]["/replay/command"]["seq"], 0);
    assert_eq!(w["metadata"]["replay"]["variant"], "spdhc");

    // An unknown law and a file that is not a recording are refused, saying so.
    let out =
        run(binary("torqueloop").args(["replay", mcap.to_str().unwrap(), "--variant", "pid"]));
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("invalid value 'pid' for '--variant <VARIANT>'")
            && stderr.contains("spdhc-exact"),
        "names the laws there are: {stderr}"
    );
    let out = run(binary("torqueloop").args(["replay", dir.join("plant.json").to_str().unwrap()]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("cannot replay"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_with_a_swap_schedule_and_switch_requests_replays_bit_for_bit_across_every_swap() {
    let dir = temp_dir("rec-swaps");
    let inst = instance("rs");
    let schedule = "\n[[swap]]\nat_s = 2.0\nvariant = \"spdhc\"\n[[swap]]\nat_s = 4.0\nvariant = \"spsd\"\nblend_cycles = 40\nset = [\"controller.kd=[30.0, 1.5]\"]\n";
    let cfg = dir.join("swaps.toml");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(config("paper-spd.toml")).unwrap() + schedule,
    )
    .unwrap();
    // A long lockstep run, swapped by request too while it runs.
    let launcher = binary("torqueloop")
        .args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
        .arg(&cfg)
        .args([
            "--duration",
            "400",
            "--set",
            &format!("ipc.instance={inst}"),
            "--out",
        ])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let switch = |args: &[&str]| {
        run(binary("torqueloop")
            .args(["switch", "--json", "--instance", &inst])
            .args(args))
    };
    // The first is answered once carried out; the second takes the next cycle after it
    // arrives, wherever that falls (the recording says where).
    let first = switch(&[
        "--variant",
        "de99",
        "--at-seq",
        "100000",
        "--set",
        "controller.de99.lambda_p=[20.0, 20.0]",
    ]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let second = switch(&["--variant", "spd", "--blend-cycles", "25"]);
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    let out = launcher.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = json(&out);
    assert_eq!(
        report["swap_stats"]["carried_out"], 4,
        "{}",
        report["swaps"]
    );

    let (code, r) = replay(&[dir.join("run.mcap").to_str().unwrap()]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["swaps"], 4, "every swap carried out again: {r}");
    assert_eq!(r["bit_for_bit"], true, "{r}");
    assert_eq!(r["differences"]["compared"], report["cycles"]);
    let s = mcap_summary(&dir.join("run.mcap"));
    assert_eq!(s["counts"]["/events"], 4, "{}", s["counts"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_realtime_recording_has_every_cycle_its_hlogs_decode_in_pypi_hdrhistogram_and_it_replays() {
    let dir = temp_dir("rec-realtime");
    let inst = instance("rt");
    let launcher = binary("torqueloop")
        .args(["run", "--json", "--quiet", "--duration", "4", "--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A swap by request, while it runs in real time.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let out = run(binary("torqueloop").args([
            "switch",
            "--json",
            "--instance",
            &inst,
            "--variant",
            "spdhc",
            "--timeout-s",
            "2",
        ]));
        if out.status.success() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let out = launcher.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = json(&out);
    let cycles = report["cycles"].as_u64().unwrap();
    assert_eq!(cycles, 1600);
    let s = mcap_summary(&dir.join("run.mcap"));
    assert_eq!(s["counts"]["/sensor"], cycles, "{}", s["counts"]);
    assert_eq!(s["counts"]["/cycle"], cycles, "{}", s["counts"]);
    assert_eq!(s["metadata"]["config"]["mode"], "realtime");
    // The commands the plant applied are its cycles with APPLIED: one per cycle unless one came
    // too late.
    let applied = s["applied_cycles"].as_u64().unwrap();
    assert_eq!(applied, report["sources"][0]["applied"], "{report}");
    assert!(applied + report["deadline_misses"].as_u64().unwrap() >= cycles);

    let (code, r) = replay(&[dir.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["bit_for_bit"], true, "{r}");
    // Every swap the run carried out, once: one, or two when the first request's answer came
    // after the client's 2 s timeout on a loaded host and the loop above asked again.
    let carried_out = report["swap_stats"]["carried_out"].as_u64().unwrap();
    assert!((1..=2).contains(&carried_out), "{report}");
    assert_eq!(r["swaps"], carried_out, "{r}");
    assert_eq!(
        r["differences"]["compared"].as_u64().unwrap() + r["unverified"].as_u64().unwrap(),
        r["steps"].as_u64().unwrap()
    );
    // Each sample was stepped on (as the controller did) or skipped (one it missed).
    assert_eq!(r["samples"], cycles);
    assert_eq!(
        r["steps"].as_u64().unwrap() + r["skipped"].as_u64().unwrap(),
        cycles,
        "{r}"
    );
    assert!(
        r["differences"]["compared"].as_u64().unwrap() >= cycles / 2,
        "{r}"
    );

    // HdrHistogram's Python implementation reads every interval log, to the report's counts.
    let totals = python_json(HLOG_TOTALS, &[dir.join("latency").to_str().unwrap()]);
    let latency = &read_json_file(&dir.join("supervisor.json"))["latency_ns"];
    for stage in [
        "round_trip",
        "sample_to_controller",
        "tick_lateness",
        "period",
        "compute",
    ] {
        assert_eq!(
            totals[stage]["total"], latency[stage]["count"],
            "{stage}: {totals}"
        );
        assert!(
            totals[stage]["intervals"].as_u64().unwrap() >= 3,
            "{totals}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Subscribes to `/cycle` and `/latency` through the Foxglove WebSocket protocol and reports
/// what arrived: the server's info, the advertised topics, and the decoded messages.
const FOXGLOVE_CLIENT: &str = r#"
import base64, json, struct, sys, time
import websocket
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

def message_class(channel):
    # What the Foxglove app does with a protobuf channel: the schema is a base64
    # FileDescriptorSet, its name the message's full name.
    assert channel["schemaEncoding"] == "protobuf", channel
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"])).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))

url, want = sys.argv[1], int(sys.argv[2])
deadline = time.time() + 30
while True:
    try:
        ws = websocket.create_connection(url, subprotocols=["foxglove.websocket.v1"], timeout=10)
        break
    except OSError:
        if time.time() > deadline:
            raise
        time.sleep(0.1)
info = json.loads(ws.recv())
advertise = json.loads(ws.recv())
channels = {c["topic"]: c for c in advertise["channels"]}
subs = {1: "/cycle", 2: "/latency"}
classes = {t: message_class(channels[t]) for t in subs.values()}
ws.send(json.dumps({"op": "subscribe", "subscriptions": [
    {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
got = {"/cycle": [], "/latency": []}
while (len(got["/cycle"]) < want or len(got["/latency"]) < 5) and time.time() < deadline:
    data = ws.recv()
    if isinstance(data, str):
        continue
    assert data[0] == 1, data[:1]
    sub, stamp = struct.unpack("<IQ", data[1:13])
    got[subs[sub]].append(to_dict(classes[subs[sub]].FromString(data[13:])))
ws.close()
print(json.dumps({
    "op": info["op"], "name": info["name"], "protocol": ws.subprotocol,
    "topics": sorted(channels), "encodings": sorted({c["encoding"] for c in channels.values()}),
    "cycles": len(got["/cycle"]), "cycle_seqs_increase": all(
        a["seq"] < b["seq"] for a, b in zip(got["/cycle"], got["/cycle"][1:])),
    "first_cycle": got["/cycle"][0] if got["/cycle"] else None,
    "variant_names": sorted({c["variant_name"] for c in got["/cycle"]}),
    "latency_stages": sorted({m["stage"] for m in got["/latency"]}),
}))
"#;

#[test]
fn the_live_view_serves_cycle_records_and_latency_to_a_foxglove_websocket_client() {
    let dir = temp_dir("rec-live");
    let inst = instance("lv");
    let port = free_port();
    let launcher: Child = binary("torqueloop")
        .args(["run", "--json", "--quiet", "--duration", "8", "--live"])
        .arg(format!("127.0.0.1:{port}"))
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _guard = KillOnDrop(vec![launcher.id()]);
    let got = python_json(
        &format!("{PROTO_TO_DICT}{FOXGLOVE_CLIENT}"),
        &[&format!("ws://127.0.0.1:{port}"), "20"],
    );
    assert_eq!(got["op"], "serverInfo");
    assert!(got["name"].as_str().unwrap().contains(&inst), "{got}");
    assert_eq!(got["encodings"], serde_json::json!(["protobuf"]));
    for topic in ["/cycle", "/events", "/latency", "/controller/1/status"] {
        assert!(
            got["topics"].as_array().unwrap().iter().any(|t| t == topic),
            "{got}"
        );
    }
    assert!(got["cycles"].as_u64().unwrap() >= 20, "{got}");
    assert_eq!(got["cycle_seqs_increase"], true, "{got}");
    // A cycle without an applied command (held on a missed deadline) has no variant ("—").
    assert!(
        got["variant_names"]
            .as_array()
            .unwrap()
            .iter()
            .any(|v| v == "spd"),
        "{got}"
    );
    assert!(
        got["first_cycle"]["error"].as_array().unwrap().len() == 2,
        "{got}"
    );
    assert!(got["latency_stages"]
        .as_array()
        .unwrap()
        .iter()
        .any(|s| s == "round_trip"));
    let mut launcher = launcher;
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(60));
    assert!(status.success());
    // A second server on a port that is taken is refused before the run starts.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let out = run(binary("torqueloop-supervisor")
        .args(["--quiet", "--live"])
        .arg(taken.local_addr().unwrap().to_string())
        .args(["--set", &format!("ipc.instance={inst}x")]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("cannot listen"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A non-loopback address without live.allow_remote is refused, saying how to allow it.
    let out = run(binary("torqueloop-supervisor")
        .args(["--quiet", "--live", "0.0.0.0:0"])
        .args(["--set", &format!("ipc.instance={inst}y")]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("live.allow_remote"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plant_killed_mid_recording_leaves_a_file_that_replays_up_to_the_kill() {
    let dir = temp_dir("rec-kill");
    let inst = instance("rk");
    let cfg = dir.join("config.toml");
    let c = torqueloop_config::Config::load(
        &config("paper-spd.toml"),
        &[
            format!("ipc.instance={inst}"),
            "plant.mode=lockstep".into(),
            "loop.duration_s=0".into(),
        ],
    )
    .unwrap();
    std::fs::write(&cfg, c.to_toml().unwrap()).unwrap();
    let args = |extra: &[&str]| {
        let mut a = vec!["--config".to_string(), cfg.display().to_string()];
        a.extend(extra.iter().map(|s| (*s).to_string()));
        a
    };
    let mut controller = binary("torqueloop-controller")
        .args(args(&[]))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut plant = binary("torqueloop-plant")
        .args(args(&["--out", dir.to_str().unwrap()]))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let _guard = KillOnDrop(vec![controller.id(), plant.id()]);
    // Until at least three seconds of chunks are on disk.
    let mcap = dir.join("run.mcap");
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 600_000 {
        assert!(Instant::now() < deadline, "the recording does not grow");
        std::thread::sleep(Duration::from_millis(50));
    }
    plant.kill().unwrap();
    plant.wait().unwrap();
    let (code, r) = replay(&[mcap.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["truncated"], true, "no footer after a kill: {r}");
    assert_eq!(r["bit_for_bit"], true, "{r}");
    // Three seconds of chunks were read: their samples. Statuses are best-effort (the hard
    // thread hands them to the status thread through a ring it never waits on, and a fast
    // lockstep run on a loaded machine fills it): fewer are compared under load, never none.
    assert!(r["samples"].as_u64().unwrap() > 1000, "{r}");
    assert!(r["differences"]["compared"].as_u64().unwrap() > 100, "{r}");
    // Its plant gone, the controller is stopped too.
    let _ = controller.kill();
    let _ = controller.wait();
    let _ = std::fs::remove_dir_all(&dir);
}
