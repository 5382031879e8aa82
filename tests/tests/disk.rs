//! A week on one disk: a full disk never stops the loop nor loses the report — the writers
//! drop and count what the disk refused, the report says how much and when, and writing
//! resumes when space returns (on a small tmpfs of the test's own) — and retention keeps a long
//! run's growing files within `record.keep_mib`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_system_tests::{
    binary, config, instance, json, output_text as text, python, read_json_file, run, temp_dir,
};

/// A tmpfs of `size_mib` mounted for the test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// `None` (and says why) where this user may not mount (not root).
    fn mount(tag: &str, size_mib: u32) -> Option<Self> {
        let dir = temp_dir(tag).join("fs");
        std::fs::create_dir_all(&dir).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size_mib}m,mode=0700")])
            .arg("tmpfs")
            .arg(&dir)
            .output()
            .expect("mount starts");
        if !out.status.success() {
            eprintln!(
                "SKIPPED: cannot mount a tmpfs here ({}); run the tests as root to check a full disk",
                text(&out).trim()
            );
            return None;
        }
        Some(Self(dir))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Fills the file system of `dir` to the last byte; returns the filler file.
fn fill(dir: &Path) -> PathBuf {
    use std::io::Write;
    let path = dir.join("filler");
    let mut f = std::fs::File::create(&path).unwrap();
    let block = vec![0u8; 64 * 1024];
    while f.write_all(&block).is_ok() {}
    let small = [0u8; 512];
    while f.write_all(&small).is_ok() {}
    path
}

/// The parts of `<stem>.<ext>` in `dir` as the docs name them, first to last.
fn parts_of(dir: &Path, stem: &str, ext: &str) -> Vec<PathBuf> {
    (0..)
        .map(|i| match i {
            0 => dir.join(format!("{stem}.{ext}")),
            i => dir.join(format!("{stem}-{i:04}.{ext}")),
        })
        .take_while(|p| p.exists())
        .collect()
}

#[test]
fn a_full_disk_drops_and_counts_writes_the_loop_goes_on_and_writing_resumes_when_space_returns() {
    let Some(fs) = Tmpfs::mount("disk-full", 24) else {
        return;
    };
    let out_dir = fs.0.join("run");
    let inst = instance("full");
    let child = binary("torqueloop")
        .args(["run", "--duration", "10", "--json", "--quiet", "--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")])
        .args(["--set", "record.chunk_kib=16", "--out"])
        .arg(&out_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The disk fills 3 s in and stays full for 3 s.
    std::thread::sleep(Duration::from_secs(3));
    let filler = fill(&fs.0);
    std::thread::sleep(Duration::from_secs(3));
    std::fs::remove_file(&filler).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "a full disk failed the run: {}",
        text(&out)
    );
    let report = json(&out);
    // The loop ran its whole duration and the figures cover it (the plant kept them).
    assert_eq!(report["cycles"], 4000, "{report:#}");
    assert_eq!(report["retention"]["figures_from"], "plant.json");
    let lost = &report["lost_writes"];
    for file in ["trajectory.csv", "cycles.csv", "run.mcap"] {
        let loss = &lost[file];
        let records = loss["records"].as_u64().unwrap_or(0);
        assert!(records > 0, "{file}: nothing counted lost: {lost:#}");
        let (first, last) = (
            loss["first_s"].as_f64().unwrap(),
            loss["last_s"].as_f64().unwrap(),
        );
        // Lost while the disk was full, and resumed well before the end.
        assert!(
            first > 0.5 && last < 9.0,
            "{file}: lost at {first} … {last} s"
        );
        assert!(
            loss["last_error"]
                .as_str()
                .unwrap()
                .contains("No space left on device"),
            "{loss}"
        );
    }
    // The supervisor lived through it (its log on the full disk did not kill it).
    let sup = read_json_file(&out_dir.join("supervisor.json"));
    assert_eq!(sup["complete"], true, "{sup:#}");
    assert!(!sup["lost_writes"]["cycles.csv"].is_null(), "{sup:#}");
    // The rows after the gap are on disk: the report rebuilt from the files says the same.
    let rebuilt = run(binary("torqueloop")
        .arg("report")
        .arg(&out_dir)
        .arg("--json"));
    assert!(rebuilt.status.success(), "{}", text(&rebuilt));
    let rebuilt = json(&rebuilt);
    assert_eq!(rebuilt["lost_writes"], report["lost_writes"]);
    let last_row = {
        let parts = parts_of(&out_dir, "trajectory", "csv");
        let text = std::fs::read_to_string(parts.last().unwrap()).unwrap();
        text.lines().last().unwrap().to_owned()
    };
    let t: f64 = last_row.split(',').nth(1).unwrap().parse().unwrap();
    assert!(
        t > 9.9,
        "trajectory.csv ends at t = {t}: writing did not resume"
    );
    // The recording went on in a new part after the gap, whole for PyPI `mcap`.
    let parts = parts_of(&out_dir, "run", "mcap");
    assert!(parts.len() >= 2, "{parts:?}");
    let newest = parts.last().unwrap();
    let read = python()
        .args([
            "-c",
            "import sys; from mcap.reader import make_reader\n\
             r = make_reader(open(sys.argv[1], 'rb'))\n\
             s = r.get_summary().statistics\n\
             print(s.message_count, s.message_end_time - s.message_start_time)",
        ])
        .arg(newest)
        .output()
        .unwrap();
    assert!(read.status.success(), "{}", text(&read));
    let said = String::from_utf8_lossy(&read.stdout);
    let mut words = said.split_whitespace();
    let count: u64 = words.next().unwrap().parse().unwrap();
    let span_ns: u64 = words.next().unwrap().parse().unwrap();
    assert!(
        count > 1000 && span_ns > 2_000_000_000,
        "{newest:?}: {said}"
    );
}

/// Bytes of the run's growing files in `dir` (every part of each).
fn growing_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    for d in [dir.to_path_buf(), dir.join("latency")] {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let growing = name.starts_with("run") && name.ends_with(".mcap")
                || name.starts_with("trajectory")
                || name.starts_with("cycles")
                || name.ends_with(".hlog");
            if growing {
                total += e.metadata().map_or(0, |m| m.len());
            }
        }
    }
    total
}

/// Seven days of loop time.
const WEEK_S: u64 = 7 * 86_400;

#[test]
fn seven_simulated_days_in_lockstep_stay_within_keep_mib_and_the_report_covers_the_whole_week() {
    let dir = temp_dir("retention").join("run");
    let inst = instance("keep");
    // A 1 s period (the longest the config allows) makes a week 604,800 cycles: about a
    // minute in lockstep, both cores busy. The loop is not the paper's at that rate; the files
    // are the point. At nice 19 (the processes inherit it) it takes what the other tests of
    // the suite leave, instead of starving their timeouts.
    let torqueloop = binary("torqueloop").get_program().to_owned();
    let mut child = Command::new("nice")
        .args(["-n", "19"])
        .arg(torqueloop)
        .args([
            "run",
            "--mode",
            "lockstep",
            "--json",
            "--quiet",
            "--duration",
        ])
        .arg(WEEK_S.to_string())
        .args(["--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")])
        .args(["--set", "loop.period_s=1.0", "--set", "arm.substeps=40"])
        .args(["--set", "board.hold_periods=1"])
        .args(["--set", "record.keep_mib=2", "--set", "record.chunk_kib=16"])
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let most = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let watcher = {
        let (most, done, dir) = (most.clone(), done.clone(), dir.clone());
        std::thread::spawn(move || {
            let mut samples = 0u32;
            while !done.load(Ordering::Relaxed) {
                most.fetch_max(growing_bytes(&dir), Ordering::Relaxed);
                samples += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
            samples
        })
    };
    let started = Instant::now();
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let (mut so, mut se) = (String::new(), String::new());
    let err_reader = std::thread::spawn(move || {
        use std::io::Read;
        stderr.read_to_string(&mut se).unwrap();
        se
    });
    use std::io::Read;
    stdout.read_to_string(&mut so).unwrap();
    let status = child.wait().unwrap();
    let se = err_reader.join().unwrap();
    done.store(true, Ordering::Relaxed);
    let samples = watcher.join().unwrap();
    assert!(status.success(), "{so}{se}");
    let keep = 2 * 1024 * 1024;
    let most = most.load(Ordering::Relaxed).max(growing_bytes(&dir));
    assert!(
        samples > 100,
        "watched {samples} times in {:?}",
        started.elapsed()
    );
    assert!(
        most <= keep,
        "{most} bytes on disk at the most, keep_mib = 2"
    );
    let report: serde_json::Value = serde_json::from_str(&so).unwrap();
    let retention = &report["retention"];
    assert!(
        retention["deleted_parts"].as_u64().unwrap() > 1000,
        "{retention:#}"
    );
    assert!(
        retention["first_kept_part"]["trajectory.csv"]
            .as_u64()
            .unwrap()
            > 0
    );
    // The figures are the whole week's, not the kept rows'.
    assert_eq!(report["cycles"], WEEK_S, "{report:#}");
    assert_eq!(retention["figures_from"], "plant.json");
    let rebuilt = run(binary("torqueloop").arg("report").arg(&dir).arg("--json"));
    assert!(rebuilt.status.success(), "{}", text(&rebuilt));
    let rebuilt = json(&rebuilt);
    assert_eq!(rebuilt["rms_error"], report["rms_error"]);
    assert_eq!(rebuilt["cycles"], WEEK_S);
    // Readers we did not write take the kept parts as they are: Python's csv module each
    // trajectory part (its own header, the seqs running on from part to part to the week's
    // last), and PyPI hdrhistogram each latency log part.
    let parts = torqueloop_system_tests::python_json(
        r#"
import csv, glob, json, os, sys
from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader
d = sys.argv[1]
def index(p):
    stem = os.path.basename(p).rsplit(".", 1)[0]
    return int(stem.rsplit("-", 1)[1]) if "-" in stem else 0
seqs = []
parts = sorted(glob.glob(os.path.join(d, "trajectory*.csv")), key=index)
for p in parts:
    with open(p, newline="") as f:
        seqs += [int(r["seq"]) for r in csv.DictReader(f)]
logs = {}
for p in glob.glob(os.path.join(d, "latency", "*.hlog")):
    r = HistogramLogReader(p, HdrHistogram(1, 3600 * 10**9, 3))
    n = 0
    while r.get_next_interval_histogram() is not None:
        n += 1
    logs[os.path.basename(p)] = n
gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
print(json.dumps({"parts": len(parts), "rows": len(seqs), "last": seqs[-1], "gaps": gaps, "logs": logs}))
"#,
        &[dir.to_str().unwrap()],
    );
    // Retention may have left only the open part of trajectory.csv (the budget is shared).
    assert!(
        parts["parts"].as_u64().unwrap() >= 1 && parts["rows"].as_u64().unwrap() > 0,
        "{parts}"
    );
    assert_eq!(parts["last"], WEEK_S - 1, "{parts}");
    assert_eq!(parts["gaps"], 0, "{parts}");
    let logs = parts["logs"].as_object().unwrap();
    assert!(
        logs.len() >= 5 && logs.values().all(|n| n.as_u64().unwrap() > 0),
        "{parts}"
    );
    // A replay needs the recording from its start, and says the start was deleted.
    let replay = run(binary("torqueloop").arg("replay").arg(&dir));
    assert!(!replay.status.success());
    assert!(
        text(&replay).contains("deleted by retention"),
        "{}",
        text(&replay)
    );
}
