//! Shutdown flag set by SIGINT / SIGTERM.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use signal_hook::consts::{SIGINT, SIGTERM};

/// A shared "please stop" flag. [`Shutdown::install`] makes SIGINT and SIGTERM set it; the loop
/// polls [`Shutdown::requested`] once per cycle and exits cleanly. Clones share the flag.
#[derive(Debug, Clone, Default)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
}

impl Shutdown {
    /// A flag that SIGINT and SIGTERM set (via `signal_hook::flag::register`).
    ///
    /// The handlers stay registered for the life of the process; installing twice is harmless.
    pub fn install() -> io::Result<Self> {
        let shutdown = Self::default();
        for signal in [SIGINT, SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&shutdown.flag))?;
        }
        Ok(shutdown)
    }

    /// Whether shutdown has been requested (by a signal or by [`Shutdown::request`]).
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::Acquire)
    }

    /// Whether shutdown has been requested since the last `take`, clearing the flag: a launcher
    /// that begins an orderly stop on the first signal sees a second one as "stop now".
    pub fn take(&self) -> bool {
        self.flag.swap(false, Ordering::AcqRel)
    }

    /// Requests shutdown from code, as a signal would.
    pub fn request(&self) {
        self.flag.store(true, Ordering::Release);
    }
}

/// Sends `SIGINT` (`interrupt = true`) or `SIGTERM` to process `pid`: how the launcher asks its
/// children to stop cleanly.
pub fn signal_process(pid: u32, interrupt: bool) -> std::io::Result<()> {
    let sig = if interrupt {
        libc::SIGINT
    } else {
        libc::SIGTERM
    };
    let pid = libc::pid_t::try_from(pid)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "pid out of range"))?;
    // SAFETY: kill(2) takes plain integers and touches no memory of ours.
    let rc = unsafe { libc::kill(pid, sig) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}
