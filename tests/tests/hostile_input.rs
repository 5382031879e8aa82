//! Input a hostile or careless user gives: requests whose seq or window no run reaches, and
//! command-line values that are not numbers a run can use. Each is refused with the limit named,
//! nothing hangs, and the processes still stop on SIGINT within a second.

use std::path::Path;
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};
use torqueloop_system_tests::{
    binary, json, process_args, run, spawn_quiet, temp_dir, wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

fn log(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

/// Runs a request subcommand of `torqueloop`, failing (not hanging) if it takes longer than
/// `limit`: a request the old code accepted waited for days.
fn request(inst: &str, args: &[&str], limit: Duration) -> Output {
    let child = binary("torqueloop")
        .args(args)
        .args(["--json", "--instance", inst, "--timeout-s", "10"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop starts");
    finish(child, limit, &args.join(" "))
}

fn finish(mut child: Child, limit: Duration, what: &str) -> Output {
    let until = Instant::now() + limit;
    while child.try_wait().expect("child status").is_none() {
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("`torqueloop {what}` got no answer within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// Sends SIGINT to `child` and returns how long it took to exit (at most `limit`; panics past).
fn interrupt(child: &mut Child, limit: Duration) -> Duration {
    let sent = Instant::now();
    torqueloop_rt::signal_process(child.id(), true).unwrap();
    let _ = wait_with_timeout(child, limit);
    sent.elapsed()
}

fn refusal(out: &Output) -> String {
    assert_eq!(
        out.status.code(),
        Some(3),
        "refused requests exit 3:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    json(out)["refused"]
        .as_str()
        .expect("a refusal says why")
        .to_owned()
}

#[test]
fn unreachable_seqs_and_windows_are_refused_and_sigint_still_stops_plant_and_controller() {
    let inst = instance("hos");
    let dir = temp_dir("hostile-requests");
    // Realtime: the far-ahead requests below stay pending while the processes are stopped.
    let common = process_args(
        "paper-spd.toml",
        &inst,
        &["loop.duration_s=60", "plant.mode=realtime"],
    );
    let mut controller = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut plant = spawn_quiet("torqueloop-plant", &common, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![controller.id(), plant.id()]);
    let logs = || {
        format!(
            "plant:\n{}\ncontroller:\n{}",
            log(&dir, "p.log"),
            log(&dir, "c.log")
        )
    };

    // A window of 2^32 − 1 cycles (124 days) and a swap at seq 2^64 − 2: refused at once, the
    // limit named.
    let window = request(
        &inst,
        &[
            "handover",
            "--to-source",
            "98",
            "--window-cycles",
            "4294967295",
        ],
        Duration::from_secs(20),
    );
    let why = refusal(&window);
    assert!(
        why.contains("window_cycles 4294967295") && why.contains("limit of 24000 cycles"),
        "{why}\n{}",
        logs()
    );
    let at = request(
        &inst,
        &[
            "switch",
            "--variant",
            "spdhc",
            "--at-seq",
            "18446744073709551614",
        ],
        Duration::from_secs(20),
    );
    let why = refusal(&at);
    assert!(
        why.contains("at_seq 18446744073709551614") && why.contains("limit is 1440000 cycles"),
        "{why}\n{}",
        logs()
    );
    let blend = request(
        &inst,
        &[
            "switch",
            "--variant",
            "spdhc",
            "--blend-cycles",
            "4294967295",
        ],
        Duration::from_secs(20),
    );
    assert!(refusal(&blend).contains("limit of 100000 cycles"));

    // The controller still answers a valid swap.
    let valid = request(
        &inst,
        &["switch", "--variant", "spdhc"],
        Duration::from_secs(20),
    );
    assert!(
        valid.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&valid.stderr),
        logs()
    );
    assert_eq!(json(&valid)["accepted"], true);

    // Requests within the limits but far ahead (seq 10^6, 40 minutes away) wait in the plant's
    // and the controller's request threads while both are stopped.
    let spawn = |args: &[&str]| {
        binary("torqueloop")
            .args(args)
            .args(["--json", "--instance", &inst, "--timeout-s", "10"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("torqueloop starts")
    };
    let pending_handover = spawn(&["handover", "--to-source", "98", "--at-seq", "1000000"]);
    let pending_switch = spawn(&["switch", "--variant", "spd", "--at-seq", "1000000"]);
    std::thread::sleep(Duration::from_millis(700));

    let plant_stop = interrupt(&mut plant, Duration::from_secs(10));
    let controller_stop = interrupt(&mut controller, Duration::from_secs(10));
    assert!(
        plant_stop < Duration::from_secs(3),
        "plant stopped {plant_stop:?} after SIGINT\n{}",
        logs()
    );
    assert!(
        controller_stop < Duration::from_secs(3),
        "controller stopped {controller_stop:?} after SIGINT\n{}",
        logs()
    );
    // The pending requests end too, without a panic: the swap was waiting in the controller's
    // request thread when it stopped, and says so; the handover says why it was refused (the
    // plant stopping, or a source that never proved itself).
    for (child, what, why) in [
        (pending_handover, "pending handover", ""),
        (
            pending_switch,
            "pending switch",
            "the controller is stopping",
        ),
    ] {
        let out = finish(child, Duration::from_secs(20), what);
        assert!(
            !String::from_utf8_lossy(&out.stderr).contains("panicked"),
            "{what}: {out:?}"
        );
        assert!(refusal(&out).contains(why), "{what}: {out:?}");
    }
    for name in ["p.log", "c.log"] {
        assert!(!log(&dir, name).contains("panicked"), "{}", logs());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `torqueloop ARGS`: exits 2 with a one-line error naming `expect`, and no panic.
fn assert_usage_error(args: &[&str], expect: &[&str]) {
    let out = run(binary("torqueloop").args(args));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    for e in expect {
        assert!(
            stderr.contains(e),
            "{args:?}: `{e}` missing from:\n{stderr}"
        );
    }
}

#[test]
fn bad_numbers_on_the_command_line_are_refused_with_the_limit_not_a_panic() {
    let inst = instance("hoc");
    let set_inst = format!("ipc.instance={inst}");
    for d in ["-3", "1e30", "nan"] {
        assert_usage_error(
            &["run", "--set", &set_inst, "--duration", d],
            &[
                "--duration must be ≥ 0 s (0 runs until stopped) and at most 31536000 s",
                &format!("got {}", if d == "nan" { "NaN" } else { d }),
            ],
        );
    }
    for t in ["nan", "1e30", "-1", "0"] {
        assert_usage_error(
            &[
                "switch",
                "--instance",
                &inst,
                "--variant",
                "spd",
                "--timeout-s",
                t,
            ],
            &["--timeout-s must be a number of seconds > 0 and at most 3600"],
        );
        assert_usage_error(
            &[
                "handover",
                "--instance",
                &inst,
                "--to-source",
                "2",
                "--timeout-s",
                t,
            ],
            &["--timeout-s must be a number of seconds > 0 and at most 3600"],
        );
    }
    assert_usage_error(
        &["sim", "--set", "board.hold_periods=4294967295"],
        &[
            "`board.hold_periods` = 4294967295",
            "at most 400",
            "one second",
        ],
    );
    assert_usage_error(
        &[
            "run",
            "--set",
            &set_inst,
            "--set",
            "board.hold_periods=4294967295",
        ],
        &["`board.hold_periods` = 4294967295", "at most 400"],
    );
    assert_usage_error(
        &[
            "switch",
            "--instance",
            &inst,
            "--variant",
            "spd",
            "--at-seq",
            "18446744073709551615",
        ],
        &["--at-seq 18446744073709551615 is reserved"],
    );
    assert_usage_error(
        &["sim", "--set", "loop.duration_s=0"],
        &["run until stopped", "torqueloop run"],
    );
}

/// `replay --write` never destroys the recording it reads: the input itself, a symlink to it,
/// a `..` path to it, a name among its rotated parts, or a family the input would belong to are
/// refused, naming the collision, and the recording stays byte for byte; an accepted output is
/// written beside its name and renamed into place (no partial file left).
#[test]
fn replay_write_never_destroys_the_recording_it_reads() {
    let dir = torqueloop_system_tests::lockstep_run("replay-guard", 0.5, &[]);
    let recording = dir.join("run.mcap");
    let original = std::fs::read(&recording).unwrap();
    std::os::unix::fs::symlink(&recording, dir.join("link.mcap")).unwrap();
    let dotdot = dir.join("../run/run.mcap");
    let cases: [(std::path::PathBuf, &str); 5] = [
        (recording.clone(), "it is (a part of) the recording"),
        (dir.join("link.mcap"), "it is (a part of) the recording"),
        (dotdot, "it is (a part of) the recording"),
        (
            dir.join("run-0001.mcap"),
            "it would be a part of the recording",
        ),
        (
            dir.join("run-0042.mcap"),
            "it would be a part of the recording",
        ),
    ];
    for (out, why) in &cases {
        let refused = run(binary("torqueloop")
            .arg("replay")
            .arg(&dir)
            .arg("--write")
            .arg(out));
        let text = String::from_utf8_lossy(&refused.stderr).into_owned();
        assert_eq!(refused.status.code(), Some(2), "{out:?}: {text}");
        assert!(
            text.contains(why) && text.contains("refusing to write"),
            "{out:?}: {text}"
        );
        assert_eq!(
            std::fs::read(&recording).unwrap(),
            original,
            "{out:?} changed the recording"
        );
        assert!(!dir.join("run-0001.mcap").exists() && !dir.join("run-0042.mcap").exists());
    }
    // Replaying a later part under the first part's name would rotate over it.
    std::fs::copy(&recording, dir.join("x-0001.mcap")).unwrap();
    let refused = run(binary("torqueloop")
        .arg("replay")
        .arg(dir.join("x-0001.mcap"))
        .arg("--write")
        .arg(dir.join("x.mcap")));
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("would rotate over"));
    // Beside it: written, and nothing half-written left.
    let ok = run(binary("torqueloop")
        .arg("replay")
        .arg(&dir)
        .arg("--write")
        .arg(dir.join("beside.mcap")));
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(dir.join("beside.mcap").is_file());
    let partial: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .collect();
    assert!(partial.is_empty(), "{partial:?}");
    assert_eq!(std::fs::read(&recording).unwrap(), original);
}

/// Plots and reports take any numbers a damaged or absurd run left — 1e308, −1.7e307, ∞ in
/// trajectory.csv — drawing what is drawable and saying what was skipped or clamped, never
/// hanging; a config that is not one (`/dev/zero`) is refused at a size bound, and an initial
/// state no arm has (q0 = 1e308) at validation, before any loop.
#[test]
fn plots_reports_and_configs_take_any_numbers_and_never_hang() {
    let dir = torqueloop_system_tests::lockstep_run("plot-numbers", 0.5, &[]);
    let path = dir.join("trajectory.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let header: Vec<String> = lines[0].split(',').map(str::to_owned).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (name, value, row) in [
        ("e1", "1e308", 10),
        ("u1", "inf", 20),
        ("e2", "-1.7e307", 30),
    ] {
        let mut cells: Vec<String> = lines[row].split(',').map(str::to_owned).collect();
        cells[col(name)] = value.to_owned();
        lines[row] = cells.join(",");
    }
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    for png in ["position_errors.png", "control_signals.png"] {
        let _ = std::fs::remove_file(dir.join(png));
    }
    let spawn = |args: &[&str]| {
        binary("torqueloop")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let d = dir.display().to_string();
    let plotted = finish(spawn(&["plot", &d]), Duration::from_secs(30), "plot");
    let said = String::from_utf8_lossy(&plotted.stderr).into_owned();
    assert!(plotted.status.success(), "{said}");
    assert!(dir.join("position_errors.png").is_file() && dir.join("control_signals.png").is_file());
    assert!(
        said.contains("position_errors.png joint 1: 0 points skipped (not finite), 1 clamped")
            && said.contains("control_signals.png joint 1: 1 points skipped (not finite)"),
        "{said}"
    );
    let report = finish(
        spawn(&["report", &d, "--json"]),
        Duration::from_secs(30),
        "report",
    );
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );

    let zero = finish(
        spawn(&["sim", "--config", "/dev/zero"]),
        Duration::from_secs(10),
        "sim --config /dev/zero",
    );
    let said = String::from_utf8_lossy(&zero.stderr).into_owned();
    assert_eq!(zero.status.code(), Some(2), "{said}");
    assert!(said.contains("/dev/zero: larger than 1024 KiB"), "{said}");
    let absurd = finish(
        spawn(&["run", "--duration", "1", "--set", "arm.q0=[1e308, 0.0]"]),
        Duration::from_secs(10),
        "run with q0 = 1e308",
    );
    let said = String::from_utf8_lossy(&absurd.stderr).into_owned();
    assert_eq!(absurd.status.code(), Some(2), "{said}");
    assert!(
        said.contains("`arm.q0`") && said.contains("within ±1000 rad"),
        "{said}"
    );
}

/// A recording cut short by a kill replays up to the cut and succeeds; one flipped bit in the
/// middle is damage: the replay says DAMAGED, where, and exits 2, since what came after it was
/// not replayed (it once said "bit for bit … a killed run" and exited 0).
#[test]
fn a_damaged_recording_is_told_from_a_killed_run_and_fails_the_replay() {
    let dir = torqueloop_system_tests::lockstep_run("replay-damage", 3.0, &["record.chunk_kib=16"]);
    let recording = dir.join("run.mcap");
    let bytes = std::fs::read(&recording).unwrap();
    let replay = || run(binary("torqueloop").arg("replay").arg(&recording));
    let whole = replay();
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );

    std::fs::write(&recording, &bytes[..bytes.len() * 7 / 10]).unwrap();
    let cut = replay();
    let said = String::from_utf8_lossy(&cut.stdout).into_owned();
    assert!(cut.status.success(), "{said}");
    assert!(
        said.contains("a killed run") && !said.contains("DAMAGED"),
        "{said}"
    );

    // One bit in each chunk's data past the first few (a replay passes over the chunks of
    // topics it does not read, unchecked: flipping one in each reaches those it reads).
    let mut flipped = bytes.clone();
    let mut i = 8;
    let mut chunk = 0;
    while i + 9 <= bytes.len() - 8 {
        let n = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        if bytes[i] == 0x06 {
            chunk += 1;
            if chunk > 4 && n > 120 {
                flipped[i + 100] ^= 0x04;
            }
        }
        i += 9 + n;
    }
    std::fs::write(&recording, &flipped).unwrap();
    let damaged = replay();
    let said = String::from_utf8_lossy(&damaged.stdout).into_owned();
    assert_eq!(damaged.status.code(), Some(2), "{said}");
    assert!(
        said.contains("the recording is DAMAGED") && said.contains("the record at byte"),
        "{said}"
    );
    std::fs::write(&recording, &bytes).unwrap();
}
