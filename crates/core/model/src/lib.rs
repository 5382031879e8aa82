//! Rigid-manipulator dynamics for torqueloop: the [`Robot`] trait (the paper's Properties 1–6),
//! the paper's 2-DOF direct-drive arm ([`TwoLinkArm`]) as the shipped instance, and an RK4
//! integrator that holds the torque over one sample period ([`Arm`]).
//!
//! Any serial arm of up to eight revolute or prismatic joints is a [`chain::SerialChain`]: the
//! same quantities by spatial-vector algorithms (RNEA, CRBA), with a regressor linear in ten
//! inertial parameters per body plus viscous friction. The URDF loader builds one.
//!
//! The crate is pure: no I/O, no allocation after construction, no `unsafe`. The same code runs
//! in the offline simulation, in the plant process and in the benchmarks.
//!
//! The model is `H(q) q̈ + C(q, q̇) q̇ + F q̇ + g(q) = τ − τ_c(q̇)` (eq. 1 of the paper, plus an
//! optional Coulomb term `τ_c` that the controllers do not model, as on the real rig).
//!
//! # Example
//!
//! ```
//! use torqueloop_model::{Arm, Robot, TwoLinkArm, Vector};
//!
//! let robot = TwoLinkArm::paper();
//! let mut arm = Arm::new(robot, Vector::<2>::zeros(), Vector::<2>::zeros(), 4);
//! // Hold the gravity torque at q = 0 for one 2.5 ms period: the arm stays put.
//! let tau = robot.gravity(&arm.position());
//! arm.advance(&tau, 0.0025);
//! assert!(arm.position().norm() < 1e-12);
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

mod arm;
pub mod chain;
mod two_link;

pub use arm::{Arm, CoulombFriction};
pub use two_link::TwoLinkArm;

use nalgebra::{SMatrix, SVector};

/// A column vector of `N` reals.
pub type Vector<const N: usize> = SVector<f64, N>;
/// An `R × C` real matrix.
pub type Matrix<const R: usize, const C: usize> = SMatrix<f64, R, C>;

/// The structural bounds of Properties 1–4 that the paper's conditions are written in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelBounds<const N: usize> {
    /// µm: lower bound of the eigenvalues of H(q) (Property 1).
    pub mu_min: f64,
    /// µM: upper bound of the eigenvalues of H(q) (Property 1).
    pub mu_max: f64,
    /// kC: ‖C(x, y) z‖ ≤ kC ‖y‖ ‖z‖ (Property 2.5).
    pub k_c: f64,
    /// fm: smallest viscous friction coefficient (Property 3).
    pub f_min: f64,
    /// fM: largest viscous friction coefficient (Property 3).
    pub f_max: f64,
    /// Bgi: |g_i(q)| ≤ Bgi for all q (Property 4).
    pub gravity: Vector<N>,
}

/// Bounds on the desired motion (Assumption 2): ‖q̇d(t)‖ ≤ Bdv and ‖q̈d(t)‖ ≤ Bda for all t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionBounds {
    /// Bdv, the bound of the desired velocity norm.
    pub velocity: f64,
    /// Bda, the bound of the desired acceleration norm.
    pub acceleration: f64,
}

/// An `N`-joint serial manipulator whose dynamics are linear in `P` parameters (Property 5).
///
/// `H`, `C`, `F` and `g` are computed from the physical parameters directly, independently of
/// the regressor, so that `Y θ = H q̈ + C q̇ + F q̇ + g` is a property to test, not a definition.
pub trait Robot<const N: usize, const P: usize>: Copy + Send + Sync + 'static {
    /// θ, the parameter vector of Property 5.
    fn parameters(&self) -> Vector<P>;
    /// Y(q, q̇, q̈), the regressor of Property 5. Involves no parameter.
    fn regressor(&self, q: &Vector<N>, dq: &Vector<N>, ddq: &Vector<N>) -> Matrix<N, P>;
    /// The gravity part of the regressor, Y_g(q), with g(q) = Y_g(q) θ.
    fn gravity_regressor(&self, q: &Vector<N>) -> Matrix<N, P>;
    /// H(q), the inertia matrix.
    fn inertia(&self, q: &Vector<N>) -> Matrix<N, N>;
    /// C(q, q̇), the Coriolis/centrifugal matrix in Christoffel form (so that Ḣ = C + Cᵀ).
    fn coriolis(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N, N>;
    /// F, the diagonal viscous friction matrix.
    fn viscous_friction(&self) -> Matrix<N, N>;
    /// g(q), the gravity vector.
    fn gravity(&self, q: &Vector<N>) -> Vector<N>;
    /// The bounds of Properties 1–4 for these parameters.
    fn bounds(&self) -> ModelBounds<N>;
    /// BY_ij ≥ |Y_ij(w, q̇d(t), q̈d(t))| for all w and t (Property 6b), as the paper's Section 6
    /// takes them from Bdv and Bda. For the 2-DOF arm BY_22 holds along single-frequency
    /// sinusoids (eq. 30), not over the whole ball ‖x‖ ≤ Bdv, ‖y‖ ≤ Bda; see docs/paper.md.
    fn regressor_bounds(&self, motion: &MotionBounds) -> Matrix<N, P>;
    /// BG_ij ≥ |Y_g,ij(w)| for all w (Property 6a).
    fn gravity_regressor_bounds(&self) -> Matrix<N, P>;

    /// H q̈ + C q̇ + F q̇ + g: the torque that produces `ddq` at state (q, q̇), without friction
    /// other than viscous.
    fn inverse_dynamics(&self, q: &Vector<N>, dq: &Vector<N>, ddq: &Vector<N>) -> Vector<N> {
        self.inertia(q) * ddq
            + self.coriolis(q, dq) * dq
            + self.viscous_friction() * dq
            + self.gravity(q)
    }

    /// q̈ = H⁻¹ (τ − C q̇ − F q̇ − g): the forward dynamics. `None` only if H(q) is not positive
    /// definite, which Property 1 rules out for a valid parameter set.
    fn forward_dynamics(
        &self,
        q: &Vector<N>,
        dq: &Vector<N>,
        tau: &Vector<N>,
    ) -> Option<Vector<N>> {
        let rhs = tau - self.coriolis(q, dq) * dq - self.viscous_friction() * dq - self.gravity(q);
        self.inertia(q).cholesky().map(|h| h.solve(&rhs))
    }

    /// Kinetic energy ½ q̇ᵀ H(q) q̇.
    fn kinetic_energy(&self, q: &Vector<N>, dq: &Vector<N>) -> f64 {
        0.5 * dq.dot(&(self.inertia(q) * dq))
    }
}
