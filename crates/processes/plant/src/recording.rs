//! The run's MCAP recording, written by the recorder thread (never a hard thread): each cycle's
//! sensor sample, the commands kept from every source, the cycle record, and — from the
//! `status` and swap-notice services, which this thread subscribes to — every controller's
//! status and every swap, handover and fallback; a latency summary per stage and second of
//! loop time; the resolved config and the build identity as metadata.
//!
//! Log times are the run's start (wall clock) plus k · Ts, in lockstep and realtime alike, so a
//! recording plays back at loop time and a replay lines up with it.

use crate::recorder::Recorded;
use std::path::{Path, PathBuf};
use torqueloop_config::{Config, RecordCompression};
use torqueloop_proto::{ControllerStatus, SwapNotice};
use torqueloop_record::{
    build_identity, CommandMsg, Compression, CycleMsg, CycleStages, EventMsg, LatencyMsg,
    McapWriter, RecordError, RecordOptions, SensorMsg, StatusMsg, BUILD_METADATA, CONFIG_METADATA,
    CONFIG_TOML_KEY,
};
use torqueloop_report::{histogram, parts, record, Stage};

/// The file name of the recording in a run directory.
pub const RUN_MCAP: &str = "run.mcap";

/// Where the recording goes: `--record FILE`, else `run.mcap` in the output directory when
/// `record.mcap` is on, else nowhere.
pub fn path_of(cfg: &Config, out: Option<&Path>, record: Option<&Path>) -> Option<PathBuf> {
    record
        .map(Path::to_path_buf)
        .or_else(|| out.filter(|_| cfg.record.mcap).map(|d| d.join(RUN_MCAP)))
}

/// The writer's options from `[record]`.
///
/// Retention (`record.keep_mib`, `keep_hours`) covers the growing files of the directory the
/// recording is in (the run directory), the recording in the place of `run.mcap`.
pub fn options(cfg: &Config, path: &Path) -> RecordOptions {
    let r = &cfg.record;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut families = parts::run_families(dir);
    families[0] = path.to_path_buf();
    RecordOptions {
        chunk_size: r.chunk_kib * 1024,
        rotate_bytes: parts::PartPolicy::of(r).rotate_bytes,
        retention: parts::Retention::of(r, families),
        rotate_secs: (r.rotate_s > 0).then_some(r.rotate_s),
        compression: match r.compression {
            RecordCompression::Lz4 => Compression::Lz4,
            RecordCompression::Zstd => Compression::Zstd,
            RecordCompression::None => Compression::None,
        },
        ..RecordOptions::default()
    }
}

/// An open recording.
pub struct Recording {
    writer: McapWriter,
    stages: CycleStages,
    /// One message of each per-cycle kind, refilled in place: no allocation per cycle.
    sensor: SensorMsg,
    command: CommandMsg,
    cycle: CycleMsg,
    status: StatusMsg,
    period_ns: u64,
    base_ns: u64,
    /// Cycles per latency interval (one second of loop time) and the current interval.
    interval_cycles: u64,
    interval_seq: u64,
    interval: Vec<hdrhistogram::Histogram<u64>>,
}

/// Writes the Foxglove layout of `arm` beside the recording `path` (`foxglove-layout.json`),
/// so that the run's own arm is plotted joint by joint without a layout to look for.
fn write_layout(path: &Path, arm: &torqueloop_record::LayoutArm) -> Result<(), RecordError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let file = dir.join(torqueloop_record::LAYOUT_FILE);
    let text = torqueloop_record::foxglove_layout_text(arm).map_err(|e| RecordError::Io {
        path: file.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(&file, text).map_err(|source| RecordError::Io {
        path: file.display().to_string(),
        source,
    })
}

impl Recording {
    /// Creates the recording at `path` for a run of `cfg`, its metadata written at once.
    pub fn create(
        path: &Path,
        cfg: &Config,
        rig: &torqueloop_cycle::Rig,
        lockstep: bool,
    ) -> Result<Self, RecordError> {
        let mut writer = McapWriter::create(path, options(cfg, path))?;
        let toml = cfg
            .to_toml()
            .unwrap_or_else(|e| format!("# not serialisable: {e}"));
        let config = [
            (CONFIG_TOML_KEY.to_owned(), toml),
            ("instance".to_owned(), cfg.ipc.instance.clone()),
            (
                torqueloop_record::RUN_KEY.to_owned(),
                format!(
                    "{}-{}",
                    std::process::id(),
                    std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_nanos())
                ),
            ),
            (
                "mode".to_owned(),
                if lockstep { "lockstep" } else { "realtime" }.to_owned(),
            ),
        ]
        .into_iter()
        .collect();
        writer.metadata(CONFIG_METADATA, config)?;
        writer.metadata(BUILD_METADATA, build_identity())?;
        // The paper's arm plots its joints as q1, q2 (as the paper does); a URDF arm's by the
        // URDF's joint names.
        let arm = if rig.is_paper() {
            torqueloop_record::LayoutArm {
                source_id: cfg.ipc.active_source,
                ..torqueloop_record::LayoutArm::paper()
            }
        } else {
            torqueloop_record::LayoutArm {
                joints: rig.joint_names().to_vec(),
                params: rig.params(),
                source_id: cfg.ipc.active_source,
            }
        };
        writer.metadata(
            torqueloop_record::ARM_METADATA,
            [
                ("dof".to_owned(), arm.joints.len().to_string()),
                ("joints".to_owned(), arm.joints.join(",")),
                ("params".to_owned(), arm.params.to_string()),
            ]
            .into_iter()
            .collect(),
        )?;
        write_layout(path, &arm)?;
        let period_s = cfg.r#loop.period_s;
        let base_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Ok(Self {
            writer,
            stages: CycleStages::new(),
            sensor: SensorMsg::default(),
            command: CommandMsg::default(),
            cycle: CycleMsg::default(),
            status: StatusMsg::default(),
            period_ns: cfg.timing().period_ns,
            base_ns,
            interval_cycles: ((1.0 / period_s).round() as u64).max(1),
            interval_seq: 0,
            interval: Stage::ALL.iter().map(|_| histogram()).collect(),
        })
    }

    fn log_time(&self, seq: u64) -> u64 {
        self.base_ns
            .saturating_add(seq.saturating_mul(self.period_ns))
    }

    /// One cycle: its sample, the commands kept but not applied, its record; closes the
    /// latency interval it ends. The applied command is recorded once, as the cycle (its u,
    /// source and variant; its controller's stamps in the cycle's stages); its parameter
    /// estimate only when `law_has_status` is false (else its status, recorded beside, has it).
    pub fn cycle(&mut self, row: &Recorded, law_has_status: bool) -> Result<(), RecordError> {
        let seq = row.record.seq;
        let t = self.log_time(seq);
        self.sensor.set(&row.sensor);
        self.writer.record(t, &self.sensor)?;
        for cmd in row.commands.iter().flatten() {
            if row.applied_source != Some(cmd.source_id) {
                self.command.set(cmd);
                self.writer.record(t, &self.command)?;
            }
        }
        self.stages.set(&mut self.cycle, &row.record);
        if law_has_status {
            self.cycle.theta_hat.clear();
        }
        for (i, stage) in Stage::ALL.iter().enumerate() {
            if let Some(v) = self.cycle.stage(*stage) {
                record(&mut self.interval[i], v);
            }
        }
        self.writer.record(t, &self.cycle)?;
        if seq + 1 >= self.interval_seq + self.interval_cycles {
            self.close_interval(seq + 1)?;
        }
        Ok(())
    }

    /// Writes the latency summaries of the interval that ends before `next_seq`.
    fn close_interval(&mut self, next_seq: u64) -> Result<(), RecordError> {
        let start = self.log_time(self.interval_seq);
        for (i, stage) in Stage::ALL.iter().enumerate() {
            let msg = LatencyMsg::from_histogram(*stage, start, &self.interval[i]);
            self.writer.record(start, &msg)?;
            self.interval[i].reset();
        }
        self.interval_seq = next_seq;
        Ok(())
    }

    /// A controller's status.
    pub fn status(&mut self, s: &ControllerStatus) -> Result<(), RecordError> {
        self.status.set(s);
        self.writer.record(self.log_time(s.seq), &self.status)
    }

    /// A swap, handover or fallback notice.
    pub fn notice(&mut self, n: &SwapNotice) -> Result<(), RecordError> {
        let seq = if n.effective_seq == u64::MAX {
            n.requested_seq
        } else {
            n.effective_seq
        };
        self.writer.record(self.log_time(seq), &EventMsg::from(n))
    }

    /// Closes the open chunk and hands it to the kernel (once a second).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush()
    }

    /// The last (partial) latency interval, then the summary and footer.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        if self.interval.iter().any(|h| !h.is_empty()) {
            let next = self.interval_seq + self.interval_cycles;
            self.close_interval(next)?;
        }
        self.writer.finish()
    }

    /// Bytes on disk so far (all parts).
    pub fn bytes_written(&self) -> u64 {
        self.writer.bytes_written()
    }

    /// The messages the disk refused so far.
    pub fn loss(&self) -> &parts::WriteLoss {
        self.writer.loss()
    }

    /// What retention deleted at the recording's rotations.
    pub fn deleted(&self) -> parts::Deleted {
        self.writer.deleted()
    }
}
