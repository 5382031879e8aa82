//! `torqueloop tune --robot URDF [--tip LINK] --variant V [--json]`: gains for which every
//! inequality of the variant holds for that arm, its torque limits and a desired trajectory
//! (`torqueloop_control::tune` has the rules), each inequality printed with its margin; or the
//! inequalities that cannot be met, by how much, and what would meet them (exit 1).

use anyhow::{bail, Context};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;
use torqueloop_control::conditions::{Check, Relation, Severity};
use torqueloop_control::tune::{rehearse, tune, TuneOptions, Tuned};
use torqueloop_control::{SaturationSpec, SinusoidTrajectory, Variant};
use torqueloop_model::chain::JointKind;
use torqueloop_model::Vector;
use torqueloop_robot::{Problem, UrdfArm};

/// `torqueloop tune` arguments.
#[derive(Debug, Clone, Args)]
pub struct TuneArgs {
    /// The arm's URDF.
    #[arg(
        long,
        value_name = "URDF",
        required_unless_present = "preset",
        conflicts_with = "preset"
    )]
    pub robot: Option<PathBuf>,
    /// A file with a `[robot]` section (a shipped arm's `robots/<arm>/preset.toml`): its URDF,
    /// tip, torque limits, damping and trajectory, each overridden by the flag of its name
    /// (not with --robot: the preset's limits and trajectory are its own URDF's).
    #[arg(long, value_name = "FILE")]
    pub preset: Option<PathBuf>,
    /// The link the chain ends at (needed when the URDF's tree branches).
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// The law: spsd, spd, spdhc, spsd-exact, spd-exact, spdhc-exact or de99.
    #[arg(long, value_name = "V")]
    pub variant: String,
    /// T_i, one per joint base to tip (N·m, or N for a prismatic joint); the URDF's effort
    /// limits when left out.
    #[arg(
        long,
        value_name = "T1,T2,…",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub torque_limit: Option<Vec<f64>>,
    /// The desired trajectory qd_i(t) = o_i + a_i sin(ω t + ψ_i): its amplitudes a_i (rad or m),
    /// one per joint, or one for every joint (then at most 40 % of each joint's half range);
    /// 0.3 when neither this nor a preset gives it.
    #[arg(
        long,
        value_name = "A | A1,A2,…",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub amplitude: Option<Vec<f64>>,
    /// Its offsets o_i, one per joint; the middle of each joint's limits (0 without limits)
    /// when left out.
    #[arg(
        long,
        value_name = "O1,O2,…",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub offset: Option<Vec<f64>>,
    /// Its phases ψ_i (rad), one per joint; 0 on odd joints and π/2 on even ones (as eq. 30)
    /// when left out.
    #[arg(
        long,
        value_name = "P1,P2,…",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub phase: Option<Vec<f64>>,
    /// ω of the desired trajectory (rad/s); 1 when neither this nor a preset gives it.
    #[arg(long, value_name = "RAD_PER_S")]
    pub omega: Option<f64>,
    /// Viscous friction F_ii (N·m·s/rad), one per joint or one for all, in place of the URDF's
    /// `<dynamics damping>`: what the real arm has (Assumption 2 needs it in every joint).
    #[arg(
        long,
        value_name = "F | F1,F2,…",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub damping: Option<Vec<f64>>,
    /// ρ: how far above the URDF's |θ_j| the estimate may go (Ma_j = (1 + ρ)|θ_j| + δ);
    /// 0.25 when neither this nor a preset's `[tune]` gives it.
    #[arg(long, value_name = "RHO")]
    pub uncertainty: Option<f64>,
    /// The linear region's bandwidth ω_n (rad/s), lowered per joint where the loop's period
    /// cannot carry it; 20 when neither this nor a preset gives it.
    #[arg(long, value_name = "RAD_PER_S")]
    pub bandwidth: Option<f64>,
    /// The linear region's damping ratio ζ; 0.7 when neither this nor a preset gives it.
    #[arg(long, value_name = "ZETA")]
    pub damping_ratio: Option<f64>,
    /// The share of each joint's torque budget the saturation bounds take (the rest is margin).
    #[arg(long, default_value_t = 0.9, value_name = "H")]
    pub headroom: f64,
    /// Γ_j = γ · Ma_j (1/s); 0.05 when neither this nor a preset gives it.
    #[arg(long, value_name = "GAMMA")]
    pub adaptation: Option<f64>,
    /// The loop's period Ts (s).
    #[arg(long, default_value_t = 0.0025, value_name = "S")]
    pub period: f64,
    /// Also rehearse the gains for this many seconds against the arm's model alone (RK4 in at
    /// least four sub-steps, more for a stiff joint; u clipped to ±T; starting at rest 0.2 rad
    /// short of qd(0)): the largest |u_i|/T_i and the RMS error over the first and the last
    /// second. Not a run: no board, no delays.
    #[arg(long, value_name = "SECONDS")]
    pub rehearse: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The amplitude when neither the flag nor a preset gives one (rad or m, every joint).
const DEFAULT_AMPLITUDE: f64 = 0.3;
/// ω when neither the flag nor a preset gives one (rad/s).
const DEFAULT_OMEGA: f64 = 1.0;

impl TuneArgs {
    /// These arguments with the preset's `[robot]` section (if one is named) filling in what
    /// the flags leave out, and the defaults what both leave out.
    fn with_preset(&self) -> anyhow::Result<Self> {
        let mut args = self.clone();
        if let Some(path) = &self.preset {
            let preset = torqueloop_config::robot::Preset::load(path)?;
            let (robot, knobs) = (preset.robot, preset.tune);
            args.uncertainty = args.uncertainty.or(knobs.uncertainty);
            args.bandwidth = args.bandwidth.or(knobs.bandwidth);
            args.damping_ratio = args.damping_ratio.or(knobs.damping_ratio);
            args.adaptation = args.adaptation.or(knobs.adaptation);
            args.robot = args.robot.or(Some(robot.urdf));
            args.tip = args.tip.or(robot.tip);
            args.torque_limit = args.torque_limit.or(robot.torque_limit);
            args.damping = args.damping.or(robot.damping);
            args.amplitude = args.amplitude.or(robot.trajectory.amplitude);
            args.offset = args.offset.or(robot.trajectory.offset);
            args.phase = args.phase.or(robot.trajectory.phase);
            args.omega = args.omega.or(robot.trajectory.omega);
        }
        args.amplitude = args.amplitude.or(Some(vec![DEFAULT_AMPLITUDE]));
        args.omega = args.omega.or(Some(DEFAULT_OMEGA));
        let defaults = TuneOptions::default();
        args.uncertainty = args.uncertainty.or(Some(defaults.uncertainty));
        args.bandwidth = args.bandwidth.or(Some(defaults.bandwidth));
        args.damping_ratio = args.damping_ratio.or(Some(defaults.damping_ratio));
        args.adaptation = args.adaptation.or(Some(defaults.adaptation));
        if args.robot.is_none() {
            bail!("no arm to tune: give --robot URDF or --preset FILE");
        }
        Ok(args)
    }

    /// The URDF (after [`TuneArgs::with_preset`]).
    fn robot(&self) -> &PathBuf {
        self.robot.as_ref().expect("resolved by with_preset")
    }

    /// The amplitudes (after [`TuneArgs::with_preset`]).
    fn amplitude(&self) -> &[f64] {
        self.amplitude.as_deref().expect("resolved by with_preset")
    }

    /// ω (after [`TuneArgs::with_preset`]).
    fn omega(&self) -> f64 {
        self.omega.expect("resolved by with_preset")
    }

    /// ρ (after [`TuneArgs::with_preset`]).
    fn uncertainty(&self) -> f64 {
        self.uncertainty.expect("resolved by with_preset")
    }

    /// ω_n (after [`TuneArgs::with_preset`]).
    fn bandwidth(&self) -> f64 {
        self.bandwidth.expect("resolved by with_preset")
    }

    /// ζ (after [`TuneArgs::with_preset`]).
    fn damping_ratio(&self) -> f64 {
        self.damping_ratio.expect("resolved by with_preset")
    }

    /// γ (after [`TuneArgs::with_preset`]).
    fn adaptation(&self) -> f64 {
        self.adaptation.expect("resolved by with_preset")
    }
}

#[derive(Debug, Serialize)]
struct RehearsalOut {
    seconds: f64,
    cycles: u64,
    peak_torque_ratio: f64,
    rms_error_first_second: f64,
    rms_error_last_second: f64,
    /// When the integrated arm stopped being finite, if it did.
    diverged_at_s: Option<f64>,
    /// RK4 sub-steps a period.
    substeps: u32,
}

#[derive(Debug, Serialize)]
struct SaturationOut {
    kind: &'static str,
    bound: Vec<f64>,
    linear_ratio: f64,
}

fn saturation<const K: usize>(s: &SaturationSpec<K>) -> SaturationOut {
    SaturationOut {
        kind: s.kind.id(),
        bound: s.bound.iter().copied().collect(),
        linear_ratio: s.linear_ratio,
    }
}

#[derive(Debug, Serialize)]
struct GainsOut {
    kp: Vec<f64>,
    kd: Vec<f64>,
    epsilon: f64,
    gamma: Vec<f64>,
    phi0: Vec<f64>,
    sat_p: SaturationOut,
    sat_d: SaturationOut,
    sat_0: SaturationOut,
    sat_a: SaturationOut,
    de99: De99Out,
}

#[derive(Debug, Serialize)]
struct De99Out {
    lambda_p: Vec<f64>,
    lambda_d: Vec<f64>,
    theta_min: Vec<f64>,
    theta_max: Vec<f64>,
    theta_hat0: Vec<f64>,
}

#[derive(Debug, Serialize)]
struct TrajectoryOut {
    offset: Vec<f64>,
    amplitude: Vec<f64>,
    phase: Vec<f64>,
    omega: f64,
    /// Bdv and Bda of Assumption 2.
    velocity_bound: f64,
    acceleration_bound: f64,
}

#[derive(Debug, Serialize)]
struct BoundsOut {
    mu_min: f64,
    mu_max: f64,
    k_c: f64,
    f_min: f64,
    f_max: f64,
    gravity: Vec<f64>,
}

#[derive(Debug, Serialize)]
struct CheckOut {
    id: &'static str,
    text: String,
    lhs: Option<f64>,
    rhs: Option<f64>,
    relation: &'static str,
    holds: bool,
    severity: &'static str,
    margin: Option<f64>,
    /// What would meet a failed inequality that no gain can.
    #[serde(skip_serializing_if = "Option::is_none")]
    remedy: Option<String>,
}

#[derive(Debug, Serialize)]
struct TuneOut {
    robot: String,
    urdf: PathBuf,
    tip: String,
    dof: usize,
    joints: Vec<String>,
    variant: &'static str,
    /// Whether every condition that refuses a law holds.
    accepted: bool,
    torque_limit: Vec<f64>,
    trajectory: TrajectoryOut,
    gains: GainsOut,
    /// ω_n per joint, after the period's caps.
    bandwidth: Vec<f64>,
    /// The smallest effective inertia 1 / (H⁻¹)_ii along the trajectory.
    effective_inertia_min: Vec<f64>,
    /// The largest H_ii along it.
    joint_inertia_max: Vec<f64>,
    bounds: BoundsOut,
    checks: Vec<CheckOut>,
    /// BΘa_g (bounded adaptive laws).
    gravity_compensation_bound: Option<Vec<f64>>,
    /// BΘa_D, B_D or De99's compensation bound.
    compensation_bound: Option<Vec<f64>>,
    /// εM of (11).
    epsilon_max: Option<f64>,
    /// `--rehearse`'s outcome.
    #[serde(skip_serializing_if = "Option::is_none")]
    rehearsal: Option<RehearsalOut>,
    /// Why `--rehearse` could not run.
    #[serde(skip_serializing_if = "Option::is_none")]
    rehearsal_error: Option<String>,
}

fn list<const K: usize>(v: &Vector<K>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// What would meet a failed check that is not the gains' to meet.
fn remedy<const N: usize, const P: usize>(check: &Check, tuned: &Tuned<N, P>) -> Option<String> {
    let m = &tuned.plant.model;
    let bdv = tuned.plant.motion.velocity;
    match check.id {
        "A1" => Some(
            "the arm's gravity torque can exceed this joint's limit: raise its torque limit above \
             Bg_i (--torque-limit)"
                .to_owned(),
        ),
        "A2" => Some(format!(
            "needs viscous friction fm > kC·Bdv = {:.4} N·m·s/rad in every joint (--damping, or \
             <dynamics damping> in the URDF; fm is {}), or a trajectory with Bdv < fm/kC = {:.4} \
             rad/s (lower --omega or --amplitude)",
            m.k_c * bdv,
            m.f_min,
            m.f_min / m.k_c
        )),
        "16b" => Some(
            "the estimate bounds' gravity exceeds the limit: lower --uncertainty or raise the torque \
             limit"
                .to_owned(),
        ),
        "16c" | "De99" => Some(
            "compensating this trajectory within the estimate bounds needs more than the limit: \
             lower --omega or --amplitude, lower --uncertainty, or raise the torque limit"
                .to_owned(),
        ),
        _ => None,
    }
}

fn check_out<const N: usize, const P: usize>(c: &Check, tuned: &Tuned<N, P>) -> CheckOut {
    CheckOut {
        id: c.id,
        text: c.text.clone(),
        lhs: c.lhs,
        rhs: c.rhs,
        relation: match c.relation {
            Relation::Less => "<",
            Relation::LessEq => "<=",
        },
        holds: c.holds,
        severity: match c.severity {
            Severity::Refuse => "refuse",
            Severity::Warn => "warn",
        },
        margin: c.margin(),
        remedy: if c.holds { None } else { remedy(c, tuned) },
    }
}

/// One value per joint of `flag`, or one for all of them when `one_for_all`.
fn per_joint(
    flag: &str,
    values: &[f64],
    arm: &UrdfArm,
    one_for_all: bool,
) -> anyhow::Result<Vec<f64>> {
    if let Some(x) = values.iter().find(|x| !x.is_finite()) {
        bail!("{flag} {x}: give finite numbers");
    }
    match values.len() {
        1 if one_for_all => Ok(vec![values[0]; arm.dof()]),
        n if n == arm.dof() => Ok(values.to_vec()),
        n => bail!(
            "{flag}: {n} value{} for an arm of {} joints ({}); give one per joint{}",
            if n == 1 { "" } else { "s" },
            arm.dof(),
            arm.joint_names().join(", "),
            if one_for_all { ", or one for all" } else { "" }
        ),
    }
}

/// The desired trajectory of `--amplitude`, `--offset`, `--phase` and `--omega`; it must stay
/// within every joint's limits.
fn trajectory<const N: usize>(
    arm: &UrdfArm,
    args: &TuneArgs,
) -> anyhow::Result<SinusoidTrajectory<N>> {
    let amplitude = per_joint("--amplitude", args.amplitude(), arm, true)?;
    let clip = args.amplitude().len() == 1;
    let offset = match &args.offset {
        Some(o) => per_joint("--offset", o, arm, false)?,
        None => arm
            .joints
            .iter()
            .map(|j| {
                if j.lower.is_finite() && j.upper.is_finite() {
                    0.5 * (j.lower + j.upper)
                } else {
                    0.0
                }
            })
            .collect(),
    };
    let phase = match &args.phase {
        Some(p) => per_joint("--phase", p, arm, false)?,
        None => (0..arm.dof())
            .map(|i| {
                if i % 2 == 1 {
                    std::f64::consts::FRAC_PI_2
                } else {
                    0.0
                }
            })
            .collect(),
    };
    let mut t = SinusoidTrajectory::<N> {
        offset: Vector::<N>::from_fn(|i, _| offset[i]),
        amplitude: Vector::<N>::zeros(),
        phase: Vector::<N>::from_fn(|i, _| phase[i]),
        omega: args.omega(),
    };
    for (i, j) in arm.joints.iter().enumerate() {
        let a = amplitude[i];
        if !(0.0..=10.0).contains(&a) {
            bail!(
                "--amplitude {}: give amplitudes from 0 to 10 rad or m (a sign is a phase: --phase)",
                shown(a)
            );
        }
        t.amplitude[i] = if clip && j.lower.is_finite() && j.upper.is_finite() {
            a.min(0.2 * (j.upper - j.lower))
        } else {
            a
        };
        let (lo, hi) = (t.offset[i] - t.amplitude[i], t.offset[i] + t.amplitude[i]);
        if lo < j.lower || hi > j.upper {
            bail!(
                "joint '{}': the desired trajectory spans [{lo:.4}, {hi:.4}], outside its limits \
                 [{}, {}]; give it a smaller --amplitude or another --offset",
                j.name,
                j.lower,
                j.upper
            );
        }
    }
    Ok(t)
}

fn tuned_out<const N: usize, const P: usize>(
    args: &TuneArgs,
    arm: &UrdfArm,
    variant: Variant,
    limits: &[f64],
    options: &TuneOptions,
) -> anyhow::Result<TuneOut> {
    let robot = arm.robot::<N, P>()?;
    let torque_limit = Vector::<N>::from_fn(|i, _| limits[i]);
    let trajectory = trajectory::<N>(arm, args)?;
    let tuned = tune(variant, &robot, torque_limit, &trajectory, options);
    let mut rehearsal_error = None;
    let rehearsal = match args.rehearse {
        Some(seconds) => match rehearse(
            &tuned.spec,
            robot,
            torque_limit,
            &trajectory,
            seconds,
            options.period_s,
        ) {
            Ok(r) => Some(RehearsalOut {
                seconds,
                cycles: r.cycles,
                peak_torque_ratio: r.peak_torque_ratio,
                rms_error_first_second: r.rms_error_first_second,
                rms_error_last_second: r.rms_error_last_second,
                diverged_at_s: r.diverged_at_s,
                substeps: r.substeps,
            }),
            Err(e) => {
                rehearsal_error = Some(format!("the proposed gains do not make a law: {e}"));
                None
            }
        },
        None => None,
    };
    let s = &tuned.spec;
    let motion = trajectory.motion_bounds();
    let m = &tuned.plant.model;
    Ok(TuneOut {
        robot: arm.name.clone(),
        urdf: args.robot().clone(),
        tip: arm.tip.clone(),
        dof: N,
        joints: arm.joint_names(),
        variant: variant.id(),
        accepted: tuned.report.accepted(),
        torque_limit: limits.to_vec(),
        trajectory: TrajectoryOut {
            offset: list(&trajectory.offset),
            amplitude: list(&trajectory.amplitude),
            phase: list(&trajectory.phase),
            omega: trajectory.omega,
            velocity_bound: motion.velocity,
            acceleration_bound: motion.acceleration,
        },
        gains: GainsOut {
            kp: list(&s.kp),
            kd: list(&s.kd),
            epsilon: s.epsilon,
            gamma: list(&s.gamma),
            phi0: list(&s.phi0),
            sat_p: saturation(&s.sat_p),
            sat_d: saturation(&s.sat_d),
            sat_0: saturation(&s.sat_0),
            sat_a: saturation(&s.sat_a),
            de99: De99Out {
                lambda_p: list(&s.lambda_p),
                lambda_d: list(&s.lambda_d),
                theta_min: list(&s.theta_min),
                theta_max: list(&s.theta_max),
                theta_hat0: list(&s.theta_hat0),
            },
        },
        bandwidth: list(&tuned.bandwidth),
        effective_inertia_min: list(&tuned.joint_inertia[0]),
        joint_inertia_max: list(&tuned.joint_inertia[1]),
        bounds: BoundsOut {
            mu_min: m.mu_min,
            mu_max: m.mu_max,
            k_c: m.k_c,
            f_min: m.f_min,
            f_max: m.f_max,
            gravity: list(&m.gravity),
        },
        checks: tuned
            .report
            .checks
            .iter()
            .map(|c| check_out(c, &tuned))
            .collect(),
        gravity_compensation_bound: tuned.report.b_g.as_ref().map(list),
        compensation_bound: tuned.report.b_d.as_ref().map(list),
        epsilon_max: tuned.report.epsilon_max,
        rehearsal,
        rehearsal_error,
    })
}

/// A number as a person types it: plain, or in exponent form when very large or small.
fn shown(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn validate(args: &TuneArgs) -> anyhow::Result<TuneOptions> {
    // (flag, value, largest accepted, unit): beyond these no arm or loop makes sense, and the
    // figures would overflow into meaningless output.
    let ranges = [
        ("--omega", args.omega(), 1e3, "rad/s"),
        ("--bandwidth", args.bandwidth(), 1e4, "rad/s"),
        ("--damping-ratio", args.damping_ratio(), 10.0, ""),
        ("--adaptation", args.adaptation(), 1e6, "1/s"),
        ("--period", args.period, 1.0, "s"),
        (
            "--rehearse",
            args.rehearse.unwrap_or(1.0),
            3600.0,
            "s of simulated time",
        ),
    ];
    for (flag, value, most, unit) in ranges {
        if !(value.is_finite() && value > 0.0 && value <= most) {
            bail!(
                "{flag} {}: give a positive number, at most {most} {unit}",
                shown(value)
            );
        }
    }
    if args.period < 1e-5 {
        bail!(
            "--period {}: at least 1e-5 s (a 100 kHz loop)",
            shown(args.period)
        );
    }
    // sa's linear region is 0.9 Ma: θ must be inside it, so ρ > 1/0.9 − 1.
    if !(args.uncertainty().is_finite() && args.uncertainty() > 0.12 && args.uncertainty() <= 10.0)
    {
        bail!(
            "--uncertainty {}: give ρ > 0.12 (so that θ lies in sa's linear region, 0.9 Ma) and at most 10",
            shown(args.uncertainty())
        );
    }
    if let Some(t) = args
        .torque_limit
        .iter()
        .flatten()
        .find(|t| t.is_finite() && **t > 1e6)
    {
        bail!("--torque-limit {}: at most 1e6 N·m (or N)", shown(*t));
    }
    if !(args.headroom.is_finite() && args.headroom > 0.0 && args.headroom < 1.0) {
        bail!("--headroom {}: give a share between 0 and 1", args.headroom);
    }
    Ok(TuneOptions {
        uncertainty: args.uncertainty(),
        bandwidth: args.bandwidth(),
        damping_ratio: args.damping_ratio(),
        headroom: args.headroom,
        adaptation: args.adaptation(),
        period_s: args.period,
    })
}

/// Runs `torqueloop tune`: exit 0 when the proposed gains pass every condition, 1 when some
/// condition cannot be met (named, with its shortfall), 2 for bad input.
pub fn run(given: &TuneArgs) -> anyhow::Result<ExitCode> {
    let args = &given.with_preset()?;
    let variant = Variant::from_id(&args.variant)?;
    let options = validate(args)?;
    let mut arm = torqueloop_robot::load(args.robot(), args.tip.as_deref())?;
    if let Some(damping) = &args.damping {
        let damping = per_joint("--damping", damping, &arm, true)?;
        arm.set_damping(&damping)
            .map_err(|e| anyhow::anyhow!("--damping: {e}"))?;
    }
    let limits = match arm.torque_limits(args.torque_limit.as_deref()) {
        Ok(limits) => limits,
        // Here the limits can also be given on the command line.
        Err(Problem::MissingEffort(joint)) => bail!(
            "{}: joint '{joint}' has no effort limit (its <limit effort> is missing, zero or \
             infinite); give it one in the URDF, or every joint's with --torque-limit T1,T2,…",
            args.robot().display()
        ),
        Err(e) => return Err(e).with_context(|| format!("{}", args.robot().display())),
    };
    if let Some(j) = arm.joints.iter().find(|j| j.kind == JointKind::Prismatic) {
        if !(j.lower.is_finite() && j.upper.is_finite()) {
            bail!(
                "{}: joint '{}' is prismatic without finite limits: no trajectory offset and no \
                 gravity bound; give it <limit lower upper>",
                args.robot().display(),
                j.name
            );
        }
    }
    let out =
        torqueloop_robot::with_dof!(arm.dof(), tuned_out(args, &arm, variant, &limits, &options))
            .context("the arm has more joints than torqueloop models")??;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&out);
    }
    // A rehearsal that could not run or diverged fails the tuning as a refused condition does.
    let rehearsed = out.rehearsal_error.is_none()
        && out
            .rehearsal
            .as_ref()
            .is_none_or(|r| r.diverged_at_s.is_none());
    Ok(if out.accepted && rehearsed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn joined(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    parts.join(", ")
}

fn print_text(out: &TuneOut) {
    println!(
        "{} ({} joints: {}), {}",
        out.robot,
        out.dof,
        out.joints.join(", "),
        Variant::from_id(out.variant)
            .map(|v| v.title())
            .unwrap_or(out.variant)
    );
    println!("  torque limits T: {}", joined(&out.torque_limit));
    let t = &out.trajectory;
    println!(
        "  trajectory qd_i = o_i + a_i sin({} t + ψ_i): o = ({}), a = ({}); Bdv {:.4}, Bda {:.4}",
        t.omega,
        joined(&t.offset),
        joined(&t.amplitude),
        t.velocity_bound,
        t.acceleration_bound
    );
    let b = &out.bounds;
    println!(
        "  bounds: µm {:.4e}, µM {:.4}, kC {:.4}, fm {}, fM {}, Bg ({})",
        b.mu_min,
        b.mu_max,
        b.k_c,
        b.f_min,
        b.f_max,
        joined(&b.gravity)
    );
    let g = &out.gains;
    println!("  gains:");
    if out.variant == "de99" {
        println!("    kP ({}), kD ({})", joined(&g.kp), joined(&g.kd));
        println!(
            "    λP ({}), λD ({}), ε {}",
            joined(&g.de99.lambda_p),
            joined(&g.de99.lambda_d),
            g.epsilon
        );
        println!(
            "    θm ({})\n    θM ({})",
            joined(&g.de99.theta_min),
            joined(&g.de99.theta_max)
        );
    } else {
        println!(
            "    kP ({}), kD ({}), ε {:e}",
            joined(&g.kp),
            joined(&g.kd),
            g.epsilon
        );
        println!("    sP {} M ({})", g.sat_p.kind, joined(&g.sat_p.bound));
        match out.variant {
            "spsd" | "spsd-exact" => {
                println!("    sD {} M ({})", g.sat_d.kind, joined(&g.sat_d.bound))
            }
            "spdhc" | "spdhc-exact" => {
                println!("    s0 {} M ({})", g.sat_0.kind, joined(&g.sat_0.bound))
            }
            _ => {}
        }
        if !out.variant.ends_with("-exact") {
            println!("    sa {} Ma ({})", g.sat_a.kind, joined(&g.sat_a.bound));
            println!("    Γ ({})", joined(&g.gamma));
        }
    }
    println!("  bandwidth ω_n per joint: {}", joined(&out.bandwidth));
    println!("  conditions:");
    for c in &out.checks {
        let verdict = if c.holds { "holds" } else { "FAILS" };
        match (c.lhs, c.rhs) {
            (Some(l), Some(r)) => println!(
                "    ({}) {}: {l:.6} {} {r:.6} {verdict} (margin {:+.6})",
                c.id,
                c.text,
                c.relation,
                r - l
            ),
            _ => println!("    ({}) {}: {verdict}", c.id, c.text),
        }
        if let Some(remedy) = &c.remedy {
            println!("      → {remedy}");
        }
    }
    if let Some(e) = &out.rehearsal_error {
        println!("  rehearsal: {e}");
    }
    if let Some(t) = out.rehearsal.as_ref().and_then(|r| r.diverged_at_s) {
        println!(
            "  rehearsal: the arm's model stopped being finite at t = {t} s: a joint too stiff for \
             the integration step (damping/inertia × step ≳ 2.8), or gains that threw it off"
        );
    } else if let Some(r) = &out.rehearsal {
        println!(
            "  rehearsed {} s against the model ({} RK4 sub-steps a period): largest |u_i|/T_i {:.3}; RMS error {:.4} over the first second, {:.4} over the last",
            r.seconds, r.substeps, r.peak_torque_ratio, r.rms_error_first_second, r.rms_error_last_second
        );
    }
    if out.accepted {
        println!("  every condition that refuses a law holds");
    } else {
        let mut failed: Vec<&str> = Vec::new();
        for c in out
            .checks
            .iter()
            .filter(|c| !c.holds && c.severity == "refuse")
        {
            if !failed.contains(&c.id) {
                failed.push(c.id);
            }
        }
        println!(
            "  no gains of these rules meet {}: see the → lines",
            failed.join(", ")
        );
    }
}
