//! Real-time setup of the calling thread: pin, `SCHED_FIFO`, `mlockall`, stack prefault.

use std::fmt;
use std::hint::black_box;
use std::io;

/// What [`apply`] should try on the calling thread. `Default` asks for nothing.
#[derive(Debug, Clone, Default)]
pub struct RtRequest {
    /// Pin the thread to this core (an id from the thread's affinity mask).
    pub core: Option<usize>,
    /// Switch the thread to `SCHED_FIFO` at this priority (1..=99 on Linux).
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the whole process.
    pub lock_memory: bool,
    /// Touch this many bytes of the thread's stack now, so it does not fault later (0 = skip).
    pub prefault_stack_bytes: usize,
}

impl From<torqueloop_config::HardThread> for RtRequest {
    fn from(t: torqueloop_config::HardThread) -> Self {
        Self {
            core: t.core,
            fifo_priority: t.fifo_priority,
            lock_memory: t.lock_memory,
            prefault_stack_bytes: t.prefault_stack_bytes,
        }
    }
}

/// The result of one requested item.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RtItem {
    /// Stable key: `"pin"`, `"sched_fifo"`, `"mlockall"` or `"prefault_stack"`.
    pub what: &'static str,
    /// Human description of what was asked, e.g. `"pinned to core 1"`.
    pub label: String,
    /// Whether the OS granted it.
    pub granted: bool,
    /// Why it was refused, with a hint; empty when granted.
    pub detail: String,
}

impl RtItem {
    fn granted(what: &'static str, label: String) -> Self {
        Self {
            what,
            label,
            granted: true,
            detail: String::new(),
        }
    }

    fn refused(what: &'static str, label: String, detail: String) -> Self {
        Self {
            what,
            label,
            granted: false,
            detail,
        }
    }
}

impl fmt::Display for RtItem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.granted {
            write!(f, "{}: granted", self.label)
        } else {
            write!(f, "{}: refused: {}", self.label, self.detail)
        }
    }
}

/// What [`apply`] got, one [`RtItem`] per requested item, in the order tried.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RtOutcome {
    /// The requested items (items not asked for are absent).
    pub items: Vec<RtItem>,
}

impl RtOutcome {
    /// Whether every requested item was granted (true when nothing was requested).
    pub fn all_granted(&self) -> bool {
        self.items.iter().all(|item| item.granted)
    }

    /// The item with this [`RtItem::what`] key, if it was requested.
    pub fn item(&self, what: &str) -> Option<&RtItem> {
        self.items.iter().find(|item| item.what == what)
    }
}

impl fmt::Display for RtOutcome {
    /// One line per item; `"no real-time settings requested"` when there are none.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.items.is_empty() {
            return f.write_str("no real-time settings requested");
        }
        for (i, item) in self.items.iter().enumerate() {
            if i > 0 {
                f.write_str("\n")?;
            }
            write!(f, "{item}")?;
        }
        Ok(())
    }
}

/// Tries each requested item on the calling thread, in the order pin, `SCHED_FIFO`,
/// `mlockall`, stack prefault. Never fails hard: refusals are reported in the outcome.
pub fn apply(req: &RtRequest) -> RtOutcome {
    let mut items = Vec::new();
    if let Some(core) = req.core {
        items.push(pin(core));
    }
    if let Some(priority) = req.fifo_priority {
        items.push(sched_fifo(priority));
    }
    if req.lock_memory {
        items.push(lock_memory());
    }
    if req.prefault_stack_bytes > 0 {
        items.push(prefault_stack(req.prefault_stack_bytes));
    }
    RtOutcome { items }
}

/// Makes the calling thread a loop's hard thread: [`apply`]s `req`, sets the minimum timer
/// slack (the default 50 µs would be added to every sleep of the loop), and says both on
/// stderr as `<process>: …`. Never fails hard; the outcome says what was granted.
pub fn enter_loop(process: &str, req: &RtRequest) -> RtOutcome {
    let outcome = apply(req);
    crate::say!("{process}: {outcome}");
    if let Err(e) = set_timer_slack_ns(1) {
        crate::say!("{process}: timer slack 1 ns: refused: {e}");
    }
    outcome
}

/// Sets the calling thread's timer slack with `prctl(PR_SET_TIMERSLACK)`, so its sleeps wake
/// closer to the deadline (the default is 50 µs). Note that 0 means "reset to the default";
/// use 1 for the minimum.
pub fn set_timer_slack_ns(ns: u64) -> io::Result<()> {
    // SAFETY: PR_SET_TIMERSLACK takes one unsigned long by value and touches no memory of ours;
    // the unused trailing arguments are passed as 0 as prctl(2) recommends.
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            ns as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

fn pin(core: usize) -> RtItem {
    let label = format!("pinned to core {core}");
    let Some(ids) = core_affinity::get_core_ids() else {
        return RtItem::refused(
            "pin",
            label,
            "could not read the thread's CPU affinity mask".into(),
        );
    };
    let available: Vec<usize> = ids.iter().map(|id| id.id).collect();
    if !available.contains(&core) {
        return RtItem::refused(
            "pin",
            label,
            format!("core {core} is not available; available cores: {available:?}"),
        );
    }
    if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
        RtItem::granted("pin", label)
    } else {
        let err = describe(&io::Error::last_os_error());
        RtItem::refused("pin", label, format!("sched_setaffinity: {err}"))
    }
}

fn sched_fifo(priority: i32) -> RtItem {
    let label = format!("SCHED_FIFO priority {priority}");
    // SAFETY: sched_get_priority_{min,max} only read their integer argument.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if min < 0 || max < 0 {
        let err = describe(&io::Error::last_os_error());
        return RtItem::refused(
            "sched_fifo",
            label,
            format!("sched_get_priority_min/max: {err}"),
        );
    }
    if !(min..=max).contains(&priority) {
        return RtItem::refused(
            "sched_fifo",
            label,
            format!("priority out of range {min}..={max}"),
        );
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is always a valid handle for the calling thread, and `param` is
    // a valid sched_param that outlives the call (it is only read).
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return RtItem::granted("sched_fifo", label);
    }
    let mut detail = describe(&io::Error::from_raw_os_error(rc));
    if rc == libc::EPERM {
        detail.push_str("; run as root or set rtprio in /etc/security/limits.conf");
    }
    RtItem::refused("sched_fifo", label, detail)
}

fn lock_memory() -> RtItem {
    let label = "mlockall(MCL_CURRENT | MCL_FUTURE)".to_string();
    // SAFETY: mlockall takes only flags and touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return RtItem::granted("mlockall", label);
    }
    let err = io::Error::last_os_error();
    let mut detail = describe(&err);
    if matches!(err.raw_os_error(), Some(libc::EPERM | libc::ENOMEM)) {
        detail.push_str(
            "; run as root or raise memlock in /etc/security/limits.conf (LimitMEMLOCK= for systemd)",
        );
    }
    RtItem::refused("mlockall", label, detail)
}

/// Stack touched per recursion level of [`touch_stack`].
const PREFAULT_CHUNK: usize = 4096;
/// Stack left untouched below the prefaulted region, for the frames that run after it.
const PREFAULT_RESERVE: usize = 64 * 1024;

fn prefault_stack(bytes: usize) -> RtItem {
    let label = format!("prefault {bytes} bytes of stack");
    let chunks = bytes.div_ceil(PREFAULT_CHUNK);
    // Each level is one chunk plus a small frame; over-estimate the frame generously.
    let needed = chunks
        .saturating_mul(PREFAULT_CHUNK + 512)
        .saturating_add(PREFAULT_RESERVE);
    match stack_room() {
        Some(room) if needed <= room => {
            touch_stack(chunks);
            RtItem::granted("prefault_stack", label)
        }
        Some(room) => RtItem::refused(
            "prefault_stack",
            label,
            format!(
                "only about {room} bytes of stack left on this thread; \
                 run the loop on a thread with a larger stack (std::thread::Builder::stack_size)"
            ),
        ),
        None => RtItem::refused(
            "prefault_stack",
            label,
            "could not read the thread's stack bounds (pthread_getattr_np)".into(),
        ),
    }
}

/// Writes `chunks * PREFAULT_CHUNK` bytes of fresh stack, one chunk per level, so every page
/// below the current frame is faulted in (and, after `mlockall`, locked).
#[inline(never)]
fn touch_stack(chunks: usize) {
    let mut buf = [0u8; PREFAULT_CHUNK];
    // The zero-fill must really happen: black_box may read the buffer.
    black_box(&mut buf);
    if chunks > 1 {
        touch_stack(chunks - 1);
    }
    // Keeps the frame alive across the recursive call (no tail call reusing it).
    black_box(&buf);
}

/// Bytes of stack between the current frame and the guard page of the calling thread.
fn stack_room() -> Option<usize> {
    // SAFETY: pthread_attr_t is plain C data; all-zeroes is a valid placeholder that
    // pthread_getattr_np overwrites.
    let mut attr: libc::pthread_attr_t = unsafe { std::mem::zeroed() };
    // SAFETY: pthread_self() is the calling thread and `attr` is valid writable storage.
    if unsafe { libc::pthread_getattr_np(libc::pthread_self(), &mut attr) } != 0 {
        return None;
    }
    let mut low: *mut libc::c_void = std::ptr::null_mut();
    let mut size: libc::size_t = 0;
    let mut guard: libc::size_t = 0;
    // SAFETY: `attr` was initialised by pthread_getattr_np above, the out-pointers are valid,
    // and `attr` is destroyed exactly once, after its last use.
    let ok = unsafe {
        let ok = libc::pthread_attr_getstack(&attr, &mut low, &mut size) == 0
            && libc::pthread_attr_getguardsize(&attr, &mut guard) == 0;
        libc::pthread_attr_destroy(&mut attr);
        ok
    };
    if !ok {
        return None;
    }
    let marker = 0u8;
    let here = black_box(&marker) as *const u8 as usize;
    here.checked_sub((low as usize).saturating_add(guard))
}

/// `"Operation not permitted (EPERM)"` from an OS error.
fn describe(err: &io::Error) -> String {
    let Some(code) = err.raw_os_error() else {
        return err.to_string();
    };
    let text = err.to_string();
    let text = text
        .strip_suffix(&format!(" (os error {code})"))
        .unwrap_or(&text);
    match errno_name(code) {
        Some(name) => format!("{text} ({name})"),
        None => format!("{text} (errno {code})"),
    }
}

fn errno_name(code: i32) -> Option<&'static str> {
    Some(match code {
        libc::EPERM => "EPERM",
        libc::ESRCH => "ESRCH",
        libc::EINTR => "EINTR",
        libc::EAGAIN => "EAGAIN",
        libc::ENOMEM => "ENOMEM",
        libc::EFAULT => "EFAULT",
        libc::EINVAL => "EINVAL",
        libc::ENOSYS => "ENOSYS",
        _ => return None,
    })
}
