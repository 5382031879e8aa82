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

#[test]
fn completions_and_man_pages_come_from_the_binaries_own_command_lines() {
    let dir = temp_dir("man");
    let out = run(binary("torqueloop").args(["man", "--out"]).arg(&dir));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = |name: &str| {
        std::fs::read_to_string(dir.join(format!("{name}.1")))
            .unwrap_or_else(|e| panic!("{name}.1: {e}"))
    };
    assert!(page("torqueloop").contains("replay"));
    assert!(
        page("torqueloop-run").contains("\\-\\-live"),
        "{}",
        page("torqueloop-run")
    );
    assert!(page("torqueloop-replay").contains("\\-\\-closed\\-loop"));
    assert!(
        page("torqueloop-plant").contains("lockstep"),
        "the modes are listed"
    );
    assert!(page("torqueloop-controller").contains("\\-\\-standby"));
    assert!(page("torqueloop-supervisor").contains("\\-\\-resume"));
    // The shared configuration arguments, in every process binary.
    for name in [
        "torqueloop-plant",
        "torqueloop-controller",
        "torqueloop-supervisor",
    ] {
        assert!(page(name).contains("\\-\\-set"), "{name}");
    }

    let bash = run(binary("torqueloop").args(["completions", "bash"]));
    assert!(bash.status.success());
    let script = String::from_utf8(bash.stdout).unwrap();
    assert!(script.contains("replay") && script.contains("--closed-loop"));
    let path = dir.join("torqueloop.bash");
    std::fs::write(&path, &script).unwrap();
    let syntax = run(std::process::Command::new("bash").arg("-n").arg(&path));
    assert!(
        syntax.status.success(),
        "{}",
        String::from_utf8_lossy(&syntax.stderr)
    );
    let zsh =
        run(binary("torqueloop").args(["completions", "zsh", "--binary", "torqueloop-plant"]));
    let script = String::from_utf8(zsh.stdout).unwrap();
    assert!(script.starts_with("#compdef torqueloop-plant"), "{script}");
    assert!(script.contains("realtime") && script.contains("lockstep"));
    let bad = run(binary("torqueloop").args(["completions", "tcsh"]));
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("possible values"));
    let _ = std::fs::remove_dir_all(&dir);
}
