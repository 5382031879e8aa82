//! Handing the loop from one controller process to another while it runs: a standby computes
//! on the same samples, `torqueloop handover` makes the plant switch at a named seq, and the
//! plant falls back to the old controller (or to safe torque) when the new one dies. Also swap
//! requests typed into the supervisor, the other way to change a running loop.

use std::path::Path;
use std::process::Child;
use std::time::Duration;
use torqueloop_proto::cycle_flags;
use torqueloop_system_tests::{
    binary, json, process_args, read_json_file, run, spawn_quiet, temp_dir, wait_with_timeout, Csv,
    KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// The incumbent (source 1), a standby (source 2) and a supervisor writing into `dir`.
fn start_controllers(common: &[String], dir: &Path) -> (Child, Child, Child) {
    let incumbent = spawn_quiet("torqueloop-controller", common, &dir.join("a.log"));
    let mut standby_args = common.to_vec();
    standby_args.extend(["--standby", "--source-id", "2"].map(String::from));
    let standby = spawn_quiet("torqueloop-controller", &standby_args, &dir.join("b.log"));
    let mut sup_args = common.to_vec();
    sup_args.extend(["--quiet".into(), "--out".into(), dir.display().to_string()]);
    let supervisor = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    (incumbent, standby, supervisor)
}

fn handover(inst: &str, args: &[&str]) -> std::process::Output {
    run(binary("torqueloop")
        .args(["handover", "--json", "--instance", inst])
        .args(args))
}

fn stop(child: &mut Child) {
    torqueloop_rt::signal_process(child.id(), false).unwrap();
    let _ = wait_with_timeout(child, Duration::from_secs(10));
}

fn log(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

#[test]
fn lockstep_handover_takes_effect_at_its_seq_bumplessly_and_a_killed_new_controller_falls_back() {
    let inst = instance("hol");
    let dir = temp_dir("handover-lockstep");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=200"]);
    let (mut a, mut b, mut sup) = start_controllers(&common, &dir);
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--wait-supervisor", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![a.id(), b.id(), sup.id(), plant.id()]);

    // Refused: the active source itself, and a source nobody runs (after its window).
    let same = handover(&inst, &["--to-source", "1"]);
    assert_eq!(same.status.code(), Some(3));
    assert!(json(&same)["refused"]
        .as_str()
        .unwrap()
        .contains("already the active one"));
    let nobody = handover(&inst, &["--to-source", "9", "--window-cycles", "50"]);
    assert_eq!(nobody.status.code(), Some(3));
    assert!(
        json(&nobody)["refused"]
            .as_str()
            .unwrap()
            .contains("sent valid commands for 0 of the 200 cycles"),
        "{}",
        String::from_utf8_lossy(&nobody.stdout)
    );

    let accepted = handover(&inst, &["--to-source", "2", "--at-seq", "40000"]);
    assert!(
        accepted.status.success(),
        "{}\nplant: {}",
        String::from_utf8_lossy(&accepted.stderr),
        log(&dir, "p.log")
    );
    let h = json(&accepted);
    assert_eq!(h["effective_seq"], 40000, "{h}");
    assert_eq!(h["from_source"], 1);
    // The standby took the incumbent's estimate and computed on the same samples.
    for bump in h["bump"].as_array().unwrap() {
        assert!(bump.as_f64().unwrap() < 1e-6, "bumpless: {h}");
    }
    // The new controller dies right after: the plant falls back to the old one.
    b.kill().unwrap();
    let _ = b.wait();

    let status = wait_with_timeout(&mut plant, Duration::from_secs(120));
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    stop(&mut sup);
    stop(&mut a);
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["deadline_misses"], 0, "{p}");
    assert_eq!(
        p["rejected_commands"], 0,
        "standby commands are not refusals: {p}"
    );
    assert!(p["standby_commands"].as_u64().unwrap() > 0, "{p}");
    let events = p["handovers"].as_array().unwrap();
    let kinds: Vec<(&str, bool)> = events
        .iter()
        .map(|e| (e["kind"].as_str().unwrap(), e["refused"].is_null()))
        .collect();
    assert_eq!(
        kinds,
        [
            ("handover", false),
            ("handover", false),
            ("handover", true),
            ("fallback", true)
        ],
        "{events:?}"
    );
    let fallback_seq = events[3]["effective_seq"].as_u64().unwrap() as usize;
    assert!(fallback_seq > 40000, "{events:?}");
    assert_eq!(p["final_source"], 1);

    let cycles = Csv::read(&dir.join("cycles.csv"));
    assert_eq!(cycles.rows.len(), 80_000);
    for i in 0..cycles.rows.len() {
        let flags: u32 = cycles.get(i, "flags");
        let source: u32 = cycles.get(i, "active_source");
        assert!(
            flags & cycle_flags::APPLIED != 0,
            "seq {i}: no valid command applied"
        );
        let expected = if (40000..fallback_seq).contains(&i) {
            2
        } else {
            1
        };
        assert_eq!(source, expected, "seq {i}: applied source");
        assert_eq!(flags & cycle_flags::HANDOVER != 0, i == 40000, "seq {i}");
        assert_eq!(
            flags & cycle_flags::FALLBACK != 0,
            i == fallback_seq,
            "seq {i}"
        );
    }
    // The supervisor's live view printed each of them.
    let notices = read_json_file(&dir.join("supervisor.json"))["swap_notices"].clone();
    let notices: Vec<&str> = notices
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(notices.len(), 4, "{notices:?}");
    assert!(notices[0].contains("refused") && notices[0].contains("already the active one"));
    assert!(notices[1].starts_with("handover: source 1 → 9 refused"));
    assert!(
        notices[2].starts_with(
            "handover: source 1 → 2, requested at seq 40000, effective at seq 40000, latency 0 cycles"
        ),
        "{notices:?}"
    );
    assert!(notices[3].starts_with(&format!(
        "fallback: source 2 missed its deadline at seq {fallback_seq}"
    )));
    // `torqueloop report` lists the handovers with the rest of the run's swaps.
    let cfg = torqueloop_config::Config::load(
        &torqueloop_system_tests::config("paper-spd.toml"),
        &[
            "loop.duration_s=200".to_string(),
            "plant.mode=\"lockstep\"".to_string(),
        ],
    )
    .unwrap();
    std::fs::write(dir.join("config.toml"), cfg.to_toml().unwrap()).unwrap();
    let report = torqueloop_system_tests::run_json(
        binary("torqueloop").args(["report", "--json"]).arg(&dir),
    );
    let swaps = report["swaps"].as_array().unwrap();
    let carried: Vec<_> = swaps
        .iter()
        .filter(|s| s["refused"].is_null())
        .map(|s| {
            (
                s["kind"].as_str().unwrap(),
                s["effective_seq"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        carried,
        [("handover", 40000), ("fallback", fallback_seq as u64)],
        "{swaps:?}"
    );
    assert_eq!(swaps[0]["variant"], serde_json::Value::Null, "refused");
    assert_eq!(swaps[2]["variant"], "spd");
    assert_eq!(
        report["swap_stats"]["refused"], 2,
        "{}",
        report["swap_stats"]
    );
    // The arm kept tracking through both changes.
    let tail_error = (fallback_seq..cycles.rows.len())
        .map(|i| {
            let e1: f64 = cycles.get(i, "e1");
            let e2: f64 = cycles.get(i, "e2");
            e1.hypot(e2)
        })
        .fold(0.0, f64::max);
    assert!(
        tail_error < 0.01,
        "max ‖q̄‖ after the fallback: {tail_error}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_handover_then_fallback_then_safe_torque_when_no_controller_is_left() {
    let inst = instance("hor");
    let dir = temp_dir("handover-realtime");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=8"]);
    let (mut a, mut b, mut sup) = start_controllers(&common, &dir);
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = common.clone();
    plant_args.extend(["--wait-supervisor", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![a.id(), b.id(), sup.id(), plant.id()]);
    std::thread::sleep(Duration::from_millis(1000));

    let accepted = handover(&inst, &["--to-source", "2"]);
    assert!(
        accepted.status.success(),
        "{}\nplant: {}",
        String::from_utf8_lossy(&accepted.stderr),
        log(&dir, "p.log")
    );
    let handover_seq = json(&accepted)["effective_seq"].as_u64().unwrap() as usize;
    std::thread::sleep(Duration::from_millis(1000));
    // The new controller dies: the old one, still answering, takes over again.
    b.kill().unwrap();
    let _ = b.wait();
    std::thread::sleep(Duration::from_millis(1500));
    // Then the old one is stopped too: nothing valid is left, the board holds, then zero torque.
    stop(&mut a);

    let status = wait_with_timeout(&mut plant, Duration::from_secs(30));
    // It ended at safe torque with no controller left: it lost control, and fails closed.
    assert_eq!(status.code(), Some(3), "plant: {}", log(&dir, "p.log"));
    assert!(
        log(&dir, "p.log").contains("the run lost control of the arm"),
        "{}",
        log(&dir, "p.log")
    );
    stop(&mut sup);
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["ended_in_control"], false, "{p}");
    let events = p["handovers"].as_array().unwrap();
    assert_eq!(events[0]["kind"], "handover", "{events:?}");
    // Either source may miss a deadline on a shared VM: the other one's command is applied
    // (a fallback, each way). The last fallback is the one to the old controller after the
    // new one was killed.
    assert!(
        events[1..].iter().all(|e| e["kind"] == "fallback"),
        "{events:?}"
    );
    let last_event = events.last().unwrap();
    assert_eq!(last_event["kind"], "fallback", "{events:?}");
    assert_eq!(last_event["to_source"], 1);
    let fallback_seq = last_event["effective_seq"].as_u64().unwrap() as usize;
    let first_fallback = events.get(1).map_or(fallback_seq, |e| {
        e["effective_seq"].as_u64().unwrap() as usize
    });
    assert!(p["held_cycles"].as_u64().unwrap() >= 2, "{p}");
    assert!(p["safe_torque_cycles"].as_u64().unwrap() > 100, "{p}");
    assert_eq!(p["final_tau"], serde_json::json!([0.0, 0.0]));

    let cycles = Csv::read(&dir.join("cycles.csv"));
    let applied = |i: usize| cycles.get::<u32>(i, "flags") & cycle_flags::APPLIED != 0;
    let source = |i: usize| cycles.get::<u32>(i, "active_source");
    for i in 0..first_fallback {
        if applied(i) {
            assert_eq!(source(i), if i < handover_seq { 1 } else { 2 }, "seq {i}");
        }
    }
    // The changes themselves cost no cycle: the handover and the fallback cycles applied a
    // valid command (other cycles of a realtime run on a shared VM may miss; they are counted).
    assert!(applied(handover_seq) && source(handover_seq) == 2);
    assert!(applied(fallback_seq) && source(fallback_seq) == 1);
    assert_ne!(
        cycles.get::<u32>(fallback_seq, "flags") & cycle_flags::FALLBACK,
        0
    );
    let last = cycles.rows.len() - 1;
    assert_ne!(
        cycles.get::<u32>(last, "flags") & cycle_flags::SAFE_TORQUE,
        0,
        "ends at safe torque"
    );
    let misses = p["deadline_misses"].as_u64().unwrap();
    let safe = p["safe_torque_cycles"].as_u64().unwrap();
    let held = p["held_cycles"].as_u64().unwrap();
    assert!(
        misses <= safe + held + 200,
        "misses beyond the controller-less tail: {p}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pid of the `torqueloop-controller` that `torqueloop run` started with `config`.
fn launched_controller(config: &Path) -> Option<u32> {
    let config = config.display().to_string();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_it = args.first()?.ends_with("/torqueloop-controller")
            && args.contains(&config)
            && !args.iter().any(|a| a == "--standby");
        is_it.then_some(pid)
    })
}

#[test]
fn a_launched_run_goes_on_after_a_handover_when_its_controller_is_stopped() {
    let inst = instance("hrun");
    let dir = temp_dir("handover-run");
    let mut launcher = binary("torqueloop")
        .args(["run", "--mode", "lockstep", "--json", "--quiet"])
        .args([
            "--duration",
            "200",
            "--set",
            &format!("ipc.instance={inst}"),
        ])
        .arg("--out")
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let config = dir.join("config.toml");
    let started = std::time::Instant::now();
    let old = loop {
        if let Some(pid) = launched_controller(&config) {
            break pid;
        }
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "no controller started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // The launcher's plant applies only the controllers it started and the standbys the owner
    // names: the standby gets the run's key (kept beside the instance lock), the handover its
    // pid.
    let key = torqueloop_rt::process::InstanceLock::key_path(&inst);
    let standby_args: Vec<String> = ["--config", &config.display().to_string()]
        .into_iter()
        .chain([
            "--standby",
            "--source-id",
            "2",
            "--board",
            "0",
            "--key-file",
        ])
        .map(String::from)
        .chain([key.display().to_string()])
        .collect();
    let mut standby = spawn_quiet("torqueloop-controller", &standby_args, &dir.join("b.log"));
    let _reaper = KillOnDrop(vec![launcher.id(), standby.id(), old]);
    let pid = standby.id().to_string();
    let accepted = handover(
        &inst,
        &["--to-source", "2", "--at-seq", "40000", "--pid", &pid],
    );
    assert!(
        accepted.status.success(),
        "{}",
        String::from_utf8_lossy(&accepted.stderr)
    );
    assert_eq!(json(&accepted)["effective_seq"], 40000);
    // The old controller is stopped; the launcher keeps the run going.
    torqueloop_rt::signal_process(old, false).unwrap();
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(120));
    stop(&mut standby);
    let out = launcher.wait_with_output().unwrap();
    assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut out.stdout.as_slice(), &mut stdout).unwrap();
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(j["deadline_misses"], 0, "{j}");
    assert_eq!(j["cycles"], 80_000);
    let handovers: Vec<_> = j["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["kind"] == "handover")
        .collect();
    assert_eq!(handovers.len(), 1, "{}", j["swaps"]);
    assert_eq!(handovers[0]["effective_seq"], 40000);
    assert_eq!(handovers[0]["variant"], "spd");
    let cycles = Csv::read(&dir.join("cycles.csv"));
    assert_eq!(cycles.get::<u32>(79_999, "active_source"), 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn swaps_typed_into_the_supervisor_are_checked_and_carried_out() {
    use std::io::Write;
    let inst = instance("supsw");
    let dir = temp_dir("supervisor-switch");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=200"]);
    let mut controller = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut sup_args = common.clone();
    sup_args.extend(["--quiet".into(), "--out".into(), dir.display().to_string()]);
    let mut supervisor = binary("torqueloop-supervisor")
        .args(&sup_args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--wait-supervisor", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![controller.id(), supervisor.id(), plant.id()]);
    {
        let stdin = supervisor.stdin.as_mut().unwrap();
        writeln!(stdin, "switch spsd controller.sat_p.bound=[60,4]").unwrap();
        writeln!(stdin, "jump spd").unwrap();
        writeln!(stdin, "switch spdhc at=60000 blend=10").unwrap();
    }
    let status = wait_with_timeout(&mut plant, Duration::from_secs(120));
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    stop(&mut controller);
    drop(supervisor.stdin.take());
    torqueloop_rt::signal_process(supervisor.id(), false).unwrap();
    let out = supervisor.wait_with_output().unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = printed
        .lines()
        .filter(|l| l.starts_with("supervisor:"))
        .collect();
    assert_eq!(lines.len(), 3, "{printed}");
    // The refusal names the inequality (on the lines after its first).
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("supervisor: switch refused:"))
            && printed.contains("(25) MP1 + MD1 < T1 − BΘa_D1"),
        "{printed}"
    );
    assert!(
        lines.iter().any(|l| l.contains("unknown command `jump`")),
        "{printed}"
    );
    assert!(
        lines.contains(&"supervisor: switch carried out at seq 60000 (requested at seq 60000)"),
        "{printed}"
    );
    let cycles = Csv::read(&dir.join("cycles.csv"));
    let spd = u32::from(torqueloop_control::Variant::Spd.wire_id());
    let spdhc = u32::from(torqueloop_control::Variant::Spdhc.wire_id());
    assert_eq!(cycles.get::<u32>(59_999, "variant"), spd);
    assert_eq!(cycles.get::<u32>(60_000, "variant"), spdhc);
    let _ = std::fs::remove_dir_all(&dir);
}
