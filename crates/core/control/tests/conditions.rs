//! The conditions checker: Table I passes with the paper's own numbers, and every inequality has
//! a parameter set that breaks it and is refused by name.

use torqueloop_control::conditions::{check, ConditionReport, PlantLimits, Severity};
use torqueloop_control::{presets, LawSpec, SaturationKind, SinusoidTrajectory, Variant};
use torqueloop_model::{TwoLinkArm, Vector};

fn limits_with(torque: [f64; 2], omega: f64) -> PlantLimits<2, 7> {
    let traj = SinusoidTrajectory {
        omega,
        ..SinusoidTrajectory::paper()
    };
    PlantLimits::of(
        &TwoLinkArm::paper(),
        Vector::<2>::from(torque),
        traj.motion_bounds(),
    )
}

fn limits() -> PlantLimits<2, 7> {
    limits_with([150.0, 15.0], 1.2)
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

fn refused_ids(report: &ConditionReport<2>) -> Vec<&'static str> {
    report.refusals().map(|c| c.id).collect()
}

/// Asserts `spec` is refused and that inequality `id` is among the reasons, in the message too.
fn assert_refused_by(spec: &LawSpec<2, 7>, plant: &PlantLimits<2, 7>, id: &str, text: &str) {
    let report = check(spec, plant);
    assert!(
        refused_ids(&report).contains(&id),
        "{id} should refuse {:?}; refusals: {:?}",
        spec.variant,
        refused_ids(&report)
    );
    let message = report.into_result().unwrap_err().to_string();
    assert!(message.contains(text), "message lacks `{text}`:\n{message}");
}

#[test]
fn table_i_presets_pass_with_the_papers_numbers() {
    for v in [Variant::Spsd, Variant::Spd, Variant::Spdhc] {
        let report = check(&presets::paper(v), &limits());
        assert!(report.accepted(), "{v}: {:?}", refused_ids(&report));
        let b_g = report.b_g.unwrap();
        let b_d = report.b_d.unwrap();
        assert_eq!(round4(b_g[0]), 50.362, "BΘa_g1");
        assert_eq!(round4(b_g[1]), 2.281, "BΘa_g2");
        assert_eq!(round4(b_d[0]), 58.6872, "BΘa_D1");
        assert_eq!(round4(b_d[1]), 2.9536, "BΘa_D2");
        // Every inequality of (16), the form's own and the assumptions is in the report.
        let ids: Vec<_> = report.checks.iter().map(|c| c.id).collect();
        let form = match v {
            Variant::Spsd => "25",
            Variant::Spd => "27",
            _ => "29",
        };
        for id in ["16a", "16b", "16c", form, "A1", "A2", "11"] {
            assert!(ids.contains(&id), "{v}: no check {id}");
        }
    }
    let de99 = check(&presets::paper(Variant::De99), &limits());
    assert!(de99.accepted(), "De99: {:?}", refused_ids(&de99));
}

#[test]
fn epsilon_bound_of_eq_11_matches_table_i() {
    // experiment.md: ε2 ≈ 1.017e-7 for κ = 20 and ≈ 4.15e-8 for κ = 150; ε1 is far larger.
    // With the bounds the paper quotes, each Table I ε sits just under its εM.
    let quoted = PlantLimits {
        model: TwoLinkArm::paper_quoted_bounds(),
        ..limits()
    };
    for (v, expected) in [
        (Variant::Spsd, 1.0169e-7),
        (Variant::Spdhc, 1.0167e-7),
        (Variant::Spd, 4.15e-8),
    ] {
        let spec = presets::paper(v);
        let report = check(&spec, &quoted);
        let eps_m = report.epsilon_max.unwrap();
        assert!(
            (eps_m - expected).abs() < 2e-3 * expected,
            "{v}: εM = {eps_m}"
        );
        assert!(
            spec.epsilon < eps_m,
            "{v}: Table I's ε = {} ≥ εM = {eps_m}",
            spec.epsilon
        );
        assert!(
            eps_m - spec.epsilon < 1e-3 * eps_m,
            "{v}: ε is chosen just under εM"
        );
        assert_eq!(report.warnings().count(), 0, "{v}");
    }
    // With kC computed from θ (√3·θ2 = 0.14549 < 0.1455), fm − kC·Bdv grows and so does εM.
    let computed = check(&presets::paper(Variant::Spsd), &limits())
        .epsilon_max
        .unwrap();
    assert!(computed > 1.0169e-7 && computed < 1.05e-7, "{computed}");
}

#[test]
fn a_large_epsilon_only_warns() {
    let spec = LawSpec {
        epsilon: 1e-3,
        ..presets::paper(Variant::Spd)
    };
    let report = check(&spec, &limits());
    assert!(
        report.accepted(),
        "(11) is sufficient, not necessary: never a refusal"
    );
    let warnings: Vec<_> = report.warnings().collect();
    assert_eq!(warnings.len(), 1);
    assert_eq!(warnings[0].id, "11");
    assert_eq!(warnings[0].severity, Severity::Warn);
    assert!(warnings[0].margin().unwrap() < 0.0);
}

#[test]
fn margins_are_right_minus_left() {
    let report = check(&presets::paper(Variant::Spsd), &limits());
    let c25 = report.checks.iter().find(|c| c.id == "25").unwrap();
    assert_eq!(c25.lhs, Some(80.0));
    assert_eq!(round4(c25.rhs.unwrap()), round4(150.0 - 58.687176));
    assert_eq!(
        round4(c25.margin().unwrap()),
        round4(150.0 - 58.687176 - 80.0)
    );
}

#[test]
fn sp_sd_with_mp1_60_is_refused_by_25() {
    let mut spec = presets::paper(Variant::Spsd);
    spec.sat_p.bound[0] = 60.0;
    assert_refused_by(&spec, &limits(), "25", "(25) MP1 + MD1 < T1 − BΘa_D1");
}

#[test]
fn each_inequality_refuses_by_name() {
    let plant = limits();
    // (16a): an estimate bound below the true parameter.
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_a.bound[5] = 30.0;
    assert_refused_by(&spec, &plant, "16a", "(16a) |θ6| < Ma6");
    // (16b): gravity estimate bounds too large for T1.
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_a.bound[5] = 160.0;
    assert_refused_by(&spec, &plant, "16b", "(16b) BΘa_g1 < T1");
    // (16c) alone: Ma7 = 14.5 keeps BΘa_g2 < 15 but not BΘa_D2.
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_a.bound[6] = 14.5;
    assert_refused_by(&spec, &plant, "16c", "(16c) BΘa_D2 < T2");
    // (27).
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_p.bound[0] = 95.0;
    assert_refused_by(&spec, &plant, "27", "(27) MP1 ≤ T1 − BΘa_D1");
    // (29): BΘa_D1 + MP1 < L0_1, and M0 < T.
    let mut spec = presets::paper(Variant::Spdhc);
    spec.sat_p.bound[0] = 80.0;
    assert_refused_by(&spec, &plant, "29", "(29) BΘa_D1 + MP1 < L01");
    let mut spec = presets::paper(Variant::Spdhc);
    spec.sat_0.bound[1] = 16.0;
    assert_refused_by(&spec, &plant, "29", "(29) M02 < T2");
    // Assumption 1: a drive too weak to hold the arm against gravity.
    let weak = limits_with([150.0, 1.5], 1.2);
    assert_refused_by(
        &presets::paper(Variant::Spd),
        &weak,
        "A1",
        "Assumption 1, Bg2 < T2",
    );
    // Assumption 2: ω above fm/kC ≈ 1.2027.
    let fast = limits_with([150.0, 15.0], 1.25);
    assert_refused_by(
        &presets::paper(Variant::Spd),
        &fast,
        "A2",
        "Assumption 2, Bdv < fm / kC",
    );
}

#[test]
fn exact_forms_check_32_34_36() {
    let plant = limits();
    for v in [Variant::SpsdExact, Variant::SpdExact, Variant::SpdhcExact] {
        let report = check(&presets::paper(v), &plant);
        assert!(report.accepted(), "{v}: {:?}", refused_ids(&report));
    }
    let mut spec = presets::paper(Variant::SpsdExact);
    spec.sat_p.bound[1] = 10.0;
    assert_refused_by(&spec, &plant, "32", "(32) MP2 + MD2 < T2 − B_D2");
    let mut spec = presets::paper(Variant::SpdExact);
    spec.sat_p.bound[1] = 14.0;
    assert_refused_by(&spec, &plant, "34", "(34) MP2 ≤ T2 − B_D2");
    let mut spec = presets::paper(Variant::SpdhcExact);
    spec.sat_p.bound[0] = 100.0;
    assert_refused_by(&spec, &plant, "36", "(36) B_D1 + MP1 < L01");
    let unknown = PlantLimits {
        theta: None,
        ..plant
    };
    assert_refused_by(
        &presets::paper(Variant::SpdExact),
        &unknown,
        "theta",
        "needs the plant's θ",
    );
}

#[test]
fn de99_torque_bound_and_projection_box() {
    let plant = limits();
    let mut spec = presets::paper(Variant::De99);
    spec.kp[0] = 100.0;
    assert_refused_by(&spec, &plant, "De99", "kP1 + kD1 + BΘ_D1 < T1");
    let mut spec = presets::paper(Variant::De99);
    spec.theta_hat0[2] = 1.0;
    assert_refused_by(&spec, &plant, "box", "θ̂3(0) = 1 inside");
    let mut spec = presets::paper(Variant::De99);
    spec.theta_min[5] = 40.0;
    assert_refused_by(&spec, &plant, "box", "θ6 = 38.465 inside");
}

#[test]
fn saturation_structure_is_required() {
    let plant = limits();
    let mut spec = presets::paper(Variant::Spsd);
    spec.sat_a.kind = SaturationKind::Hard;
    assert_refused_by(&spec, &plant, "sa", "sa must be strictly increasing");
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_p.kind = SaturationKind::Hard;
    assert_refused_by(
        &spec,
        &plant,
        "sP",
        "sP must be continuously differentiable",
    );
    let mut spec = presets::paper(Variant::Spdhc);
    spec.sat_0.kind = SaturationKind::Tanh;
    assert_refused_by(&spec, &plant, "s0", "must be a linear saturation");
    let mut spec = presets::paper(Variant::Spd);
    spec.kd[1] = -1.0;
    assert_refused_by(&spec, &plant, "gains", "kD2 = -1 must be positive");
    // Other family members are accepted where the structure allows them.
    let mut spec = presets::paper(Variant::Spd);
    spec.sat_p.kind = SaturationKind::Algebraic;
    spec.sat_a.kind = SaturationKind::Tanh;
    assert!(check(&spec, &plant).accepted());
}
