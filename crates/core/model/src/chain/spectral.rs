//! Tighter bounds of Properties 1, 2.5 and 4 for chains of revolute joints, by exact
//! trigonometric interpolation.
//!
//! A revolute joint's rotation is `I + sin q [a]× + (1 − cos q) [a]×²`, of degree one in
//! (cos q, sin q). An entry of H(q) is a sum of `S_iᵀ X_{j←i}ᵀ (X_{b←j}ᵀ I_b X_{b←j}) S_j` over
//! the bodies b: each joint's rotation enters at most twice, so the entry is a trigonometric
//! polynomial of degree at most two in every angle, and so is each entry of g(q). Five samples a
//! joint (angles 2πn/5) therefore give its Fourier coefficients f̂_m *exactly*, and for every q
//!
//! - |f(q)| ≤ Σ_m |f̂_m|;
//! - |∂f/∂q_k (q)| ≤ Σ_m |m_k| |f̂_m|, and the Christoffel symbol
//!   c_ijk = ½ (∂_k H_ij + ∂_j H_ik − ∂_i H_jk) has the coefficients
//!   ½ i (m_k Ĥ_ij,m + m_j Ĥ_ik,m − m_i Ĥ_jk,m), whose moduli bound it the same way.
//!
//! From those: Bg_i = Σ_m |ĝ_i,m|; µM = λmax(B) with B_ij = Σ_m |Ĥ_ij,m| (H is dominated entry by
//! entry by B, and ‖·‖₂ is monotone on non-negative matrices); kC from the tensor B_ijk ≥
//! |c_ijk| (the least of three norms of it, `christoffel_norm_bound`); and
//! µm ≥ λmin(Ĥ_0) − Σ_{m≠0} ‖Ĥ_m‖_F (Weyl). H does not depend on the
//! first joint (the kinetic energy is invariant under a rotation of the whole arm about it), so
//! its grid has 5^(N−1) points; g's has 5^N.
//!
//! The degree argument is checked, not trusted: the interpolant is evaluated at random states
//! and must equal the model there, else no spectral bound is given. A chain with a prismatic
//! joint (polynomial, not trigonometric, in its stroke) keeps the propagation bounds alone.

use super::spatial::BODY_PARAMETERS;
use super::{JointKind, JointMatrix, JointVector, RegressorMatrix, SerialChain};
use nalgebra::{Complex, DMatrix, SymmetricEigen};

/// Samples a joint.
const POINTS: usize = 5;
/// The frequency of DFT index n (0, 1, 2, −2, −1).
const FREQUENCY: [i32; POINTS] = [0, 1, 2, -2, -1];
/// Relative slack added to every bound for the rounding of the transforms.
const ROUNDING: f64 = 1e-9;
/// The most values one body's regressor grid may hold (64 MiB of complex numbers).
const MAX_GRID_VALUES: usize = 4 << 20;

/// What trigonometric interpolation bounds (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct SpectralBounds {
    pub mu_min: f64,
    pub mu_max: f64,
    pub k_c: f64,
    pub gravity: JointVector,
}

/// Values on a grid of `dims` joints, `POINTS` samples each, turned in place into the Fourier
/// coefficients: a five-point DFT along each axis in turn.
fn transform(values: &mut [Complex<f64>], dims: usize) {
    let twiddle: [Complex<f64>; POINTS] = std::array::from_fn(|n| {
        Complex::from_polar(1.0, -2.0 * std::f64::consts::PI * n as f64 / POINTS as f64)
    });
    let mut stride = 1;
    for _ in 0..dims {
        let block = stride * POINTS;
        for start in (0..values.len()).step_by(block) {
            for offset in 0..stride {
                let base = start + offset;
                let line: [Complex<f64>; POINTS] =
                    std::array::from_fn(|n| values[base + n * stride]);
                for f in 0..POINTS {
                    let mut sum = Complex::new(0.0, 0.0);
                    for (n, x) in line.iter().enumerate() {
                        sum += x * twiddle[(f * n) % POINTS];
                    }
                    values[base + f * stride] = sum / POINTS as f64;
                }
            }
        }
        stride = block;
    }
}

/// The frequency of grid index `index` along axis `axis`.
fn frequency(index: usize, axis: usize) -> i32 {
    FREQUENCY[(index / POINTS.pow(axis as u32)) % POINTS]
}

/// The joint angles of grid point `index` over `dims` joints starting at joint `first`.
fn grid_state(index: usize, first: usize, dims: usize) -> JointVector {
    let mut q = JointVector::zeros();
    let mut rest = index;
    for axis in 0..dims {
        q[first + axis] = 2.0 * std::f64::consts::PI * (rest % POINTS) as f64 / POINTS as f64;
        rest /= POINTS;
    }
    q
}

/// The interpolant of `coefficients` (over `dims` joints from `first`) at `q`.
fn evaluate(coefficients: &[Complex<f64>], q: &JointVector, first: usize, dims: usize) -> f64 {
    let mut sum = Complex::new(0.0, 0.0);
    for (index, c) in coefficients.iter().enumerate() {
        let phase: f64 = (0..dims)
            .map(|axis| f64::from(frequency(index, axis)) * q[first + axis])
            .sum();
        sum += c * Complex::from_polar(1.0, phase);
    }
    sum.re
}

/// Whether `coefficients` reproduce `exact` at `q` to rounding.
fn reproduces(
    coefficients: &[Complex<f64>],
    q: &JointVector,
    first: usize,
    dims: usize,
    exact: f64,
    scale: f64,
) -> bool {
    (evaluate(coefficients, q, first, dims) - exact).abs() <= 1e-8 * (1.0 + scale)
}

/// Random angles for the checks of the interpolants (a fixed xorshift: the bounds are
/// deterministic).
fn check_states(n: usize) -> [JointVector; 3] {
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
    std::array::from_fn(|_| {
        let mut q = JointVector::zeros();
        for x in q.iter_mut().take(n) {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            *x = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * std::f64::consts::PI;
        }
        q
    })
}

/// The largest eigenvalue of the symmetric `n × n` matrix `entry(j, k)`.
fn largest_eigenvalue(n: usize, entry: impl Fn(usize, usize) -> f64) -> f64 {
    let m = DMatrix::from_fn(n, n, entry);
    SymmetricEigen::new(m).eigenvalues.max()
}

/// kC ≥ ‖C(q, y) z‖ / (‖y‖ ‖z‖) for every q, from bounds B_ijk ≥ |c_ijk(q)| (symmetric in
/// j, k): the least of three bounds of the non-negative tensor's norm,
///
/// - √(Σ_i λmax(B_i)²), row by row: |yᵀ C_i z| ≤ λmax(B_i) ‖y‖ ‖z‖;
/// - ‖B_(1)‖₂, the N × N² unfolding by i: (yᵀ C_i z)_i = B_(1) (|y| ⊗ |z|) at most, and
///   ‖y ⊗ z‖ = ‖y‖ ‖z‖;
/// - ‖B_(2)‖₂, the unfolding by j: wᵀ C(q, y) z ≤ |y|ᵀ B_(2) (|w| ⊗ |z|) for a unit w.
///
/// On the paper's arm the unfolding gives √3 θ3-like terms exactly, the paper's own kC.
fn christoffel_norm_bound(symbols: &[JointMatrix]) -> f64 {
    let n = symbols.len();
    let by_rows = symbols
        .iter()
        .map(|b| largest_eigenvalue(n, |j, k| b[(j, k)]).powi(2))
        .sum::<f64>()
        .sqrt();
    // Gram matrices of the two unfoldings, N × N.
    let gram_i = largest_eigenvalue(n, |a, b| {
        (0..n)
            .flat_map(|j| (0..n).map(move |k| (j, k)))
            .map(|(j, k)| symbols[a][(j, k)] * symbols[b][(j, k)])
            .sum()
    });
    let gram_j = largest_eigenvalue(n, |a, b| {
        (0..n)
            .flat_map(|i| (0..n).map(move |k| (i, k)))
            .map(|(i, k)| symbols[i][(a, k)] * symbols[i][(b, k)])
            .sum()
    });
    by_rows
        .min(gram_i.max(0.0).sqrt())
        .min(gram_j.max(0.0).sqrt())
}

impl SerialChain {
    /// The spectral bounds, or `None` for a chain with a prismatic joint or one whose
    /// interpolants do not reproduce it.
    pub(super) fn spectral_bounds(&self) -> Option<SpectralBounds> {
        let n = self.dof;
        if n == 0 || self.joints().iter().any(|j| j.kind == JointKind::Prismatic) {
            return None;
        }
        let checks = check_states(n);
        let gravity = self.spectral_gravity(&checks)?;
        let (mu_min, mu_max, k_c) = self.spectral_inertia(&checks)?;
        Some(SpectralBounds {
            mu_min,
            mu_max,
            k_c,
            gravity,
        })
    }

    /// BG_ij = Σ_m |Ŷ_g,ij,m| (Property 6a); entries it does not bound are +∞. Body j's columns
    /// depend on joints 1..j only (and not on the first where its axis is along gravity), so
    /// each body has its own grid; a body whose grid would hold more than
    /// `MAX_GRID_VALUES` values is left to propagation.
    pub(super) fn spectral_gravity_regressor(&self) -> Option<RegressorMatrix> {
        let n = self.dof;
        if n == 0 || self.joints().iter().any(|j| j.kind == JointKind::Prismatic) {
            return None;
        }
        // A first axis along gravity: the gravity torques do not change as the arm turns
        // about it (the interpolant's check below confirms it).
        let first = usize::from(self.gravity_on_first_joint() <= 1e-12 * self.gravity.norm());
        let checks = check_states(n);
        let mut bound = RegressorMatrix::repeat(f64::INFINITY);
        for body in 0..n {
            let dims = body + 1 - first;
            let points = POINTS.pow(dims as u32);
            let rows = body + 1;
            let functions = rows * BODY_PARAMETERS;
            if functions * points > MAX_GRID_VALUES {
                continue;
            }
            let column = |k: usize| BODY_PARAMETERS * body + k;
            let mut values = vec![Complex::new(0.0, 0.0); functions * points];
            for index in 0..points {
                let y = self.gravity_regressor(&grid_state(index, first, dims));
                for i in 0..rows {
                    for k in 0..BODY_PARAMETERS {
                        values[(i * BODY_PARAMETERS + k) * points + index] =
                            Complex::new(y[(i, column(k))], 0.0);
                    }
                }
            }
            let exact: Vec<RegressorMatrix> =
                checks.iter().map(|q| self.gravity_regressor(q)).collect();
            for i in 0..rows {
                for k in 0..BODY_PARAMETERS {
                    let block = &mut values[(i * BODY_PARAMETERS + k) * points..][..points];
                    transform(block, dims);
                    let sum: f64 = block.iter().map(|c| c.norm()).sum();
                    if !checks
                        .iter()
                        .zip(&exact)
                        .all(|(q, y)| reproduces(block, q, first, dims, y[(i, column(k))], sum))
                    {
                        return None;
                    }
                    bound[(i, column(k))] = sum * (1.0 + ROUNDING) + ROUNDING;
                }
            }
        }
        Some(bound)
    }

    /// Bg_i = Σ_m |ĝ_i,m| over the 5^N grid.
    fn spectral_gravity(&self, checks: &[JointVector]) -> Option<JointVector> {
        let n = self.dof;
        let points = POINTS.pow(n as u32);
        let samples: Vec<JointVector> = (0..points)
            .map(|index| self.gravity(&grid_state(index, 0, n)))
            .collect();
        let exact: Vec<JointVector> = checks.iter().map(|q| self.gravity(q)).collect();
        let mut bound = JointVector::zeros();
        let mut line = vec![Complex::new(0.0, 0.0); points];
        for i in 0..n {
            for (value, sample) in line.iter_mut().zip(&samples) {
                *value = Complex::new(sample[i], 0.0);
            }
            transform(&mut line, n);
            let sum: f64 = line.iter().map(|c| c.norm()).sum();
            let scale = sum;
            if !checks
                .iter()
                .zip(&exact)
                .all(|(q, g)| reproduces(&line, q, 0, n, g[i], scale))
            {
                return None;
            }
            // Absolute slack too: a vertical first axis has g_1 ≡ 0, a sum of rounding noise,
            // while the RNEA evaluates it to a few 1e-15.
            bound[i] = sum * (1.0 + ROUNDING) + ROUNDING * (1.0 + scale);
        }
        Some(bound)
    }

    /// (µm, µM, kC) from the Fourier coefficients of H over joints 2..N.
    fn spectral_inertia(&self, checks: &[JointVector]) -> Option<(f64, f64, f64)> {
        let n = self.dof;
        let dims = n - 1;
        let points = POINTS.pow(dims as u32);
        // The upper triangle of H at every grid point, entry by entry.
        let entry_index = |i: usize, j: usize| {
            let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
            lo * n - lo * (lo + 1) / 2 + hi
        };
        let entries = n * (n + 1) / 2;
        let mut coefficients = vec![Complex::new(0.0, 0.0); entries * points];
        for index in 0..points {
            let h = self.mass_matrix(&grid_state(index, 1, dims));
            for i in 0..n {
                for j in i..n {
                    coefficients[entry_index(i, j) * points + index] = Complex::new(h[(i, j)], 0.0);
                }
            }
        }
        let exact: Vec<JointMatrix> = checks.iter().map(|q| self.mass_matrix(q)).collect();
        let mut dominating = JointMatrix::zeros();
        for i in 0..n {
            for j in i..n {
                let block = &mut coefficients[entry_index(i, j) * points..][..points];
                transform(block, dims);
                let sum: f64 = block.iter().map(|c| c.norm()).sum();
                if !checks
                    .iter()
                    .zip(&exact)
                    .all(|(q, h)| reproduces(block, q, 1, dims, h[(i, j)], sum))
                {
                    return None;
                }
                dominating[(i, j)] = sum;
                dominating[(j, i)] = sum;
            }
        }
        let coefficient =
            |i: usize, j: usize, m: usize| coefficients[entry_index(i, j) * points + m];
        let mu_max = largest_eigenvalue(n, |j, k| dominating[(j, k)]);
        // Weyl: λmin(H(q)) ≥ λmin(Ĥ_0) − Σ_{m≠0} ‖Ĥ_m‖_F.
        let mean = DMatrix::from_fn(n, n, |i, j| coefficient(i, j, 0).re);
        let spread: f64 = (1..points)
            .map(|m| {
                (0..n)
                    .flat_map(|i| (0..n).map(move |j| (i, j)))
                    .map(|(i, j)| coefficient(i, j, m).norm_sqr())
                    .sum::<f64>()
                    .sqrt()
            })
            .sum();
        let mu_min = SymmetricEigen::new(mean).eigenvalues.min() - spread;
        // The frequency of joint l (0-based) in coefficient m; joint 0 is not on the grid.
        let joint_frequency = |l: usize, m: usize| {
            if l == 0 {
                0.0
            } else {
                f64::from(frequency(m, l - 1))
            }
        };
        // symbols[i][(j, k)] bounds c_ijk for every q.
        let mut symbols = [JointMatrix::zeros(); super::MAX_DOF];
        for (i, symbol) in symbols.iter_mut().enumerate().take(n) {
            for j in 0..n {
                for k in j..n {
                    let sum: f64 = (0..points)
                        .map(|m| {
                            (coefficient(i, j, m) * joint_frequency(k, m)
                                + coefficient(i, k, m) * joint_frequency(j, m)
                                - coefficient(j, k, m) * joint_frequency(i, m))
                            .norm()
                        })
                        .sum();
                    symbol[(j, k)] = 0.5 * sum;
                    symbol[(k, j)] = 0.5 * sum;
                }
            }
        }
        let k_c = christoffel_norm_bound(&symbols[..n]);
        let slack = 1.0 + ROUNDING;
        Some((
            mu_min - ROUNDING * mu_max,
            mu_max * slack,
            k_c * slack + ROUNDING * mu_max,
        ))
    }
}
