//! `torqueloop run` as a supervisor of its children: a clean stop on Ctrl-C to the group and on
//! SIGTERM, restarts of a dead supervisor and controller, a second run refused, and no child
//! left behind when the launcher is killed. Each test runs on its own instance.
//!
//! The launcher is started in its own process group, as a shell starts a foreground job, so a
//! signal to that group is exactly a terminal's Ctrl-C.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use torqueloop_system_tests::{
    alive, binary, children_of, process_args, read_json_file, signal_group, spawn_quiet, temp_dir,
    wait_for_child, wait_for_cycles_on_disk, wait_with_timeout, Csv, KillOnDrop,
};

const PLANT: &str = "torqueloop-plant";
const CONTROLLER: &str = "torqueloop-controller";
const SUPERVISOR: &str = "torqueloop-supervisor";

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// `torqueloop run --quiet --set ipc.instance=<inst> --out <dir> <extra>` in its own process
/// group, stdout discarded, stderr piped.
fn launcher(inst: &str, dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = binary("torqueloop");
    cmd.args(["run", "--quiet", "--set", &format!("ipc.instance={inst}")])
        .arg("--out")
        .arg(dir)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0);
    cmd
}

/// Waits for the launcher's three children; returns their pids (supervisor, controller, plant)
/// and a guard that kills them (and the launcher) if the test fails.
fn children(launcher: &Child) -> ([u32; 3], KillOnDrop) {
    let pid = launcher.id();
    let limit = Duration::from_secs(20);
    let pids = [
        wait_for_child(pid, SUPERVISOR, limit),
        wait_for_child(pid, CONTROLLER, limit),
        wait_for_child(pid, PLANT, limit),
    ];
    (pids, KillOnDrop(vec![pid, pids[0], pids[1], pids[2]]))
}

fn stderr_of(child: &mut Child) -> String {
    let mut err = String::new();
    if let Some(s) = child.stderr.as_mut() {
        let _ = std::io::Read::read_to_string(s, &mut err);
    }
    err
}

/// Lets a realtime run close its loop and put 100 cycles on disk before the fault.
fn settle(dir: &Path) {
    wait_for_cycles_on_disk(dir, 100);
}

fn cleanup(inst: &str, dir: &Path) {
    torqueloop_proto::ipc::remove_dead_nodes(inst);
    let _ = std::fs::remove_dir_all(dir);
}

/// Stops a realtime run with `stop(launcher pid)` mid-run and checks the full report.
fn a_signal_is_a_clean_stop(tag: &str, duration: &str, stop: impl FnOnce(u32)) {
    let inst = instance(tag);
    let dir = temp_dir(tag);
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", duration])
        .spawn()
        .unwrap();
    let (_, _guard) = children(&run);
    settle(&dir);
    stop(run.id());
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    let err = stderr_of(&mut run);
    assert!(
        status.success(),
        "launcher after the signal: {status}\n{err}"
    );
    let report = read_json_file(&dir.join("report.json"));
    assert_eq!(report["interrupted"], true, "{report}");
    assert_eq!(report["final_tau"], serde_json::json!([0.0, 0.0]));
    assert_eq!(report["restarts"], serde_json::json!([]), "{err}");
    let cycles = report["cycles"].as_u64().unwrap();
    assert!(cycles > 100, "ran {cycles} cycles before the signal");
    // The supervisor drained and wrote its files after the plant stopped.
    assert!(dir.join("supervisor.json").is_file());
    assert!(children_of(run.id()).is_empty());
    cleanup(&inst, &dir);
}

#[test]
fn ctrl_c_to_the_launchers_process_group_stops_the_run_cleanly_with_the_full_report() {
    // Only the launcher is in the group: its children have their own, so the terminal's
    // SIGINT does not reach them all at once.
    a_signal_is_a_clean_stop("grpint", "30", |pgid| signal_group(pgid, "INT"));
}

#[test]
fn sigterm_to_the_launcher_of_a_run_until_stopped_is_a_clean_stop() {
    a_signal_is_a_clean_stop("term", "0", |pid| {
        torqueloop_rt::signal_process(pid, false).unwrap()
    });
}

#[test]
fn a_killed_supervisor_is_restarted_and_the_run_goes_on() {
    let inst = instance("ksup");
    let dir = temp_dir("launch-ksup");
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", "4"])
        .spawn()
        .unwrap();
    let ([sup, _, _], mut guard) = children(&run);
    settle(&dir);
    Command::new("kill")
        .args(["-9", &sup.to_string()])
        .status()
        .unwrap();
    // The new supervisor (a child of the launcher too) joins the guard.
    let until = std::time::Instant::now() + Duration::from_secs(5);
    while std::time::Instant::now() < until {
        if let Some((pid, _)) = children_of(run.id())
            .into_iter()
            .find(|(p, n)| n == SUPERVISOR && *p != sup)
        {
            guard.0.push(pid);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    let err = stderr_of(&mut run);
    assert!(status.success(), "launcher: {status}\n{err}");
    let report = read_json_file(&dir.join("report.json"));
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(
        restarts.len(),
        1,
        "one restart, and the restarted supervisor ran on: {restarts:?}\n{err}"
    );
    assert_eq!(restarts[0]["process"], SUPERVISOR);
    assert_eq!(restarts[0]["status"], "killed by signal 9");
    assert_eq!(restarts[0]["restarted"], true);
    let at = restarts[0]["at_s"].as_f64().unwrap();
    assert!(at > 1.0 && at < 4.5, "restart at {at} s");
    // The loop never depended on it: it ran its whole duration.
    assert_eq!(report["interrupted"], false, "{report}");
    assert_eq!(report["cycles"].as_u64(), Some(1600), "{report}");
    assert!(dir.join("supervisor.json").is_file());
    cleanup(&inst, &dir);
}

/// Rows of cycles.csv: (flags) in seq order.
fn cycle_flags(dir: &Path) -> Vec<u32> {
    let csv = Csv::read(&dir.join("cycles.csv"));
    (0..csv.rows.len()).map(|i| csv.get(i, "flags")).collect()
}

/// Fails if any cycle of the run refused a command for a reason other than lateness (a foreign
/// or impostor source, a stale seq, a bad value or version).
fn assert_only_late_rejections(dir: &Path) {
    const LATE: u32 = 1 << 3;
    let csv = Csv::read(&dir.join("cycles.csv"));
    for i in 0..csv.rows.len() {
        let rejected: u32 = csv.get(i, "rejected");
        assert_eq!(
            rejected & !LATE,
            0,
            "cycle {} refused a command (reasons {rejected:#b})",
            csv.get::<u64>(i, "seq")
        );
    }
}

const HELD: u32 = 1 << 1;
const SAFE_TORQUE: u32 = 1 << 2;
const APPLIED: u32 = 1 << 3;

#[test]
fn a_killed_controller_is_restarted_and_the_loop_closes_again() {
    let inst = instance("kctl");
    let dir = temp_dir("launch-kctl");
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", "4"])
        .spawn()
        .unwrap();
    let ([_, ctl, _], _guard) = children(&run);
    settle(&dir);
    Command::new("kill")
        .args(["-9", &ctl.to_string()])
        .status()
        .unwrap();
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    let err = stderr_of(&mut run);
    assert!(status.success(), "launcher: {status}\n{err}");
    let report = read_json_file(&dir.join("report.json"));
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{restarts:?}\n{err}");
    assert_eq!(restarts[0]["process"], CONTROLLER);
    assert_eq!(restarts[0]["status"], "killed by signal 9");
    assert_eq!(restarts[0]["restarted"], true);
    assert!(err.contains("torqueloop-controller stopped at"), "{err}");
    // The plant held, then went safe, while no controller ran (the longest stretch of cycles
    // without an applied command; a loaded host may add a late command here and there); the
    // restarted controller's commands were applied after that.
    let flags = cycle_flags(&dir);
    let (mut gap, mut run_start) = ((0, 0), None);
    for (i, f) in flags.iter().enumerate() {
        match (f & APPLIED != 0, run_start) {
            (false, None) => run_start = Some(i),
            (true, Some(s)) => {
                if i - s > gap.1 - gap.0 {
                    gap = (s, i);
                }
                run_start = None;
            }
            _ => {}
        }
    }
    let (from, to) = gap;
    assert!(
        from > 100,
        "the longest gap {from}..{to} began before the kill"
    );
    assert!(
        flags[from] & HELD != 0 && flags[from..to].iter().any(|f| f & SAFE_TORQUE != 0),
        "the plant holds, then applies safe torque: {:?}",
        &flags[from..to]
    );
    let resumed = flags[to..].iter().filter(|&&f| f & APPLIED != 0).count();
    assert!(
        resumed > 200,
        "only {resumed} applied cycles after the restart (gap {from}..{to} of {})",
        flags.len()
    );
    assert!(report["safe_torque_cycles"].as_u64().unwrap() > 0);
    assert_only_late_rejections(&dir);
    cleanup(&inst, &dir);
}

#[test]
fn with_restart_never_a_killed_controller_leaves_safe_torque_to_the_end_and_the_run_fails() {
    let inst = instance("knev");
    let dir = temp_dir("launch-knev");
    let mut run = launcher(
        &inst,
        &dir,
        &[
            "--mode",
            "realtime",
            "--duration",
            "3",
            "--restart",
            "never",
        ],
    )
    .spawn()
    .unwrap();
    let ([_, ctl, _], _guard) = children(&run);
    settle(&dir);
    Command::new("kill")
        .args(["-9", &ctl.to_string()])
        .status()
        .unwrap();
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    let err = stderr_of(&mut run);
    // A run that lost control never exits 0.
    assert_eq!(status.code(), Some(2), "launcher: {status}\n{err}");
    assert!(err.contains("not restarted (--restart never)"), "{err}");
    assert!(err.contains("the run lost control of the arm"), "{err}");
    let report = read_json_file(&dir.join("report.json"));
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["process"], CONTROLLER);
    assert_eq!(restarts[0]["restarted"], false);
    assert_eq!(restarts[0]["not_restarted_because"], "--restart never");
    assert_eq!(report["ended_in_control"], false, "{report}");
    assert!(report["control_lost"].as_str().is_some(), "{report}");
    // The period without control is in the report, open to the run's end.
    let spans = report["uncontrolled"].as_array().unwrap();
    let last = spans.last().expect("a period without control");
    assert_eq!(last["open"], true, "{spans:?}");
    assert_eq!(last["to_seq"], 1199, "{spans:?}");
    assert!(
        last["safe_torque_cycles"].as_u64().unwrap() > 200,
        "{spans:?}"
    );
    assert_eq!(report["cycles"].as_u64(), Some(1200), "ran to its end");
    assert!(
        report["safe_torque_cycles"].as_u64().unwrap() > 200,
        "{report}"
    );
    let flags = cycle_flags(&dir);
    assert!(
        flags[flags.len() - 100..]
            .iter()
            .all(|f| f & SAFE_TORQUE != 0),
        "the last cycles apply safe torque"
    );
    assert_eq!(report["final_tau"], serde_json::json!([0.0, 0.0]));
    cleanup(&inst, &dir);
}

#[test]
fn a_second_run_on_the_same_instance_is_refused_before_it_starts_anything() {
    let inst = instance("two");
    let dir = temp_dir("launch-two");
    let dir2 = dir.with_extension("second");
    let _ = std::fs::remove_dir_all(&dir2);
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", "3"])
        .spawn()
        .unwrap();
    let (_, _guard) = children(&run);
    std::thread::sleep(Duration::from_millis(500));
    let mut second = launcher(&inst, &dir2, &["--mode", "lockstep", "--duration", "1"])
        .spawn()
        .unwrap();
    let second_pid = second.id();
    let status = wait_with_timeout(&mut second, Duration::from_secs(10));
    let err = stderr_of(&mut second);
    assert!(!status.success());
    assert!(
        err.contains(&format!(
            "instance `{inst}` is already running (launcher pid {} holds ",
            run.id()
        )),
        "{err}"
    );
    assert!(
        err.contains("stop it first, or give this run another ipc.instance"),
        "{err}"
    );
    assert!(children_of(second_pid).is_empty());
    assert!(!dir2.exists(), "the refused run wrote {}", dir2.display());
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    assert!(status.success(), "first run: {}", stderr_of(&mut run));
    let report = read_json_file(&dir.join("report.json"));
    assert_eq!(report["cycles"].as_u64(), Some(1200), "{report}");
    // No command of the refused run reached the plant: nothing was refused but late commands
    // (a loaded host's).
    assert_only_late_rejections(&dir);
    cleanup(&inst, &dir);
}

#[test]
fn a_run_on_an_instance_whose_plant_was_started_by_hand_is_refused() {
    let inst = instance("hand");
    let dir = temp_dir("launch-hand");
    let args = process_args("paper-spd.toml", &inst, &["ipc.startup_timeout_s=30"]);
    let mut plant = spawn_quiet(PLANT, &args, &dir.join("plant.log"));
    let _guard = KillOnDrop(vec![plant.id()]);
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while !torqueloop_proto::ipc::node_alive(&inst, torqueloop_proto::nodes::PLANT) {
        assert!(std::time::Instant::now() < until, "the plant never came up");
        std::thread::sleep(Duration::from_millis(20));
    }
    let out_dir = dir.join("run");
    let mut run = launcher(&inst, &out_dir, &["--mode", "lockstep", "--duration", "1"])
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut run, Duration::from_secs(10));
    let err = stderr_of(&mut run);
    assert!(!status.success());
    assert!(
        err.contains(&format!(
            "instance `{inst}` is already running (a torqueloop-plant is alive on it): stop it first"
        )),
        "{err}"
    );
    assert!(!out_dir.exists());
    torqueloop_rt::signal_process(plant.id(), true).unwrap();
    let _ = wait_with_timeout(&mut plant, Duration::from_secs(10));
    cleanup(&inst, &dir);
}

#[test]
fn a_launcher_killed_with_sigkill_leaves_no_child_running() {
    let inst = instance("k9l");
    let dir = temp_dir("launch-k9l");
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", "30"])
        .spawn()
        .unwrap();
    let (pids, _guard) = children(&run);
    std::thread::sleep(Duration::from_millis(500));
    run.kill().unwrap();
    let _ = run.wait();
    let until = std::time::Instant::now() + Duration::from_secs(3);
    while pids.iter().any(|&p| alive(p)) && std::time::Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left: Vec<u32> = pids.iter().copied().filter(|&p| alive(p)).collect();
    assert!(
        left.is_empty(),
        "children {left:?} outlived the launcher by 3 s"
    );
    cleanup(&inst, &dir);
}

#[test]
fn in_lockstep_a_killed_controller_is_restarted_before_the_plant_times_out() {
    let inst = instance("kls");
    let dir = temp_dir("launch-kls");
    // 160,000 cycles: a few seconds of lockstep.
    let mut run = launcher(&inst, &dir, &["--mode", "lockstep", "--duration", "400"])
        .spawn()
        .unwrap();
    let ([_, ctl, _], _guard) = children(&run);
    std::thread::sleep(Duration::from_millis(1000));
    Command::new("kill")
        .args(["-9", &ctl.to_string()])
        .status()
        .unwrap();
    let status = wait_with_timeout(&mut run, Duration::from_secs(60));
    let err = stderr_of(&mut run);
    assert!(status.success(), "launcher: {status}\n{err}");
    let report = read_json_file(&dir.join("report.json"));
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{restarts:?}\n{err}");
    assert_eq!(restarts[0]["process"], CONTROLLER);
    assert_eq!(restarts[0]["restarted"], true);
    // The lockstep plant waits for each command: the restart cost no cycle.
    assert_eq!(report["cycles"].as_u64(), Some(160_000), "{report}");
    assert_eq!(report["safe_torque_cycles"], 0, "{report}");
    assert_eq!(report["rejected_commands"], 0, "{report}");
    cleanup(&inst, &dir);
}

#[test]
fn a_killed_plant_ends_the_run_with_a_report_rebuilt_from_the_files_and_a_failure() {
    let inst = instance("kpl");
    let dir = temp_dir("launch-kpl");
    let mut run = launcher(&inst, &dir, &["--mode", "realtime", "--duration", "30"])
        .spawn()
        .unwrap();
    let ([sup, ctl, plant], _guard) = children(&run);
    settle(&dir);
    Command::new("kill")
        .args(["-9", &plant.to_string()])
        .status()
        .unwrap();
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    let err = stderr_of(&mut run);
    assert!(!status.success(), "a run whose plant died must fail");
    assert!(
        err.contains("torqueloop-plant failed (killed by signal 9)"),
        "{err}"
    );
    assert!(!alive(sup) && !alive(ctl), "the others were stopped");
    let report = read_json_file(&dir.join("report.json"));
    assert_eq!(report["restarts"], serde_json::json!([]));
    assert!(report["plant_failure"]
        .as_str()
        .is_some_and(|f| f.contains("killed by signal 9")));
    assert_eq!(report["cut_short"], true, "{report}");
    let cycles = report["cycles"].as_u64().unwrap();
    assert!(cycles > 100 && cycles < 12_000, "{cycles} cycles on disk");
    cleanup(&inst, &dir);
}
