//! The structural bounds of Properties 1–4 and 6 for any chain, by a method that can only
//! over-estimate an upper bound and under-estimate a lower one: **norm propagation**.
//!
//! Every quantity of the Newton–Euler passes is replaced by an upper bound of its Euclidean norm,
//! carried along the chain with three facts that hold at every configuration: a rotation keeps a
//! vector's norm, ‖a × b‖ ≤ ‖a‖‖b‖, and the triangle inequality. A joint's offset enters by its
//! length ‖p‖ (plus the stroke of a prismatic joint), never by its direction, so the bounds hold
//! for every q at once; joint rates enter by a per-joint bound |q̇_k| ≤ v̄, |q̈_k| ≤ ā, a box that
//! contains the ball of Assumption 2 (‖q̇d‖ ≤ Bdv, ‖q̈d‖ ≤ Bda).
//!
//! - Bg_i (Property 4): the pass with gravity and q̇ = q̈ = 0.
//! - µM (Property 1): ‖H x‖ for ‖x‖∞ ≤ 1 is bounded by the pass with q̈ = x, no gravity, so
//!   λmax(H) ≤ ‖that bound‖₂.
//! - kC (Property 2.5): C(q, y) z is the symmetric bilinear form whose quadratic form is the
//!   pass's velocity-product torque; with y, z in the unit box the pass with |q̇_k| ≤ 1 bounds it,
//!   so ‖C(q, y) z‖ ≤ kC ‖y‖ ‖z‖ with kC = ‖that bound‖₂.
//! - µm (Property 1): q̇ᵀ H q̇ = Σ_j v_jᵀ I_j v_j ≥ min_j λmin(I_j) Σ_j ‖v_j‖², and
//!   q̇_j = S_jᵀ (v_j − X_j v_{j−1}), so ‖q̇‖ ≤ (1 + max_{j≥2} ‖X_j‖) ‖v‖: µm ≥
//!   min_j λmin(I_j) / (1 + max_j ‖X_j‖)², with I_j the 6×6 spatial inertia and ‖X_j‖ the norm
//!   of the joint's Plücker transform, (L + √(L² + 4)) / 2 for an offset of length L. It needs
//!   every body's spatial inertia positive definite (a body that is a point mass has none).
//! - BY_ij, BG_ij (Property 6): each regressor column's force and moment bounded at its body,
//!   then carried to joint i by the offsets between them.
//! - fm, fM (Property 3): the smallest and largest damping, exactly.
//!
//! Propagation is loose (kC by one to two orders of magnitude: it cannot see that a body's
//! gyroscopic terms have no component about its own joint's axis). For a chain of revolute
//! joints [`SerialChain::bounds`] also interpolates H and g exactly (the `spectral` module) and
//! keeps the better figure of the two; docs/robots.md gives both methods' tightness per arm.

use super::spatial::{Inertia, Mat3, BODY_PARAMETERS};
use super::{JointKind, JointVector, RegressorMatrix, SerialChain, MAX_DOF};
use nalgebra::{Matrix6, SymmetricEigen};

/// The bounds of Properties 1–4 of a chain (the first `dof` entries of `gravity` are used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainBounds {
    /// µm ≤ λmin(H(q)) for all q.
    pub mu_min: f64,
    /// µM ≥ λmax(H(q)) for all q.
    pub mu_max: f64,
    /// kC: ‖C(q, y) z‖ ≤ kC ‖y‖ ‖z‖.
    pub k_c: f64,
    /// fm, the smallest viscous friction coefficient.
    pub f_min: f64,
    /// fM, the largest.
    pub f_max: f64,
    /// Bg_i ≥ |g_i(q)| for all q.
    pub gravity: JointVector,
}

/// Why a chain's bounds cannot be given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsError {
    /// A prismatic joint without a finite stroke: its lever arm, hence gravity, is unbounded.
    #[error(
        "joint {0} is prismatic without finite position limits: the lever arm of the joints \
         before it, and so the gravity torque (Property 4), has no bound; give it <limit lower upper>"
    )]
    UnboundedStroke(usize),
}

/// Upper bounds of the norms of a body's motion: ω, v (its origin's), α and the linear
/// acceleration (with gravity when asked).
#[derive(Debug, Clone, Copy, Default)]
struct MotionNorms {
    angular_velocity: f64,
    linear_velocity: f64,
    angular_acceleration: f64,
    linear_acceleration: f64,
}

impl SerialChain {
    /// The length bound of each joint's offset from the previous body's origin: ‖p‖ plus the
    /// largest |q| of a prismatic joint. `stroke[i]` is joint i's max |q| (prismatic only).
    fn offset_bounds(&self, stroke: &[f64]) -> Result<[f64; MAX_DOF], BoundsError> {
        let mut lengths = [0.0; MAX_DOF];
        for (i, joint) in self.joints().iter().enumerate() {
            lengths[i] = joint.origin.translation.norm();
            if joint.kind == JointKind::Prismatic {
                let s = stroke.get(i).copied().unwrap_or(f64::INFINITY);
                if !s.is_finite() {
                    return Err(BoundsError::UnboundedStroke(i));
                }
                lengths[i] += s;
            }
        }
        Ok(lengths)
    }

    /// The part of gravity that acts on the first joint: a uniform field along a revolute
    /// joint's axis has no moment about it, and one across a prismatic joint's axis no force
    /// along it. The first joint's axis is fixed in the base frame, so this holds for every q.
    pub(super) fn gravity_on_first_joint(&self) -> f64 {
        let Some(first) = self.joints().first() else {
            return 0.0;
        };
        let axis = first.origin.rotation * first.axis;
        match first.kind {
            JointKind::Revolute => self.gravity.cross(&axis).norm() / axis.norm(),
            JointKind::Prismatic => self.gravity.dot(&axis).abs() / axis.norm(),
        }
    }

    /// Forward norm propagation with |q̇_k| ≤ `rate`, |q̈_k| ≤ `accel` and a base acceleration
    /// of norm `gravity`.
    fn motion_norms(
        &self,
        lengths: &[f64; MAX_DOF],
        rate: f64,
        accel: f64,
        gravity: f64,
    ) -> [MotionNorms; MAX_DOF] {
        let mut out = [MotionNorms::default(); MAX_DOF];
        let mut prev = MotionNorms {
            linear_acceleration: gravity,
            ..MotionNorms::default()
        };
        for (i, joint) in self.joints().iter().enumerate() {
            let l = lengths[i];
            let mut m = MotionNorms {
                angular_velocity: prev.angular_velocity,
                linear_velocity: prev.linear_velocity + l * prev.angular_velocity,
                angular_acceleration: prev.angular_acceleration,
                linear_acceleration: prev.linear_acceleration + l * prev.angular_acceleration,
            };
            // The velocity-product term v_i × S_i q̇_i is (X v_{i−1}) × S_i q̇_i: the joint's own
            // rate crosses only what it inherits (S × S = 0), so it is bounded before the joint's
            // own rate is added.
            match joint.kind {
                JointKind::Revolute => {
                    m.angular_acceleration += accel + m.angular_velocity * rate;
                    m.linear_acceleration += m.linear_velocity * rate;
                    m.angular_velocity += rate;
                }
                JointKind::Prismatic => {
                    m.linear_acceleration += accel + m.angular_velocity * rate;
                    m.linear_velocity += rate;
                }
            }
            out[i] = m;
            prev = m;
        }
        out
    }

    /// Backward norm propagation: per-joint bounds of the torque of the Newton–Euler pass whose
    /// body motions are bounded by `motion`.
    fn torque_norms(
        &self,
        lengths: &[f64; MAX_DOF],
        motion: &[MotionNorms; MAX_DOF],
    ) -> JointVector {
        let mut tau = JointVector::zeros();
        let (mut moment, mut force) = (0.0, 0.0);
        for i in (0..self.dof).rev() {
            let body = &self.joints[i].body;
            let m = &motion[i];
            let (mass, h, rot) = (
                body.mass,
                body.first_moment.norm(),
                spectral_norm(&body.rotational),
            );
            // I a: (I_O α + h × a, m a − h × α).
            let ia_moment = rot * m.angular_acceleration + h * m.linear_acceleration;
            let ia_force = mass * m.linear_acceleration + h * m.angular_acceleration;
            // v ×* (I v).
            let iv_moment = rot * m.angular_velocity + h * m.linear_velocity;
            let iv_force = mass * m.linear_velocity + h * m.angular_velocity;
            let vf_moment = m.angular_velocity * iv_moment + m.linear_velocity * iv_force;
            let vf_force = m.angular_velocity * iv_force;
            // Plus what the child passes on, already in this frame.
            moment += ia_moment + vf_moment;
            force += ia_force + vf_force;
            tau[i] = match self.joints[i].kind {
                JointKind::Revolute => moment,
                JointKind::Prismatic => force,
            };
            // To the parent's frame: the moment gains the offset's lever arm.
            moment += lengths[i] * force;
        }
        tau
    }

    /// The bounds of Properties 1–4, each the better of norm propagation and (for a chain of
    /// revolute joints) exact trigonometric interpolation. `stroke[i]` is the largest |q_i| of a
    /// prismatic joint i (its limits); revolute joints need none.
    pub fn bounds(&self, stroke: &[f64]) -> Result<ChainBounds, BoundsError> {
        let propagated = self.propagated_bounds(stroke)?;
        // Both methods bound: each figure is the better of the two.
        Ok(match self.spectral_bounds() {
            Some(s) => ChainBounds {
                mu_min: propagated.mu_min.max(s.mu_min),
                mu_max: propagated.mu_max.min(s.mu_max),
                k_c: propagated.k_c.min(s.k_c),
                gravity: propagated.gravity.zip_map(&s.gravity, f64::min),
                ..propagated
            },
            None => propagated,
        })
    }

    /// The bounds by norm propagation alone.
    pub(super) fn propagated_bounds(&self, stroke: &[f64]) -> Result<ChainBounds, BoundsError> {
        let lengths = self.offset_bounds(stroke)?;
        let n = self.dof;
        let g = self.gravity.norm();
        let mut gravity = self.torque_norms(&lengths, &self.motion_norms(&lengths, 0.0, 0.0, g));
        gravity[0] = self.torque_norms(
            &lengths,
            &self.motion_norms(&lengths, 0.0, 0.0, self.gravity_on_first_joint()),
        )[0];
        let inertia = self.torque_norms(&lengths, &self.motion_norms(&lengths, 0.0, 1.0, 0.0));
        let coriolis = self.torque_norms(&lengths, &self.motion_norms(&lengths, 1.0, 0.0, 0.0));
        // µm from the bodies' spatial inertias and the joints' transforms (see the module doc).
        let smallest_body = self
            .joints()
            .iter()
            .map(|j| spatial_min_eigenvalue(&j.body))
            .fold(f64::INFINITY, f64::min);
        let widest_transform = lengths[1..n]
            .iter()
            .map(|&l| 0.5 * (l + (l * l + 4.0).sqrt()))
            .fold(0.0, f64::max);
        let mu_min = (smallest_body / (1.0 + widest_transform).powi(2)).max(0.0);
        let damping = self.joints().iter().map(|j| j.damping);
        Ok(ChainBounds {
            mu_min,
            mu_max: inertia.norm(),
            k_c: coriolis.norm(),
            f_min: damping.clone().fold(f64::INFINITY, f64::min),
            f_max: damping.fold(f64::NEG_INFINITY, f64::max),
            gravity,
        })
    }

    /// BY_ij ≥ |Y_ij(q, q̇d, q̈d)| for every q, |q̇d_k| ≤ `velocity` and |q̈d_k| ≤ `acceleration`
    /// (Property 6b; the box contains Assumption 2's ball). With both zero, BG_ij (Property 6a).
    ///
    /// Each entry is the better of propagation and, for a chain of revolute joints, BG_ij by
    /// exact interpolation plus the propagated bound of the rest, Y − Y_g (which has no
    /// gravity). [`SerialChain::gravity_regressor_bounds`] gives BG alone, to compute once.
    pub fn regressor_bounds(
        &self,
        stroke: &[f64],
        velocity: f64,
        acceleration: f64,
    ) -> Result<RegressorMatrix, BoundsError> {
        let bg = self.gravity_regressor_bounds(stroke)?;
        self.regressor_bounds_given(stroke, velocity, acceleration, &bg)
    }

    /// BG_ij ≥ |Y_g,ij(q)| for every q (Property 6a): the better of propagation and exact
    /// interpolation (revolute chains; it costs up to a second at eight joints).
    pub fn gravity_regressor_bounds(&self, stroke: &[f64]) -> Result<RegressorMatrix, BoundsError> {
        let propagated = self.propagated_regressor_bounds(stroke, 0.0, 0.0, true)?;
        Ok(match self.spectral_gravity_regressor() {
            Some(spectral) => propagated.zip_map(&spectral, f64::min),
            None => propagated,
        })
    }

    /// [`SerialChain::regressor_bounds`] with BG already computed.
    pub fn regressor_bounds_given(
        &self,
        stroke: &[f64],
        velocity: f64,
        acceleration: f64,
        gravity_bounds: &RegressorMatrix,
    ) -> Result<RegressorMatrix, BoundsError> {
        let whole = self.propagated_regressor_bounds(stroke, velocity, acceleration, true)?;
        let motion = self.propagated_regressor_bounds(stroke, velocity, acceleration, false)?;
        Ok(whole.zip_map(&(gravity_bounds + motion), f64::min))
    }

    /// The regressor bounds by propagation alone, with or without gravity.
    fn propagated_regressor_bounds(
        &self,
        stroke: &[f64],
        velocity: f64,
        acceleration: f64,
        with_gravity: bool,
    ) -> Result<RegressorMatrix, BoundsError> {
        let lengths = self.offset_bounds(stroke)?;
        let (g, g_first) = if with_gravity {
            (self.gravity.norm(), self.gravity_on_first_joint())
        } else {
            (0.0, 0.0)
        };
        let motion = self.motion_norms(&lengths, velocity, acceleration, g);
        // The first joint's row sees only the part of gravity that acts on it.
        let first_row = self.motion_norms(&lengths, velocity, acceleration, g_first);
        let n = self.dof;
        let mut by = RegressorMatrix::zeros();
        for j in 0..n {
            let (all_rows, row_0) = (column_bounds(&motion[j]), column_bounds(&first_row[j]));
            for k in 0..BODY_PARAMETERS {
                let mut lever = 0.0;
                for i in (0..=j).rev() {
                    let (moment, force) = if i == 0 { row_0[k] } else { all_rows[k] };
                    by[(i, BODY_PARAMETERS * j + k)] = match self.joints[i].kind {
                        JointKind::Revolute => moment + lever * force,
                        JointKind::Prismatic => force,
                    };
                    lever += lengths[i];
                }
            }
        }
        for i in 0..n {
            by[(i, BODY_PARAMETERS * n + i)] = velocity;
        }
        Ok(by)
    }
}

/// (moment, force) bounds of the ten columns of `Inertia::regressor_columns` of a body whose
/// motion is bounded by `m`.
fn column_bounds(m: &MotionNorms) -> [(f64, f64); BODY_PARAMETERS] {
    let (w, u, al, a) = (
        m.angular_velocity,
        m.linear_velocity,
        m.angular_acceleration,
        m.linear_acceleration,
    );
    let mass = (0.0, a + w * u);
    let first_moment = (a + 2.0 * w * u, al + w * w);
    let rotational = (al + w * w, 0.0);
    [
        mass,
        first_moment,
        first_moment,
        first_moment,
        rotational,
        rotational,
        rotational,
        rotational,
        rotational,
        rotational,
    ]
}

/// ‖A‖₂ of a symmetric 3×3 matrix.
fn spectral_norm(a: &Mat3) -> f64 {
    SymmetricEigen::new(*a)
        .eigenvalues
        .iter()
        .fold(0.0_f64, |m, e| m.max(e.abs()))
}

/// λmin of a body's 6×6 spatial inertia [[I_O, [h]×], [[h]×ᵀ, m 1]].
fn spatial_min_eigenvalue(body: &Inertia) -> f64 {
    let hx = body.first_moment.cross_matrix();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&body.rotational);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx.transpose());
    m.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Mat3::identity() * body.mass));
    SymmetricEigen::new(m)
        .eigenvalues
        .iter()
        .fold(f64::INFINITY, |a, &e| a.min(e))
}
