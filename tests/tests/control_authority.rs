//! Only the controller you started drives the arm, and a run that lost control says so.
//!
//! Each case starts the real binaries against a rogue written from docs/protocol.md alone
//! (`torqueloop-rogue`: iceoryx2 and the documented layouts, none of torqueloop's crates), and
//! checks that none of its commands was applied: the rogue answers with u = (123.456, 12.3456)
//! N·m, which no law of the paper commands, so a single applied rogue command would show in the
//! trajectory's `u`; in lockstep the run must also equal `torqueloop sim` bit for bit.

use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};
use torqueloop_config::Config;
use torqueloop_system_tests::{
    binary, closed_loop_figures, config, json, process_args, read_json_file, run, spawn_quiet,
    temp_dir, wait_for_child, wait_for_cycles_on_disk, wait_with_timeout, Csv, KillOnDrop,
};

const ROGUE_U: [f64; 2] = [123.456, 12.3456];
const CONTROLLER: &str = "torqueloop-controller";

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// A rogue in `mode` on `source` of `inst`, once it holds its board (it printed `writing`).
struct Rogue {
    child: Child,
    stdout: BufReader<ChildStdout>,
}

impl Rogue {
    fn start(mode: &str, inst: &str, source: u32) -> Self {
        let mut child = binary("torqueloop-rogue")
            .args([mode, inst, &source.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("the rogue starts");
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        assert_eq!(line.trim(), "writing", "the rogue holds its board");
        Self { child, stdout }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Stops it; returns how many commands it wrote.
    fn stop(mut self) -> u64 {
        torqueloop_rt::signal_process(self.child.id(), false).unwrap();
        let _ = wait_with_timeout(&mut self.child, Duration::from_secs(10));
        let mut line = String::new();
        self.stdout.read_line(&mut line).unwrap();
        line.trim()
            .strip_prefix("sent ")
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("the rogue said {line:?}"))
    }
}

impl Drop for Rogue {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `torqueloop run --json --quiet --set ipc.instance=<inst> --out <dir> <extra>`, in its own
/// process group. `run` captures its output; a spawned one ([`spawn_launcher`]) has its stdout
/// discarded (the report is in report.json: a piped stdout nobody reads would block the
/// launcher on a large report) and stderr piped.
fn launcher(inst: &str, dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = binary("torqueloop");
    cmd.args([
        "run",
        "--json",
        "--quiet",
        "--set",
        &format!("ipc.instance={inst}"),
    ])
    .arg("--out")
    .arg(dir)
    .args(extra)
    .process_group(0);
    cmd
}

/// [`launcher`], started.
fn spawn_launcher(inst: &str, dir: &Path, extra: &[&str]) -> Child {
    launcher(inst, dir, extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// No applied command of the run was the rogue's: its u never appears in the trajectory.
fn assert_no_rogue_command_applied(dir: &Path) {
    let csv = Csv::read(&dir.join("trajectory.csv"));
    assert!(!csv.rows.is_empty());
    for i in 0..csv.rows.len() {
        let u = [csv.get::<f64>(i, "u1"), csv.get::<f64>(i, "u2")];
        assert_ne!(u, ROGUE_U, "row {i} applied the rogue's command");
    }
}

/// The foreign writers the report names for `pid`.
fn named(report: &serde_json::Value, pid: u32) -> Vec<String> {
    report["foreign_writers"]
        .as_array()
        .unwrap_or_else(|| panic!("no foreign_writers in {report}"))
        .iter()
        .filter(|w| w["pid"] == pid)
        .map(|w| w["board"].as_str().unwrap().to_owned())
        .collect()
}

fn sim_figures(preset: &str, overrides: &[&str]) -> Vec<serde_json::Value> {
    let set: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let cfg = Config::load(&config(preset), &set).unwrap();
    let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
    closed_loop_figures(&sim)
}

fn cleanup(inst: &str, dir: &Path) {
    torqueloop_proto::ipc::remove_dead_nodes(inst);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_process_holding_command_1_before_the_run_never_drives_the_arm_and_is_named() {
    let inst = instance("squat");
    let dir = temp_dir("ca-squat");
    // A leftover controller, or a client written from the protocol: it holds the plain board of
    // source 1 before the run starts and answers every sample.
    let rogue = Rogue::start("squat", &inst, 1);
    let out = run(launcher(&inst, &dir, &["--mode", "lockstep"])
        .arg("--config")
        .arg(config("paper-spd.toml")));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    let j = json(&out);
    let pid = rogue.pid();
    let sent = rogue.stop();
    assert!(sent > 0, "the rogue answered samples");
    // The loop is exactly the offline simulation: nothing of the rogue reached the drives.
    assert_eq!(
        closed_loop_figures(&j),
        sim_figures("paper-spd.toml", &[]),
        "{err}"
    );
    assert_no_rogue_command_applied(&dir);
    assert_eq!(j["bound"], true, "{j}");
    assert_eq!(j["ended_in_control"], true, "{j}");
    assert_eq!(
        named(&j, pid),
        vec![format!("torqueloop/{inst}/command/1")],
        "the squatter is named in the report: {}",
        j["foreign_writers"]
    );
    cleanup(&inst, &dir);
}

#[test]
fn a_process_that_takes_the_next_controllers_boards_cannot_drive_and_the_run_fails_saying_so() {
    let inst = instance("race");
    let dir = temp_dir("ca-race");
    let mut launch = spawn_launcher(&inst, &dir, &["--mode", "realtime", "--duration", "5"]);
    let ctl = wait_for_child(launch.id(), CONTROLLER, Duration::from_secs(20));
    let _guard = KillOnDrop(vec![launch.id(), ctl]);
    wait_for_cycles_on_disk(&dir, 100);
    // It finds the boards by listing the instance's services and takes every one that has no
    // writer — the boards the launcher's restarts would write — then the controller dies.
    let rogue = Rogue::start("race", &inst, 1);
    Command::new("kill")
        .args(["-9", &ctl.to_string()])
        .status()
        .unwrap();
    let status = wait_with_timeout(&mut launch, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(launch.stderr.as_mut().unwrap(), &mut err).unwrap();
    let pid = rogue.pid();
    let sent = rogue.stop();
    assert!(sent > 0, "the rogue wrote commands");
    // Every restart found its board taken; the run lost control and says so.
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("the run lost control of the arm"), "{err}");
    let report = read_json_file(&dir.join("report.json"));
    assert_no_rogue_command_applied(&dir);
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 4, "three restarts, then none: {restarts:?}");
    // Backed off: 0.1, 0.2, 0.4 s.
    let backoffs: Vec<f64> = restarts[..3]
        .iter()
        .map(|r| r["backoff_s"].as_f64().unwrap())
        .collect();
    assert_eq!(backoffs, vec![0.1, 0.2, 0.4], "{restarts:?}");
    assert_eq!(restarts[3]["restarted"], false, "{restarts:?}");
    assert!(
        restarts[3]["not_restarted_because"]
            .as_str()
            .unwrap()
            .contains("--max-restarts"),
        "{restarts:?}"
    );
    // The rogue's boards are named; its commands were refused as unbound.
    let boards = named(&report, pid);
    assert!(boards.len() >= 3, "{}", report["foreign_writers"]);
    assert!(report["unbound_commands"].as_u64().unwrap() > 0, "{report}");
    assert_eq!(report["ended_in_control"], false);
    let last = report["uncontrolled"].as_array().unwrap().last().cloned();
    let last = last.expect("a period without control");
    assert_eq!(last["open"], true, "{last}");
    assert!(
        last["cause"].as_str().unwrap().contains("unbound"),
        "{last}"
    );
    cleanup(&inst, &dir);
}

/// Waits until 10 samples in a row say their previous period applied a command (neither held
/// nor at safe torque): a controller drives the arm.
fn wait_until_controlled(
    samples: &std::cell::RefCell<torqueloop_transport::SensorReader>,
    after_kill: u32,
) {
    use torqueloop_transport::SensorRx as _;
    const NOT_APPLIED: u32 =
        torqueloop_proto::sensor_status::HELD | torqueloop_proto::sensor_status::SAFE_TORQUE;
    let until = Instant::now() + Duration::from_secs(15);
    let mut in_a_row = 0;
    while in_a_row < 10 {
        assert!(
            Instant::now() < until,
            "no controller drove the arm after kill {after_kill}"
        );
        match samples.borrow_mut().receive() {
            Some(s) if s.status & NOT_APPLIED == 0 => in_a_row += 1,
            Some(_) => in_a_row = 0,
            None => std::thread::sleep(Duration::from_micros(200)),
        }
    }
}

#[test]
fn nine_controller_crashes_are_each_restarted_on_a_board_of_their_own() {
    let inst = instance("nine");
    let dir = temp_dir("ca-nine");
    let mut launch = spawn_launcher(
        &inst,
        &dir,
        &[
            "--mode",
            "realtime",
            "--duration",
            "25",
            "--max-restarts",
            "9",
        ],
    );
    let mut guard = KillOnDrop(vec![launch.id()]);
    let mut ctl = wait_for_child(launch.id(), CONTROLLER, Duration::from_secs(20));
    let node = torqueloop_proto::ipc::node(&inst, "watcher").unwrap();
    let samples = std::cell::RefCell::new(
        torqueloop_transport::SensorReader::open(
            &node,
            &inst,
            torqueloop_transport::SensorOptions { event: false },
        )
        .unwrap(),
    );
    wait_until_controlled(&samples, 0);
    for kill in 1..=9 {
        guard.0.push(ctl);
        Command::new("kill")
            .args(["-9", &ctl.to_string()])
            .status()
            .unwrap();
        // The next one (after the backoff).
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            let next = torqueloop_system_tests::children_of(launch.id())
                .into_iter()
                .find(|(p, n)| n == CONTROLLER && *p != ctl);
            if let Some((p, _)) = next {
                ctl = p;
                break;
            }
            assert!(Instant::now() < until, "no controller after kill {kill}");
            std::thread::sleep(Duration::from_millis(10));
        }
        // Until it drives the arm: 10 samples in a row say the period before was applied.
        wait_until_controlled(&samples, kill);
    }
    let status = wait_with_timeout(&mut launch, Duration::from_secs(40));
    let mut err = String::new();
    std::io::Read::read_to_string(launch.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{err}");
    let report = read_json_file(&dir.join("report.json"));
    let restarts = report["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 9, "{restarts:?}");
    assert!(
        restarts.iter().all(|r| r["restarted"] == true),
        "{restarts:?}"
    );
    assert_eq!(report["ended_in_control"], true, "{report}");
    // Each crash is a period without control of at least its back-off (0.1 s: 40 cycles), and
    // the loop closed again after each (a late command here and there is a period too).
    let spans = report["uncontrolled"].as_array().unwrap();
    let outages: Vec<_> = spans
        .iter()
        .filter(|s| s["to_seq"].as_u64().unwrap() - s["from_seq"].as_u64().unwrap() >= 39)
        .collect();
    assert!(outages.len() >= 9, "{spans:?}");
    drop(samples);
    drop(node);
    assert!(outages.iter().all(|s| s["open"] == false), "{spans:?}");
    let flags: Vec<u32> = {
        let csv = Csv::read(&dir.join("cycles.csv"));
        (0..csv.rows.len()).map(|i| csv.get(i, "flags")).collect()
    };
    let applied_at_end = flags[flags.len() - 400..]
        .iter()
        .filter(|&&f| f & (1 << 3) != 0)
        .count();
    assert!(applied_at_end > 300, "the tenth controller drives the arm");
    cleanup(&inst, &dir);
}

#[test]
fn a_handover_needs_the_owner_and_a_named_process_and_a_copier_never_drives() {
    let inst = instance("copy");
    let dir = temp_dir("ca-copy");
    let mut launch = spawn_launcher(&inst, &dir, &["--mode", "realtime", "--duration", "8"]);
    let ctl = wait_for_child(launch.id(), CONTROLLER, Duration::from_secs(20));
    let mut guard = KillOnDrop(vec![launch.id(), ctl]);
    std::thread::sleep(Duration::from_millis(1000));
    // A process that copies the incumbent's command for every seq onto source 2's board:
    // a bump of 0 and every cycle valid.
    let rogue = Rogue::start("copy", &inst, 2);
    let handover = |extra: &[&str]| {
        let mut cmd = binary("torqueloop");
        cmd.args([
            "handover",
            "--json",
            "--instance",
            &inst,
            "--to-source",
            "2",
        ])
        .args(extra);
        run(&mut cmd)
    };
    // Without naming the process: refused.
    let out = handover(&[]);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("give the standby's pid"), "{text}");
    // Not as the instance owner (another key): refused.
    let bogus = dir.join("bogus.key");
    torqueloop_proto::bind::RunKey::generate()
        .unwrap()
        .write_new(&bogus)
        .unwrap();
    let pid = rogue.pid().to_string();
    let out = handover(&["--pid", &pid, "--key-file", bogus.to_str().unwrap()]);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("owner token"), "{text}");
    // As the owner, naming the copier: it wrote no board of the run, so nothing proves it.
    let out = handover(&["--pid", &pid]);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("valid commands for 0 of the 200"), "{text}");
    // A real standby, given the run's key by the owner and named: accepted.
    let key = torqueloop_rt::process::InstanceLock::key_path(&inst);
    let mut args = process_args("paper-spd.toml", &inst, &[]);
    args.extend(
        [
            "--standby",
            "--source-id",
            "2",
            "--key-file",
            key.to_str().unwrap(),
            "--board",
            "0",
        ]
        .map(String::from),
    );
    let mut standby = spawn_quiet(CONTROLLER, &args, &dir.join("standby.log"));
    guard.0.push(standby.id());
    std::thread::sleep(Duration::from_millis(1500));
    let out = handover(&["--pid", &standby.id().to_string(), "--window-cycles", "800"]);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    let h = json(&out);
    assert!(h["bump"][0].as_f64().unwrap() < 1e-3, "{h}");
    let status = wait_with_timeout(&mut launch, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(launch.stderr.as_mut().unwrap(), &mut err).unwrap();
    torqueloop_rt::signal_process(standby.id(), false).unwrap();
    let _ = wait_with_timeout(&mut standby, Duration::from_secs(10));
    let sent = rogue.stop();
    assert!(sent > 100, "the copier wrote {sent} commands");
    assert!(status.success(), "{err}");
    let plant = read_json_file(&dir.join("plant.json"));
    // One handover, to the named standby; the fallbacks (a realtime run on a small host misses
    // deadlines) go between the launched controller and that standby only.
    let events = plant["handovers"].as_array().unwrap();
    let accepted: Vec<_> = events
        .iter()
        .filter(|h| h["kind"] == "handover" && h["refused"].is_null())
        .collect();
    assert_eq!(accepted.len(), 1, "{events:?}");
    for e in events.iter().filter(|h| h["kind"] == "fallback") {
        assert!(
            [1, 2].contains(&e["to_source"].as_u64().unwrap()),
            "a fallback went elsewhere: {e}"
        );
    }
    // The copier's board was never read: nothing of it was refused or applied.
    assert_eq!(plant["unbound_commands"], 0, "{plant}");
    assert_eq!(accepted[0]["to_source"], 2);
    cleanup(&inst, &dir);
}

#[test]
fn a_run_whose_controller_cannot_start_never_starts_the_loop_and_names_the_holder() {
    let inst = instance("block");
    let dir = temp_dir("ca-block");
    // A controller of source 1 left running from an earlier session (started by hand).
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=60"]);
    let mut leftover = spawn_quiet(CONTROLLER, &common, &dir.join("leftover.log"));
    let _guard = KillOnDrop(vec![leftover.id()]);
    std::thread::sleep(Duration::from_millis(500));
    let out_dir = dir.join("run");
    let out = run(&mut launcher(
        &inst,
        &out_dir,
        &["--mode", "lockstep", "--max-restarts", "1"],
    ));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("the loop was not started"), "{err}");
    assert!(
        err.contains(&format!("pid {}", leftover.id())),
        "the holder is named: {err}"
    );
    assert!(
        !out_dir.join("plant.json").exists(),
        "the plant ran no cycle"
    );
    assert!(torqueloop_system_tests::alive(leftover.id()));
    torqueloop_rt::signal_process(leftover.id(), false).unwrap();
    let _ = wait_with_timeout(&mut leftover, Duration::from_secs(10));
    cleanup(&inst, &dir);
}

#[test]
fn a_hand_started_plant_binds_to_a_key_file_or_an_expected_pid() {
    let inst = instance("hand");
    let dir = temp_dir("ca-hand");
    let key = dir.join("run.key");
    torqueloop_proto::bind::RunKey::generate()
        .unwrap()
        .write_new(&key)
        .unwrap();
    let rogue = Rogue::start("squat", &inst, 1);
    let common = process_args("paper-spd.toml", &inst, &["plant.mode=lockstep"]);
    let with_key = |mut a: Vec<String>| {
        a.extend(["--key-file".to_string(), key.display().to_string()]);
        a
    };
    let mut ctl = spawn_quiet(CONTROLLER, &with_key(common.clone()), &dir.join("c.log"));
    let mut plant_args = with_key(common.clone());
    plant_args.extend(["--out".to_string(), dir.display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _guard = KillOnDrop(vec![ctl.id(), plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    let log = std::fs::read_to_string(dir.join("p.log")).unwrap_or_default();
    assert!(status.success(), "{log}");
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(
        closed_loop_figures(&p),
        sim_figures("paper-spd.toml", &[]),
        "{log}"
    );
    assert_eq!(
        named(&p, rogue.pid()),
        vec![format!("torqueloop/{inst}/command/1")]
    );
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    drop(rogue);

    // --expect-controller with a pid that is not the controller's: the loop never starts, and
    // the writer it found is named.
    let inst = instance("hand2");
    let common = process_args(
        "paper-spd.toml",
        &inst,
        &["plant.mode=lockstep", "ipc.startup_timeout_s=2"],
    );
    let mut ctl = spawn_quiet(CONTROLLER, &common, &dir.join("c2.log"));
    let mut plant_args = common.clone();
    plant_args.extend(["--expect-controller", "1"].map(String::from));
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p2.log"));
    let _guard2 = KillOnDrop(vec![ctl.id(), plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(30));
    let log = std::fs::read_to_string(dir.join("p2.log")).unwrap_or_default();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!(
            "torqueloop-controller/source-1 (pid {})",
            ctl.id()
        )),
        "{log}"
    );
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    torqueloop_proto::ipc::remove_dead_nodes(&instance("hand"));
    cleanup(&inst, &dir);
}

#[test]
fn every_file_of_a_run_is_the_owners_only_whatever_the_umask() {
    let inst = instance("files");
    let dir = temp_dir("ca-files");
    let out = run(Command::new("sh").arg("-c").arg(format!(
        "umask 000; exec '{}' run --json --quiet --mode lockstep --duration 1 --set ipc.instance={inst} --out '{}'",
        torqueloop_system_tests::bin_dir().join("torqueloop").display(),
        dir.display()
    )));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut seen = 0;
    let mut stack = vec![dir.clone()];
    while let Some(d) = stack.pop() {
        let mode = std::fs::metadata(&d).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700, "{}", d.display());
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let meta = e.metadata().unwrap();
            if meta.is_dir() {
                stack.push(e.path());
            } else {
                let mode = meta.permissions().mode() & 0o777;
                assert_eq!(mode & 0o077, 0, "{} is {mode:o}", e.path().display());
                seen += 1;
            }
        }
    }
    for f in [
        "config.toml",
        "run.mcap",
        "trajectory.csv",
        "plant.json",
        "report.json",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    assert!(seen >= 8, "{seen} files");
    // Another user cannot read them (root only: CI runs as root).
    if torqueloop_proto::access::euid() == 0 {
        let other = Command::new("setpriv")
            .args([
                "--reuid",
                "65534",
                "--regid",
                "65534",
                "--clear-groups",
                "cat",
            ])
            .arg(dir.join("config.toml"))
            .output()
            .unwrap();
        assert!(!other.status.success());
        assert!(
            String::from_utf8_lossy(&other.stderr).contains("Permission denied"),
            "{}",
            String::from_utf8_lossy(&other.stderr)
        );
    }
    cleanup(&inst, &dir);
}

#[test]
fn the_supervisors_live_line_names_a_process_it_does_not_apply() {
    let inst = instance("live");
    let dir = temp_dir("ca-live");
    let rogue = Rogue::start("squat", &inst, 1);
    // Realtime with the live line on (no --quiet): one line a second on stdout.
    let out = run(binary("torqueloop")
        .args(["run", "--mode", "realtime", "--duration", "2.5"])
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&dir));
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pid = rogue.pid();
    drop(rogue);
    let named =
        format!("NOT APPLIED (not bound): torqueloop/{inst}/command/1 by rogue (pid {pid})");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("T+") && l.contains(&named)),
        "the live line names it:\n{stdout}"
    );
    // And so does the text report.
    assert!(
        stdout.contains(&format!(
            "not applied:    torqueloop/{inst}/command/1 written by rogue (pid {pid})"
        )),
        "{stdout}"
    );
    cleanup(&inst, &dir);
}
