//! Records of a long-running service: written as the run goes, O(1) memory in run length, and
//! a report rebuilt from what a killed process left on disk.

use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};
use torqueloop_system_tests::{
    binary, config, read_json_file, run, spawn_quiet, temp_dir, wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// Data rows of a CSV file (lines after the header that end in a newline).
fn rows(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.matches('\n').count().saturating_sub(1)
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

struct Loop {
    supervisor: Child,
    controller: Child,
    plant: Child,
    _guard: KillOnDrop,
}

/// The arguments of a process that runs `dir/config.toml`: the SPD+ preset on `inst` with
/// `overrides`, written there as `torqueloop run` does (so `torqueloop report DIR` reads it).
fn config_args(dir: &Path, inst: &str, overrides: &[&str]) -> Vec<String> {
    let mut set: Vec<String> = overrides.iter().map(|o| (*o).to_owned()).collect();
    set.push(format!("ipc.instance={inst}"));
    let cfg = torqueloop_config::Config::load(&config("paper-spd.toml"), &set).unwrap();
    let path = dir.join("config.toml");
    std::fs::write(&path, cfg.to_toml().unwrap()).unwrap();
    vec!["--config".into(), path.display().to_string()]
}

/// Supervisor, controller and plant by hand on `inst`, all writing into `dir`.
fn start(dir: &Path, inst: &str, overrides: &[&str]) -> Loop {
    let common = config_args(dir, inst, overrides);
    let out = ["--out".to_string(), dir.display().to_string()];
    let mut sup_args = common.clone();
    sup_args.push("--quiet".into());
    sup_args.extend(out.clone());
    let supervisor = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    let controller = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut plant_args = common.clone();
    plant_args.push("--wait-supervisor".into());
    plant_args.extend(out);
    let plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let guard = KillOnDrop(vec![supervisor.id(), controller.id(), plant.id()]);
    Loop {
        supervisor,
        controller,
        plant,
        _guard: guard,
    }
}

/// Waits until `path` holds at least `n` rows, or `limit` passes; the rows then.
fn wait_rows(path: &Path, n: usize, limit: Duration) -> usize {
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if rows(path) >= n {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    rows(path)
}

fn report(dir: &Path) -> serde_json::Value {
    let out = run(binary("torqueloop").args(["report", "--json"]).arg(dir));
    assert!(
        out.status.success(),
        "report: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("report JSON")
}

#[test]
fn a_killed_plant_leaves_all_but_its_last_second_on_disk_and_the_report_says_it_was_cut_short() {
    let inst = instance("kplant");
    let dir = temp_dir("kill-plant");
    // A realtime run that would last a year: nothing may be sized by the duration.
    let mut l = start(&dir, &inst, &["loop.duration_s=31536000"]);
    let trajectory = dir.join("trajectory.csv");
    // 3 s of loop at 400 Hz; the recorder flushes every second.
    let before = wait_rows(&trajectory, 1200, Duration::from_secs(30));
    assert!(
        before >= 1200,
        "trajectory.csv grows as the run goes ({before} rows); plant log:\n{}",
        std::fs::read_to_string(dir.join("p.log")).unwrap_or_default()
    );
    for (name, pid) in [
        ("plant", l.plant.id()),
        ("supervisor", l.supervisor.id()),
        ("controller", l.controller.id()),
    ] {
        let rss = rss_kib(pid);
        assert!(
            rss > 0 && rss < 200 * 1024,
            "the {name} of a year-long run holds {rss} KiB after 3 s"
        );
    }
    let plant_json = read_json_file(&dir.join("plant.json"));
    assert_eq!(
        plant_json["complete"], false,
        "plant.json is kept current while it runs"
    );
    let seconds_in = plant_json["cycles"].as_u64().unwrap();
    assert!(seconds_in > 0, "{plant_json}");

    let _ = l.plant.kill();
    let killed_at = Instant::now();
    let _ = l.plant.wait();
    // What the plant had run by the kill, less at most the last second (400 rows).
    let supervisor_cycles = wait_rows(&dir.join("cycles.csv"), usize::MAX, Duration::from_secs(2));
    let on_disk = rows(&trajectory);
    assert!(
        on_disk + 400 + 50 >= supervisor_cycles && on_disk >= before,
        "trajectory.csv holds {on_disk} rows, the supervisor saw {supervisor_cycles} cycles"
    );
    assert!(killed_at.elapsed() < Duration::from_secs(10));

    let j = report(&dir);
    assert_eq!(j["cut_short"], true, "{j}");
    assert!(
        j["cut_short_reason"]
            .as_str()
            .is_some_and(|r| r.contains("not complete")),
        "{j}"
    );
    assert_eq!(j["cycles"].as_u64().unwrap() as usize, on_disk);
    assert!(
        j["rms_error"].as_f64().is_some(),
        "figures from the rows: {j}"
    );

    for c in [&mut l.controller, &mut l.supervisor] {
        torqueloop_rt::signal_process(c.id(), false).unwrap();
        let _ = wait_with_timeout(c, Duration::from_secs(10));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_supervisor_leaves_its_rows_and_histograms_and_a_resumed_one_appends_to_them() {
    let inst = instance("ksupres");
    let dir = temp_dir("kill-sup-resume");
    let mut l = start(&dir, &inst, &["loop.duration_s=0"]);
    let cycles = dir.join("cycles.csv");
    let before = wait_rows(&cycles, 800, Duration::from_secs(30));
    assert!(before >= 800, "cycles.csv grows as the run goes ({before})");
    let _ = l.supervisor.kill();
    let _ = l.supervisor.wait();
    let left = rows(&cycles);
    let hlog = std::fs::read_to_string(dir.join("latency/round_trip.hlog")).unwrap();
    let intervals_left = hlog.lines().filter(|l| l.starts_with("Tag=")).count();
    assert!(
        intervals_left >= 1,
        "closed seconds are in the log:\n{hlog}"
    );
    assert_eq!(
        read_json_file(&dir.join("supervisor.json"))["complete"],
        false
    );

    // A restarted supervisor appends: one header, more rows, the interval log goes on.
    let mut args = config_args(&dir, &inst, &["loop.duration_s=0"]);
    args.extend([
        "--quiet".into(),
        "--resume".into(),
        "--out".into(),
        dir.display().to_string(),
    ]);
    let mut again = spawn_quiet("torqueloop-supervisor", &args, &dir.join("s2.log"));
    let _guard = KillOnDrop(vec![again.id()]);
    let after = wait_rows(&cycles, left + 800, Duration::from_secs(30));
    assert!(
        after >= left + 800,
        "the resumed supervisor appends ({left} → {after})"
    );
    torqueloop_rt::signal_process(l.plant.id(), false).unwrap();
    assert!(wait_with_timeout(&mut l.plant, Duration::from_secs(10)).success());
    torqueloop_rt::signal_process(l.controller.id(), false).unwrap();
    let _ = wait_with_timeout(&mut l.controller, Duration::from_secs(10));
    torqueloop_rt::signal_process(again.id(), false).unwrap();
    assert!(wait_with_timeout(&mut again, Duration::from_secs(10)).success());

    let text = std::fs::read_to_string(&cycles).unwrap();
    assert_eq!(text.matches("seq,").count(), 1, "one header");
    let hlog = std::fs::read_to_string(dir.join("latency/round_trip.hlog")).unwrap();
    assert_eq!(hlog.matches("#[StartTime").count(), 1, "{hlog}");
    assert!(hlog.lines().filter(|l| l.starts_with("Tag=")).count() > intervals_left);
    let sup = read_json_file(&dir.join("supervisor.json"));
    assert_eq!(
        (sup["complete"].clone(), sup["resumed"].clone()),
        (true.into(), 1.into())
    );

    // The plant stopped cleanly: the report is whole, and counts the records the supervisor
    // missed while it was down as lost, not as cycles.
    let j = report(&dir);
    assert_eq!(j["cut_short"], false, "{j}");
    let seen = rows(&cycles) as u64;
    let lost = j["records_lost"].as_u64().unwrap();
    assert!(
        lost > 0,
        "the seconds without a supervisor are lost records: {j}"
    );
    assert_eq!(
        seen + lost,
        seq_span(&cycles),
        "rows + lost = the seqs from first to last row"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// last seq − first seq + 1 of a cycles.csv.
fn seq_span(cycles: &Path) -> u64 {
    let text = std::fs::read_to_string(cycles).unwrap();
    let seq = |line: Option<&str>| -> u64 {
        line.and_then(|l| l.split(',').next())
            .and_then(|s| s.parse().ok())
            .unwrap()
    };
    seq(text.lines().last()) - seq(text.lines().nth(1)) + 1
}
