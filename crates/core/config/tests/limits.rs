//! The limits no configuration may pass: a hold of more than a second, a run of more than a
//! year (0 runs until stopped), timeouts that are not a finite number of seconds up to an hour,
//! swaps scheduled more than an hour ahead or blended longer than the limit. Each is refused with
//! a message that names the key, where it came from and the limit.

use torqueloop_config::{limits, Config};

fn err(src: &str, overrides: &[&str]) -> String {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    match Config::from_toml_str(src, "test.toml", &overrides) {
        Ok(_) => panic!("accepted: {src:?} {overrides:?}"),
        Err(e) => e.to_string(),
    }
}

fn ok(overrides: &[&str]) -> Config {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Config::builtin(&overrides).unwrap_or_else(|e| panic!("refused {overrides:?}: {e}"))
}

fn assert_contains(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "`{p}` missing from:\n{message}");
    }
}

#[test]
fn hold_periods_is_at_most_one_second_of_cycles() {
    let m = err("", &["board.hold_periods=4294967295"]);
    assert_contains(
        &m,
        &[
            "--set",
            "`board.hold_periods` = 4294967295",
            "at most 400",
            "one second",
        ],
    );
    assert_eq!(ok(&["board.hold_periods=400"]).board.hold_periods, 400);
    let m = err("", &["board.hold_periods=401"]);
    assert_contains(&m, &["at most 400"]);
    // The limit follows the period: 100 Hz allows 100.
    let m = err(
        "[loop]\nperiod_s = 0.01\n[board]\nhold_periods = 101\n",
        &[],
    );
    assert_contains(&m, &["test.toml:4", "at most 100"]);
}

#[test]
fn duration_is_finite_non_negative_and_at_most_a_year() {
    for bad in ["-3", "1e30", "nan", "inf", "31536001"] {
        let m = err("", &[&format!("loop.duration_s={bad}")]);
        assert_contains(
            &m,
            &[
                "--set",
                "`loop.duration_s`",
                "0 (run until stopped)",
                "31536000 s (one year)",
            ],
        );
    }
    // Shorter than one period is not a run either.
    let m = err("", &["loop.duration_s=0.001"]);
    assert_contains(&m, &["`loop.duration_s` = 0.001", "from one period"]);
    assert_eq!(ok(&["loop.duration_s=31536000.0"]).cycles(), 12_614_400_000);
}

#[test]
fn duration_zero_runs_until_stopped() {
    let cfg = ok(&["loop.duration_s=0"]);
    assert!(cfg.runs_until_stopped());
    assert_eq!(cfg.cycles(), u64::MAX);
    assert!(!ok(&[]).runs_until_stopped());
    assert_eq!(ok(&[]).cycles(), 4000);
}

#[test]
fn every_timeout_is_finite_positive_and_at_most_an_hour() {
    for key in [
        "ipc.lockstep_timeout_s",
        "ipc.startup_timeout_s",
        "plant.baseline_s",
    ] {
        for bad in ["nan", "inf", "1e30", "0", "-1", "3600.5"] {
            let m = err("", &[&format!("{key}={bad}")]);
            assert_contains(
                &m,
                &["--set", &format!("`{key}`"), "at most 3600 (one hour)"],
            );
        }
        ok(&[&format!("{key}=3600")]);
    }
}

#[test]
fn a_swap_is_at_most_an_hour_after_the_start_and_blends_within_the_limit() {
    let at = |at_s: &str, extra: &str| {
        format!(
            "[loop]\nduration_s = 7200.0\n[[swap]]\nat_s = {at_s}\nvariant = \"spdhc\"\n{extra}"
        )
    };
    let m = err(&at("3600.5", ""), &[]);
    assert_contains(
        &m,
        &["`swap[0].at_s` = 3600.5", "at most 3600 s (one hour)"],
    );
    assert!(Config::from_toml_str(&at("3600.0", ""), "test.toml", &[]).is_ok());
    // Within the run still holds.
    let m = err("[[swap]]\nat_s = 12.0\nvariant = \"spd\"\n", &[]);
    assert_contains(&m, &["`swap[0].at_s` = 12", "at_s < loop.duration_s"]);
    // A run until stopped takes swaps within the hour.
    let cfg = Config::from_toml_str(
        "[loop]\nduration_s = 0\n[[swap]]\nat_s = 1000.0\nvariant = \"spd\"\n",
        "test.toml",
        &[],
    )
    .unwrap();
    assert_eq!(cfg.swap.len(), 1);
    let m = err(&at("3.0", "blend_cycles = 4294967295\n"), &[]);
    assert_contains(
        &m,
        &[
            "`swap[0].blend_cycles` = 4294967295",
            &format!("≤ {}", limits::MAX_BLEND_CYCLES),
        ],
    );
}

#[test]
fn request_limits_follow_the_period() {
    let cfg = ok(&[]);
    assert_eq!(cfg.max_schedule_ahead_cycles(), 1_440_000);
    assert_eq!(cfg.max_window_cycles(), 24_000);
    let slow = ok(&["loop.period_s=0.01"]);
    assert_eq!(slow.max_schedule_ahead_cycles(), 360_000);
    assert_eq!(slow.max_window_cycles(), 6_000);
}

#[test]
fn prefaulted_stack_is_bounded() {
    let m = err("", &["rt.prefault_stack_kib=9223372036854775807"]);
    assert_contains(&m, &["`rt.prefault_stack_kib`", "at most 65536"]);
    assert_eq!(
        ok(&["rt.prefault_stack_kib=65536"]).rt.prefault_stack_kib,
        65536
    );
}

#[test]
fn the_hard_threads_are_resolved_once_from_rt() {
    let unpinned = ok(&[]);
    let t = unpinned.plant_thread();
    assert_eq!(
        (t.core, t.fifo_priority),
        (None, None),
        "-1 and 0: nothing asked"
    );
    let cfg = ok(&[
        "rt.plant_core=0",
        "rt.controller_core=1",
        "rt.plant_priority=80",
        "rt.controller_priority=70",
        "rt.prefault_stack_kib=256",
        "rt.lock_memory=true",
    ]);
    let plant = cfg.plant_thread();
    assert_eq!((plant.core, plant.fifo_priority), (Some(0), Some(80)));
    assert_eq!(plant.prefault_stack_bytes, 256 * 1024);
    assert!(plant.lock_memory);
    let controller = cfg.controller_thread(cfg.rt.controller_core);
    assert_eq!(
        (controller.core, controller.fifo_priority),
        (Some(1), Some(70))
    );
    assert_eq!(
        cfg.controller_thread(-1).core,
        None,
        "a role may leave it unpinned"
    );
}
