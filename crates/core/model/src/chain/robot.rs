//! A [`SerialChain`] of a known joint count as a [`Robot`]: what the laws, the conditions
//! checker and the integrator are written against, at `N` joints and `P = 11 N` parameters fixed
//! at compile time (a caller picks `N` from the arm's joint count, 1 to [`MAX_DOF`]).

use super::bounds::{BoundsError, ChainBounds};
use super::{JointVector, RegressorMatrix, SerialChain, MAX_DOF};
use crate::{Matrix, ModelBounds, MotionBounds, Robot, Vector};

/// Why a chain cannot be a `ChainRobot<N, P>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChainRobotError {
    /// `N` or `P` is not the chain's.
    #[error("a chain of {dof} joints and {parameters} parameters is not a robot of {n} joints and {p} parameters")]
    Size {
        /// The chain's joints.
        dof: usize,
        /// The chain's parameters.
        parameters: usize,
        /// The `N` asked for.
        n: usize,
        /// The `P` asked for.
        p: usize,
    },
    /// Its bounds cannot be given.
    #[error(transparent)]
    Bounds(#[from] BoundsError),
}

/// A chain with its bounds computed once (they cost up to a second at eight joints).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainRobot<const N: usize, const P: usize> {
    chain: SerialChain,
    stroke: [f64; MAX_DOF],
    bounds: ChainBounds,
    /// BG, computed once: the regressor bounds of every motion build on it.
    gravity_regressor_bounds: RegressorMatrix,
}

fn joints<const N: usize>(v: &Vector<N>) -> JointVector {
    let mut out = JointVector::zeros();
    out.fixed_rows_mut::<N>(0).copy_from(v);
    out
}

fn first<const N: usize>(v: &JointVector) -> Vector<N> {
    v.fixed_rows::<N>(0).into_owned()
}

impl<const N: usize, const P: usize> ChainRobot<N, P> {
    /// `chain` as a robot; `stroke[i]` is the largest |q_i| of a prismatic joint i.
    pub fn new(chain: SerialChain, stroke: &[f64]) -> Result<Self, ChainRobotError> {
        if chain.dof() != N || chain.parameters() != P {
            return Err(ChainRobotError::Size {
                dof: chain.dof(),
                parameters: chain.parameters(),
                n: N,
                p: P,
            });
        }
        let mut kept = [0.0; MAX_DOF];
        for (k, s) in kept.iter_mut().zip(stroke) {
            *k = *s;
        }
        let bounds = chain.bounds(&kept)?;
        let gravity_regressor_bounds = chain.gravity_regressor_bounds(&kept)?;
        Ok(Self {
            chain,
            stroke: kept,
            bounds,
            gravity_regressor_bounds,
        })
    }
}

impl<const N: usize, const P: usize> Robot<N, P> for ChainRobot<N, P> {
    fn parameters(&self) -> Vector<P> {
        self.chain
            .parameter_vector()
            .fixed_rows::<P>(0)
            .into_owned()
    }

    fn regressor(&self, q: &Vector<N>, dq: &Vector<N>, ddq: &Vector<N>) -> Matrix<N, P> {
        self.chain
            .regressor(&joints(q), &joints(dq), &joints(ddq))
            .fixed_view::<N, P>(0, 0)
            .into_owned()
    }

    fn gravity_regressor(&self, q: &Vector<N>) -> Matrix<N, P> {
        self.chain
            .gravity_regressor(&joints(q))
            .fixed_view::<N, P>(0, 0)
            .into_owned()
    }

    fn inertia(&self, q: &Vector<N>) -> Matrix<N, N> {
        self.chain
            .mass_matrix(&joints(q))
            .fixed_view::<N, N>(0, 0)
            .into_owned()
    }

    fn coriolis(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N, N> {
        self.chain
            .coriolis_matrix(&joints(q), &joints(dq))
            .fixed_view::<N, N>(0, 0)
            .into_owned()
    }

    fn viscous_friction(&self) -> Matrix<N, N> {
        self.chain
            .friction_matrix()
            .fixed_view::<N, N>(0, 0)
            .into_owned()
    }

    fn gravity(&self, q: &Vector<N>) -> Vector<N> {
        first(&self.chain.gravity(&joints(q)))
    }

    fn bounds(&self) -> ModelBounds<N> {
        let b = &self.bounds;
        ModelBounds {
            mu_min: b.mu_min,
            mu_max: b.mu_max,
            k_c: b.k_c,
            f_min: b.f_min,
            f_max: b.f_max,
            gravity: first(&b.gravity),
        }
    }

    fn regressor_bounds(&self, motion: &MotionBounds) -> Matrix<N, P> {
        // The strokes were accepted at construction, so the bounds exist.
        self.chain
            .regressor_bounds_given(
                &self.stroke,
                motion.velocity,
                motion.acceleration,
                &self.gravity_regressor_bounds,
            )
            .map(|by| by.fixed_view::<N, P>(0, 0).into_owned())
            .unwrap_or_else(|_| Matrix::<N, P>::repeat(f64::INFINITY))
    }

    fn gravity_regressor_bounds(&self) -> Matrix<N, P> {
        self.gravity_regressor_bounds
            .fixed_view::<N, P>(0, 0)
            .into_owned()
    }

    fn inverse_dynamics(&self, q: &Vector<N>, dq: &Vector<N>, ddq: &Vector<N>) -> Vector<N> {
        let (dq, ddq) = (joints(dq), joints(ddq));
        first(
            &(self.chain.inverse_dynamics(&joints(q), &dq, &ddq) + self.chain.friction_torque(&dq)),
        )
    }

    fn forward_dynamics(
        &self,
        q: &Vector<N>,
        dq: &Vector<N>,
        tau: &Vector<N>,
    ) -> Option<Vector<N>> {
        self.chain
            .forward_dynamics(&joints(q), &joints(dq), &joints(tau))
            .map(|a| first(&a))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{paper_chain, skew_chain_of, Numbers};
    use super::*;

    fn agrees<const N: usize, const P: usize>(seed: u64) {
        let chain = skew_chain_of(N, seed, false);
        let robot = ChainRobot::<N, P>::new(chain, &[]).unwrap();
        let mut r = Numbers(seed);
        for _ in 0..20 {
            let (q, dq, ddq) = (
                first::<N>(&r.vector(N, 3.0)),
                first::<N>(&r.vector(N, 2.0)),
                first::<N>(&r.vector(N, 5.0)),
            );
            let direct = robot.inverse_dynamics(&q, &dq, &ddq);
            let by_regressor = robot.regressor(&q, &dq, &ddq) * robot.parameters();
            let by_trait = robot.inertia(&q) * ddq
                + robot.coriolis(&q, &dq) * dq
                + robot.viscous_friction() * dq
                + robot.gravity(&q);
            let scale = 1.0 + direct.norm();
            assert!((direct - by_regressor).norm() < 1e-10 * scale);
            assert!((direct - by_trait).norm() < 1e-10 * scale);
            let back = robot.forward_dynamics(&q, &dq, &direct).unwrap();
            assert!((back - ddq).norm() < 1e-8 * (1.0 + ddq.norm()));
        }
    }

    #[test]
    fn a_chain_robot_is_the_chain_through_the_robot_trait() {
        agrees::<1, 11>(5);
        agrees::<6, 66>(6);
        agrees::<7, 77>(7);
    }

    #[test]
    fn a_chain_is_refused_as_a_robot_of_another_size() {
        let e = ChainRobot::<3, 33>::new(paper_chain(), &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a chain of 2 joints and 22 parameters is not a robot of 3 joints and 33 parameters"
        );
    }
}
