//! The paper's 2-DOF direct-drive arm (Section 6).

use crate::{Matrix, ModelBounds, MotionBounds, Robot, Vector};

/// The 2-revolute-joint direct-drive arm of the paper's Section 6, with viscous friction.
///
/// θ = (θ1 … θ7) as in Property 5: H = [[θ1 + 2θ2 cos q2, θ2 cos q2 + θ3], [θ2 cos q2 + θ3, θ3]],
/// F = diag(θ4, θ5), g = (θ6 sin q1 + θ7 sin(q1 + q2), θ7 sin(q1 + q2)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    theta: Vector<7>,
}

impl TwoLinkArm {
    /// The parameter values identified for the rig (Section 6).
    pub const PAPER_THETA: [f64; 7] = [2.351, 0.084, 0.102, 2.288, 0.175, 38.465, 1.825];

    /// The bounds of Properties 1–4 as Section 6 quotes them (rounded by the authors; µm is
    /// 0.0877… for θ itself). The conditions checker uses these by default, as the paper did.
    pub fn paper_quoted_bounds() -> ModelBounds<2> {
        ModelBounds {
            mu_min: 0.088,
            mu_max: 2.533,
            k_c: 0.1455,
            f_min: 0.175,
            f_max: 2.288,
            gravity: Vector::<2>::new(40.29, 1.825),
        }
    }

    /// The rig's arm with the paper's parameters.
    pub fn paper() -> Self {
        Self::new(Vector::<7>::from(Self::PAPER_THETA))
    }

    /// An arm with the given parameters. The caller is responsible for physical consistency
    /// (θ1 > θ3 + … so that H is positive definite); [`TwoLinkArm::is_physical`] checks it.
    pub fn new(theta: Vector<7>) -> Self {
        Self { theta }
    }

    /// Whether H(q) is positive definite for every q and the friction coefficients are positive.
    pub fn is_physical(&self) -> bool {
        let t = &self.theta;
        // det H = θ1θ3 − θ3² − θ2² cos² q2 > 0 for all q2, and θ3 > 0.
        t[2] > 0.0 && t[0] * t[2] - t[2] * t[2] - t[1] * t[1] > 0.0 && t[3] > 0.0 && t[4] > 0.0
    }
}

impl Robot<2, 7> for TwoLinkArm {
    fn parameters(&self) -> Vector<7> {
        self.theta
    }

    fn regressor(&self, q: &Vector<2>, dq: &Vector<2>, ddq: &Vector<2>) -> Matrix<2, 7> {
        let (s2, c2) = q[1].sin_cos();
        let s1 = q[0].sin();
        let s12 = (q[0] + q[1]).sin();
        Matrix::<2, 7>::from_row_slice(&[
            ddq[0],
            (2.0 * ddq[0] + ddq[1]) * c2 - dq[1] * (2.0 * dq[0] + dq[1]) * s2,
            ddq[1],
            dq[0],
            0.0,
            s1,
            s12,
            0.0,
            ddq[0] * c2 + dq[0] * dq[0] * s2,
            ddq[0] + ddq[1],
            0.0,
            dq[1],
            0.0,
            s12,
        ])
    }

    fn gravity_regressor(&self, q: &Vector<2>) -> Matrix<2, 7> {
        let s1 = q[0].sin();
        let s12 = (q[0] + q[1]).sin();
        let mut y = Matrix::<2, 7>::zeros();
        y[(0, 5)] = s1;
        y[(0, 6)] = s12;
        y[(1, 6)] = s12;
        y
    }

    fn inertia(&self, q: &Vector<2>) -> Matrix<2, 2> {
        let t = &self.theta;
        let c2 = q[1].cos();
        let off = t[1] * c2 + t[2];
        Matrix::<2, 2>::new(t[0] + 2.0 * t[1] * c2, off, off, t[2])
    }

    fn coriolis(&self, q: &Vector<2>, dq: &Vector<2>) -> Matrix<2, 2> {
        let h = self.theta[1] * q[1].sin();
        Matrix::<2, 2>::new(-h * dq[1], -h * (dq[0] + dq[1]), h * dq[0], 0.0)
    }

    fn viscous_friction(&self) -> Matrix<2, 2> {
        Matrix::<2, 2>::new(self.theta[3], 0.0, 0.0, self.theta[4])
    }

    fn gravity(&self, q: &Vector<2>) -> Vector<2> {
        let t = &self.theta;
        let s12 = (q[0] + q[1]).sin();
        Vector::<2>::new(t[5] * q[0].sin() + t[6] * s12, t[6] * s12)
    }

    fn bounds(&self) -> ModelBounds<2> {
        let t = &self.theta;
        // H depends on q2 only, through c = cos q2 ∈ [−1, 1]; its eigenvalues are those of a
        // symmetric 2×2 matrix, scanned densely over c (the extremes are at c = ±1 or inside).
        let (mut mu_min, mut mu_max) = (f64::INFINITY, 0.0_f64);
        const STEPS: usize = 4000;
        for k in 0..=STEPS {
            let c = -1.0 + 2.0 * k as f64 / STEPS as f64;
            let (a, b, d) = (t[0] + 2.0 * t[1] * c, t[1] * c + t[2], t[2]);
            let mean = 0.5 * (a + d);
            let radius = (0.25 * (a - d) * (a - d) + b * b).sqrt();
            mu_min = mu_min.min(mean - radius);
            mu_max = mu_max.max(mean + radius);
        }
        ModelBounds {
            mu_min,
            mu_max,
            // ‖C(x, y) z‖ = |θ2 sin x2| ‖(y2 z1 + (y1 + y2) z2, y1 z1)‖ ≤ √3 |θ2| ‖y‖ ‖z‖ by
            // Cauchy–Schwarz: the value the paper quotes (0.1455 = √3·0.084). It is valid but not
            // tight; the bilinear form's true largest gain is ≈ 1.6445 |θ2|.
            k_c: 3.0_f64.sqrt() * t[1].abs(),
            f_min: t[3].min(t[4]),
            f_max: t[3].max(t[4]),
            gravity: Vector::<2>::new(t[5].abs() + t[6].abs(), t[6].abs()),
        }
    }

    fn regressor_bounds(&self, motion: &MotionBounds) -> Matrix<2, 7> {
        let (bdv, bda) = (motion.velocity, motion.acceleration);
        let sqrt5 = 5.0_f64.sqrt();
        Matrix::<2, 7>::from_row_slice(&[
            bda,
            // |(2ÿ1 + ÿ2) cos w2 − x2(2x1 + x2) sin w2| ≤ √(5 Bda² + 5 Bdv⁴) (Cauchy–Schwarz),
            // √10 ω² for eq. 30, as in Section 6.
            sqrt5 * (bda * bda + bdv.powi(4)).sqrt(),
            bda,
            bdv,
            0.0,
            1.0,
            1.0,
            0.0,
            // Section 6 bounds |ÿ1 cos w2 + x1² sin w2| by ω² = max(Bda, Bdv²): exact for the
            // trajectory of eq. 30 (sup_t √(q̈d1² + q̇d1⁴) = ω²); see docs/paper.md.
            bda.max(bdv * bdv),
            2.0_f64.sqrt() * bda,
            0.0,
            bdv,
            0.0,
            1.0,
        ])
    }

    fn gravity_regressor_bounds(&self) -> Matrix<2, 7> {
        let mut b = Matrix::<2, 7>::zeros();
        b[(0, 5)] = 1.0;
        b[(0, 6)] = 1.0;
        b[(1, 6)] = 1.0;
        b
    }
}
