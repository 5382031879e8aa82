//! The paper's Properties 1–6 for the 2-DOF arm, checked numerically for the paper's parameters
//! and for a second, perturbed but physical set; plus energy and convergence checks of the RK4
//! [`Arm`] integrator.

use nalgebra::SymmetricEigen;
use std::f64::consts::{FRAC_PI_2, PI};
use torqueloop_model::{Arm, CoulombFriction, Matrix, MotionBounds, Robot, TwoLinkArm, Vector};

type V2 = Vector<2>;
type M2 = Matrix<2, 2>;

/// A perturbed parameter set: every θj changed, still physical.
const PERTURBED_THETA: [f64; 7] = [3.1, 0.25, 0.3, 1.2, 0.9, 20.0, 3.5];

/// The paper's Ma of Section 6.
const MA: [f64; 7] = [2.939, 0.105, 0.127, 2.86, 0.219, 48.081, 2.281];

/// The paper's ω of eq. 30.
const OMEGA: f64 = 1.2;

fn arms() -> [(&'static str, TwoLinkArm); 2] {
    let perturbed = TwoLinkArm::new(Vector::<7>::from(PERTURBED_THETA));
    assert!(
        TwoLinkArm::paper().is_physical(),
        "the paper's arm must be physical"
    );
    assert!(
        perturbed.is_physical(),
        "the perturbed arm must be physical"
    );
    [("paper", TwoLinkArm::paper()), ("perturbed", perturbed)]
}

/// The arm with some parameters replaced.
fn with_theta(arm: &TwoLinkArm, changes: &[(usize, f64)]) -> TwoLinkArm {
    let mut t = arm.parameters();
    for &(j, v) in changes {
        t[j] = v;
    }
    TwoLinkArm::new(t)
}

/// A small deterministic generator (xorshift64*), so the suite needs no `rand`.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }

    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [−a, a).
    fn sym(&mut self, a: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        a * (2.0 * u - 1.0)
    }

    fn vec2(&mut self, a: f64) -> V2 {
        V2::new(self.sym(a), self.sym(a))
    }
}

/// Random states: |q| ≤ 10 rad, |q̇| ≤ 10 rad/s, |q̈| ≤ 50 rad/s² per component.
fn states(seed: u64, n: usize) -> Vec<(V2, V2, V2)> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| (rng.vec2(10.0), rng.vec2(10.0), rng.vec2(50.0)))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Property 5: linearity in the parameters
// ---------------------------------------------------------------------------------------------

#[test]
fn property_5_regressor_times_theta_is_inverse_dynamics() {
    for (name, arm) in arms() {
        let theta = arm.parameters();
        for (q, dq, ddq) in states(1, 2_000) {
            let y = arm.regressor(&q, &dq, &ddq);
            let lhs = y * theta;
            let rhs = arm.inverse_dynamics(&q, &dq, &ddq);
            // The size of the terms being summed, for a relative tolerance.
            let scale = (arm.inertia(&q).abs() * ddq.abs()
                + arm.coriolis(&q, &dq).abs() * dq.abs()
                + arm.viscous_friction().abs() * dq.abs()
                + arm.gravity(&q).abs())
            .norm();
            let err = (lhs - rhs).norm();
            assert!(
                err <= 1e-9 * (1.0 + scale),
                "{name}: Y θ = {lhs:?} but H q̈ + C q̇ + F q̇ + g = {rhs:?} at q = {q:?}, \
                 q̇ = {dq:?}, q̈ = {ddq:?}"
            );
        }
    }
}

#[test]
fn property_5_gravity_regressor() {
    let mut rng = Rng::new(2);
    for (name, arm) in arms() {
        let theta = arm.parameters();
        for _ in 0..2_000 {
            let q = rng.vec2(10.0);
            let g = arm.gravity(&q);
            let yg = arm.gravity_regressor(&q);
            let err = (yg * theta - g).norm();
            assert!(
                err <= 1e-12 * (1.0 + theta.norm()),
                "{name}: Y_g θ = {:?} but g = {g:?} at q = {q:?}",
                yg * theta
            );
            // The gravity regressor is the full regressor at rest.
            let y0 = arm.regressor(&q, &V2::zeros(), &V2::zeros());
            assert_eq!(y0, yg, "{name}: Y(q, 0, 0) ≠ Y_g(q) at q = {q:?}");
        }
    }
}

#[test]
fn property_5_regressor_involves_no_parameter() {
    let [(_, a), (_, b)] = arms();
    for (q, dq, ddq) in states(3, 500) {
        assert_eq!(
            a.regressor(&q, &dq, &ddq),
            b.regressor(&q, &dq, &ddq),
            "regressor depends on θ at q = {q:?}, q̇ = {dq:?}, q̈ = {ddq:?}"
        );
        assert_eq!(a.gravity_regressor(&q), b.gravity_regressor(&q));
    }
}

// ---------------------------------------------------------------------------------------------
// Property 2: the Coriolis matrix
// ---------------------------------------------------------------------------------------------

/// Ḣ(q, q̇) by central differences of H along q̇.
fn h_dot(arm: &TwoLinkArm, q: &V2, dq: &V2) -> M2 {
    let h = 1e-5;
    (arm.inertia(&(q + dq * h)) - arm.inertia(&(q - dq * h))) / (2.0 * h)
}

#[test]
fn property_2_1_and_2_2_skew_symmetry() {
    let mut rng = Rng::new(4);
    for (name, arm) in arms() {
        let t2 = arm.parameters()[1].abs();
        for (q, dq, _) in states(5, 2_000) {
            let hd = h_dot(&arm, &q, &dq);
            let c = arm.coriolis(&q, &dq);
            // Central-difference error ≈ h² ‖q̇‖³ θ2 / 6 per entry, plus rounding.
            let n = dq.norm();
            let entry_tol = 1e-9 * (1.0 + t2 * n * n * n);
            // 2.1: q̇ᵀ(½Ḣ − C)q̇ = 0.
            let form = dq.dot(&((hd * 0.5 - c) * dq));
            assert!(
                form.abs() <= entry_tol * n * n,
                "{name}: q̇ᵀ(½Ḣ − C)q̇ = {form:e} at q = {q:?}, q̇ = {dq:?}"
            );
            // 2.2: Ḣ = C + Cᵀ.
            let diff = (hd - (c + c.transpose())).abs().max();
            assert!(
                diff <= entry_tol,
                "{name}: Ḣ − (C + Cᵀ) has entry {diff:e} at q = {q:?}, q̇ = {dq:?}"
            );
            // Hence zᵀ(Ḣ − 2C)z = 0 for every z, not only z = q̇.
            let z = rng.vec2(10.0);
            let zf = z.dot(&((hd - c * 2.0) * z));
            assert!(
                zf.abs() <= 4.0 * entry_tol * z.norm_squared(),
                "{name}: zᵀ(Ḣ − 2C)z = {zf:e} at q = {q:?}, q̇ = {dq:?}, z = {z:?}"
            );
        }
    }
}

#[test]
fn property_2_3_and_2_4_bilinearity() {
    let mut rng = Rng::new(6);
    for (name, arm) in arms() {
        for _ in 0..2_000 {
            let (w, x, y, z) = (
                rng.vec2(10.0),
                rng.vec2(10.0),
                rng.vec2(10.0),
                rng.vec2(10.0),
            );
            let tol = 1e-12 * (1.0 + (x.norm() + y.norm()) * z.norm());
            // 2.3: C(w, x + y) z = C(w, x) z + C(w, y) z.
            let lhs = arm.coriolis(&w, &(x + y)) * z;
            let rhs = arm.coriolis(&w, &x) * z + arm.coriolis(&w, &y) * z;
            assert!(
                (lhs - rhs).norm() <= tol,
                "{name}: C(w, x + y) z ≠ C(w, x) z + C(w, y) z at w = {w:?}, x = {x:?}, \
                 y = {y:?}, z = {z:?}"
            );
            // 2.4: C(x, y) z = C(x, z) y.
            let a = arm.coriolis(&w, &y) * z;
            let b = arm.coriolis(&w, &z) * y;
            assert!(
                (a - b).norm() <= tol,
                "{name}: C(x, y) z = {a:?} ≠ C(x, z) y = {b:?} at x = {w:?}, y = {y:?}, z = {z:?}"
            );
        }
    }
}

#[test]
fn property_2_5_coriolis_bound() {
    let mut rng = Rng::new(7);
    for (name, arm) in arms() {
        let kc = arm.bounds().k_c;
        let t2 = arm.parameters()[1];
        for _ in 0..20_000 {
            let (x, y, z) = (rng.vec2(10.0), rng.vec2(10.0), rng.vec2(10.0));
            let lhs = (arm.coriolis(&x, &y) * z).norm();
            let rhs = kc * y.norm() * z.norm();
            assert!(
                lhs <= rhs * (1.0 + 1e-12),
                "{name}: ‖C(x, y) z‖ = {lhs:e} > kC ‖y‖ ‖z‖ = {rhs:e} at x = {x:?}, y = {y:?}, \
                 z = {z:?}"
            );
        }
        // The largest gain of (y, z) ↦ C(x, y) z over unit y, z, at |sin x2| = 1.
        let x = V2::new(0.0, FRAC_PI_2);
        let steps = 2_000;
        let mut gain = 0.0_f64;
        for i in 0..steps {
            let a = PI * i as f64 / steps as f64;
            let y = V2::new(a.cos(), a.sin());
            for j in 0..steps {
                let b = PI * j as f64 / steps as f64;
                let z = V2::new(b.cos(), b.sin());
                gain = gain.max((arm.coriolis(&x, &y) * z).norm());
            }
        }
        // kC = √3 θ2 bounds the gain by Cauchy–Schwarz on the entries, but the gain itself
        // is ≈ 1.6445 θ2: kC is valid and about 5 % conservative, not tight to 1 %.
        assert!(gain <= kc, "{name}: sampled gain {gain} exceeds kC = {kc}");
        assert!(
            gain >= 0.94 * kc,
            "{name}: kC = {kc} is loose: the gain of C is only {gain}"
        );
        assert!(
            (gain / t2.abs() - 1.644_49).abs() < 1e-4,
            "{name}: gain of C is {} θ2, expected ≈ 1.64449 θ2",
            gain / t2.abs()
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Property 1: bounds of the inertia matrix
// ---------------------------------------------------------------------------------------------

#[test]
fn property_1_inertia_eigenvalues() {
    let mut rng = Rng::new(8);
    for (name, arm) in arms() {
        let b = arm.bounds();
        assert!(
            b.mu_min > 0.0 && b.mu_min <= b.mu_max,
            "{name}: µm = {}, µM = {}",
            b.mu_min,
            b.mu_max
        );
        let mut qs: Vec<V2> = (0..5_000).map(|_| rng.vec2(10.0)).collect();
        qs.extend((0..=4_000).map(|i| V2::new(0.3, -PI + 2.0 * PI * i as f64 / 4_000.0)));
        qs.extend([V2::new(0.0, 0.0), V2::new(1.0, PI), V2::new(-2.0, -PI)]);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
        for q in qs {
            let h = arm.inertia(&q);
            assert_eq!(h, h.transpose(), "{name}: H({q:?}) not symmetric");
            let eig = SymmetricEigen::new(h).eigenvalues;
            for &l in eig.iter() {
                assert!(
                    l >= b.mu_min - 1e-12 && l <= b.mu_max + 1e-12,
                    "{name}: eigenvalue {l} of H at q = {q:?} outside [µm, µM] = [{}, {}]",
                    b.mu_min,
                    b.mu_max
                );
                lo = lo.min(l);
                hi = hi.max(l);
            }
            // Positive definiteness, independently of the eigen solver.
            assert!(
                h.cholesky().is_some(),
                "{name}: H({q:?}) not positive definite"
            );
        }
        assert!(
            (lo - b.mu_min).abs() < 1e-3,
            "{name}: µm = {} not tight (smallest eigenvalue seen {lo})",
            b.mu_min
        );
        assert!(
            (hi - b.mu_max).abs() < 1e-3,
            "{name}: µM = {} not tight (largest eigenvalue seen {hi})",
            b.mu_max
        );
    }
}

#[test]
fn paper_bounds_match_section_6() {
    let b = TwoLinkArm::paper().bounds();
    // (value, printed value, half a unit of the last printed digit)
    let checks = [
        // The paper prints 0.088; the exact minimum is 0.0877…, so allow 1e-3.
        ("µm", b.mu_min, 0.088, 1e-3),
        ("µM", b.mu_max, 2.533, 5e-4),
        ("kC", b.k_c, 0.1455, 5e-5),
        ("fm", b.f_min, 0.175, 5e-4),
        ("fM", b.f_max, 2.288, 5e-4),
        ("Bg1", b.gravity[0], 40.29, 5e-3),
        ("Bg2", b.gravity[1], 1.825, 5e-4),
    ];
    for (what, got, printed, tol) in checks {
        assert!(
            (got - printed).abs() < tol,
            "paper: {what} = {got}, the paper prints {printed}"
        );
    }
    assert!(
        b.mu_min < 0.088,
        "paper: the exact µm is 0.0877…, got {}",
        b.mu_min
    );
}

// ---------------------------------------------------------------------------------------------
// Properties 3, 4, 6: friction, gravity and regressor bounds
// ---------------------------------------------------------------------------------------------

#[test]
fn property_3_friction_bounds() {
    let mut rng = Rng::new(9);
    for (name, arm) in arms() {
        let b = arm.bounds();
        let f = arm.viscous_friction();
        for _ in 0..2_000 {
            let x = rng.vec2(10.0);
            let v = x.dot(&(f * x));
            let n2 = x.norm_squared();
            assert!(
                b.f_min * n2 * (1.0 - 1e-12) <= v && v <= b.f_max * n2 * (1.0 + 1e-12),
                "{name}: xᵀFx = {v} outside [fm, fM] ‖x‖² at x = {x:?}"
            );
        }
    }
}

#[test]
fn property_4_gravity_bounds() {
    let mut rng = Rng::new(10);
    for (name, arm) in arms() {
        let bg = arm.bounds().gravity;
        let mut peak = V2::zeros();
        let mut qs: Vec<V2> = (0..20_000).map(|_| rng.vec2(10.0)).collect();
        qs.push(V2::new(FRAC_PI_2, 0.0));
        for q in qs {
            let g = arm.gravity(&q);
            for i in 0..2 {
                assert!(
                    g[i].abs() <= bg[i] * (1.0 + 1e-12),
                    "{name}: |g{}(q)| = {} > Bg{} = {} at q = {q:?}",
                    i + 1,
                    g[i].abs(),
                    i + 1,
                    bg[i]
                );
                peak[i] = peak[i].max(g[i].abs());
            }
        }
        for i in 0..2 {
            assert!(
                peak[i] >= bg[i] * (1.0 - 1e-3),
                "{name}: Bg{} = {} not tight (peak {})",
                i + 1,
                bg[i],
                peak[i]
            );
        }
    }
}

/// The paper's desired trajectory (eq. 30): qd(t) = (π/2 + sin ωt, cos ωt).
fn desired(t: f64) -> (V2, V2, V2) {
    let (s, c) = (OMEGA * t).sin_cos();
    let w = OMEGA;
    (
        V2::new(FRAC_PI_2 + s, c),
        V2::new(w * c, -w * s),
        V2::new(-w * w * s, -w * w * c),
    )
}

#[test]
fn property_6_regressor_bounds() {
    let motion = MotionBounds {
        velocity: OMEGA,
        acceleration: OMEGA * OMEGA,
    };
    let mut rng = Rng::new(11);
    for (name, arm) in arms() {
        let bg = arm.gravity_regressor_bounds();
        let by = arm.regressor_bounds(&motion);
        for k in 0..20_000 {
            let w = rng.vec2(10.0);
            let yg = arm.gravity_regressor(&w);
            // Along the trajectory, plus random times.
            let t = if k % 2 == 0 {
                k as f64 * 1e-3
            } else {
                rng.sym(100.0)
            };
            let (_, x, y) = desired(t);
            assert!(
                x.norm() <= motion.velocity * (1.0 + 1e-12)
                    && y.norm() <= motion.acceleration * (1.0 + 1e-12),
                "trajectory exceeds its own motion bounds at t = {t}"
            );
            let yr = arm.regressor(&w, &x, &y);
            for i in 0..2 {
                for j in 0..7 {
                    assert!(
                        yg[(i, j)].abs() <= bg[(i, j)],
                        "{name}: |Y_g,{}{}(w)| = {} > BG = {} at w = {w:?}",
                        i + 1,
                        j + 1,
                        yg[(i, j)].abs(),
                        bg[(i, j)]
                    );
                    assert!(
                        yr[(i, j)].abs() <= by[(i, j)] * (1.0 + 1e-12),
                        "{name}: |Y_{}{}(w, x, y)| = {} > BY = {} at w = {w:?}, t = {t} \
                         (x = {x:?}, y = {y:?})",
                        i + 1,
                        j + 1,
                        yr[(i, j)].abs(),
                        by[(i, j)]
                    );
                }
            }
        }
        // Section 6: BΘa_D = Σj BY_ij Ma_j and BΘa_g = Σj BG_ij Ma_j.
        let ma = Vector::<7>::from(MA);
        let bd = by * ma;
        let bgm = bg * ma;
        for (what, got, paper) in [
            ("BΘa_D1", bd[0], 58.6872),
            ("BΘa_D2", bd[1], 2.9536),
            ("BΘa_g1", bgm[0], 50.362),
            ("BΘa_g2", bgm[1], 2.281),
        ] {
            assert!(
                (got - paper).abs() < 5e-5,
                "{name}: {what} = {got}, Section 6 gives {paper}"
            );
        }
    }
}

/// Eq. 30 generalised, qd_i(t) = a_i sin(ωt + ψ_i): BY also bounds the regressor along it, with
/// Bdv and Bda the exact suprema of ‖q̇d‖ and ‖q̈d‖ (Assumption 2).
#[test]
fn property_6_regressor_bounds_other_sinusoids() {
    let mut rng = Rng::new(16);
    let arm = TwoLinkArm::paper();
    let cases: [(f64, f64, f64, f64, f64); 5] = [
        (2.0, 0.5, 0.0, FRAC_PI_2, 1.2),
        (0.3, 1.5, 0.7, -0.2, 3.0),
        (1.0, 1.0, 0.0, 0.0, 0.5),
        (3.0, 3.0, 0.0, FRAC_PI_2, 2.0),
        (0.2, 0.1, 1.0, 2.0, 8.0),
    ];
    for (a1, a2, p1, p2, w) in cases {
        // sup_t ‖(a1 cos(ωt + ψ1), a2 cos(ωt + ψ2))‖.
        let (sum, re, im) = (
            a1 * a1 + a2 * a2,
            a1 * a1 * (2.0 * p1).cos() + a2 * a2 * (2.0 * p2).cos(),
            a1 * a1 * (2.0 * p1).sin() + a2 * a2 * (2.0 * p2).sin(),
        );
        let peak = (0.5 * (sum + f64::hypot(re, im))).sqrt();
        let motion = MotionBounds {
            velocity: w * peak,
            acceleration: w * w * peak,
        };
        let by = arm.regressor_bounds(&motion);
        for _ in 0..20_000 {
            let t = rng.sym(50.0);
            let q = rng.vec2(10.0);
            let (s1, c1) = (w * t + p1).sin_cos();
            let (s2, c2) = (w * t + p2).sin_cos();
            let x = V2::new(a1 * w * c1, a2 * w * c2);
            let y = V2::new(-a1 * w * w * s1, -a2 * w * w * s2);
            let yr = arm.regressor(&q, &x, &y);
            for i in 0..2 {
                for j in 0..7 {
                    assert!(
                        yr[(i, j)].abs() <= by[(i, j)] * (1.0 + 1e-12),
                        "a = ({a1}, {a2}), ψ = ({p1}, {p2}), ω = {w}: |Y_{}{}| = {} > BY = {} \
                         at w = {q:?}, t = {t}",
                        i + 1,
                        j + 1,
                        yr[(i, j)].abs(),
                        by[(i, j)]
                    );
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Forward dynamics
// ---------------------------------------------------------------------------------------------

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    let mut rng = Rng::new(12);
    for (name, arm) in arms() {
        for (q, dq, ddq) in states(13, 2_000) {
            let tau = arm.inverse_dynamics(&q, &dq, &ddq);
            let back = arm
                .forward_dynamics(&q, &dq, &tau)
                .unwrap_or_else(|| panic!("{name}: forward_dynamics None at q = {q:?}"));
            let err = (back - ddq).norm();
            assert!(
                err <= 1e-9 * (1.0 + ddq.norm()),
                "{name}: forward(inverse(q̈)) = {back:?} ≠ q̈ = {ddq:?} at q = {q:?}, q̇ = {dq:?}"
            );
            let tau2 = V2::new(rng.sym(200.0), rng.sym(20.0));
            let a = arm.forward_dynamics(&q, &dq, &tau2).expect("physical");
            let t_back = arm.inverse_dynamics(&q, &dq, &a);
            assert!(
                (t_back - tau2).norm() <= 1e-9 * (1.0 + tau2.norm() + tau.norm()),
                "{name}: inverse(forward(τ)) = {t_back:?} ≠ τ = {tau2:?} at q = {q:?}, q̇ = {dq:?}"
            );
        }
    }
}

#[test]
fn arm_acceleration_includes_coulomb() {
    let coulomb = CoulombFriction {
        level: V2::new(0.8, 0.1),
        velocity_scale: 0.05,
    };
    for (name, robot) in arms() {
        let arm = Arm::new(robot, V2::zeros(), V2::zeros(), 4).with_coulomb(coulomb);
        let plain = Arm::new(robot, V2::zeros(), V2::zeros(), 4);
        for (q, dq, ddq) in states(14, 500) {
            let tau = robot.inverse_dynamics(&q, &dq, &ddq);
            let a0 = plain.acceleration(&q, &dq, &tau);
            assert!(
                (a0 - ddq).norm() <= 1e-9 * (1.0 + ddq.norm()),
                "{name}: Arm::acceleration"
            );
            let a1 = arm.acceleration(&q, &dq, &(tau + coulomb.torque(&dq)));
            assert!(
                (a1 - ddq).norm() <= 1e-9 * (1.0 + ddq.norm()),
                "{name}: Coulomb torque not subtracted at q̇ = {dq:?}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Energy along Arm simulations
// ---------------------------------------------------------------------------------------------

const PERIOD: f64 = 0.0025;
const PERIODS: usize = 2_000;

/// Potential energy with g = ∂P/∂q: P = −θ6 cos q1 − θ7 cos(q1 + q2).
fn potential(arm: &TwoLinkArm, q: &V2) -> f64 {
    let t = arm.parameters();
    -t[5] * q[0].cos() - t[6] * (q[0] + q[1]).cos()
}

/// Simulates with zero torque; returns (q, q̇) at every period boundary, the start included.
fn simulate(
    robot: TwoLinkArm,
    q0: V2,
    dq0: V2,
    substeps: u32,
    coulomb: Option<CoulombFriction<2>>,
    periods: usize,
    period: f64,
) -> Vec<(V2, V2)> {
    let mut arm = Arm::new(robot, q0, dq0, substeps);
    if let Some(c) = coulomb {
        arm = arm.with_coulomb(c);
    }
    let mut out = Vec::with_capacity(periods + 1);
    out.push((arm.position(), arm.velocity()));
    for _ in 0..periods {
        arm.advance(&V2::zeros(), period);
        out.push((arm.position(), arm.velocity()));
    }
    out
}

#[test]
fn energy_viscous_dissipation() {
    for (name, base) in arms() {
        let robot = with_theta(&base, &[(5, 0.0), (6, 0.0)]);
        let f = robot.viscous_friction();
        let traj = simulate(
            robot,
            V2::new(0.3, -0.7),
            V2::new(2.0, -3.0),
            4,
            None,
            PERIODS,
            PERIOD,
        );
        let e: Vec<f64> = traj
            .iter()
            .map(|(q, dq)| robot.kinetic_energy(q, dq))
            .collect();
        let p: Vec<f64> = traj.iter().map(|(_, dq)| dq.dot(&(f * dq))).collect();
        let mut dissipated = 0.0;
        let mut worst_rel = 0.0_f64;
        for k in 0..PERIODS {
            assert!(
                e[k + 1] <= e[k] + 1e-12,
                "{name}: kinetic energy rises in period {k}: {} → {}",
                e[k],
                e[k + 1]
            );
            // ∫ q̇ᵀ F q̇ dt over the period by the trapezoid rule.
            let d = 0.5 * PERIOD * (p[k] + p[k + 1]);
            dissipated += d;
            worst_rel = worst_rel.max(((e[k] - e[k + 1]) - d).abs() / d);
        }
        let lost = e[0] - e[PERIODS];
        assert!(
            lost > 0.5 * e[0],
            "{name}: too little energy lost ({lost} of {})",
            e[0]
        );
        assert!(
            (lost - dissipated).abs() <= 1e-4 * dissipated,
            "{name}: energy lost {lost} ≠ viscous dissipation {dissipated}"
        );
        assert!(
            worst_rel <= 1e-3,
            "{name}: per-period decrease differs from q̇ᵀFq̇ dt by up to {:.3} %",
            100.0 * worst_rel
        );
    }
}

#[test]
fn energy_conserved_without_friction() {
    for (name, base) in arms() {
        // Without gravity: kinetic energy alone is conserved.
        let robot = with_theta(&base, &[(3, 1e-9), (4, 1e-9), (5, 0.0), (6, 0.0)]);
        let traj = simulate(
            robot,
            V2::new(0.3, -0.7),
            V2::new(2.0, -3.0),
            4,
            None,
            PERIODS,
            PERIOD,
        );
        let e0 = robot.kinetic_energy(&traj[0].0, &traj[0].1);
        for (k, (q, dq)) in traj.iter().enumerate() {
            let e = robot.kinetic_energy(q, dq);
            assert!(
                (e - e0).abs() <= 1e-6 * e0,
                "{name} (no gravity, F ≈ 0): kinetic energy {e} vs {e0} at period {k}"
            );
        }
        // With gravity: kinetic plus potential energy is conserved.
        let robot = with_theta(&base, &[(3, 1e-9), (4, 1e-9)]);
        let traj = simulate(
            robot,
            V2::new(1.0, -0.5),
            V2::new(2.0, -3.0),
            4,
            None,
            PERIODS,
            PERIOD,
        );
        let total = |(q, dq): &(V2, V2)| robot.kinetic_energy(q, dq) + potential(&robot, q);
        let e0 = total(&traj[0]);
        let scale = robot.kinetic_energy(&traj[0].0, &traj[0].1) + robot.bounds().gravity.sum();
        for (k, s) in traj.iter().enumerate() {
            let e = total(s);
            assert!(
                (e - e0).abs() <= 1e-6 * scale,
                "{name} (gravity, F ≈ 0): total energy {e} vs {e0} at period {k}"
            );
        }
    }
}

#[test]
fn potential_matches_gravity() {
    // The potential used above is the one whose gradient is g.
    let mut rng = Rng::new(15);
    for (name, arm) in arms() {
        for _ in 0..200 {
            let q = rng.vec2(10.0);
            let h = 1e-6;
            let grad = V2::new(
                (potential(&arm, &(q + V2::new(h, 0.0))) - potential(&arm, &(q - V2::new(h, 0.0))))
                    / (2.0 * h),
                (potential(&arm, &(q + V2::new(0.0, h))) - potential(&arm, &(q - V2::new(0.0, h))))
                    / (2.0 * h),
            );
            assert!(
                (grad - arm.gravity(&q)).norm() < 1e-6,
                "{name}: ∇P = {grad:?} ≠ g = {:?} at q = {q:?}",
                arm.gravity(&q)
            );
        }
    }
}

#[test]
fn coulomb_friction_only_removes_energy() {
    let coulomb = CoulombFriction {
        level: V2::new(0.8, 0.1),
        velocity_scale: 0.01,
    };
    for (name, base) in arms() {
        // No gravity: kinetic energy is non-increasing, and below the viscous-only run.
        let robot = with_theta(&base, &[(5, 0.0), (6, 0.0)]);
        let (q0, dq0) = (V2::new(0.3, -0.7), V2::new(2.0, -3.0));
        let with = simulate(robot, q0, dq0, 4, Some(coulomb), PERIODS, PERIOD);
        let without = simulate(robot, q0, dq0, 4, None, PERIODS, PERIOD);
        let ke = |(q, dq): &(V2, V2)| robot.kinetic_energy(q, dq);
        for k in 0..PERIODS {
            let (a, b) = (ke(&with[k]), ke(&with[k + 1]));
            assert!(
                b <= a + 1e-12,
                "{name} (Coulomb): kinetic energy rises in period {k}: {a} → {b}"
            );
        }
        let (ew, eo) = (ke(&with[PERIODS]), ke(&without[PERIODS]));
        assert!(
            ew < eo,
            "{name}: Coulomb friction should remove energy: {ew} with, {eo} without"
        );
        // Energy balance: the loss is the viscous plus the Coulomb work.
        let f = robot.viscous_friction();
        let power = |dq: &V2| dq.dot(&(f * dq)) + dq.dot(&coulomb.torque(dq));
        let work: f64 = with
            .windows(2)
            .map(|w| 0.5 * PERIOD * (power(&w[0].1) + power(&w[1].1)))
            .sum();
        let lost = ke(&with[0]) - ew;
        assert!(
            (lost - work).abs() <= 1e-3 * work,
            "{name} (Coulomb): energy lost {lost} vs friction work {work}"
        );

        // With gravity, released from rest: total energy never rises.
        let robot = base;
        let traj = simulate(
            robot,
            V2::new(1.2, -0.8),
            V2::zeros(),
            4,
            Some(coulomb),
            PERIODS,
            PERIOD,
        );
        let total = |(q, dq): &(V2, V2)| robot.kinetic_energy(q, dq) + potential(&robot, q);
        let scale = robot.bounds().gravity.sum();
        for k in 0..PERIODS {
            let (a, b) = (total(&traj[k]), total(&traj[k + 1]));
            assert!(
                b <= a + 1e-12 * scale,
                "{name} (Coulomb, gravity): energy rises in period {k}: {a} → {b}"
            );
        }
        assert!(
            total(&traj[PERIODS]) < total(&traj[0]) - 1e-3 * scale,
            "{name}: nothing dissipated"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// RK4 convergence
// ---------------------------------------------------------------------------------------------

#[test]
fn rk4_fourth_order_convergence() {
    for (name, robot) in arms() {
        // A 20 ms period (sub-steps of 5, 2.5 and 1.25 ms) keeps the truncation error well
        // above rounding at 16 sub-steps; at 2.5 ms it is ~1e-13 there and the ratio is noise.
        let (q0, dq0) = (V2::new(1.0, -0.5), V2::new(2.0, -3.0));
        let (period, periods) = (0.02, 100);
        let end = |substeps| {
            let s = simulate(robot, q0, dq0, substeps, None, periods, period);
            let (q, dq) = s[periods];
            Vector::<4>::new(q[0], q[1], dq[0], dq[1])
        };
        let reference = end(256);
        let errors: Vec<f64> = [4, 8, 16]
            .iter()
            .map(|&s| (end(s) - reference).norm())
            .collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                ratio > 8.0,
                "{name}: halving the step shrinks the error only {ratio:.2}× (errors {errors:?})"
            );
        }
        assert!(errors[0] > 0.0, "{name}: no error at all?");
    }
}
