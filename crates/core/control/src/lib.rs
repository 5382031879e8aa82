//! The paper's bounded adaptive tracking controllers, and what they are built from.
//!
//! * [`saturation`]: the generalized saturation functions of Definition 1 as one family (hard,
//!   linear-tanh, tanh, algebraic), each knowing its bound, derivative bound, linear region and
//!   inverse;
//! * [`trajectory`]: the desired trajectory of eq. 30, with q̇d and q̈d and its Assumption 2 bounds;
//! * the laws behind one trait, [`ControlLaw`]: adaptive SP-SD+, SPD+, SPDhc+-like (eqs. 17–18
//!   with 24, 26, 28) and their exact-parameter forms (eq. 3, Proposition 1) as [`Scheme`]s,
//!   and the [`De99`] baseline with its projection; [`Law`] holds any of them by value;
//! * [`presets`]: Table I;
//! * [`conditions`]: the checker of (16a–c), (25)/(27)/(29), Assumptions 1–2 and (11).
//! * [`tune`]: gains for any arm, torque limits and trajectory that the checker accepts, or the
//!   inequality that cannot be met.
//!
//! Pure: no I/O, no `unsafe`; [`ControlLaw::step`] allocates nothing.
//!
//! # Example
//!
//! ```
//! use torqueloop_control::{conditions, presets, ControlLaw, Law, LawInput, SinusoidTrajectory, Variant};
//! use torqueloop_model::{TwoLinkArm, Vector};
//!
//! let arm = TwoLinkArm::paper();
//! let spec = presets::paper(Variant::Spd);
//! let traj = SinusoidTrajectory::paper();
//! let limits = conditions::PlantLimits::of(&arm, Vector::<2>::new(150.0, 15.0), traj.motion_bounds());
//! assert!(conditions::check(&spec, &limits).accepted());
//!
//! let mut law = Law::build(&spec, arm).unwrap();
//! let input = LawInput { q: Vector::<2>::zeros(), dq: Vector::<2>::zeros(), desired: traj.at(0.0), dt: 0.0025 };
//! let u = law.step(&input);
//! assert!(u[0].abs() < 150.0 && u[1].abs() < 15.0);
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

mod bounded;
pub mod conditions;
mod de99;
mod law;
pub mod presets;
pub mod saturation;
pub mod trajectory;
pub mod tune;

pub use bounded::{
    DampingForm, Estimator, Scheme, SpSdForm, SpSdPlus, SpdForm, SpdPlus, SpdhcForm, SpdhcPlus,
};
pub use de99::{De99, De99Gains};
pub use law::{
    AdaptationState, ControlLaw, Form, LawInput, LawSpec, SaturationSpec, UnknownVariant, Variant,
};
pub use saturation::{Saturation, SaturationError, SaturationKind, SaturationVector};
pub use trajectory::{Desired, SinusoidTrajectory};

use nalgebra::SVector;
use torqueloop_model::Robot;

/// Why a law could not be built from its spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// A saturation's parameters are invalid.
    #[error("{which}: {source}")]
    Saturation {
        /// Which saturation ("sP", "sD", "s0", "sa").
        which: &'static str,
        /// What is wrong with it.
        source: SaturationError,
    },
    /// sa must be strictly increasing (its inverse is needed).
    #[error("sa must be strictly increasing (tanh, linear-tanh or algebraic), not {0}")]
    EstimateSaturation(SaturationKind),
}

/// Any law, held by value (no allocation, no dynamic dispatch), so that a controller can keep
/// two side by side and swap them.
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
pub enum Law<R, const N: usize, const P: usize> {
    /// SP-SD+ (adaptive or exact).
    SpSd(SpSdPlus<R, N, P>),
    /// SPD+ (adaptive or exact).
    Spd(SpdPlus<R, N, P>),
    /// SPDhc+-like (adaptive or exact).
    Spdhc(SpdhcPlus<R, N, P>),
    /// De99.
    De99(De99<R, N, P>),
}

fn sat<const K: usize>(
    which: &'static str,
    spec: &SaturationSpec<K>,
) -> Result<SaturationVector<K>, BuildError> {
    spec.build()
        .map_err(|source| BuildError::Saturation { which, source })
}

impl<R: Robot<N, P>, const N: usize, const P: usize> Law<R, N, P> {
    /// Builds the law `spec.variant` with `spec`'s parameters. `robot` supplies the regressor,
    /// and θ for an exact form. The paper's conditions are checked separately
    /// ([`conditions::check`]).
    pub fn build(spec: &LawSpec<N, P>, robot: R) -> Result<Self, BuildError> {
        let Some(form) = spec.variant.form() else {
            let gains = De99Gains {
                kp: spec.kp,
                kd: spec.kd,
                lambda_p: spec.lambda_p,
                lambda_d: spec.lambda_d,
                epsilon: spec.epsilon,
                gamma: spec.gamma,
                theta_min: spec.theta_min,
                theta_max: spec.theta_max,
            };
            return Ok(Law::De99(De99::new(robot, gains, spec.theta_hat0)));
        };
        let estimator = if spec.variant.is_exact() {
            Estimator::Exact {
                theta: robot.parameters(),
            }
        } else {
            let sat_a = sat("sa", &spec.sat_a)?;
            if !sat_a.get(0).is_strictly_increasing() {
                return Err(BuildError::EstimateSaturation(spec.sat_a.kind));
            }
            Estimator::adaptive(spec.gamma, spec.epsilon, sat_a, spec.phi0)
        };
        let sat_p = sat("sP", &spec.sat_p)?;
        Ok(match form {
            Form::SpSd => Law::SpSd(Scheme::new(
                robot,
                SpSdForm {
                    sat_d: sat("sD", &spec.sat_d)?,
                },
                spec.kp,
                spec.kd,
                sat_p,
                estimator,
            )),
            Form::Spd => Law::Spd(Scheme::new(
                robot, SpdForm, spec.kp, spec.kd, sat_p, estimator,
            )),
            Form::Spdhc => Law::Spdhc(Scheme::new(
                robot,
                SpdhcForm {
                    sat_0: sat("s0", &spec.sat_0)?,
                },
                spec.kp,
                spec.kd,
                sat_p,
                estimator,
            )),
        })
    }
}

impl<R: Robot<N, P>, const N: usize, const P: usize> ControlLaw<N, P> for Law<R, N, P> {
    fn variant(&self) -> Variant {
        match self {
            Law::SpSd(l) => l.variant(),
            Law::Spd(l) => l.variant(),
            Law::Spdhc(l) => l.variant(),
            Law::De99(l) => l.variant(),
        }
    }

    #[inline]
    fn step(&mut self, input: &LawInput<N>) -> SVector<f64, N> {
        match self {
            Law::SpSd(l) => l.step(input),
            Law::Spd(l) => l.step(input),
            Law::Spdhc(l) => l.step(input),
            Law::De99(l) => l.step(input),
        }
    }

    fn adaptation(&self) -> AdaptationState<P> {
        match self {
            Law::SpSd(l) => l.adaptation(),
            Law::Spd(l) => l.adaptation(),
            Law::Spdhc(l) => l.adaptation(),
            Law::De99(l) => l.adaptation(),
        }
    }

    fn adopt_estimate(&mut self, theta_hat: &SVector<f64, P>) {
        match self {
            Law::SpSd(l) => l.adopt_estimate(theta_hat),
            Law::Spd(l) => l.adopt_estimate(theta_hat),
            Law::Spdhc(l) => l.adopt_estimate(theta_hat),
            Law::De99(l) => l.adopt_estimate(theta_hat),
        }
    }
}
