//! The arm as a simulated body: state, Coulomb friction, and RK4 integration under a held torque.

use crate::{Robot, Vector};

/// Coulomb friction `τ_c,i = f_c,i · tanh(q̇_i / v_s)`: a disturbance the controllers do not
/// model. The tanh with a small velocity scale `v_s` stands in for `sign` so that RK4 sees a
/// Lipschitz right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoulombFriction<const N: usize> {
    /// Per-joint Coulomb level (N·m).
    pub level: Vector<N>,
    /// Velocity scale of the smooth sign (rad/s).
    pub velocity_scale: f64,
}

impl<const N: usize> CoulombFriction<N> {
    /// No Coulomb friction.
    pub fn none() -> Self {
        Self {
            level: Vector::<N>::zeros(),
            velocity_scale: 0.01,
        }
    }

    /// The friction torque at joint velocity `dq`.
    #[inline]
    pub fn torque(&self, dq: &Vector<N>) -> Vector<N> {
        let scale = self.velocity_scale;
        Vector::<N>::from_fn(|i, _| self.level[i] * (dq[i] / scale).tanh())
    }

    fn is_zero(&self) -> bool {
        self.level.iter().all(|&f| f == 0.0)
    }
}

/// A robot with its state (q, q̇), integrated with classical RK4 while a torque is held
/// constant over a period (zero-order hold), in a fixed number of sub-steps.
///
/// Cost: `4 · substeps` evaluations of the forward dynamics per period; no allocation.
#[derive(Debug, Clone, Copy)]
pub struct Arm<R, const N: usize, const P: usize> {
    robot: R,
    q: Vector<N>,
    dq: Vector<N>,
    substeps: u32,
    coulomb: CoulombFriction<N>,
}

impl<R: Robot<N, P>, const N: usize, const P: usize> Arm<R, N, P> {
    /// An arm at rest-state `(q0, dq0)`, integrating each period in `substeps` RK4 steps
    /// (at least one).
    pub fn new(robot: R, q0: Vector<N>, dq0: Vector<N>, substeps: u32) -> Self {
        Self {
            robot,
            q: q0,
            dq: dq0,
            substeps: substeps.max(1),
            coulomb: CoulombFriction::none(),
        }
    }

    /// Adds the unmodelled Coulomb friction term.
    pub fn with_coulomb(mut self, coulomb: CoulombFriction<N>) -> Self {
        self.coulomb = coulomb;
        self
    }

    /// The robot model.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// Joint positions q (rad).
    pub fn position(&self) -> Vector<N> {
        self.q
    }

    /// Joint velocities q̇ (rad/s).
    pub fn velocity(&self) -> Vector<N> {
        self.dq
    }

    /// Sets the state, as a test or a reset does.
    pub fn set_state(&mut self, q: Vector<N>, dq: Vector<N>) {
        self.q = q;
        self.dq = dq;
    }

    /// The joint acceleration at state (q, q̇) under torque τ, Coulomb friction included.
    #[inline]
    pub fn acceleration(&self, q: &Vector<N>, dq: &Vector<N>, tau: &Vector<N>) -> Vector<N> {
        let net = if self.coulomb.is_zero() {
            *tau
        } else {
            tau - self.coulomb.torque(dq)
        };
        // Property 1 makes H positive definite; a non-physical parameter set is refused when
        // the arm is configured, so the fallback (no acceleration) is unreachable in practice.
        self.robot
            .forward_dynamics(q, dq, &net)
            .unwrap_or_else(Vector::<N>::zeros)
    }

    /// Integrates the arm over `period` seconds with the torque `tau` held (ZOH).
    pub fn advance(&mut self, tau: &Vector<N>, period: f64) {
        let h = period / f64::from(self.substeps);
        for _ in 0..self.substeps {
            let (q, dq) = (self.q, self.dq);
            let a1 = self.acceleration(&q, &dq, tau);
            let (q2, dq2) = (q + dq * (0.5 * h), dq + a1 * (0.5 * h));
            let a2 = self.acceleration(&q2, &dq2, tau);
            let (q3, dq3) = (q + dq2 * (0.5 * h), dq + a2 * (0.5 * h));
            let a3 = self.acceleration(&q3, &dq3, tau);
            let (q4, dq4) = (q + dq3 * h, dq + a3 * h);
            let a4 = self.acceleration(&q4, &dq4, tau);
            self.q = q + (dq + (dq2 + dq3) * 2.0 + dq4) * (h / 6.0);
            self.dq = dq + (a1 + (a2 + a3) * 2.0 + a4) * (h / 6.0);
        }
    }
}
