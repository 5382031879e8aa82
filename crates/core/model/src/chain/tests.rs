use super::spatial::Mat3;
use super::*;
use crate::{Robot, TwoLinkArm, Vector};

/// A small deterministic generator, so that every failure reproduces.
pub(crate) struct Numbers(pub(crate) u64);

impl Numbers {
    pub(crate) fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    pub(crate) fn vector(&mut self, n: usize, scale: f64) -> JointVector {
        let mut v = JointVector::zeros();
        for i in 0..n {
            v[i] = self.between(-scale, scale);
        }
        v
    }

    fn vec3(&mut self, scale: f64) -> Vec3 {
        Vec3::new(
            self.between(-scale, scale),
            self.between(-scale, scale),
            self.between(-scale, scale),
        )
    }
}

/// A chain of `n` joints in general position: skew axes, offsets and rotated bodies, with one
/// prismatic joint when `n ≥ 3`.
pub(crate) fn skew_chain(n: usize, seed: u64) -> SerialChain {
    skew_chain_of(n, seed, true)
}

/// [`skew_chain`], with the prismatic joint or with revolute joints only.
pub(crate) fn skew_chain_of(n: usize, seed: u64, with_prismatic: bool) -> SerialChain {
    let mut r = Numbers(seed);
    let joints: Vec<ChainJoint> = (0..n)
        .map(|i| {
            let rpy = [
                r.between(-3.0, 3.0),
                r.between(-1.5, 1.5),
                r.between(-3.0, 3.0),
            ];
            let com_rpy = [
                r.between(-3.0, 3.0),
                r.between(-1.5, 1.5),
                r.between(-3.0, 3.0),
            ];
            let principal = Vec3::new(r.between(0.01, 0.1), r.between(0.01, 0.1), 0.0);
            // A physical body: each principal moment at most the sum of the other two.
            let principal = Vec3::new(
                principal.x,
                principal.y,
                r.between((principal.x - principal.y).abs(), principal.x + principal.y),
            );
            ChainJoint {
                kind: if i == 2 && with_prismatic {
                    JointKind::Prismatic
                } else {
                    JointKind::Revolute
                },
                axis: r.vec3(1.0),
                origin: Pose::from_xyz_rpy(r.vec3(0.4).into(), rpy),
                body: Inertia::from_centre_of_mass(
                    r.between(0.5, 4.0),
                    r.vec3(0.2),
                    Pose::from_xyz_rpy([0.0; 3], com_rpy).rotation,
                    Mat3::from_diagonal(&principal),
                ),
                damping: r.between(0.0, 2.0),
            }
        })
        .collect();
    SerialChain::new(&joints, Vec3::new(0.0, 0.0, -STANDARD_GRAVITY)).unwrap()
}

/// The paper's arm as bodies and joints: two links in the vertical x–z plane turning about y,
/// hanging down at q = 0, with the masses and lengths that give θ exactly (m2 = 1 kg and
/// lc1 = 0.5 m chosen; the rest follows from θ).
pub(crate) fn paper_chain() -> SerialChain {
    let t = TwoLinkArm::PAPER_THETA;
    let g = STANDARD_GRAVITY;
    let m2 = 1.0;
    let lc1 = 0.5;
    let lc2 = t[6] / (m2 * g);
    let l1 = t[1] / (m2 * lc2);
    let m1 = (t[5] / g - m2 * l1) / lc1;
    let i2 = t[2] - m2 * lc2 * lc2;
    let i1 = t[0] - t[2] - m2 * l1 * l1 - m1 * lc1 * lc1;
    assert!(m1 > 0.0 && i1 > 0.0 && i2 > 0.0);
    let body = |m: f64, lc: f64, i: f64| {
        Inertia::from_centre_of_mass(
            m,
            Vec3::new(0.0, 0.0, -lc),
            Mat3::identity(),
            Mat3::from_diagonal_element(i),
        )
    };
    let joint = |z: f64, body: Inertia, damping: f64| ChainJoint {
        kind: JointKind::Revolute,
        axis: Vec3::y(),
        origin: Pose::from_xyz_rpy([0.0, 0.0, z], [0.0; 3]),
        body,
        damping,
    };
    SerialChain::new(
        &[
            joint(0.0, body(m1, lc1, i1), t[3]),
            joint(-l1, body(m2, lc2, i2), t[4]),
        ],
        Vec3::new(0.0, 0.0, -g),
    )
    .unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn the_paper_arm_as_a_chain_is_the_two_link_model() {
    let chain = paper_chain();
    let arm = TwoLinkArm::paper();
    let mut r = Numbers(7);
    for _ in 0..200 {
        let (q, dq, ddq) = (r.vector(2, 3.2), r.vector(2, 4.0), r.vector(2, 20.0));
        let (q2, dq2, ddq2) = (
            Vector::<2>::new(q[0], q[1]),
            Vector::<2>::new(dq[0], dq[1]),
            Vector::<2>::new(ddq[0], ddq[1]),
        );
        let (h, h2) = (chain.mass_matrix(&q), arm.inertia(&q2));
        let (c, c2) = (chain.coriolis_matrix(&q, &dq), arm.coriolis(&q2, &dq2));
        let (g, g2) = (chain.gravity(&q), arm.gravity(&q2));
        let y_theta = chain.regressor(&q, &dq, &ddq) * chain.parameter_vector();
        let y_theta2 = arm.regressor(&q2, &dq2, &ddq2) * arm.parameters();
        for i in 0..2 {
            assert!(close(g[i], g2[i], 1e-12), "g at {q:?}: {g:?} vs {g2:?}");
            assert!(
                close(y_theta[i], y_theta2[i], 1e-12),
                "Yθ: {y_theta:?} vs {y_theta2:?}"
            );
            for j in 0..2 {
                assert!(close(h[(i, j)], h2[(i, j)], 1e-12), "H: {h:?} vs {h2:?}");
                assert!(close(c[(i, j)], c2[(i, j)], 1e-12), "C: {c:?} vs {c2:?}");
            }
        }
    }
}

#[test]
fn the_regressor_times_the_parameters_is_the_inverse_dynamics_with_friction() {
    for n in 1..=MAX_DOF {
        let chain = skew_chain(n, 11 + n as u64);
        let theta = chain.parameter_vector();
        let mut r = Numbers(3 + n as u64);
        for _ in 0..20 {
            let (q, dq, ddq) = (r.vector(n, 3.0), r.vector(n, 2.0), r.vector(n, 5.0));
            let y_theta = chain.regressor(&q, &dq, &ddq) * theta;
            let tau = chain.inverse_dynamics(&q, &dq, &ddq) + chain.friction_torque(&dq);
            let by_parts = chain.mass_matrix(&q) * ddq
                + chain.coriolis_matrix(&q, &dq) * dq
                + chain.friction_matrix() * dq
                + chain.gravity(&q);
            let g_y = chain.gravity_regressor(&q) * theta;
            for i in 0..MAX_DOF {
                assert!(
                    close(y_theta[i], tau[i], 1e-10),
                    "n = {n}: {y_theta:?} vs {tau:?}"
                );
                assert!(
                    close(by_parts[i], tau[i], 1e-10),
                    "n = {n}: {by_parts:?} vs {tau:?}"
                );
                assert!(close(g_y[i], chain.gravity(&q)[i], 1e-10));
            }
            // Unused joints stay zero.
            assert!(tau.rows(n, MAX_DOF - n).iter().all(|&x| x == 0.0));
        }
    }
}

#[test]
fn the_coriolis_matrix_is_in_christoffel_form() {
    // Ḣ = C + Cᵀ, and C_ij = Σ_k Γ_ijk q̇_k with Γ from the derivatives of H (central
    // differences).
    let n = 6;
    let chain = skew_chain(n, 5);
    let mut r = Numbers(9);
    let step = 1e-6;
    for _ in 0..10 {
        let (q, dq) = (r.vector(n, 3.0), r.vector(n, 2.0));
        let dh = |k: usize| {
            let mut e = JointVector::zeros();
            e[k] = step;
            (chain.mass_matrix(&(q + e)) - chain.mass_matrix(&(q - e))) / (2.0 * step)
        };
        let partials: Vec<JointMatrix> = (0..n).map(dh).collect();
        let c = chain.coriolis_matrix(&q, &dq);
        for i in 0..n {
            for j in 0..n {
                let christoffel: f64 = (0..n)
                    .map(|k| {
                        0.5 * (partials[k][(i, j)] + partials[j][(i, k)] - partials[i][(j, k)])
                            * dq[k]
                    })
                    .sum();
                assert!(
                    (c[(i, j)] - christoffel).abs() < 1e-6,
                    "C[{i}{j}] {} vs {christoffel}",
                    c[(i, j)]
                );
                let h_dot: f64 = (0..n).map(|k| partials[k][(i, j)] * dq[k]).sum();
                assert!((h_dot - c[(i, j)] - c[(j, i)]).abs() < 1e-6);
            }
        }
        let c_dq = c * dq;
        let direct = chain.coriolis_torque(&q, &dq);
        assert!((c_dq - direct).norm() < 1e-12 * (1.0 + direct.norm()));
    }
}

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    for n in 1..=MAX_DOF {
        let chain = skew_chain(n, 100 + n as u64);
        let mut r = Numbers(1 + n as u64);
        let (q, dq, ddq) = (r.vector(n, 3.0), r.vector(n, 2.0), r.vector(n, 5.0));
        let tau = chain.inverse_dynamics(&q, &dq, &ddq) + chain.friction_torque(&dq);
        let back = chain
            .forward_dynamics(&q, &dq, &tau)
            .expect("H is positive definite");
        assert!(
            (back - ddq).norm() < 1e-9 * (1.0 + ddq.norm()),
            "n = {n}: {back:?} vs {ddq:?}"
        );
        let h = chain.mass_matrix(&q);
        assert!((h - h.transpose()).norm() < 1e-12);
        assert!(chain.kinetic_energy(&q, &dq) > 0.0);
    }
}

#[test]
fn a_chain_whose_body_has_no_mass_has_no_forward_dynamics() {
    let mut joints = paper_chain().joints().to_vec();
    joints[1].body = Inertia::zero();
    let chain = SerialChain::new(&joints, Vec3::new(0.0, 0.0, -STANDARD_GRAVITY)).unwrap();
    let zero = JointVector::zeros();
    assert_eq!(chain.forward_dynamics(&zero, &zero, &zero), None);
}

#[test]
fn chains_that_cannot_be_are_refused_by_name() {
    let g = Vec3::new(0.0, 0.0, -STANDARD_GRAVITY);
    assert_eq!(SerialChain::new(&[], g), Err(ChainError::NoJoints));
    let joint = paper_chain().joints()[0];
    assert_eq!(
        SerialChain::new(&[joint; 9], g),
        Err(ChainError::TooManyJoints(9))
    );
    let mut bad = joint;
    bad.axis = Vec3::zeros();
    assert_eq!(
        SerialChain::new(&[joint, bad], g),
        Err(ChainError::BadAxis(1))
    );
    let mut bad = joint;
    bad.damping = f64::NAN;
    assert_eq!(SerialChain::new(&[bad], g), Err(ChainError::NotFinite(0)));
    assert_eq!(
        ChainError::TooManyJoints(9).to_string(),
        "the arm has 9 moving joints; torqueloop carries at most 8"
    );
}
