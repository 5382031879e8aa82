//! The desired trajectory: eq. 30 generalised to `qd_i(t) = o_i + a_i sin(ω t + ψ_i)`.

use nalgebra::SVector;
use torqueloop_model::MotionBounds;

type Vector<const N: usize> = SVector<f64, N>;

/// qd(t), q̇d(t), q̈d(t) at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Desired<const N: usize> {
    /// qd (rad).
    pub q: Vector<N>,
    /// q̇d (rad/s).
    pub dq: Vector<N>,
    /// q̈d (rad/s²).
    pub ddq: Vector<N>,
}

/// A sinusoid per joint sharing one frequency. The paper's eq. 30 is offsets (π/2, 0),
/// amplitudes (1, 1), phases (0, π/2) (a cosine on joint 2) and ω = 1.2 rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SinusoidTrajectory<const N: usize> {
    /// o_i (rad).
    pub offset: Vector<N>,
    /// a_i (rad).
    pub amplitude: Vector<N>,
    /// ψ_i (rad).
    pub phase: Vector<N>,
    /// ω (rad/s).
    pub omega: f64,
}

impl SinusoidTrajectory<2> {
    /// Eq. 30: qd(t) = (π/2 + sin ωt, cos ωt), ω = 1.2 rad/s.
    pub fn paper() -> Self {
        use std::f64::consts::FRAC_PI_2;
        Self {
            offset: Vector::<2>::new(FRAC_PI_2, 0.0),
            amplitude: Vector::<2>::new(1.0, 1.0),
            phase: Vector::<2>::new(0.0, FRAC_PI_2),
            omega: 1.2,
        }
    }
}

impl<const N: usize> SinusoidTrajectory<N> {
    /// The desired state at time `t`: N `sin_cos` calls.
    #[inline]
    pub fn at(&self, t: f64) -> Desired<N> {
        self.at_joints(t, N)
    }

    /// [`SinusoidTrajectory::at`] for the first `joints` entries only, the others zero: a
    /// trajectory held at capacity for an arm of fewer joints costs only its joints.
    #[inline]
    pub fn at_joints(&self, t: f64, joints: usize) -> Desired<N> {
        let w = self.omega;
        let mut d = Desired {
            q: Vector::<N>::zeros(),
            dq: Vector::<N>::zeros(),
            ddq: Vector::<N>::zeros(),
        };
        for i in 0..joints.min(N) {
            let (s, c) = (w * t + self.phase[i]).sin_cos();
            let a = self.amplitude[i];
            d.q[i] = self.offset[i] + a * s;
            d.dq[i] = a * w * c;
            d.ddq[i] = -a * w * w * s;
        }
        d
    }

    /// The exact Bdv = sup ‖q̇d‖ and Bda = sup ‖q̈d‖ (Assumption 2).
    ///
    /// ‖q̇d‖² = ω² Σ a_i² cos²(ωt + ψ_i) = ω²/2 (Σ a_i² + Re(e^{2iωt} Σ a_i² e^{2iψ_i})), whose
    /// supremum is ω²/2 (Σ a_i² + |Σ a_i² e^{2iψ_i}|); the same holds for q̈d with ω⁴.
    pub fn motion_bounds(&self) -> MotionBounds {
        let (mut sum, mut re, mut im) = (0.0, 0.0, 0.0);
        for i in 0..N {
            let a2 = self.amplitude[i] * self.amplitude[i];
            sum += a2;
            re += a2 * (2.0 * self.phase[i]).cos();
            im += a2 * (2.0 * self.phase[i]).sin();
        }
        let peak = (0.5 * (sum + re.hypot(im))).max(0.0).sqrt();
        let w = self.omega.abs();
        MotionBounds {
            velocity: w * peak,
            acceleration: w * w * peak,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_trajectory_matches_eq_30_and_its_bounds() {
        let traj = SinusoidTrajectory::paper();
        let d = traj.at(0.7);
        let w: f64 = 1.2;
        assert!((d.q[0] - (std::f64::consts::FRAC_PI_2 + (w * 0.7).sin())).abs() < 1e-15);
        assert!((d.q[1] - (w * 0.7).cos()).abs() < 1e-15);
        assert!((d.dq[1] + w * (w * 0.7).sin()).abs() < 1e-15);
        assert!((d.ddq[1] + w * w * (w * 0.7).cos()).abs() < 1e-15);
        let b = traj.motion_bounds();
        assert!((b.velocity - 1.2).abs() < 1e-12);
        assert!((b.acceleration - 1.44).abs() < 1e-12);
    }

    #[test]
    fn motion_bounds_are_the_supremum_over_a_period() {
        let traj = SinusoidTrajectory::<2> {
            offset: Vector::<2>::zeros(),
            amplitude: Vector::<2>::new(0.7, 0.3),
            phase: Vector::<2>::new(0.4, 0.1),
            omega: 2.0,
        };
        let (mut v, mut a) = (0.0_f64, 0.0_f64);
        for k in 0..100_000 {
            let d = traj.at(k as f64 * std::f64::consts::PI / 100_000.0);
            v = v.max(d.dq.norm());
            a = a.max(d.ddq.norm());
        }
        let b = traj.motion_bounds();
        assert!(
            b.velocity >= v && b.velocity - v < 1e-6,
            "{} vs {v}",
            b.velocity
        );
        assert!(b.acceleration >= a && b.acceleration - a < 1e-6);
    }
}
