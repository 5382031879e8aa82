//! The arm the loop runs, resolved once from the configuration ([`Rig`]): the paper's 2-DOF
//! arm (`TwoLinkArm`, seven parameters, Table I's gains) or any serial arm of 1 to 8 joints
//! from its URDF (`ChainRobot`, 11 N parameters, gains tuned by `torqueloop tune`'s rules).
//!
//! The laws, the checker and the integrator are written for `N` joints and `P` parameters
//! fixed at compile time; the loop around them holds joint vectors at the wire's capacity
//! ([`Joints`], [`JOINTS`] entries, the unused ones zero). [`AnyLaw`] and [`AnyPlant`] are the
//! one place the two meet: an enum of every arm kind, each variant the generic code at its own
//! sizes, held by value (no allocation, no dynamic dispatch), converting at the boundary.

use std::fmt;

use torqueloop_board::{Board, BoardConfig, DriveOutput, Measurement};
use torqueloop_config::{Config, MAX_INITIAL_STATE};
use torqueloop_control::conditions::ConditionReport;
use torqueloop_control::tune::{substeps_for, tune, TuneOptions};
use torqueloop_control::{ControlLaw, Desired, Law, LawInput, SinusoidTrajectory, Variant};
use torqueloop_model::chain::{ChainRobot, JointKind};
use torqueloop_model::{Arm, Robot, TwoLinkArm, Vector};
use torqueloop_wire::{MAX_JOINTS, MAX_PARAMS};

use crate::SetupError;

/// The joints a loop vector has room for (the wire's [`MAX_JOINTS`]).
pub const JOINTS: usize = MAX_JOINTS;
/// A joint vector at capacity: the arm's `dof` entries first, the rest zero.
pub type Joints = Vector<JOINTS>;

/// Values of an arm's joints (a bump, a torque), held at capacity: in a file, a list of the
/// arm's joints' values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointValues {
    len: u8,
    values: [f64; JOINTS],
}

impl JointValues {
    /// `values` (at most [`JOINTS`]; more are cut off).
    pub fn new(values: &[f64]) -> Self {
        let len = values.len().min(JOINTS);
        let mut out = [0.0; JOINTS];
        out[..len].copy_from_slice(&values[..len]);
        Self {
            len: len as u8,
            values: out,
        }
    }

    /// Two values: a 2-DOF arm's.
    pub const fn pair(a: f64, b: f64) -> Self {
        let mut values = [0.0; JOINTS];
        values[0] = a;
        values[1] = b;
        Self { len: 2, values }
    }

    /// The first `dof` entries of `v`.
    pub fn of(v: &Joints, dof: usize) -> Self {
        Self::new(&v.as_slice()[..dof.min(JOINTS)])
    }

    /// The values, one per joint.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..usize::from(self.len)]
    }
}

impl std::ops::Deref for JointValues {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

impl serde::Serialize for JointValues {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().serialize(s)
    }
}

impl<'de> serde::Deserialize<'de> for JointValues {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        if v.len() > JOINTS {
            return Err(serde::de::Error::custom(format!(
                "{} joint values; torqueloop carries at most {JOINTS} joints",
                v.len()
            )));
        }
        Ok(Self::new(&v))
    }
}

fn pad<const N: usize>(v: &Vector<N>) -> Joints {
    let mut out = Joints::zeros();
    out.fixed_rows_mut::<N>(0).copy_from(v);
    out
}

fn first<const N: usize>(v: &Joints) -> Vector<N> {
    v.fixed_rows::<N>(0).into_owned()
}

fn first_desired<const N: usize>(d: &Desired<JOINTS>) -> Desired<N> {
    Desired {
        q: first(&d.q),
        dq: first(&d.dq),
        ddq: first(&d.ddq),
    }
}

fn pad_measurement<const N: usize>(m: &Measurement<N>) -> Measurement<JOINTS> {
    Measurement {
        q: pad(&m.q),
        dq: pad(&m.dq),
    }
}

fn pad_drive<const N: usize>(d: &DriveOutput<N>) -> DriveOutput<JOINTS> {
    DriveOutput {
        volts: pad(&d.volts),
        tau: pad(&d.tau),
        saturated: d.saturated,
    }
}

/// `trajectory`'s first `N` joints.
fn trajectory_of<const N: usize>(t: &SinusoidTrajectory<JOINTS>) -> SinusoidTrajectory<N> {
    SinusoidTrajectory {
        offset: first(&t.offset),
        amplitude: first(&t.amplitude),
        phase: first(&t.phase),
        omega: t.omega,
    }
}

/// A trajectory of `N` joints at capacity.
fn padded_trajectory<const N: usize>(t: &SinusoidTrajectory<N>) -> SinusoidTrajectory<JOINTS> {
    SinusoidTrajectory {
        offset: pad(&t.offset),
        amplitude: pad(&t.amplitude),
        phase: pad(&t.phase),
        omega: t.omega,
    }
}

/// A checker's report on `N` joints at capacity.
fn padded_report<const N: usize>(r: ConditionReport<N>) -> ConditionReport<JOINTS> {
    ConditionReport {
        variant: r.variant,
        checks: r.checks,
        b_g: r.b_g.as_ref().map(pad),
        b_d: r.b_d.as_ref().map(pad),
        epsilon_max: r.epsilon_max,
    }
}

/// The board in front of an arm of `N` joints.
#[derive(Debug, Clone, Copy)]
pub struct Plant<R, const N: usize, const P: usize> {
    board: Board<N>,
    arm: Arm<R, N, P>,
}

/// An arm kind the loop runs: how its law and its plant are held in [`AnyLaw`] and
/// [`AnyPlant`].
pub trait LoopArm<const N: usize, const P: usize>: Robot<N, P> + fmt::Debug {
    /// The model as the loop holds it.
    fn wrap_model(self) -> ArmModel;
    /// `law` as the loop holds it.
    fn wrap_law(law: Law<Self, N, P>) -> AnyLaw;
    /// `plant` as the loop holds it.
    fn wrap_plant(plant: Plant<Self, N, P>) -> AnyPlant;
}

macro_rules! arm_kinds {
    ($($kind:ident = $robot:ty, $n:literal, $p:literal;)*) => {
        /// The arm's dynamics, of one of the kinds the loop runs.
        #[derive(Debug, Clone, Copy)]
        #[allow(clippy::large_enum_variant)]
        pub enum ArmModel {
            $(
                #[allow(missing_docs)]
                $kind($robot),
            )*
        }

        /// A law of one of the arm kinds, by value.
        #[derive(Debug, Clone, Copy)]
        #[allow(clippy::large_enum_variant)]
        pub enum AnyLaw {
            $(
                #[allow(missing_docs)]
                $kind(Law<$robot, $n, $p>),
            )*
        }

        /// A board and an arm of one of the arm kinds, by value.
        #[derive(Debug, Clone, Copy)]
        #[allow(clippy::large_enum_variant)]
        pub enum AnyPlant {
            $(
                #[allow(missing_docs)]
                $kind(Plant<$robot, $n, $p>),
            )*
        }

        $(
            impl LoopArm<$n, $p> for $robot {
                fn wrap_model(self) -> ArmModel {
                    ArmModel::$kind(self)
                }
                fn wrap_law(law: Law<Self, $n, $p>) -> AnyLaw {
                    AnyLaw::$kind(law)
                }
                fn wrap_plant(plant: Plant<Self, $n, $p>) -> AnyPlant {
                    AnyPlant::$kind(plant)
                }
            }
        )*
    };
}

arm_kinds! {
    Paper = TwoLinkArm, 2, 7;
    Chain1 = ChainRobot<1, 11>, 1, 11;
    Chain2 = ChainRobot<2, 22>, 2, 22;
    Chain3 = ChainRobot<3, 33>, 3, 33;
    Chain4 = ChainRobot<4, 44>, 4, 44;
    Chain5 = ChainRobot<5, 55>, 5, 55;
    Chain6 = ChainRobot<6, 66>, 6, 66;
    Chain7 = ChainRobot<7, 77>, 7, 77;
    Chain8 = ChainRobot<8, 88>, 8, 88;
}

/// `$body` with `$x` bound to the value inside `$value`, an [`ArmModel`], [`AnyLaw`] or
/// [`AnyPlant`] (`$ty`): the generic code instantiated once per arm kind.
macro_rules! each_kind {
    ($value:expr, $ty:ident, $x:ident => $body:expr) => {
        match $value {
            $ty::Paper($x) => $body,
            $ty::Chain1($x) => $body,
            $ty::Chain2($x) => $body,
            $ty::Chain3($x) => $body,
            $ty::Chain4($x) => $body,
            $ty::Chain5($x) => $body,
            $ty::Chain6($x) => $body,
            $ty::Chain7($x) => $body,
            $ty::Chain8($x) => $body,
        }
    };
}

fn dims<R: Robot<N, P>, const N: usize, const P: usize>(_: &R) -> (usize, usize) {
    (N, P)
}

impl ArmModel {
    /// Joints N and parameters P.
    pub fn dims(&self) -> (usize, usize) {
        each_kind!(self, ArmModel, r => dims(r))
    }
}

#[inline]
fn law_step<R: Robot<N, P>, const N: usize, const P: usize>(
    law: &mut Law<R, N, P>,
    input: &LawInput<JOINTS>,
) -> Joints {
    let u = law.step(&LawInput {
        q: first(&input.q),
        dq: first(&input.dq),
        desired: first_desired(&input.desired),
        dt: input.dt,
    });
    pad(&u)
}

fn law_estimate<R: Robot<N, P>, const N: usize, const P: usize>(
    law: &Law<R, N, P>,
) -> [f64; MAX_PARAMS] {
    let mut out = [0.0; MAX_PARAMS];
    out[..P].copy_from_slice(law.adaptation().theta_hat.as_slice());
    out
}

fn law_adopt<R: Robot<N, P>, const N: usize, const P: usize>(
    law: &mut Law<R, N, P>,
    theta_hat: &[f64],
) {
    let mut theta = Vector::<P>::zeros();
    for (t, x) in theta.iter_mut().zip(theta_hat) {
        *t = *x;
    }
    law.adopt_estimate(&theta);
}

impl AnyLaw {
    /// u for `input` (at capacity), advancing the adaptation.
    #[inline]
    pub fn step(&mut self, input: &LawInput<JOINTS>) -> Joints {
        each_kind!(self, AnyLaw, law => law_step(law, input))
    }

    /// Which law this is.
    pub fn variant(&self) -> Variant {
        each_kind!(self, AnyLaw, law => law.variant())
    }

    /// θ̂ now, at the wire's capacity (the law's P entries first).
    #[inline]
    pub fn estimate(&self) -> [f64; MAX_PARAMS] {
        each_kind!(self, AnyLaw, law => law_estimate(law))
    }

    /// Starts from `theta_hat` (its first P entries; missing ones are 0), pulled inside this
    /// law's bounds ([`ControlLaw::adopt_estimate`]).
    pub fn adopt_estimate(&mut self, theta_hat: &[f64]) {
        each_kind!(self, AnyLaw, law => law_adopt(law, theta_hat))
    }

    /// max_j |θ̂_j − `theta`_j|: how far adopting `theta` moved the estimate.
    pub fn estimate_jump(&self, theta: &[f64; MAX_PARAMS]) -> f64 {
        let now = self.estimate();
        now.iter()
            .zip(theta)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()))
    }
}

#[inline]
fn plant_sample<R: Robot<N, P>, const N: usize, const P: usize>(
    p: &mut Plant<R, N, P>,
) -> Measurement<JOINTS> {
    let (q, dq) = (p.arm.position(), p.arm.velocity());
    pad_measurement(&p.board.sample(&q, &dq))
}

#[inline]
fn plant_apply<R: Robot<N, P>, const N: usize, const P: usize>(
    p: &mut Plant<R, N, P>,
    u: &Joints,
    period: f64,
) -> DriveOutput<JOINTS> {
    let out = p.board.drive(&first(u));
    p.arm.advance(&out.tau, period);
    pad_drive(&out)
}

fn plant_drive<R: Robot<N, P>, const N: usize, const P: usize>(
    p: &Plant<R, N, P>,
    u: &Joints,
) -> DriveOutput<JOINTS> {
    pad_drive(&p.board.drive(&first(u)))
}

fn plant_state<R: Robot<N, P>, const N: usize, const P: usize>(
    p: &Plant<R, N, P>,
) -> (Joints, Joints) {
    (pad(&p.arm.position()), pad(&p.arm.velocity()))
}

impl AnyPlant {
    /// Reads the encoders (and forms the velocity) at the current instant.
    #[inline]
    pub fn sample(&mut self) -> Measurement<JOINTS> {
        each_kind!(self, AnyPlant, p => plant_sample(p))
    }

    /// Writes u to the drives and integrates the arm over `period` with that torque held.
    #[inline]
    pub fn apply(&mut self, u: &Joints, period: f64) -> DriveOutput<JOINTS> {
        each_kind!(self, AnyPlant, p => plant_apply(p, u, period))
    }

    /// What the drives would make of u, without moving the arm.
    pub fn drive(&self, u: &Joints) -> DriveOutput<JOINTS> {
        each_kind!(self, AnyPlant, p => plant_drive(p, u))
    }

    /// The arm's true (q, q̇).
    pub fn true_state(&self) -> (Joints, Joints) {
        each_kind!(self, AnyPlant, p => plant_state(p))
    }
}

/// Why the configured arm cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct RigError(pub String);

/// The arm of a configuration, resolved once: its model, joints, torque limits, desired
/// trajectory and start, and the tuning knobs its gains come from. What the plant and every
/// controller build their sides from.
#[derive(Debug, Clone)]
pub struct Rig {
    model: ArmModel,
    name: String,
    joint_names: Vec<String>,
    torque_limit: Joints,
    trajectory: SinusoidTrajectory<JOINTS>,
    start: Joints,
    substeps: u32,
    options: TuneOptions,
}

/// The default amplitude of a `[robot]` trajectory (rad or m, every joint; at most a fifth of
/// each joint's range): `torqueloop tune`'s.
pub const DEFAULT_AMPLITUDE: f64 = 0.3;
/// The default ω of a `[robot]` trajectory (rad/s): `torqueloop tune`'s.
pub const DEFAULT_OMEGA: f64 = 1.0;
/// How far short of qd(0) a `[robot]` arm starts on every joint, at rest, without `robot.q0`
/// (rad or m): where `torqueloop tune`'s rehearsal starts it.
pub const START_OFFSET: f64 = 0.2;

impl Rig {
    /// The arm of `cfg`: the paper's (`[arm]`, `[board]`, `[trajectory]`) or the `[robot]`
    /// URDF's. A URDF that cannot be an arm, limits or a trajectory that do not fit it, are
    /// errors naming the file and the key.
    pub fn of(cfg: &Config) -> Result<Self, RigError> {
        let options = TuneOptions {
            uncertainty: cfg
                .tune
                .uncertainty
                .unwrap_or(TuneOptions::default().uncertainty),
            bandwidth: cfg
                .tune
                .bandwidth
                .unwrap_or(TuneOptions::default().bandwidth),
            damping_ratio: cfg
                .tune
                .damping_ratio
                .unwrap_or(TuneOptions::default().damping_ratio),
            adaptation: cfg
                .tune
                .adaptation
                .unwrap_or(TuneOptions::default().adaptation),
            period_s: cfg.r#loop.period_s,
            ..TuneOptions::default()
        };
        let Some(robot) = &cfg.robot else {
            let a = &cfg.arm;
            let mut start = Joints::zeros();
            start.fixed_rows_mut::<2>(0).copy_from_slice(&a.q0);
            return Ok(Self {
                model: ArmModel::Paper(cfg.robot()),
                name: "paper-2dof".into(),
                joint_names: vec!["shoulder".into(), "elbow".into()],
                torque_limit: pad(&Vector::<2>::from(cfg.board.torque_limit)),
                trajectory: padded_trajectory(&cfg.trajectory()),
                start,
                substeps: a.substeps,
                options,
            });
        };
        let file = robot.urdf.display().to_string();
        let at = |what: String| RigError(format!("{file}: {what}"));
        let mut arm = torqueloop_robot::load(&robot.urdf, robot.tip.as_deref())
            .map_err(|e| RigError(e.to_string()))?;
        if let Some(damping) = &robot.damping {
            arm.set_damping(damping)
                .map_err(|e| at(format!("robot.damping: {e}")))?;
        }
        let limits = arm
            .torque_limits(robot.torque_limit.as_deref())
            .map_err(|e| match e {
                torqueloop_robot::Problem::MissingEffort(joint) => at(format!(
                    "joint '{joint}' has no effort limit (its <limit effort> is missing, zero or \
                     infinite); give it one in the URDF, or every joint's as robot.torque_limit"
                )),
                other => at(format!("robot.torque_limit: {other}")),
            })?;
        if let Some(j) = arm.joints.iter().find(|j| {
            j.kind == JointKind::Prismatic && !(j.lower.is_finite() && j.upper.is_finite())
        }) {
            return Err(at(format!(
                "joint '{}' is prismatic without finite limits: no trajectory offset and no \
                 gravity bound; give it <limit lower upper>",
                j.name
            )));
        }
        let trajectory = robot_trajectory(&arm, &robot.trajectory).map_err(at)?;
        let dof = arm.dof();
        let start = match &robot.q0 {
            Some(q0) if q0.len() != dof => {
                return Err(at(format!(
                    "robot.q0 has {} values for an arm of {dof} joints; give one per joint",
                    q0.len()
                )))
            }
            Some(q0) => {
                if let Some(x) = q0
                    .iter()
                    .find(|x| !(x.is_finite() && x.abs() <= MAX_INITIAL_STATE))
                {
                    return Err(at(format!(
                        "robot.q0 holds {x}; each must be a finite number within ±{MAX_INITIAL_STATE}"
                    )));
                }
                let mut s = Joints::zeros();
                s.as_mut_slice()[..dof].copy_from_slice(q0);
                s
            }
            None => {
                let mut s = trajectory.at_joints(0.0, dof).q;
                for x in s.iter_mut().take(dof) {
                    *x -= START_OFFSET;
                }
                s
            }
        };
        let model = torqueloop_robot::with_dof!(dof, chain_model(&arm))
            .ok_or_else(|| {
                at(format!(
                    "{dof} joints: torqueloop runs arms of 1 to {JOINTS}"
                ))
            })?
            .map_err(|e| at(e.to_string()))?;
        let substeps = each_kind!(&model, ArmModel, r => {
            cfg.arm.substeps.max(substeps_for(r, &trajectory_of(&trajectory), cfg.r#loop.period_s))
        });
        Ok(Self {
            model,
            name: arm.name.clone(),
            joint_names: arm.joint_names(),
            torque_limit: {
                let mut t = Joints::zeros();
                t.as_mut_slice()[..dof].copy_from_slice(&limits);
                t
            },
            trajectory,
            start,
            substeps,
            options,
        })
    }

    /// The arm's dynamics.
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// Joints N.
    pub fn dof(&self) -> usize {
        self.model.dims().0
    }

    /// Parameters P of the laws' regressor.
    pub fn params(&self) -> usize {
        self.model.dims().1
    }

    /// The arm's name (the URDF's robot name; `paper-2dof` for the paper's).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The joint names, base to tip.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Whether this is the paper's arm (Table I's gains, the configured bounds).
    pub fn is_paper(&self) -> bool {
        matches!(self.model, ArmModel::Paper(_))
    }

    /// T_i, the drives' torque limits (the arm's joints).
    pub fn torque_limit(&self) -> &[f64] {
        &self.torque_limit.as_slice()[..self.dof()]
    }

    /// The desired trajectory, at capacity.
    pub fn trajectory(&self) -> &SinusoidTrajectory<JOINTS> {
        &self.trajectory
    }

    /// The tuning knobs a URDF arm's gains come from.
    pub fn tune_options(&self) -> &TuneOptions {
        &self.options
    }

    /// The board and the arm at its start, for `cfg`'s board settings.
    pub fn plant(&self, cfg: &Config) -> AnyPlant {
        let period = cfg.r#loop.period_s;
        if let ArmModel::Paper(_) = self.model {
            return AnyPlant::Paper(Plant {
                board: Board::new(cfg.board(), period),
                arm: cfg.arm(),
            });
        }
        each_kind!(&self.model, ArmModel, r => build_plant(*r, self, cfg))
    }

    /// The law of `cfg.controller.variant` on this arm, checked against the paper's
    /// conditions: Table I's gains (and `[controller]`) on the paper's arm, the tuned ones on a
    /// URDF arm.
    pub fn law(&self, cfg: &Config) -> Result<(AnyLaw, ConditionReport<JOINTS>), SetupError> {
        if let ArmModel::Paper(_) = self.model {
            let report = cfg.check_conditions()?;
            let law = Law::build(&cfg.law_spec(), cfg.robot())?;
            return Ok((AnyLaw::Paper(law), padded_report(report)));
        }
        let variant: Variant = cfg.controller.variant.into();
        each_kind!(&self.model, ArmModel, r => tuned_law(*r, self, variant))
    }
}

fn chain_model<const N: usize, const P: usize>(
    arm: &torqueloop_robot::UrdfArm,
) -> Result<ArmModel, torqueloop_robot::Problem>
where
    ChainRobot<N, P>: LoopArm<N, P>,
{
    Ok(arm.robot::<N, P>()?.wrap_model())
}

fn build_plant<R: LoopArm<N, P>, const N: usize, const P: usize>(
    robot: R,
    rig: &Rig,
    cfg: &Config,
) -> AnyPlant {
    let b = cfg.board();
    let board = BoardConfig {
        torque_limit: first(&rig.torque_limit),
        full_scale_volts: b.full_scale_volts,
        dac_bits: b.dac_bits,
        encoder_counts_per_rev: b.encoder_counts_per_rev,
        velocity: b.velocity,
        ideal: b.ideal,
    };
    R::wrap_plant(Plant {
        board: Board::new(board, cfg.r#loop.period_s),
        arm: Arm::new(robot, first(&rig.start), Vector::<N>::zeros(), rig.substeps),
    })
}

fn tuned_law<R: LoopArm<N, P>, const N: usize, const P: usize>(
    robot: R,
    rig: &Rig,
    variant: Variant,
) -> Result<(AnyLaw, ConditionReport<JOINTS>), SetupError> {
    let tuned = tune(
        variant,
        &robot,
        first(&rig.torque_limit),
        &trajectory_of(&rig.trajectory),
        &rig.options,
    );
    let report = tuned.report.into_result()?;
    let law = Law::build(&tuned.spec, robot)?;
    Ok((R::wrap_law(law), padded_report(report)))
}

/// The desired trajectory of a `[robot.trajectory]` section on `arm`, by `torqueloop tune`'s
/// rules: one amplitude for every joint (clipped to a fifth of each joint's range) or one per
/// joint, offsets at the middle of each joint's limits, phases alternating 0 and π/2, ω
/// [`DEFAULT_OMEGA`]; it must stay within every joint's limits. An error names the key.
pub fn robot_trajectory(
    arm: &torqueloop_robot::UrdfArm,
    t: &torqueloop_config::robot::RobotTrajectory,
) -> Result<SinusoidTrajectory<JOINTS>, String> {
    let dof = arm.dof();
    let per_joint = |key: &str, values: &[f64], one_for_all: bool| -> Result<Vec<f64>, String> {
        if let Some(x) = values.iter().find(|x| !x.is_finite()) {
            return Err(format!("{key} holds {x}; give finite numbers"));
        }
        match values.len() {
            1 if one_for_all => Ok(vec![values[0]; dof]),
            n if n == dof => Ok(values.to_vec()),
            n => Err(format!(
                "{key}: {n} value{} for an arm of {dof} joints ({}); give one per joint{}",
                if n == 1 { "" } else { "s" },
                arm.joint_names().join(", "),
                if one_for_all { ", or one for all" } else { "" }
            )),
        }
    };
    let given = t
        .amplitude
        .clone()
        .unwrap_or_else(|| vec![DEFAULT_AMPLITUDE]);
    let clip = given.len() == 1;
    let amplitude = per_joint("robot.trajectory.amplitude", &given, true)?;
    let offset = match &t.offset {
        Some(o) => per_joint("robot.trajectory.offset", o, false)?,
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
    let phase = match &t.phase {
        Some(p) => per_joint("robot.trajectory.phase", p, false)?,
        None => (0..dof)
            .map(|i| {
                if i % 2 == 1 {
                    std::f64::consts::FRAC_PI_2
                } else {
                    0.0
                }
            })
            .collect(),
    };
    let omega = t.omega.unwrap_or(DEFAULT_OMEGA);
    if !(omega.is_finite() && (0.0..=100.0).contains(&omega)) {
        return Err(format!(
            "robot.trajectory.omega = {omega}: give ω from 0 to 100 rad/s"
        ));
    }
    let mut out = SinusoidTrajectory::<JOINTS> {
        offset: Joints::zeros(),
        amplitude: Joints::zeros(),
        phase: Joints::zeros(),
        omega,
    };
    for (i, j) in arm.joints.iter().enumerate() {
        let a = amplitude[i];
        if !(0.0..=10.0).contains(&a) {
            return Err(format!(
                "robot.trajectory.amplitude {a}: give amplitudes from 0 to 10 rad or m (a sign is a phase)"
            ));
        }
        out.offset[i] = offset[i];
        out.phase[i] = phase[i];
        out.amplitude[i] = if clip && j.lower.is_finite() && j.upper.is_finite() {
            a.min(0.2 * (j.upper - j.lower))
        } else {
            a
        };
        let (lo, hi) = (
            out.offset[i] - out.amplitude[i],
            out.offset[i] + out.amplitude[i],
        );
        if lo < j.lower || hi > j.upper {
            return Err(format!(
                "joint '{}': the desired trajectory spans [{lo:.4}, {hi:.4}], outside its limits \
                 [{}, {}]; give it a smaller robot.trajectory.amplitude or another offset",
                j.name, j.lower, j.upper
            ));
        }
    }
    Ok(out)
}
