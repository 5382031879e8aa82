//! The control-law trait, the variant ids, and the parameter set every law is built from.

use crate::saturation::{SaturationError, SaturationKind, SaturationVector};
use crate::trajectory::Desired;
use nalgebra::SVector;
use std::fmt;

type Vector<const N: usize> = SVector<f64, N>;

/// Every law torqueloop runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variant {
    /// Adaptive SP-SD+ (eqs. 17–18 with 24).
    Spsd,
    /// Adaptive SPD+ (eqs. 17–18 with 26).
    Spd,
    /// Adaptive SPDhc+-like (eqs. 17–18 with 28).
    Spdhc,
    /// SP-SD+ with the exact parameters (eq. 3 with 31).
    SpsdExact,
    /// SPD+ with the exact parameters (eq. 3 with 33).
    SpdExact,
    /// SPDhc+-like with the exact parameters (eq. 3 with 35).
    SpdhcExact,
    /// The comparison baseline of ref. \[7\] with its discontinuous projection.
    De99,
}

impl Variant {
    /// Every variant, in a stable order (its index is the wire id).
    pub const ALL: [Variant; 7] = [
        Variant::Spsd,
        Variant::Spd,
        Variant::Spdhc,
        Variant::SpsdExact,
        Variant::SpdExact,
        Variant::SpdhcExact,
        Variant::De99,
    ];

    /// The id used in configs, requests and reports.
    pub fn id(self) -> &'static str {
        match self {
            Variant::Spsd => "spsd",
            Variant::Spd => "spd",
            Variant::Spdhc => "spdhc",
            Variant::SpsdExact => "spsd-exact",
            Variant::SpdExact => "spd-exact",
            Variant::SpdhcExact => "spdhc-exact",
            Variant::De99 => "de99",
        }
    }

    /// The paper's name.
    pub fn title(self) -> &'static str {
        match self {
            Variant::Spsd => "adaptive SP-SD+",
            Variant::Spd => "adaptive SPD+",
            Variant::Spdhc => "adaptive SPDhc+-like",
            Variant::SpsdExact => "SP-SD+ (exact parameters)",
            Variant::SpdExact => "SPD+ (exact parameters)",
            Variant::SpdhcExact => "SPDhc+-like (exact parameters)",
            Variant::De99 => "De99",
        }
    }

    /// Parses an id; the error lists the valid ones.
    pub fn from_id(id: &str) -> Result<Self, UnknownVariant> {
        Self::ALL
            .into_iter()
            .find(|v| v.id() == id)
            .ok_or_else(|| UnknownVariant(id.to_owned()))
    }

    /// A stable small integer for the wire.
    pub fn wire_id(self) -> u8 {
        Self::ALL.iter().position(|&v| v == self).unwrap_or(0) as u8
    }

    /// The inverse of [`Variant::wire_id`].
    pub fn from_wire_id(id: u8) -> Option<Self> {
        Self::ALL.get(usize::from(id)).copied()
    }

    /// The variant number reserved for a law outside torqueloop: an external controller (such
    /// as `clients/python`'s) puts it in `TorqueCommand::variant`. No [`Variant`] has it, so
    /// it is never selectable (`--variant`, `[[swap]]`, switch requests refuse it); live lines
    /// and reports show it as [`Variant::EXTERNAL_NAME`].
    pub const EXTERNAL_WIRE_ID: u8 = 255;

    /// How live lines and reports name [`Variant::EXTERNAL_WIRE_ID`].
    pub const EXTERNAL_NAME: &'static str = "external";

    /// The name to show for the variant number `id` a sample carries: a variant's id (`spd`),
    /// [`Variant::EXTERNAL_NAME`] for [`Variant::EXTERNAL_WIRE_ID`], `None` for a number no law
    /// has (such as `u32::MAX`, a cycle without an applied command).
    pub fn wire_name(id: u32) -> Option<&'static str> {
        match u8::try_from(id) {
            Ok(Self::EXTERNAL_WIRE_ID) => Some(Self::EXTERNAL_NAME),
            Ok(id) => Self::from_wire_id(id).map(Self::id),
            Err(_) => None,
        }
    }

    /// Whether the law uses the exact parameters instead of estimating them.
    pub fn is_exact(self) -> bool {
        matches!(
            self,
            Variant::SpsdExact | Variant::SpdExact | Variant::SpdhcExact
        )
    }

    /// The damping structure (SP-SD+, SPD+, SPDhc+-like), or `None` for De99.
    pub fn form(self) -> Option<Form> {
        match self {
            Variant::Spsd | Variant::SpsdExact => Some(Form::SpSd),
            Variant::Spd | Variant::SpdExact => Some(Form::Spd),
            Variant::Spdhc | Variant::SpdhcExact => Some(Form::Spdhc),
            Variant::De99 => None,
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// The three damping structures of Remark 7 / Appendix A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Form {
    /// sd = sD(KD q̄̇) (eq. 24).
    SpSd,
    /// sd = sP(KP q̄ + KD q̄̇) − sP(KP q̄) (eq. 26).
    Spd,
    /// sd = s0(Yθ̂ − sP(KP q̄)) − s0(Yθ̂ − sP(KP q̄) − KD q̄̇) (eq. 28).
    Spdhc,
}

/// A variant id nobody knows.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown variant `{0}`; the variants are spsd, spd, spdhc, spsd-exact, spd-exact, spdhc-exact, de99")]
pub struct UnknownVariant(pub String);

/// What a law sees at control instant k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawInput<const N: usize> {
    /// Measured positions q (rad).
    pub q: Vector<N>,
    /// Measured (or estimated) velocities q̇ (rad/s).
    pub dq: Vector<N>,
    /// The desired state at this instant.
    pub desired: Desired<N>,
    /// The time to the next control instant, over which the adaptation is integrated (s).
    pub dt: f64,
}

/// The adaptation state a law exposes, so a swap can carry it to another law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptationState<const P: usize> {
    /// θ̂, the parameter estimate the law uses now.
    pub theta_hat: Vector<P>,
    /// φ, the internal state with θ̂ = sa(φ), for the bounded adaptive laws.
    pub phi: Option<Vector<P>>,
}

/// A control law: from (q, q̇, qd, q̇d, q̈d) to u, advancing its own adaptation.
///
/// `step` is the hard-path call: every implementation here is allocation-free, lock-free and
/// costs a few hundred nanoseconds (see `benches/control_step.rs`).
pub trait ControlLaw<const N: usize, const P: usize>: Send {
    /// Which law this is.
    fn variant(&self) -> Variant;
    /// Computes u_k from the input, then integrates the adaptation over `input.dt`
    /// (explicit Euler, as the DSP does).
    fn step(&mut self, input: &LawInput<N>) -> Vector<N>;
    /// The adaptation state (θ̂ now, and φ where there is one).
    fn adaptation(&self) -> AdaptationState<P>;
    /// Starts from an estimate produced elsewhere (a swap): θ̂ is pulled inside this law's own
    /// bounds, and φ = sa⁻¹(θ̂). A law with exact parameters ignores it.
    fn adopt_estimate(&mut self, theta_hat: &Vector<P>);
}

/// A saturation family member with per-component bounds, as configured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaturationSpec<const N: usize> {
    /// The family member.
    pub kind: SaturationKind,
    /// M_i per component.
    pub bound: Vector<N>,
    /// L_i = linear_ratio · M_i (linear-tanh only).
    pub linear_ratio: f64,
}

impl<const N: usize> SaturationSpec<N> {
    /// Builds the saturation vector.
    pub fn build(&self) -> Result<SaturationVector<N>, SaturationError> {
        SaturationVector::uniform(self.kind, &self.bound, self.linear_ratio)
    }
}

/// Every parameter of every law; each variant reads the ones it needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawSpec<const N: usize, const P: usize> {
    /// Which law.
    pub variant: Variant,
    /// KP (diagonal).
    pub kp: Vector<N>,
    /// KD (diagonal).
    pub kd: Vector<N>,
    /// ε of (18a), or of r = q̄̇ + ε Th(q̄) for De99.
    pub epsilon: f64,
    /// Γ (diagonal).
    pub gamma: Vector<P>,
    /// sP.
    pub sat_p: SaturationSpec<N>,
    /// sD (SP-SD+).
    pub sat_d: SaturationSpec<N>,
    /// s0 (SPDhc+-like).
    pub sat_0: SaturationSpec<N>,
    /// sa, with bounds Ma (bounded adaptive laws).
    pub sat_a: SaturationSpec<P>,
    /// φ(0) (bounded adaptive laws).
    pub phi0: Vector<P>,
    /// ΛP (De99).
    pub lambda_p: Vector<N>,
    /// ΛD (De99).
    pub lambda_d: Vector<N>,
    /// θm, the projection's lower bounds (De99).
    pub theta_min: Vector<P>,
    /// θM, the projection's upper bounds (De99).
    pub theta_max: Vector<P>,
    /// θ̂(0) (De99).
    pub theta_hat0: Vector<P>,
}

impl<const N: usize, const P: usize> LawSpec<N, P> {
    /// The same parameters for another variant (the exact form of an adaptive preset, say).
    pub fn with_variant(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_external_variant_number_is_reserved_and_named() {
        assert!(Variant::ALL
            .iter()
            .all(|v| v.wire_id() != Variant::EXTERNAL_WIRE_ID));
        assert_eq!(Variant::from_wire_id(Variant::EXTERNAL_WIRE_ID), None);
        assert!(
            Variant::from_id(Variant::EXTERNAL_NAME).is_err(),
            "not selectable"
        );
        assert_eq!(
            Variant::wire_name(u32::from(Variant::EXTERNAL_WIRE_ID)),
            Some("external")
        );
        for v in Variant::ALL {
            assert_eq!(Variant::wire_name(u32::from(v.wire_id())), Some(v.id()));
        }
        assert_eq!(Variant::wire_name(7), None);
        assert_eq!(Variant::wire_name(u32::MAX), None);
        assert_eq!(Variant::wire_name(256 + 255), None);
    }
}
