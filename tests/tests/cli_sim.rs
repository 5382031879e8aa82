//! `torqueloop sim`, run as a user runs it.

use torqueloop_system_tests::{binary, config, json, run, temp_dir};

#[test]
fn sim_json_has_every_key_and_matches_the_library() {
    for v in ["spsd", "spd", "spdhc", "de99"] {
        let path = config(&format!("paper-{v}.toml"));
        let out = run(binary("torqueloop")
            .args(["sim", "--json", "--config"])
            .arg(&path));
        assert!(
            out.status.success(),
            "{v}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j = json(&out);
        for key in [
            "variant",
            "cycles",
            "period_s",
            "rms_error",
            "max_abs_u",
            "max_abs_tau",
            "saturated_cycles",
            "settle_time_s",
            "theta_hat_final",
        ] {
            assert!(j.get(key).is_some(), "{v}: key {key} missing in {j}");
        }
        assert_eq!(j["variant"], v);
        assert_eq!(j["cycles"], 4000);
        assert_eq!(j["saturated_cycles"], 0);
        let cfg = torqueloop_config::Config::load(&path, &[]).unwrap();
        let lib = torqueloop_cycle::simulate(&cfg).unwrap().metrics;
        assert_eq!(
            j["rms_error"].as_f64(),
            lib.rms_error,
            "{v}: the binary and the library agree"
        );
    }
}

#[test]
fn sim_out_writes_csv_json_and_both_figures() {
    let dir = temp_dir("sim-out");
    let out = run(binary("torqueloop")
        .args(["sim", "--set", "loop.duration_s=1.0", "--out"])
        .arg(&dir));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("seq,t,q1,q2,qd1,qd2,e1,e2,u1,u2,tau1,tau2,theta_hat1"));
    assert_eq!(lines.count(), 400, "one row per control instant");
    for png in ["position_errors.png", "control_signals.png"] {
        let bytes = std::fs::read(dir.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png} is a PNG");
        assert!(bytes.len() > 10_000, "{png} has content");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["cycles"], 400);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("adaptive SPD+"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_refused_law_exits_non_zero_naming_the_inequality() {
    let out = run(binary("torqueloop")
        .args(["sim", "--config"])
        .arg(config("paper-spsd.toml"))
        .args(["--set", "controller.sat_p.bound=[60, 4]"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("(25) MP1 + MD1 < T1 − BΘa_D1"), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout when refused");
}

#[test]
fn a_bad_config_exits_non_zero_with_the_key() {
    let out = run(binary("torqueloop").args(["sim", "--set", "board.dac_bits=0"]));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`board.dac_bits` = 0 is out of range"),
        "{err}"
    );
}

#[test]
fn check_rt_reports_every_item_and_fails_on_a_missing_core() {
    let out = run(binary("torqueloop").args(["check-rt", "--set", "rt.plant_core=0"]));
    let text = String::from_utf8_lossy(&out.stdout);
    for item in [
        "kernel",
        "cores",
        "isolated cores",
        "nohz_full",
        "SMT",
        "cpu governor",
        "SCHED_FIFO",
        "mlockall",
        "RT throttling",
        "timer slack",
        "cpu_dma_latency",
    ] {
        assert!(
            text.lines().any(|l| l[5..].starts_with(item)),
            "no line for {item}:\n{text}"
        );
    }
    assert!(
        text.lines()
            .all(|l| ["OK  ", "WARN", "FAIL"].contains(&&l[..4])),
        "{text}"
    );
    assert_eq!(
        out.status.success(),
        !text.contains("FAIL"),
        "exit status follows FAIL"
    );

    let out = run(binary("torqueloop").args(["check-rt", "--set", "rt.controller_core=4096"]));
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("FAIL cores") && text.contains("rt.controller_core = 4096 does not exist"),
        "{text}"
    );
}
