//! torqueloop's configuration: the TOML schema every process reads, `--set section.key=value`
//! overrides, validation with messages that name the key and the line, and the builders that
//! turn a configuration into the arm, the board, the trajectory and the control law.
//!
//! Every section has defaults (the paper's rig and the SPD+ preset), so a file needs to hold only
//! what differs; `configs/paper-*.toml` spell everything out.
//!
//! # Example
//!
//! ```
//! use torqueloop_config::Config;
//!
//! let cfg = Config::from_toml_str("[loop]\nduration_s = 2.0\n", "inline", &["controller.variant=spsd".into()]).unwrap();
//! assert_eq!(cfg.cycles(), 800);
//! assert_eq!(cfg.controller.variant.id(), "spsd");
//! let err = Config::from_toml_str("[board]\ndac_bits = 0\n", "inline", &[]).unwrap_err();
//! assert!(err.to_string().contains("inline:2: `board.dac_bits`"), "{err}");
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod limits;
mod overrides;
pub mod robot;
mod schema;
mod validate;

pub use schema::*;

use std::path::Path;
use torqueloop_board::{BoardConfig, VelocitySource};
use torqueloop_control::conditions::{self, ConditionReport, ConditionsRefused, PlantLimits};
use torqueloop_control::{LawSpec, SaturationSpec, SinusoidTrajectory};
use torqueloop_model::{Arm, CoulombFriction, ModelBounds, TwoLinkArm, Vector};

/// What is wrong with a configuration. Every message names the source, the key and, for keys
/// from a file, the line.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    // `why`, not `source`: the message holds it already, and a source would print it twice.
    #[error("cannot read config file {path}: {why}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        why: std::io::Error,
    },
    /// Malformed TOML, an unknown key or a value of the wrong type.
    #[error("{origin}: {message}")]
    Parse {
        /// File name, or `--set …`.
        origin: String,
        /// The parser's message (with line and column for files).
        message: String,
    },
    /// A `--set` argument that is not `section.key=value` or names no key.
    #[error("--set {arg}: {message}")]
    Override {
        /// The argument as given.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A value outside what is allowed.
    #[error("{origin}: `{key}` = {value} is out of range: {allowed}")]
    Range {
        /// `file:line`, or `--set` when the value came from the command line.
        origin: String,
        /// The dotted key.
        key: String,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

/// The largest configuration file read (1 MiB).
pub const MAX_CONFIG_BYTES: u64 = 1024 * 1024;

/// The largest |q(0)| (rad) and |q̇(0)| (rad/s) a run starts from: far past any arm, short of
/// the magnitudes that make plots and reports meaningless.
pub const MAX_INITIAL_STATE: f64 = 1000.0;

/// The loop's times, resolved once from the configuration, in ns: the hard paths, the
/// offline simulation, replay and the report all read these, never the f64 seconds, so every
/// one of them rounds alike.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// The sample period: `loop.period_s`, rounded to the ns.
    pub period_ns: u64,
    /// A cycle whose command comes later than this after its tick misses its deadline:
    /// `loop.period_s × plant.deadline_fraction`.
    pub deadline_ns: u64,
    /// How long a lockstep plant waits for a command: `ipc.lockstep_timeout_s`.
    pub lockstep_timeout_ns: u64,
    /// How long the plant waits for its peers before the loop: `ipc.startup_timeout_s`.
    pub startup_timeout_ns: u64,
    /// How long before the next sample a hybrid wait stops sleeping: `ipc.hybrid_margin_us`.
    pub hybrid_margin_ns: u64,
}

/// What one of the loop's hard threads asks of the OS, resolved once from `[rt]`: the core,
/// `SCHED_FIFO` priority, `mlockall` and stack prefault (`torqueloop_rt::RtRequest` is made
/// from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HardThread {
    /// The core to pin to (`None`: a negative `rt.*_core`, not pinned).
    pub core: Option<usize>,
    /// The `SCHED_FIFO` priority (`None`: priority 0, `SCHED_OTHER`).
    pub fifo_priority: Option<i32>,
    /// `rt.lock_memory`.
    pub lock_memory: bool,
    /// `rt.prefault_stack_kib`, in bytes.
    pub prefault_stack_bytes: usize,
}

impl Config {
    /// The plant's hard thread: `rt.plant_core`, `rt.plant_priority`.
    pub fn plant_thread(&self) -> HardThread {
        self.hard_thread(self.rt.plant_core, self.rt.plant_priority)
    }

    /// A controller's hard thread on `core` (its role may move it off `rt.controller_core`),
    /// at `rt.controller_priority`.
    pub fn controller_thread(&self, core: i64) -> HardThread {
        self.hard_thread(core, self.rt.controller_priority)
    }

    fn hard_thread(&self, core: i64, priority: i32) -> HardThread {
        HardThread {
            core: usize::try_from(core).ok(),
            fifo_priority: (priority > 0).then_some(priority),
            lock_memory: self.rt.lock_memory,
            prefault_stack_bytes: usize::try_from(self.rt.prefault_stack_kib.saturating_mul(1024))
                .unwrap_or(usize::MAX),
        }
    }

    /// Reads `path`, applies `overrides` (`section.key=value`, in order) and validates.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let read = |why| ConfigError::Read {
            path: path.display().to_string(),
            why,
        };
        // Read with a bound: `--config /dev/zero` (or a FIFO, or a huge file) is refused, not
        // read for ever.
        use std::io::Read as _;
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_CONFIG_BYTES + 1).read_to_end(&mut bytes))
            .map_err(read)?;
        if bytes.len() as u64 > MAX_CONFIG_BYTES {
            return Err(read(std::io::Error::other(format!(
                "larger than {} KiB: not a torqueloop configuration (configs/*.toml are a few KiB)",
                MAX_CONFIG_BYTES / 1024
            ))));
        }
        let src = String::from_utf8(bytes)
            .map_err(|e| read(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?;
        let mut cfg = Self::from_toml_str(&src, &path.display().to_string(), overrides)?;
        // A `[robot]` URDF is named relative to the file that names it (a preset beside its
        // URDF); the configuration handed on carries it absolute.
        if let Some(robot) = &mut cfg.robot {
            if robot.urdf.is_relative() {
                let dir = path.parent().unwrap_or(Path::new("."));
                robot.urdf = dir.join(&robot.urdf);
            }
        }
        Ok(cfg)
    }

    /// `path` if given, else the built-in default; `overrides` applied either way. What every
    /// binary's `--config FILE [--set k=v]...` means.
    pub fn load_or_builtin(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p, overrides),
            None => Self::builtin(overrides),
        }
    }

    /// The configuration a swap to `variant` runs with: this one, with Table I's
    /// `[controller]` for `variant`, then `overrides` (which may only touch `controller.*`),
    /// validated like a file.
    pub fn for_swap(&self, variant: VariantId, overrides: &[String]) -> Result<Self, ConfigError> {
        if let Some(bad) = overrides
            .iter()
            .find(|o| !o.trim_start().starts_with("controller."))
        {
            return Err(ConfigError::Override {
                arg: bad.clone(),
                message: "a swap changes the law only: its overrides are controller.* keys".into(),
            });
        }
        let mut base = self.clone();
        base.controller = ControllerSection::preset(variant);
        base.swap.clear();
        let text = base.to_toml().map_err(|e| ConfigError::Parse {
            origin: "swap".into(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, "swap request", overrides)
    }

    /// This configuration on the arm of `urdf` (ending at `tip`): `--robot URDF [--tip LINK]`.
    /// A `[robot]` section already there keeps its other keys; the result is validated as a
    /// file is.
    pub fn with_robot(mut self, urdf: &Path, tip: Option<String>) -> Result<Self, ConfigError> {
        // Absolute, so that the configuration handed on names the same file.
        let urdf = std::path::absolute(urdf).unwrap_or_else(|_| urdf.to_path_buf());
        match &mut self.robot {
            Some(robot) => {
                robot.urdf = urdf;
                robot.tip = tip.or(robot.tip.take());
            }
            None => self.robot = Some(robot::RobotSection::of(urdf, tip)),
        }
        validate::validate(&self, "", "--robot", &[])?;
        Ok(self)
    }

    /// The built-in default (the SPD+ preset on the paper's rig) with `overrides` applied.
    pub fn builtin(overrides: &[String]) -> Result<Self, ConfigError> {
        Self::from_toml_str("", "built-in default", overrides)
    }

    /// Parses `src` (named `origin` in messages), applies `overrides` and validates.
    pub fn from_toml_str(
        src: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let base: Config = toml::from_str(src).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        let (config, overridden) = overrides::apply(base, overrides)?;
        validate::validate(&config, src, origin, &overridden)?;
        Ok(config)
    }

    /// The whole configuration as TOML (what a run records beside its results, and what the
    /// launcher hands its children).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// The loop's times in ns, resolved once (see [`Timing`]).
    pub fn timing(&self) -> Timing {
        Timing {
            period_ns: (self.r#loop.period_s * 1e9).round() as u64,
            deadline_ns: (self.r#loop.period_s * self.plant.deadline_fraction * 1e9) as u64,
            lockstep_timeout_ns: (self.ipc.lockstep_timeout_s * 1e9) as u64,
            startup_timeout_ns: (self.ipc.startup_timeout_s * 1e9) as u64,
            hybrid_margin_ns: self.ipc.hybrid_margin_us.saturating_mul(1000),
        }
    }

    /// The cores the loop's two hard threads are pinned to (`rt.plant_core`,
    /// `rt.controller_core`; negative: not pinned), which every helper keeps off.
    pub fn loop_cores(&self) -> [i64; 2] {
        [self.rt.plant_core, self.rt.controller_core]
    }

    /// Control instants in one run: round(duration / period); `u64::MAX` for
    /// `loop.duration_s = 0` (run until stopped). Never a size to allocate by.
    pub fn cycles(&self) -> u64 {
        if self.runs_until_stopped() {
            return u64::MAX;
        }
        limits::cycles_in(self.r#loop.duration_s, self.r#loop.period_s)
    }

    /// `loop.duration_s = 0`: the run ends only when it is stopped.
    pub fn runs_until_stopped(&self) -> bool {
        self.r#loop.duration_s == 0.0
    }

    /// How far ahead of the loop's seq a swap or handover may be scheduled, in cycles at the
    /// configured period ([`limits::MAX_SCHEDULE_AHEAD_S`]).
    pub fn max_schedule_ahead_cycles(&self) -> u64 {
        limits::max_schedule_ahead_cycles(self.r#loop.period_s)
    }

    /// The longest handover window, in cycles at the configured period
    /// ([`limits::MAX_WINDOW_S`]).
    pub fn max_window_cycles(&self) -> u32 {
        limits::max_window_cycles(self.r#loop.period_s)
    }

    /// The arm the plant emulates.
    pub fn robot(&self) -> TwoLinkArm {
        TwoLinkArm::new(Vector::<7>::from(self.arm.theta))
    }

    /// The arm with its initial state, integrator and Coulomb friction.
    pub fn arm(&self) -> Arm<TwoLinkArm, 2, 7> {
        Arm::new(
            self.robot(),
            Vector::<2>::from(self.arm.q0),
            Vector::<2>::from(self.arm.dq0),
            self.arm.substeps,
        )
        .with_coulomb(CoulombFriction {
            level: Vector::<2>::from(self.arm.coulomb),
            velocity_scale: self.arm.coulomb_velocity_scale,
        })
    }

    /// The board settings.
    pub fn board(&self) -> BoardConfig<2> {
        let b = &self.board;
        BoardConfig {
            torque_limit: Vector::<2>::from(b.torque_limit),
            full_scale_volts: b.full_scale_volts,
            dac_bits: b.dac_bits,
            encoder_counts_per_rev: b.encoder_counts_per_rev,
            velocity: match b.velocity {
                VelocityMode::Exact => VelocitySource::Exact,
                VelocityMode::Difference => VelocitySource::BackwardDifference,
            },
            ideal: b.ideal,
        }
    }

    /// The desired trajectory.
    pub fn trajectory(&self) -> SinusoidTrajectory<2> {
        let t = &self.trajectory;
        SinusoidTrajectory {
            offset: Vector::<2>::from(t.offset),
            amplitude: Vector::<2>::from(t.amplitude),
            phase: Vector::<2>::from(t.phase),
            omega: t.omega,
        }
    }

    /// The law's parameters.
    pub fn law_spec(&self) -> LawSpec<2, 7> {
        self.controller.law_spec()
    }

    /// The plant's bounds as the conditions checker needs them: `[bounds]` for Properties 1–4,
    /// the arm's θ, the board's T and the trajectory's Bdv, Bda.
    pub fn plant_limits(&self) -> PlantLimits<2, 7> {
        let b = &self.bounds;
        PlantLimits {
            model: ModelBounds {
                mu_min: b.mu_min,
                mu_max: b.mu_max,
                k_c: b.k_c,
                f_min: b.f_min,
                f_max: b.f_max,
                gravity: Vector::<2>::from(b.gravity),
            },
            ..PlantLimits::of(
                &self.robot(),
                Vector::<2>::from(self.board.torque_limit),
                self.trajectory().motion_bounds(),
            )
        }
    }

    /// Checks the configured law against the paper's conditions: `Err` names every failed
    /// inequality; `Ok` carries the report, whose warnings (11) the caller should show.
    pub fn check_conditions(&self) -> Result<ConditionReport<2>, ConditionsRefused> {
        conditions::check(&self.law_spec(), &self.plant_limits()).into_result()
    }
}

impl ControllerSection {
    /// The law's parameters as the control crate takes them.
    pub fn law_spec(&self) -> LawSpec<2, 7> {
        fn sat<const N: usize>(s: &SaturationSection<N>) -> SaturationSpec<N> {
            SaturationSpec {
                kind: s.kind.into(),
                bound: Vector::<N>::from(s.bound),
                linear_ratio: s.linear_ratio,
            }
        }
        LawSpec {
            variant: self.variant.into(),
            kp: Vector::<2>::from(self.kp),
            kd: Vector::<2>::from(self.kd),
            epsilon: self.epsilon,
            gamma: Vector::<7>::from(self.gamma),
            sat_p: sat(&self.sat_p),
            sat_d: sat(&self.sat_d),
            sat_0: sat(&self.sat_0),
            sat_a: sat(&self.sat_a),
            phi0: Vector::<7>::from(self.phi0),
            lambda_p: Vector::<2>::from(self.de99.lambda_p),
            lambda_d: Vector::<2>::from(self.de99.lambda_d),
            theta_min: Vector::<7>::from(self.de99.theta_min),
            theta_max: Vector::<7>::from(self.de99.theta_max),
            theta_hat0: Vector::<7>::from(self.de99.theta_hat0),
        }
    }

    /// The Table I section for `variant`.
    pub fn preset(variant: VariantId) -> Self {
        let spec = torqueloop_control::presets::paper(variant.into());
        fn sat<const N: usize>(s: &SaturationSpec<N>) -> SaturationSection<N> {
            let mut bound = [0.0; N];
            bound.copy_from_slice(s.bound.as_slice());
            SaturationSection {
                kind: s.kind.into(),
                bound,
                linear_ratio: s.linear_ratio,
            }
        }
        fn arr<const N: usize>(v: &Vector<N>) -> [f64; N] {
            let mut a = [0.0; N];
            a.copy_from_slice(v.as_slice());
            a
        }
        Self {
            variant,
            kp: arr(&spec.kp),
            kd: arr(&spec.kd),
            epsilon: spec.epsilon,
            gamma: arr(&spec.gamma),
            phi0: arr(&spec.phi0),
            sat_p: sat(&spec.sat_p),
            sat_d: sat(&spec.sat_d),
            sat_0: sat(&spec.sat_0),
            sat_a: sat(&spec.sat_a),
            de99: De99Section {
                lambda_p: arr(&spec.lambda_p),
                lambda_d: arr(&spec.lambda_d),
                theta_min: arr(&spec.theta_min),
                theta_max: arr(&spec.theta_max),
                theta_hat0: arr(&spec.theta_hat0),
            },
        }
    }
}

#[cfg(test)]
mod timing_tests {
    use super::*;

    #[test]
    fn the_loop_times_are_the_configured_seconds_in_ns_rounded_once() {
        let cfg = Config::default();
        assert_eq!(
            cfg.timing(),
            Timing {
                period_ns: 2_500_000,
                deadline_ns: 1_250_000,
                lockstep_timeout_ns: 5_000_000_000,
                startup_timeout_ns: 10_000_000_000,
                hybrid_margin_ns: 200_000,
            }
        );
        assert_eq!(
            cfg.loop_cores(),
            [cfg.rt.plant_core, cfg.rt.controller_core]
        );
        // A period that is not a whole number of ns rounds to the nearest, as the recorder's
        // log times and the report's expected ticks always did.
        let mut odd = Config::default();
        odd.r#loop.period_s = 1.0 / 3000.0;
        assert_eq!(odd.timing().period_ns, 333_333);
        odd.r#loop.period_s = 2.0 / 3000.0;
        assert_eq!(odd.timing().period_ns, 666_667);
    }
}
