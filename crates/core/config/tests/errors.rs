//! Every kind of bad configuration is refused with a message that names the key, where it came
//! from and what is allowed; and the shipped preset files hold exactly Table I.

use std::path::PathBuf;
use torqueloop_config::{Config, ConfigError, ControllerSection, VariantId};

fn err(src: &str, overrides: &[&str]) -> String {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    match Config::from_toml_str(src, "test.toml", &overrides) {
        Ok(_) => panic!("accepted: {src:?} {overrides:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_contains(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "`{p}` missing from:\n{message}");
    }
}

#[test]
fn malformed_toml_names_the_line() {
    let m = err("[loop]\nperiod_s = 0.0025\nduration_s = = 3\n", &[]);
    assert_contains(&m, &["test.toml", "line 3"]);
}

#[test]
fn unknown_key_in_a_file_names_it_its_line_and_the_known_keys() {
    let m = err("[board]\nideal = true\ndac_bitz = 12\n", &[]);
    assert_contains(&m, &["test.toml", "line 3", "dac_bitz", "dac_bits"]);
    let m = err("[boards]\nideal = true\n", &[]);
    assert_contains(&m, &["line 1", "boards", "board"]);
}

#[test]
fn wrong_type_names_the_key() {
    let m = err("[loop]\nperiod_s = \"fast\"\n", &[]);
    assert_contains(&m, &["line 2", "period_s"]);
    let m = err("[board]\ntorque_limit = [150.0]\n", &[]);
    assert_contains(&m, &["line 2", "torque_limit"]);
}

#[test]
fn out_of_range_in_a_file_names_key_line_and_range() {
    let m = err("[loop]\nperiod_s = 0.0025\n\n[board]\ndac_bits = 40\n", &[]);
    assert_contains(&m, &["test.toml:5", "`board.dac_bits` = 40", "1..=32"]);
    let m = err("[loop]\nperiod_s = -1.0\n", &[]);
    assert_contains(&m, &["test.toml:2", "`loop.period_s` = -1", "> 0"]);
    let m = err("[controller]\nvariant = \"spd\"\nkp = [1500.0, -3.0]\nkd = [1.0, 1.0]\nepsilon = 1e-8\ngamma = [1,1,1,1,1,1,1]\nphi0 = [0,0,0,0,0,0,0]\n[controller.sat_p]\nkind = \"tanh\"\nbound = [1.0, 1.0]\n[controller.sat_d]\nkind = \"hard\"\nbound = [1.0, 1.0]\n[controller.sat_0]\nkind = \"hard\"\nbound = [1.0, 1.0]\n[controller.sat_a]\nkind = \"tanh\"\nbound = [1,1,1,1,1,1,1]\n[controller.de99]\nlambda_p = [1.0, 1.0]\nlambda_d = [1.0, 1.0]\ntheta_min = [0,0,0,0,0,0,0]\ntheta_max = [1,1,1,1,1,1,1]\ntheta_hat0 = [0,0,0,0,0,0,0]\n", &[]);
    assert_contains(&m, &["test.toml:3", "`controller.kp[1]` = -3", "> 0"]);
}

#[test]
fn out_of_range_from_the_command_line_says_set() {
    let m = err("", &["arm.substeps=0"]);
    assert_contains(&m, &["--set", "`arm.substeps` = 0", "1..=1000"]);
    let m = err("", &["metrics.rms_window_s=[5.0, 2.0]"]);
    assert_contains(&m, &["--set", "metrics.rms_window_s", "0 ≤ t1 < t2"]);
}

#[test]
fn bad_overrides_are_refused_with_the_keys_that_exist() {
    let m = err("", &["board.dac_bitz=3"]);
    assert_contains(
        &m,
        &[
            "--set board.dac_bitz=3",
            "unknown key `board.dac_bitz`",
            "dac_bits",
        ],
    );
    let m = err("", &["nosuch.key=3"]);
    assert_contains(&m, &["unknown section `nosuch`", "board", "controller"]);
    let m = err("", &["board.ideal"]);
    assert_contains(&m, &["--set board.ideal", "expected section.key=value"]);
    let m = err("", &["board=3"]);
    assert_contains(&m, &["not a section.key path"]);
    let m = err("", &["board.dac_bits=many"]);
    assert_contains(&m, &["--set board.dac_bits=many", "invalid type"]);
    let m = err("", &["controller.sat_p=3"]);
    assert_contains(&m, &["is a section", "bound", "kind"]);
}

#[test]
fn unknown_variant_and_saturation_kind_list_the_valid_ones() {
    let m = err("", &["controller.variant=pid"]);
    assert_contains(&m, &["unknown variant `pid`", "spsd", "spd-exact", "de99"]);
    let m = err("", &["controller.sat_p.kind=logistic"]);
    assert_contains(&m, &["logistic", "linear-tanh", "algebraic"]);
}

#[test]
fn a_non_physical_arm_is_refused() {
    let m = err(
        "",
        &["arm.theta=[0.1, 1.0, 0.102, 2.288, 0.175, 38.465, 1.825]"],
    );
    assert_contains(&m, &["`arm.theta`", "positive definite"]);
}

#[test]
fn a_missing_file_says_which() {
    let e = Config::load(&PathBuf::from("/nonexistent/torqueloop.toml"), &[]).unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }));
    assert_contains(
        &e.to_string(),
        &["cannot read config file /nonexistent/torqueloop.toml"],
    );
}

#[test]
fn overrides_apply_in_order_and_reach_every_level() {
    let cfg = Config::builtin(&[
        "controller.variant=spsd".into(),
        "controller.sat_p.bound=[30, 3]".into(),
        "controller.de99.lambda_p=[1.0, 2.0]".into(),
        "loop.duration_s=1".into(),
        "loop.duration_s=2".into(),
    ])
    .unwrap();
    assert_eq!(cfg.controller.variant, VariantId::Spsd);
    assert_eq!(cfg.controller.sat_p.bound, [30.0, 3.0]);
    assert_eq!(cfg.controller.de99.lambda_p, [1.0, 2.0]);
    assert_eq!(cfg.r#loop.duration_s, 2.0);
}

#[test]
fn preset_files_hold_table_i_exactly() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../configs");
    for v in [
        VariantId::Spsd,
        VariantId::Spd,
        VariantId::Spdhc,
        VariantId::De99,
    ] {
        let path = dir.join(format!("paper-{}.toml", v.id()));
        let cfg = Config::load(&path, &[]).unwrap();
        assert_eq!(
            cfg.controller,
            ControllerSection::preset(v),
            "{}",
            path.display()
        );
        assert_eq!(cfg.r#loop.period_s, 0.0025);
        assert_eq!(cfg.r#loop.duration_s, 10.0);
        assert_eq!(cfg.cycles(), 4000);
        let everything_else = Config {
            controller: cfg.controller.clone(),
            ..Config::default()
        };
        assert_eq!(
            cfg,
            everything_else,
            "{}: only [controller] differs from the defaults",
            path.display()
        );
        assert!(cfg.check_conditions().is_ok());
    }
}

#[test]
fn a_round_trip_through_toml_is_lossless() {
    let cfg = Config::builtin(&["arm.coulomb=[1.5, 0.25]".into()]).unwrap();
    let again = Config::from_toml_str(&cfg.to_toml().unwrap(), "round trip", &[]).unwrap();
    assert_eq!(cfg, again);
}

#[test]
fn the_os_baseline_needs_realtime() {
    let m = err("", &["plant.mode=lockstep", "plant.baseline=true"]);
    assert_contains(&m, &["`plant.baseline`", "realtime"]);
}

#[test]
fn the_supervisor_never_shares_a_loop_core() {
    let m = err("", &["rt.plant_core=1", "rt.supervisor_core=1"]);
    assert_contains(&m, &["`rt.supervisor_core` = 1", "must not be a loop core"]);
}

#[test]
fn a_retired_transport_is_refused_naming_the_one_hard_path() {
    for m in [
        err("[ipc]\ntransport = \"pubsub\"\n", &[]),
        err("", &["ipc.transport=pubsub"]),
    ] {
        assert_contains(
            &m,
            &[
                "`ipc.transport` = \"pubsub\"",
                "only \"blackboard\" is accepted, the one hard path",
                "delete the key",
            ],
        );
    }
    assert_contains(&err("", &["ipc.transport=zenoh"]), &["\"zenoh\""]);
    // What every run directory's config.toml says still loads, and is not written back.
    let old = Config::from_toml_str("[ipc]\ntransport = \"blackboard\"\n", "old.toml", &[])
        .expect("an old run directory's config loads");
    assert!(!old.to_toml().unwrap().contains("transport"));
    let set = Config::from_toml_str("", "test.toml", &["ipc.transport=blackboard".into()]);
    assert!(set.is_ok(), "{set:?}");
}
