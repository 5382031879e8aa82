//! De99, the comparison baseline (ref. \[7\] of the paper, as its Section 6 states it):
//! u = Yd θ̂ − KP Th(ΛP q̄) − KD Th(ΛD r), r = q̄̇ + ε Th(q̄), θ̂̇ = P(−Γ Ydᵀ r, θ̂).

use crate::law::{AdaptationState, ControlLaw, LawInput, Variant};
use nalgebra::SVector;
use torqueloop_model::Robot;

type Vector<const N: usize> = SVector<f64, N>;

/// De99 with its discontinuous projection P that stops θ̂_j leaving [θjm, θjM].
///
/// Discretised as the DSP would: θ̂ ← θ̂ + Ts P(Q, θ̂), then clamped to the box, so the Euler
/// step cannot carry θ̂ past a bound between two projections.
#[derive(Debug, Clone, Copy)]
pub struct De99<R, const N: usize, const P: usize> {
    robot: R,
    kp: Vector<N>,
    kd: Vector<N>,
    lambda_p: Vector<N>,
    lambda_d: Vector<N>,
    epsilon: f64,
    gamma: Vector<P>,
    theta_min: Vector<P>,
    theta_max: Vector<P>,
    theta_hat: Vector<P>,
}

/// De99's gains and projection box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct De99Gains<const N: usize, const P: usize> {
    /// KP.
    pub kp: Vector<N>,
    /// KD.
    pub kd: Vector<N>,
    /// ΛP.
    pub lambda_p: Vector<N>,
    /// ΛD.
    pub lambda_d: Vector<N>,
    /// ε.
    pub epsilon: f64,
    /// Γ.
    pub gamma: Vector<P>,
    /// θm.
    pub theta_min: Vector<P>,
    /// θM.
    pub theta_max: Vector<P>,
}

fn tanh_vec<const N: usize>(x: &Vector<N>) -> Vector<N> {
    x.map(f64::tanh)
}

impl<R: Robot<N, P>, const N: usize, const P: usize> De99<R, N, P> {
    /// De99 starting from θ̂(0) = `theta_hat0` (clamped into the box).
    pub fn new(robot: R, gains: De99Gains<N, P>, theta_hat0: Vector<P>) -> Self {
        let mut law = Self {
            robot,
            kp: gains.kp,
            kd: gains.kd,
            lambda_p: gains.lambda_p,
            lambda_d: gains.lambda_d,
            epsilon: gains.epsilon,
            gamma: gains.gamma,
            theta_min: gains.theta_min,
            theta_max: gains.theta_max,
            theta_hat: theta_hat0,
        };
        law.theta_hat = law.clamp(&theta_hat0);
        law
    }

    fn clamp(&self, theta: &Vector<P>) -> Vector<P> {
        Vector::<P>::from_fn(|j, _| theta[j].clamp(self.theta_min[j], self.theta_max[j]))
    }
}

impl<R: Robot<N, P>, const N: usize, const P: usize> ControlLaw<N, P> for De99<R, N, P> {
    fn variant(&self) -> Variant {
        Variant::De99
    }

    #[inline]
    fn step(&mut self, x: &LawInput<N>) -> Vector<N> {
        let d = &x.desired;
        let e = x.q - d.q;
        let de = x.dq - d.dq;
        // Desired everything: Yd = Y(qd, q̇d, q̈d).
        let yd = self.robot.regressor(&d.q, &d.dq, &d.ddq);
        let r = de + tanh_vec(&e) * self.epsilon;
        let u = yd * self.theta_hat
            - self
                .kp
                .component_mul(&tanh_vec(&self.lambda_p.component_mul(&e)))
            - self
                .kd
                .component_mul(&tanh_vec(&self.lambda_d.component_mul(&r)));
        let q = -self.gamma.component_mul(&(yd.transpose() * r));
        for j in 0..P {
            let t = self.theta_hat[j];
            let blocked =
                (t <= self.theta_min[j] && q[j] < 0.0) || (t >= self.theta_max[j] && q[j] > 0.0);
            if !blocked {
                self.theta_hat[j] = (t + x.dt * q[j]).clamp(self.theta_min[j], self.theta_max[j]);
            }
        }
        u
    }

    fn adaptation(&self) -> AdaptationState<P> {
        AdaptationState {
            theta_hat: self.theta_hat,
            phi: None,
        }
    }

    fn adopt_estimate(&mut self, theta_hat: &Vector<P>) {
        self.theta_hat = self.clamp(theta_hat);
    }
}
