//! What the host allows, probed without changing anything that outlives the probe: used by
//! `torqueloop check-rt`.

use std::io;

/// A resource limit (soft, hard); `None` is unlimited.
pub type Limit = (Option<u64>, Option<u64>);

fn limit(resource: libc::__rlimit_resource_t) -> io::Result<Limit> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit into the valid, exclusively borrowed `r`.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let f = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    Ok((f(r.rlim_cur), f(r.rlim_max)))
}

/// RLIMIT_RTPRIO: the highest SCHED_FIFO priority an unprivileged process may take.
pub fn rtprio_limit() -> io::Result<Limit> {
    limit(libc::RLIMIT_RTPRIO)
}

/// RLIMIT_MEMLOCK: how many bytes may be locked (bytes).
pub fn memlock_limit() -> io::Result<Limit> {
    limit(libc::RLIMIT_MEMLOCK)
}

/// Whether this process's effective user is root.
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and touches no memory.
    unsafe { libc::geteuid() == 0 }
}

/// Tries SCHED_FIFO at `priority` on a short-lived thread of its own (so this process keeps
/// its policy).
pub fn probe_fifo(priority: i32) -> io::Result<()> {
    std::thread::spawn(move || {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(io::Error::from_raw_os_error(rc))
        }
    })
    .join()
    .unwrap_or_else(|_| Err(io::Error::other("probe thread panicked")))
}

/// Tries mlockall(MCL_CURRENT) and undoes it.
pub fn probe_mlockall() -> io::Result<()> {
    // SAFETY: mlockall/munlockall take flags only and change page residency, not memory
    // contents; the lock is released at once.
    unsafe {
        if libc::mlockall(libc::MCL_CURRENT) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::munlockall();
    }
    Ok(())
}

/// This thread's timer slack (ns), as the kernel reports it.
pub fn timer_slack_ns() -> io::Result<u64> {
    // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments.
    let rc = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc as u64)
    }
}

/// Parses a kernel CPU list ("0-3,6,8-9") into core numbers.
pub fn parse_cpu_list(list: &str) -> Option<Vec<usize>> {
    let mut out = Vec::new();
    for part in list.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                if a > b {
                    return None;
                }
                out.extend(a..=b);
            }
            None => out.push(part.trim().parse().ok()?),
        }
    }
    Some(out)
}

/// Restricts the calling thread to `cores` (what `taskset` does): how the supervisor keeps off
/// the loop's cores. An empty list is refused.
pub fn set_affinity(cores: &[usize]) -> io::Result<()> {
    if cores.is_empty() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "no core to run on",
        ));
    }
    // SAFETY: an all-zero cpu_set_t is a valid empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cores {
        // SAFETY: CPU_SET writes one bit of the valid, exclusively borrowed `set`; `c` is
        // bounds-checked by the macro's implementation against the set's size.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: pid 0 is the calling thread; `set` is a valid cpu_set_t of the size passed.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Restricts the calling thread to the cores other than `loop_cores` (the configured
/// `rt.*_core` values; negative ones mean "not pinned" and are skipped): where the helper
/// threads of the loop's processes run. `Ok(false)` when nothing was pinned, so nothing to move
/// off; an error when every core is a loop core.
pub fn keep_off(loop_cores: &[i64]) -> io::Result<bool> {
    let pinned: Vec<usize> = loop_cores
        .iter()
        .filter_map(|&c| usize::try_from(c).ok())
        .collect();
    if pinned.is_empty() {
        return Ok(false);
    }
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let free: Vec<usize> = (0..cores).filter(|c| !pinned.contains(c)).collect();
    set_affinity(&free).map(|()| true)
}

/// Reads what standard input holds within `timeout` into `buf`, unbuffered: `Ok(None)` when
/// nothing came in time (so a helper can look at its stop flag between reads), `Ok(Some(0))`
/// at its end.
pub fn read_stdin_within(
    buf: &mut [u8],
    timeout: std::time::Duration,
) -> io::Result<Option<usize>> {
    let mut fd = libc::pollfd {
        fd: libc::STDIN_FILENO,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: `fd` is one valid, exclusively borrowed pollfd.
    match unsafe { libc::poll(&mut fd, 1, ms) } {
        0 => return Ok(None),
        n if n < 0 => {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(None)
            } else {
                Err(e)
            };
        }
        _ => {}
    }
    // SAFETY: `buf` is valid for writes of `buf.len()` bytes.
    let n = unsafe { libc::read(libc::STDIN_FILENO, buf.as_mut_ptr().cast(), buf.len()) };
    match usize::try_from(n) {
        Ok(n) => Ok(Some(n)),
        Err(_) => {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                Ok(None)
            } else {
                Err(e)
            }
        }
    }
}

/// CPU time this process has used so far (user + system, s).
pub fn process_cpu_s() -> f64 {
    // SAFETY: an all-zero rusage is valid; getrusage fills it for RUSAGE_SELF.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, exclusively borrowed rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0.0;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_as_the_kernel_writes_them() {
        assert_eq!(
            parse_cpu_list("0-3,6,8-9\n"),
            Some(vec![0, 1, 2, 3, 6, 8, 9])
        );
        assert_eq!(parse_cpu_list(""), Some(vec![]));
        assert_eq!(parse_cpu_list("2"), Some(vec![2]));
        assert_eq!(parse_cpu_list("3-1"), None);
        assert_eq!(parse_cpu_list("a-b"), None);
    }

    #[test]
    fn probes_answer() {
        assert!(timer_slack_ns().is_ok());
        assert!(rtprio_limit().is_ok() && memlock_limit().is_ok());
        // As root both are granted; otherwise they may be refused, but must not panic.
        let fifo = probe_fifo(1);
        let lock = probe_mlockall();
        if is_root() {
            assert!(fifo.is_ok() && lock.is_ok(), "{fifo:?} {lock:?}");
        }
    }
}

fn cpu_list(path: &str) -> Option<Vec<usize>> {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|s| parse_cpu_list(&s))
}

/// The host's online cores (`/sys/devices/system/cpu/online`; where that cannot be read,
/// `0..available_parallelism`).
pub fn online_cores() -> Vec<usize> {
    cpu_list("/sys/devices/system/cpu/online").unwrap_or_else(|| {
        (0..std::thread::available_parallelism().map_or(1, usize::from)).collect()
    })
}

/// The cores the kernel keeps the scheduler's general load off (`isolcpus=`); empty if none.
pub fn isolated_cores() -> Vec<usize> {
    cpu_list("/sys/devices/system/cpu/isolated").unwrap_or_default()
}

/// The kernel's limit on real-time tasks, `(sched_rt_runtime_us, sched_rt_period_us)`, when
/// there is one (`None` when `sched_rt_runtime_us` is −1): a SCHED_FIFO thread that spins for
/// longer than the runtime in a period is stopped for the rest of it, unless its core is
/// isolated from everything else that could run there.
pub fn rt_throttle() -> Option<(i64, i64)> {
    let read = |p: &str| -> Option<i64> { std::fs::read_to_string(p).ok()?.trim().parse().ok() };
    let runtime = read("/proc/sys/kernel/sched_rt_runtime_us")?;
    let period = read("/proc/sys/kernel/sched_rt_period_us").unwrap_or(1_000_000);
    (runtime >= 0).then_some((runtime, period))
}

/// Cores for the loop picked from the host ([`pick_loop_cores`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopCores {
    /// The plant's loop core.
    pub plant: usize,
    /// The controller's loop core.
    pub controller: usize,
    /// A housekeeping core for the supervisor, when the host has one besides the loop's.
    pub supervisor: Option<usize>,
    /// Whether both loop cores are isolated.
    pub isolated: bool,
}

/// The loop's cores on a host with `online` and `isolated` cores: the last two isolated ones
/// when two are isolated, else the last two online ones; the supervisor on the first online
/// core besides them. `None` on a one-core host.
pub fn pick_loop_cores(online: &[usize], isolated: &[usize]) -> Option<LoopCores> {
    let iso: Vec<usize> = isolated
        .iter()
        .copied()
        .filter(|c| online.contains(c))
        .collect();
    let (from, isolated) = if iso.len() >= 2 {
        (iso, true)
    } else {
        (online.to_vec(), false)
    };
    let [.., plant, controller] = from[..] else {
        return None;
    };
    let supervisor = online
        .iter()
        .copied()
        .find(|c| *c != plant && *c != controller && !isolated_core(*c, isolated, &from));
    Some(LoopCores {
        plant,
        controller,
        supervisor,
        isolated,
    })
}

/// Whether `c` is an isolated core, with isolated cores in `from` when `isolated` (the
/// supervisor stays off them: they are kept for loops).
fn isolated_core(c: usize, isolated: bool, from: &[usize]) -> bool {
    isolated && from.contains(&c)
}

/// Checks that every configured core (`(setting, core)`, negative = not pinned) exists on this
/// host; the error names the setting, the core and the online cores.
pub fn check_cores(cores: &[(&str, i64)]) -> Result<(), String> {
    let online = online_cores();
    let missing: Vec<String> = cores
        .iter()
        .filter(|(_, c)| *c >= 0 && !online.contains(&(*c as usize)))
        .map(|(name, c)| format!("{name} = {c}"))
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} does not exist on this host (online cores: {}): pick cores from that list, or pass --rt to pick them from the host",
            missing.join(" and "),
            format_cpu_list(&online)
        ))
    }
}

/// A core list the way the kernel writes one (`0-3,6`).
pub fn format_cpu_list(cores: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < cores.len() {
        let mut j = i;
        while j + 1 < cores.len() && cores[j + 1] == cores[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            cores[i].to_string()
        } else {
            format!("{}-{}", cores[i], cores[j])
        });
        i = j + 1;
    }
    out.join(",")
}
