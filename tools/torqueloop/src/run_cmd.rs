//! `torqueloop run`: start the supervisor, the controller and the plant with one config, wait
//! for the run, stop them in the right order, and print the report.

use crate::sim_cmd::ConfigArgs;
use anyhow::{bail, Context};
use clap::Args;
use serde_json::{json, Map, Value};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use torqueloop_rt::{signal_process, Shutdown};

/// `torqueloop run` arguments.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// `realtime` (Ts of wall time per cycle) or `lockstep` (simulated time, deterministic).
    #[arg(long)]
    pub mode: Option<String>,
    /// Run length in seconds (overrides loop.duration_s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print one JSON object on stdout instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// Keep the run's files (config, logs, histograms, CSV, JSON) in DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run without the supervisor (no latency histograms).
    #[arg(long)]
    pub no_supervisor: bool,
    /// No per-second supervisor line.
    #[arg(long)]
    pub quiet: bool,
    /// First run the OS baseline (plant.baseline_s of empty wake-ups on the plant's core, policy,
    /// priority and period), then the loop, and report the loop's overhead above it.
    #[arg(long)]
    pub baseline: bool,
}

struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
    /// It stopped and the run goes on without it (a controller handed over to another).
    done: bool,
}

impl Proc {
    fn tail(&self) -> String {
        let text = fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(8)..].join("\n")
    }
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the torqueloop executable")?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} not found beside {}; build the workspace (`cargo build --release --workspace`)",
            path.display(),
            exe.display()
        );
    }
    Ok(path)
}

/// Starts `name`; with `terminal` its stdout and stdin are the launcher's (the supervisor's
/// live view, and the swap commands typed into it), else stdout goes to its log.
fn spawn(name: &'static str, args: &[String], dir: &Path, terminal: bool) -> anyhow::Result<Proc> {
    let log = dir.join(format!("{name}.log"));
    let err = fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
    let (stdout, stdin) = if terminal {
        (Stdio::inherit(), Stdio::inherit())
    } else {
        (Stdio::from(err.try_clone()?), Stdio::null())
    };
    let child = Command::new(sibling(name)?)
        .args(args)
        .stdin(stdin)
        .stdout(stdout)
        .stderr(err)
        .spawn()
        .with_context(|| format!("cannot start {name}"))?;
    Ok(Proc {
        name,
        child,
        log,
        done: false,
    })
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

fn stop(p: &mut Proc, grace: Duration) {
    if let Ok(Some(_)) = p.child.try_wait() {
        return;
    }
    let _ = signal_process(p.child.id(), false);
    let until = Instant::now() + grace;
    while Instant::now() < until {
        if let Ok(Some(_)) = p.child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = p.child.kill();
    let _ = p.child.wait();
}

fn read_json(path: &Path) -> anyhow::Result<Value> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

/// Runs the three processes and returns the merged report.
pub fn launch(args: &RunArgs) -> anyhow::Result<Value> {
    let mut set = args.config.set.clone();
    if let Some(mode) = &args.mode {
        set.push(format!("plant.mode={mode}"));
    }
    if let Some(d) = args.duration {
        set.push(format!("loop.duration_s={d}"));
    }
    if args.baseline {
        set.push("plant.baseline=true".into());
    }
    let cfg = ConfigArgs {
        config: args.config.config.clone(),
        set,
    }
    .load()?;
    cfg.check_conditions()?;
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("torqueloop-run-{}", std::process::id())),
    };
    fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let config_path = dir.join("config.toml");
    fs::write(&config_path, cfg.to_toml()?)?;
    let base = vec!["--config".to_string(), config_path.display().to_string()];
    let out = vec!["--out".to_string(), dir.display().to_string()];
    let shutdown = Shutdown::install()?;

    let mut procs: Vec<Proc> = Vec::new();
    let supervised = !args.no_supervisor;
    let result = (|| -> anyhow::Result<()> {
        if supervised {
            let mut a = base.clone();
            a.extend(out.clone());
            if args.quiet || args.json {
                a.push("--quiet".into());
            }
            procs.push(spawn(
                "torqueloop-supervisor",
                &a,
                &dir,
                !(args.quiet || args.json),
            )?);
        }
        let mut a = base.clone();
        a.extend(out.clone());
        procs.push(spawn("torqueloop-controller", &a, &dir, false)?);
        let mut a = base.clone();
        a.extend(out.clone());
        if supervised {
            a.push("--wait-supervisor".into());
        }
        procs.push(spawn("torqueloop-plant", &a, &dir, false)?);
        let plant = procs.len() - 1;
        let mut interrupted = false;
        loop {
            if shutdown.requested() && !interrupted {
                interrupted = true;
                let _ = signal_process(procs[plant].child.id(), true);
            }
            for p in procs.iter_mut().filter(|p| !p.done) {
                if let Some(status) = p.child.try_wait()? {
                    // After a handover the launched controller may be stopped: another
                    // controller serves the instance, and the run goes on.
                    if p.name == "torqueloop-controller"
                        && status.success()
                        && torqueloop_proto::ipc::node_alive(
                            &cfg.ipc.instance,
                            torqueloop_proto::nodes::CONTROLLER,
                        )
                    {
                        eprintln!("torqueloop: the launched controller stopped; another controller serves instance `{}`, the run goes on", cfg.ipc.instance);
                        p.done = true;
                        continue;
                    }
                    if p.name == "torqueloop-plant" {
                        if status.success() {
                            return Ok(());
                        }
                        bail!(
                            "torqueloop-plant failed ({}):\n{}",
                            describe(status),
                            p.tail()
                        );
                    }
                    bail!(
                        "{} stopped before the run ended ({}):\n{}",
                        p.name,
                        describe(status),
                        p.tail()
                    );
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    })();
    // Stop in order: the plant has ended (or failed); then the controller, then the supervisor,
    // which drains the last records and writes its files.
    for name in [
        "torqueloop-plant",
        "torqueloop-controller",
        "torqueloop-supervisor",
    ] {
        if let Some(p) = procs.iter_mut().find(|p| p.name == name) {
            stop(p, Duration::from_secs(5));
        }
    }
    result?;

    // The figures come from the recorded cycles (trajectory.csv, cycles.csv), exactly as
    // `torqueloop report DIR` rebuilds them; the plant adds what only it knows.
    let mut report: Map<String, Value> = match torqueloop_report::rebuild(&dir)? {
        Value::Object(m) => m,
        _ => bail!("the rebuilt report is not an object"),
    };
    let plant = read_json(&dir.join("plant.json"))?;
    for key in [
        "final_tau",
        "cycles_per_s",
        "interrupted",
        "overruns",
        "publish_failures",
    ] {
        if let Some(v) = plant.get(key) {
            report.insert(key.into(), v.clone());
        }
    }
    let supervisor = if supervised {
        read_json(&dir.join("supervisor.json")).ok()
    } else {
        None
    };
    let controller = read_json(&dir.join("controller.json")).ok();
    if let Some(share) = supervisor
        .as_ref()
        .and_then(|s| s.get("cpu_share").cloned())
    {
        report.insert("supervisor_cpu_share".into(), share);
    }
    let latency = supervisor
        .as_ref()
        .and_then(|s| s.get("latency_ns").cloned())
        .unwrap_or_else(|| json!({}));
    report.insert("latency_ns".into(), latency);
    // Each process counts the heap allocations its loop made after the first cycle.
    let allocations =
        |v: &Option<Value>| v.as_ref().and_then(|v| v.get("loop_allocations").cloned());
    report.insert(
        "loop_allocations".into(),
        json!({
            "plant": plant.get("loop_allocations").cloned(),
            "controller": allocations(&controller),
            "supervisor": allocations(&supervisor),
            "supervisor_record_path": supervisor.as_ref().and_then(|s| s.get("record_path_allocations").cloned()),
        }),
    );
    report.insert("out_dir".into(), json!(dir.display().to_string()));
    let value = Value::Object(report);
    if args.out.is_some() {
        crate::plot_cmd::draw(&dir, &torqueloop_report::Stage::ALL)?;
    }
    fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&value)? + "\n",
    )?;
    Ok(value)
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let report = launch(args)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    print_report(&report)?;
    Ok(ExitCode::SUCCESS)
}

/// The text form of a run's JSON report (`torqueloop run` and `torqueloop report`).
pub fn print_report(report: &Value) -> anyhow::Result<()> {
    let metrics: torqueloop_sim::Metrics = serde_json::from_value(report.clone())?;
    print!("{}", crate::sim_cmd::text_report(&metrics));
    let num = |k: &str| report.get(k).and_then(Value::as_u64).unwrap_or(0);
    println!("mode:           {}", report["mode"].as_str().unwrap_or("?"));
    println!(
        "deadline misses {}, rejected commands {}, safe-torque cycles {}",
        num("deadline_misses"),
        num("rejected_commands"),
        num("safe_torque_cycles")
    );
    if let Some(lat) = report["latency_ns"].as_object() {
        for (stage, s) in lat {
            let us = |k: &str| s.get(k).and_then(Value::as_u64).unwrap_or(0) as f64 / 1e3;
            println!(
                "{stage:<22} p50 {:>8.1}  p90 {:>8.1}  p99 {:>8.1}  p99.9 {:>8.1}  p99.99 {:>8.1}  max {:>9.1} us  ({} values)",
                us("p50"),
                us("p90"),
                us("p99"),
                us("p999"),
                us("p9999"),
                us("max"),
                s.get("count").and_then(Value::as_u64).unwrap_or(0)
            );
        }
    }
    if let (Some(base), Some(run), Some(over)) = (
        report.get("baseline"),
        report.get("loop_timing"),
        report.get("overhead_ns"),
    ) {
        println!("OS baseline vs loop (µs)      p50      p90      p99    p99.9   p99.99      max   miss rate");
        for stage in ["tick_lateness", "period_jitter"] {
            let row = |label: &str, v: &Value, rate: Option<f64>| {
                let f = |k: &str| v[k].as_f64().unwrap_or(0.0) / 1e3;
                println!(
                    "  {stage:<14} {label:<9} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}   {}",
                    f("p50"),
                    f("p90"),
                    f("p99"),
                    f("p999"),
                    f("p9999"),
                    f("max"),
                    rate.map_or(String::new(), |r| format!("{:.4} %", r * 100.0))
                );
            };
            row(
                "baseline",
                &base[stage],
                (stage == "tick_lateness")
                    .then(|| base["deadline_miss_rate"].as_f64().unwrap_or(0.0)),
            );
            row(
                "loop",
                &run[stage],
                (stage == "tick_lateness")
                    .then(|| run["deadline_miss_rate"].as_f64().unwrap_or(0.0)),
            );
            row("overhead", &over[stage], None);
        }
    }
    if let Some(dir) = report["out_dir"].as_str() {
        println!("files:          {dir}");
    }
    Ok(())
}
