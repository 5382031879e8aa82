//! Any serial arm of up to [`MAX_DOF`] revolute or prismatic joints, by its bodies and joints:
//! gravity, the mass matrix (CRBA), C(q, q̇) and C(q, q̇) q̇, inverse dynamics (RNEA), forward
//! dynamics (H⁻¹ through Cholesky) and the regressor of Property 5, linear in ten inertial
//! parameters per body plus one viscous friction coefficient per joint.
//!
//! The joint count is a run-time value (an arm comes from a URDF), the storage is fixed:
//! vectors and matrices hold [`MAX_DOF`] joints and [`MAX_PARAMETERS`] parameters and only the
//! first `dof` (and `parameters()`) entries are used; the others are left zero. Nothing
//! allocates.
//!
//! Frames: body i's frame is its joint's frame (URDF's child link frame); the base is body −1,
//! fixed, and gravity is given in its coordinates.

pub mod bounds;
pub mod robot;
pub mod spatial;
mod spectral;

pub use bounds::{BoundsError, ChainBounds};
use nalgebra::{SMatrix, SVector};
pub use robot::{ChainRobot, ChainRobotError};
use spatial::{Force, Inertia, Motion, Pose, Vec3, BODY_PARAMETERS};

/// The most joints an arm may have.
pub const MAX_DOF: usize = 8;
/// The most parameters the regressor has: ten per body and one friction coefficient per joint.
pub const MAX_PARAMETERS: usize = (BODY_PARAMETERS + 1) * MAX_DOF;
/// Standard gravity, m/s², as Pinocchio and most URDF tools take it.
pub const STANDARD_GRAVITY: f64 = 9.81;

/// Joint positions, velocities, accelerations or torques: the first `dof` entries are used.
pub type JointVector = SVector<f64, MAX_DOF>;
/// A joint-space matrix (H, C): the top-left `dof × dof` block is used.
pub type JointMatrix = SMatrix<f64, MAX_DOF, MAX_DOF>;
/// A parameter vector θ: the first `parameters()` entries are used.
pub type ParameterVector = SVector<f64, MAX_PARAMETERS>;
/// The regressor Y: the top-left `dof × parameters()` block is used.
pub type RegressorMatrix = SMatrix<f64, MAX_DOF, MAX_PARAMETERS>;

/// How a joint moves its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// About its axis (URDF revolute and continuous), q in rad.
    Revolute,
    /// Along its axis, q in m.
    Prismatic,
}

/// One joint of the chain and the body it moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainJoint {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// The unit axis, in the joint's frame.
    pub axis: Vec3,
    /// The joint's frame at q = 0 in the previous body's frame (the base's for the first).
    pub origin: Pose,
    /// The body the joint moves, everything rigidly attached to it included, in its frame.
    pub body: Inertia,
    /// The viscous friction coefficient (URDF `<dynamics damping>`), N·m·s/rad or N·s/m.
    pub damping: f64,
}

impl ChainJoint {
    /// The joint's motion subspace S: the body's motion per unit q̇.
    #[inline]
    fn subspace(&self) -> Motion {
        match self.kind {
            JointKind::Revolute => Motion {
                angular: self.axis,
                linear: Vec3::zeros(),
            },
            JointKind::Prismatic => Motion {
                angular: Vec3::zeros(),
                linear: self.axis,
            },
        }
    }

    /// The body's frame in the previous body's frame at joint position q.
    #[inline]
    fn pose(&self, q: f64) -> Pose {
        match self.kind {
            JointKind::Revolute => Pose {
                rotation: self.origin.rotation * Pose::rotation_about(&self.axis, q),
                translation: self.origin.translation,
            },
            JointKind::Prismatic => Pose {
                rotation: self.origin.rotation,
                translation: self.origin.translation + self.origin.rotation * self.axis * q,
            },
        }
    }
}

/// Why a chain cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChainError {
    /// No joint at all.
    #[error("the arm has no moving joint")]
    NoJoints,
    /// More than [`MAX_DOF`] joints.
    #[error("the arm has {0} moving joints; torqueloop carries at most {MAX_DOF}")]
    TooManyJoints(usize),
    /// A joint axis of zero length or not finite.
    #[error("joint {0}'s axis is not a direction (zero or not finite)")]
    BadAxis(usize),
    /// A body of negative mass.
    #[error("joint {0} moves a body of negative mass")]
    NegativeMass(usize),
    /// A value that is NaN or infinite.
    #[error("joint {0} has a value that is not finite (origin, inertia or damping)")]
    NotFinite(usize),
}

/// A serial arm: joints base to tip, each with the body it moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SerialChain {
    dof: usize,
    joints: [ChainJoint; MAX_DOF],
    /// Gravity's acceleration in the base frame (m/s²), (0, 0, −9.81) for a URDF.
    gravity: Vec3,
}

/// Per-body quantities of one pass along the chain.
struct Pass {
    poses: [Pose; MAX_DOF],
    velocities: [Motion; MAX_DOF],
    accelerations: [Motion; MAX_DOF],
}

impl SerialChain {
    /// A chain of `joints`, base to tip, under `gravity` (base frame, m/s²). Axes are normalised.
    pub fn new(joints: &[ChainJoint], gravity: Vec3) -> Result<Self, ChainError> {
        if joints.is_empty() {
            return Err(ChainError::NoJoints);
        }
        if joints.len() > MAX_DOF {
            return Err(ChainError::TooManyJoints(joints.len()));
        }
        let unused = ChainJoint {
            kind: JointKind::Revolute,
            axis: Vec3::z(),
            origin: Pose::identity(),
            body: Inertia::zero(),
            damping: 0.0,
        };
        let mut stored = [unused; MAX_DOF];
        for (i, (slot, joint)) in stored.iter_mut().zip(joints).enumerate() {
            let norm = joint.axis.norm();
            if !(norm.is_finite() && norm > 1e-12) {
                return Err(ChainError::BadAxis(i));
            }
            let finite = joint.origin.rotation.iter().all(|x| x.is_finite())
                && joint.origin.translation.iter().all(|x| x.is_finite())
                && joint.body.parameters().iter().all(|x| x.is_finite())
                && joint.damping.is_finite();
            if !finite {
                return Err(ChainError::NotFinite(i));
            }
            if joint.body.mass < 0.0 {
                return Err(ChainError::NegativeMass(i));
            }
            *slot = ChainJoint {
                axis: joint.axis / norm,
                ..*joint
            };
        }
        Ok(Self {
            dof: joints.len(),
            joints: stored,
            gravity,
        })
    }

    /// The number of joints, N.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The number of parameters of the regressor, P = 11 N.
    pub fn parameters(&self) -> usize {
        (BODY_PARAMETERS + 1) * self.dof
    }

    /// The joints, base to tip.
    pub fn joints(&self) -> &[ChainJoint] {
        &self.joints[..self.dof]
    }

    /// Gravity's acceleration in the base frame.
    pub fn gravity_vector(&self) -> Vec3 {
        self.gravity
    }

    /// θ: the ten inertial parameters of each body ([`Inertia::parameters`]), body by body, then
    /// the joints' viscous friction coefficients.
    pub fn parameter_vector(&self) -> ParameterVector {
        let mut theta = ParameterVector::zeros();
        for (i, joint) in self.joints().iter().enumerate() {
            for (k, p) in joint.body.parameters().into_iter().enumerate() {
                theta[BODY_PARAMETERS * i + k] = p;
            }
            theta[BODY_PARAMETERS * self.dof + i] = joint.damping;
        }
        theta
    }

    /// The velocities and accelerations of every body; `base_acceleration` is −gravity to
    /// include gravity, zero to leave it out.
    #[inline]
    fn forward_pass(
        &self,
        poses: &[Pose; MAX_DOF],
        dq: &JointVector,
        ddq: &JointVector,
        base_acceleration: Motion,
    ) -> Pass {
        let mut pass = Pass {
            poses: *poses,
            velocities: [Motion::zero(); MAX_DOF],
            accelerations: [Motion::zero(); MAX_DOF],
        };
        let (mut v_prev, mut a_prev) = (Motion::zero(), base_acceleration);
        for (i, joint) in self.joints().iter().enumerate() {
            let pose = poses[i];
            let s = joint.subspace();
            let joint_velocity = s.scaled(dq[i]);
            let v = pose.motion_to_child(&v_prev) + joint_velocity;
            let a =
                pose.motion_to_child(&a_prev) + s.scaled(ddq[i]) + v.cross_motion(&joint_velocity);
            pass.velocities[i] = v;
            pass.accelerations[i] = a;
            (v_prev, a_prev) = (v, a);
        }
        pass
    }

    /// Every body's frame in the previous one's at q: the only trigonometry of the algorithms,
    /// done once per call.
    #[inline]
    fn poses(&self, q: &JointVector) -> [Pose; MAX_DOF] {
        let mut poses = [Pose::identity(); MAX_DOF];
        for (i, joint) in self.joints().iter().enumerate() {
            poses[i] = joint.pose(q[i]);
        }
        poses
    }

    fn base_acceleration(&self, with_gravity: bool) -> Motion {
        Motion {
            angular: Vec3::zeros(),
            linear: if with_gravity {
                -self.gravity
            } else {
                Vec3::zeros()
            },
        }
    }

    /// The recursive Newton–Euler algorithm: H q̈ + C q̇ (+ g if `with_gravity`), without friction.
    #[inline]
    fn rnea(
        &self,
        poses: &[Pose; MAX_DOF],
        dq: &JointVector,
        ddq: &JointVector,
        with_gravity: bool,
    ) -> JointVector {
        let pass = self.forward_pass(poses, dq, ddq, self.base_acceleration(with_gravity));
        let mut tau = JointVector::zeros();
        let mut from_child = Force::default();
        for i in (0..self.dof).rev() {
            let (v, a) = (&pass.velocities[i], &pass.accelerations[i]);
            let body = &self.joints[i].body;
            let f = body.apply(a) + v.cross_force(&body.apply(v)) + from_child;
            tau[i] = self.joints[i].subspace().dot(&f);
            from_child = pass.poses[i].force_to_parent(&f);
        }
        tau
    }

    /// H q̈ + C(q, q̇) q̇ + g(q): the torque that gives `ddq` at (q, q̇), friction left out (as
    /// Pinocchio's RNEA).
    pub fn inverse_dynamics(
        &self,
        q: &JointVector,
        dq: &JointVector,
        ddq: &JointVector,
    ) -> JointVector {
        self.rnea(&self.poses(q), dq, ddq, true)
    }

    /// g(q), the gravity torques.
    pub fn gravity(&self, q: &JointVector) -> JointVector {
        let zero = JointVector::zeros();
        self.rnea(&self.poses(q), &zero, &zero, true)
    }

    /// C(q, q̇) q̇, the Coriolis and centrifugal torques.
    pub fn coriolis_torque(&self, q: &JointVector, dq: &JointVector) -> JointVector {
        self.rnea(&self.poses(q), dq, &JointVector::zeros(), false)
    }

    /// F q̇, the viscous friction torques.
    pub fn friction_torque(&self, dq: &JointVector) -> JointVector {
        let mut tau = JointVector::zeros();
        for (i, joint) in self.joints().iter().enumerate() {
            tau[i] = joint.damping * dq[i];
        }
        tau
    }

    /// F, the diagonal viscous friction matrix.
    pub fn friction_matrix(&self) -> JointMatrix {
        let mut f = JointMatrix::zeros();
        for (i, joint) in self.joints().iter().enumerate() {
            f[(i, i)] = joint.damping;
        }
        f
    }

    /// C(q, q̇) in Christoffel form (Ḣ = C + Cᵀ), column by column from the symmetric bilinear
    /// form b(x, y) whose quadratic form is C(q, x) x: column j is b(e_j, q̇), and
    /// b(x, y) = ½ (Q(x + y) − Q(x) − Q(y)) with Q(x) = C(q, x) x (2N + 1 passes).
    pub fn coriolis_matrix(&self, q: &JointVector, dq: &JointVector) -> JointMatrix {
        let mut c = JointMatrix::zeros();
        let poses = self.poses(q);
        let zero = JointVector::zeros();
        let quadratic = |x: &JointVector| self.rnea(&poses, x, &zero, false);
        let q_dq = quadratic(dq);
        for j in 0..self.dof {
            let mut e = JointVector::zeros();
            e[j] = 1.0;
            let q_e = quadratic(&e);
            let q_sum = quadratic(&(e + dq));
            let column = (q_sum - q_e - q_dq) * 0.5;
            for i in 0..self.dof {
                c[(i, j)] = column[i];
            }
        }
        c
    }

    /// H(q), the mass matrix, by the composite-rigid-body algorithm.
    pub fn mass_matrix(&self, q: &JointVector) -> JointMatrix {
        self.crba(&self.poses(q))
    }

    fn crba(&self, poses: &[Pose; MAX_DOF]) -> JointMatrix {
        let n = self.dof;
        let mut composite = [Inertia::zero(); MAX_DOF];
        for i in (0..n).rev() {
            composite[i] = self.joints[i].body;
            if i + 1 < n {
                let child = poses[i + 1].inertia_to_parent(&composite[i + 1]);
                composite[i] = composite[i].plus(&child);
            }
        }
        let mut h = JointMatrix::zeros();
        for i in 0..n {
            let mut f = composite[i].apply(&self.joints[i].subspace());
            h[(i, i)] = self.joints[i].subspace().dot(&f);
            for j in (0..i).rev() {
                f = poses[j + 1].force_to_parent(&f);
                let hij = self.joints[j].subspace().dot(&f);
                h[(i, j)] = hij;
                h[(j, i)] = hij;
            }
        }
        h
    }

    /// q̈ = H⁻¹ (τ − C q̇ − F q̇ − g): the forward dynamics, through a Cholesky factor of H.
    /// `None` if H(q) is not positive definite (a body of no mass where one must move).
    pub fn forward_dynamics(
        &self,
        q: &JointVector,
        dq: &JointVector,
        tau: &JointVector,
    ) -> Option<JointVector> {
        let poses = self.poses(q);
        let bias = self.rnea(&poses, dq, &JointVector::zeros(), true) + self.friction_torque(dq);
        let mut h = self.crba(&poses);
        let mut x = tau - bias;
        solve_positive_definite(&mut h, &mut x, self.dof).then_some(x)
    }

    /// Y(q, q̇, q̈), with Y θ = H q̈ + C q̇ + F q̇ + g (Property 5) for θ = [`Self::parameter_vector`].
    pub fn regressor(
        &self,
        q: &JointVector,
        dq: &JointVector,
        ddq: &JointVector,
    ) -> RegressorMatrix {
        let mut y = RegressorMatrix::zeros();
        self.regressor_into(q, dq, ddq, true, &mut y);
        y
    }

    /// The gravity regressor Y_g(q), with g(q) = Y_g(q) θ.
    pub fn gravity_regressor(&self, q: &JointVector) -> RegressorMatrix {
        let zero = JointVector::zeros();
        let mut y = RegressorMatrix::zeros();
        self.regressor_into(q, &zero, &zero, true, &mut y);
        y
    }

    /// Writes Y(q, q̇, q̈) into `y` (whose unused entries are left as they are); gravity is in
    /// it when `with_gravity`.
    pub fn regressor_into(
        &self,
        q: &JointVector,
        dq: &JointVector,
        ddq: &JointVector,
        with_gravity: bool,
        y: &mut RegressorMatrix,
    ) {
        let n = self.dof;
        let pass = self.forward_pass(
            &self.poses(q),
            dq,
            ddq,
            self.base_acceleration(with_gravity),
        );
        for j in 0..n {
            // Body j's force per unit parameter, carried down to every joint that bears it.
            let mut columns =
                Inertia::regressor_columns(&pass.velocities[j], &pass.accelerations[j]);
            for i in (0..=j).rev() {
                let s = self.joints[i].subspace();
                for (k, column) in columns.iter_mut().enumerate() {
                    y[(i, BODY_PARAMETERS * j + k)] = s.dot(column);
                    if i > 0 {
                        *column = pass.poses[i].force_to_parent(column);
                    }
                }
            }
            for i in j + 1..n {
                for k in 0..BODY_PARAMETERS {
                    y[(i, BODY_PARAMETERS * j + k)] = 0.0;
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                y[(i, BODY_PARAMETERS * n + j)] = if i == j { dq[i] } else { 0.0 };
            }
        }
    }

    /// Kinetic energy ½ q̇ᵀ H(q) q̇.
    pub fn kinetic_energy(&self, q: &JointVector, dq: &JointVector) -> f64 {
        0.5 * dq.dot(&(self.mass_matrix(q) * dq))
    }
}

/// Solves `a x = b` in place for the symmetric positive definite top-left `n × n` block of `a`
/// (Cholesky, `a` overwritten by its factor); false if the block is not positive definite.
fn solve_positive_definite(a: &mut JointMatrix, b: &mut JointVector, n: usize) -> bool {
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    // L y = b, then Lᵀ x = y.
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[(i, k)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[(k, i)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    true
}

#[cfg(test)]
mod bounds_tests;
#[cfg(test)]
mod tests;
