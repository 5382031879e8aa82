//! The bounds are bounds: no sampled state, rate or direction exceeds them.

use super::spatial::{Mat3, Vec3, BODY_PARAMETERS};
use super::tests::{paper_chain, skew_chain, skew_chain_of, Numbers};
use super::*;
use crate::{Robot, TwoLinkArm};

/// Checks every bound of `chain` against `samples` random states; returns the sampled extremes
/// (λmin, λmax, ‖C(q, y) z‖ max) to compare tightness.
fn sampled_within(chain: &SerialChain, samples: usize, seed: u64) -> (f64, f64, f64) {
    let n = chain.dof();
    let stroke = [1.0; MAX_DOF];
    let b = chain.bounds(&stroke).unwrap();
    let (bdv, bda) = (1.5, 4.0);
    let by = chain.regressor_bounds(&stroke, bdv, bda).unwrap();
    let bg = chain.regressor_bounds(&stroke, 0.0, 0.0).unwrap();
    let mut r = Numbers(seed);
    let (mut lo, mut hi, mut kc) = (f64::INFINITY, 0.0_f64, 0.0_f64);
    for _ in 0..samples {
        // Revolute joints anywhere in [−π, π], prismatic ones within the stroke of 1.
        let mut q = r.vector(n, 1.0);
        for (x, joint) in q.iter_mut().zip(chain.joints()) {
            if joint.kind == JointKind::Revolute {
                *x *= std::f64::consts::PI;
            }
        }
        let h = chain.mass_matrix(&q);
        let block = h.view((0, 0), (n, n)).into_owned();
        let eig = nalgebra::SymmetricEigen::new(block).eigenvalues;
        lo = lo.min(eig.min());
        hi = hi.max(eig.max());
        let g = chain.gravity(&q);
        for i in 0..n {
            assert!(
                g[i].abs() <= b.gravity[i] * (1.0 + 1e-12) + 1e-12,
                "g{i} {} > {}",
                g[i],
                b.gravity[i]
            );
        }
        // C(q, y) z for unit y, z.
        let (mut y, mut z) = (r.vector(n, 1.0), r.vector(n, 1.0));
        y /= y.norm();
        z /= z.norm();
        let cz = chain.coriolis_matrix(&q, &y) * z;
        kc = kc.max(cz.norm());
        // And the best single row: max over y, z of |yᵀ C_i z| is ‖C_i‖₂, with
        // (C_i)_jk = c_ijk the Christoffel symbols (column k of C(q, e_j)).
        let symbols: Vec<JointMatrix> = (0..n)
            .map(|j| {
                chain.coriolis_matrix(
                    &q,
                    &JointVector::from_fn(|k, _| f64::from(u8::from(k == j))),
                )
            })
            .collect();
        for i in 0..n {
            let row = nalgebra::DMatrix::from_fn(n, n, |j, k| symbols[j][(i, k)]);
            kc = kc.max(row.singular_values().max());
        }
        // Y at (q, q̇d, q̈d) with ‖q̇d‖ ≤ Bdv, ‖q̈d‖ ≤ Bda.
        let (mut dq, mut ddq) = (r.vector(n, 1.0), r.vector(n, 1.0));
        dq *= bdv * r.next() / dq.norm();
        ddq *= bda * r.next() / ddq.norm();
        let yq = chain.regressor(&q, &dq, &ddq);
        let yg = chain.gravity_regressor(&q);
        for i in 0..n {
            for k in 0..chain.parameters() {
                assert!(
                    yq[(i, k)].abs() <= by[(i, k)] * (1.0 + 1e-12) + 1e-12,
                    "Y[{i},{k}] {} > {}",
                    yq[(i, k)],
                    by[(i, k)]
                );
                assert!(
                    yg[(i, k)].abs() <= bg[(i, k)] * (1.0 + 1e-12) + 1e-12,
                    "Yg[{i},{k}] {} > {}",
                    yg[(i, k)],
                    bg[(i, k)]
                );
            }
        }
    }
    assert!(
        b.mu_min <= lo && b.mu_min > 0.0,
        "µm {} vs sampled {lo}",
        b.mu_min
    );
    assert!(b.mu_max >= hi, "µM {} vs sampled {hi}", b.mu_max);
    assert!(b.k_c >= kc, "kC {} vs sampled {kc}", b.k_c);
    (lo, hi, kc)
}

#[test]
fn the_bounds_hold_at_every_sampled_state_of_chains_of_one_to_eight_joints() {
    for n in 1..=MAX_DOF {
        sampled_within(&skew_chain(n, 40 + n as u64), 2000, n as u64);
    }
}

#[test]
fn the_spectral_bounds_hold_on_revolute_chains_and_tighten_the_propagated_ones() {
    for n in 1..=MAX_DOF {
        let chain = skew_chain_of(n, 70 + n as u64, false);
        let (lo, hi, kc) = sampled_within(&chain, 2000, 100 + n as u64);
        let spectral = chain
            .spectral_bounds()
            .expect("a revolute chain has spectral bounds");
        let p = chain.propagated_bounds(&[]).unwrap();
        eprintln!(
            "n = {n}: µm {:.3e} (spectral {:.3e}, sampled {lo:.3e}), µM {:.3} ({:.3}, {hi:.3}), kC {:.3} ({:.3}, {kc:.3})",
            p.mu_min, spectral.mu_min, p.mu_max, spectral.mu_max, p.k_c, spectral.k_c
        );
        let b = chain.bounds(&[]).unwrap();
        assert_eq!(b.mu_max, spectral.mu_max.min(p.mu_max));
        assert_eq!(b.k_c, spectral.k_c.min(p.k_c));
        // Exact interpolation sees the axes: on these chains it is 10–60 times tighter than
        // propagation on kC (docs/robots.md, "Bounds", has the figures on real arms).
        if n >= 2 {
            assert!(
                spectral.k_c < p.k_c / 10.0,
                "kC {} vs propagated {}",
                spectral.k_c,
                p.k_c
            );
        }
        assert!(
            spectral.mu_max <= p.mu_max,
            "µM {} vs propagated {}",
            spectral.mu_max,
            p.mu_max
        );
    }
}

#[test]
fn a_vertical_first_axis_bears_no_gravity_and_every_bound_still_holds() {
    for n in [1, 3, 6] {
        // The skew chain with its first joint turned about the base's z axis, along gravity.
        let skew = skew_chain_of(n, 90 + n as u64, false);
        let mut joints = skew.joints().to_vec();
        joints[0].axis = Vec3::z();
        joints[0].origin.rotation = Mat3::identity();
        let chain = SerialChain::new(&joints, skew.gravity_vector()).unwrap();
        sampled_within(&chain, 2000, 200 + n as u64);
        let b = chain.bounds(&[]).unwrap();
        assert!(b.gravity[0] < 1e-8, "Bg1 {}", b.gravity[0]);
        let bg = chain.gravity_regressor_bounds(&[]).unwrap();
        for k in 0..chain.parameters() {
            assert!(bg[(0, k)] < 1e-8, "BG1,{k} {}", bg[(0, k)]);
        }
        // The interpolated BG left the first joint off its grids and still bounds every row.
        let spectral = chain.spectral_gravity_regressor().expect("revolute chain");
        for j in 0..n {
            for k in 0..BODY_PARAMETERS {
                for i in 0..=j {
                    let x = spectral[(i, BODY_PARAMETERS * j + k)];
                    assert!(x.is_finite(), "body {j} fits its grid: BG{i},{k} {x}");
                }
            }
        }
    }
}

#[test]
fn a_chain_with_a_prismatic_joint_keeps_the_propagated_bounds() {
    assert_eq!(skew_chain(4, 9).spectral_bounds(), None);
}

#[test]
fn on_the_papers_arm_the_bounds_hold_and_are_within_a_small_factor_of_the_papers() {
    let chain = paper_chain();
    let (lo, hi, kc) = sampled_within(&chain, 20_000, 3);
    let b = chain.bounds(&[]).unwrap();
    let paper = TwoLinkArm::paper().bounds();
    // Dense sampling finds the paper's own values (µm 0.0877, µM 2.533, kC ≤ 0.1455).
    assert!((lo - paper.mu_min).abs() < 1e-3 && (hi - paper.mu_max).abs() < 1e-3);
    assert!(kc <= paper.k_c);
    eprintln!("paper arm: µm {} (sampled {lo}), µM {} (sampled {hi}), kC {} (sampled {kc}, paper {}), Bg {:?} (paper {:?})",
        b.mu_min, b.mu_max, b.k_c, paper.k_c, &b.gravity.as_slice()[..2], paper.gravity.as_slice());
    // Norm propagation is conservative; how loose it is on this arm is pinned here so that a
    // change that loosens it shows (docs/robots.md, "Bounds").
    assert!(
        b.mu_min <= paper.mu_min && b.mu_min > paper.mu_min / 100.0,
        "{}",
        b.mu_min
    );
    assert!(
        b.mu_max >= paper.mu_max && b.mu_max < 10.0 * paper.mu_max,
        "{}",
        b.mu_max
    );
    // kC by exact interpolation is the paper's own 0.1455 (sampling finds 0.138), so that
    // Assumption 2 holds for the paper's trajectory from the URDF alone.
    assert!(
        b.k_c >= kc && (b.k_c - paper.k_c).abs() < 1e-6 * paper.k_c,
        "{}",
        b.k_c
    );
    for i in 0..2 {
        assert!(
            b.gravity[i] >= paper.gravity[i] - 1e-9 && b.gravity[i] < 2.0 * paper.gravity[i] + 1e-9
        );
    }
    assert_eq!((b.f_min, b.f_max), (0.175, 2.288));
}

#[test]
fn a_prismatic_joint_without_a_stroke_has_no_gravity_bound() {
    let chain = skew_chain(4, 9);
    assert_eq!(chain.joints()[2].kind, JointKind::Prismatic);
    let mut stroke = [1.0; MAX_DOF];
    stroke[2] = f64::INFINITY;
    assert_eq!(chain.bounds(&stroke), Err(BoundsError::UnboundedStroke(2)));
    assert_eq!(
        chain.regressor_bounds(&[], 1.0, 1.0),
        Err(BoundsError::UnboundedStroke(2))
    );
}
