//! The paper's generalized scheme: u = −sd − sP(KP q̄) + Y(q, q̇d, q̈d) θ̂ (eqs. 3 and 17), with
//! θ̂ either exact (Proposition 1) or θ̂ = sa(φ), φ̇ = −Γ Yᵀ (q̄̇ + ε sP(KP q̄)) (eq. 18).

use crate::law::{AdaptationState, ControlLaw, Form, LawInput, Variant};
use crate::saturation::SaturationVector;
use nalgebra::SVector;
use torqueloop_model::Robot;

type Vector<const N: usize> = SVector<f64, N>;

/// The damping structure sd of one form (Remark 7): how u is assembled from the P term, the
/// D term and the hybrid compensation.
pub trait DampingForm<const N: usize>: Copy + Send + 'static {
    /// Which form.
    const FORM: Form;
    /// u, given KP q̄, sP(KP q̄), KD q̄̇ and Y θ̂.
    fn control(
        &self,
        sat_p: &SaturationVector<N>,
        kp_e: &Vector<N>,
        sp: &Vector<N>,
        kd_de: &Vector<N>,
        y_theta: &Vector<N>,
    ) -> Vector<N>;
}

/// SP-SD+: u = −sP(KP q̄) − sD(KD q̄̇) + Y θ̂ (eq. 24).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpSdForm<const N: usize> {
    /// sD.
    pub sat_d: SaturationVector<N>,
}

impl<const N: usize> DampingForm<N> for SpSdForm<N> {
    const FORM: Form = Form::SpSd;
    #[inline]
    fn control(
        &self,
        _sat_p: &SaturationVector<N>,
        _kp_e: &Vector<N>,
        sp: &Vector<N>,
        kd_de: &Vector<N>,
        y_theta: &Vector<N>,
    ) -> Vector<N> {
        y_theta - sp - self.sat_d.eval(kd_de)
    }
}

/// SPD+: u = −sP(KP q̄ + KD q̄̇) + Y θ̂ (eq. 26).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpdForm;

impl<const N: usize> DampingForm<N> for SpdForm {
    const FORM: Form = Form::Spd;
    #[inline]
    fn control(
        &self,
        sat_p: &SaturationVector<N>,
        kp_e: &Vector<N>,
        _sp: &Vector<N>,
        kd_de: &Vector<N>,
        y_theta: &Vector<N>,
    ) -> Vector<N> {
        y_theta - sat_p.eval(&(kp_e + kd_de))
    }
}

/// SPDhc+-like: u = s0(Y θ̂ − sP(KP q̄) − KD q̄̇) (eq. 28 with (29), Appendix A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpdhcForm<const N: usize> {
    /// s0, a linear saturation for (L0, M0).
    pub sat_0: SaturationVector<N>,
}

impl<const N: usize> DampingForm<N> for SpdhcForm<N> {
    const FORM: Form = Form::Spdhc;
    #[inline]
    fn control(
        &self,
        _sat_p: &SaturationVector<N>,
        _kp_e: &Vector<N>,
        sp: &Vector<N>,
        kd_de: &Vector<N>,
        y_theta: &Vector<N>,
    ) -> Vector<N> {
        self.sat_0.eval(&(y_theta - sp - kd_de))
    }
}

/// Where θ̂ comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Estimator<const P: usize> {
    /// The exact parameters (Proposition 1).
    Exact {
        /// θ.
        theta: Vector<P>,
    },
    /// θ̂ = sa(φ), φ̇ = −Γ Yᵀ (q̄̇ + ε sP(KP q̄)) (eq. 18).
    Adaptive {
        /// Γ (diagonal).
        gamma: Vector<P>,
        /// ε.
        epsilon: f64,
        /// sa, strictly increasing, bounds Ma.
        sat_a: SaturationVector<P>,
        /// φ, the internal state.
        phi: Vector<P>,
        /// sa(φ), kept in step with φ.
        theta_hat: Vector<P>,
    },
}

impl<const P: usize> Estimator<P> {
    /// The adaptive estimator started at φ(0) = `phi0`.
    pub fn adaptive(
        gamma: Vector<P>,
        epsilon: f64,
        sat_a: SaturationVector<P>,
        phi0: Vector<P>,
    ) -> Self {
        Estimator::Adaptive {
            gamma,
            epsilon,
            sat_a,
            phi: phi0,
            theta_hat: sat_a.eval(&phi0),
        }
    }

    fn theta_hat(&self) -> &Vector<P> {
        match self {
            Estimator::Exact { theta } => theta,
            Estimator::Adaptive { theta_hat, .. } => theta_hat,
        }
    }
}

/// One bounded law of the generalized scheme: the form `F` with an exact or adaptive θ̂.
#[derive(Debug, Clone, Copy)]
pub struct Scheme<R, F, const N: usize, const P: usize> {
    robot: R,
    form: F,
    kp: Vector<N>,
    kd: Vector<N>,
    sat_p: SaturationVector<N>,
    estimator: Estimator<P>,
}

/// Adaptive or exact SP-SD+.
pub type SpSdPlus<R, const N: usize, const P: usize> = Scheme<R, SpSdForm<N>, N, P>;
/// Adaptive or exact SPD+.
pub type SpdPlus<R, const N: usize, const P: usize> = Scheme<R, SpdForm, N, P>;
/// Adaptive or exact SPDhc+-like.
pub type SpdhcPlus<R, const N: usize, const P: usize> = Scheme<R, SpdhcForm<N>, N, P>;

impl<R, F, const N: usize, const P: usize> Scheme<R, F, N, P>
where
    R: Robot<N, P>,
    F: DampingForm<N>,
{
    /// A law from its parts. `robot` supplies the regressor (and θ, for the exact form only).
    pub fn new(
        robot: R,
        form: F,
        kp: Vector<N>,
        kd: Vector<N>,
        sat_p: SaturationVector<N>,
        estimator: Estimator<P>,
    ) -> Self {
        Self {
            robot,
            form,
            kp,
            kd,
            sat_p,
            estimator,
        }
    }
}

impl<R, F, const N: usize, const P: usize> ControlLaw<N, P> for Scheme<R, F, N, P>
where
    R: Robot<N, P>,
    F: DampingForm<N>,
{
    fn variant(&self) -> Variant {
        let exact = matches!(self.estimator, Estimator::Exact { .. });
        match (F::FORM, exact) {
            (Form::SpSd, false) => Variant::Spsd,
            (Form::Spd, false) => Variant::Spd,
            (Form::Spdhc, false) => Variant::Spdhc,
            (Form::SpSd, true) => Variant::SpsdExact,
            (Form::Spd, true) => Variant::SpdExact,
            (Form::Spdhc, true) => Variant::SpdhcExact,
        }
    }

    #[inline]
    fn step(&mut self, x: &LawInput<N>) -> Vector<N> {
        let d = &x.desired;
        let e = x.q - d.q;
        let de = x.dq - d.dq;
        // The hybrid regressor: measured position, desired velocity and acceleration (eq. 4).
        let y = self.robot.regressor(&x.q, &d.dq, &d.ddq);
        let kp_e = self.kp.component_mul(&e);
        let kd_de = self.kd.component_mul(&de);
        let sp = self.sat_p.eval(&kp_e);
        let u = self.form.control(
            &self.sat_p,
            &kp_e,
            &sp,
            &kd_de,
            &(y * self.estimator.theta_hat()),
        );
        if let Estimator::Adaptive {
            gamma,
            epsilon,
            sat_a,
            phi,
            theta_hat,
        } = &mut self.estimator
        {
            let drive = y.transpose() * (de + sp * *epsilon);
            *phi -= gamma.component_mul(&drive) * x.dt;
            *theta_hat = sat_a.eval(phi);
        }
        u
    }

    fn adaptation(&self) -> AdaptationState<P> {
        match &self.estimator {
            Estimator::Exact { theta } => AdaptationState {
                theta_hat: *theta,
                phi: None,
            },
            Estimator::Adaptive { phi, theta_hat, .. } => AdaptationState {
                theta_hat: *theta_hat,
                phi: Some(*phi),
            },
        }
    }

    fn adopt_estimate(&mut self, estimate: &Vector<P>) {
        if let Estimator::Adaptive {
            sat_a,
            phi,
            theta_hat,
            ..
        } = &mut self.estimator
        {
            // sa is strictly increasing (checked when the law is built), so the inverse exists
            // strictly inside (−Ma, Ma).
            if let Some(new_phi) = sat_a.inverse_clamped(estimate) {
                *phi = new_phi;
                // sa(sa⁻¹(y)) is y, pulled inside the bounds: no second pass of tanh needed.
                *theta_hat = nalgebra::SVector::<f64, P>::from_fn(|j, _| {
                    sat_a.get(j).clamp_inside(estimate[j])
                });
            }
        }
    }
}
