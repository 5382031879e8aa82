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

    /// Requests shutdown from code, as a signal would.
    pub fn request(&self) {
        self.flag.store(true, Ordering::Release);
    }
}
