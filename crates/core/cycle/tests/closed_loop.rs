//! The paper's Section 6 in simulation: every preset tracks without ever reaching the torque
//! bounds, SPD+ settles first, De99 has the largest post-transient error, and the estimates stay
//! inside their bounds — on the ideal board, the realistic board, and with Coulomb friction.
//! Then the global claim: convergence from far initial conditions with the bound intact.

use std::path::PathBuf;
use torqueloop_config::Config;
use torqueloop_control::presets::{MA, THETA_MIN};
use torqueloop_cycle::{simulate, SimRun};

const PRESETS: [&str; 4] = ["spsd", "spd", "spdhc", "de99"];

fn config_path(variant: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../../configs/paper-{variant}.toml"))
}

fn run(variant: &str, overrides: &[&str]) -> (Config, SimRun) {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let cfg = Config::load(&config_path(variant), &overrides).expect("preset config loads");
    let run = simulate(&cfg).expect("preset passes the conditions checker");
    (cfg, run)
}

fn assert_bounded_and_tracking(variant: &str, cfg: &Config, run: &SimRun, scenario: &str) {
    let m = &run.metrics;
    let t = cfg.board.torque_limit;
    assert_eq!(m.cycles, 4000, "{variant}/{scenario}");
    assert_eq!(m.saturated_cycles, 0, "{variant}/{scenario}: u reached T");
    for s in &run.samples {
        for (i, limit) in t.iter().enumerate() {
            assert!(
                s.u[i].abs() < *limit,
                "{variant}/{scenario}: |u{}| = {} ≥ T at t = {}",
                i + 1,
                s.u[i].abs(),
                s.t
            );
        }
        for j in 0..7 {
            let th = s.theta_hat[j];
            let ok = if variant == "de99" {
                (THETA_MIN[j]..=MA[j]).contains(&th)
            } else {
                th.abs() <= MA[j]
            };
            assert!(
                ok,
                "{variant}/{scenario}: θ̂{} = {th} left its bounds at t = {}",
                j + 1,
                s.t
            );
        }
    }
    let settle = m
        .settle_time_s
        .unwrap_or_else(|| panic!("{variant}/{scenario}: never settled"));
    assert!(settle < 3.0, "{variant}/{scenario}: settles at {settle} s");
    let rms = m.rms_error.expect("window [2, 10] holds samples");
    assert!(rms < 0.03, "{variant}/{scenario}: RMS {rms}");
}

fn check_scenario(scenario: &str, overrides: &[&str]) {
    let mut settle = Vec::new();
    let mut rms = Vec::new();
    for v in PRESETS {
        let (cfg, r) = run(v, overrides);
        assert_bounded_and_tracking(v, &cfg, &r, scenario);
        settle.push((v, r.metrics.settle_time_s.unwrap()));
        rms.push((v, r.metrics.rms_error.unwrap()));
    }
    let fastest = settle.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_eq!(
        fastest.0, "spd",
        "{scenario}: SPD+ must settle first: {settle:?}"
    );
    let worst = rms.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_eq!(
        worst.0, "de99",
        "{scenario}: De99 must have the largest RMS: {rms:?}"
    );
}

#[test]
fn presets_on_the_ideal_board_reproduce_section_6() {
    check_scenario("ideal board", &["board.ideal=true"]);
}

#[test]
fn presets_on_the_realistic_board_reproduce_section_6() {
    check_scenario(
        "realistic board",
        &["board.ideal=false", "board.velocity=difference"],
    );
}

#[test]
fn presets_with_coulomb_friction_reproduce_section_6() {
    check_scenario("Coulomb friction", &["arm.coulomb=[3.0, 0.5]"]);
}

#[test]
fn coulomb_friction_raises_the_post_transient_error() {
    // The rig's unmodelled Coulomb friction is why its RMS is larger than the ideal model's.
    for v in ["spsd", "spd", "spdhc"] {
        let (_, clean) = run(v, &["board.ideal=true"]);
        let (_, rough) = run(v, &["board.ideal=true", "arm.coulomb=[3.0, 0.5]"]);
        assert!(
            rough.metrics.rms_error.unwrap() > clean.metrics.rms_error.unwrap(),
            "{v}: Coulomb friction should cost tracking accuracy"
        );
    }
}

#[test]
fn exact_parameter_forms_track_better_than_adaptive_ones() {
    for v in ["spsd", "spd", "spdhc"] {
        let (_, adaptive) = run(v, &["board.ideal=true"]);
        let exact_variant = format!("controller.variant={v}-exact");
        let (cfg, exact) = run(v, &["board.ideal=true", &exact_variant]);
        assert_bounded_and_tracking(&format!("{v}-exact"), &cfg, &exact, "ideal board");
        assert!(exact.metrics.rms_error.unwrap() < adaptive.metrics.rms_error.unwrap() / 10.0);
        assert_eq!(
            exact.metrics.theta_hat_final, cfg.arm.theta,
            "{v}-exact uses θ itself"
        );
    }
}

#[test]
fn global_convergence_from_far_initial_conditions() {
    // Positions several radians off, large velocities, φ(0) about three times outside the
    // estimate bounds (Ma): Proposition 2 promises convergence with |u_i| < T_i throughout.
    let far = [
        "arm.q0=[-4.0, 5.0]",
        "arm.dq0=[8.0, -8.0]",
        "controller.phi0=[9.0, 0.3, 0.4, 9.0, 0.7, 150.0, 7.0]",
        "loop.duration_s=20.0",
        "metrics.rms_window_s=[15.0, 20.0]",
    ];
    for v in [
        "spsd",
        "spd",
        "spdhc",
        "spsd-exact",
        "spd-exact",
        "spdhc-exact",
    ] {
        let base = v.trim_end_matches("-exact");
        let variant = format!("controller.variant={v}");
        let mut overrides = far.to_vec();
        overrides.push(&variant);
        let (cfg, r) = run(base, &overrides);
        let m = &r.metrics;
        assert_eq!(m.saturated_cycles, 0, "{v}: the torque bound broke");
        assert!(
            m.max_abs_u[0] < cfg.board.torque_limit[0]
                && m.max_abs_u[1] < cfg.board.torque_limit[1]
        );
        let settle = m
            .settle_time_s
            .unwrap_or_else(|| panic!("{v}: did not converge in 20 s"));
        assert!(settle < 10.0, "{v}: settled only at {settle} s");
        assert!(
            m.rms_error.unwrap() < 0.01,
            "{v}: RMS on [15, 20] s = {:?}",
            m.rms_error
        );
    }
}

#[test]
fn the_simulation_is_deterministic() {
    let (_, a) = run("spdhc", &["arm.coulomb=[3.0, 0.5]"]);
    let (_, b) = run("spdhc", &["arm.coulomb=[3.0, 0.5]"]);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.metrics, b.metrics);
}
