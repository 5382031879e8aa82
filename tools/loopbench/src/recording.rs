//! `loopbench recording`: what the MCAP recording costs and what it is worth, in one
//! invocation, side by side (never asserted: the figures are for reading).
//!
//! 1. **Cost on the hard threads.** Realtime runs of the three processes (`torqueloop run
//!    --json --out DIR`), alternating recording off (`--set record.mcap=false`) and on (the
//!    default, `DIR/run.mcap`): round trip and controller compute p50/p99 from the report's
//!    `latency_ns` (the plant's cycle records: `controller_send_ns − controller_receive_ns` is
//!    the `compute` stage, on and off alike), and for the "on" runs the controller's own
//!    `compute_ns` from the recording's `/controller/<id>/status` as a cross-check; deadline
//!    misses; the difference on − off of the p50s beside the spread of the "off" runs (the
//!    noise floor). Then lockstep pairs (off / on), whose throughput shows the recorder thread's
//!    cost: lockstep waits for room in the recorder's ring.
//! 2. **Bytes per cycle.** `run.mcap` size / cycles for a realtime and a lockstep run, and per
//!    channel: messages, protobuf payload bytes (uncompressed) and that channel's payloads
//!    zstd-compressed alone (an estimate: in the file, chunks mix the channels of a group).
//!    Then the recorder's work offline: the long recording's per-cycle messages encoded alone
//!    (prost) and written again through `McapWriter` with each chunk compression (lz4, zstd at
//!    levels -3, 1 and 3, none): µs and bytes per cycle, and each rewrite read back (the replay
//!    pass, every chunk) and replayed; and, for comparison, the same messages written through
//!    the `mcap` crate's own `Writer` (zstd, the same chunk size).
//! 3. **Replay speed.** `torqueloop_replay::replay_file` on the long lockstep recording (same
//!    law, bit for bit, and open loop), end to end; then each part timed alone: the metadata
//!    pass, the events pass, the replay pass (the chunks holding samples and statuses read,
//!    decompressed, CRC-checked and framed, payloads lent), protobuf decoding of the `/sensor`
//!    and status messages (into the loop's types, and whole messages), feeding the decoded
//!    messages to a `Replayer`, and the law alone (`ControllerCycle::step` on pre-decoded
//!    samples).

use anyhow::{bail, Context};
use prost::Message as _;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use torqueloop_config::Config;
use torqueloop_cycle::ControllerCycle;
use torqueloop_proto::SensorSample;
use torqueloop_record::{
    decode, status_topic, CommandMsg, Compression, CycleMsg, EventMsg, McapWriter, RecordOptions,
    Recordable, RecordingReader, SensorMsg, StatusMsg, StatusStep, CONFIG_METADATA,
    CONFIG_TOML_KEY, CYCLE_TOPIC, EVENTS_TOPIC, FILE_DESCRIPTOR_SET, MESSAGE_ENCODING,
    SCHEMA_ENCODING, SENSOR_TOPIC,
};
use torqueloop_replay::{replay_file, ReplayOptions, Replayer};

/// `loopbench recording`'s options.
#[derive(Debug, clap::Args)]
pub struct RecordingArgs {
    /// Realtime seconds per run (400 Hz).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Realtime off/on pairs (run in the order off, on, off, on, …).
    #[arg(long, default_value_t = 3)]
    pub pairs: usize,
    /// The controller's wait strategy in the realtime runs (the config's default: hybrid).
    #[arg(long, default_value = "hybrid")]
    pub wait: String,
    /// Simulated seconds of each lockstep run; the last "on" run's recording is the one
    /// replayed (250 s = 100,000 cycles).
    #[arg(long, default_value_t = 250.0)]
    pub lockstep_duration: f64,
    /// Lockstep off/on pairs.
    #[arg(long, default_value_t = 2)]
    pub lockstep_pairs: usize,
    /// Repetitions of each replay measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub replays: usize,
    /// `record.compression` of the "on" runs (default: the config's, zstd).
    #[arg(long, value_name = "zstd|lz4|none")]
    pub compression: Option<String>,
    /// Skip the runs: only the offline parts (replay speed, the recorder's work) on this
    /// recording.
    #[arg(long, value_name = "RUN.mcap")]
    pub offline: Option<PathBuf>,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Keep the runs' directories under DIR (default: a temporary directory, removed).
    #[arg(long, value_name = "DIR")]
    pub keep: Option<PathBuf>,
}

/// What one `torqueloop run` gave.
struct Run {
    mode: &'static str,
    recording: bool,
    cycles: u64,
    misses: u64,
    records_dropped: u64,
    cycles_per_s: f64,
    /// p50, p99 (ns) of the report's stages.
    round_trip: (u64, u64),
    compute: (u64, u64),
    sample_to_controller: (u64, u64),
    /// run.mcap bytes (all parts), and what was in it.
    mcap_bytes: u64,
    scan: Option<Scan>,
}

/// One channel of a recording.
#[derive(Default, Clone)]
struct Channel {
    messages: u64,
    payload_bytes: u64,
    /// The channel's payloads zstd-compressed alone, in 256 KiB pieces (as the chunks are).
    compressed_alone: u64,
}

/// A pass over a recording: per channel figures, the status compute times.
struct Scan {
    channels: BTreeMap<String, Channel>,
    samples: u64,
    status_compute: (u64, u64),
}

fn pct(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn median_f(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

fn mcap_bytes(dir: &Path) -> u64 {
    torqueloop_record::parts(&dir.join("run.mcap"))
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum()
}

fn scan(path: &Path, source: u32) -> anyhow::Result<Scan> {
    const PIECE: usize = 256 * 1024;
    let status = status_topic(source);
    let mut channels: BTreeMap<String, (Channel, Vec<u8>)> = BTreeMap::new();
    let mut compute = Vec::new();
    let mut samples = 0;
    for m in RecordingReader::open(path)? {
        let topic = m.topic();
        if topic == SENSOR_TOPIC {
            samples += 1;
        } else if topic == status {
            let s: StatusMsg = m.decode()?;
            compute.push(s.compute_ns);
        }
        let (c, buf) = channels.entry(topic.to_owned()).or_default();
        c.messages += 1;
        c.payload_bytes += m.payload.len() as u64;
        buf.extend_from_slice(&m.payload);
        if buf.len() >= PIECE {
            c.compressed_alone += zstd::bulk::compress(buf, 0)?.len() as u64;
            buf.clear();
        }
    }
    let mut out = BTreeMap::new();
    for (topic, (mut c, buf)) in channels {
        if !buf.is_empty() {
            c.compressed_alone += zstd::bulk::compress(&buf, 0)?.len() as u64;
        }
        out.insert(topic, c);
    }
    compute.sort_unstable();
    Ok(Scan {
        channels: out,
        samples,
        status_compute: (pct(&compute, 0.5), pct(&compute, 0.99)),
    })
}

fn run_once(
    dir: &Path,
    lockstep: bool,
    recording: bool,
    duration: f64,
    wait: Option<&str>,
    instance: &str,
    compression: Option<&str>,
) -> anyhow::Result<Run> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir)?;
    let mut args: Vec<String> = vec![
        "run".into(),
        "--json".into(),
        "--quiet".into(),
        "--duration".into(),
        duration.to_string(),
        "--out".into(),
        dir.display().to_string(),
        "--set".into(),
        format!("ipc.instance={instance}"),
    ];
    if lockstep {
        args.extend(["--mode".into(), "lockstep".into()]);
    } else {
        args.extend([
            "--set".into(),
            "rt.plant_core=0".into(),
            "--set".into(),
            "rt.controller_core=1".into(),
        ]);
    }
    if let Some(w) = wait {
        args.extend(["--set".into(), format!("ipc.wait={w}")]);
    }
    if !recording {
        args.extend(["--set".into(), "record.mcap=false".into()]);
    } else if let Some(c) = compression {
        args.extend(["--set".into(), format!("record.compression={c}")]);
    }
    let j = crate::run_json(&args)?;
    let stage = |s: &str| {
        let v = &j["latency_ns"][s];
        (
            v["p50"].as_u64().unwrap_or(0),
            v["p99"].as_u64().unwrap_or(0),
        )
    };
    let file = dir.join("run.mcap");
    if recording != file.exists() {
        bail!(
            "run in {}: recording {} but run.mcap {}",
            dir.display(),
            if recording { "on" } else { "off" },
            if file.exists() {
                "exists"
            } else {
                "is missing"
            }
        );
    }
    let scan = recording.then(|| scan(&file, 1)).transpose()?;
    Ok(Run {
        mode: if lockstep { "lockstep" } else { "realtime" },
        recording,
        cycles: j["cycles"].as_u64().context("cycles")?,
        misses: j["deadline_misses"].as_u64().unwrap_or(0),
        records_dropped: j["records_dropped"].as_u64().unwrap_or(0),
        cycles_per_s: j["cycles_per_s"].as_f64().unwrap_or(0.0),
        round_trip: stage("round_trip"),
        compute: stage("compute"),
        sample_to_controller: stage("sample_to_controller"),
        mcap_bytes: mcap_bytes(dir),
        scan,
    })
}

impl Run {
    fn json(&self) -> Value {
        json!({
            "mode": self.mode,
            "recording": self.recording,
            "cycles": self.cycles,
            "deadline_misses": self.misses,
            "records_dropped": self.records_dropped,
            "cycles_per_s": self.cycles_per_s,
            "round_trip_ns": {"p50": self.round_trip.0, "p99": self.round_trip.1},
            "compute_ns": {"p50": self.compute.0, "p99": self.compute.1},
            "sample_to_controller_ns": {"p50": self.sample_to_controller.0, "p99": self.sample_to_controller.1},
            "status_compute_ns": self.scan.as_ref().map(|s| json!({"p50": s.status_compute.0, "p99": s.status_compute.1})),
            "mcap_bytes": self.mcap_bytes,
            "bytes_per_cycle": self.bytes_per_cycle(),
        })
    }

    fn bytes_per_cycle(&self) -> Option<f64> {
        (self.recording && self.cycles > 0).then(|| self.mcap_bytes as f64 / self.cycles as f64)
    }
}

/// Median of a stage's p50 over runs, the spread (max − min) of those p50s.
fn p50_stats(runs: &[&Run], f: impl Fn(&Run) -> u64) -> (f64, f64) {
    let v: Vec<f64> = runs.iter().map(|r| f(r) as f64).collect();
    let spread = v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - v.iter().copied().fold(f64::INFINITY, f64::min);
    (median_f(&v), if v.is_empty() { f64::NAN } else { spread })
}

/// A message of the replayed kinds, decoded, in file order.
#[derive(Clone)]
enum Msg {
    Sensor(SensorSample),
    Status(StatusStep),
}

/// Times `f` `n` times; the median seconds and the last result.
fn timed<T>(n: usize, mut f: impl FnMut() -> anyhow::Result<T>) -> anyhow::Result<(f64, T)> {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..n.max(1) {
        let t0 = Instant::now();
        let r = f()?;
        times.push(t0.elapsed().as_secs_f64());
        last = Some(r);
    }
    Ok((median_f(&times), last.expect("at least once")))
}

/// The replay figures of `path`.
fn replay_bench(path: &Path, n: usize) -> anyhow::Result<Value> {
    let file_bytes = mcap_bytes(path.parent().context("run dir")?);
    // End to end: the library call as `torqueloop replay` makes it (after one run that is not
    // timed: the file in the page cache, the process warm, as for every later part).
    replay_file(path, &ReplayOptions::default())?;
    let (e2e_s, same) = timed(n, || Ok(replay_file(path, &ReplayOptions::default())?))?;
    let meta = torqueloop_record::metadata(path)?;
    let toml = meta
        .get(CONFIG_METADATA)
        .and_then(|m| m.get(CONFIG_TOML_KEY))
        .map(String::as_str);
    let cfg: Config = torqueloop_replay::recorded_config(path, toml)?;
    let open_options = ReplayOptions {
        variant: Some(cfg.controller.variant),
        ..Default::default()
    };
    let (e2e_open_s, open) = timed(n, || Ok(replay_file(path, &open_options)?))?;

    // The parts.
    let (meta_s, _) = timed(n, || Ok(torqueloop_record::metadata(path)?))?;
    let (read_s, _) = timed(n, || Ok(std::fs::read(path)?.len()))?;
    let summary = chunk_summary(&std::fs::read(path)?)?;
    let source = cfg.ipc.active_source;
    let status = status_topic(source);
    let replayed = |t: &str| t == SENSOR_TOPIC || t == status;
    // The events pass of a same-law replay: only the chunks holding an event are decompressed.
    let (events_s, events) = timed(n, || {
        let mut events: Vec<EventMsg> = Vec::new();
        RecordingReader::open(path)?.visit(
            |t| t == EVENTS_TOPIC,
            |m| {
                events.push(decode(m.payload)?);
                Ok::<(), anyhow::Error>(())
            },
        )?;
        Ok(events)
    })?;
    // The replay pass without decoding: the chunks holding samples and statuses read,
    // decompressed and CRC-checked, their messages framed; the payloads only lent.
    let (pass_s, (messages, payload_bytes)) = timed(n, || {
        let (mut k, mut b) = (0u64, 0u64);
        RecordingReader::open(path)?.visit(
            |t| replayed(t),
            |m| {
                k += 1;
                b += m.payload.len() as u64;
                Ok::<(), anyhow::Error>(())
            },
        )?;
        Ok((k, b))
    })?;
    // Every chunk, every topic (what one pass cost before the replay chunks were kept apart).
    let (pass_all_s, total_messages) = timed(n, || {
        let mut k = 0u64;
        RecordingReader::open(path)?.visit(
            |_| true,
            |_| {
                k += 1;
                Ok::<(), anyhow::Error>(())
            },
        )?;
        Ok(k)
    })?;
    let mut payloads: Vec<(bool, Vec<u8>)> = Vec::new();
    RecordingReader::open(path)?.visit(
        |t| replayed(t),
        |m| {
            payloads.push((m.topic == SENSOR_TOPIC, m.payload.to_vec()));
            Ok::<(), anyhow::Error>(())
        },
    )?;
    let sensor_payload_bytes: usize = payloads.iter().filter(|p| p.0).map(|p| p.1.len()).sum();
    let status_payload_bytes: usize = payloads.iter().filter(|p| !p.0).map(|p| p.1.len()).sum();
    // As replay decodes them: into one reused message of each kind.
    let (sensor_decode_s, sensors) = timed(n, || {
        let mut scratch = SensorMsg::default();
        let v: Vec<SensorSample> = payloads
            .iter()
            .filter(|p| p.0)
            .map(|p| scratch.read_sample(&p.1))
            .collect::<Result<_, _>>()?;
        Ok(v)
    })?;
    let (status_decode_s, statuses) = timed(n, || {
        let mut scratch = StatusMsg::default();
        let v: Vec<StatusStep> = payloads
            .iter()
            .filter(|p| !p.0)
            .map(|p| StatusStep::read(&mut scratch, &p.1))
            .collect::<Result<_, _>>()?;
        Ok(v)
    })?;
    // Whole fresh messages, every field (what a reader that keeps each one pays).
    let (sensor_serde_s, _) = timed(n, || {
        let v: Vec<SensorMsg> = payloads
            .iter()
            .filter(|p| p.0)
            .map(|p| SensorMsg::decode(p.1.as_slice()))
            .collect::<Result<_, _>>()?;
        Ok(v.len())
    })?;
    let (status_serde_s, _) = timed(n, || {
        let v: Vec<StatusMsg> = payloads
            .iter()
            .filter(|p| !p.0)
            .map(|p| StatusMsg::decode(p.1.as_slice()))
            .collect::<Result<_, _>>()?;
        Ok(v.len())
    })?;
    let mut msgs = Vec::with_capacity(payloads.len());
    let (mut si, mut ti) = (sensors.iter(), statuses.iter());
    for (is_sensor, _) in &payloads {
        msgs.push(if *is_sensor {
            Msg::Sensor(*si.next().context("sensor")?)
        } else {
            Msg::Status(*ti.next().context("status")?)
        });
    }
    // The Replayer on decoded messages (cloned before the clock starts).
    let feed = |options: &ReplayOptions| -> anyhow::Result<(f64, u64, bool)> {
        let mut times = Vec::new();
        let mut last = (0, false);
        for _ in 0..n.max(1) {
            let copy = msgs.clone();
            let mut r = Replayer::new(cfg.clone(), &events, options)?;
            let t0 = Instant::now();
            for m in copy {
                match m {
                    Msg::Sensor(s) => r.take_sample(s)?,
                    Msg::Status(s) => r.status_step(s)?,
                }
            }
            let report = r.finish(false)?;
            times.push(t0.elapsed().as_secs_f64());
            last = (report.steps, report.bit_for_bit);
        }
        Ok((median_f(&times), last.0, last.1))
    };
    let (feed_same_s, feed_same_steps, feed_same_bits) = feed(&ReplayOptions::default())?;
    let (feed_open_s, feed_open_steps, _) = feed(&open_options)?;
    // The law alone: ControllerCycle::step (+ after_send) on pre-decoded samples.
    let samples = sensors;
    let mut law_cfg = cfg.clone();
    law_cfg.swap.clear();
    let mut us = vec![[0.0f64; torqueloop_proto::MAX_JOINTS]; samples.len()];
    let mut law_times = Vec::new();
    let rig = torqueloop_cycle::Rig::of(&law_cfg)?;
    for _ in 0..n.max(1) {
        let mut cycle = ControllerCycle::new(&law_cfg, &rig, source, false)?;
        let t0 = Instant::now();
        for (s, u) in samples.iter().zip(us.iter_mut()) {
            let (cmd, _) = cycle.step(std::hint::black_box(s), 0, || 0);
            cycle.after_send(|| None);
            *u = cmd.u;
        }
        law_times.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(&us);
    }
    let law_s = median_f(&law_times);
    let recorded: BTreeMap<u64, [f64; torqueloop_proto::MAX_JOINTS]> =
        statuses.iter().map(|s| (s.seq, s.u)).collect();
    let law_identical = samples
        .iter()
        .zip(&us)
        .filter(|(s, u)| {
            recorded.get(&s.seq).is_some_and(|r| {
                r.iter()
                    .zip(u.iter())
                    .all(|(r, u)| r.to_bits() == u.to_bits())
            })
        })
        .count();

    let steps = same.steps as f64;
    let rate = |s: f64, k: f64| if s > 0.0 { k / s } else { 0.0 };
    let mib = |b: f64, s: f64| if s > 0.0 { b / s / 1048576.0 } else { 0.0 };
    let per_step_us = |s: f64| if steps > 0.0 { s / steps * 1e6 } else { 0.0 };
    let parts = json!({
        "metadata_pass_s": meta_s,
        "file_read_s": read_s,
        "events_pass_s": events_s,
        "replay_pass_s": pass_s,
        "all_chunks_pass_s": pass_all_s,
        "decode_sensor_s": sensor_decode_s,
        "decode_status_s": status_decode_s,
        "whole_decode_sensor_s": sensor_serde_s,
        "whole_decode_status_s": status_serde_s,
        "replayer_same_law_s": feed_same_s,
        "replayer_open_loop_s": feed_open_s,
        "law_alone_s": law_s,
        // replay_file = metadata + events pass (same law) + one replay pass + decode + Replayer
        "sum_of_parts_same_law_s": meta_s + events_s + pass_s + sensor_decode_s + status_decode_s + feed_same_s,
    });
    Ok(json!({
        "recording": path.display().to_string(),
        "file_bytes": file_bytes,
        "chunks": summary.chunks,
        "compression": summary.compression,
        "compressed_chunk_bytes": summary.compressed,
        "uncompressed_chunk_bytes": summary.uncompressed,
        "messages": total_messages,
        "replayed_messages": messages,
        "replayed_payload_bytes": payload_bytes,
        "sensor_payload_bytes": sensor_payload_bytes,
        "status_payload_bytes": status_payload_bytes,
        "events": events.len(),
        "steps": same.steps,
        "bit_for_bit": same.bit_for_bit,
        "end_to_end_same_law": {"s": e2e_s, "steps_per_s": rate(e2e_s, steps), "reported_steps_per_s": same.steps_per_s},
        "end_to_end_open_loop": {"s": e2e_open_s, "steps_per_s": rate(e2e_open_s, open.steps as f64), "steps": open.steps},
        "replayer_decoded_same_law": {"steps_per_s": rate(feed_same_s, feed_same_steps as f64), "steps": feed_same_steps, "bit_for_bit": feed_same_bits},
        "replayer_decoded_open_loop": {"steps_per_s": rate(feed_open_s, feed_open_steps as f64), "steps": feed_open_steps},
        "law_alone": {"steps_per_s": rate(law_s, samples.len() as f64), "steps": samples.len(), "identical_to_recorded": law_identical},
        "parts": parts,
        "per_step_us": {
            "metadata_pass": per_step_us(meta_s),
            "events_pass": per_step_us(events_s),
            "replay_pass": per_step_us(pass_s),
            "decode": per_step_us(sensor_decode_s + status_decode_s),
            "replayer": per_step_us(feed_same_s),
            "law_alone": per_step_us(law_s),
            "end_to_end": per_step_us(e2e_s),
        },
        "throughput_mib_s": {
            "decode_input": mib((sensor_payload_bytes + status_payload_bytes) as f64, sensor_decode_s + status_decode_s),
        },
    }))
}

/// A message the recorder writes every cycle, decoded, with its log time.
enum Written {
    Sensor(SensorMsg),
    Command(CommandMsg),
    Status(StatusMsg),
    Cycle(CycleMsg),
}

impl Written {
    fn encode_raw(&self, buf: &mut Vec<u8>) {
        match self {
            Written::Sensor(x) => x.encode_raw(buf),
            Written::Command(x) => x.encode_raw(buf),
            Written::Status(x) => x.encode_raw(buf),
            Written::Cycle(x) => x.encode_raw(buf),
        }
    }

    /// Its channel, its seq and its schema name.
    fn channel(&self) -> (torqueloop_record::Route, u64, &'static str) {
        match self {
            Written::Sensor(x) => (x.route(), x.seq, SensorMsg::SCHEMA_NAME),
            Written::Command(x) => (x.route(), x.seq, CommandMsg::SCHEMA_NAME),
            Written::Status(x) => (x.route(), x.seq, StatusMsg::SCHEMA_NAME),
            Written::Cycle(x) => (x.route(), x.seq, CycleMsg::SCHEMA_NAME),
        }
    }
}

/// The chunk options compared offline: (label, compression, level).
const CODECS: [(&str, Compression, Option<i32>); 5] = [
    ("lz4", Compression::Lz4, None),
    ("zstd -3", Compression::Zstd, Some(-3)),
    ("zstd 1", Compression::Zstd, Some(1)),
    ("zstd 3", Compression::Zstd, Some(3)),
    ("none", Compression::None, None),
];

/// The recorder thread's per-cycle work, offline: the per-cycle messages of `path` (sensor,
/// commands, statuses, cycle), put in the order the recorder writes a cycle (whatever order the
/// file has: a format-2 file kept them in two chunk groups), encoded alone (prost),
/// and written again through a [`McapWriter`] with each chunk compression (the plant's chunk
/// size, 256 KiB; with the recording's config metadata, so each rewrite replays), into
/// `scratch`; then each rewrite replayed (same law, open loop) and read (replay pass, every
/// chunk).
fn writer_bench(path: &Path, scratch: &Path, n: usize) -> anyhow::Result<Value> {
    let mut msgs: Vec<(u64, Written)> = Vec::new();
    let mut cycles = 0u64;
    for m in RecordingReader::open(path)? {
        let t = m.log_time_ns;
        let topic = m.topic();
        let w = if topic == SENSOR_TOPIC {
            cycles += 1;
            Written::Sensor(m.decode()?)
        } else if topic == CYCLE_TOPIC {
            Written::Cycle(m.decode()?)
        } else if topic.starts_with("/source/") {
            Written::Command(m.decode()?)
        } else if topic.starts_with("/controller/") {
            Written::Status(m.decode()?)
        } else {
            continue;
        };
        msgs.push((t, w));
    }
    // Cycle by cycle, as the recorder writes one: its sample, its commands, its record, then
    // the statuses that answered it.
    msgs.sort_by_key(|(t, w)| {
        let rank = match w {
            Written::Sensor(_) => 0,
            Written::Command(_) => 1,
            Written::Cycle(_) => 2,
            Written::Status(_) => 3,
        };
        (*t, rank)
    });
    let meta = torqueloop_record::metadata(path)?;
    let (encode_s, encoded_bytes) = timed(n, || {
        let mut total = 0usize;
        let mut buf = Vec::with_capacity(4096);
        for (_, w) in &msgs {
            buf.clear();
            w.encode_raw(&mut buf);
            total += buf.len();
        }
        Ok(total)
    })?;
    let per = |s: f64| s / cycles.max(1) as f64 * 1e6;
    let mut codecs = Vec::new();
    for (label, compression, level) in CODECS {
        let out = scratch.join(format!("rewrite-{}.mcap", label.replace(' ', "")));
        let (write_s, bytes) = timed(n, || {
            let options = RecordOptions {
                compression,
                level,
                ..RecordOptions::default()
            };
            let mut w = McapWriter::create(&out, options)?;
            for (name, map) in &meta {
                w.metadata(name, map.clone())?;
            }
            for (t, m) in &msgs {
                match m {
                    Written::Sensor(x) => w.record(*t, x)?,
                    Written::Command(x) => w.record(*t, x)?,
                    Written::Status(x) => w.record(*t, x)?,
                    Written::Cycle(x) => w.record(*t, x)?,
                }
            }
            w.finish()?;
            Ok(std::fs::metadata(&out)?.len())
        })?;
        let source = 1;
        let status = status_topic(source);
        let (pass_s, _) = timed(n, || {
            let mut k = 0u64;
            RecordingReader::open(&out)?.visit(
                |t| t == SENSOR_TOPIC || t == status,
                |_| {
                    k += 1;
                    Ok::<(), anyhow::Error>(())
                },
            )?;
            Ok(k)
        })?;
        let (all_s, _) = timed(n, || {
            let mut k = 0u64;
            RecordingReader::open(&out)?.visit(
                |_| true,
                |_| {
                    k += 1;
                    Ok::<(), anyhow::Error>(())
                },
            )?;
            Ok(k)
        })?;
        let (e2e_s, r) = timed(n, || Ok(replay_file(&out, &ReplayOptions::default())?))?;
        let _ = std::fs::remove_file(&out);
        codecs.push(json!({
            "codec": label,
            "write_us_per_cycle": per(write_s),
            "bytes_per_cycle": bytes as f64 / cycles.max(1) as f64,
            "replay_pass_us_per_cycle": per(pass_s),
            "all_chunks_pass_us_per_cycle": per(all_s),
            "replay_same_law_steps_per_s": if e2e_s > 0.0 { r.steps as f64 / e2e_s } else { 0.0 },
            "replay_bit_for_bit": r.bit_for_bit,
        }));
    }
    // The same messages through the mcap crate's writer (zstd, the same chunk size), for the
    // comparison in docs/recordings.md: one open chunk, as ours, but no rotation and no recovery
    // from a refused write.
    let out = scratch.join("rewrite-mcap-crate.mcap");
    let (crate_s, crate_bytes) = timed(n, || {
        let file = std::io::BufWriter::new(std::fs::File::create(&out)?);
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(torqueloop_record::ZSTD_LEVEL as u32)
            // One thread, as the recorder has.
            .compression_threads(0)
            .chunk_size(Some(RecordOptions::default().chunk_size))
            .create(file)?;
        let mut ids: std::collections::HashMap<torqueloop_record::Route, u16> = Default::default();
        let mut buf = Vec::with_capacity(4096);
        for (t, m) in &msgs {
            let (route, seq, name) = m.channel();
            let id = match ids.get(&route) {
                Some(&id) => id,
                None => {
                    let schema = w.add_schema(name, SCHEMA_ENCODING, FILE_DESCRIPTOR_SET)?;
                    let id =
                        w.add_channel(schema, &route.topic(), MESSAGE_ENCODING, &BTreeMap::new())?;
                    ids.insert(route, id);
                    id
                }
            };
            buf.clear();
            m.encode_raw(&mut buf);
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: *t,
                publish_time: *t,
            };
            w.write_to_known_channel(&header, &buf)?;
        }
        w.finish()?;
        drop(w);
        Ok(std::fs::metadata(&out)?.len())
    })?;
    let _ = std::fs::remove_file(&out);
    Ok(json!({
        "cycles": cycles,
        "messages": msgs.len(),
        "encode_us_per_cycle": per(encode_s),
        "encoded_bytes_per_cycle": encoded_bytes as f64 / cycles.max(1) as f64,
        "codecs": codecs,
        "mcap_crate_writer": {
            "codec": format!("zstd {}", torqueloop_record::ZSTD_LEVEL),
            "write_us_per_cycle": per(crate_s),
            "bytes_per_cycle": crate_bytes as f64 / cycles.max(1) as f64,
        },
    }))
}

/// Chunks of an MCAP file in memory, from its records (framing only): how many, their
/// compression, their compressed and uncompressed bytes.
struct ChunkSummary {
    chunks: usize,
    compression: String,
    compressed: u64,
    uncompressed: u64,
}

fn chunk_summary(bytes: &[u8]) -> anyhow::Result<ChunkSummary> {
    use mcap::records::{op, Record};
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader =
        LinearReader::new_with_options(LinearReaderOptions::default().with_emit_chunks(true));
    let mut pos = 0;
    let mut out = ChunkSummary {
        chunks: 0,
        compression: String::new(),
        compressed: 0,
        uncompressed: 0,
    };
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(bytes.len() - pos);
                reader.insert(n).copy_from_slice(&bytes[pos..pos + n]);
                reader.notify_read(n);
                pos += n;
            }
            LinearReadEvent::Record { opcode, data } if opcode == op::CHUNK => {
                if let Record::Chunk { header, .. } = mcap::parse_record(opcode, data)? {
                    out.chunks += 1;
                    out.compressed += header.compressed_size;
                    out.uncompressed += header.uncompressed_size;
                    out.compression = header.compression;
                }
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(out)
}

fn channels_json(s: &Scan) -> Value {
    let per: BTreeMap<&String, Value> = s
        .channels
        .iter()
        .map(|(t, c)| {
            (
                t,
                json!({
                    "messages": c.messages,
                    "payload_bytes": c.payload_bytes,
                    "payload_bytes_per_message": c.payload_bytes as f64 / c.messages.max(1) as f64,
                    "payload_bytes_per_cycle": c.payload_bytes as f64 / s.samples.max(1) as f64,
                    "compressed_alone_bytes_per_cycle": c.compressed_alone as f64 / s.samples.max(1) as f64,
                }),
            )
        })
        .collect();
    json!(per)
}

/// `loopbench recording`.
pub fn recording(a: &RecordingArgs) -> anyhow::Result<()> {
    if a.pairs == 0 || a.lockstep_pairs == 0 {
        bail!("--pairs and --lockstep-pairs must be at least 1");
    }
    let pid = std::process::id();
    let root = a
        .keep
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("loopbench-rec-{pid}")));
    std::fs::create_dir_all(&root)?;
    let say = |s: String| {
        if !a.json {
            eprintln!("{s}");
        }
    };
    if let Some(path) = &a.offline {
        let replay = replay_bench(path, a.replays)?;
        let rewrite = writer_bench(path, &root, a.replays)?;
        let _ = std::fs::remove_dir_all(&root);
        let out = json!({"replay": replay, "lockstep": {"recorder_offline": rewrite}});
        if a.json {
            println!("{}", serde_json::to_string_pretty(&out)?);
        } else {
            print_offline(&out);
        }
        return Ok(());
    }
    let mut rt: Vec<Run> = Vec::new();
    for k in 0..2 * a.pairs {
        let on = k % 2 == 1;
        let tag = format!("rt{k}-{}", if on { "on" } else { "off" });
        say(format!(
            "  realtime run {}/{} (recording {}) …",
            k + 1,
            2 * a.pairs,
            if on { "on" } else { "off" }
        ));
        let r = run_once(
            &root.join(&tag),
            false,
            on,
            a.duration,
            Some(&a.wait),
            &format!("benchrec{pid}rt{k}"),
            a.compression.as_deref(),
        )?;
        rt.push(r);
    }
    let mut ls: Vec<Run> = Vec::new();
    for k in 0..2 * a.lockstep_pairs {
        let on = k % 2 == 1;
        let tag = format!("ls{k}-{}", if on { "on" } else { "off" });
        say(format!(
            "  lockstep run {}/{} (recording {}) …",
            k + 1,
            2 * a.lockstep_pairs,
            if on { "on" } else { "off" }
        ));
        let r = run_once(
            &root.join(&tag),
            true,
            on,
            a.lockstep_duration,
            None,
            &format!("benchrec{pid}ls{k}"),
            a.compression.as_deref(),
        )?;
        ls.push(r);
    }
    let last_on = 2 * a.lockstep_pairs - 1;
    let replay_path = root.join(format!("ls{last_on}-on")).join("run.mcap");
    say(format!("  replaying {} …", replay_path.display()));
    let replay = replay_bench(&replay_path, a.replays)?;
    say("  rewriting it (the recorder's work, offline) …".to_string());
    let rewrite = writer_bench(&replay_path, &root, a.replays)?;

    // Realtime summary.
    let off: Vec<&Run> = rt.iter().filter(|r| !r.recording).collect();
    let on: Vec<&Run> = rt.iter().filter(|r| r.recording).collect();
    let stats = |f: &dyn Fn(&Run) -> u64| {
        let (off_m, off_spread) = p50_stats(&off, f);
        let (on_m, on_spread) = p50_stats(&on, f);
        let pairs: Vec<f64> = off
            .iter()
            .zip(&on)
            .map(|(x, y)| f(y) as f64 - f(x) as f64)
            .collect();
        json!({
            "off_median": off_m, "on_median": on_m,
            "on_minus_off": on_m - off_m,
            "pairwise_on_minus_off": pairs,
            "off_spread": off_spread, "on_spread": on_spread,
        })
    };
    let summary = json!({
        "round_trip_p50_ns": stats(&|r| r.round_trip.0),
        "round_trip_p99_ns": stats(&|r| r.round_trip.1),
        "compute_p50_ns": stats(&|r| r.compute.0),
        "compute_p99_ns": stats(&|r| r.compute.1),
        "sample_to_controller_p50_ns": stats(&|r| r.sample_to_controller.0),
        "deadline_misses_off": off.iter().map(|r| r.misses).sum::<u64>(),
        "deadline_misses_on": on.iter().map(|r| r.misses).sum::<u64>(),
    });
    let ls_off: Vec<f64> = ls
        .iter()
        .filter(|r| !r.recording)
        .map(|r| r.cycles_per_s)
        .collect();
    let ls_on: Vec<f64> = ls
        .iter()
        .filter(|r| r.recording)
        .map(|r| r.cycles_per_s)
        .collect();
    let rt_scan = on.first().and_then(|r| r.scan.as_ref().map(|s| (*r, s)));
    let ls_rec = &ls[last_on];
    let out = json!({
        "machine": {"cpus": std::thread::available_parallelism().map_or(0, |n| n.get())},
        "realtime": {
            "duration_s": a.duration, "pairs": a.pairs, "wait": a.wait,
            "runs": rt.iter().map(Run::json).collect::<Vec<_>>(),
            "summary": summary,
        },
        "lockstep": {
            "duration_s": a.lockstep_duration, "pairs": a.lockstep_pairs,
            "runs": ls.iter().map(Run::json).collect::<Vec<_>>(),
            "cycles_per_s_off_median": median_f(&ls_off),
            "cycles_per_s_on_median": median_f(&ls_on),
            "on_over_off": median_f(&ls_on) / median_f(&ls_off),
            "recorder_offline": rewrite,
        },
        "size": {
            "realtime": rt_scan.map(|(r, s)| json!({"bytes": r.mcap_bytes, "cycles": r.cycles, "bytes_per_cycle": r.bytes_per_cycle(), "channels": channels_json(s)})),
            "lockstep": ls_rec.scan.as_ref().map(|s| json!({"bytes": ls_rec.mcap_bytes, "cycles": ls_rec.cycles, "bytes_per_cycle": ls_rec.bytes_per_cycle(), "channels": channels_json(s)})),
        },
        "replay": replay,
    });
    if a.keep.is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_tables(&out, &rt, &ls);
    }
    Ok(())
}

fn us(ns: f64) -> String {
    format!("{:.2}", ns / 1e3)
}

fn print_tables(out: &Value, rt: &[Run], ls: &[Run]) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let r = &out["realtime"];
    println!(
        "recording cost on the hard threads: realtime 400 Hz, {} s per run, wait = {}, plant core 0, controller core 1, --out DIR in every run (off: record.mcap=false)",
        r["duration_s"], r["wait"].as_str().unwrap_or("")
    );
    println!("  run  recording   cycles  misses  dropped   round trip p50 / p99 µs   compute p50 / p99 µs   status compute_ns p50 / p99 µs   sample→ctrl p50 µs");
    for (k, x) in rt.iter().enumerate() {
        let sc = x.scan.as_ref().map_or("–".to_string(), |s| {
            format!(
                "{} / {}",
                us(s.status_compute.0 as f64),
                us(s.status_compute.1 as f64)
            )
        });
        println!(
            "  {:>3}  {:<9} {:>8} {:>7} {:>8}   {:>10} / {:<10}   {:>8} / {:<9}   {:>14}                 {:>8}",
            k + 1,
            if x.recording { "on" } else { "off" },
            x.cycles,
            x.misses,
            x.records_dropped,
            us(x.round_trip.0 as f64),
            us(x.round_trip.1 as f64),
            us(x.compute.0 as f64),
            us(x.compute.1 as f64),
            sc,
            us(x.sample_to_controller.0 as f64),
        );
    }
    let s = &r["summary"];
    println!("  median of runs (µs)      off      on    on − off   off spread (noise floor)   pairwise on − off");
    for (label, key) in [
        ("round trip p50", "round_trip_p50_ns"),
        ("round trip p99", "round_trip_p99_ns"),
        ("compute p50", "compute_p50_ns"),
        ("compute p99", "compute_p99_ns"),
        ("sample→ctrl p50", "sample_to_controller_p50_ns"),
    ] {
        let v = &s[key];
        let pairs: Vec<String> = v["pairwise_on_minus_off"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|p| format!("{:+.2}", f(p) / 1e3))
            .collect();
        println!(
            "  {label:<18} {:>9} {:>7} {:>+10.2}   {:>10}                   {}",
            us(f(&v["off_median"])),
            us(f(&v["on_median"])),
            f(&v["on_minus_off"]) / 1e3,
            us(f(&v["off_spread"])),
            pairs.join(", ")
        );
    }
    println!(
        "  deadline misses, all runs: off {}, on {}",
        s["deadline_misses_off"], s["deadline_misses_on"]
    );
    println!("  (the issue's target: on − off ≤ +0.2 µs at p50; a difference inside the off runs' spread is noise)");
    println!();
    let l = &out["lockstep"];
    println!(
        "lockstep throughput (recorder's ring: the loop waits for room), {} s simulated per run, --out DIR in every run",
        l["duration_s"]
    );
    for x in ls {
        println!(
            "  recording {:<3}  {:>9.0} cycles/s  ({} cycles, {} dropped)",
            if x.recording { "on" } else { "off" },
            x.cycles_per_s,
            x.cycles,
            x.records_dropped
        );
    }
    println!(
        "  median: off {:.0}, on {:.0} cycles/s (on/off {:.3})",
        f(&l["cycles_per_s_off_median"]),
        f(&l["cycles_per_s_on_median"]),
        f(&l["on_over_off"])
    );
    print_recorder(&l["recorder_offline"]);
    println!();
    for mode in ["realtime", "lockstep"] {
        let z = &out["size"][mode];
        if z.is_null() {
            continue;
        }
        print_size(out, mode, z);
    }
    println!();
    print_replay(&out["replay"]);
}

fn print_offline(out: &Value) {
    print_recorder(&out["lockstep"]["recorder_offline"]);
    println!();
    print_replay(&out["replay"]);
}

fn print_recorder(w: &Value) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "  the recorder's per-cycle work, offline (this recording's {} cycles written again through McapWriter, one thread; protobuf encode alone: {:.2} µs, {:.1} bytes a cycle):",
        w["cycles"],
        f(&w["encode_us_per_cycle"]),
        f(&w["encoded_bytes_per_cycle"]),
    );
    println!("    chunks      write µs/cycle   bytes/cycle   replay pass µs/step   all chunks µs/step   replay_file same law steps/s");
    for c in w["codecs"].as_array().into_iter().flatten() {
        println!(
            "    {:<9} {:>16.2} {:>13.1} {:>21.3} {:>20.3} {:>18.0}{}",
            c["codec"].as_str().unwrap_or(""),
            f(&c["write_us_per_cycle"]),
            f(&c["bytes_per_cycle"]),
            f(&c["replay_pass_us_per_cycle"]),
            f(&c["all_chunks_pass_us_per_cycle"]),
            f(&c["replay_same_law_steps_per_s"]),
            if c["replay_bit_for_bit"] == true {
                ""
            } else {
                "  (not bit for bit!)"
            },
        );
    }
    let m = &w["mcap_crate_writer"];
    println!(
        "    the mcap crate's Writer ({}, one thread, same messages): {:.2} µs/cycle, {:.1} bytes/cycle",
        m["codec"].as_str().unwrap_or(""),
        f(&m["write_us_per_cycle"]),
        f(&m["bytes_per_cycle"]),
    );
}

fn print_size(out: &Value, mode: &str, z: &Value) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "bytes on disk, {mode} run: run.mcap {} bytes / {} cycles = {:.1} bytes per cycle ({} chunks)",
        z["bytes"],
        z["cycles"],
        f(&z["bytes_per_cycle"]),
        out["replay"]["compression"].as_str().unwrap_or("?")
    );
    println!("  channel                     messages  bytes/msg (raw)  bytes/cycle (raw)   alone zstd bytes/cycle");
    if let Some(ch) = z["channels"].as_object() {
        let mut total = (0.0, 0.0);
        for (t, c) in ch {
            total.0 += f(&c["payload_bytes_per_cycle"]);
            total.1 += f(&c["compressed_alone_bytes_per_cycle"]);
            println!(
                "  {t:<26} {:>9}   {:>14.1}   {:>16.1}   {:>22.1}",
                c["messages"],
                f(&c["payload_bytes_per_message"]),
                f(&c["payload_bytes_per_cycle"]),
                f(&c["compressed_alone_bytes_per_cycle"])
            );
        }
        println!(
            "  {:<26} {:>9}   {:>14}   {:>16.1}   {:>22.1}   (file: {:.1})",
            "all",
            "",
            "",
            total.0,
            total.1,
            f(&z["bytes_per_cycle"])
        );
    }
}

fn print_replay(p: &Value) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let parts = &p["parts"];
    println!(
        "replay speed: {} ({} bytes, {} {} chunks, {} messages, {} events), {} law steps",
        p["recording"].as_str().unwrap_or(""),
        p["file_bytes"],
        p["chunks"],
        p["compression"].as_str().unwrap_or("?"),
        p["messages"],
        p["events"],
        p["steps"]
    );
    let rate = |v: &Value| format!("{:>12.0} steps/s", f(&v["steps_per_s"]));
    println!(
        "  replay_file, same law (bit for bit: {})    {}",
        p["bit_for_bit"],
        rate(&p["end_to_end_same_law"])
    );
    println!(
        "  replay_file, open loop (same law, what-if) {}",
        rate(&p["end_to_end_open_loop"])
    );
    println!(
        "  Replayer on decoded messages, same law     {}   (bit for bit: {})",
        rate(&p["replayer_decoded_same_law"]),
        p["replayer_decoded_same_law"]["bit_for_bit"]
    );
    println!(
        "  Replayer on decoded messages, open loop    {}",
        rate(&p["replayer_decoded_open_loop"])
    );
    println!(
        "  law alone (ControllerCycle::step)          {}   ({} of {} identical to the recorded u)",
        rate(&p["law_alone"]),
        p["law_alone"]["identical_to_recorded"],
        p["law_alone"]["steps"]
    );
    println!("  where replay_file's time goes (median of runs):      ms   µs/step");
    let steps = f(&p["steps"]).max(1.0);
    for (label, key) in [
        ("metadata pass (records outside chunks)", "metadata_pass_s"),
        ("events pass (chunks with an event only)", "events_pass_s"),
        (
            "replay pass (chunks with samples or statuses:",
            "replay_pass_s",
        ),
        ("  read, decompress, CRC, frame; payloads lent)", ""),
        (
            "  (every chunk, every topic, for scale)",
            "all_chunks_pass_s",
        ),
        ("  (file read from page cache, whole)", "file_read_s"),
        ("protobuf decode /sensor into the sample", "decode_sensor_s"),
        ("protobuf decode status into its step", "decode_status_s"),
        ("  (whole /sensor messages)", "whole_decode_sensor_s"),
        ("  (whole status messages)", "whole_decode_status_s"),
        ("Replayer (matching + law + compare)", "replayer_same_law_s"),
        ("  of which the law alone", "law_alone_s"),
        (
            "sum (metadata + events + pass + decode + Replayer)",
            "sum_of_parts_same_law_s",
        ),
    ] {
        if key.is_empty() {
            println!("    {label}");
            continue;
        }
        let s = f(&parts[key]);
        println!("    {label:<50} {:>8.1} {:>8.3}", s * 1e3, s / steps * 1e6);
    }
    println!(
        "    {:<50} {:>8.1} {:>8.3}",
        "end to end (replay_file)",
        f(&p["end_to_end_same_law"]["s"]) * 1e3,
        f(&p["end_to_end_same_law"]["s"]) / steps * 1e6
    );
    println!("  (the issue's target: ≥ 1,000,000 steps/s for open-loop replay of a law)");
    println!(
        "  chunks: {} compressed / {} uncompressed bytes; protobuf decode input {:.0} MiB/s",
        p["compressed_chunk_bytes"],
        p["uncompressed_chunk_bytes"],
        f(&p["throughput_mib_s"]["decode_input"])
    );
}
