//! Gains for any arm: a [`LawSpec`] built so that every inequality of the variant holds for
//! that arm, its torque limits and its desired trajectory, then checked by
//! [`conditions::check`] — which names what cannot be met, and by how much, when the arm or the
//! trajectory leaves no room.
//!
//! The rules, each one a choice the paper leaves open, in the order they are made:
//!
//! 1. **Estimate bounds** Ma_j = (1 + ρ) |θ_j| + δ, ρ the parameter uncertainty allowed above the
//!    model's θ (δ = 10⁻³ ρ ‖θ‖∞ keeps a zero parameter's bound positive): (16a) holds by
//!    construction. De99's box is θ ± (Ma − |θ|).
//! 2. **The compensation's share** BΘa_D = BY Ma ((16c); B_D = BY |θ| for the exact forms), and
//!    what it leaves of each T_i: the budget R_i = T_i − BΘa_D_i.
//! 3. **Saturation bounds** take `headroom` h of the budget: SP-SD+ MP_i = MD_i = h R_i / 2
//!    (25); SPD+ MP_i = h R_i (27); SPDhc+-like M0_i = L0_i = T_i − (1 − h) R_i / 2 (a hard s0)
//!    and MP_i = h (L0_i − BΘa_D_i) (29); De99 KP_i + KD_i = h R_i in the paper's 7 : 1.
//! 4. **Linear-region gains** from a bandwidth ω and a damping ratio ζ on each joint's largest
//!    inertia H̄_ii along the trajectory: KP_i = H̄_ii ω_i², KD_i = 2ζ H̄_ii ω_i (De99: ΛP, ΛD give
//!    those slopes), with ω_i lowered where the sampled loop could not carry it:
//!    KD_i Ts ≤ ½ m_i and KP_i Ts² ≤ m_i / 20, m_i = min 1 / (H⁻¹)_ii the joint's smallest
//!    effective inertia (coupled wrists move much less than their H_ii); and KP_i ≥ ½ ω_i F_ii,
//!    since a light link whose friction dominates settles at KP_i / F_ii.
//! 5. **Adaptation**: Γ_j = γ Ma_j, φ(0) = sa⁻¹(θ) (the model is the best first estimate), and
//!    ε = ½ εM of (11) where εM > 0 (De99: ε = 0.15 ω).
//!
//! Assumptions 1–2 and (16b) involve no gain: when they fail the report names them, with the
//! arm's bound against what it would need.

use crate::conditions::{self, ConditionReport, PlantLimits};
use crate::law::{LawSpec, SaturationSpec, Variant};
use crate::presets::LINEAR_RATIO;
use crate::saturation::SaturationKind;
use crate::trajectory::SinusoidTrajectory;
use nalgebra::SVector;
use torqueloop_model::Robot;

type Vector<const N: usize> = SVector<f64, N>;

/// The tuning rules' free choices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneOptions {
    /// ρ: how far above |θ_j| the estimate may go (0.25: 25 %).
    pub uncertainty: f64,
    /// ω: the linear region's bandwidth (rad/s).
    pub bandwidth: f64,
    /// ζ: its damping ratio.
    pub damping_ratio: f64,
    /// h: the share of each torque budget the saturation bounds take; the rest is margin.
    pub headroom: f64,
    /// γ: Γ_j = γ Ma_j (1/s).
    pub adaptation: f64,
    /// Ts, the loop's period (s).
    pub period_s: f64,
}

impl Default for TuneOptions {
    fn default() -> Self {
        Self {
            uncertainty: 0.25,
            bandwidth: 20.0,
            damping_ratio: 0.7,
            headroom: 0.9,
            adaptation: 0.05,
            period_s: 0.0025,
        }
    }
}

/// Proposed gains, with the checker's verdict on them.
#[derive(Debug, Clone, PartialEq)]
pub struct Tuned<const N: usize, const P: usize> {
    /// The gains.
    pub spec: LawSpec<N, P>,
    /// Every condition of the variant on them; [`ConditionReport::accepted`] says whether the
    /// law may run.
    pub report: ConditionReport<N>,
    /// The bandwidth each joint got (ω, or lower where the sampled loop could not carry it).
    pub bandwidth: Vector<N>,
    /// Along the trajectory: the smallest effective inertia 1 / (H⁻¹)_ii and the largest H_ii.
    pub joint_inertia: [Vector<N>; 2],
    /// The limits the gains were checked against.
    pub plant: PlantLimits<N, P>,
}

/// Along one period of `trajectory` (200 instants): the smallest effective inertia of each
/// joint, 1 / (H⁻¹)_ii (what a torque at joint i moves when the other joints are free: at most
/// H_ii, much less where the joints couple), and the largest H_ii.
fn joint_inertia<R: Robot<N, P>, const N: usize, const P: usize>(
    robot: &R,
    trajectory: &SinusoidTrajectory<N>,
) -> [Vector<N>; 2] {
    let period = if trajectory.omega == 0.0 {
        0.0
    } else {
        std::f64::consts::TAU / trajectory.omega.abs()
    };
    let (mut lo, mut hi) = (Vector::<N>::repeat(f64::INFINITY), Vector::<N>::zeros());
    for k in 0..200 {
        let h = robot.inertia(&trajectory.at(period * f64::from(k) / 200.0).q);
        let inverse = h.cholesky().map(|c| c.inverse());
        for i in 0..N {
            let effective = inverse.as_ref().map_or(0.0, |m| 1.0 / m[(i, i)]);
            lo[i] = lo[i].min(effective);
            hi[i] = hi[i].max(h[(i, i)]);
        }
    }
    [lo, hi]
}

fn linear_tanh<const K: usize>(bound: Vector<K>) -> SaturationSpec<K> {
    SaturationSpec {
        kind: SaturationKind::LinearTanh,
        bound,
        linear_ratio: LINEAR_RATIO,
    }
}

fn hard<const K: usize>(bound: Vector<K>) -> SaturationSpec<K> {
    SaturationSpec {
        kind: SaturationKind::Hard,
        bound,
        linear_ratio: 1.0,
    }
}

/// Gains for `variant` on `robot` within `torque_limit` along `trajectory` (see the module doc).
pub fn tune<R: Robot<N, P>, const N: usize, const P: usize>(
    variant: Variant,
    robot: &R,
    torque_limit: Vector<N>,
    trajectory: &SinusoidTrajectory<N>,
    options: &TuneOptions,
) -> Tuned<N, P> {
    let plant = PlantLimits::of(robot, torque_limit, trajectory.motion_bounds());
    let theta = robot.parameters();
    let rho = options.uncertainty;
    let delta = 1e-3 * rho * theta.amax() + 1e-9;
    let ma = theta.map(|t| (1.0 + rho) * t.abs() + delta);
    // Each saturation bound must stay positive for the spec to be built and checked; a budget
    // that is gone shows as the failed (16c) and (25)/(27)/(29), not as a malformed spec.
    let positive = |x: f64, limit: f64| x.max(1e-6 * limit);
    let compensation = if variant.is_exact() {
        plant.regressor_bounds * theta.abs()
    } else {
        plant.regressor_bounds * ma
    };
    let budget = torque_limit - compensation;
    let h = options.headroom;

    let inertia = joint_inertia(robot, trajectory);
    let (zeta, ts) = (options.damping_ratio, options.period_s);
    let bandwidth = Vector::<N>::from_fn(|i, _| {
        let (lo, hi) = (inertia[0][i], inertia[1][i]);
        let damping_cap = 0.5 * lo / (2.0 * zeta * hi * ts);
        let stiffness_cap = (lo / (20.0 * hi * ts * ts)).sqrt();
        options.bandwidth.min(damping_cap).min(stiffness_cap)
    });
    // Where viscous friction dominates a light link, the error decays at KP / F_ii, not ω:
    // KP is at least ½ ω F_ii, so that pole stays at ω / 2 (an over-damped first-order joint,
    // which the period's caps do not concern).
    let friction = robot.viscous_friction();
    let stiffness = Vector::<N>::from_fn(|i, _| {
        (inertia[1][i] * bandwidth[i] * bandwidth[i]).max(0.5 * bandwidth[i] * friction[(i, i)])
    });
    let damping = Vector::<N>::from_fn(|i, _| 2.0 * zeta * inertia[1][i] * bandwidth[i]);

    let mut spec = LawSpec {
        variant,
        kp: stiffness,
        kd: damping,
        epsilon: 1e-7,
        gamma: ma * options.adaptation,
        sat_p: linear_tanh(Vector::<N>::from_fn(|i, _| {
            positive(0.5 * h * budget[i], torque_limit[i])
        })),
        sat_d: hard(Vector::<N>::from_fn(|i, _| {
            positive(0.5 * h * budget[i], torque_limit[i])
        })),
        sat_0: hard(torque_limit),
        sat_a: linear_tanh(ma),
        phi0: theta,
        lambda_p: Vector::<N>::repeat(1.0),
        lambda_d: Vector::<N>::repeat(1.0),
        theta_min: theta - (ma - theta.abs()),
        theta_max: theta + (ma - theta.abs()),
        theta_hat0: theta,
    };
    if let Ok(sa) = spec.sat_a.build() {
        if let Some(phi0) = sa.inverse_clamped(&theta) {
            spec.phi0 = phi0;
        }
    }
    match variant.form() {
        Some(crate::law::Form::SpSd) => {}
        Some(crate::law::Form::Spd) => {
            spec.sat_p.bound =
                Vector::<N>::from_fn(|i, _| positive(h * budget[i], torque_limit[i]));
        }
        Some(crate::law::Form::Spdhc) => {
            let m0 =
                Vector::<N>::from_fn(|i, _| torque_limit[i] - 0.5 * (1.0 - h) * budget[i].max(0.0));
            spec.sat_0 = hard(m0);
            spec.sat_p.bound = Vector::<N>::from_fn(|i, _| {
                positive(h * (m0[i] - compensation[i]), torque_limit[i])
            });
        }
        None => {
            // De99: u = Yd θ̂ − KP Th(ΛP q̄) − KD Th(ΛD r); its slopes KP ΛP and KD ΛD are the
            // linear-region gains.
            spec.kp = Vector::<N>::from_fn(|i, _| positive(0.875 * h * budget[i], torque_limit[i]));
            spec.kd = Vector::<N>::from_fn(|i, _| positive(0.125 * h * budget[i], torque_limit[i]));
            spec.lambda_p = stiffness.component_div(&spec.kp);
            spec.lambda_d = damping.component_div(&spec.kd);
            spec.epsilon = 0.15 * options.bandwidth;
        }
    }
    let mut report = conditions::check(&spec, &plant);
    if let Some(eps_m) = report.epsilon_max.filter(|e| e.is_finite() && *e > 0.0) {
        spec.epsilon = 0.5 * eps_m;
        report = conditions::check(&spec, &plant);
    }
    Tuned {
        spec,
        report,
        bandwidth,
        joint_inertia: inertia,
        plant,
    }
}

/// What [`rehearse`] saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rehearsal {
    /// Control instants run.
    pub cycles: u64,
    /// The largest |u_i| / T_i on any cycle: below 1, the board never clipped the law.
    pub peak_torque_ratio: f64,
    /// √(mean ‖q̄‖²) over the first second.
    pub rms_error_first_second: f64,
    /// √(mean ‖q̄‖²) over the last second; NaN when the rehearsal diverged before it.
    pub rms_error_last_second: f64,
    /// When the integrated arm stopped being finite (s), if it did: a joint too stiff for the
    /// integration step (damping / inertia · step ≳ 2.8 for RK4), or a law that threw it off.
    pub diverged_at_s: Option<f64>,
    /// RK4 sub-steps a period: four, or more where a joint's damping over its effective
    /// inertia would make a step of a quarter period unstable.
    pub substeps: u32,
}

/// RK4 sub-steps for `period`: at least four, and enough that the fastest viscous mode,
/// λmax(H⁻¹F) ≤ trace(F H⁻¹) = Σ_i F_ii (H⁻¹)_ii ≤ Σ_i F_ii / m_i (m_i the smallest effective
/// inertia along the trajectory), times a sub-step stays at 1, well inside RK4's stability
/// bound (2.8); at most 256. The plant integrates a URDF arm in as many (or its configured
/// `arm.substeps`, if more).
pub fn substeps_for<R: Robot<N, P>, const N: usize, const P: usize>(
    robot: &R,
    trajectory: &SinusoidTrajectory<N>,
    period: f64,
) -> u32 {
    let effective = joint_inertia(robot, trajectory)[0];
    let friction = robot.viscous_friction();
    let fastest: f64 = (0..N).map(|i| friction[(i, i)] / effective[i]).sum();
    let needed = (period * fastest).ceil();
    if needed.is_finite() {
        (needed as u32).clamp(4, 256)
    } else {
        256
    }
}

/// The law of `spec` against the model of `robot` alone for `seconds` at `period`: the arm
/// starts at rest 0.2 rad (or m) short of qd(0) on every joint, the law's u is clipped to ±T as
/// the board does, and the arm is integrated by RK4 under the held torque, in as many sub-steps
/// as its stiffest joint needs ([`Rehearsal::substeps`]). A rehearsal of the gains before a run
/// (no encoders, no delays, no Coulomb friction), not the run itself.
pub fn rehearse<R: Robot<N, P>, const N: usize, const P: usize>(
    spec: &LawSpec<N, P>,
    robot: R,
    torque_limit: Vector<N>,
    trajectory: &SinusoidTrajectory<N>,
    seconds: f64,
    period: f64,
) -> Result<Rehearsal, crate::BuildError> {
    use crate::{ControlLaw, Law, LawInput};
    let mut law = Law::build(spec, robot)?;
    let start = trajectory.at(0.0).q - Vector::<N>::repeat(0.2);
    let substeps = substeps_for(&robot, trajectory, period);
    let mut arm = torqueloop_model::Arm::new(robot, start, Vector::<N>::zeros(), substeps);
    let cycles = (seconds / period).round().max(1.0) as u64;
    let per_second = ((1.0 / period).round() as u64).clamp(1, cycles);
    let (mut peak, mut first, mut last) = (0.0_f64, 0.0, 0.0);
    let (mut counted_first, mut counted_last) = (0_u64, 0_u64);
    let finite = |arm: &torqueloop_model::Arm<R, N, P>| {
        arm.position()
            .iter()
            .chain(arm.velocity().iter())
            .all(|x| x.is_finite())
    };
    let mut diverged_at_s = None;
    for k in 0..cycles {
        if !finite(&arm) {
            diverged_at_s = Some(k as f64 * period);
            break;
        }
        let desired = trajectory.at(k as f64 * period);
        let u = law.step(&LawInput {
            q: arm.position(),
            dq: arm.velocity(),
            desired,
            dt: period,
        });
        let error = (arm.position() - desired.q).norm_squared();
        if k < per_second {
            first += error;
            counted_first += 1;
        }
        if k >= cycles - per_second {
            last += error;
            counted_last += 1;
        }
        for i in 0..N {
            peak = peak.max(u[i].abs() / torque_limit[i]);
        }
        let tau = Vector::<N>::from_fn(|i, _| u[i].clamp(-torque_limit[i], torque_limit[i]));
        arm.advance(&tau, period);
    }
    if diverged_at_s.is_none() && !finite(&arm) {
        diverged_at_s = Some(cycles as f64 * period);
    }
    // A window the rehearsal did not complete has no figure.
    let rms = |sum: f64, counted: u64| {
        if counted == per_second && diverged_at_s.is_none() {
            (sum / counted as f64).sqrt()
        } else {
            f64::NAN
        }
    };
    Ok(Rehearsal {
        cycles,
        peak_torque_ratio: peak,
        rms_error_first_second: rms(first, counted_first),
        rms_error_last_second: rms(last, counted_last),
        diverged_at_s,
        substeps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_model::TwoLinkArm;

    #[test]
    fn tuned_gains_for_the_papers_arm_pass_every_condition_and_track_within_the_limits() {
        let arm = TwoLinkArm::paper();
        let limits = Vector::<2>::new(150.0, 15.0);
        let trajectory = SinusoidTrajectory::paper();
        for variant in Variant::ALL {
            let tuned = tune(variant, &arm, limits, &trajectory, &TuneOptions::default());
            let failed: Vec<String> = tuned.report.refusals().map(|c| c.to_string()).collect();
            assert!(failed.is_empty(), "{variant}: {failed:#?}");
            let r = rehearse(&tuned.spec, arm, limits, &trajectory, 10.0, 0.0025).unwrap();
            eprintln!("{variant}: {r:?}");
            assert_eq!(r.diverged_at_s, None, "{variant}: {r:?}");
            assert!(r.peak_torque_ratio < 1.0, "{variant}: {r:?}");
            assert!(
                r.rms_error_last_second < r.rms_error_first_second / 5.0,
                "{variant}: {r:?}"
            );
        }
    }

    #[test]
    fn a_trajectory_that_asks_more_than_the_torque_limits_is_named_with_its_shortfall() {
        let arm = TwoLinkArm::paper();
        let trajectory = SinusoidTrajectory::paper();
        let tuned = tune(
            Variant::Spd,
            &arm,
            Vector::<2>::new(150.0, 3.0),
            &trajectory,
            &TuneOptions::default(),
        );
        assert!(!tuned.report.accepted());
        let failed: Vec<&str> = tuned.report.refusals().map(|c| c.id).collect();
        assert!(failed.contains(&"16c"), "{failed:?}");
        let shortfall = tuned
            .report
            .refusals()
            .find(|c| c.id == "16c")
            .and_then(|c| c.margin())
            .unwrap();
        assert!(shortfall < 0.0);
    }
}
