//! Reading a recording into a [`Replayer`], and writing the replay as an MCAP file of its own.

use crate::{recorded_config, ReplayError, ReplayOptions, ReplayReport, Replayer};
use std::path::Path;
use std::time::Instant;
use torqueloop_record::{
    build_identity, decode, metadata, status_topic, EventMsg, McapWriter, RecordOptions,
    RecordingReader, SensorMsg, StatusMsg, StatusStep, BUILD_METADATA, CONFIG_METADATA,
    CONFIG_TOML_KEY, EVENTS_TOPIC, SENSOR_TOPIC,
};
pub use torqueloop_record::{ReplayMsg, REPLAY_TOPIC};

/// Refuses an output path that is, or would rotate over, a file of the recording at `input`:
/// the same file (by device and inode, so a symlink or `..` path is caught too), a part of the
/// input's family (`run-0003.mcap` for `run.mcap`), or a family of which the input is a part
/// (writing `run.mcap` would remove `run-0001.mcap`, … first).
pub fn check_output(output: &Path, input: &Path) -> Result<(), ReplayError> {
    use std::os::unix::fs::MetadataExt;
    let refuse = |why| ReplayError::OutputIsInput {
        output: output.display().to_string(),
        input: input.display().to_string(),
        why,
    };
    let id = |p: &Path| std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
    let input_parts = torqueloop_record::parts(input);
    let input_ids: Vec<_> = input_parts.iter().filter_map(|p| id(p)).collect();
    if id(output).is_some_and(|o| input_ids.contains(&o)) {
        return Err(refuse("is (a part of)"));
    }
    // Compare families by their real directory and name.
    let real = |p: &Path| -> Option<std::path::PathBuf> {
        let dir = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(std::fs::canonicalize(dir).ok()?.join(p.file_name()?))
    };
    let (Some(out), Some(inp)) = (real(output), real(input)) else {
        return Ok(());
    };
    let in_family =
        |member: &Path, first: &Path| torqueloop_report::parts::part_index(first, member).is_some();
    if in_family(&out, &inp) {
        return Err(refuse("would be a part of"));
    }
    let out_family: Vec<_> = torqueloop_report::parts::all_parts(&out)
        .into_iter()
        .filter_map(|(_, p)| id(&p))
        .collect();
    if input_ids.iter().any(|i| out_family.contains(i)) || in_family(&inp, &out) {
        return Err(refuse("would rotate over"));
    }
    Ok(())
}

/// Writes a replay's commands, streamed as they are computed, with the same time base as the
/// recording (log time = the run's start + k · Ts), so both open side by side. The file is
/// written beside its name (`.<name>.partial`) and renamed into place when finished: a replay
/// that fails leaves no half file, and an earlier file of that name stays until then.
pub struct ReplayWriter {
    writer: McapWriter,
    period_ns: u64,
    base_ns: u64,
    partial: std::path::PathBuf,
    path: std::path::PathBuf,
    done: bool,
}

impl Drop for ReplayWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = self.writer.finish();
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

impl ReplayWriter {
    /// Creates `path` for a replay of a run of period `period_ns` whose recording's first log
    /// time was `base_ns`; `about` goes into its metadata.
    pub fn create(
        path: &Path,
        period_ns: u64,
        base_ns: u64,
        about: std::collections::BTreeMap<String, String>,
    ) -> Result<Self, ReplayError> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "replay.mcap".into());
        let partial = path.with_file_name(format!(".{name}.partial"));
        let mut writer = McapWriter::create(&partial, RecordOptions::default())?;
        writer.metadata(BUILD_METADATA, build_identity())?;
        writer.metadata("replay", about)?;
        Ok(Self {
            writer,
            period_ns,
            base_ns,
            partial,
            path: path.to_path_buf(),
            done: false,
        })
    }

    /// One step.
    pub fn step(
        &mut self,
        seq: u64,
        u: &[f64],
        recorded: Option<&[f64]>,
    ) -> Result<(), ReplayError> {
        let msg = ReplayMsg {
            seq,
            u: u.to_vec(),
            recorded_u: recorded.map_or_else(Vec::new, |r| r.to_vec()),
            du: recorded.map_or_else(Vec::new, |r| u.iter().zip(r).map(|(a, b)| a - b).collect()),
        };
        // The recorder's own log time for this seq (crates/processes/plant/src/recording.rs).
        let log_time = self
            .base_ns
            .saturating_add(seq.saturating_mul(self.period_ns));
        self.writer.record(log_time, &msg)?;
        Ok(())
    }

    /// Writes the summary and footer, and renames the file into place.
    pub fn finish(&mut self) -> Result<(), ReplayError> {
        self.writer.finish()?;
        if !self.writer.loss().is_empty() {
            // The disk refused part of it: not a replay to keep under its name.
            let _ = std::fs::remove_file(&self.partial);
            self.done = true;
            return Err(ReplayError::Record(torqueloop_record::RecordError::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(format!(
                    "the disk refused {}",
                    self.writer.loss().describe("messages")
                )),
            }));
        }
        std::fs::rename(&self.partial, &self.path).map_err(|source| {
            ReplayError::Record(torqueloop_record::RecordError::Io {
                path: self.path.display().to_string(),
                source,
            })
        })?;
        self.done = true;
        Ok(())
    }
}

fn malformed(path: &Path, topic: &str, e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Malformed {
        path: path.display().to_string(),
        topic: topic.to_owned(),
        message: e.to_string(),
    }
}

/// Replays the recording whose first file is `path`.
///
/// The configuration comes from the first file's metadata (read without decompressing
/// anything). A same-law replay needs the run's events before its samples (a swap's notice
/// may be written after the samples it changed the law on): it reads `/events` first, which
/// decompresses only the chunks that hold one. Then one pass feeds the samples and the replayed
/// source's statuses to a [`Replayer`], decompressing only the chunks that hold them (in a
/// format-3 file, every chunk) and decoding only the fields the law needs.
pub fn replay_file(path: &Path, options: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let started = Instant::now();
    let meta = metadata(path)?;
    let toml = meta
        .get(CONFIG_METADATA)
        .and_then(|m| m.get(CONFIG_TOML_KEY))
        .map(String::as_str);
    let mut cfg = recorded_config(path, toml)?;
    if let Some((urdf, tip)) = &options.robot {
        cfg = cfg
            .with_robot(urdf, tip.clone())
            .map_err(|e| ReplayError::Config(e.to_string()))?;
    }

    // What if (another law or other gains) needs no events: its law never swaps.
    let same_law = options.variant.is_none() && options.set.is_empty();
    let mut events: Vec<EventMsg> = Vec::new();
    if same_law {
        RecordingReader::open(path)?.visit(
            |topic| topic == EVENTS_TOPIC,
            |m| {
                events.push(decode(m.payload).map_err(|e| malformed(path, EVENTS_TOPIC, e))?);
                Ok::<(), ReplayError>(())
            },
        )?;
    }
    let mut replayer = Replayer::new(cfg, &events, options)?;
    if let Some(out) = &options.write {
        check_output(out, path)?;
        // The recording's time base: its first message's log time.
        let mut base_ns = None;
        RecordingReader::open(path)?
            .visit(
                |_| true,
                |m| {
                    base_ns = Some(m.log_time_ns);
                    Err(())
                },
            )
            .ok();
        let about = [
            ("recording".to_owned(), path.display().to_string()),
            ("mode".to_owned(), replayer.report.mode.to_owned()),
            ("variant".to_owned(), replayer.report.variant.clone()),
            ("source".to_owned(), replayer.source().to_string()),
        ]
        .into_iter()
        .collect();
        replayer.write_to(ReplayWriter::create(
            out,
            replayer.config().timing().period_ns,
            base_ns.unwrap_or(0),
            about,
        )?);
    }
    let status = status_topic(replayer.source());
    let mut reader = RecordingReader::open(path)?;
    // Decoded in place: no allocation per step.
    let (mut sensor, mut status_msg) = (SensorMsg::default(), StatusMsg::default());
    reader.visit(
        |topic| topic == SENSOR_TOPIC || topic == status,
        |m| {
            if m.topic == SENSOR_TOPIC {
                let s = sensor
                    .read_sample(m.payload)
                    .map_err(|e| malformed(path, m.topic, e))?;
                replayer.take_sample(s)
            } else {
                let s = StatusStep::read(&mut status_msg, m.payload)
                    .map_err(|e| malformed(path, m.topic, e))?;
                replayer.status_step(s)
            }
        },
    )?;
    let truncated = reader.truncated();
    let damaged = reader
        .damage()
        .filter(|d| !d.torn)
        .map(|d| format!("{}: {}", d.path.display(), d.reason));
    let files = reader.parts().len();
    let mut report = replayer.finish(truncated)?;
    report.damaged = damaged;
    report.recording = path.display().to_string();
    report.files = files;
    let wall_s = started.elapsed().as_secs_f64();
    report.steps_per_s = if wall_s > 0.0 {
        report.steps as f64 / wall_s
    } else {
        0.0
    };
    Ok(report)
}
