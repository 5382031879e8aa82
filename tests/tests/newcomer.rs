//! A newcomer's first hour and an RT host's first week (the README's promises): the tests'
//! Python environment made from nothing, a report that tells the truth after swaps and with an
//! external controller, RT settings that are checked and shown, and nothing left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use torqueloop_system_tests::{
    binary, config, instance, json, output_text as text, process_args, python, read_json_file, run,
    spawn_external_run, spawn_quiet, temp_dir, wait_with_timeout, workspace_root,
};

/// The instance's files in /dev/shm (iceoryx2 names them `tl_<instance>_<hash>_…`).
fn shm_files(inst: &str) -> Vec<PathBuf> {
    let prefix = format!("tl_{inst}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// Every path under `dir`.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
    {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}

#[test]
fn the_test_set_up_makes_its_python_environment_from_a_bare_python() {
    let dir = temp_dir("bare-python");
    // A Python with nothing installed first on PATH: what a fresh machine has.
    let bare = dir.join("bare");
    let made = Command::new("python3")
        .args(["-m", "venv", "--without-pip"])
        .arg(&bare)
        .output()
        .expect("python3 starts");
    assert!(made.status.success(), "{}", text(&made));
    let probe = Command::new(bare.join("bin/python"))
        .args(["-c", "import mcap"])
        .output()
        .unwrap();
    assert!(!probe.status.success(), "the bare Python already has mcap");
    let path = format!(
        "{}:{}",
        bare.join("bin").display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let env = dir.join("pyenv");
    let out = Command::new(workspace_root().join("tests/python-env.sh"))
        .env("PATH", &path)
        .env("TORQUELOOP_PYENV", &env)
        .env_remove("TORQUELOOP_BASE_PYTHON")
        .env_remove("NEXTEST_ENV")
        .output()
        .unwrap();
    assert!(out.status.success(), "python-env.sh: {}", text(&out));
    let interpreter = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    assert_eq!(interpreter, env.join("bin/python"));
    let readers = Command::new(&interpreter)
        .args([
            "-c",
            "import mcap, mcap_protobuf, google.protobuf, hdrh, websocket, iceoryx2, zstandard, lz4, zenoh, pinocchio, sys; print(sys.prefix)",
        ])
        .output()
        .unwrap();
    assert!(readers.status.success(), "{}", text(&readers));
    assert_eq!(
        Path::new(String::from_utf8_lossy(&readers.stdout).trim()),
        env,
        "the readers come from the environment under the target directory"
    );
    // A second call is a check of the stamp, not a new install.
    let again = Command::new(workspace_root().join("tests/python-env.sh"))
        .env("PATH", &path)
        .env("TORQUELOOP_PYENV", &env)
        .output()
        .unwrap();
    assert!(again.status.success());
    assert!(
        !String::from_utf8_lossy(&again.stderr).contains("making"),
        "{}",
        text(&again)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_clean_stop_leaves_no_file_of_the_instance_and_no_scratch_directory() {
    let inst = instance("clean");
    let tmp = temp_dir("scratch");
    let out = run(binary("torqueloop")
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--json",
            "--config",
        ])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")])
        .env("TMPDIR", &tmp));
    assert!(out.status.success(), "{}", text(&out));
    let report = json(&out);
    assert_eq!(report["out_dir"], serde_json::Value::Null);
    let scratch = report["scratch_removed"].as_str().expect("scratch_removed");
    assert!(
        scratch.starts_with(tmp.to_str().unwrap()),
        "{scratch} is not under TMPDIR"
    );
    assert!(!Path::new(scratch).exists(), "{scratch} was left");
    // Only the (empty) directory of the instance locks stays.
    let left: Vec<_> = walk(&tmp).into_iter().filter(|p| !p.is_dir()).collect();
    assert!(left.is_empty(), "left in TMPDIR: {left:?}");
    assert!(
        shm_files(&inst).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(&inst)
    );
    // --keep keeps the scratch directory, and says where.
    let out = run(binary("torqueloop")
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "0.2",
            "--json",
            "--keep",
            "--config",
        ])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")])
        .env("TMPDIR", &tmp));
    assert!(out.status.success(), "{}", text(&out));
    let kept = json(&out)["out_dir"].as_str().expect("out_dir").to_owned();
    assert!(Path::new(&kept).join("report.json").is_file());
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A plant on `inst`, logging into `dir/plant.log`, once its node is up: it has set up its loop
/// thread and waits for a controller.
fn plant_waiting_for_a_controller(inst: &str, dir: &Path) -> std::process::Child {
    let log = dir.join("plant.log");
    let plant = spawn_quiet(
        "torqueloop-plant",
        &process_args("paper-spd.toml", inst, &["ipc.startup_timeout_s=30"]),
        &log,
    );
    let mut waited = 0;
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("plant: prefault")
        && waited < 400
    {
        std::thread::sleep(Duration::from_millis(50));
        waited += 1;
    }
    plant
}

#[test]
fn a_plant_killed_between_creating_and_sizing_a_segment_does_not_hang_the_next_clean() {
    // iceoryx2 0.10 retries opening a zero-size segment without end; a process killed right
    // after creating one leaves exactly that. Made here by hand from a plant killed later.
    let inst = instance("zeroseg");
    let dir = temp_dir("zeroseg");
    let mut plant = plant_waiting_for_a_controller(&inst, &dir);
    plant.kill().unwrap();
    plant.wait().unwrap();
    let segment = shm_files(&inst)
        .into_iter()
        .find(|p| p.extension().is_some_and(|e| e == "dynamic"))
        .expect("the plant made a service's dynamic segment");
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&segment)
        .unwrap();
    file.set_len(0).unwrap();
    // As iceoryx2 leaves a segment it has not finished: write-only, and a while ago.
    file.set_modified(std::time::SystemTime::now() - Duration::from_secs(30))
        .unwrap();
    drop(file);
    std::fs::set_permissions(
        &segment,
        std::os::unix::fs::PermissionsExt::from_mode(0o200),
    )
    .unwrap();
    let mut clean = binary("torqueloop")
        .args(["clean", &inst])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut clean, Duration::from_secs(60));
    assert!(status.success(), "clean failed");
    assert!(shm_files(&inst).is_empty(), "left: {:?}", shm_files(&inst));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn torqueloop_clean_removes_what_a_killed_plant_left_and_refuses_while_it_runs() {
    let inst = instance("kill9");
    let dir = temp_dir("kill9");
    let mut plant = plant_waiting_for_a_controller(&inst, &dir);
    assert!(
        !shm_files(&inst).is_empty(),
        "the plant made no iceoryx2 file"
    );
    let busy = run(binary("torqueloop").args(["clean", &inst]));
    assert!(
        !busy.status.success(),
        "clean went ahead while the plant ran"
    );
    assert!(
        text(&busy).contains("is in use by torqueloop-plant"),
        "{}",
        text(&busy)
    );
    assert!(
        !shm_files(&inst).is_empty(),
        "clean removed files of a running instance"
    );
    plant.kill().unwrap();
    plant.wait().unwrap();
    assert!(
        !shm_files(&inst).is_empty(),
        "nothing to clean after kill -9"
    );
    let out = run(binary("torqueloop").args(["clean", &inst]));
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("removed"), "{}", text(&out));
    assert!(shm_files(&inst).is_empty(), "left: {:?}", shm_files(&inst));
    // --stale finds instances by their files, and bad names are refused.
    let stale = run(binary("torqueloop").args(["clean", "--stale"]));
    assert!(stale.status.success(), "{}", text(&stale));
    let bad = run(binary("torqueloop").args(["clean", "../etc"]));
    assert!(!bad.status.success());
    assert!(
        text(&bad).contains("not an instance name"),
        "{}",
        text(&bad)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_report_names_the_law_that_ended_the_run_every_law_change_and_each_sources_commands() {
    let dir = temp_dir("truth");
    let inst = instance("truth");
    let cfg = dir.join("swaps.toml");
    let schedule =
        "\n[[swap]]\nat_s = 1.0\nvariant = \"spdhc\"\n[[swap]]\nat_s = 2.0\nvariant = \"spsd\"\n";
    std::fs::write(
        &cfg,
        std::fs::read_to_string(config("paper-spd.toml")).unwrap() + schedule,
    )
    .unwrap();
    let out_dir = dir.join("run");
    let out = run(binary("torqueloop")
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "3",
            "--json",
            "--config",
        ])
        .arg(&cfg)
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(&out_dir));
    assert!(out.status.success(), "{}", text(&out));
    let report = json(&out);
    assert_eq!(report["variant"], "spsd", "the law that ended the run");
    assert_eq!(report["configured_variant"], "spd");
    let changes: Vec<(u64, String)> = report["law_changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["seq"].as_u64().unwrap(),
                c["to"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert_eq!(
        changes,
        [
            (0, "spd".into()),
            (400, "spdhc".into()),
            (800, "spsd".into())
        ]
    );
    assert_eq!(report["sources"][0]["source"], 1);
    assert_eq!(report["sources"][0]["applied"], 1200);
    assert_eq!(report["sources"][0]["refused"], 0);
    assert_eq!(report["external_sources"], serde_json::json!([]));
    // `report DIR` tells the same, in text too.
    let again = run(binary("torqueloop").arg("report").arg(&out_dir));
    assert!(again.status.success(), "{}", text(&again));
    let t = text(&again);
    for want in [
        "variant:        adaptive SP-SD+ (spsd)",
        "configured law: spd",
        "law change:     seq 400: spd → spdhc (source 1)",
        "law change:     seq 800: spdhc → spsd (source 1)",
        "source 1        applied 1200, refused 0 (spsd)",
    ] {
        assert!(t.contains(want), "`{want}` missing from:\n{t}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_external_controller_drives_a_launched_plant_and_the_report_and_replay_say_external() {
    let dir = temp_dir("external");
    let inst = instance("ext");
    let out_dir = dir.join("run");
    let mut launcher = spawn_external_run(&inst, "lockstep", 3, &out_dir);
    let example = workspace_root().join("clients/python/examples/pd_controller.py");
    let client = python()
        .env("PYTHONPATH", workspace_root().join("clients/python/src"))
        .arg(example)
        .args(["--instance", &inst, "--json"])
        .output()
        .unwrap();
    assert!(
        client.status.success(),
        "pd_controller.py: {}",
        text(&client)
    );
    wait_with_timeout(&mut launcher, Duration::from_secs(60));
    let out = launcher.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let report = json(&out);
    assert_eq!(report["variant"], "external");
    assert_eq!(report["external_sources"], serde_json::json!([1]));
    assert_eq!(report["sources"][0]["applied"], 1200);
    assert!(
        report["rms_error"].as_f64().is_some_and(|e| e < 0.005),
        "{}",
        report["rms_error"]
    );
    // Nothing to replay the law of; a what-if with a torqueloop law still works.
    let replay = run(binary("torqueloop").arg("replay").arg(&out_dir));
    assert_eq!(replay.status.code(), Some(2), "{}", text(&replay));
    assert!(
        text(&replay).contains("driven by an external controller"),
        "{}",
        text(&replay)
    );
    let what_if = run(binary("torqueloop")
        .arg("replay")
        .arg(&out_dir)
        .args(["--variant", "spd"]));
    assert!(what_if.status.success(), "{}", text(&what_if));
    let shown = run(binary("torqueloop").arg("report").arg(&out_dir));
    assert!(
        text(&shown).contains("external: a law outside torqueloop"),
        "{}",
        text(&shown)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_core_that_does_not_exist_is_an_error_and_rt_shows_what_was_granted() {
    let inst = instance("rt");
    let out = run(binary("torqueloop")
        .args(["run", "--mode", "lockstep", "--duration", "0.2", "--config"])
        .arg(config("paper-spd.toml"))
        .args([
            "--set",
            &format!("ipc.instance={inst}"),
            "--set",
            "rt.plant_core=999",
        ]));
    assert!(!out.status.success(), "ran with core 999");
    assert!(
        text(&out).contains("rt.plant_core = 999 does not exist on this host"),
        "{}",
        text(&out)
    );
    // check-rt gives the missing core one verdict.
    let check = run(binary("torqueloop")
        .args(["check-rt", "--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", "rt.plant_core=999"]));
    let t = text(&check);
    assert!(t.contains("FAIL cores"), "{t}");
    assert!(!t.contains("OK   cores"), "FAIL and OK for the cores:\n{t}");

    // --rt picks the cores from the host; each process's grants are in the report.
    let dir = temp_dir("rt");
    let out = run(binary("torqueloop")
        .args([
            "run",
            "--rt",
            "--mode",
            "lockstep",
            "--duration",
            "0.2",
            "--out",
        ])
        .arg(&dir)
        .args(["--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")]));
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains("torqueloop: --rt: plant on core"), "{t}");
    for process in ["plant", "controller", "supervisor"] {
        assert!(
            t.contains(&format!("rt {process}")),
            "no grants line of the {process}:\n{t}"
        );
    }
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("plant_priority = 80"), "{cfg}");
    let report = read_json_file(&dir.join("report.json"));
    let items = report["rt"]["plant"]["items"]
        .as_array()
        .expect("plant rt items");
    let whats: Vec<&str> = items.iter().map(|i| i["what"].as_str().unwrap()).collect();
    assert!(
        whats.contains(&"pin") && whats.contains(&"sched_fifo") && whats.contains(&"mlockall"),
        "{whats:?}"
    );
    for i in items {
        assert!(
            i["granted"] == true || !i["detail"].as_str().unwrap().is_empty(),
            "a refusal without its reason: {i}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fixture for the test below (run only by it): a plant started by hand and killed with
/// SIGKILL, leaving its instance's /dev/shm files and its temporary directory behind.
#[test]
#[ignore = "a fixture: run by the_test_processes_remove_what_they_made_even_what_a_killed_process_left"]
fn fixture_a_plant_killed_by_hand() {
    let inst = instance("fixture");
    let dir = temp_dir("fixture");
    let mut args = process_args("paper-spd.toml", &inst, &["plant.mode=lockstep"]);
    args.extend(["--out".into(), dir.display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &args, &dir.join("plant.log"));
    // The plant makes its services, then waits for a controller: kill it there.
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while shm_files(&inst).len() < 3 {
        assert!(
            std::time::Instant::now() < until,
            "the plant made no services"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    plant.kill().unwrap();
    plant.wait().unwrap();
    assert!(!shm_files(&inst).is_empty());
}

/// What a test process of the suite left: its /dev/shm files, its files in iceoryx2's
/// directories, and its temporary directories.
fn left_by(pid: u32) -> Vec<PathBuf> {
    let inst_prefix = format!("tl_t{pid}");
    let dir_suffix = format!("-{pid}");
    let ours = |p: &PathBuf| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .and_then(|n| n.strip_prefix(&inst_prefix).map(str::to_owned))
            .is_some_and(|rest| !rest.starts_with(|c: char| c.is_ascii_digit()))
    };
    let mut iceoryx2 = walk(Path::new("/tmp/iceoryx2"));
    iceoryx2.retain(|p| ours(p));
    let shm = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| ours(&e.path()));
    let tmp = std::fs::read_dir(std::env::temp_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with("torqueloop-test-") && name.ends_with(&dir_suffix)
        });
    shm.chain(tmp).map(|e| e.path()).chain(iceoryx2).collect()
}

#[test]
fn the_test_processes_remove_what_they_made_even_what_a_killed_process_left() {
    let run_fixture = |keep: bool| {
        let mut cmd = Command::new(std::env::current_exe().unwrap());
        cmd.args(["--ignored", "--exact", "fixture_a_plant_killed_by_hand"])
            .env_remove(torqueloop_system_tests::KEEP_TEST_FILES)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if keep {
            cmd.env(torqueloop_system_tests::KEEP_TEST_FILES, "1");
        }
        let child = cmd.spawn().unwrap();
        let pid = child.id();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "the fixture failed: {}", text(&out));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("1 passed"),
            "the fixture did not run: {}",
            text(&out)
        );
        pid
    };
    // Kept: the fixture does leave files (so the check below can fail) ...
    let pid = run_fixture(true);
    let left = left_by(pid);
    assert!(
        left.iter().any(|p| p.starts_with("/dev/shm"))
            && left.iter().any(|p| p.starts_with("/tmp/iceoryx2"))
            && left.iter().any(|p| p.is_dir()),
        "the fixture left nothing to remove: {left:?}"
    );
    let inst = format!("t{pid}fixture");
    let cleaned = run(binary("torqueloop").args(["clean", &inst]));
    assert!(cleaned.status.success(), "{}", text(&cleaned));
    for p in left.iter().filter(|p| p.is_dir()) {
        std::fs::remove_dir_all(p).unwrap();
    }
    assert_eq!(left_by(pid), Vec::<PathBuf>::new());
    // ... and by default the test process removes them as it exits.
    let pid = run_fixture(false);
    assert_eq!(
        left_by(pid),
        Vec::<PathBuf>::new(),
        "the test process left these"
    );
}

#[test]
fn the_top_level_help_lists_every_command_and_claims_no_partial_list() {
    let out = run(binary("torqueloop").arg("--help"));
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let listed: Vec<&str> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    for command in [
        "sim",
        "run",
        "report",
        "plot",
        "check-rt",
        "switch",
        "handover",
        "replay",
        "clean",
        "completions",
        "man",
        "fleet",
        "watch",
    ] {
        assert!(
            listed.contains(&command),
            "{command} missing from --help: {help}"
        );
        // Each one answers its own --help.
        let sub = run(binary("torqueloop").args([command, "--help"]));
        assert!(sub.status.success(), "{command} --help: {}", text(&sub));
    }
    let about = help.lines().next().unwrap();
    assert!(
        !about.contains("sim, run, report, plot, check-rt"),
        "{about}"
    );
}

#[test]
fn replay_write_without_a_file_name_writes_beside_the_recording() {
    // As docs/recordings.md writes it: `--write` last, no FILE.
    let dir = torqueloop_system_tests::lockstep_run("replay-write", 0.5, &[]);
    let out = run(binary("torqueloop").arg("replay").arg(&dir).args([
        "--variant",
        "spsd",
        "--set",
        "controller.kd=[30.0,1.5]",
        "--write",
    ]));
    assert!(out.status.success(), "{}", text(&out));
    let written = dir.join("run.replay.mcap");
    assert!(written.is_file(), "{}", text(&out));
    assert!(text(&out).contains(&format!("written to {}", written.display())));
}

#[test]
fn a_reader_that_goes_away_ends_the_command_quietly_not_with_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    let mut child = binary("torqueloop")
        .args(["sim", "--json", "--config"])
        .arg(config("paper-spd.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader (like `head -c 0`) closes at once.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        out.status.success() || out.status.signal() == Some(13),
        "{:?}: {stderr}",
        out.status
    );
}
