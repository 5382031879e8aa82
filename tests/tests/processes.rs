//! The three processes over iceoryx2, started as a user starts them. Each test runs on its own
//! instance (its own services and iceoryx2 file prefix), so tests never see each other.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use torqueloop_config::Config;
use torqueloop_system_tests::{
    binary, closed_loop_figures, config, json, lockstep_report, process_args, read_json_file, run,
    run_json, spawn_quiet, temp_dir, wait_for_cycles_on_disk, wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

#[test]
fn lockstep_reproduces_the_offline_simulation_bit_for_bit() {
    for preset in ["spsd", "spd", "spdhc", "de99"] {
        let inst = instance(&format!("ls{preset}"));
        let j = lockstep_report(preset, &inst, &[]);
        let cfg = Config::load(&config(&format!("paper-{preset}.toml")), &[]).unwrap();
        let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
        assert_eq!(
            closed_loop_figures(&j),
            closed_loop_figures(&sim),
            "{preset}"
        );
        assert_eq!(j["mode"], "lockstep");
        assert_eq!(j["deadline_misses"], 0, "{preset}");
        assert_eq!(j["rejected_commands"], 0, "{preset}");
        assert_eq!(j["cycles"], 4000, "{preset}: the cycle count is exact");
        // Neither hard thread asks for memory: over the blackboard (the default) the hops
        // loan nothing, and cycle records and statuses leave from helper threads. (Over pub/sub
        // iceoryx2 0.10 asks for one small block per loan: tests/tests/blackboard.rs and
        // docs/benchmarks.md.)
        let a = &j["loop_allocations"];
        for process in ["plant", "controller"] {
            assert_eq!(a[process]["requests"], 0, "{preset}: {process}: {a}");
        }
        assert_eq!(a["supervisor_record_path"]["requests"], 0, "{preset}: {a}");
        for stage in ["sample_to_controller", "compute", "round_trip"] {
            assert_eq!(j["latency_ns"][stage]["count"], 4000, "{preset}: {stage}");
            for p in ["p50", "p99", "p999", "max"] {
                assert!(j["latency_ns"][stage][p].is_u64(), "{preset}: {stage}.{p}");
            }
        }
    }
}

#[test]
fn lockstep_results_do_not_depend_on_the_supervisor() {
    let with = lockstep_report("spdhc", &instance("sup1"), &[]);
    let without = lockstep_report("spdhc", &instance("sup0"), &["--no-supervisor"]);
    assert_eq!(closed_loop_figures(&with), closed_loop_figures(&without));
    assert_eq!(without["latency_ns"], serde_json::json!({}));
}

fn shm_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix) && !n.ends_with("global_mgmt"))
                .collect()
        })
        .unwrap_or_default()
}

/// Files of this prefix under the iceoryx2 root (default /tmp/iceoryx2), at any depth.
fn root_files(prefix: &str) -> Vec<String> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let path = e.path();
            if path.is_dir() {
                walk(&path, prefix, out);
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                out.push(path.display().to_string());
            }
        }
    }
    let mut out = Vec::new();
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out
}

#[test]
fn sigint_stops_all_three_cleanly_with_zero_torque_and_no_stale_files() {
    let inst = instance("int");
    let dir = temp_dir("sigint");
    let mut launcher = binary("torqueloop")
        .args(["run", "--quiet", "--duration", "30", "--set"])
        .arg(format!("ipc.instance={inst}"))
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    torqueloop_rt::signal_process(launcher.id(), true).unwrap();
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(15));
    assert!(status.success(), "launcher failed after SIGINT");
    let plant: serde_json::Value = read_json_file(&dir.join("plant.json"));
    assert_eq!(plant["interrupted"], true);
    assert_eq!(plant["final_tau"], serde_json::json!([0.0, 0.0]));
    let cycles = plant["cycles"].as_u64().unwrap();
    assert!(
        cycles > 100 && cycles < 12_000,
        "ran {cycles} cycles before SIGINT"
    );
    let prefix = torqueloop_proto::services::prefix(&inst);
    let left = shm_files(&prefix);
    assert!(
        left.is_empty(),
        "stale iceoryx2 files in /dev/shm: {left:?}"
    );
    let left = root_files(&prefix);
    assert!(
        left.is_empty(),
        "stale iceoryx2 files under /tmp/iceoryx2: {left:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_controller_makes_the_plant_hold_then_go_safe_and_a_new_one_is_accepted() {
    let inst = instance("k9");
    let dir = temp_dir("kill9");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=6"]);
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c1.log"));
    let mut plant_args = common.clone();
    plant_args.extend(["--out".into(), dir.display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("plant.log"));
    // Nothing outlives a failed assertion below (the waits panic on a slow machine).
    let mut reaper = KillOnDrop(vec![ctl.id(), plant.id()]);
    // The loop runs (and has put its first rows on disk) before the controller dies.
    wait_for_cycles_on_disk(&dir, 100);
    std::thread::sleep(Duration::from_millis(500));
    ctl.kill().unwrap(); // SIGKILL
    let _ = ctl.wait();
    // Reaped: its pid may now be another process's.
    reaper.0.retain(|&pid| pid != ctl.id());
    std::thread::sleep(Duration::from_millis(500));
    let mut ctl2 = spawn_quiet("torqueloop-controller", &common, &dir.join("c2.log"));
    let _reaper2 = KillOnDrop(vec![ctl2.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(20));
    torqueloop_rt::signal_process(ctl2.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl2, Duration::from_secs(10));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("plant.log")).unwrap()
    );
    let summary: serde_json::Value = read_json_file(&dir.join("plant.json"));
    assert!(summary["held_cycles"].as_u64().unwrap() >= 2, "{summary}");
    assert!(
        summary["safe_torque_cycles"].as_u64().unwrap() > 50,
        "{summary}"
    );
    assert_eq!(summary["final_tau"], serde_json::json!([0.0, 0.0]));
    // The restarted controller closed the loop again: the last second tracks.
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 2400);
    let zero_torque_rows = rows.iter().filter(|r| r[10] == 0.0 && r[11] == 0.0).count();
    assert!(
        zero_torque_rows > 50,
        "safe torque was applied while no controller ran"
    );
    let tail_err = rows[rows.len() - 400..]
        .iter()
        .map(|r| r[6].hypot(r[7]))
        .fold(0.0, f64::max);
    assert!(
        tail_err < 0.05,
        "the restarted controller should track again: max ‖q̄‖ {tail_err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn foreign_and_non_finite_commands_are_never_applied() {
    use torqueloop_proto::{ipc, TorqueCommand, LAYOUT_VERSION};
    use torqueloop_transport::{CommandTx as _, CommandWriter, SensorReader, SensorRx as _};
    let inst = instance("frn");
    // A rogue process holding the boards of two watched sources: for every sample it answers
    // on board 2 as the active source 1 with NaN (an impostor), and on board 3 as itself with a
    // plausible torque (a foreign source).
    let rogue_inst = inst.clone();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let rogue = std::thread::spawn(move || {
        let node = ipc::node(&rogue_inst, "rogue").unwrap();
        let mut samples = SensorReader::open(&node, &rogue_inst, Default::default()).unwrap();
        let mut boards = [
            (
                CommandWriter::open(&node, &rogue_inst, 2).unwrap(),
                1,
                [f64::NAN, 0.0],
            ),
            (
                CommandWriter::open(&node, &rogue_inst, 3).unwrap(),
                3,
                [100.0, 10.0],
            ),
        ];
        let mut sent = 0u64;
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            if let Some(s) = samples.receive() {
                for (board, source, u) in &mut boards {
                    let cmd = TorqueCommand {
                        layout_version: LAYOUT_VERSION,
                        source_id: *source,
                        seq: s.seq,
                        dof: s.dof,
                        u: torqueloop_proto::padded(u),
                        send_ns: torqueloop_rt::monotonic_ns(),
                        ..Default::default()
                    };
                    board.publish(&cmd);
                    sent += 1;
                }
            }
            std::thread::yield_now();
        }
        sent
    });
    std::thread::sleep(Duration::from_millis(200));
    // The plant starts with only the rogue's boards written (which satisfies its start-up
    // check), so sample 0 goes out before the real controller listens: the plant must send it
    // again rather than wait for an answer that cannot come.
    let dir = temp_dir("foreign");
    let args = vec![
        "--config".to_string(),
        config("paper-spd.toml").display().to_string(),
        "--set".into(),
        format!("ipc.instance={inst}"),
        "--set".into(),
        "loop.duration_s=2".into(),
        "--set".into(),
        "plant.mode=lockstep".into(),
    ];
    let mut plant_args = args.clone();
    plant_args.extend(["--out".into(), dir.display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    std::thread::sleep(Duration::from_millis(500));
    let mut ctl = spawn_quiet("torqueloop-controller", &args, &dir.join("c.log"));
    let status = wait_with_timeout(&mut plant, Duration::from_secs(30));
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("p.log")).unwrap()
    );
    let j: serde_json::Value = read_json_file(&dir.join("plant.json"));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = rogue.join().unwrap();
    assert!(sent > 0, "the rogue saw no samples");
    assert!(j["rejected_commands"].as_u64().unwrap() > 0, "{j}");
    assert!(
        j["impostor_commands"].as_u64().unwrap() > 0,
        "board 2 spoke for source 1: {j}"
    );
    let cfg =
        torqueloop_config::Config::load(&config("paper-spd.toml"), &["loop.duration_s=2".into()])
            .unwrap();
    let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
    assert_eq!(
        closed_loop_figures(&j),
        closed_loop_figures(&sim),
        "no rogue command may reach the drives"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_plant_on_the_same_instance_refuses_to_start() {
    let inst = instance("two");
    let dir = temp_dir("twoplants");
    let args = vec![
        "--set".to_string(),
        format!("ipc.instance={inst}"),
        "--set".into(),
        "ipc.startup_timeout_s=5".into(),
    ];
    let mut first = spawn_quiet("torqueloop-plant", &args, &dir.join("p1.log"));
    std::thread::sleep(Duration::from_millis(500));
    let out = Command::new(torqueloop_system_tests::bin_dir().join("torqueloop-plant"))
        .args(&args)
        .output()
        .unwrap();
    torqueloop_rt::signal_process(first.id(), true).unwrap();
    let _ = wait_with_timeout(&mut first, Duration::from_secs(10));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("another torqueloop-plant is already running"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lockstep_results_survive_the_supervisor_being_killed_mid_run() {
    let inst = instance("ksup");
    let dir = temp_dir("killsup");
    let common = process_args(
        "paper-spsd.toml",
        &inst,
        &["loop.duration_s=200", "plant.mode=lockstep"],
    );
    let mut sup_args = common.clone();
    sup_args.push("--quiet".into());
    let mut sup = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut plant_args = common.clone();
    plant_args.extend([
        "--wait-supervisor".into(),
        "--out".into(),
        dir.display().to_string(),
    ]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    std::thread::sleep(Duration::from_millis(300));
    let killed_mid_run = sup.try_wait().unwrap().is_none() && plant.try_wait().unwrap().is_none();
    let _ = sup.kill();
    let _ = sup.wait();
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("p.log")).unwrap()
    );
    assert!(
        killed_mid_run,
        "the supervisor was not killed while the loop ran"
    );
    let j: serde_json::Value = read_json_file(&dir.join("plant.json"));
    let cfg = Config::load(
        &config("paper-spsd.toml"),
        &["loop.duration_s=200".into(), "plant.mode=lockstep".into()],
    )
    .unwrap();
    let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
    assert_eq!(closed_loop_figures(&j), closed_loop_figures(&sim));
    assert_eq!(j["deadline_misses"], 0);
    // The killed supervisor's files go when a node of the instance cleans up (the others do on
    // exit); nothing of the instance is left.
    torqueloop_proto::ipc::remove_dead_nodes(&inst);
    assert!(root_files(&torqueloop_proto::services::prefix(&inst)).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_at_400_hz_closes_the_loop_and_writes_readable_histograms() {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::Histogram;

    let inst = instance("rt");
    let dir = temp_dir("realtime");
    let j = run_json(
        binary("torqueloop")
            .args(["run", "--json", "--duration", "3", "--set"])
            .arg(format!("ipc.instance={inst}"))
            .arg("--out")
            .arg(&dir),
    );
    assert_eq!(j["mode"], "realtime");
    assert_eq!(j["cycles"], 1200, "3 s at 400 Hz");
    assert_eq!(j["saturated_cycles"], 0);
    // Deadline misses are counted, not required to be zero on a shared VM.
    let misses = j["deadline_misses"].as_u64().expect("misses are reported");
    assert!(
        misses < 600,
        "the loop must close most cycles: {misses} misses"
    );
    let settle = j["settle_time_s"].as_f64().expect("the arm settles");
    assert!(settle < 2.5, "tracks: settled at {settle} s");

    // The interval logs parse with the hdrhistogram crate's reader, and the counts they hold
    // are the cycle records'.
    let csv = std::fs::read_to_string(dir.join("cycles.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let flags_col = header.iter().position(|&h| h == "flags").unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let applied = rows
        .iter()
        .filter(|r| {
            r[flags_col].parse::<u32>().unwrap() & torqueloop_proto::cycle_flags::APPLIED != 0
        })
        .count() as u64;
    for (stage, expected) in [
        ("tick_lateness", rows.len() as u64),
        ("round_trip", applied),
        ("compute", applied),
    ] {
        let bytes = std::fs::read(dir.join("latency").join(format!("{stage}.hlog"))).unwrap();
        let mut total = 0u64;
        let mut intervals = 0;
        for entry in IntervalLogIterator::new(&bytes) {
            if let LogEntry::Interval(h) = entry.unwrap_or_else(|e| panic!("{stage}.hlog: {e:?}")) {
                use base64::Engine as _;
                let decoded = base64::engine::general_purpose::STANDARD
                    .decode(h.encoded_histogram())
                    .unwrap_or_else(|e| panic!("{stage}: {e}"));
                let hist: Histogram<u64> = Deserializer::new()
                    .deserialize(&mut decoded.as_slice())
                    .unwrap_or_else(|e| panic!("{stage}: {e:?}"));
                total += hist.len();
                intervals += 1;
            }
        }
        assert!(
            intervals >= 3,
            "{stage}: one interval per second, got {intervals}"
        );
        assert_eq!(total, expected, "{stage}: interval counts vs cycle records");
        assert_eq!(
            j["latency_ns"][stage]["count"], expected,
            "{stage}: report vs records"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_supervisor_can_be_started_stopped_and_restarted_while_the_loop_runs() {
    let inst = instance("rs");
    let dir = temp_dir("supervisor-restart");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=6"]);
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut plant_args = common.clone();
    plant_args.extend(["--out".into(), dir.join("plant").display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let supervise = |n: u32| {
        let mut a = common.clone();
        a.extend([
            "--quiet".into(),
            "--out".into(),
            dir.join(format!("sup{n}")).display().to_string(),
        ]);
        spawn_quiet("torqueloop-supervisor", &a, &dir.join(format!("s{n}.log")))
    };
    std::thread::sleep(Duration::from_millis(1000));
    let mut first = supervise(1);
    std::thread::sleep(Duration::from_millis(1500));
    torqueloop_rt::signal_process(first.id(), false).unwrap();
    assert!(wait_with_timeout(&mut first, Duration::from_secs(10)).success());
    std::thread::sleep(Duration::from_millis(500));
    let mut second = supervise(2);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(200));
    for p in [&mut second, &mut ctl] {
        torqueloop_rt::signal_process(p.id(), false).unwrap();
        assert!(wait_with_timeout(p, Duration::from_secs(10)).success());
    }
    assert!(status.success());
    let read = |p: &str| -> serde_json::Value { read_json_file(&dir.join(p)) };
    let plant = read("plant/plant.json");
    let (s1, s2) = (read("sup1/supervisor.json"), read("sup2/supervisor.json"));
    let seen1 = s1["cycles_seen"].as_u64().unwrap();
    let seen2 = s2["cycles_seen"].as_u64().unwrap();
    assert!(
        seen1 > 200 && seen2 > 200,
        "both supervisors saw the loop: {seen1}, {seen2}"
    );
    assert!(
        seen1 + seen2 < 2400,
        "neither saw the whole run: {seen1} + {seen2}"
    );
    assert_eq!(plant["cycles"], 2400, "the loop ran every cycle regardless");
    assert!(plant["settle_time_s"].as_f64().unwrap() < 2.5);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_controller_waits_for_a_plant_that_went_away_and_the_supervisor_notices() {
    let inst = instance("pb");
    let dir = temp_dir("plant-back");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=2"]);
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut sup_args = common.clone();
    sup_args.extend([
        "--quiet".into(),
        "--out".into(),
        dir.join("sup").display().to_string(),
    ]);
    let mut sup = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    for run in ["first", "second"] {
        let mut a = common.clone();
        a.extend(["--out".into(), dir.join(run).display().to_string()]);
        let mut plant = spawn_quiet("torqueloop-plant", &a, &dir.join(format!("{run}.log")));
        assert!(
            wait_with_timeout(&mut plant, Duration::from_secs(20)).success(),
            "{run} plant"
        );
        std::thread::sleep(Duration::from_millis(2500));
    }
    for p in [&mut sup, &mut ctl] {
        torqueloop_rt::signal_process(p.id(), false).unwrap();
        assert!(wait_with_timeout(p, Duration::from_secs(10)).success());
    }
    let log = std::fs::read_to_string(dir.join("c.log")).unwrap();
    assert_eq!(
        log.matches("the plant went away").count(),
        2,
        "said once per absence:\n{log}"
    );
    assert_eq!(log.matches("a plant is back").count(), 1, "{log}");
    let second: serde_json::Value = read_json_file(&dir.join("second/plant.json"));
    // Realtime on a shared 2-core VM (and beside the rest of the suite): misses are counted,
    // not required to be zero; the controller must serve most of the second plant's cycles.
    let misses = second["deadline_misses"].as_u64().unwrap();
    assert!(
        misses < 400,
        "the controller served the second plant: {misses} of 800 missed"
    );
    assert!(second["settle_time_s"].as_f64().unwrap() < 2.0, "{second}");
    let report: serde_json::Value = read_json_file(&dir.join("sup/supervisor.json"));
    assert!(
        report["dead_peers"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p == "torqueloop-plant"),
        "the supervisor noticed the plant leaving: {report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_child_that_dies_stops_the_run_and_is_named() {
    let inst = instance("die");
    let dir = temp_dir("child-dies");
    let mut launcher = binary("torqueloop")
        .args([
            "run",
            "--quiet",
            "--mode",
            "lockstep",
            "--duration",
            "100000",
            "--restart",
            "never",
        ])
        .args([
            "--set",
            &format!("ipc.instance={inst}"),
            "--set",
            "ipc.lockstep_timeout_s=2",
        ])
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Killed once the loop runs — the plant's first plant.json, a second into the loop — not
    // after a fixed sleep (which raced a slow start on a loaded machine).
    let controller = torqueloop_system_tests::wait_for_child(
        launcher.id(),
        "torqueloop-controller",
        Duration::from_secs(20),
    );
    let until = std::time::Instant::now() + Duration::from_secs(30);
    while !dir.join("plant.json").exists() {
        assert!(std::time::Instant::now() < until, "the loop never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = Command::new("kill")
        .args(["-9", &controller.to_string()])
        .status()
        .unwrap();
    assert!(killed.success(), "the controller was running");
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(20));
    assert!(!status.success());
    let mut err = String::new();
    std::io::Read::read_to_string(launcher.stderr.as_mut().unwrap(), &mut err).unwrap();
    // Without a restart the lockstep plant gets no command for its seq: it fails, and with it
    // the run; the launcher names both, and still rebuilds the report from the files.
    assert!(
        err.contains("torqueloop-controller stopped at")
            && err.contains("(killed by signal 9); not restarted (--restart never)"),
        "{err}"
    );
    assert!(
        err.contains("torqueloop-plant failed (exit status 2)")
            && err.contains("ipc.lockstep_timeout_s"),
        "{err}"
    );
    let report = read_json_file(&dir.join("report.json"));
    assert_eq!(report["restarts"][0]["process"], "torqueloop-controller");
    assert_eq!(report["restarts"][0]["restarted"], false);
    assert!(report["plant_failure"]
        .as_str()
        .is_some_and(|f| f.contains("torqueloop-plant failed")));
    torqueloop_proto::ipc::remove_dead_nodes(&inst);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn report_rebuilds_the_runs_report_from_its_files_and_refuses_bad_directories() {
    let inst = instance("rep");
    let dir = temp_dir("report");
    let ran = run_json(
        binary("torqueloop")
            .args([
                "run",
                "--mode",
                "lockstep",
                "--json",
                "--quiet",
                "--duration",
                "3",
            ])
            .args(["--set", &format!("ipc.instance={inst}"), "--out"])
            .arg(&dir),
    );
    let rebuilt = json(&run(binary("torqueloop")
        .args(["report", "--json"])
        .arg(&dir)));
    for (key, value) in rebuilt.as_object().unwrap() {
        assert_eq!(&ran[key], value, "report key {key}");
    }
    for key in [
        "rms_error",
        "settle_time_s",
        "deadline_misses",
        "latency_ns",
        "theta_hat_final",
    ] {
        assert!(rebuilt.get(key).is_some(), "{key} missing");
    }
    let text = run(binary("torqueloop").arg("report").arg(&dir));
    assert!(text.status.success());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("round_trip") && text.contains("p99.99"),
        "{text}"
    );

    // A directory without a run.
    let empty = temp_dir("report-empty");
    let out = run(binary("torqueloop").arg("report").arg(&empty));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("holds no torqueloop run (no config.toml)"),
        "{err}"
    );

    // A row cut in half (a killed writer) is skipped and counted; a malformed row inside the
    // file is refused with file and line; nothing in the directory changes.
    let cycles = dir.join("cycles.csv");
    let text = std::fs::read_to_string(&cycles).unwrap();
    let rows = text.lines().count() - 1;
    let cut = text.len() - 1 - text.lines().last().unwrap().len() / 2;
    std::fs::write(&cycles, &text[..cut]).unwrap();
    let torn = run_json(binary("torqueloop").args(["report", "--json"]).arg(&dir));
    assert_eq!(torn["torn_rows"], 1, "{torn}");
    assert_eq!(torn["latency_ns"]["round_trip"]["count"], (rows - 1) as u64);
    let mut lines: Vec<&str> = text.lines().collect();
    let bad = lines[3].replacen(',', ",x", 1);
    lines[3] = &bad;
    std::fs::write(&cycles, lines.join("\n") + "\n").unwrap();
    let before: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name(), e.metadata().unwrap().modified().unwrap())
        })
        .collect();
    let out = run(binary("torqueloop").arg("report").arg(&dir));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cycles.csv:4:"), "{err}");
    assert!(
        err.contains("truncated or not written by torqueloop"),
        "{err}"
    );
    let after: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name(), e.metadata().unwrap().modified().unwrap())
        })
        .collect();
    assert_eq!(
        before, after,
        "report must not write into the run directory"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn baseline_then_loop_reports_the_overhead_per_percentile() {
    let inst = instance("base");
    let dir = temp_dir("baseline");
    let j = run_json(
        binary("torqueloop")
            .args([
                "run",
                "--baseline",
                "--json",
                "--duration",
                "1",
                "--set",
                "plant.baseline_s=1",
            ])
            .args(["--set", &format!("ipc.instance={inst}"), "--out"])
            .arg(&dir),
    );
    let (base, run_, over) = (&j["baseline"], &j["loop_timing"], &j["overhead_ns"]);
    assert_eq!(base["ticks"], 400, "{j}");
    assert_eq!(run_["ticks"], 400);
    for stage in ["tick_lateness", "period_jitter"] {
        for p in ["p50", "p90", "p99", "p999", "p9999", "max"] {
            let (l, b) = (
                run_[stage][p].as_i64().unwrap(),
                base[stage][p].as_i64().unwrap(),
            );
            assert_eq!(over[stage][p].as_i64().unwrap(), l - b, "{stage}.{p}");
        }
    }
    assert!(base["deadline_miss_rate"].as_f64().is_some());
    let csv = std::fs::read_to_string(dir.join("baseline.csv")).unwrap();
    assert_eq!(csv.lines().count(), 401);
    let share = j["supervisor_cpu_share"]
        .as_f64()
        .expect("the supervisor's CPU share is reported");
    assert!(share > 0.0 && share < 1.0, "{share}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plot_draws_every_figure_and_refuses_unknown_stages() {
    let inst = instance("plt");
    let dir = temp_dir("plot");
    let out = run(binary("torqueloop")
        .args(["run", "--json", "--quiet", "--duration", "1"])
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let figures = [
        "position_errors.png",
        "control_signals.png",
        "percentiles.png",
        "latency_over_time.png",
    ];
    for f in figures {
        std::fs::remove_file(dir.join(f)).expect("run --out draws the figures");
    }
    let out = run(binary("torqueloop").arg("plot").arg(&dir));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in figures {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        assert!(bytes.len() > 20_000, "{f} has content");
    }
    let out = run(binary("torqueloop")
        .args(["plot", "--stage", "jitter"])
        .arg(&dir));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("invalid value 'jitter' for '--stage <STAGE>'")
            && stderr.contains("round_trip"),
        "names the stages there are: {stderr}"
    );
    let empty = temp_dir("plot-empty");
    let out = run(binary("torqueloop").arg("plot").arg(&empty));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds no torqueloop run"));
    assert_eq!(
        std::fs::read_dir(&empty).unwrap().count(),
        0,
        "nothing written"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn the_live_line_shows_the_last_second_and_the_run_and_the_supervisor_keeps_off_loop_cores() {
    let inst = instance("live");
    let dir = temp_dir("live");
    let mut launcher = binary("torqueloop")
        .args(["run", "--duration", "2.5", "--set", "rt.plant_core=0"])
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1200));
    let config = dir.join("config.toml").display().to_string();
    let pgrep = Command::new("pgrep")
        .args(["-f", &format!("torqueloop-supervisor --config {config}")])
        .output()
        .unwrap();
    let pid = String::from_utf8_lossy(&pgrep.stdout).trim().to_owned();
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let allowed = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(str::trim)
        .unwrap_or_default()
        .to_owned();
    assert!(wait_with_timeout(&mut launcher, Duration::from_secs(20)).success());
    let mut out = String::new();
    std::io::Read::read_to_string(launcher.stdout.as_mut().unwrap(), &mut out).unwrap();
    let live: Vec<&str> = out.lines().filter(|l| l.starts_with("T+")).collect();
    assert!(live.len() >= 2, "one line per second:\n{out}");
    for l in &live {
        for part in [
            "spd",
            "late p99/max",
            "(run ",
            "rtt p99/max",
            "misses",
            "rejected",
            "‖q̄‖",
        ] {
            assert!(l.contains(part), "`{part}` missing in: {l}");
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    if cores > 1 {
        let cpus = torqueloop_rt::host::parse_cpu_list(&allowed)
            .unwrap_or_else(|| panic!("supervisor pid {pid:?}: Cpus_allowed_list {allowed:?}"));
        assert!(
            !cpus.is_empty() && !cpus.contains(&0),
            "the supervisor runs on {cpus:?}, the plant's core is 0"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_swap_schedule_in_lockstep_is_deterministic_bumpless_and_matches_sim() {
    let dir = temp_dir("swaps");
    let schedule = "\n[[swap]]\nat_s = 3.0\nvariant = \"spdhc\"\n[[swap]]\nat_s = 5.0\nvariant = \"spsd\"\nblend_cycles = 40\n[[swap]]\nat_s = 7.0\nvariant = \"de99\"\n[[swap]]\nat_s = 8.5\nvariant = \"spd\"\n";
    let path = dir.join("swaps.toml");
    std::fs::write(
        &path,
        std::fs::read_to_string(config("paper-spd.toml")).unwrap() + schedule,
    )
    .unwrap();
    let go = |tag: &str| {
        let out = run(binary("torqueloop")
            .args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
            .arg(&path)
            .args(["--set", &format!("ipc.instance={}", instance(tag))]));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        json(&out)
    };
    let (a, b) = (go("sw1"), go("sw2"));
    assert_eq!(
        closed_loop_figures(&a),
        closed_loop_figures(&b),
        "deterministic"
    );
    assert_eq!(a["swaps"], b["swaps"], "deterministic");
    let swaps = a["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 4);
    for (s, (seq, variant)) in swaps.iter().zip([
        (1200, "spdhc"),
        (2000, "spsd"),
        (2800, "de99"),
        (3400, "spd"),
    ]) {
        assert_eq!(s["requested_seq"], seq);
        assert_eq!(s["effective_seq"], seq, "effective at the requested seq");
        assert_eq!(s["latency_cycles"], 0);
        assert_eq!(s["variant"], variant);
        assert!(s["refused"].is_null());
        assert_eq!(s["bump"].as_array().unwrap().len(), 2);
    }
    assert_eq!(a["deadline_misses"], 0);
    assert_eq!(a["swap_stats"]["carried_out"], 4);
    assert_eq!(a["swap_stats"]["latency_cycles"]["max"], 0);
    assert_eq!(a["swap_stats"]["bump_nm"][0]["count"], 4);
    assert_eq!(
        a["saturated_cycles"], 0,
        "the torque bound holds on every cycle"
    );
    assert!(a["rms_error"].as_f64().unwrap() < 0.01, "keeps tracking");
    let cfg = torqueloop_config::Config::load(&path, &[]).unwrap();
    let sim = torqueloop_cycle::simulate(&cfg).unwrap();
    let sim_json = serde_json::to_value(&sim.metrics).unwrap();
    assert_eq!(
        closed_loop_figures(&a),
        closed_loop_figures(&sim_json),
        "lockstep == sim across swaps"
    );
    assert_eq!(a["swaps"], serde_json::to_value(&sim.swaps).unwrap());
    // No allocation on the controller's hard path across swaps.
    assert_eq!(
        a["loop_allocations"]["controller"]["requests"], 0,
        "{}",
        a["loop_allocations"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn switch_requests_are_checked_carried_out_at_their_seq_and_reported() {
    let inst = instance("swr");
    let dir = temp_dir("switch");
    let mut launcher = binary("torqueloop")
        .args([
            "run",
            "--mode",
            "lockstep",
            "--json",
            "--quiet",
            "--duration",
            "200",
        ])
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let switch = |args: &[&str]| {
        run(binary("torqueloop")
            .args(["switch", "--json", "--instance", &inst])
            .args(args))
    };
    // Refused by the paper's conditions, by name; then malformed parameters; then accepted.
    let refused = switch(&[
        "--variant",
        "spsd",
        "--set",
        "controller.sat_p.bound=[60, 4]",
    ]);
    assert_eq!(refused.status.code(), Some(3));
    let r = json(&refused);
    assert_eq!(r["accepted"], false);
    assert!(
        r["refused"]
            .as_str()
            .unwrap()
            .contains("(25) MP1 + MD1 < T1 − BΘa_D1"),
        "{r}"
    );
    let malformed = switch(&["--variant", "spd", "--set", "controller.kp=fast"]);
    assert_eq!(malformed.status.code(), Some(3));
    assert!(json(&malformed)["refused"]
        .as_str()
        .unwrap()
        .contains("controller.kp"));
    let unknown =
        run(binary("torqueloop").args(["switch", "--instance", &inst, "--variant", "pid"]));
    let stderr = String::from_utf8_lossy(&unknown.stderr);
    assert!(
        stderr.contains("invalid value 'pid' for '--variant <VARIANT>'") && stderr.contains("de99"),
        "{stderr}"
    );
    let accepted = switch(&[
        "--variant",
        "spdhc",
        "--at-seq",
        "70000",
        "--blend-cycles",
        "10",
    ]);
    assert!(
        accepted.status.success(),
        "{}",
        String::from_utf8_lossy(&accepted.stderr)
    );
    let a = json(&accepted);
    assert_eq!(a["effective_seq"], 70000, "{a}");
    assert_eq!(a["requested_seq"], 70000);

    assert!(wait_with_timeout(&mut launcher, Duration::from_secs(60)).success());
    let mut out = String::new();
    std::io::Read::read_to_string(launcher.stdout.as_mut().unwrap(), &mut out).unwrap();
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let swaps = j["swaps"].as_array().unwrap();
    let done: Vec<_> = swaps.iter().filter(|s| s["refused"].is_null()).collect();
    assert_eq!(done.len(), 1, "{swaps:?}");
    assert_eq!(done[0]["variant"], "spdhc");
    assert_eq!(done[0]["effective_seq"], 70000);
    assert_eq!(done[0]["latency_cycles"], 0);
    let refusals: Vec<_> = swaps.iter().filter(|s| !s["refused"].is_null()).collect();
    assert_eq!(refusals.len(), 2, "both refusals are reported: {swaps:?}");
    assert_eq!(j["deadline_misses"], 0);
    assert_eq!(j["saturated_cycles"], 0);
    // The refused requests left the active law alone: the cycles before the swap are SPD+'s.
    let cycles = std::fs::read_to_string(dir.join("cycles.csv")).unwrap();
    let variant_col = cycles
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "variant")
        .unwrap();
    let variant_at = |seq: usize| -> u32 {
        cycles
            .lines()
            .nth(seq + 1)
            .unwrap()
            .split(',')
            .nth(variant_col)
            .unwrap()
            .parse()
            .unwrap()
    };
    let spd = u32::from(torqueloop_control::Variant::Spd.wire_id());
    let spdhc = u32::from(torqueloop_control::Variant::Spdhc.wire_id());
    assert_eq!(variant_at(69_999), spd);
    assert_eq!(variant_at(70_000), spdhc);
    assert_eq!(
        j["loop_allocations"]["controller"]["requests"], 0,
        "{}",
        j["loop_allocations"]
    );
    // The supervisor's live view showed the swap and both refusals as they happened.
    let notices = read_json_file(&dir.join("supervisor.json"))["swap_notices"].clone();
    let notices: Vec<&str> = notices
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(notices.len(), 3, "{notices:?}");
    assert!(notices[0].contains("to spsd refused") && notices[0].contains("(25)"));
    assert!(notices[1].contains("to spd refused") && notices[1].contains("controller.kp"));
    assert!(
        notices[2].starts_with("swap: source 1 spd → spdhc, requested at seq 70000, effective at seq 70000, latency 0 cycles"),
        "{notices:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A command computed for an arm of another shape (here six joints, on the paper's two-joint
/// plant) is refused as `SHAPE` on every cycle even from the active source's own board, and
/// never reaches the drives: the plant holds zero torque, says it lost control and fails.
#[test]
fn a_command_for_an_arm_of_another_shape_is_refused_and_the_plant_fails_closed() {
    use torqueloop_proto::{ipc, reject_reason, TorqueCommand, LAYOUT_VERSION};
    use torqueloop_transport::{CommandTx as _, CommandWriter, SensorReader, SensorRx as _};
    let inst = instance("shape");
    let dir = temp_dir("shape");
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (rogue_inst, stop2) = (inst.clone(), stop.clone());
    let rogue = std::thread::spawn(move || {
        let node = ipc::node(&rogue_inst, "six-joints").unwrap();
        let mut samples = SensorReader::open(&node, &rogue_inst, Default::default()).unwrap();
        let mut board = CommandWriter::open(&node, &rogue_inst, 1).unwrap();
        let mut sent = 0u64;
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            if let Some(s) = samples.receive() {
                board.publish(&TorqueCommand {
                    layout_version: LAYOUT_VERSION,
                    source_id: 1,
                    seq: s.seq,
                    dof: 6,
                    u: torqueloop_proto::padded(&[5.0; 6]),
                    send_ns: torqueloop_rt::monotonic_ns(),
                    ..Default::default()
                });
                sent += 1;
            }
            std::thread::yield_now();
        }
        sent
    });
    let args = vec![
        "--set".to_string(),
        format!("ipc.instance={inst}"),
        "--set".into(),
        "plant.mode=realtime".into(),
        "--set".into(),
        "loop.duration_s=1".into(),
        "--out".into(),
        dir.display().to_string(),
    ];
    let mut plant = spawn_quiet("torqueloop-plant", &args, &dir.join("p.log"));
    let status = wait_with_timeout(&mut plant, Duration::from_secs(30));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = rogue.join().unwrap();
    let log = std::fs::read_to_string(dir.join("p.log")).unwrap();
    assert!(sent > 0, "the rogue saw no sample: {log}");
    assert_eq!(
        status.code(),
        Some(3), // torqueloop-plant: the run lost control of the arm (docs/reliability.md)
        "a plant that applied nothing fails closed: {log}"
    );
    assert!(
        log.contains("the run lost control of the arm") && log.contains("shape"),
        "{log}"
    );
    let j: serde_json::Value = read_json_file(&dir.join("plant.json"));
    assert!(j["rejected_commands"].as_u64().unwrap() > 0, "{j}");
    let tau = j["final_tau"].as_array().unwrap();
    assert!(tau.iter().all(|t| t.as_f64() == Some(0.0)), "{j}");
    // Every cycle recorded refused the command for its shape, and applied none.
    let cycles: Vec<torqueloop_record::CycleMsg> =
        torqueloop_record::RecordingReader::open(dir.join("run.mcap"))
            .unwrap()
            .filter(|m| m.topic() == torqueloop_record::CYCLE_TOPIC)
            .map(|m| m.decode().unwrap())
            .collect();
    assert!(!cycles.is_empty(), "{log}");
    // A cycle the rogue missed (a yielding thread on a shared VM) refused nothing; every other
    // one refused its command for its shape (and, for an answer that came a cycle late, for
    // that too), for nothing else.
    let refused = cycles.iter().filter(|c| c.rejected != 0).count();
    assert!(refused > cycles.len() / 2, "{refused} of {}", cycles.len());
    let shape_or_late = reject_reason::SHAPE | reject_reason::LATE;
    for c in &cycles {
        assert!(
            c.rejected == 0
                || (c.rejected & reject_reason::SHAPE != 0 && c.rejected & !shape_or_late == 0),
            "seq {}: {c:?}",
            c.seq
        );
        assert_eq!(c.flags & torqueloop_proto::cycle_flags::APPLIED, 0);
        assert!(
            c.tau.iter().all(|t| *t == 0.0),
            "seq {}: τ {:?}",
            c.seq,
            c.tau
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
