//! Conformance suite for the generalized saturation family (Definition 1 and Lemma 1 of the
//! paper), run for every member of `SaturationKind::ALL` and several (L, M) pairs.
//!
//! Every assertion names the member, its (L, M) and the point that failed.

use nalgebra::SVector;
use std::fmt;
use torqueloop_control::{Saturation, SaturationError, SaturationKind, SaturationVector};

const EPS: f64 = f64::EPSILON;

/// The bounds every member is checked with.
const BOUNDS: [f64; 3] = [0.5, 4.0, 85.0];
/// L / M ratios for the linear-tanh member.
const LINEAR_RATIOS: [f64; 2] = [0.9, 0.3];
/// Gains k > 0 for items 3–5 of Lemma 1.
const GAINS: [f64; 5] = [0.01, 0.5, 1.0, 3.0, 100.0];

/// One family member under test, with a printable description.
#[derive(Clone, Copy)]
struct Case {
    sat: Saturation,
}

impl fmt::Display for Case {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.sat.linear_limit() {
            Some(l) => write!(
                f,
                "{} (L = {}, M = {})",
                self.sat.kind(),
                l,
                self.sat.bound()
            ),
            None => write!(
                f,
                "{} (L = none, M = {})",
                self.sat.kind(),
                self.sat.bound()
            ),
        }
    }
}

impl Case {
    fn m(&self) -> f64 {
        self.sat.bound()
    }

    fn dm(&self) -> f64 {
        self.sat.derivative_bound()
    }

    fn s(&self, x: f64) -> f64 {
        self.sat.eval(x)
    }

    /// Points of ς (not k ς) where σ is not C² — where quadrature is split and finite
    /// differences need care.
    fn breakpoints(&self) -> Vec<f64> {
        match self.sat.kind() {
            SaturationKind::Hard => vec![-self.m(), self.m()],
            SaturationKind::LinearTanh => {
                let l = self.sat.linear_limit().expect("linear-tanh has L");
                vec![-l, l]
            }
            SaturationKind::Tanh | SaturationKind::Algebraic => Vec::new(),
        }
    }

    /// Points where D⁺σ itself jumps (σ not C¹).
    fn kinks(&self) -> Vec<f64> {
        if self.sat.kind() == SaturationKind::Hard {
            vec![-self.m(), self.m()]
        } else {
            Vec::new()
        }
    }
}

/// Every member × bound × (for linear-tanh) L ratio.
fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    for kind in SaturationKind::ALL {
        for m in BOUNDS {
            let ratios: &[f64] = if kind == SaturationKind::LinearTanh {
                &LINEAR_RATIOS
            } else {
                // Ignored by the other members; pass something odd to check that it is.
                &[0.5]
            };
            for &r in ratios {
                let sat = Saturation::new(kind, m, r * m)
                    .unwrap_or_else(|e| panic!("{kind} (L = {}, M = {m}): {e}", r * m));
                out.push(Case { sat });
            }
        }
    }
    assert_eq!(out.len(), 4 * BOUNDS.len() + BOUNDS.len());
    out
}

fn next_up(x: f64) -> f64 {
    if x.is_nan() || x == f64::INFINITY {
        return x;
    }
    if x == 0.0 {
        return f64::from_bits(1);
    }
    let b = x.to_bits();
    f64::from_bits(if x > 0.0 { b + 1 } else { b - 1 })
}

fn next_down(x: f64) -> f64 {
    -next_up(-x)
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

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// The dense grid for one member: 20 001 uniform points over ±50 M, a logarithmic sweep from
/// 1e-12 M to 50 M of both signs, and points at and next to 0, ±L and ±M. Sorted, no
/// duplicates.
fn grid(c: &Case) -> Vec<f64> {
    let m = c.m();
    let mut g = Vec::with_capacity(26_000);
    const UNIFORM: usize = 20_000;
    for i in 0..=UNIFORM {
        g.push(-50.0 * m + 100.0 * m * i as f64 / UNIFORM as f64);
    }
    const LOG: usize = 2_000;
    for i in 0..=LOG {
        let x = m * 10f64.powf(-12.0 + (12.0 + 50f64.log10()) * i as f64 / LOG as f64);
        g.push(x);
        g.push(-x);
    }
    let mut special = vec![
        0.0,
        1e-300,
        1e-200,
        1e-15 * m,
        1e-9 * m,
        1e-6 * m,
        m,
        0.5 * m,
        0.999 * m,
        1.001 * m,
        2.0 * m,
        10.0 * m,
    ];
    if let Some(l) = c.sat.linear_limit() {
        special.extend([l, 0.999 * l, 1.001 * l, l + 1e-9 * m, l - 1e-9 * m]);
    }
    for x in special {
        for y in [x, next_up(x), next_down(x), next_up(next_up(x))] {
            g.push(y);
            g.push(-y);
        }
    }
    // Subnormal arguments lose relative precision in every formula; they are not part of the
    // contract checked here.
    g.retain(|x| x.is_finite() && (*x == 0.0 || x.abs() >= 1e-300));
    g.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    g.dedup();
    g
}

// ---------------------------------------------------------------------------------------------
// Definition 1
// ---------------------------------------------------------------------------------------------

#[test]
fn definition_1_nondecreasing() {
    for c in cases() {
        let g = grid(&c);
        for w in g.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (sa, sb) = (c.s(a), c.s(b));
            // Rounding may reverse neighbouring values by an ulp or so (σ(−1) vs
            // σ(−1 + ulp) for algebraic, M = 0.5); anything larger is a real decrease.
            assert!(
                sb >= sa - 4.0 * EPS * sa.abs(),
                "{c}: not nondecreasing between ς = {a:e} (σ = {sa:e}) and ς = {b:e} (σ = {sb:e})"
            );
        }
    }
}

#[test]
fn definition_1a_sign() {
    for c in cases() {
        assert_eq!(c.s(0.0), 0.0, "{c}: σ(0) must be 0");
        for x in grid(&c) {
            if x != 0.0 {
                let y = c.s(x);
                // Signs, not the product, which underflows for |ς| ~ 1e-300.
                assert!(
                    y != 0.0 && y.signum() == x.signum(),
                    "{c}: ς σ(ς) > 0 fails at ς = {x:e} (σ = {y:e})"
                );
            }
        }
    }
}

#[test]
fn definition_1b_bound() {
    for c in cases() {
        let m = c.m();
        for x in grid(&c) {
            let y = c.s(x);
            assert!(y.is_finite(), "{c}: σ({x:e}) = {y} is not finite");
            assert!(
                y.abs() <= m,
                "{c}: |σ(ς)| ≤ M fails at ς = {x:e} (σ = {y:e})"
            );
        }
        // The bound is the supremum: σ comes arbitrarily close to ±M.
        for x in [50.0 * m, -50.0 * m] {
            let y = c.s(x);
            assert!(
                m - y.abs() < 1e-3 * m,
                "{c}: M is not approached, σ({x:e}) = {y:e}"
            );
        }
    }
}

#[test]
fn definition_1c_linear_limit() {
    for c in cases() {
        let m = c.m();
        match c.sat.kind() {
            SaturationKind::Hard => assert_eq!(
                c.sat.linear_limit(),
                Some(m),
                "{c}: hard saturation is linear for (M, M)"
            ),
            SaturationKind::LinearTanh => {}
            SaturationKind::Tanh | SaturationKind::Algebraic => assert_eq!(
                c.sat.linear_limit(),
                None,
                "{c}: tanh and algebraic are not linear saturations"
            ),
        }
        match c.sat.linear_limit() {
            Some(l) => {
                assert!(l > 0.0 && l <= m, "{c}: L must lie in (0, M]");
                for x in grid(&c).into_iter().filter(|x| x.abs() <= l) {
                    let y = c.s(x);
                    assert!(y == x, "{c}: σ(ς) = ς fails at ς = {x:e} (σ = {y:e})");
                }
                // L is the largest such limit: just beyond it σ bends away from the identity.
                for x in [l + 0.01 * (m - l) + 0.01 * m, 1.5 * m] {
                    for x in [x, -x] {
                        let y = c.s(x);
                        assert!(
                            y.abs() < x.abs() - 1e-12 * m,
                            "{c}: σ is still linear beyond L at ς = {x:e} (σ = {y:e})"
                        );
                    }
                }
            }
            None => {
                // Not linear on any neighbourhood of 0: σ(ς) ≠ ς at small ς ≠ 0.
                for x in [1e-3 * m, 1e-2 * m, 0.1 * m, -0.1 * m] {
                    let y = c.s(x);
                    assert!(
                        y.abs() < x.abs(),
                        "{c}: linear_limit() is None but σ(ς) = ς at ς = {x:e} (σ = {y:e})"
                    );
                }
            }
        }
    }
}

#[test]
fn members_are_odd() {
    for c in cases() {
        for x in grid(&c) {
            let (p, n) = (c.s(x), c.s(-x));
            assert!(p == -n, "{c}: σ(−ς) ≠ −σ(ς) at ς = {x:e} ({p:e} vs {n:e})");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Lipschitz continuity and Lemma 1
// ---------------------------------------------------------------------------------------------

/// Floating-point slack for comparing σ values of magnitude `scale`.
fn slack(scale: f64) -> f64 {
    8.0 * EPS * scale
}

#[test]
fn lipschitz_with_derivative_bound() {
    for c in cases() {
        let (m, dm) = (c.m(), c.dm());
        assert!(
            dm > 0.0 && dm.is_finite(),
            "{c}: σ'M = {dm} must be in (0, ∞)"
        );
        let g = grid(&c);
        let check = |a: f64, b: f64| {
            let (sa, sb) = (c.s(a), c.s(b));
            let lhs = (sa - sb).abs();
            let rhs = dm * (a - b).abs() + slack(sa.abs() + sb.abs());
            assert!(
                lhs <= rhs,
                "{c}: |σ(a) − σ(b)| ≤ σ'M |a − b| fails at a = {a:e}, b = {b:e} ({lhs:e} > {rhs:e})"
            );
        };
        for w in g.windows(2) {
            check(w[0], w[1]);
        }
        let mut rng = Rng::new(0x5A7 ^ m.to_bits());
        for _ in 0..20_000 {
            let a = rng.range(-50.0 * m, 50.0 * m);
            let b = a + rng.range(-2.0 * m, 2.0 * m);
            check(a, b);
        }
        // σ'M is the best constant: the slope at the origin reaches it.
        let h = 1e-6 * m;
        let slope = (c.s(h) - c.s(-h)) / (2.0 * h);
        assert!(
            (slope - dm).abs() < 1e-6,
            "{c}: slope at 0 is {slope}, σ'M = {dm} is not attained"
        );
    }
}

#[test]
fn lemma_1_item_1_derivative_vanishes_at_infinity() {
    for c in cases() {
        let m = c.m();
        for x in [50.0 * m, -50.0 * m, 1e6 * m, -1e6 * m] {
            let d = c.sat.derivative(x);
            assert!(d < 1e-4, "{c}: D⁺σ({x:e}) = {d:e} does not vanish");
        }
    }
}

#[test]
fn lemma_1_item_2_derivative_bounds() {
    for c in cases() {
        let dm = c.dm();
        let mut sup = 0.0_f64;
        for x in grid(&c) {
            let d = c.sat.derivative(x);
            assert!(
                (0.0..=dm).contains(&d),
                "{c}: 0 ≤ D⁺σ(ς) ≤ σ'M = {dm} fails at ς = {x:e} (D⁺σ = {d:e})"
            );
            sup = sup.max(d);
        }
        assert!(
            (sup - dm).abs() < 1e-12,
            "{c}: sup D⁺σ = {sup} on the grid, σ'M = {dm} is not tight"
        );
        assert_eq!(c.sat.derivative(0.0), 1.0, "{c}: D⁺σ(0) must be 1");
    }
}

#[test]
fn lemma_1_item_2_derivative_matches_finite_difference() {
    for c in cases() {
        let m = c.m();
        let h = 1e-7 * m;
        let kinks = c.kinks();
        for x in grid(&c) {
            // Away from kinks: skip points whose step (x, x + h) straddles one. At a kink
            // itself the one-sided difference is exactly D⁺σ, so it is kept.
            if kinks.iter().any(|&k| x < k && k < x + h) {
                continue;
            }
            let fd = (c.s(x + h) - c.s(x)) / h;
            let d = c.sat.derivative(x);
            // Truncation ≤ h max|σ''| / 2 ≤ h / M; rounding ≤ a few ε M / h.
            let tol = 1e-6 + 2.0 * h / m;
            assert!(
                (fd - d).abs() <= tol,
                "{c}: D⁺σ({x:e}) = {d:e} but (σ(ς+h) − σ(ς))/h = {fd:e} (h = {h:e})"
            );
        }
        // At the kinks of the hard saturation, D⁺ is the right-hand slope.
        if c.sat.kind() == SaturationKind::Hard {
            assert_eq!(c.sat.derivative(m), 0.0, "{c}: D⁺σ(M) must be 0");
            assert_eq!(c.sat.derivative(-m), 1.0, "{c}: D⁺σ(−M) must be 1");
            assert_eq!(
                c.sat.derivative(next_down(m)),
                1.0,
                "{c}: D⁺σ(M⁻) must be 1"
            );
            assert_eq!(
                c.sat.derivative(next_down(-m)),
                0.0,
                "{c}: D⁺σ(−M⁻) must be 0"
            );
        }
    }
}

/// ς values for items 3–5, spanning ±20 M / k, with small magnitudes too.
fn arguments(c: &Case, k: f64) -> Vec<f64> {
    let m = c.m();
    let mut v = vec![0.0];
    for i in 0..=120 {
        let x = (m / k) * 10f64.powf(-9.0 + (9.0 + 20f64.log10()) * i as f64 / 120.0);
        v.push(x);
        v.push(-x);
    }
    for b in c.breakpoints() {
        v.push(b / k);
    }
    v
}

#[test]
fn lemma_1_item_3_increment_bound() {
    for c in cases() {
        let (m, dm) = (c.m(), c.dm());
        let mut etas: Vec<f64> = (0..=100).map(|i| -20.0 * m + 0.4 * m * i as f64).collect();
        etas.extend([0.0, m, -m, 0.999 * m, -0.999 * m]);
        if let Some(l) = c.sat.linear_limit() {
            etas.extend([l, -l, next_down(l), next_up(-l)]);
        }
        for k in GAINS {
            for zeta in arguments(&c, k) {
                for &eta in &etas {
                    let arg = k * zeta + eta;
                    let (s1, s0) = (c.s(arg), c.s(eta));
                    let lhs = (s1 - s0).abs();
                    let rhs = dm * k * zeta.abs()
                        + slack(s1.abs() + s0.abs())
                        + 2.0 * EPS * dm * arg.abs();
                    assert!(
                        lhs <= rhs,
                        "{c}: |σ(kς + η) − σ(η)| ≤ σ'M k|ς| fails at k = {k}, ς = {zeta:e}, \
                         η = {eta:e} ({lhs:e} > {rhs:e})"
                    );
                }
            }
        }
    }
}

#[test]
fn lemma_1_item_4_linear_growth() {
    for c in cases() {
        let dm = c.dm();
        for k in GAINS {
            for zeta in arguments(&c, k).into_iter().chain(grid(&c)) {
                let y = c.s(k * zeta);
                let rhs = dm * k * zeta.abs() * (1.0 + 8.0 * EPS);
                assert!(
                    y.abs() <= rhs,
                    "{c}: |σ(kς)| ≤ σ'M k|ς| fails at k = {k}, ς = {zeta:e} (|σ| = {:e} > {rhs:e})",
                    y.abs()
                );
            }
        }
    }
}

/// Composite Simpson on [a, b] with `n` (even) intervals.
fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
    assert!(n % 2 == 0);
    let h = (b - a) / n as f64;
    let mut sum = f(a) + f(b);
    for i in 1..n {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        sum += w * f(a + h * i as f64);
    }
    sum * h / 3.0
}

/// ∫₀^ς σ(k r) dr, split where σ(k r) is not smooth (k r = ±L, ±M) so that Simpson converges
/// at its full order on each piece.
fn integral(c: &Case, k: f64, zeta: f64) -> f64 {
    let (lo, hi) = if zeta >= 0.0 {
        (0.0, zeta)
    } else {
        (zeta, 0.0)
    };
    let mut cuts: Vec<f64> = c
        .breakpoints()
        .into_iter()
        .map(|b| b / k)
        .filter(|&r| r > lo && r < hi)
        .collect();
    cuts.push(lo);
    cuts.push(hi);
    cuts.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    let total: f64 = cuts
        .windows(2)
        .map(|w| simpson(|r| c.s(k * r), w[0], w[1], 4_000))
        .sum();
    if zeta >= 0.0 {
        total
    } else {
        -total
    }
}

#[test]
fn lemma_1_item_5_integral_bounds() {
    const REL: f64 = 1e-9;
    for c in cases() {
        let (m, dm) = (c.m(), c.dm());
        for k in [0.5, 1.0, 7.0] {
            let mut zetas: Vec<f64> = (0..=30)
                .map(|i| (m / k) * 10f64.powf(-3.0 + 4.5 * i as f64 / 30.0))
                .collect();
            zetas.extend(c.breakpoints().into_iter().map(|b| b / k));
            let zetas: Vec<f64> = zetas.iter().flat_map(|&z| [z, -z]).collect();
            for zeta in zetas {
                let int = integral(&c, k, zeta);
                let s = c.s(k * zeta);
                let lower = s * s / (2.0 * k * dm);
                let upper = k * dm * zeta * zeta / 2.0;
                assert!(
                    lower <= int + REL * int.abs(),
                    "{c}: σ²(kς)/(2kσ'M) ≤ ∫₀^ς σ(kr) dr fails at k = {k}, ς = {zeta:e} \
                     ({lower:e} > {int:e})"
                );
                assert!(
                    int <= upper + REL * upper,
                    "{c}: ∫₀^ς σ(kr) dr ≤ kσ'M ς²/2 fails at k = {k}, ς = {zeta:e} \
                     ({int:e} > {upper:e})"
                );
                // In the linear region both bounds are attained.
                if let Some(l) = c.sat.linear_limit() {
                    if (k * zeta).abs() <= l {
                        assert!(
                            (int - upper).abs() <= REL * upper
                                && (int - lower).abs() <= REL * upper,
                            "{c}: ∫₀^ς σ(kr) dr = {int:e} should equal kς²/2 = {upper:e} for \
                             |kς| ≤ L at k = {k}, ς = {zeta:e}"
                        );
                    }
                }
            }
            // Sanity of the quadrature itself: for the hard saturation the integral is known
            // in closed form, M|ς| − M²/(2k) beyond the kink.
            if c.sat.kind() == SaturationKind::Hard {
                let zeta = 3.0 * m / k;
                let exact = m * zeta - m * m / (2.0 * k);
                let int = integral(&c, k, zeta);
                assert!(
                    (int - exact).abs() <= 1e-12 * exact,
                    "{c}: quadrature check failed at k = {k}, ς = {zeta:e}: {int:e} vs {exact:e}"
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Inverses
// ---------------------------------------------------------------------------------------------

#[test]
fn flags_per_member() {
    for c in cases() {
        let smooth = c.sat.kind() != SaturationKind::Hard;
        assert_eq!(
            c.sat.is_strictly_increasing(),
            smooth,
            "{c}: is_strictly_increasing"
        );
        assert_eq!(c.sat.is_c1(), smooth, "{c}: is_c1");
    }
}

#[test]
fn strictly_increasing_where_claimed() {
    for c in cases() {
        let m = c.m();
        // A grid coarse enough that σ's increments exceed rounding while |σ| < M (1 − 1e-6).
        let xs: Vec<f64> = (0..=4_000)
            .map(|i| -10.0 * m + 20.0 * m * i as f64 / 4_000.0)
            .collect();
        let mut saw_flat = false;
        for w in xs.windows(2) {
            let (sa, sb) = (c.s(w[0]), c.s(w[1]));
            if sb == sa {
                saw_flat = true;
            }
            if c.sat.is_strictly_increasing() && m - sa.abs().max(sb.abs()) > 1e-6 * m {
                assert!(
                    sb > sa,
                    "{c}: claimed strictly increasing but σ({:e}) = {sa:e} ≥ σ({:e}) = {sb:e}",
                    w[0],
                    w[1]
                );
            }
        }
        if !c.sat.is_strictly_increasing() {
            assert!(
                saw_flat,
                "{c}: claimed not strictly increasing but no flat part found"
            );
        }
    }
}

#[test]
fn inverse_round_trips() {
    for c in cases() {
        if !c.sat.is_strictly_increasing() {
            continue;
        }
        let m = c.m();
        let mut checked = 0usize;
        for x in grid(&c) {
            let y = c.s(x);
            if m - y.abs() <= 1e-12 * m {
                continue;
            }
            let back = c
                .sat
                .inverse(y)
                .unwrap_or_else(|| panic!("{c}: inverse(σ({x:e}) = {y:e}) is None"));
            // 1e-9 relative, widened where σ is flat: an error of a few ulps in y moves
            // σ⁻¹(y) by (ulps · M) / σ'(x).
            let tol = 1e-9 * x.abs() + 16.0 * EPS * m / c.sat.derivative(x);
            assert!(
                (back - x).abs() <= tol,
                "{c}: inverse(σ(ς)) = {back:e} ≠ ς = {x:e} (σ = {y:e}, tol {tol:e})"
            );
            checked += 1;
        }
        assert!(checked > 1_000, "{c}: only {checked} round trips checked");
        // Where σ is well conditioned the round trip is tight.
        for x in [0.01 * m, 0.5 * m, 0.95 * m, -1.2 * m, 2.0 * m, -3.0 * m] {
            if c.sat.derivative(x) < 0.05 {
                continue;
            }
            let back = c.sat.inverse(c.s(x)).expect("inside");
            assert!(
                (back - x).abs() <= 1e-9 * x.abs(),
                "{c}: inverse(σ({x:e})) = {back:e}, relative error above 1e-9"
            );
        }
        // σ(σ⁻¹(y)) = y for y inside.
        for i in 0..=1_000 {
            let y = -m + 2.0 * m * i as f64 / 1_000.0;
            if y.abs() >= m {
                continue;
            }
            let x = c.sat.inverse(y).expect("inside");
            let yy = c.s(x);
            assert!(
                (yy - y).abs() <= 1e-12 * m,
                "{c}: σ(inverse({y:e})) = {yy:e}"
            );
        }
    }
}

#[test]
fn inverse_refuses_outside_and_hard() {
    for c in cases() {
        let m = c.m();
        for y in [
            m,
            -m,
            next_up(m),
            next_down(-m),
            2.0 * m,
            -2.0 * m,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            assert!(
                c.sat.inverse(y).is_none(),
                "{c}: inverse({y:e}) should be None (|y| ≥ M or NaN)"
            );
        }
        if c.sat.kind() == SaturationKind::Hard {
            for y in [0.0, 0.5 * m, -0.5 * m, next_down(m)] {
                assert!(
                    c.sat.inverse(y).is_none(),
                    "{c}: hard saturation has no inverse, y = {y:e}"
                );
            }
        } else {
            for y in [0.0, 0.999 * m, -(1.0 - 1e-9) * m, (1.0 - 1e-12) * m] {
                let x = c.sat.inverse(y);
                assert!(
                    x.is_some_and(f64::is_finite),
                    "{c}: inverse({y:e}) = {x:?} should be finite"
                );
            }
        }
    }
}

/// Regression (fixed): one ulp below M, linear-tanh's `(|y| − L)/(M − L)` rounds to 1
/// when M − L is not exact (L = 0.3 M), so `inverse` returns `atanh(1) = Some(∞)` instead of
/// `None` or a finite value: `Saturation::linear_tanh(0.15, 0.5)?.inverse(0.49999999999999994)`
/// is `Some(inf)`. Tanh and algebraic stay finite there.
#[test]
fn inverse_next_to_the_bound() {
    for c in cases() {
        if !c.sat.is_strictly_increasing() {
            continue;
        }
        let m = c.m();
        for y in [next_down(m), next_up(-m)] {
            let x = c.sat.inverse(y);
            assert!(
                x.is_none_or(f64::is_finite),
                "{c}: inverse({y:e}) = {x:?}: |y| < M must give None or a finite value"
            );
        }
    }
}

#[test]
fn clamp_inside_stays_strictly_inside() {
    for c in cases() {
        let m = c.m();
        let mut ys = vec![
            0.0,
            0.5 * m,
            0.999 * m,
            m,
            next_down(m),
            next_up(m),
            2.0 * m,
            1e300,
            f64::INFINITY,
        ];
        ys.extend(ys.clone().into_iter().map(|y| -y));
        for y in ys {
            let v = c.sat.clamp_inside(y);
            assert!(
                v.abs() < m,
                "{c}: clamp_inside({y:e}) = {v:e} is not strictly inside (−M, M)"
            );
            let nearest = y.clamp(-m, m);
            assert!(
                (v - nearest).abs() <= 1e-8 * m,
                "{c}: clamp_inside({y:e}) = {v:e} is not close to {nearest:e}"
            );
            if y.abs() <= 0.999 * m {
                assert_eq!(v, y, "{c}: clamp_inside must not move inside values");
            }
            if c.sat.is_strictly_increasing() {
                let x = c.sat.inverse(v);
                assert!(
                    x.is_some_and(f64::is_finite),
                    "{c}: inverse(clamp_inside({y:e})) = {x:?} should be finite"
                );
            }
        }
    }
}

#[test]
fn vector_inverse_clamped_is_componentwise() {
    let members = [
        Saturation::linear_tanh(0.9 * 85.0, 85.0).expect("valid"),
        Saturation::new(SaturationKind::Tanh, 4.0, 0.0).expect("valid"),
        Saturation::new(SaturationKind::Algebraic, 0.5, 0.0).expect("valid"),
    ];
    let v = SaturationVector::new(members);
    assert_eq!(v.bounds(), SVector::<f64, 3>::new(85.0, 4.0, 0.5));
    let mut rng = Rng::new(42);
    for _ in 0..2_000 {
        let y = SVector::<f64, 3>::from_fn(|i, _| {
            let m = members[i].bound();
            rng.range(-1.5 * m, 1.5 * m)
        });
        let x = v
            .inverse_clamped(&y)
            .unwrap_or_else(|| panic!("inverse_clamped({y:?}) is None"));
        for i in 0..3 {
            let s = &members[i];
            let expect = s.inverse(s.clamp_inside(y[i])).expect("inside");
            assert_eq!(
                x[i],
                expect,
                "component {i} ({} M = {}): inverse_clamped at y = {}",
                s.kind(),
                s.bound(),
                y[i]
            );
        }
        let e = v.eval(&x);
        for i in 0..3 {
            assert_eq!(
                e[i],
                members[i].eval(x[i]),
                "component {i}: eval at x = {}",
                x[i]
            );
            if y[i].abs() < members[i].bound() * 0.99 {
                assert!(
                    (e[i] - y[i]).abs() <= 1e-12 * members[i].bound(),
                    "component {i}: s(s⁻¹(y)) = {} ≠ y = {}",
                    e[i],
                    y[i]
                );
            }
        }
    }
    // One member without an inverse makes the whole vector refuse.
    let with_hard = SaturationVector::new([members[0], Saturation::hard(4.0).expect("valid")]);
    assert!(with_hard
        .inverse_clamped(&SVector::<f64, 2>::new(1.0, 1.0))
        .is_none());
    // NaN has no inverse.
    assert!(v
        .inverse_clamped(&SVector::<f64, 3>::new(1.0, f64::NAN, 0.0))
        .is_none());
}

#[test]
fn vector_uniform() {
    let bounds = SVector::<f64, 2>::new(40.0, 4.0);
    for kind in SaturationKind::ALL {
        let v = SaturationVector::uniform(kind, &bounds, 0.9)
            .unwrap_or_else(|e| panic!("{kind}: uniform with ratio 0.9 failed: {e}"));
        for i in 0..2 {
            let s = v.get(i);
            assert_eq!(s.kind(), kind, "{kind}: component {i} kind");
            assert_eq!(s.bound(), bounds[i], "{kind}: component {i} bound");
            let expect_l = match kind {
                SaturationKind::Hard => Some(bounds[i]),
                SaturationKind::LinearTanh => Some(0.9 * bounds[i]),
                _ => None,
            };
            assert_eq!(s.linear_limit(), expect_l, "{kind}: component {i} L");
            assert_eq!(v.members()[i], *s);
        }
        assert_eq!(v.bounds(), bounds, "{kind}: bounds()");
    }
    assert!(matches!(
        SaturationVector::uniform(SaturationKind::LinearTanh, &bounds, 1.0),
        Err(SaturationError::Linear { linear, bound }) if linear == 40.0 && bound == 40.0
    ));
    assert!(matches!(
        SaturationVector::uniform(SaturationKind::Tanh, &SVector::<f64, 2>::new(1.0, -1.0), 0.5),
        Err(SaturationError::Bound(b)) if b == -1.0
    ));
}

// ---------------------------------------------------------------------------------------------
// Construction errors
// ---------------------------------------------------------------------------------------------

#[test]
fn construction_rejects_bad_bounds() {
    for kind in SaturationKind::ALL {
        for m in [0.0, -0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let r = Saturation::new(kind, m, 0.5);
            match r {
                Err(SaturationError::Bound(b)) => {
                    assert!(
                        b == m || (b.is_nan() && m.is_nan()),
                        "{kind} (M = {m}): error carries M = {b}"
                    );
                    let msg = SaturationError::Bound(b).to_string();
                    assert!(
                        msg.contains("must be positive and finite") && msg.contains(&b.to_string()),
                        "{kind} (M = {m}): message {msg:?}"
                    );
                }
                other => panic!("{kind} (M = {m}): expected Bound error, got {other:?}"),
            }
        }
    }
    assert!(matches!(
        Saturation::hard(0.0),
        Err(SaturationError::Bound(_))
    ));
    assert!(matches!(
        Saturation::linear_tanh(0.5, f64::NAN),
        Err(SaturationError::Bound(_))
    ));
}

#[test]
fn construction_rejects_bad_linear_limit() {
    for m in BOUNDS {
        for l in [
            m,
            2.0 * m,
            next_up(m),
            0.0,
            -0.0,
            -0.1 * m,
            f64::NAN,
            f64::INFINITY,
        ] {
            let r = Saturation::linear_tanh(l, m);
            match r {
                Err(SaturationError::Linear { linear, bound }) => {
                    assert!(
                        (linear == l || (linear.is_nan() && l.is_nan())) && bound == m,
                        "linear-tanh (L = {l}, M = {m}): error carries L = {linear}, M = {bound}"
                    );
                    let msg = r.unwrap_err().to_string();
                    assert!(
                        msg.contains("needs 0 < L < M") && msg.contains(&format!("M = {m}")),
                        "linear-tanh (L = {l}, M = {m}): message {msg:?}"
                    );
                }
                other => {
                    panic!("linear-tanh (L = {l}, M = {m}): expected Linear error, got {other:?}")
                }
            }
        }
        // Just inside (0, M) is accepted.
        for l in [next_down(m), 1e-12 * m] {
            let s = Saturation::linear_tanh(l, m)
                .unwrap_or_else(|e| panic!("linear-tanh (L = {l}, M = {m}) rejected: {e}"));
            assert_eq!(s.linear_limit(), Some(l));
        }
        // The other members ignore L entirely.
        for kind in [
            SaturationKind::Hard,
            SaturationKind::Tanh,
            SaturationKind::Algebraic,
        ] {
            for l in [f64::NAN, -1.0, 0.0, 10.0 * m] {
                let s = Saturation::new(kind, m, l)
                    .unwrap_or_else(|e| panic!("{kind} (L = {l}, M = {m}) rejected: {e}"));
                let plain = Saturation::new(kind, m, 0.5 * m).expect("valid");
                assert_eq!(s, plain, "{kind} (L = {l}, M = {m}): L must be ignored");
            }
        }
    }
}

#[test]
fn ids_round_trip() {
    for kind in SaturationKind::ALL {
        assert_eq!(SaturationKind::from_id(kind.id()), Some(kind), "{kind}");
        assert_eq!(kind.to_string(), kind.id(), "{kind}");
    }
    assert_eq!(SaturationKind::from_id("linear_tanh"), None);
}

// ---------------------------------------------------------------------------------------------
// Extreme arguments
// ---------------------------------------------------------------------------------------------

/// Definition 1 holds for every real ς, not just the grid: very large arguments must still
/// give a value of the right sign within the bound.
fn check_extremes(c: &Case, xs: &[f64]) {
    let m = c.m();
    for &x in xs {
        for x in [x, -x] {
            let y = c.s(x);
            assert!(
                y.is_finite() && x * y > 0.0 && y.abs() <= m && m - y.abs() < 1e-3 * m,
                "{c}: σ({x:e}) = {y:e} violates Definition 1 (expected ≈ ±M)"
            );
            let d = c.sat.derivative(x);
            assert!(
                (0.0..=c.dm()).contains(&d),
                "{c}: D⁺σ({x:e}) = {d:e} outside [0, σ'M]"
            );
        }
    }
}

#[test]
fn large_arguments() {
    for c in cases() {
        let m = c.m();
        check_extremes(&c, &[1e3 * m, 1e10 * m, 1e100 * m, 1e150 * m]);
    }
}

/// Regression (fixed): `Algebraic::eval` computes `(x/M)²`, which overflows to ∞ for
/// |x| ≳ 1.3e154 · M, so σ(ς) becomes 0 (σ(1e200) = 0 for M = 0.5) and NaN at ±∞.
#[test]
fn huge_arguments() {
    for c in cases() {
        check_extremes(&c, &[1e200, f64::MAX, f64::INFINITY]);
    }
}
