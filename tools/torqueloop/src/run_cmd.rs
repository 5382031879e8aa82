//! `torqueloop run`: start the supervisor, the controller and the plant with one config, watch
//! them for the run, stop them in the right order, and print the report.
//!
//! The launcher supervises its children:
//!
//! * each child runs in its own process group, so a terminal's Ctrl-C (SIGINT to the
//!   foreground group) reaches only the launcher, which then stops them in order: the plant
//!   first with SIGINT (it writes its files and applies zero torque), then the controller, then
//!   the supervisor (which drains the last records). SIGTERM to the launcher does the same; a
//!   second signal kills the children at once;
//! * each child gets `SIGTERM` when the launcher dies ([`torqueloop_rt::process::die_with_parent`]),
//!   so a `kill -9` of the launcher leaves no loop running;
//! * a dead supervisor is restarted with `--resume` (up to [`SUPERVISOR_MAX_RESTARTS`] times);
//!   the loop does not depend on it;
//! * a dead controller leaves the plant to hold and then go safe; `--restart on-failure` (the
//!   default) brings one back with the same arguments, up to `--max-restarts`;
//! * the plant dying ends the run: the others are stopped and the report is rebuilt from the
//!   files, with the plant's failure, and the launcher exits non-zero;
//! * a second run on the same instance is refused before any of its processes starts (an
//!   exclusive per-instance lock held for the whole run, [`torqueloop_rt::process::InstanceLock`],
//!   and no live plant node on the instance).
//!
//! Every restart is listed in the report (`restarts`).

use crate::sim_cmd::ConfigArgs;
use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use serde_json::{json, Value};
use std::fs;
use std::io::{BufRead, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitCode, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use torqueloop_proto::{nodes, NoticeKind};
use torqueloop_report::artifacts::{
    read_json_if_present, ControllerFile, PlantFile, SupervisorFile, CONTROLLER_JSON, PLANT_JSON,
    SUPERVISOR_JSON,
};
use torqueloop_report::run_report::{
    Launched, LoopAllocations, PlantEnd, Restart as RestartRecord, RunReport,
};
use torqueloop_rt::process::{die_with_parent, InstanceLock, LockError};
use torqueloop_rt::{signal_process, Shutdown};

/// How many times a dead supervisor is restarted in one run.
pub const SUPERVISOR_MAX_RESTARTS: u32 = 10;
/// How long the plant has to stop after SIGINT before it is killed.
const PLANT_STOP_GRACE: Duration = Duration::from_secs(10);
/// How long the controller and the supervisor have to stop after SIGTERM.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// The wait before a dead process's first restart; each further restart of it waits twice as
/// long as the one before, up to [`RESTART_BACKOFF_MAX`].
pub const RESTART_BACKOFF_FIRST: Duration = Duration::from_millis(100);
/// The longest wait before a restart.
pub const RESTART_BACKOFF_MAX: Duration = Duration::from_secs(2);
/// `--max-restarts` at most: each controller start writes a keyed board of its own, and the
/// plant opens them all at start-up.
pub const MAX_CONTROLLER_RESTARTS: u32 = torqueloop_plant::trust::MAX_BOARDS_PER_SOURCE - 1;

/// The wait before restart number `n` (1 for the first) of one process.
pub fn restart_backoff(n: u32) -> Duration {
    let doublings = n.saturating_sub(1).min(16);
    (RESTART_BACKOFF_FIRST * (1u32 << doublings)).min(RESTART_BACKOFF_MAX)
}

/// When the launcher brings a dead controller back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RestartPolicy {
    /// Never: the plant holds, then applies safe torque until the run ends.
    Never,
    /// When it was killed, failed, or stopped while no other controller serves the instance.
    OnFailure,
}

/// `torqueloop run` arguments.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Run in real time or in lockstep (simulated time, deterministic); overrides plant.mode.
    #[arg(long, value_enum)]
    pub mode: Option<torqueloop_config::RunMode>,
    /// Run length in seconds (overrides loop.duration_s); 0 runs until stopped (Ctrl-C or SIGTERM).
    #[arg(long, allow_negative_numbers = true, value_parser = crate::client::parse_duration_s)]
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
    /// Bring a dead controller back (`on-failure`) or leave the plant on safe torque (`never`).
    #[arg(long, value_enum, default_value_t = RestartPolicy::OnFailure)]
    pub restart: RestartPolicy,
    /// Restarts of the controller allowed in one run (with `--restart on-failure`; at most 63).
    #[arg(long, value_name = "N", default_value_t = 3,
          value_parser = clap::value_parser!(u32).range(0..=i64::from(MAX_CONTROLLER_RESTARTS)))]
    pub max_restarts: u32,
    /// Record the run to FILE (MCAP) instead of run.mcap in the run directory.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket protocol) on ADDR, e.g. 127.0.0.1:8765 or :8765
    /// (loopback unless live.allow_remote = true); the supervisor serves it.
    #[arg(long, value_name = "ADDR", value_parser = parse_live)]
    pub live: Option<std::net::SocketAddr>,
    /// Real-time settings picked from this host: the loop on the last two cores (or the two
    /// isolated ones), SCHED_FIFO 80 (plant) and 70 (controller), memory locked. `--set rt.…`
    /// after it still wins.
    #[arg(long)]
    pub rt: bool,
    /// Which controller drives the plant: the built-in hard-loop controller, or an external
    /// one the run waits for (docs/running.md, "An external controller").
    #[arg(long, value_enum, default_value_t = ControllerChoice::Builtin)]
    pub controller: ControllerChoice,
    /// Keep the scratch directory of a run without --out (it is removed at the end otherwise).
    #[arg(long)]
    pub keep: bool,
}

/// `torqueloop run --controller`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerChoice {
    /// `torqueloop-controller`, started, bound and restarted by the launcher.
    Builtin,
    /// None is started: the plant (unbound, reading the plain command boards) waits for an
    /// external controller of `ipc.active_source`, such as clients/python's example.
    External,
}

fn parse_live(text: &str) -> Result<std::net::SocketAddr, String> {
    torqueloop_live::parse_listen(text).map_err(|e| e.to_string())
}

/// The supervisor's stdin: the launcher's stdin is forwarded to whichever supervisor runs, so
/// that swap commands typed into the terminal reach it while it stays out of the terminal's
/// process group.
type Feed = Arc<Mutex<Option<ChildStdin>>>;

struct Proc {
    name: &'static str,
    args: Vec<String>,
    terminal: bool,
    child: Child,
    log: PathBuf,
    /// It stopped and the run goes on without it.
    done: bool,
    restarts: u32,
    /// It stopped and will be started again at this instant (the restart backoff); the index
    /// of the report's restart record to complete then.
    pending: Option<(Instant, usize)>,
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

/// Starts `name` in its own process group, dying with the launcher. With `terminal` its stdout
/// is the launcher's and its stdin the feed (the supervisor's live view, and the swap commands
/// typed into it), else stdout goes to its log. `append` keeps the log of an earlier instance.
fn start(
    name: &'static str,
    args: &[String],
    dir: &Path,
    terminal: bool,
    append: bool,
    feed: &Feed,
) -> anyhow::Result<(Child, PathBuf)> {
    let log = dir.join(format!("{name}.log"));
    let err = fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(append)
        .truncate(!append)
        .open(&log)
        .with_context(|| format!("cannot create {}", log.display()))?;
    let (stdout, stdin) = if terminal {
        (Stdio::inherit(), Stdio::piped())
    } else {
        (Stdio::from(err.try_clone()?), Stdio::null())
    };
    let mut cmd = Command::new(sibling(name)?);
    cmd.args(args)
        .stdin(stdin)
        .stdout(stdout)
        .stderr(err)
        .process_group(0);
    die_with_parent(&mut cmd);
    let mut child = cmd
        .spawn()
        .with_context(|| format!("cannot start {name}"))?;
    if let Some(stdin) = child.stdin.take() {
        *feed.lock().unwrap_or_else(|e| e.into_inner()) = Some(stdin);
    }
    Ok((child, log))
}

fn spawn(
    name: &'static str,
    args: Vec<String>,
    dir: &Path,
    terminal: bool,
    feed: &Feed,
) -> anyhow::Result<Proc> {
    let (child, log) = start(name, &args, dir, terminal, false, feed)?;
    Ok(Proc {
        name,
        args,
        terminal,
        child,
        log,
        done: false,
        restarts: 0,
        pending: None,
    })
}

/// Forwards the launcher's stdin, line by line, to the supervisor of the moment; at its end the
/// supervisor's stdin is closed, as it would be without the launcher in between.
fn forward_stdin(feed: Feed) {
    let _ = std::thread::Builder::new()
        .name("stdin".into())
        .spawn(move || {
            let mut line = String::new();
            let stdin = std::io::stdin();
            let mut stdin = stdin.lock();
            while matches!(stdin.read_line(&mut line), Ok(n) if n > 0) {
                if let Some(w) = feed.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
                    let _ = w.write_all(line.as_bytes());
                    let _ = w.flush();
                }
                line.clear();
            }
            *feed.lock().unwrap_or_else(|e| e.into_inner()) = None;
        });
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

/// Asks `p` to stop (SIGINT with `interrupt`, else SIGTERM), waits up to `grace`, then kills it.
fn stop(p: &mut Proc, interrupt: bool, grace: Duration) {
    if let Ok(Some(_)) = p.child.try_wait() {
        return;
    }
    let _ = signal_process(p.child.id(), interrupt);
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

/// Refuses a second run on `instance`: takes the instance's lock (held by the returned guard for
/// the whole run) and checks that no plant started by hand is alive on it.
fn claim_instance(instance: &str) -> anyhow::Result<InstanceLock> {
    let lock = match InstanceLock::acquire(instance) {
        Ok(lock) => lock,
        Err(LockError::Held { path, pid }) => bail!(
            "instance `{instance}` is already running (launcher pid {} holds {}): stop it first, or give this run another ipc.instance",
            pid.map_or_else(|| "?".to_string(), |p| p.to_string()),
            path.display()
        ),
        Err(e) => bail!("cannot claim instance `{instance}` for this run: {e}"),
    };
    if torqueloop_proto::ipc::node_alive(instance, nodes::PLANT) {
        bail!(
            "instance `{instance}` is already running (a torqueloop-plant is alive on it): stop it first, or give this run another ipc.instance"
        );
    }
    Ok(lock)
}

/// How the watched run ended.
enum Ending {
    /// The plant ran its duration and exited cleanly.
    Finished,
    /// A signal asked for a stop; the plant stopped cleanly.
    Interrupted,
    /// The plant died or failed: the message says how.
    PlantFailed(String),
    /// The launched controller could not be started before the loop began: the plant was
    /// stopped before its first cycle.
    NoController(String),
    /// A second signal: every child was killed.
    Killed,
}

/// Watches the children until the run ends, restarting the supervisor and (by policy) the
/// controller; `restarts` collects every restart made or declined.
#[allow(clippy::too_many_arguments)]
fn watch(
    procs: &mut [Proc],
    args: &RunArgs,
    instance: &str,
    dir: &Path,
    key_file: &Path,
    shutdown: &Shutdown,
    feed: &Feed,
    restarts: &mut Vec<RestartRecord>,
    notifier: &mut Option<crate::systemd::Notifier>,
) -> anyhow::Result<Ending> {
    let started = Instant::now();
    let plant = procs
        .iter()
        .position(|p| p.name == nodes::PLANT)
        .context("no plant was started")?;
    let mut stopping: Option<Instant> = None;
    let mut rt_announced: Vec<&str> = Vec::new();
    loop {
        if let Some(n) = notifier {
            n.poll();
        }
        // What each process was granted of its real-time settings, once, as it sets up.
        for process in ["plant", "controller", "supervisor"] {
            // Only the processes this launcher started write one.
            let started = procs.iter().any(|p| p.name.ends_with(process));
            if args.quiet || args.json || !started || rt_announced.contains(&process) {
                continue;
            }
            let path = dir.join(torqueloop_report::artifacts::rt_json(process));
            if let Ok(Some(grants)) = read_json_if_present::<Value>(&path) {
                eprintln!("torqueloop: rt {process}: {}", grants_line(&grants));
                rt_announced.push(process);
            }
        }
        if shutdown.take() {
            if stopping.is_some() {
                eprintln!("torqueloop: second interrupt: killing every process of the run now");
                for p in procs.iter_mut() {
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                }
                return Ok(Ending::Killed);
            }
            if !args.quiet && !args.json {
                eprintln!("torqueloop: stopping (the plant first, then the controller and the supervisor); interrupt again to stop at once");
            }
            stopping = Some(Instant::now());
            let _ = signal_process(procs[plant].child.id(), true);
        }
        if stopping.is_some_and(|t| t.elapsed() > PLANT_STOP_GRACE) {
            let _ = procs[plant].child.kill();
        }
        if let Some(status) = procs[plant].child.try_wait()? {
            // A plant that ended without control says so by its exit status; the run's report
            // judges that from plant.json (`control_lost`), so it is no failure of the plant.
            let lost_control =
                status.code() == Some(i32::from(torqueloop_plant::LOST_CONTROL_EXIT));
            if status.success() || lost_control {
                return Ok(if stopping.is_some() {
                    Ending::Interrupted
                } else {
                    Ending::Finished
                });
            }
            return Ok(Ending::PlantFailed(format!(
                "torqueloop-plant failed ({}):\n{}",
                describe(status),
                procs[plant].tail()
            )));
        }
        for p in procs
            .iter_mut()
            .filter(|p| !p.done && p.name != nodes::PLANT)
        {
            if let Some((at, record)) = p.pending {
                if stopping.is_some() {
                    restarts[record].not_restarted_because =
                        Some("the run was stopped during the restart back-off".into());
                    p.done = true;
                    p.pending = None;
                    continue;
                }
                if Instant::now() < at {
                    continue;
                }
                p.pending = None;
                let a = next_args(p, key_file);
                let limit = restart_limit(p.name, args);
                match start(p.name, &a, dir, p.terminal, true, feed) {
                    Ok((child, _)) => {
                        p.child = child;
                        p.args = a;
                        p.restarts += 1;
                        restarts[record].restarted = true;
                        eprintln!(
                            "torqueloop: restarted {} ({} of {limit}) after {:.2} s",
                            p.name,
                            p.restarts,
                            restarts[record].backoff_s.unwrap_or(0.0)
                        );
                    }
                    Err(e) => {
                        eprintln!("torqueloop: {} could not be restarted: {e:#}", p.name);
                        restarts[record].not_restarted_because = Some(format!("{e:#}"));
                        p.done = true;
                    }
                }
                continue;
            }
            let Some(status) = p.child.try_wait()? else {
                continue;
            };
            if stopping.is_some() {
                p.done = true;
                continue;
            }
            // After a handover the launched controller may be stopped: another controller
            // serves the instance, and the run goes on.
            if p.name == nodes::CONTROLLER
                && status.success()
                && torqueloop_proto::ipc::node_alive(instance, nodes::CONTROLLER)
            {
                eprintln!("torqueloop: the launched controller stopped; another controller serves instance `{instance}`, the run goes on");
                p.done = true;
                continue;
            }
            let at_s = started.elapsed().as_secs_f64();
            let allowed = p.name == nodes::SUPERVISOR || args.restart == RestartPolicy::OnFailure;
            let limit = restart_limit(p.name, args);
            let why_not = if p.name == nodes::SUPERVISOR {
                ""
            } else {
                "; the plant holds, then applies safe torque"
            };
            let mut record = RestartRecord {
                process: p.name,
                at_s,
                status: describe(status),
                restarted: false,
                not_restarted_because: None,
                backoff_s: None,
            };
            if !allowed || p.restarts >= limit {
                let reason = if allowed {
                    format!("it was restarted {limit} times already (--max-restarts)")
                } else {
                    "--restart never".to_string()
                };
                eprintln!(
                    "torqueloop: {} stopped at {at_s:.2} s ({}); not restarted ({reason}){why_not}:\n{}",
                    p.name,
                    record.status,
                    p.tail()
                );
                record.not_restarted_because = Some(reason);
                p.done = true;
                restarts.push(record);
                continue;
            }
            // Back off, so that a process that cannot start does not spin through its budget.
            let backoff = restart_backoff(p.restarts + 1);
            record.backoff_s = Some(backoff.as_secs_f64());
            eprintln!(
                "torqueloop: {} stopped at {at_s:.2} s ({}); restarting it in {:.2} s{why_not} meanwhile",
                p.name,
                record.status,
                backoff.as_secs_f64()
            );
            restarts.push(record);
            p.pending = Some((Instant::now() + backoff, restarts.len() - 1));
        }
        // The launched controller is gone for good before the loop began: nothing would drive
        // the arm, so the loop never starts.
        if let Some(c) = procs
            .iter()
            .find(|p| p.name == nodes::CONTROLLER && p.done && p.pending.is_none())
        {
            if stopping.is_none() && !dir.join(PLANT_JSON).exists() {
                let why = format!(
                    "torqueloop-controller could not start, so the loop was not started (the drives stay at zero torque):\n{}",
                    c.tail()
                );
                let _ = signal_process(procs[plant].child.id(), true);
                return Ok(Ending::NoController(why));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Restarts allowed for `name` in one run.
fn restart_limit(name: &str, args: &RunArgs) -> u32 {
    if name == nodes::SUPERVISOR {
        SUPERVISOR_MAX_RESTARTS
    } else {
        args.max_restarts
    }
}

/// The arguments of `p`'s next start: a supervisor resumes its files; a controller writes the
/// next keyed board (each start has its own, so a restart can neither be raced nor run out of
/// writer generations).
fn next_args(p: &Proc, key_file: &Path) -> Vec<String> {
    let mut a = p.args.clone();
    if p.name == nodes::SUPERVISOR && !a.iter().any(|x| x == "--resume") {
        a.push("--resume".into());
    }
    if p.name == nodes::CONTROLLER {
        a = controller_args(&strip_board(a), key_file, p.restarts + 1);
    }
    a
}

/// `args` without `--key-file F --board N`.
fn strip_board(args: Vec<String>) -> Vec<String> {
    let mut out = Vec::with_capacity(args.len());
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        if a == "--key-file" || a == "--board" {
            it.next();
        } else {
            out.push(a);
        }
    }
    out
}

/// The controller's arguments for its start number `board` (0 first) of this run.
fn controller_args(base: &[String], key_file: &Path, board: u32) -> Vec<String> {
    let mut a = base.to_vec();
    a.extend([
        "--key-file".to_string(),
        key_file.display().to_string(),
        "--board".to_string(),
        board.to_string(),
    ]);
    a
}

/// The run key of one launch: an owner-only file beside the instance lock, removed when the
/// run ends (a key left by a launcher that was killed is replaced: the lock is ours).
struct KeyFile {
    path: PathBuf,
}

impl KeyFile {
    fn create(instance: &str) -> anyhow::Result<(Self, torqueloop_proto::bind::RunKey)> {
        let path = InstanceLock::key_path(instance);
        let key = torqueloop_proto::bind::RunKey::generate().context("cannot make a run key")?;
        match fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("cannot remove {}", path.display())),
        }
        key.write_new(&path)?;
        Ok((Self { path }, key))
    }
}

/// The scratch directory of a run without `--out` (and without `--keep`): removed when the run
/// ends, however it ends.
struct Scratch {
    dir: Option<PathBuf>,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(dir) = &self.dir {
            let _ = fs::remove_dir_all(dir);
        }
    }
}

impl Drop for KeyFile {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// The run's report: the figures from the recorded cycles (trajectory.csv, cycles.csv), exactly
/// as `torqueloop report DIR` rebuilds them, plus what only the processes know.
fn merged_report(
    dir: &Path,
    supervised: bool,
    plant_required: bool,
    restarts: Vec<RestartRecord>,
) -> anyhow::Result<RunReport> {
    let mut report = torqueloop_report::rebuild_report(dir)?;
    let plant: Option<PlantFile> = match read_json_if_present(&dir.join(PLANT_JSON)) {
        Ok(None) if plant_required => bail!(
            "{} holds no plant.json: the plant wrote nothing",
            dir.display()
        ),
        Ok(p) => p,
        Err(e) if plant_required => return Err(e.into()),
        Err(_) => None,
    };
    let supervisor: Option<SupervisorFile> = if supervised {
        read_json_if_present(&dir.join(SUPERVISOR_JSON))
            .ok()
            .flatten()
    } else {
        None
    };
    let controller: Option<ControllerFile> = read_json_if_present(&dir.join(CONTROLLER_JSON))
        .ok()
        .flatten();
    // latency_ns stays the rebuilt one: cycles.csv holds every supervisor's records (a restarted
    // one appends), supervisor.json only the last one's.
    report.launched = Some(Launched {
        plant: plant.as_ref().map(|p| PlantEnd {
            final_tau: p.final_tau.clone(),
            cycles_per_s: p.cycles_per_s,
            overruns: p.overruns,
            publish_failures: p.publish_failures,
            sample_resends: p.sample_resends,
        }),
        interrupted: plant.as_ref().map(|p| p.interrupted),
        supervisor_cpu_share: supervisor.as_ref().map(|s| s.cpu_share),
        // Each process counts the heap allocations its loop made after the first cycle.
        loop_allocations: LoopAllocations {
            plant: plant.as_ref().map(|p| p.loop_allocations),
            controller: controller.as_ref().map(|c| c.loop_allocations),
            supervisor: supervisor.as_ref().map(|s| s.loop_allocations),
            supervisor_record_path: supervisor.as_ref().map(|s| s.record_path_allocations),
        },
        restarts,
        plant_failure: None,
        control_lost: None,
        out_dir: Some(dir.display().to_string()),
        scratch_removed: None,
    });
    Ok(report)
}

/// A run's result: the report (when one could be built) and, when the run failed, why.
pub struct Outcome {
    /// The report, also written to report.json.
    pub report: Option<RunReport>,
    /// Why the run failed (the plant died, or the run was killed), if it did.
    pub failure: Option<String>,
}

/// Runs the three processes, watches them, and returns the merged report.
pub fn launch(args: &RunArgs) -> anyhow::Result<Outcome> {
    let mut set = args.config.set.clone();
    if let Some(mode) = args.mode {
        set.push(torqueloop_config::cli::set_enum("plant.mode", mode));
    }
    if let Some(d) = args.duration {
        set.push(crate::client::duration_override(d));
    }
    if args.baseline {
        set.push("plant.baseline=true".into());
    }
    if args.rt {
        let (preset, line) = crate::rt_preset::overrides()?;
        // The preset first: a --set of the same key comes later and wins.
        set.splice(0..0, preset);
        if !args.quiet && !args.json {
            eprintln!("torqueloop: {line}");
        }
    }
    if args.out.is_none() && args.record.is_none() {
        // The files of a run without --out go to a scratch directory: no recording there,
        // which would grow by ~0.35 KB a cycle for nobody (unless --set record.mcap=true,
        // which comes later and wins).
        set.insert(0, "record.mcap=false".into());
    }
    let cfg = ConfigArgs {
        config: args.config.config.clone(),
        set,
        robot: args.config.robot.clone(),
        tip: args.config.tip.clone(),
    }
    .load()?;
    // The arm and its law, checked before anything starts (the children resolve them again).
    let rig = torqueloop_cycle::Rig::of(&cfg)?;
    rig.law(&cfg)?;
    if !rig.is_paper() && !args.quiet && !args.json {
        eprintln!(
            "torqueloop: {}",
            crate::sim_cmd::tuned_gains_line(&rig, &cfg)
        );
    }
    crate::rt_preset::check_cores(&cfg)?;
    for w in crate::rt_preset::warnings(&cfg) {
        eprintln!("torqueloop: warning: {w}");
    }
    let external = args.controller == ControllerChoice::External;
    let instance = cfg.ipc.instance.clone();
    // Before anything is written or started: a second run must not touch the first one.
    let _lock = claim_instance(&instance)?;
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("torqueloop-run-{}", std::process::id())),
    };
    fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // Every sample, command and the configuration are in there: the owner's only.
    torqueloop_rt::process::owner_only_dir(&dir)
        .with_context(|| format!("cannot make {} owner-only", dir.display()))?;
    // A reused --out must not show an earlier run's grants.
    for process in ["plant", "controller", "supervisor"] {
        let _ = fs::remove_file(dir.join(torqueloop_report::artifacts::rt_json(process)));
    }
    let mut scratch = Scratch {
        dir: (args.out.is_none() && !args.keep).then(|| dir.clone()),
    };
    let (key_file, _key) = KeyFile::create(&instance)?;
    let config_path = dir.join("config.toml");
    fs::write(&config_path, cfg.to_toml()?)?;
    let mut base = vec!["--config".to_string(), config_path.display().to_string()];
    base.extend(["--out".to_string(), dir.display().to_string()]);
    if args.live.is_some() && args.no_supervisor {
        anyhow::bail!("--live is served by the supervisor: leave out --no-supervisor");
    }
    let shutdown = Shutdown::install()?;
    let feed: Feed = Arc::new(Mutex::new(None));

    let mut procs: Vec<Proc> = Vec::new();
    let mut restarts = Vec::new();
    let supervised = !args.no_supervisor;
    let terminal = !(args.quiet || args.json);
    let ending = (|| -> anyhow::Result<Ending> {
        if supervised {
            let mut a = base.clone();
            if !terminal {
                a.push("--quiet".into());
            }
            if let Some(addr) = args.live {
                a.extend(["--live".to_string(), addr.to_string()]);
            }
            procs.push(spawn(nodes::SUPERVISOR, a, &dir, terminal, &feed)?);
            if terminal {
                forward_stdin(Arc::clone(&feed));
            }
        }
        if !external {
            procs.push(spawn(
                nodes::CONTROLLER,
                controller_args(&base, &key_file.path, 0),
                &dir,
                false,
                &feed,
            )?);
        }
        let mut a = base.clone();
        if supervised {
            a.push("--wait-supervisor".into());
        }
        if external {
            // No key: the plant reads the plain boards, and applies whoever writes the active
            // source's (docs/running.md says what that trusts).
            eprintln!(
                "torqueloop: waiting up to {:.0} s for an external controller of source {} on instance `{instance}` (its command board {}; ipc.startup_timeout_s)",
                cfg.ipc.startup_timeout_s,
                cfg.ipc.active_source,
                torqueloop_proto::services::command(&instance, cfg.ipc.active_source),
            );
        } else {
            // The plant applies only the keyed boards written by this launcher's children: one
            // board per controller start the run allows.
            a.extend([
                "--key-file".to_string(),
                key_file.path.display().to_string(),
                "--boards-per-source".to_string(),
                (args.max_restarts + 1).to_string(),
                "--controllers-of".to_string(),
                std::process::id().to_string(),
            ]);
        }
        if let Some(file) = &args.record {
            let file = std::path::absolute(file).unwrap_or_else(|_| file.clone());
            a.extend(["--record".to_string(), file.display().to_string()]);
        }
        procs.push(spawn(nodes::PLANT, a, &dir, false, &feed)?);
        let mut notifier = crate::systemd::Notifier::from_env(&instance);
        let ending = watch(
            &mut procs,
            args,
            &instance,
            &dir,
            &key_file.path,
            &shutdown,
            &feed,
            &mut restarts,
            &mut notifier,
        );
        if let Some(n) = notifier {
            n.stopping();
        }
        ending
    })();
    // Stop in order: the plant has ended (or failed); then the controller, then the supervisor,
    // which drains the last records and writes its files.
    for (name, interrupt, grace) in [
        (nodes::PLANT, true, PLANT_STOP_GRACE),
        (nodes::CONTROLLER, false, STOP_GRACE),
        (nodes::SUPERVISOR, false, STOP_GRACE),
    ] {
        if let Some(p) = procs.iter_mut().find(|p| p.name == name) {
            stop(p, interrupt, grace);
        }
    }
    // Every process of the run has stopped: iceoryx2 0.10 keeps the instance's management file
    // (and a killed node's files) in /dev/shm; nothing of the instance stays. Skipped while any
    // other process of the instance (a hand-started standby) still runs.
    // An external controller leaves when it sees the plant gone: it gets a moment.
    let clean_until = Instant::now() + Duration::from_secs(2);
    loop {
        match torqueloop_proto::clean::clean_instance(&instance) {
            Err(torqueloop_proto::clean::CleanError::InUse { .. })
                if Instant::now() < clean_until =>
            {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => {
                if !args.quiet && !args.json {
                    eprintln!("torqueloop: left the instance's iceoryx2 files: {e}");
                }
                break;
            }
            Ok(_) => break,
        }
    }
    let ending = ending?;
    let interrupted = matches!(ending, Ending::Interrupted);
    let failure = match ending {
        Ending::Finished | Ending::Interrupted => None,
        Ending::PlantFailed(why) | Ending::NoController(why) => Some(why),
        Ending::Killed => {
            // Stopped at once: the files stay, for `report` to rebuild.
            scratch.dir = None;
            return Ok(Outcome {
                report: None,
                failure: Some(format!(
                    "stopped at once by a second interrupt; `torqueloop report {}` rebuilds what reached the files",
                    dir.display()
                )),
            });
        }
    };
    let budget_spent = restarts
        .iter()
        .any(|r| r.process == nodes::CONTROLLER && !r.restarted);
    let mut report = match merged_report(&dir, supervised, failure.is_none(), restarts) {
        Ok(r) => r,
        Err(e) => match failure {
            Some(why) => {
                return Ok(Outcome {
                    report: None,
                    failure: Some(format!(
                        "{why}\nand no report could be rebuilt from {}: {e:#}",
                        dir.display()
                    )),
                })
            }
            None => return Err(e),
        },
    };
    let launched = report
        .launched
        .as_mut()
        .expect("merged_report fills what the launcher knows");
    if interrupted {
        launched.interrupted = Some(true);
    }
    launched.plant_failure.clone_from(&failure);
    // A run that lost control never exits 0: it ended without a valid command applied, or its
    // controller died and was not brought back.
    let ended_uncontrolled = report.control.as_ref().is_some_and(|c| !c.ended_in_control);
    let mut lost = Vec::new();
    if ended_uncontrolled {
        lost.push("it ended at safe torque, after 0.1 s or more without a valid command");
    }
    if budget_spent {
        lost.push("the controller died and was not restarted");
    }
    let control_lost = (!lost.is_empty()).then(|| {
        format!(
            "the run lost control of the arm: {}; see `uncontrolled` and `restarts` in the report",
            lost.join(", and ")
        )
    });
    if let Some(launched) = report.launched.as_mut() {
        launched.control_lost.clone_from(&control_lost);
    }
    let failure = failure.or(control_lost);
    if args.out.is_some() && failure.is_none() {
        // Plots are a view of the files: one that cannot be drawn (a full disk) is said, and
        // the report still comes.
        if let Err(e) = crate::plot_cmd::draw(&dir, &torqueloop_report::Stage::ALL) {
            eprintln!("torqueloop: plots not drawn: {e:#}");
        }
    }
    // A report.json the disk refuses: the report is still printed, and the run fails.
    let failure = match fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&report.to_json())? + "\n",
    ) {
        Ok(()) => failure,
        Err(e) => failure.or_else(|| {
            Some(format!(
                "{}: {e}; the report above is complete, only its file is missing",
                dir.join("report.json").display()
            ))
        }),
    };
    if let (Some(_), Some(launched)) = (&scratch.dir, report.launched.as_mut()) {
        launched.out_dir = None;
        launched.scratch_removed = Some(dir.display().to_string());
    }
    drop(scratch);
    Ok(Outcome {
        report: Some(report),
        failure,
    })
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let outcome = launch(args)?;
    if let Some(report) = &outcome.report {
        if args.json {
            println!("{}", serde_json::to_string(&report.to_json())?);
        } else {
            print_report(report);
        }
    }
    match outcome.failure {
        None => Ok(ExitCode::SUCCESS),
        Some(why) => bail!("{why}"),
    }
}

/// One line of what the OS granted and refused of one process's `rt-<process>.json`.
pub fn grants_line(grants: &Value) -> String {
    let items = grants["items"].as_array().map_or(&[][..], Vec::as_slice);
    if items.is_empty() {
        return "nothing asked (unpinned, SCHED_OTHER)".into();
    }
    items
        .iter()
        .map(|i| {
            let label = i["label"].as_str().unwrap_or("?");
            if i["granted"] == json!(true) {
                format!("{label}: granted")
            } else {
                format!("{label}: REFUSED ({})", i["detail"].as_str().unwrap_or(""))
            }
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The text form of a run's report (`torqueloop run` and `torqueloop report`).
pub fn print_report(report: &RunReport) {
    print!(
        "{}",
        crate::sim_cmd::text_report(&report.metrics, report.arm.builtin)
    );
    let counts = &report.counts;
    println!("mode:           {}", report.mode);
    println!(
        "deadline misses {}, rejected commands {}, safe-torque cycles {}",
        counts.deadline_misses, counts.rejected_commands, counts.safe_torque_cycles
    );
    let us = |ns: u64| ns as f64 / 1e3;
    for (stage, s) in &counts.latency_ns {
        println!(
            "{stage:<22} p50 {:>8.1}  p90 {:>8.1}  p99 {:>8.1}  p99.9 {:>8.1}  p99.99 {:>8.1}  max {:>9.1} us  ({} values)",
            us(s.p50),
            us(s.p90),
            us(s.p99),
            us(s.p999),
            us(s.p9999),
            us(s.max),
            s.count
        );
    }
    if let Some(t) = &report.timing {
        println!("OS baseline vs loop (µs)      p50      p90      p99    p99.9   p99.99      max   miss rate");
        let row = |stage: &str, label: &str, p: [f64; 6], rate: Option<f64>| {
            println!(
                "  {stage:<14} {label:<9} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}   {}",
                p[0] / 1e3,
                p[1] / 1e3,
                p[2] / 1e3,
                p[3] / 1e3,
                p[4] / 1e3,
                p[5] / 1e3,
                rate.map_or(String::new(), |r| format!("{:.4} %", r * 100.0))
            );
        };
        let of = |p: &torqueloop_report::Percentiles| {
            [p.p50, p.p90, p.p99, p.p999, p.p9999, p.max].map(|v| v as f64)
        };
        let over = |o: &torqueloop_report::Overhead| {
            [o.p50, o.p90, o.p99, o.p999, o.p9999, o.max].map(|v| v as f64)
        };
        let (base, run) = (&t.baseline, &t.loop_timing);
        let stage = "tick_lateness";
        row(
            stage,
            "baseline",
            of(&base.tick_lateness),
            Some(base.deadline_miss_rate),
        );
        row(
            stage,
            "loop",
            of(&run.tick_lateness),
            Some(run.deadline_miss_rate),
        );
        row(stage, "overhead", over(&t.overhead_ns.tick_lateness), None);
        let stage = "period_jitter";
        row(stage, "baseline", of(&base.period_jitter), None);
        row(stage, "loop", of(&run.period_jitter), None);
        row(stage, "overhead", over(&t.overhead_ns.period_jitter), None);
    }
    let launched = report.launched.as_ref();
    if launched.and_then(|l| l.interrupted) == Some(true) {
        println!("interrupted:    yes (stopped by a signal before its duration)");
    }
    if report.cut_short {
        println!(
            "cut short:      yes ({})",
            report
                .cut_short_reason
                .as_deref()
                .unwrap_or("rebuilt from the files of a run that did not end cleanly")
        );
    }
    for (file, loss) in &report.lost_writes {
        let what = if file.ends_with(".mcap") {
            "messages"
        } else if file.ends_with(".json") {
            "rewrites"
        } else {
            "records"
        };
        println!(
            "LOST WRITES:    {file}: {} (the disk refused them; the loop went on)",
            loss.describe(what)
        );
    }
    let retention = &report.retention;
    if retention.deleted_parts > 0 {
        println!(
            "retention:      deleted {} old parts ({:.1} MiB) to keep within record.keep_mib = {}, keep_hours = {}; figures from {}",
            retention.deleted_parts,
            retention.deleted_bytes as f64 / (1024.0 * 1024.0),
            retention.keep_mib,
            retention.keep_hours,
            retention.figures_from
        );
    }
    if let Some(control) = &report.control {
        print_law_changes(report, control);
    }
    print_switches(report);
    if let Some(control) = &report.control {
        print_sources(control);
    }
    for (process, grants) in &report.rt {
        println!("rt {process:<11} {}", grants_line(grants));
    }
    if let Some(l) = launched {
        for r in &l.restarts {
            println!(
                "restart:        {} stopped at {:.2} s ({}), {}",
                r.process,
                r.at_s,
                r.status,
                if r.restarted {
                    "restarted"
                } else {
                    "not restarted"
                }
            );
        }
    }
    if let Some(control) = &report.control {
        for w in &control.foreign_writers {
            println!(
                "not applied:    {} written by {} (pid {}), not a controller this run started",
                w.board, w.name, w.pid
            );
        }
        print_uncontrolled(control);
    }
    if let Some(why) = launched.and_then(|l| l.control_lost.as_deref()) {
        println!("CONTROL LOST:   {why}");
    }
    if let Some(dir) = launched.and_then(|l| l.out_dir.as_deref()) {
        println!("files:          {dir}");
    } else if launched.is_some_and(|l| l.scratch_removed.is_some()) {
        println!("files:          removed at the end (a run without --out keeps none: --out DIR or --keep keeps them)");
    }
}

/// The law configured, when another ended the run, and every change of the applied law.
fn print_law_changes(report: &RunReport, control: &torqueloop_report::run_report::Control) {
    if report.metrics.variant != control.configured_variant {
        println!(
            "configured law: {} (the law above is the one that ended the run)",
            control.configured_variant
        );
    }
    for c in control.law_changes.iter().skip(1) {
        println!(
            "law change:     seq {}: {} → {} (source {})",
            c.seq,
            c.from.as_deref().unwrap_or("none"),
            c.to,
            c.source
        );
    }
    if control.law_changes_not_listed > 0 {
        println!(
            "law change:     {} more (report.json lists the first {})",
            control.law_changes_not_listed,
            control.law_changes.len()
        );
    }
}

/// The switches other than the swaps carried out (those are the law changes): refused swaps,
/// handovers and fallbacks.
fn print_switches(report: &RunReport) {
    for w in report
        .swaps
        .iter()
        .filter(|w| w.kind() != NoticeKind::Swap || w.refused().is_some())
    {
        use torqueloop_report::run_report::Switch;
        let (seq, law) = match w {
            Switch::Swap(s) => (Some(s.effective_seq), Some(s.variant.as_str())),
            Switch::Refused(r) => (Some(r.requested_seq), Some(r.variant.as_str())),
            Switch::Handover(h) => (
                h.event.effective_seq.or(Some(h.event.requested_seq)),
                h.variant,
            ),
        };
        let seq = seq.map_or("?".to_string(), |s| s.to_string());
        let (what, law) = (w.kind().name(), law.unwrap_or("?"));
        match w.refused() {
            Some(why) => println!("{what:<15} seq {seq}: {law} refused: {why}"),
            None => println!("{what:<15} seq {seq}: {law}"),
        }
    }
}

/// Each source's commands, applied and refused.
fn print_sources(control: &torqueloop_report::run_report::Control) {
    for t in &control.sources {
        let source = t.source.map_or("others".to_string(), |s| s.to_string());
        let law = t.law.as_deref().unwrap_or("-");
        println!(
            "source {source:<8} applied {}, refused {}{}",
            t.applied,
            t.refused,
            if law == torqueloop_control::Variant::EXTERNAL_NAME {
                " — external: a law outside torqueloop (no θ̂ of ours)".to_string()
            } else {
                format!(" ({law})")
            }
        );
    }
}

/// The longest periods without control, and how many more there were.
fn print_uncontrolled(control: &torqueloop_report::run_report::Control) {
    // The eight longest, in seq order.
    let mut shown: Vec<&torqueloop_report::artifacts::UncontrolledSpan> =
        control.uncontrolled.iter().collect();
    shown.sort_by_key(|u| std::cmp::Reverse(u.to_seq.saturating_sub(u.from_seq)));
    shown.truncate(8);
    shown.sort_by_key(|u| u.from_seq);
    for u in shown {
        println!(
            "no control:     seqs {}..={} ({} held, {} at safe torque{}): {}",
            u.from_seq,
            u.to_seq,
            u.held_cycles,
            u.safe_torque_cycles,
            if u.open { ", to the end" } else { "" },
            u.cause
        );
    }
    let more =
        control.uncontrolled.len().saturating_sub(8) as u64 + control.uncontrolled_not_listed;
    if more > 0 {
        println!(
            "no control:     {} periods, {} cycles in all ({more} more than shown; report.json lists the longest)",
            control.uncontrolled_periods, control.uncontrolled_cycles
        );
    }
}
