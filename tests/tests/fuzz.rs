//! Fuzzing as part of the tests: a real run's recording and run directory, mutated at random
//! (a fixed seed per case, printed on failure, so a case reruns with `TORQUELOOP_FUZZ_SEED`),
//! fed to what reads them — the recording reader, `replay` (same law and closed loop), the
//! report rebuild, and `plot` — checking that none panics, none takes longer than 30 s, and the
//! process stays under 256 MiB at its peak. The mutations that once broke a reader run first,
//! every time, as regression cases. `TORQUELOOP_FUZZ_CASES` sets how many random cases run
//! (default 500 recordings, 200 run directories: about half a minute).

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;
use torqueloop_system_tests::binary;

/// A real run's directory (lockstep, a recording in small chunks so it has many).
fn a_run(tag: &str) -> PathBuf {
    torqueloop_system_tests::lockstep_run(tag, 1.0, &["record.chunk_kib=4"])
}

fn cases(default: usize) -> usize {
    std::env::var("TORQUELOOP_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Runs `f` on a thread; panics (naming `what`) if it panics or takes longer than 30 s.
fn bounded(what: String, f: impl FnOnce() + Send + 'static) {
    let (tx, rx) = mpsc::channel();
    let worker = std::thread::spawn(move || {
        f();
        let _ = tx.send(());
    });
    match rx.recv_timeout(Duration::from_secs(30)) {
        Ok(()) => worker.join().unwrap(),
        Err(mpsc::RecvTimeoutError::Timeout) => panic!("{what}: still running after 30 s"),
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            let _ = worker.join();
            panic!("{what}: panicked (see above)");
        }
    }
}

/// The process's peak resident memory (VmHWM), bytes.
fn peak_rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// (offset, opcode) of every top-level MCAP record.
fn records(bytes: &[u8]) -> Vec<(usize, u8)> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= bytes.len().saturating_sub(8) {
        let n = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        out.push((i, bytes[i]));
        match i.checked_add(9).and_then(|x| x.checked_add(n)) {
            Some(next) => i = next,
            None => break,
        }
    }
    out
}

/// One mutation of a recording.
#[derive(Debug, Clone, Copy)]
enum Mutation {
    FlipBit(usize),
    /// A top-level record's length field (the nth record) set to a value.
    Length(usize, u64),
    /// The nth chunk's uncompressed size set to a value.
    ChunkSize(usize, u64),
    Truncate(usize),
    Zero(usize, usize),
    Duplicate(usize, usize),
}

fn apply(bytes: &mut Vec<u8>, m: Mutation) {
    let len = bytes.len().max(1);
    let recs = records(bytes);
    match m {
        Mutation::FlipBit(i) => bytes[i % len] ^= 1 << (i % 8),
        Mutation::Length(n, v) => {
            if let Some(&(at, _)) = recs.get(n % recs.len().max(1)) {
                bytes[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::ChunkSize(n, v) => {
            let chunks: Vec<usize> = recs.iter().filter(|r| r.1 == 0x06).map(|r| r.0).collect();
            if let Some(&at) = chunks.get(n % chunks.len().max(1)) {
                if at + 33 <= bytes.len() {
                    bytes[at + 25..at + 33].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
        Mutation::Truncate(at) => bytes.truncate(at % len),
        Mutation::Zero(at, n) => {
            let at = at % len;
            let end = (at + n % 256).min(bytes.len());
            bytes[at..end].fill(0);
        }
        Mutation::Duplicate(at, n) => {
            let at = at % len;
            let end = (at + n % 4096).min(bytes.len());
            let copy = bytes[at..end].to_vec();
            bytes.splice(end..end, copy);
        }
    }
}

const NASTY: [u64; 8] = [
    u64::MAX,
    u64::MAX - 8,
    u64::MAX - 16,
    1 << 62,
    1 << 32,
    (1 << 30) + 7,
    0,
    1,
];

fn random_mutation(rng: &mut fastrand::Rng, file_len: usize) -> Mutation {
    match rng.u8(0..6) {
        0 => Mutation::FlipBit(rng.usize(..file_len * 8) / 8 * 8 + rng.usize(..8)),
        1 => Mutation::Length(rng.usize(..10_000), NASTY[rng.usize(..NASTY.len())]),
        2 => Mutation::ChunkSize(rng.usize(..10_000), NASTY[rng.usize(..NASTY.len())]),
        3 => Mutation::Truncate(rng.usize(..file_len)),
        4 => Mutation::Zero(rng.usize(..file_len), rng.usize(..256)),
        _ => Mutation::Duplicate(rng.usize(..file_len), rng.usize(..4096)),
    }
}

/// Everything that reads a recording, on `path`.
fn read_recording(path: &Path) {
    let _ = torqueloop_record::metadata(path);
    if let Ok(r) = torqueloop_record::RecordingReader::open(path) {
        let _ = r.count();
    }
    for closed_loop in [false, true] {
        let options = torqueloop_replay::ReplayOptions {
            closed_loop,
            ..Default::default()
        };
        let _ = torqueloop_replay::replay_file(path, &options);
    }
}

#[test]
fn mutated_recordings_never_panic_hang_or_take_the_memory() {
    let dir = a_run("fuzz-rec");
    let good = std::fs::read(dir.join("run.mcap")).unwrap();
    let recs = records(&good);
    let n_of = |op: u8| recs.iter().position(|r| r.1 == op).unwrap();
    // What once broke a reader: a message index length that wrapped (2^64 − 9 grew to 4 GB,
    // others spun for ever), a summary record of length 2^64 − 1, a chunk claiming 4 GiB.
    let mut regressions = vec![
        vec![Mutation::Length(n_of(0x07), u64::MAX - 8)],
        vec![Mutation::Length(n_of(0x07), u64::MAX)],
        vec![Mutation::Length(n_of(0x0F) + 1, u64::MAX)],
        vec![Mutation::ChunkSize(0, 4 << 30)],
    ];
    let seed: u64 = std::env::var("TORQUELOOP_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x7047_0e10);
    let mut rng = fastrand::Rng::with_seed(seed);
    for _ in 0..cases(500) {
        let ops = (0..rng.usize(1..=3))
            .map(|_| random_mutation(&mut rng, good.len()))
            .collect();
        regressions.push(ops);
    }
    let scratch = dir.parent().unwrap().join("mutants");
    std::fs::create_dir_all(&scratch).unwrap();
    for (i, ops) in regressions.into_iter().enumerate() {
        let mut bytes = good.clone();
        for &m in &ops {
            apply(&mut bytes, m);
        }
        let path = scratch.join(format!("case-{i}.mcap"));
        std::fs::write(&path, &bytes).unwrap();
        let what = format!("recording case {i} (seed {seed:#x}): {ops:?}");
        let p = path.clone();
        bounded(what, move || read_recording(&p));
        std::fs::remove_file(&path).unwrap();
    }
    let peak = peak_rss();
    assert!(peak < 256 << 20, "peak memory {} MiB", peak >> 20);
}

/// A number-shaped token of `text` replaced by one of the values that broke readers.
fn mutate_text(rng: &mut fastrand::Rng, text: &str) -> String {
    const VALUES: [&str; 10] = [
        "1e308",
        "-1.7e307",
        "inf",
        "-inf",
        "NaN",
        "",
        "18446744073709551615",
        "-1",
        "abc",
        "1e999",
    ];
    let mut out = text.to_owned();
    for _ in 0..rng.usize(1..=4) {
        let bytes = out.as_bytes();
        if bytes.is_empty() {
            break;
        }
        match rng.u8(0..4) {
            0 | 1 => {
                // Replace the number around a random digit.
                let at = rng.usize(..bytes.len());
                let is_num = |b: u8| b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'e';
                if !is_num(bytes[at]) {
                    continue;
                }
                let mut a = at;
                while a > 0 && is_num(bytes[a - 1]) {
                    a -= 1;
                }
                let mut b = at;
                while b < bytes.len() && is_num(bytes[b]) {
                    b += 1;
                }
                out.replace_range(a..b, VALUES[rng.usize(..VALUES.len())]);
            }
            2 => {
                let at = rng.usize(..bytes.len());
                let cut = (0..=at)
                    .rev()
                    .find(|&i| out.is_char_boundary(i))
                    .unwrap_or(0);
                out.truncate(cut);
            }
            _ => {
                let lines: Vec<&str> = out.lines().collect();
                let i = rng.usize(..lines.len().max(1));
                let mut lines: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
                if i < lines.len() {
                    let dup = lines[i].clone();
                    lines.insert(i, dup);
                }
                out = lines.join("\n") + "\n";
            }
        }
    }
    out
}

#[test]
fn mutated_run_directories_never_panic_or_hang_report_or_plot() {
    let dir = a_run("fuzz-dir");
    let files = [
        "trajectory.csv",
        "cycles.csv",
        "plant.json",
        "supervisor.json",
        "config.toml",
    ];
    let originals: Vec<(&str, String)> = files
        .iter()
        .map(|f| (*f, std::fs::read_to_string(dir.join(f)).unwrap()))
        .collect();
    let seed: u64 = std::env::var("TORQUELOOP_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0xd1_5c0);
    let mut rng = fastrand::Rng::with_seed(seed);
    let mutant = dir.parent().unwrap().join("mutant");
    for i in 0..cases(200) {
        let _ = std::fs::remove_dir_all(&mutant);
        std::fs::create_dir_all(&mutant).unwrap();
        for (f, text) in &originals {
            std::fs::write(mutant.join(f), text).unwrap();
        }
        let (f, text) = &originals[rng.usize(..originals.len())];
        std::fs::write(mutant.join(f), mutate_text(&mut rng, text)).unwrap();
        let what = format!("run directory case {i} (seed {seed:#x}): {f} mutated");
        let d = mutant.clone();
        bounded(what.clone(), move || {
            let _ = torqueloop_report::rebuild(&d);
            let _ = torqueloop_report::read_trajectory_csv(&d.join("trajectory.csv"));
            let _ = torqueloop_report::read_cycles_csv(&d.join("cycles.csv"));
        });
        // `plot` (a process: its drawing is the CLI's) on every fifth case.
        if i % 5 == 0 {
            let plotted = binary("torqueloop")
                .arg("plot")
                .arg(&mutant)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap();
            let out = wait_bounded(plotted, &what);
            let said = String::from_utf8_lossy(&out.stderr);
            assert!(!said.contains("panicked"), "{what}: plot panicked: {said}");
        }
    }
}

fn wait_bounded(mut child: std::process::Child, what: &str) -> std::process::Output {
    let until = std::time::Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > until {
            let _ = child.kill();
            panic!("{what}: plot still running after 30 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}
