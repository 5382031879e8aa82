//! `loopbench`: measures the loop through the real binaries, side by side with a baseline
//! measured in the same run.
//!
//! * `loopbench lockstep` — closed-loop cycles per second in lockstep with each wait strategy
//!   (`torqueloop run --mode lockstep`, the loop's throughput figure);
//! * `loopbench roundtrip` — realtime round trip (sample published → command at the plant) with
//!   a given wait strategy, beside a raw shared-memory spin ping-pong between two processes (the
//!   floor), as a ratio;
//! * `loopbench ladder` — the floor ladder at the loop's cadence (raw shm, bare iceoryx2 pub/sub
//!   and blackboard ping-pongs, then the loop) and the highest rate within the OS
//!   baseline's deadline-miss rate (see `ladder.rs`);
//! * `loopbench bind` — what binding the plant to its controllers (`torqueloop run`'s keyed
//!   boards and trust lookup) costs its command poll, beside an unbound plant's (see `bind.rs`);
//! * `loopbench dynamics` — one call of each model algorithm on an arm from its URDF (see
//!   `dynamics.rs`; `dynamics_vs_pinocchio.py` runs it beside Pinocchio);
//! * `loopbench recording` — the MCAP recording's cost on the hard threads (realtime and
//!   lockstep, recording off / on), its bytes per cycle, and replay speed (see `recording.rs`).
//!
//! Run it from a release build: `cargo build --release --workspace && target/release/loopbench all`.

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};
use torqueloop_proto::NoticeKind;
use torqueloop_rt::monotonic_ns;

mod bind;
mod dynamics;
mod files;
mod ladder;
mod recording;

#[derive(Debug, Parser)]
#[command(name = "loopbench")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// The plant's command poll bound (keyed boards, trust lookup) vs unbound (plain boards),
    /// alternating in one process.
    Bind {
        /// Commands per layout.
        #[arg(long, default_value_t = 200_000)]
        commands: u64,
        /// Keyed boards per source (`--max-restarts` + 1; 4 by default).
        #[arg(long, default_value_t = 4)]
        boards_per_source: u32,
    },
    /// Lockstep cycles per second for spin, hybrid and event waits.
    Lockstep {
        /// Simulated seconds per run (400 cycles each).
        #[arg(long, default_value_t = 50.0)]
        duration: f64,
        /// Runs per strategy (the median is reported).
        #[arg(long, default_value_t = 3)]
        runs: usize,
    },
    /// Realtime round trip beside the raw shared-memory ping-pong floor.
    Roundtrip {
        /// Wait strategy of the controller.
        #[arg(long, default_value = "spin")]
        wait: String,
        /// Realtime seconds.
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
        /// Ping-pong round trips.
        #[arg(long, default_value_t = 200_000)]
        pings: u64,
    },
    /// The OS baseline and then the loop, 400 Hz: the loop's tick-lateness overhead per
    /// percentile, and the supervisor's CPU share.
    Baseline {
        /// Wait strategy of the controller.
        #[arg(long, default_value = "hybrid")]
        wait: String,
        /// Seconds of baseline, and then of loop.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
    },
    /// 1,000 swaps at 400 Hz realtime, alternating variants, beside the same run without swaps.
    Swaps {
        /// Swaps (one every 4 cycles).
        #[arg(long, default_value_t = 1000)]
        count: u32,
    },
    /// Handovers at 400 Hz realtime between two controller processes, back and forth, beside
    /// the same setup (incumbent + standby) without handovers.
    Handovers {
        /// Handovers (each back to the other controller).
        #[arg(long, default_value_t = 50)]
        count: u32,
    },
    /// A long realtime run (`torqueloop run --duration 0`) sampling every process's RSS and the
    /// output size once a minute, beside an OS baseline: growth per hour, misses per hour.
    Soak {
        /// Minutes of loop (after the baseline).
        #[arg(long, default_value_t = 60)]
        minutes: u64,
        /// Keep the run's files in DIR (default: a fresh temporary directory).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Seconds of OS baseline first (empty wake-ups on the plant's core).
        #[arg(long, default_value_t = 60.0)]
        baseline_s: f64,
    },
    /// The floor ladder at the loop's cadence: raw shm, bare iceoryx2 pub/sub and blackboard
    /// ping-pongs, then the loop, per rate; and the highest rate within the OS
    /// baseline's deadline-miss rate.
    Ladder(ladder::LadderArgs),
    /// One call of each dynamics algorithm (RNEA, CRBA, forward dynamics, gravity, C, the
    /// regressor) on an arm from its URDF, in ns (beside Pinocchio:
    /// tools/loopbench/dynamics_vs_pinocchio.py).
    Dynamics(dynamics::DynamicsArgs),
    /// The MCAP recording: its cost on the hard threads (realtime off/on pairs, lockstep
    /// throughput), bytes per cycle per channel, and replay speed (end to end and per part).
    Recording(recording::RecordingArgs),
    /// What rotation and retention cost the writer threads: CSV rows to a file that never
    /// rotates and to one that rotates and deletes its oldest parts, alternating in one process.
    Files(files::FilesArgs),
    /// All of them.
    All,
    /// (internal) the pong side of the ping-pong.
    #[command(hide = true)]
    Pong { path: PathBuf },
    /// (internal) the responder of a ladder floor.
    #[command(hide = true)]
    LadderPong(ladder::PongArgs),
}

fn torqueloop() -> anyhow::Result<PathBuf> {
    let p = std::env::current_exe()?.with_file_name("torqueloop");
    if !p.exists() {
        bail!("{} not found; build the workspace first", p.display());
    }
    Ok(p)
}

fn run_json(args: &[String]) -> anyhow::Result<Value> {
    let out = Command::new(torqueloop()?).args(args).output()?;
    if !out.status.success() {
        bail!(
            "torqueloop {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

fn lockstep(duration: f64, runs: usize) -> anyhow::Result<()> {
    println!("lockstep closed-loop throughput, SPD+ preset, {duration} s simulated per run, median of {runs}");
    for wait in ["spin", "hybrid", "event"] {
        let mut rates = Vec::new();
        for r in 0..runs {
            let j = run_json(&[
                "run".into(),
                "--mode".into(),
                "lockstep".into(),
                "--json".into(),
                "--quiet".into(),
                "--duration".into(),
                duration.to_string(),
                "--set".into(),
                format!("ipc.wait={wait}"),
                "--set".into(),
                format!("ipc.instance=bench{}{wait}{r}", std::process::id()),
            ])?;
            rates.push(j["cycles_per_s"].as_f64().context("cycles_per_s")?);
        }
        rates.sort_by(f64::total_cmp);
        println!(
            "  wait = {wait:<6}  {:>9.0} cycles/s   (runs: {})",
            rates[rates.len() / 2],
            rates
                .iter()
                .map(|r| format!("{r:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

/// Two counters on one shared page: ping (written by the pinger) and pong (by the ponger).
struct Page {
    ptr: *mut AtomicU64,
}

impl Page {
    fn map(path: &std::path::Path, create: bool) -> anyhow::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(create)
            .truncate(create)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        file.set_len(4096)?;
        use std::os::fd::AsRawFd;
        // SAFETY: mapping 4096 bytes of a file we just sized to 4096, shared, read-write; the
        // result is checked against MAP_FAILED before use.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            bail!("mmap: {}", std::io::Error::last_os_error());
        }
        Ok(Self { ptr: ptr.cast() })
    }

    fn slot(&self, i: usize) -> &AtomicU64 {
        assert!(i < 2);
        // SAFETY: the page is 4096 bytes, page-aligned and mapped for the life of `self`;
        // slots 0 and 1 are two aligned u64s in it, only ever accessed atomically.
        unsafe { &*self.ptr.add(i * 8) }
    }
}

fn pong(path: &std::path::Path) -> anyhow::Result<()> {
    let page = Page::map(path, false)?;
    let mut expected = 1;
    loop {
        let ping = page.slot(0).load(Ordering::Acquire);
        if ping == u64::MAX {
            return Ok(());
        }
        if ping == expected {
            page.slot(1).store(ping, Ordering::Release);
            expected += 1;
        } else {
            std::hint::spin_loop();
        }
    }
}

fn ping_pong(pings: u64) -> anyhow::Result<Histogram<u64>> {
    let path = std::env::temp_dir().join(format!("loopbench-pingpong-{}", std::process::id()));
    let page = Page::map(&path, true)?;
    let mut child = Command::new(std::env::current_exe()?)
        .arg("pong")
        .arg(&path)
        .spawn()?;
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    for i in 1..=pings {
        let t0 = monotonic_ns();
        page.slot(0).store(i, Ordering::Release);
        while page.slot(1).load(Ordering::Acquire) != i {
            std::hint::spin_loop();
        }
        h.record((monotonic_ns() - t0).max(1))?;
    }
    page.slot(0).store(u64::MAX, Ordering::Release);
    child.wait()?;
    let _ = std::fs::remove_file(&path);
    Ok(h)
}

fn roundtrip(wait: &str, duration: f64, pings: u64) -> anyhow::Result<()> {
    let floor = ping_pong(pings)?;
    let j = run_json(&[
        "run".into(),
        "--json".into(),
        "--quiet".into(),
        "--duration".into(),
        duration.to_string(),
        "--set".into(),
        format!("ipc.wait={wait}"),
        "--set".into(),
        format!("ipc.instance=benchrt{}", std::process::id()),
        // One core each for the two loop processes (on a 2-core host the supervisor has no
        // core of its own and floats).
        "--set".into(),
        "rt.plant_core=0".into(),
        "--set".into(),
        "rt.controller_core=1".into(),
    ])?;
    let rtt = &j["latency_ns"]["round_trip"];
    let get = |k: &str| rtt[k].as_u64().unwrap_or(0);
    println!("realtime round trip (sample published → command at the plant), wait = {wait}, {duration} s at 400 Hz");
    println!("                      p50        p99      p99.9        max     count");
    println!(
        "  loop          {:>8} ns {:>8} ns {:>8} ns {:>8} ns {:>8}",
        get("p50"),
        get("p99"),
        get("p999"),
        get("max"),
        get("count")
    );
    let q = |p: f64| floor.value_at_quantile(p);
    println!(
        "  shm ping-pong {:>8} ns {:>8} ns {:>8} ns {:>8} ns {:>8}",
        q(0.5),
        q(0.99),
        q(0.999),
        floor.max(),
        floor.len()
    );
    let ratio = |a: u64, b: u64| a as f64 / b.max(1) as f64;
    println!(
        "  ratio         {:>8.1}x   {:>8.1}x   {:>8.1}x",
        ratio(get("p50"), q(0.5)),
        ratio(get("p99"), q(0.99)),
        ratio(get("p999"), q(0.999))
    );
    println!(
        "  deadline misses {} of {} cycles",
        j["deadline_misses"], j["cycles"]
    );
    Ok(())
}

fn baseline(wait: &str, duration: f64) -> anyhow::Result<()> {
    let j = run_json(&[
        "run".into(),
        "--baseline".into(),
        "--json".into(),
        "--quiet".into(),
        "--duration".into(),
        duration.to_string(),
        "--set".into(),
        format!("plant.baseline_s={duration}"),
        "--set".into(),
        format!("ipc.wait={wait}"),
        "--set".into(),
        format!("ipc.instance=benchbl{}", std::process::id()),
        "--set".into(),
        "rt.plant_core=0".into(),
        "--set".into(),
        "rt.controller_core=1".into(),
    ])?;
    println!("OS baseline then loop, 400 Hz, wait = {wait}, {duration} s each (ns)");
    println!(
        "                         p50      p90      p99    p99.9   p99.99      max  miss rate"
    );
    for stage in ["tick_lateness", "period_jitter"] {
        for (label, v, rate) in [
            (
                "baseline",
                &j["baseline"],
                Some(&j["baseline"]["deadline_miss_rate"]),
            ),
            (
                "loop",
                &j["loop_timing"],
                Some(&j["loop_timing"]["deadline_miss_rate"]),
            ),
            ("overhead", &j["overhead_ns"], None),
        ] {
            let s = &v[stage];
            let g = |k: &str| s[k].as_i64().unwrap_or(0);
            println!(
                "  {stage:<14} {label:<8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}  {}",
                g("p50"),
                g("p90"),
                g("p99"),
                g("p999"),
                g("p9999"),
                g("max"),
                rate.and_then(Value::as_f64)
                    .map_or(String::new(), |r| format!("{:.3} %", r * 100.0))
            );
        }
    }
    println!(
        "  supervisor CPU share: {:.2} % of a core",
        j["supervisor_cpu_share"].as_f64().unwrap_or(f64::NAN) * 100.0
    );
    Ok(())
}

fn swaps(count: u32) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("loopbench-swaps-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let period = 0.0025;
    let duration = 0.5 + f64::from(count) * 4.0 * period + 0.5;
    let mut schedule = String::new();
    let variants = ["spdhc", "spsd", "spd", "de99"];
    for k in 0..count {
        let at = 0.5 + f64::from(k) * 4.0 * period;
        schedule += &format!(
            "[[swap]]\nat_s = {at}\nvariant = \"{}\"\n",
            variants[k as usize % 4]
        );
    }
    let with = dir.join("with.toml");
    let base = include_str!("../../../configs/paper-spd.toml");
    std::fs::write(&with, format!("{base}\n{schedule}"))?;
    let without = dir.join("without.toml");
    std::fs::write(&without, base)?;
    let mut results = Vec::new();
    // A-B-B-A: a drift of the host's noise over the four runs cancels out of the comparison.
    for (label, cfg) in [
        ("without swaps", &without),
        ("with swaps", &with),
        ("with swaps", &with),
        ("without swaps", &without),
    ] {
        let out = dir.join(label.replace(' ', "-"));
        let j = run_json(&[
            "run".into(),
            "--json".into(),
            "--quiet".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--duration".into(),
            duration.to_string(),
            "--out".into(),
            out.display().to_string(),
            "--set".into(),
            format!(
                "ipc.instance=benchsw{}{}",
                std::process::id(),
                results.len()
            ),
            "--set".into(),
            "rt.plant_core=0".into(),
            "--set".into(),
            "rt.controller_core=1".into(),
        ])?;
        results.push((label, j, out));
    }
    println!("{count} swaps at 400 Hz realtime (one every 4 cycles, spdhc/spsd/spd/de99), beside the same run without; runs in the order without, with, with, without");
    for (label, j, _) in &results {
        println!(
            "  {label:<14} cycles {}  deadline misses {}  saturated {}",
            j["cycles"], j["deadline_misses"], j["saturated_cycles"]
        );
    }
    let misses = |label: &str| -> u64 {
        results
            .iter()
            .filter(|(l, _, _)| *l == label)
            .filter_map(|(_, j, _)| j["deadline_misses"].as_u64())
            .sum()
    };
    println!(
        "  deadline misses, both runs: without swaps {}, with swaps {}",
        misses("without swaps"),
        misses("with swaps")
    );
    let (_, j, out) = &results[1];
    let swaps = j["swaps"].as_array().cloned().unwrap_or_default();
    let mut lat: Vec<u64> = swaps
        .iter()
        .filter_map(|s| s["latency_cycles"].as_u64())
        .collect();
    lat.sort_unstable();
    let p99 = lat
        .get((lat.len() * 99 / 100).min(lat.len().saturating_sub(1)))
        .copied()
        .unwrap_or(0);
    println!(
        "  swaps carried out {} of {count}; latency p99 {p99} cycles (max {})",
        lat.len(),
        lat.last().copied().unwrap_or(0)
    );
    // Hard-path cost: the controller's compute stage on swap cycles vs the others.
    let effective: std::collections::HashSet<u64> = swaps
        .iter()
        .filter_map(|s| s["effective_seq"].as_u64())
        .collect();
    let csv = std::fs::read_to_string(out.join("cycles.csv"))?;
    let header: Vec<&str> = csv.lines().next().unwrap_or_default().split(',').collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == n)
            .context("cycles.csv column")
    };
    let (seq_c, recv_c, send_c, flags_c) = (
        col("seq")?,
        col("controller_receive_ns")?,
        col("controller_send_ns")?,
        col("flags")?,
    );
    let (mut on, mut off) = (Vec::new(), Vec::new());
    for line in csv.lines().skip(1) {
        let f: Vec<u64> = line
            .split(',')
            .take(13)
            .map(|x| x.parse().unwrap_or(0))
            .collect();
        if f[flags_c] & 8 == 0 {
            continue; // no command applied
        }
        let compute = f[send_c].saturating_sub(f[recv_c]);
        if effective.contains(&f[seq_c]) {
            on.push(compute)
        } else {
            off.push(compute)
        }
    }
    on.sort_unstable();
    off.sort_unstable();
    let median = |v: &[u64]| v.get(v.len() / 2).copied().unwrap_or(0);
    println!(
        "  compute (controller receive → send) p50: swap cycles {} ns, other cycles {} ns, difference {} ns",
        median(&on),
        median(&off),
        median(&on) as i64 - median(&off) as i64
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn binary(name: &str) -> anyhow::Result<PathBuf> {
    let p = std::env::current_exe()?.with_file_name(name);
    if !p.exists() {
        bail!("{} not found; build the workspace first", p.display());
    }
    Ok(p)
}

/// What the handover benchmark asks the plant for during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Requests {
    /// Nothing.
    None,
    /// Handovers to the source already active: refused, the same CLI load, no handover.
    Refused,
    /// Handovers back and forth between sources 1 and 2.
    Alternate,
}

/// What one handover run measured.
struct HandoverRun {
    plant: Value,
    answers: Vec<Value>,
    /// Deadline misses on the cycles a handover took effect.
    misses_on_handover_cycles: usize,
    /// Deadline misses within 3 cycles of a request (its effective seq, or the seq it was
    /// refused at), as the plant recorded them.
    misses_near_requests: usize,
}

/// One realtime run of `duration` s: plant, supervisor, incumbent (source 1) and, with
/// `standby`, a standby (source 2), with `count` requests every 60 ms.
fn handover_run(
    count: u32,
    standby: bool,
    requests: Requests,
    duration: f64,
    tag: &str,
) -> anyhow::Result<HandoverRun> {
    use std::process::{Child, Stdio};
    let dir = std::env::temp_dir().join(format!("loopbench-ho-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let instance = format!("benchho{}{tag}", std::process::id());
    let config = dir.join("paper-spd.toml");
    std::fs::write(&config, include_str!("../../../configs/paper-spd.toml"))?;
    let common: Vec<String> = [
        "--config",
        &config.display().to_string(),
        "--set",
        &format!("ipc.instance={instance}"),
        "--set",
        &format!("loop.duration_s={duration}"),
    ]
    .map(String::from)
    .to_vec();
    let spawn = |name: &str, extra: &[&str]| -> anyhow::Result<Child> {
        Ok(Command::new(binary(name)?)
            .args(&common)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?)
    };
    let out = dir.display().to_string();
    let mut helpers = vec![spawn("torqueloop-controller", &[])?];
    if standby {
        helpers.push(spawn(
            "torqueloop-controller",
            &["--standby", "--source-id", "2"],
        )?);
    }
    helpers.push(spawn("torqueloop-supervisor", &["--quiet", "--out", &out])?);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut plant = spawn("torqueloop-plant", &["--wait-supervisor", "--out", &out])?;
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let mut answers: Vec<Value> = Vec::new();
    // The active source as the last answer said (a fallback may have changed it since).
    let mut active = "1";
    for _ in 0..count {
        let to = match requests {
            Requests::None => break,
            Requests::Refused => active,
            Requests::Alternate if active == "1" => "2",
            Requests::Alternate => "1",
        };
        // A refusal (exit status 3) is an answer too: its JSON says why.
        let answer = Command::new(binary("torqueloop")?)
            .args([
                "handover",
                "--json",
                "--instance",
                &instance,
                "--to-source",
                to,
            ])
            .output()?;
        let answer: Value = serde_json::from_slice(&answer.stdout).with_context(|| {
            format!(
                "torqueloop handover: {}",
                String::from_utf8_lossy(&answer.stderr)
            )
        })?;
        let already = answer["refused"]
            .as_str()
            .is_some_and(|r| r.contains("already the active one"));
        if answer["accepted"] == true || already {
            active = to;
        }
        answers.push(answer);
        std::thread::sleep(std::time::Duration::from_millis(60));
    }
    plant.wait()?;
    for c in &mut helpers {
        torqueloop_rt::signal_process(c.id(), false)?;
        c.wait()?;
    }
    let plant_json: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plant.json"))?)?;
    let effective: std::collections::HashSet<u64> = answers
        .iter()
        .filter(|a| a["accepted"] == true)
        .filter_map(|a| a["effective_seq"].as_u64())
        .collect();
    let records = torqueloop_report::read_cycles_csv(&dir.join("cycles.csv"))?;
    let missed = |r: &&torqueloop_proto::CycleRecord| {
        r.flags & torqueloop_proto::cycle_flags::DEADLINE_MISSED != 0
    };
    let misses_on_handover_cycles = records
        .iter()
        .filter(missed)
        .filter(|r| effective.contains(&r.seq))
        .count();
    let request_seqs: Vec<u64> = plant_json["handovers"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["kind"] == NoticeKind::Handover.name())
        .filter_map(|e| e["effective_seq"].as_u64().or(e["requested_seq"].as_u64()))
        .collect();
    let misses_near_requests = records
        .iter()
        .filter(missed)
        .filter(|r| request_seqs.iter().any(|&s| r.seq.abs_diff(s) <= 3))
        .count();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(HandoverRun {
        plant: plant_json,
        answers,
        misses_on_handover_cycles,
        misses_near_requests,
    })
}

fn handovers(count: u32) -> anyhow::Result<()> {
    let duration = 2.0 + f64::from(count) * 0.1;
    let runs = [
        (
            "one controller alone",
            handover_run(0, false, Requests::None, duration, "alone")?,
        ),
        (
            "+ standby",
            handover_run(0, true, Requests::None, duration, "standby")?,
        ),
        (
            "+ standby, refused requests",
            handover_run(count, true, Requests::Refused, duration, "refused")?,
        ),
        (
            "+ standby, handovers",
            handover_run(count, true, Requests::Alternate, duration, "handovers")?,
        ),
    ];
    println!("{count} handover requests at 400 Hz realtime, one every ~60 ms (plant, supervisor, controllers unpinned), {duration} s per run; the baselines: one controller alone, a standby beside it, and the same number of requests refused (the CLI's load, no handover)");
    for (label, run) in &runs {
        let j = &run.plant;
        println!(
            "  {label:<28} cycles {}  deadline misses {} ({} within 3 cycles of a request)  fallbacks {}  late commands {}",
            j["cycles"],
            j["deadline_misses"],
            run.misses_near_requests,
            j["handovers"]
                .as_array()
                .map_or(0, |h| {
                    h.iter()
                        .filter(|e| e["kind"] == NoticeKind::Fallback.name())
                        .count()
                }),
            j["rejected_commands"],
        );
    }
    let run = &runs[3].1;
    let carried: Vec<&Value> = run
        .answers
        .iter()
        .filter(|a| a["accepted"] == true)
        .collect();
    let mut cycles: Vec<u64> = carried
        .iter()
        .filter_map(|a| a["latency_cycles"].as_u64())
        .collect();
    let mut micros: Vec<f64> = carried
        .iter()
        .filter_map(|a| a["latency_ns"].as_f64())
        .map(|ns| ns / 1e3)
        .collect();
    let bumps: Vec<f64> = carried
        .iter()
        .filter_map(|a| a["bump"].as_array())
        .flat_map(|b| b.iter().filter_map(Value::as_f64))
        .collect();
    cycles.sort_unstable();
    micros.sort_by(f64::total_cmp);
    let refused = run.answers.len() - carried.len();
    println!(
        "  handovers carried out {} of {count} ({refused} refused: a fallback had made the target active already); deadline misses on the handover cycles {}",
        carried.len(),
        run.misses_on_handover_cycles
    );
    println!(
        "  latency p50 {} cycles (max {}); request → effective p50 {:.0} µs (max {:.0} µs); bump max {:.2e} N·m",
        cycles.get(cycles.len() / 2).copied().unwrap_or(0),
        cycles.last().copied().unwrap_or(0),
        micros.get(micros.len() / 2).copied().unwrap_or(0.0),
        micros.last().copied().unwrap_or(0.0),
        bumps.iter().copied().fold(0.0, f64::max),
    );
    Ok(())
}

/// The live children of `pid` as (pid, executable name), from a scan of /proc.
fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(child) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else {
            continue;
        };
        let mut rest = stat
            .rsplit_once(')')
            .map_or("", |(_, r)| r)
            .split_whitespace();
        let (state, ppid) = (rest.next(), rest.next().and_then(|p| p.parse::<u32>().ok()));
        if ppid != Some(pid) || state == Some("Z") {
            continue;
        }
        let cmdline = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
        let argv0 = cmdline.split(|&b| b == 0).next().unwrap_or_default();
        let name = String::from_utf8_lossy(argv0);
        out.push((
            child,
            name.rsplit('/').next().unwrap_or_default().to_string(),
        ));
    }
    out
}

/// VmRSS of `pid` in bytes.
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Bytes of all files under `dir`.
fn dir_bytes(dir: &std::path::Path) -> u64 {
    let mut total = 0;
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        match e.metadata() {
            Ok(m) if m.is_dir() => total += dir_bytes(&e.path()),
            Ok(m) => total += m.len(),
            Err(_) => {}
        }
    }
    total
}

/// One soak sample: seconds into the loop, RSS per process, output bytes.
struct SoakSample {
    t_s: f64,
    rss: Vec<(String, u64)>,
    /// Heap bytes in use per process, as its JSON file last said (requested, not freed).
    heap: Vec<(String, u64)>,
    out_bytes: u64,
}

/// `heap_live_bytes` of each process's JSON file in `dir` (rewritten every second).
fn heap_in_use(dir: &std::path::Path) -> Vec<(String, u64)> {
    ["controller", "plant", "supervisor"]
        .iter()
        .filter_map(|name| {
            let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).ok()?;
            let v: Value = serde_json::from_str(&text).ok()?;
            Some((name.to_string(), v["heap_live_bytes"].as_u64()?))
        })
        .collect()
}

fn soak(minutes: u64, out: Option<PathBuf>, baseline_s: f64) -> anyhow::Result<()> {
    if minutes == 0 {
        bail!("--minutes must be at least 1");
    }
    let pid = std::process::id();
    let dir = out.unwrap_or_else(|| std::env::temp_dir().join(format!("loopbench-soak-{pid}")));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let cores = [
        "--set".to_string(),
        "rt.plant_core=0".into(),
        "--set".into(),
        "rt.controller_core=1".into(),
    ];
    // The OS baseline: empty wake-ups on the plant's core, then one second of loop.
    let mut base_args: Vec<String> = [
        "run",
        "--baseline",
        "--json",
        "--quiet",
        "--duration",
        "1",
        "--set",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    base_args.push(format!("plant.baseline_s={baseline_s}"));
    base_args.extend(["--set".into(), format!("ipc.instance=soakbl{pid}")]);
    base_args.extend(cores.iter().cloned());
    let mut args: Vec<String> = [
        "run",
        "--mode",
        "realtime",
        "--duration",
        "0",
        "--json",
        "--quiet",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.push(dir.display().to_string());
    args.extend(["--set".into(), format!("ipc.instance=soak{pid}")]);
    args.extend(cores.iter().cloned());
    let exe = torqueloop()?;
    println!("soak: {minutes} min of loop, RSS and output size per minute, beside an OS baseline");
    println!("baseline: {} {}", exe.display(), base_args.join(" "));
    println!("loop:     {} {}", exe.display(), args.join(" "));
    println!("          (stopped with SIGINT after {minutes} min)");

    let base = run_json(&base_args)?;
    let base_misses = base["baseline"]["deadline_misses"].as_u64().unwrap_or(0);
    let base_per_h = base_misses as f64 / baseline_s * 3600.0;
    println!(
        "baseline: {base_misses} deadline misses in {baseline_s} s ({base_per_h:.1} per hour)"
    );

    let mut launcher = Command::new(&exe)
        .args(&args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .context("cannot start torqueloop run")?;
    let started = std::time::Instant::now();
    let mut samples: Vec<SoakSample> = Vec::new();
    let mb = |b: u64| b as f64 / 1e6;
    let mut at: Vec<u64> = vec![10];
    at.extend((1..=minutes).map(|m| m * 60));
    for t in at {
        while started.elapsed().as_secs() < t {
            if let Some(status) = launcher.try_wait()? {
                bail!("torqueloop run stopped by itself ({status}) after {:.0} s; see its files in {}", started.elapsed().as_secs_f64(), dir.display());
            }
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        let mut rss = vec![(
            "torqueloop".to_string(),
            rss_bytes(launcher.id()).unwrap_or(0),
        )];
        let mut kids = children_of(launcher.id());
        kids.sort_by(|a, b| a.1.cmp(&b.1));
        for (p, name) in kids {
            rss.push((
                name.trim_start_matches("torqueloop-").to_string(),
                rss_bytes(p).unwrap_or(0),
            ));
        }
        let s = SoakSample {
            t_s: started.elapsed().as_secs_f64(),
            rss,
            heap: heap_in_use(&dir),
            out_bytes: dir_bytes(&dir),
        };
        let line: Vec<String> = s
            .rss
            .iter()
            .map(|(n, b)| format!("{n} {:.1} MB", mb(*b)))
            .collect();
        let heap: Vec<String> = s
            .heap
            .iter()
            .map(|(n, b)| format!("{n} {:.3} MB", mb(*b)))
            .collect();
        println!(
            "  t = {:>6.0} s   RSS {}   heap in use {}   output {:.2} MB",
            s.t_s,
            line.join(", "),
            heap.join(", "),
            mb(s.out_bytes)
        );
        samples.push(s);
    }
    torqueloop_rt::signal_process(launcher.id(), true)?;
    let output = launcher.wait_with_output()?;
    let loop_s = started.elapsed().as_secs_f64();
    if !output.status.success() {
        bail!(
            "torqueloop run failed after SIGINT ({}); its files are in {}",
            output.status,
            dir.display()
        );
    }
    let report: Value =
        serde_json::from_slice(&output.stdout).context("the run's report is not JSON")?;
    let misses = report["deadline_misses"].as_u64().unwrap_or(0);

    let first = samples
        .iter()
        .find(|s| s.t_s >= 59.0)
        .unwrap_or(&samples[0]);
    let last = samples.last().unwrap_or(first);
    let hours_after = (last.t_s - first.t_s) / 3600.0;
    println!();
    println!(
        "process          RSS at {:>4.0} s   RSS at {:>5.0} s   growth after it",
        first.t_s, last.t_s
    );
    for (name, end) in &last.rss {
        let start = first.rss.iter().find(|(n, _)| n == name).map(|(_, b)| *b);
        let growth = match start {
            Some(b) if hours_after > 0.0 => {
                format!("{:+.2} MB/hour", (mb(*end) - mb(b)) / hours_after)
            }
            _ => "n/a (needs 2 minutes)".into(),
        };
        println!(
            "  {name:<14} {:>10.1} MB {:>13.1} MB   {growth}",
            start.map_or(f64::NAN, mb),
            mb(*end)
        );
    }
    for (name, end) in &last.heap {
        let start = first.heap.iter().find(|(n, _)| n == name).map(|(_, b)| *b);
        if let Some(b) = start.filter(|_| hours_after > 0.0) {
            println!(
                "  {name:<14} heap in use {:.3} MB → {:.3} MB: {:+.3} MB/hour",
                mb(b),
                mb(*end),
                (mb(*end) - mb(b)) / hours_after
            );
        }
    }
    println!(
        "output           {:.2} MB in {:.1} min: {:.0} bytes per minute",
        mb(last.out_bytes),
        last.t_s / 60.0,
        last.out_bytes as f64 / (last.t_s / 60.0)
    );
    println!(
        "deadline misses  loop {misses} in {:.1} min ({:.1} per hour), OS baseline {:.1} per hour",
        loop_s / 60.0,
        misses as f64 / loop_s * 3600.0,
        base_per_h
    );
    println!("restarts         {}", report["restarts"]);
    println!("files            {}", dir.display());
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Cmd::Lockstep { duration, runs } => lockstep(duration, runs),
        Cmd::Roundtrip {
            wait,
            duration,
            pings,
        } => roundtrip(&wait, duration, pings),
        Cmd::Baseline { wait, duration } => baseline(&wait, duration),
        Cmd::Swaps { count } => swaps(count),
        Cmd::Handovers { count } => handovers(count),
        Cmd::Soak {
            minutes,
            out,
            baseline_s,
        } => soak(minutes, out, baseline_s),
        Cmd::All => {
            handovers(50)?;
            println!();
            swaps(1000)?;
            println!();
            baseline("hybrid", 10.0)?;
            println!();
            lockstep(50.0, 3)?;
            println!();
            roundtrip("spin", 5.0, 200_000)?;
            println!();
            roundtrip("hybrid", 5.0, 200_000)
        }
        Cmd::Pong { path } => pong(&path),
        Cmd::Bind {
            commands,
            boards_per_source,
        } => bind::bind(commands, boards_per_source),
        Cmd::Ladder(args) => ladder::ladder(&args),
        Cmd::Dynamics(args) => dynamics::dynamics(&args),
        Cmd::Recording(args) => recording::recording(&args),
        Cmd::Files(args) => {
            let scratch =
                std::env::temp_dir().join(format!("loopbench-files-{}", std::process::id()));
            let result = files::run(&args, &scratch);
            let _ = std::fs::remove_dir_all(&scratch);
            result
        }
        Cmd::LadderPong(args) => ladder::pong_main(&args),
    }
}
