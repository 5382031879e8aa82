//! Generalized saturation functions (Definition 1) as one family.

use nalgebra::SVector;
use std::fmt;

/// Which member of the family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SaturationKind {
    /// `M sat(ς / M)`: the standard (hard) saturation. Linear for (M, M); not C¹; not strictly
    /// increasing, so it has no inverse.
    Hard,
    /// The paper's Section 6 function: ς for |ς| ≤ L, else sign(ς) L + (M − L) tanh((ς − sign(ς) L)/(M − L)).
    /// Linear for (L, M), C¹, strictly increasing.
    LinearTanh,
    /// `M tanh(ς / M)`: smooth, strictly increasing, not linear anywhere.
    Tanh,
    /// `ς / √(1 + (ς/M)²)`: smooth, strictly increasing, algebraic (no transcendental call).
    Algebraic,
}

impl SaturationKind {
    /// Every member, for conformance tests and error messages.
    pub const ALL: [SaturationKind; 4] = [
        SaturationKind::Hard,
        SaturationKind::LinearTanh,
        SaturationKind::Tanh,
        SaturationKind::Algebraic,
    ];

    /// The id used in configuration files.
    pub fn id(self) -> &'static str {
        match self {
            SaturationKind::Hard => "hard",
            SaturationKind::LinearTanh => "linear-tanh",
            SaturationKind::Tanh => "tanh",
            SaturationKind::Algebraic => "algebraic",
        }
    }

    /// Parses a configuration id.
    pub fn from_id(id: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.id() == id)
    }
}

impl fmt::Display for SaturationKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// Why a saturation could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SaturationError {
    /// M must be a positive finite number.
    #[error("saturation bound M = {0} must be positive and finite")]
    Bound(f64),
    /// L must lie in (0, M).
    #[error("linear-tanh saturation needs 0 < L < M, got L = {linear}, M = {bound}")]
    Linear {
        /// The rejected L.
        linear: f64,
        /// Its M.
        bound: f64,
    },
}

/// One generalized saturation function with bound M (Definition 1).
///
/// Evaluation costs one `tanh` at most (none for `Hard` and `Algebraic` but a square root);
/// no allocation, safe on the hard path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    kind: SaturationKind,
    bound: f64,
    linear: f64,
}

impl Saturation {
    /// `kind` with bound `bound`; `linear` is L for `LinearTanh` and ignored otherwise.
    pub fn new(kind: SaturationKind, bound: f64, linear: f64) -> Result<Self, SaturationError> {
        if !(bound.is_finite() && bound > 0.0) {
            return Err(SaturationError::Bound(bound));
        }
        let linear = match kind {
            SaturationKind::Hard => bound,
            SaturationKind::LinearTanh => {
                if !(linear.is_finite() && linear > 0.0 && linear < bound) {
                    return Err(SaturationError::Linear { linear, bound });
                }
                linear
            }
            SaturationKind::Tanh | SaturationKind::Algebraic => 0.0,
        };
        Ok(Self {
            kind,
            bound,
            linear,
        })
    }

    /// `M sat(ς/M)`.
    pub fn hard(bound: f64) -> Result<Self, SaturationError> {
        Self::new(SaturationKind::Hard, bound, bound)
    }

    /// The Section 6 linear-tanh function for (L, M).
    pub fn linear_tanh(linear: f64, bound: f64) -> Result<Self, SaturationError> {
        Self::new(SaturationKind::LinearTanh, bound, linear)
    }

    /// Its member of the family.
    pub fn kind(&self) -> SaturationKind {
        self.kind
    }

    /// M: |σ(ς)| ≤ M for all ς (Definition 1b).
    pub fn bound(&self) -> f64 {
        self.bound
    }

    /// σ'M: the bound of D⁺σ (Lemma 1.2). Every member here has slope 1 at the origin.
    pub fn derivative_bound(&self) -> f64 {
        1.0
    }

    /// `Some(L)` when σ is a linear saturation for (L, M) (Definition 1c).
    pub fn linear_limit(&self) -> Option<f64> {
        match self.kind {
            SaturationKind::Hard | SaturationKind::LinearTanh => Some(self.linear),
            SaturationKind::Tanh | SaturationKind::Algebraic => None,
        }
    }

    /// Whether σ is strictly increasing (needed for σa, and for σP in SPD+).
    pub fn is_strictly_increasing(&self) -> bool {
        self.kind != SaturationKind::Hard
    }

    /// Whether σ is continuously differentiable (needed for σP).
    pub fn is_c1(&self) -> bool {
        self.kind != SaturationKind::Hard
    }

    /// σ(ς).
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        let m = self.bound;
        match self.kind {
            SaturationKind::Hard => x.clamp(-m, m),
            SaturationKind::LinearTanh => {
                let l = self.linear;
                if x.abs() <= l {
                    x
                } else {
                    let s = x.signum();
                    s * l + (m - l) * ((x - s * l) / (m - l)).tanh()
                }
            }
            SaturationKind::Tanh => m * (x / m).tanh(),
            SaturationKind::Algebraic => {
                let r = x / m;
                // Past 1e150·M, (ς/M)² would overflow; σ is M·sign(ς) to within an ulp there.
                if r.abs() > 1e150 {
                    m.copysign(x)
                } else {
                    x / (1.0 + r * r).sqrt()
                }
            }
        }
    }

    /// D⁺σ(ς), the upper right-hand derivative (σ' where σ is differentiable).
    pub fn derivative(&self, x: f64) -> f64 {
        let m = self.bound;
        match self.kind {
            SaturationKind::Hard => {
                if (-m..m).contains(&x) {
                    1.0
                } else {
                    0.0
                }
            }
            SaturationKind::LinearTanh => {
                let l = self.linear;
                if x.abs() <= l {
                    1.0
                } else {
                    let c = ((x.abs() - l) / (m - l)).cosh();
                    1.0 / (c * c)
                }
            }
            SaturationKind::Tanh => {
                let c = (x / m).cosh();
                1.0 / (c * c)
            }
            SaturationKind::Algebraic => {
                let r = x / m;
                if r.abs() > 1e100 {
                    0.0
                } else {
                    (1.0 + r * r).powf(-1.5)
                }
            }
        }
    }

    /// σ⁻¹(y) for |y| < M where σ is strictly increasing; `None` otherwise.
    pub fn inverse(&self, y: f64) -> Option<f64> {
        let m = self.bound;
        if !self.is_strictly_increasing() || y.is_nan() || y.abs() >= m {
            return None;
        }
        let x = match self.kind {
            SaturationKind::Hard => return None,
            SaturationKind::LinearTanh => {
                let l = self.linear;
                if y.abs() <= l {
                    y
                } else {
                    let s = y.signum();
                    s * (l + (m - l) * ((y.abs() - l) / (m - l)).atanh())
                }
            }
            SaturationKind::Tanh => m * (y / m).atanh(),
            SaturationKind::Algebraic => y / (1.0 - (y / m) * (y / m)).sqrt(),
        };
        // One ulp below M the tanh argument can round to exactly 1 (atanh(1) = ∞): such a y
        // has no finite preimage in floating point.
        x.is_finite().then_some(x)
    }

    /// The closest value to `y` that σ can produce with a finite argument: `y` pulled strictly
    /// inside (−M, M). Used before [`Saturation::inverse`] when adopting foreign estimates.
    pub fn clamp_inside(&self, y: f64) -> f64 {
        let limit = self.bound * (1.0 - 1e-9);
        y.clamp(-limit, limit)
    }
}

/// A saturation per component: s(x) = (σ1(x1), …, σn(xn)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaturationVector<const N: usize> {
    members: [Saturation; N],
}

impl<const N: usize> SaturationVector<N> {
    /// From one saturation per component.
    pub fn new(members: [Saturation; N]) -> Self {
        Self { members }
    }

    /// The same kind on every component, bounds `bounds`, L_i = `linear_ratio` · M_i.
    pub fn uniform(
        kind: SaturationKind,
        bounds: &SVector<f64, N>,
        linear_ratio: f64,
    ) -> Result<Self, SaturationError> {
        let mut members = [Saturation::hard(1.0)?; N];
        for (member, &m) in members.iter_mut().zip(bounds.iter()) {
            *member = Saturation::new(kind, m, linear_ratio * m)?;
        }
        Ok(Self { members })
    }

    /// Component i.
    pub fn get(&self, i: usize) -> &Saturation {
        &self.members[i]
    }

    /// All components.
    pub fn members(&self) -> &[Saturation; N] {
        &self.members
    }

    /// (M1, …, Mn).
    pub fn bounds(&self) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|i, _| self.members[i].bound())
    }

    /// s(x), componentwise.
    #[inline]
    pub fn eval(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|i, _| self.members[i].eval(x[i]))
    }

    /// s⁻¹(y), componentwise after pulling y inside the bounds; `None` if some member has no
    /// inverse.
    pub fn inverse_clamped(&self, y: &SVector<f64, N>) -> Option<SVector<f64, N>> {
        let mut x = SVector::<f64, N>::zeros();
        for i in 0..N {
            let m = &self.members[i];
            x[i] = m.inverse(m.clamp_inside(y[i]))?;
        }
        Some(x)
    }
}
