//! Table I of the paper, exactly as decoded in `shared/paper/experiment.md`.

use crate::law::{LawSpec, SaturationSpec, Variant};
use crate::saturation::SaturationKind;
use nalgebra::SVector;

type Vector<const N: usize> = SVector<f64, N>;

/// Ma, the estimate bounds of the three bounded schemes (and θM of De99).
pub const MA: [f64; 7] = [2.939, 0.105, 0.127, 2.86, 0.219, 48.081, 2.281];
/// φ(0) of the bounded schemes, and θ̂(0) of De99.
pub const PHI0: [f64; 7] = [2.88, 0.103, 0.125, 2.803, 0.214, 47.119, 2.235];
/// Γ, common to all four.
pub const GAMMA: [f64; 7] = [20.0, 0.5, 0.1, 1.5, 0.1, 10.0, 0.25];
/// θm of De99's projection.
pub const THETA_MIN: [f64; 7] = [0.588, 0.021, 0.025, 0.572, 0.044, 9.616, 0.456];
/// L = 0.9 M for every linear-tanh function of Section 6.
pub const LINEAR_RATIO: f64 = 0.9;

fn v2(a: f64, b: f64) -> Vector<2> {
    Vector::<2>::new(a, b)
}

fn linear_tanh<const N: usize>(bound: Vector<N>) -> SaturationSpec<N> {
    SaturationSpec {
        kind: SaturationKind::LinearTanh,
        bound,
        linear_ratio: LINEAR_RATIO,
    }
}

fn hard(bound: Vector<2>) -> SaturationSpec<2> {
    SaturationSpec {
        kind: SaturationKind::Hard,
        bound,
        linear_ratio: 1.0,
    }
}

fn base(variant: Variant) -> LawSpec<2, 7> {
    let ma = Vector::<7>::from(MA);
    LawSpec {
        variant,
        kp: v2(1500.0, 300.0),
        kd: v2(20.0, 5.0),
        epsilon: 1.0167e-7,
        gamma: Vector::<7>::from(GAMMA),
        sat_p: linear_tanh(v2(40.0, 4.0)),
        sat_d: hard(v2(40.0, 4.0)),
        sat_0: hard(v2(130.0, 13.0)),
        sat_a: linear_tanh(ma),
        phi0: Vector::<7>::from(PHI0),
        lambda_p: v2(20.0, 10.0),
        lambda_d: v2(3.0, 3.0),
        theta_min: Vector::<7>::from(THETA_MIN),
        theta_max: ma,
        theta_hat0: Vector::<7>::from(PHI0),
    }
}

/// The Table I configuration of `variant`; an exact form takes its adaptive twin's gains.
pub fn paper(variant: Variant) -> LawSpec<2, 7> {
    let spec = base(variant);
    match variant {
        Variant::Spsd | Variant::SpsdExact => spec,
        Variant::Spdhc | Variant::SpdhcExact => LawSpec {
            epsilon: 1.0165e-7,
            sat_p: linear_tanh(v2(45.0, 4.5)),
            ..spec
        },
        Variant::Spd | Variant::SpdExact => LawSpec {
            epsilon: 4.15e-8,
            kd: v2(150.0, 20.0),
            sat_p: linear_tanh(v2(85.0, 8.5)),
            ..spec
        },
        Variant::De99 => LawSpec {
            epsilon: 3.0,
            kp: v2(70.0, 7.9),
            kd: v2(10.0, 3.8),
            ..spec
        },
    }
}

/// The RMS of ‖q̄‖ on [2, 10] s the paper measured on the real rig (Table I).
pub fn paper_rig_rms(variant: Variant) -> Option<f64> {
    match variant {
        Variant::Spsd => Some(0.0138),
        Variant::Spdhc => Some(0.0106),
        Variant::Spd => Some(0.0172),
        Variant::De99 => Some(0.0314),
        _ => None,
    }
}
