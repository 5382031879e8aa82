//! The configuration schema. Field names are the TOML keys; every section has the paper's
//! defaults.

use serde::{Deserialize, Serialize};
use torqueloop_control::{SaturationKind, Variant};
use torqueloop_model::TwoLinkArm;

/// A whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `[loop]`: sample period and run length.
    #[serde(rename = "loop")]
    pub r#loop: LoopSection,
    /// `[board]`: the DSP board's torque interface and encoders.
    pub board: BoardSection,
    /// `[arm]`: the emulated arm.
    pub arm: ArmSection,
    /// `[trajectory]`: the desired motion.
    pub trajectory: TrajectorySection,
    /// `[controller]`: the control law and its gains.
    pub controller: ControllerSection,
    /// `[metrics]`: how the report is computed.
    pub metrics: MetricsSection,
    /// `[bounds]`: the plant bounds the conditions checker uses (Properties 1–4).
    pub bounds: BoundsSection,
    /// `[ipc]`: instance, wait strategy, command sources, timeouts.
    pub ipc: IpcSection,
    /// `[plant]`: the plant process's clock and deadline.
    pub plant: PlantSection,
    /// `[rt]`: cores, priorities and memory locking of the three processes.
    pub rt: RtSection,
    /// `[record]`: the run's MCAP recording.
    pub record: RecordSection,
    /// `[live]`: the Foxglove WebSocket live view.
    pub live: LiveSection,
    /// `[[swap]]`: variant swaps at fixed times, carried out by the controller.
    pub swap: Vec<SwapSection>,
    /// `[robot]`: an arm from its URDF instead of the paper's 2-DOF arm (`[arm]`, `[bounds]`,
    /// `[trajectory]`, `board.torque_limit` and the `[controller]` gains are then the arm's:
    /// from the URDF, this section and the tuned gains).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::robot::RobotSection>,
    /// `[tune]`: the tuning rules' knobs for a `[robot]` arm's gains.
    #[serde(skip_serializing_if = "crate::robot::TuneSection::is_empty")]
    pub tune: crate::robot::TuneSection,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            r#loop: LoopSection::default(),
            board: BoardSection::default(),
            arm: ArmSection::default(),
            trajectory: TrajectorySection::default(),
            controller: ControllerSection::preset(VariantId::Spd),
            metrics: MetricsSection::default(),
            bounds: BoundsSection::default(),
            ipc: IpcSection::default(),
            plant: PlantSection::default(),
            rt: RtSection::default(),
            record: RecordSection::default(),
            live: LiveSection::default(),
            swap: Vec::new(),
            robot: None,
            tune: crate::robot::TuneSection::default(),
        }
    }
}

/// `[record]`: the MCAP recording the plant's recorder thread writes (`run.mcap` in the run
/// directory, or `--record FILE`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordSection {
    /// Write `run.mcap` beside the other files when the run has an output directory.
    pub mcap: bool,
    /// Start a new file once this one holds this many MiB (0: never).
    pub rotate_mib: u64,
    /// Start a new file after this many seconds of loop time (0: never).
    pub rotate_s: u64,
    /// Bytes of messages per compressed chunk (KiB): a chunk is also closed every second, so a
    /// kill loses at most the last second.
    pub chunk_kib: u64,
    /// How chunks are compressed: `zstd` (the default, level 3), `lz4` (half the recorder
    /// thread's time and three times as fast to decompress, for ~35 % more bytes) or `none`. Every
    /// MCAP reader decodes all three (PyPI `mcap` needs `zstandard` or `lz4`).
    pub compression: RecordCompression,
    /// Keep at most this many MiB of the run's growing files (the recording's parts,
    /// trajectory.csv, cycles.csv, the latency logs), deleting the oldest part first (0: keep
    /// everything). Every file then rotates at `keep_mib / 32` at the latest, and once the run
    /// has written that much it keeps about half of it (room for the open parts stays free).
    pub keep_mib: u64,
    /// Delete a part of a growing file once it was last written this many hours ago (wall
    /// clock; 0: never). The newest part of each file is always kept.
    pub keep_hours: f64,
}

/// `record.compression`: how the recording's chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RecordCompression {
    /// zstd (level 3).
    Zstd,
    /// LZ4 frames.
    Lz4,
    /// None.
    None,
}

impl Default for RecordSection {
    fn default() -> Self {
        Self {
            mcap: true,
            // ~1.5 KiB a cycle before compression, ~0.35 after with zstd (~0.6 with lz4): a
            // 1 GiB part holds ~2 h at 400 Hz (~1.3 h with lz4).
            rotate_mib: 1024,
            rotate_s: 0,
            chunk_kib: 256,
            compression: RecordCompression::Zstd,
            keep_mib: 0,
            keep_hours: 0.0,
        }
    }
}

/// `[live]`: what the live view (`--live ADDR`) sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSection {
    /// Cycle records and statuses sent per second (decimated; latency summaries and events are
    /// always sent).
    pub rate_hz: f64,
    /// Accept a listen address that is not loopback (the view has no authentication).
    pub allow_remote: bool,
}

impl Default for LiveSection {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            allow_remote: false,
        }
    }
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopSection {
    /// Ts, the sample period (s). The rig: 2.5 ms.
    pub period_s: f64,
    /// Run length (s). The paper: 10 s.
    pub duration_s: f64,
}

impl Default for LoopSection {
    fn default() -> Self {
        Self {
            period_s: 0.0025,
            duration_s: 10.0,
        }
    }
}

/// Velocity source of the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocityMode {
    /// The arm's true velocity.
    Exact,
    /// Backward difference of encoder positions.
    Difference,
}

/// `[board]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoardSection {
    /// No quantisation, exact velocity.
    pub ideal: bool,
    /// T_i (N·m).
    pub torque_limit: [f64; 2],
    /// DAC full scale (V).
    pub full_scale_volts: f64,
    /// DAC resolution (bits over ±full scale).
    pub dac_bits: u32,
    /// Encoder counts per revolution.
    pub encoder_counts_per_rev: u64,
    /// `exact` or `difference`.
    pub velocity: VelocityMode,
    /// Periods the last valid torque is held when no valid command arrives; then zero torque.
    pub hold_periods: u32,
}

impl Default for BoardSection {
    fn default() -> Self {
        Self {
            ideal: false,
            torque_limit: [150.0, 15.0],
            full_scale_volts: 10.0,
            dac_bits: 16,
            encoder_counts_per_rev: 1_024_000,
            velocity: VelocityMode::Difference,
            hold_periods: 2,
        }
    }
}

/// `[arm]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmSection {
    /// θ of the emulated arm (Property 5).
    pub theta: [f64; 7],
    /// q(0) (rad).
    pub q0: [f64; 2],
    /// q̇(0) (rad/s).
    pub dq0: [f64; 2],
    /// Coulomb friction level per joint (N·m); 0 turns it off.
    pub coulomb: [f64; 2],
    /// Velocity scale of Coulomb's smooth sign (rad/s).
    pub coulomb_velocity_scale: f64,
    /// RK4 sub-steps per period.
    pub substeps: u32,
}

impl Default for ArmSection {
    fn default() -> Self {
        Self {
            theta: TwoLinkArm::PAPER_THETA,
            q0: [0.0; 2],
            dq0: [0.0; 2],
            coulomb: [0.0; 2],
            coulomb_velocity_scale: 0.01,
            substeps: 4,
        }
    }
}

/// `[trajectory]`: qd_i(t) = offset_i + amplitude_i sin(ω t + phase_i).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectorySection {
    /// Offsets (rad).
    pub offset: [f64; 2],
    /// Amplitudes (rad).
    pub amplitude: [f64; 2],
    /// Phases (rad); (0, π/2) makes joint 2 a cosine, as in eq. 30.
    pub phase: [f64; 2],
    /// ω (rad/s).
    pub omega: f64,
}

impl Default for TrajectorySection {
    fn default() -> Self {
        use std::f64::consts::FRAC_PI_2;
        Self {
            offset: [FRAC_PI_2, 0.0],
            amplitude: [1.0, 1.0],
            phase: [0.0, FRAC_PI_2],
            omega: 1.2,
        }
    }
}

/// A variant id as written in configs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum VariantId {
    /// Adaptive SP-SD+.
    Spsd,
    /// Adaptive SPD+.
    Spd,
    /// Adaptive SPDhc+-like.
    Spdhc,
    /// SP-SD+ with exact parameters.
    SpsdExact,
    /// SPD+ with exact parameters.
    SpdExact,
    /// SPDhc+-like with exact parameters.
    SpdhcExact,
    /// De99.
    De99,
}

impl VariantId {
    /// The id string.
    pub fn id(self) -> &'static str {
        Variant::from(self).id()
    }
}

impl From<VariantId> for Variant {
    fn from(v: VariantId) -> Self {
        match v {
            VariantId::Spsd => Variant::Spsd,
            VariantId::Spd => Variant::Spd,
            VariantId::Spdhc => Variant::Spdhc,
            VariantId::SpsdExact => Variant::SpsdExact,
            VariantId::SpdExact => Variant::SpdExact,
            VariantId::SpdhcExact => Variant::SpdhcExact,
            VariantId::De99 => Variant::De99,
        }
    }
}

impl From<Variant> for VariantId {
    fn from(v: Variant) -> Self {
        match v {
            Variant::Spsd => VariantId::Spsd,
            Variant::Spd => VariantId::Spd,
            Variant::Spdhc => VariantId::Spdhc,
            Variant::SpsdExact => VariantId::SpsdExact,
            Variant::SpdExact => VariantId::SpdExact,
            Variant::SpdhcExact => VariantId::SpdhcExact,
            Variant::De99 => VariantId::De99,
        }
    }
}

/// A saturation family member as written in configs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SaturationKindId {
    /// `M sat(ς/M)`.
    Hard,
    /// Section 6's linear-tanh.
    LinearTanh,
    /// `M tanh(ς/M)`.
    Tanh,
    /// `ς / √(1 + (ς/M)²)`.
    Algebraic,
}

impl From<SaturationKindId> for SaturationKind {
    fn from(k: SaturationKindId) -> Self {
        match k {
            SaturationKindId::Hard => SaturationKind::Hard,
            SaturationKindId::LinearTanh => SaturationKind::LinearTanh,
            SaturationKindId::Tanh => SaturationKind::Tanh,
            SaturationKindId::Algebraic => SaturationKind::Algebraic,
        }
    }
}

impl From<SaturationKind> for SaturationKindId {
    fn from(k: SaturationKind) -> Self {
        match k {
            SaturationKind::Hard => SaturationKindId::Hard,
            SaturationKind::LinearTanh => SaturationKindId::LinearTanh,
            SaturationKind::Tanh => SaturationKindId::Tanh,
            SaturationKind::Algebraic => SaturationKindId::Algebraic,
        }
    }
}

/// One saturation vector: `kind`, bounds M_i, and L_i = `linear_ratio` · M_i for linear-tanh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SaturationSection<const N: usize> {
    /// The family member.
    pub kind: SaturationKindId,
    /// M_i.
    #[serde(with = "serde_arrays")]
    pub bound: [f64; N],
    /// L_i / M_i (linear-tanh only; Section 6 uses 0.9).
    #[serde(default = "default_linear_ratio")]
    pub linear_ratio: f64,
}

fn default_linear_ratio() -> f64 {
    torqueloop_control::presets::LINEAR_RATIO
}

/// `[controller.de99]`: De99's own parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct De99Section {
    /// ΛP.
    pub lambda_p: [f64; 2],
    /// ΛD.
    pub lambda_d: [f64; 2],
    /// θm.
    pub theta_min: [f64; 7],
    /// θM.
    pub theta_max: [f64; 7],
    /// θ̂(0).
    pub theta_hat0: [f64; 7],
}

/// `[controller]`: the law and every gain (each variant reads the ones it needs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// spsd, spd, spdhc, spsd-exact, spd-exact, spdhc-exact or de99.
    pub variant: VariantId,
    /// KP diagonal.
    pub kp: [f64; 2],
    /// KD diagonal.
    pub kd: [f64; 2],
    /// ε.
    pub epsilon: f64,
    /// Γ diagonal.
    pub gamma: [f64; 7],
    /// φ(0).
    pub phi0: [f64; 7],
    /// sP.
    pub sat_p: SaturationSection<2>,
    /// sD (SP-SD+).
    pub sat_d: SaturationSection<2>,
    /// s0 (SPDhc+-like).
    pub sat_0: SaturationSection<2>,
    /// sa with bounds Ma.
    pub sat_a: SaturationSection<7>,
    /// De99's parameters.
    pub de99: De99Section,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self::preset(VariantId::Spd)
    }
}

/// `[metrics]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsSection {
    /// [t1, t2] of the RMS of ‖q̄‖ (s). The paper: [2, 10].
    pub rms_window_s: [f64; 2],
    /// ‖q̄‖ below which the arm counts as settled (rad).
    pub settle_threshold_rad: f64,
}

impl Default for MetricsSection {
    fn default() -> Self {
        Self {
            rms_window_s: [2.0, 10.0],
            settle_threshold_rad: 0.05,
        }
    }
}

/// `[bounds]`: what the controller designer knows of the plant (Properties 1–4). The defaults
/// are the values Section 6 quotes for the rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoundsSection {
    /// µm (kg m²).
    pub mu_min: f64,
    /// µM (kg m²).
    pub mu_max: f64,
    /// kC (kg m²).
    pub k_c: f64,
    /// fm (kg m²/s).
    pub f_min: f64,
    /// fM (kg m²/s).
    pub f_max: f64,
    /// Bg_i (N·m).
    pub gravity: [f64; 2],
}

impl Default for BoundsSection {
    fn default() -> Self {
        let b = TwoLinkArm::paper_quoted_bounds();
        Self {
            mu_min: b.mu_min,
            mu_max: b.mu_max,
            k_c: b.k_c,
            f_min: b.f_min,
            f_max: b.f_max,
            gravity: [b.gravity[0], b.gravity[1]],
        }
    }
}

/// `[[swap]]`: at `at_s`, the controller switches to `variant` with Table I's gains for it,
/// changed by `set` (`controller.key=value` overrides), blending over `blend_cycles`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapSection {
    /// When (s of loop time).
    pub at_s: f64,
    /// To which law.
    pub variant: VariantId,
    /// Overrides of `[controller]` keys for the new law.
    #[serde(default)]
    pub set: Vec<String>,
    /// Cycles over which u moves linearly from the old law's to the new law's (0: at once).
    #[serde(default)]
    pub blend_cycles: u32,
}

/// How the controller waits for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Poll continuously.
    Spin,
    /// Sleep until `ipc.hybrid_margin_us` before the sample is due, then poll.
    Hybrid,
    /// Block on the plant's "sample ready" event.
    Event,
}

/// `[ipc]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcSection {
    /// Instance name: services are `torqueloop/<instance>/…` and iceoryx2 files start with
    /// `tl_<instance>_`. Letters, digits, `-` and `_`.
    pub instance: String,
    /// `spin`, `hybrid` or `event`.
    pub wait: WaitStrategy,
    /// Retired: the hard path is always the blackboard. Kept so that configurations written
    /// before (every run directory's config.toml says `transport = "blackboard"`) still load;
    /// validation refuses any other value, saying why. Never written.
    #[serde(skip_serializing)]
    pub transport: Option<String>,
    /// Blackboard: the command sources the plant reads (each has its own board; a handover
    /// can go only to one of these). At most 4.
    pub sources: Vec<u32>,
    /// How early the hybrid wait stops sleeping (µs).
    pub hybrid_margin_us: u64,
    /// This controller's command source id.
    pub source_id: u32,
    /// The source the plant applies at start.
    pub active_source: u32,
    /// Lockstep: how long the plant waits for a command before ending the run (s).
    pub lockstep_timeout_s: f64,
    /// How long the plant waits for a controller (and the launcher for every process) (s).
    pub startup_timeout_s: f64,
    /// A handover goes only to a source that has sent at least this many valid commands in a
    /// row (none refused, none more than `torqueloop_plant::sources::PRESENT_CYCLES` apart).
    pub handover_min_valid_cycles: u32,
    /// A handover is refused when |u_new − u_old| on its cycle exceeds this, per joint (N·m).
    pub handover_max_bump: [f64; 2],
}

impl Default for IpcSection {
    fn default() -> Self {
        Self {
            instance: "default".into(),
            wait: WaitStrategy::Hybrid,
            transport: None,
            sources: vec![1, 2, 3, 4],
            hybrid_margin_us: 200,
            source_id: 1,
            active_source: 1,
            lockstep_timeout_s: 5.0,
            startup_timeout_s: 10.0,
            // 0.5 s at 400 Hz.
            handover_min_valid_cycles: 200,
            // Real handovers bump by 1e-4 N·m at most (docs/benchmarks.md); the torque limits
            // are [150, 15] N·m.
            handover_max_bump: [5.0, 0.5],
        }
    }
}

/// The plant's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RunMode {
    /// Ts of wall time per cycle, real deadlines.
    Realtime,
    /// Simulated time: each cycle waits for its command.
    Lockstep,
}

/// `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSection {
    /// `realtime` or `lockstep`.
    pub mode: RunMode,
    /// The command deadline after the tick, as a fraction of the period.
    pub deadline_fraction: f64,
    /// Wake this much before the tick and spin to it, warming the ports (µs); 0 sleeps to the
    /// tick.
    pub spin_margin_us: u64,
    /// Before the loop, run the OS baseline: the plant's periodic wake-up alone, on its core,
    /// policy, priority and period (realtime only).
    pub baseline: bool,
    /// How long the baseline runs (s).
    pub baseline_s: f64,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            mode: RunMode::Realtime,
            deadline_fraction: 0.5,
            // Waking early and spinning to the tick, warming the ports on the way, takes the
            // VM's timer lateness and the cold-cache cost of the first send off the loop
            // (docs/benchmarks.md); it costs 8 % of a core at 400 Hz.
            spin_margin_us: 200,
            baseline: false,
            baseline_s: 10.0,
        }
    }
}

/// `[rt]`: −1 leaves a process unpinned, priority 0 leaves it SCHED_OTHER.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtSection {
    /// Core of the plant's loop.
    pub plant_core: i64,
    /// Core of the controller's loop.
    pub controller_core: i64,
    /// Core of the supervisor (never a loop core).
    pub supervisor_core: i64,
    /// SCHED_FIFO priority of the plant.
    pub plant_priority: i32,
    /// SCHED_FIFO priority of the controller.
    pub controller_priority: i32,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) in the loop processes.
    pub lock_memory: bool,
    /// Stack prefaulted at start-up (KiB).
    pub prefault_stack_kib: u64,
}

impl Default for RtSection {
    fn default() -> Self {
        Self {
            plant_core: -1,
            controller_core: -1,
            supervisor_core: -1,
            plant_priority: 0,
            controller_priority: 0,
            lock_memory: false,
            prefault_stack_kib: 256,
        }
    }
}

/// serde for `[f64; N]` with a const-generic N (serde implements arrays only up to 32 by
/// enumeration, not generically).
mod serde_arrays {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};
    use std::fmt;

    pub fn serialize<S: Serializer, const N: usize>(v: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[f64; N], D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = [f64; N];
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "an array of {N} numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; N], A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(A::Error::invalid_length(N + 1, &self));
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(N, V::<N>)
    }
}
