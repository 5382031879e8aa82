//! `loopbench`: measures the loop through the real binaries, side by side with a baseline
//! measured in the same run.
//!
//! * `loopbench lockstep` — closed-loop cycles per second in lockstep with each wait strategy
//!   (`torqueloop run --mode lockstep`, the loop's throughput figure);
//! * `loopbench roundtrip` — realtime round trip (sample published → command at the plant) with
//!   a given wait strategy, beside a raw shared-memory spin ping-pong between two processes (the
//!   floor), as a ratio.
//!
//! Run it from a release build: `cargo build --release --workspace && target/release/loopbench all`.

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};
use torqueloop_rt::monotonic_ns;

#[derive(Debug, Parser)]
#[command(name = "loopbench")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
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
    /// All of them.
    All,
    /// (internal) the pong side of the ping-pong.
    #[command(hide = true)]
    Pong { path: PathBuf },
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

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Cmd::Lockstep { duration, runs } => lockstep(duration, runs),
        Cmd::Roundtrip {
            wait,
            duration,
            pings,
        } => roundtrip(&wait, duration, pings),
        Cmd::Baseline { wait, duration } => baseline(&wait, duration),
        Cmd::All => {
            baseline("hybrid", 10.0)?;
            println!();
            lockstep(50.0, 3)?;
            println!();
            roundtrip("spin", 5.0, 200_000)?;
            println!();
            roundtrip("hybrid", 5.0, 200_000)
        }
        Cmd::Pong { path } => pong(&path),
    }
}
