//! `torqueloop check-rt`: is this host ready for the loop the configuration describes?
//! Each line is OK, WARN or FAIL with what to change; FAIL makes the exit status non-zero.

use crate::sim_cmd::ConfigArgs;
use clap::Args;
use std::fmt;
use std::process::ExitCode;
use torqueloop_config::Config;
use torqueloop_rt::host;

/// `torqueloop check-rt` arguments.
#[derive(Debug, Args)]
pub struct CheckRtArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    /// Fine.
    Ok,
    /// Works, but latency will suffer.
    Warn,
    /// The configured loop cannot run as configured.
    Fail,
}

/// One line of the check.
pub struct Line {
    verdict: Verdict,
    what: &'static str,
    detail: String,
}

impl fmt::Display for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let tag = match self.verdict {
            Verdict::Ok => "OK  ",
            Verdict::Warn => "WARN",
            Verdict::Fail => "FAIL",
        };
        write!(f, "{tag} {:<22} {}", self.what, self.detail)
    }
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

fn line(verdict: Verdict, what: &'static str, detail: impl Into<String>) -> Line {
    Line {
        verdict,
        what,
        detail: detail.into(),
    }
}

fn limit_text(l: host::Limit) -> String {
    let f = |v: Option<u64>| v.map_or("unlimited".to_owned(), |v| v.to_string());
    format!("soft {}, hard {}", f(l.0), f(l.1))
}

/// Every check, for the cores and policies `cfg` asks for.
pub fn checks(cfg: &Config) -> Vec<Line> {
    let mut out = Vec::new();
    let rt = &cfg.rt;
    let loop_cores: Vec<(&str, i64)> =
        [("plant", rt.plant_core), ("controller", rt.controller_core)]
            .into_iter()
            .filter(|(_, c)| *c >= 0)
            .collect();

    // Kernel preemption model.
    let version = read("/proc/sys/kernel/version").unwrap_or_default();
    if read("/sys/kernel/realtime").as_deref() == Some("1") || version.contains("PREEMPT_RT") {
        out.push(line(
            Verdict::Ok,
            "kernel",
            format!("PREEMPT_RT ({version})"),
        ));
    } else {
        out.push(line(
            Verdict::Warn,
            "kernel",
            format!("not PREEMPT_RT ({version}); timer wake-ups will be tens of µs late with ms outliers: boot a PREEMPT_RT kernel (Debian: linux-image-rt-amd64)"),
        ));
    }

    // Cores.
    let online = read("/sys/devices/system/cpu/online")
        .and_then(|s| host::parse_cpu_list(&s))
        .unwrap_or_default();
    let isolated = read("/sys/devices/system/cpu/isolated")
        .and_then(|s| host::parse_cpu_list(&s))
        .unwrap_or_default();
    let nohz = read("/sys/devices/system/cpu/nohz_full")
        .and_then(|s| host::parse_cpu_list(&s))
        .unwrap_or_default();
    let mut missing_core = false;
    for (who, core) in [
        ("plant", rt.plant_core),
        ("controller", rt.controller_core),
        ("supervisor", rt.supervisor_core),
    ] {
        if core >= 0 && !online.contains(&(core as usize)) {
            missing_core = true;
            out.push(line(
                Verdict::Fail,
                "cores",
                format!("rt.{who}_core = {core} does not exist; online cores: {online:?} (or `torqueloop run --rt` picks them)"),
            ));
        }
    }
    // One verdict per setting: a core that does not exist is not also OK.
    if !missing_core {
        if loop_cores.is_empty() {
            out.push(line(
                Verdict::Warn,
                "cores",
                "the loop processes are not pinned: set rt.plant_core and rt.controller_core",
            ));
        } else {
            out.push(line(
                Verdict::Ok,
                "cores",
                format!("online {online:?}, loop on {loop_cores:?}"),
            ));
        }
    }
    for (who, core) in loop_cores
        .iter()
        .filter(|(_, c)| online.contains(&(*c as usize)))
    {
        let c = *core as usize;
        out.push(if isolated.contains(&c) {
            line(Verdict::Ok, "isolated cores", format!("{who} core {c} is isolated"))
        } else {
            line(Verdict::Warn, "isolated cores", format!("{who} core {c} is not isolated ({isolated:?}): add isolcpus={c} (or cpuset isolation) to the kernel command line"))
        });
        out.push(if nohz.contains(&c) {
            line(
                Verdict::Ok,
                "nohz_full",
                format!("{who} core {c} is tickless"),
            )
        } else {
            line(
                Verdict::Warn,
                "nohz_full",
                format!("{who} core {c} takes the scheduler tick: add nohz_full={c} rcu_nocbs={c}"),
            )
        });
        let siblings = read(&format!(
            "/sys/devices/system/cpu/cpu{c}/topology/thread_siblings_list"
        ))
        .and_then(|s| host::parse_cpu_list(&s))
        .unwrap_or_else(|| vec![c]);
        let others: Vec<usize> = siblings.into_iter().filter(|&s| s != c).collect();
        out.push(if others.is_empty() {
            line(Verdict::Ok, "SMT", format!("{who} core {c} has no SMT sibling"))
        } else {
            line(Verdict::Warn, "SMT", format!("{who} core {c} shares its physical core with {others:?}: disable SMT or keep the siblings idle (isolate them too)"))
        });
        match read(&format!("/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor")) {
            Some(g) if g == "performance" => out.push(line(Verdict::Ok, "cpu governor", format!("{who} core {c}: performance"))),
            Some(g) => out.push(line(Verdict::Warn, "cpu governor", format!("{who} core {c}: {g}; set `performance` (cpupower frequency-set -g performance)"))),
            None => out.push(line(Verdict::Warn, "cpu governor", format!("{who} core {c}: no cpufreq (a VM, or fixed frequency); check the BIOS for power saving states"))),
        }
    }

    // Scheduling policy and memory locking.
    let wants_fifo = rt.plant_priority > 0 || rt.controller_priority > 0;
    let prio = rt.plant_priority.max(rt.controller_priority).max(1);
    let rtprio = host::rtprio_limit()
        .map(limit_text)
        .unwrap_or_else(|e| e.to_string());
    match host::probe_fifo(prio) {
        Ok(()) => out.push(line(Verdict::Ok, "SCHED_FIFO", format!("priority {prio} permitted (RLIMIT_RTPRIO {rtprio})"))),
        Err(e) => out.push(line(
            if wants_fifo { Verdict::Fail } else { Verdict::Warn },
            "SCHED_FIFO",
            format!("priority {prio} refused: {e} (RLIMIT_RTPRIO {rtprio}); run as root, or set `rtprio` in /etc/security/limits.conf (LimitRTPRIO= for systemd)"),
        )),
    }
    let memlock = host::memlock_limit()
        .map(limit_text)
        .unwrap_or_else(|e| e.to_string());
    match host::probe_mlockall() {
        Ok(()) => out.push(line(Verdict::Ok, "mlockall", format!("permitted (RLIMIT_MEMLOCK {memlock})"))),
        Err(e) => out.push(line(
            if rt.lock_memory { Verdict::Fail } else { Verdict::Warn },
            "mlockall",
            format!("refused: {e} (RLIMIT_MEMLOCK {memlock}); raise `memlock` in /etc/security/limits.conf (LimitMEMLOCK=infinity for systemd)"),
        )),
    }
    if !rt.lock_memory {
        out.push(line(
            Verdict::Warn,
            "memory locking",
            "rt.lock_memory = false: page faults can stall the loop; set it to true",
        ));
    }
    match read("/proc/sys/kernel/sched_rt_runtime_us") {
        Some(v) if v == "-1" => out.push(line(Verdict::Ok, "RT throttling", "off (sched_rt_runtime_us = -1)")),
        Some(v) => out.push(line(Verdict::Warn, "RT throttling", format!("sched_rt_runtime_us = {v}: a SCHED_FIFO thread that spins is throttled each second; `sysctl kernel.sched_rt_runtime_us=-1` on an isolated loop core"))),
        None => out.push(line(Verdict::Warn, "RT throttling", "sched_rt_runtime_us not readable")),
    }
    match host::timer_slack_ns() {
        Ok(ns) => out.push(line(
            Verdict::Ok,
            "timer slack",
            format!("{ns} ns by default here; the loop processes set 1 ns for themselves"),
        )),
        Err(e) => out.push(line(
            Verdict::Warn,
            "timer slack",
            format!("unreadable: {e}"),
        )),
    }
    let dma = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency");
    out.push(match dma {
        Ok(_) => line(Verdict::Ok, "cpu_dma_latency", "/dev/cpu_dma_latency is writable: hold 0 in it (e.g. `tuned` latency-performance) to keep cores out of deep C-states"),
        Err(e) => line(Verdict::Warn, "cpu_dma_latency", format!("/dev/cpu_dma_latency: {e}; deep C-states will add wake-up latency")),
    });
    out
}

pub fn run(args: &CheckRtArgs) -> anyhow::Result<ExitCode> {
    let cfg = args.config.load()?;
    let lines = checks(&cfg);
    for l in &lines {
        println!("{l}");
    }
    let worst = lines.iter().map(|l| l.verdict).max().unwrap_or(Verdict::Ok);
    Ok(if worst == Verdict::Fail {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
