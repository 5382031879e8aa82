//! Replays a recording offline: the recorded sensor samples go through a control law, with no
//! process, no IPC and no clock.
//!
//! * **Same law** (the default): the recorded configuration's law, swapping where the run
//!   swapped (its `/events`: scheduled `[[swap]]` entries and requests alike, each at its
//!   effective seq with its overrides and blend), steps on exactly the samples the recorded
//!   controller stepped on (its `/controller/<id>/status`, whose `gap` tells a sample it missed
//!   from a status that was lost). Each command is compared with the recorded one **bit for
//!   bit**: the controller's arithmetic is the same code on the same inputs, so any difference
//!   is a finding (a controller started with other settings, a lost sample).
//! * **What if** (`variant`, `set`): another law on the same samples, open loop — what it would
//!   have commanded where the recorded law commanded.
//! * **Closed loop**: the other law (or the same) re-simulated from the recorded initial state
//!   for as many cycles as the run had, its commands compared with the recorded ones seq by seq.
//!
//! Replay streams: it holds the samples and statuses not matched yet (the recorder writes a
//! controller's statuses a little after the samples they answer, or, in a format-2 file, up to
//! a ring ahead of them), never the run. Reading a file ([`replay_file`]) is one pass over the
//! chunks that hold the samples and statuses (every chunk since format 3, where all topics
//! share them), decoding only what the law needs; a same-law replay first reads the `/events`,
//! which decompresses only the chunks that hold one.

#![deny(missing_docs)]

use serde::Serialize;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use torqueloop_config::{Config, VariantId};
use torqueloop_cycle::driver::{ControllerDriver, PlantEnd};
use torqueloop_cycle::{
    recorded_swaps, ControllerCycle, FedController, RecordedSwap, Rig, Simulation,
};
use torqueloop_proto::{used, KeptCommand, SensorSample, LAYOUT_VERSION};
use torqueloop_record::{EventMsg, SensorMsg, StatusMsg, StatusStep};

mod io;
pub use io::{replay_file, ReplayMsg, ReplayWriter, REPLAY_TOPIC};

/// What to replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// The source whose commands to reproduce (default: the run's first active source).
    pub source: Option<u32>,
    /// Another law (what if); `None`: the recorded one, with the run's swaps.
    pub variant: Option<VariantId>,
    /// `controller.*` overrides of the other law's Table I preset.
    pub set: Vec<String>,
    /// Re-simulate the arm from the recorded initial state instead of feeding the recorded
    /// samples.
    pub closed_loop: bool,
    /// Also write the replay's commands beside the recorded ones to this MCAP file.
    pub write: Option<PathBuf>,
    /// The recorded `[robot]` arm's URDF (and tip) somewhere else than the recording names it
    /// (`replay --robot URDF [--tip LINK]`).
    pub robot: Option<(PathBuf, Option<String>)>,
}

/// How far (seqs) a status may be ahead of the newest sample read. The plant's recorder takes
/// a status as it arrives and its cycle's row when its ring (8192 rows) gives it up, so a
/// status can lead by up to a full ring and the cycle in flight (format 3 holds it back until
/// its cycle is written, while its queue has room; format 2 wrote it at once); it can never
/// lead by more than the status subscriber's buffer (`services::LOG_BUFFER`), which would have
/// dropped it.
pub const STATUS_AHEAD: u64 = torqueloop_proto::services::LOG_BUFFER as u64;

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording could not be read.
    #[error(transparent)]
    Record(#[from] torqueloop_record::RecordError),
    /// It has no configuration to replay with.
    #[error("{path}: no `config` metadata; is it a torqueloop recording (run.mcap)?")]
    NoConfig {
        /// The file.
        path: String,
    },
    /// Its configuration, or the options, are refused.
    #[error("{0}")]
    Config(String),
    /// A sample of an arm with another number of joints than the replayed law's.
    #[error("the recording's sample {seq} is of an arm of {recorded} joints, and the law replayed is of {law}: replay a recording with the arm it was made with")]
    OtherArm {
        /// The sample's seq.
        seq: u64,
        /// Its `dof`.
        recorded: u32,
        /// The law's joints.
        law: u32,
    },
    /// A status claims a seq far past every sample recorded so far (a damaged record).
    #[error("a status of source {source_id} claims seq {seq}, but the recording's samples reach only seq {last_sample}: the recording is damaged there (a replay never runs past what was recorded)")]
    SeqOutOfRange {
        /// The source.
        source_id: u32,
        /// The seq claimed.
        seq: u64,
        /// The newest sample's seq.
        last_sample: u64,
    },
    /// The output would overwrite (or rotate over) the recording being read.
    #[error("refusing to write {output}: it {why} the recording being replayed ({input}); write the replay beside it under another name (the default, `--write` alone, is <name>.replay.mcap)")]
    OutputIsInput {
        /// The output asked for.
        output: String,
        /// The recording read.
        input: String,
        /// How they collide.
        why: &'static str,
    },
    /// The source's commands came from a law outside torqueloop: there is no recorded law.
    #[error("source {source_id} was driven by an external controller (from seq {seq}): there is no recorded law to replay; `--variant V` shows what a torqueloop law would have commanded on the same samples")]
    ExternalLaw {
        /// The source.
        source_id: u32,
        /// The first seq it commanded as external.
        seq: u64,
    },
    /// A message does not decode.
    #[error("{path}: a {topic} message does not decode: {message}")]
    Malformed {
        /// The file.
        path: String,
        /// Its topic.
        topic: String,
        /// What is wrong.
        message: String,
    },
}

/// The differences between the replayed and the recorded commands.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Differences {
    /// Commands compared.
    pub compared: u64,
    /// Of those, bit-identical on both joints.
    pub identical: u64,
    /// max |Δu| per joint (N·m).
    pub max_abs_du: Vec<f64>,
    /// rms |Δu| per joint (N·m).
    pub rms_du: Vec<f64>,
    /// The first seq whose command differs in any bit.
    pub first_divergent_seq: Option<u64>,
    #[serde(skip)]
    sum_sq: Vec<f64>,
}

impl Differences {
    /// One command compared: `replayed` and `recorded` are its joints (the arm's `dof`).
    fn add(&mut self, seq: u64, replayed: &[f64], recorded: &[f64]) {
        if self.compared == 0 {
            let n = replayed.len().max(recorded.len());
            self.max_abs_du = vec![0.0; n];
            self.rms_du = vec![0.0; n];
            self.sum_sq = vec![0.0; n];
        }
        self.compared += 1;
        // A command of another length than the first is a difference on every joint.
        let same_shape = replayed.len() == recorded.len() && replayed.len() == self.sum_sq.len();
        let same = replayed
            .iter()
            .zip(recorded)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if same && same_shape {
            self.identical += 1;
        } else if self.first_divergent_seq.is_none() {
            self.first_divergent_seq = Some(seq);
        }
        for j in 0..self.sum_sq.len() {
            let d = match (replayed.get(j), recorded.get(j)) {
                (Some(a), Some(b)) => (a - b).abs(),
                _ => f64::INFINITY,
            };
            // NaN in either is a difference as large as it gets.
            let d = if d.is_nan() { f64::INFINITY } else { d };
            self.max_abs_du[j] = self.max_abs_du[j].max(d);
            self.sum_sq[j] += d * d;
        }
    }

    fn close(&mut self) {
        for j in 0..self.sum_sq.len() {
            self.rms_du[j] = if self.compared == 0 {
                0.0
            } else {
                (self.sum_sq[j] / self.compared as f64).sqrt()
            };
        }
    }
}

/// What a replay did and found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplayReport {
    /// The recording (its first file).
    pub recording: String,
    /// Its files (the first and its rotated parts).
    pub files: usize,
    /// `same-law`, `open-loop` or `closed-loop`.
    pub mode: &'static str,
    /// The source whose commands were reproduced.
    pub source: u32,
    /// The law replayed (at the start).
    pub variant: String,
    /// Sensor samples in the recording.
    pub samples: u64,
    /// Law steps replayed.
    pub steps: u64,
    /// Samples the recorded controller never stepped on (it missed them), so neither did the
    /// replay.
    pub skipped: u64,
    /// Steps whose recorded status was lost: replayed, not compared.
    pub unverified: u64,
    /// Recorded statuses whose sample is not in the recording (the law could not step there).
    pub missing_samples: u64,
    /// Times the recorded controller started afresh (a restart): the replayed law did too.
    pub restarts: u64,
    /// Recorded swaps carried out again (same law only).
    pub swaps: usize,
    /// The replayed commands against the recorded ones.
    pub differences: Differences,
    /// Every compared command bit-identical (and at least one compared).
    pub bit_for_bit: bool,
    /// The recording ended in a torn chunk (a killed process): what was complete was replayed.
    pub truncated: bool,
    /// The recording is damaged (not merely cut by a kill): where and how, and that what came
    /// after it was not replayed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damaged: Option<String>,
    /// Law steps per second of replay (reading and decoding included).
    pub steps_per_s: f64,
    /// Closed loop: the seq at which the re-simulated law sent no valid command (non-finite
    /// or refused), where the re-simulation stopped as a lockstep run would.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub no_valid_command_at: Option<u64>,
}

/// A replay in progress: feed it the recording's messages in file order
/// ([`Replayer::sample`], [`Replayer::status`]), then [`Replayer::finish`].
pub struct Replayer {
    cfg: Config,
    law_cfg: Config,
    /// The recorded run's arm, resolved once.
    rig: Rig,
    schedule: Vec<RecordedSwap>,
    source: u32,
    /// The replayed law's joints: a sample of another arm is refused.
    dof: u32,
    law: FedController,
    started: bool,
    /// Closed loop: the plant and the law re-simulated by the loop drivers in one thread, and
    /// the last command simulated.
    plant: Option<Simulation>,
    closed_loop_u: Option<(u64, KeptCommand)>,
    /// Closed loop: the seq the re-simulated law left without a valid command, if it did.
    closed_loop_ended: Option<u64>,
    samples: VecDeque<SensorSample>,
    statuses: VecDeque<StatusStep>,
    last_sample: Option<u64>,
    report: ReplayReport,
    /// The replay's own recording, if one is written.
    writer: Option<ReplayWriter>,
}

/// Swaps that `events` say `source` carried out, in the form [`recorded_swaps`] takes. A swap
/// notice's message is the law it replaced, then the new law's overrides a line each.
pub fn swaps_of(events: &[EventMsg], source: u32) -> Result<Vec<RecordedSwap>, ReplayError> {
    let mut out = Vec::new();
    for e in events {
        if e.notice_kind() != Some(torqueloop_proto::NoticeKind::Swap)
            || !e.accepted
            || e.to_source != source
        {
            continue;
        }
        let Some(effective_seq) = e.effective_seq else {
            continue;
        };
        let variant = u8::try_from(e.variant)
            .ok()
            .and_then(torqueloop_control::Variant::from_wire_id)
            .ok_or_else(|| {
                ReplayError::Config(format!(
                    "the swap at seq {effective_seq} names law #{}, which this build does not know",
                    e.variant
                ))
            })?;
        out.push(RecordedSwap {
            effective_seq,
            variant: variant.into(),
            set: e.message.lines().skip(1).map(str::to_owned).collect(),
            blend_cycles: e.blend_cycles,
        });
    }
    Ok(out)
}

impl Replayer {
    /// A replay of a run recorded with `cfg` whose events were `events` (read beforehand: a
    /// swap's notice may be written after the samples it changed the law on).
    pub fn new(
        cfg: Config,
        events: &[EventMsg],
        options: &ReplayOptions,
    ) -> Result<Self, ReplayError> {
        let source = options.source.unwrap_or(cfg.ipc.active_source);
        let config_error = |e: &dyn std::fmt::Display| ReplayError::Config(e.to_string());
        let rig = Rig::of(&cfg).map_err(|e| config_error(&e))?;
        let (law_cfg, schedule, mode) = match options.variant {
            None if options.set.is_empty() => {
                let mut c = cfg.clone();
                c.swap.clear();
                (c, swaps_of(events, source)?, "same-law")
            }
            variant => {
                let variant = variant.unwrap_or(cfg.controller.variant);
                let c = cfg
                    .for_swap(variant, &options.set)
                    .map_err(|e| config_error(&e))?;
                let mode = if options.closed_loop {
                    "closed-loop"
                } else {
                    "open-loop"
                };
                (c, Vec::new(), mode)
            }
        };
        let mode = if options.closed_loop {
            "closed-loop"
        } else {
            mode
        };
        let cycle = Self::fresh_cycle(&law_cfg, &rig, &schedule, source, 0)?;
        let dof = cycle.core().dof() as u32;
        let law = FedController::new(ControllerDriver::with_cycle(cycle, false));
        let plant = match options.closed_loop {
            true => {
                let law = Self::fresh_cycle(&law_cfg, &rig, &schedule, source, 0)?;
                Some(Simulation::new(
                    &cfg,
                    &rig,
                    ControllerDriver::with_cycle(law, false),
                ))
            }
            false => None,
        };
        let report = ReplayReport {
            mode,
            source,
            variant: law_cfg.controller.variant.id().to_owned(),
            ..Default::default()
        };
        Ok(Self {
            schedule,
            source,
            dof,
            law,
            started: false,
            plant,
            closed_loop_u: None,
            closed_loop_ended: None,
            samples: VecDeque::new(),
            statuses: VecDeque::new(),
            last_sample: None,
            report,
            writer: None,
            law_cfg,
            rig,
            cfg,
        })
    }

    /// The law as the controller built it, with the swaps due from `from_seq` on.
    fn fresh_cycle(
        law_cfg: &Config,
        rig: &Rig,
        schedule: &[RecordedSwap],
        source: u32,
        from_seq: u64,
    ) -> Result<ControllerCycle, ReplayError> {
        let due: Vec<RecordedSwap> = schedule
            .iter()
            .filter(|s| s.effective_seq >= from_seq)
            .cloned()
            .collect();
        let swaps =
            recorded_swaps(law_cfg, rig, &due).map_err(|e| ReplayError::Config(e.to_string()))?;
        ControllerCycle::with_schedule(law_cfg, rig, source, false, swaps)
            .map_err(|e| ReplayError::Config(e.to_string()))
    }

    /// The recording's configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The source replayed.
    pub fn source(&self) -> u32 {
        self.source
    }

    /// Takes one sample.
    pub fn sample(&mut self, s: &SensorMsg) -> Result<(), ReplayError> {
        self.take_sample(s.sample()?)
    }

    /// Takes one sample, as [`SensorMsg::decode_sample`] decodes it.
    pub fn take_sample(&mut self, s: SensorSample) -> Result<(), ReplayError> {
        if s.dof != self.dof {
            return Err(ReplayError::OtherArm {
                seq: s.seq,
                recorded: s.dof,
                law: self.dof,
            });
        }
        self.report.samples += 1;
        if self.last_sample.is_some_and(|last| s.seq <= last) {
            return Ok(());
        }
        self.last_sample = Some(s.seq);
        if self.plant.is_some() || self.closed_loop_ended.is_some() {
            return Ok(());
        }
        self.samples.push_back(SensorSample {
            layout_version: LAYOUT_VERSION,
            ..s
        });
        self.drain()
    }

    /// Takes one status of the replayed source.
    pub fn status(&mut self, s: StatusMsg) -> Result<(), ReplayError> {
        self.status_step(StatusStep::of(&s)?)
    }

    /// Takes one status of the replayed source, only the fields a replay steps with
    /// ([`StatusStep::decode`] decodes a payload into those).
    pub fn status_step(&mut self, s: StatusStep) -> Result<(), ReplayError> {
        if s.source_id != self.source {
            return Ok(());
        }
        // A status leads its own sample in the file by at most the recorder's ring; past that
        // it is damage, and following it would re-simulate (or queue) without bound.
        let last_sample = self.last_sample.unwrap_or(0);
        if s.seq > last_sample.saturating_add(STATUS_AHEAD) {
            return Err(ReplayError::SeqOutOfRange {
                source_id: self.source,
                seq: s.seq,
                last_sample,
            });
        }
        if self.report.mode == "same-law"
            && s.variant == u32::from(torqueloop_control::Variant::EXTERNAL_WIRE_ID)
        {
            return Err(ReplayError::ExternalLaw {
                source_id: self.source,
                seq: s.seq,
            });
        }
        if self.closed_loop_ended.is_some() {
            self.report.missing_samples += 1;
            return Ok(());
        }
        if self.plant.is_some() {
            self.closed_loop_to(s.seq);
            let replayed = self.closed_loop_u.take();
            if let Some((seq, cmd)) = replayed.filter(|(seq, _)| *seq == s.seq) {
                let (u, recorded) = (used(&cmd.u, cmd.dof), used(&s.u, s.dof));
                self.report.differences.add(seq, u, recorded);
                self.written(seq, u, Some(recorded))?;
            } else {
                self.report.missing_samples += 1;
            }
            return Ok(());
        }
        if s.gap == 0 && self.started {
            // A controller that started afresh (restarted): so does the law.
            self.restart(s.seq)?;
        }
        self.statuses.push_back(s);
        self.drain()
    }

    /// Writes the replay's steps to `writer` as they are computed.
    pub fn write_to(&mut self, writer: ReplayWriter) {
        self.writer = Some(writer);
    }

    fn written(
        &mut self,
        seq: u64,
        u: &[f64],
        recorded: Option<&[f64]>,
    ) -> Result<(), ReplayError> {
        match &mut self.writer {
            Some(w) => w.step(seq, u, recorded),
            None => Ok(()),
        }
    }

    fn restart(&mut self, from_seq: u64) -> Result<(), ReplayError> {
        // Samples before the restart that no status claimed were not stepped on.
        while let Some(x) = self.samples.front() {
            if x.seq >= from_seq {
                break;
            }
            self.samples.pop_front();
            self.report.skipped += 1;
        }
        while let Some(s) = self.statuses.pop_front() {
            self.match_status(s)?;
        }
        self.law = FedController::new(ControllerDriver::with_cycle(
            Self::fresh_cycle(
                &self.law_cfg,
                &self.rig,
                &self.schedule,
                self.source,
                from_seq,
            )?,
            false,
        ));
        self.report.restarts += 1;
        Ok(())
    }

    /// Matches samples with statuses, in seq order, while both have some.
    fn drain(&mut self) -> Result<(), ReplayError> {
        while let (Some(x), Some(s)) = (self.samples.front(), self.statuses.front()) {
            let (xs, ss) = (x.seq, s.seq);
            if xs < ss {
                // No status for sample xs: the controller missed it (it lies in the gap before
                // this status), or stepped on it and its status was lost.
                let sample = self.samples.pop_front().expect("front");
                let stepped_before = ss.saturating_sub(u64::from(s.gap));
                if xs <= stepped_before && s.gap > 0 {
                    self.step(&sample, None)?;
                    self.report.unverified += 1;
                } else {
                    self.report.skipped += 1;
                }
            } else {
                let s = self.statuses.pop_front().expect("front");
                self.match_status(s)?;
            }
        }
        Ok(())
    }

    fn match_status(&mut self, s: StatusStep) -> Result<(), ReplayError> {
        match self.samples.front() {
            Some(x) if x.seq == s.seq => {
                let sample = self.samples.pop_front().expect("front");
                self.step(&sample, Some(used(&s.u, s.dof)))
            }
            _ => {
                self.report.missing_samples += 1;
                Ok(())
            }
        }
    }

    fn step(&mut self, sample: &SensorSample, recorded: Option<&[f64]>) -> Result<(), ReplayError> {
        self.started = true;
        let (sent, swaps) = self.law.serve(sample);
        self.report.swaps += swaps.iter().filter(|e| e.refused.is_none()).count();
        let Some(cmd) = sent else {
            // Not answered (as the controller did not answer it): nothing to compare.
            self.report.skipped += 1;
            return Ok(());
        };
        self.report.steps += 1;
        let u = used(&cmd.u, cmd.dof);
        if let Some(r) = recorded {
            self.report.differences.add(sample.seq, u, r);
        }
        self.written(sample.seq, u, recorded)
    }

    /// Closed loop: simulates plant and law up to and including `seq`.
    fn closed_loop_to(&mut self, seq: u64) {
        let Some(sim) = &mut self.plant else {
            return;
        };
        let (steps, last_u) = (&mut self.report.steps, &mut self.closed_loop_u);
        let end = sim.run_to(seq.saturating_add(1), |outcome| {
            *steps += 1;
            // The law's valid command of the cycle (the one the plant applied).
            *last_u = outcome.commands[0].map(|c| (outcome.record.seq, c));
        });
        if let PlantEnd::NoCommand { seq } = end {
            // The re-simulated law sent no valid command: the closed loop ends there, as a
            // lockstep run would; every later status counts as missing.
            self.plant = None;
            self.closed_loop_ended = Some(seq);
        }
    }

    /// Ends the replay: the samples left after the last status were never answered.
    pub fn finish(mut self, truncated: bool) -> Result<ReplayReport, ReplayError> {
        while let Some(s) = self.statuses.pop_front() {
            self.match_status(s)?;
        }
        self.report.skipped += self.samples.len() as u64;
        self.report.differences.close();
        self.report.truncated = truncated;
        self.report.no_valid_command_at = self.closed_loop_ended;
        // A closed loop that stopped early did not reproduce the run, whatever matched before.
        self.report.bit_for_bit = self.closed_loop_ended.is_none()
            && self.report.differences.compared > 0
            && self.report.differences.identical == self.report.differences.compared;
        if let Some(w) = &mut self.writer {
            w.finish()?;
        }
        Ok(self.report)
    }
}

/// Loads the configuration a recording was made with from its `config` metadata.
pub fn recorded_config(path: &Path, toml: Option<&str>) -> Result<Config, ReplayError> {
    let text = toml.ok_or_else(|| ReplayError::NoConfig {
        path: path.display().to_string(),
    })?;
    Config::from_toml_str(text, &format!("{} (recorded config)", path.display()), &[])
        .map_err(|e| ReplayError::Config(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_proto::SensorSample;
    use torqueloop_record::StatusStep;

    fn sample(seq: u64) -> SensorSample {
        SensorSample {
            seq,
            dof: 2,
            ..SensorSample::default()
        }
    }

    /// A recording of another arm is refused at its first sample, naming both joint counts,
    /// instead of skipping every sample as a controller of the wrong arm does.
    #[test]
    fn a_sample_of_another_arm_is_refused_naming_both() {
        let cfg = Config::builtin(&[]).unwrap();
        let mut r = Replayer::new(cfg, &[], &ReplayOptions::default()).unwrap();
        r.take_sample(sample(0)).unwrap();
        let six = SensorSample {
            dof: 6,
            ..sample(1)
        };
        let err = r.take_sample(six).unwrap_err().to_string();
        assert!(
            err.contains("sample 1") && err.contains("6 joints") && err.contains("of 2"),
            "{err}"
        );
    }

    fn status(seq: u64) -> StatusStep {
        StatusStep {
            seq,
            variant: 2,
            source_id: 1,
            dof: 2,
            u: [0.0; torqueloop_proto::MAX_JOINTS],
            gap: 1,
        }
    }

    /// A status claiming a seq far past the samples (one damaged record) ends the replay at
    /// once with the damage named, closed loop or not: it never re-simulates or queues without
    /// bound.
    #[test]
    fn a_status_far_past_the_samples_is_refused_not_followed() {
        for closed_loop in [false, true] {
            let cfg = Config::builtin(&[]).unwrap();
            let options = ReplayOptions {
                closed_loop,
                ..ReplayOptions::default()
            };
            let mut r = Replayer::new(cfg, &[], &options).unwrap();
            for k in 0..10 {
                r.take_sample(sample(k)).unwrap();
            }
            // Within the recorder's lead: taken.
            r.status_step(status(9 + STATUS_AHEAD)).unwrap();
            let started = std::time::Instant::now();
            for seq in [10 + STATUS_AHEAD, 100_000_000, u64::MAX] {
                let err = r.status_step(status(seq)).unwrap_err().to_string();
                assert!(
                    err.contains(&format!("claims seq {seq}"))
                        && err.contains("samples reach only seq 9"),
                    "{err}"
                );
            }
            assert!(started.elapsed() < std::time::Duration::from_secs(5));
        }
    }
}
