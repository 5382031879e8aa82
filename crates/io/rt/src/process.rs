//! Child-process plumbing for the launcher: children that die with it, signals to a pid, and
//! the per-instance run lock that keeps a second launcher off a running instance.

use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Makes the child that `cmd` spawns receive `SIGTERM` when the launcher dies
/// (`prctl(PR_SET_PDEATHSIG, SIGTERM)`), so that a `kill -9` of the launcher never leaves a loop
/// running. If the launcher is already gone when the child starts, the child does not start.
///
/// The kernel sends the signal when the *thread* that spawned the child exits: spawn from the
/// launcher's main thread (or a thread that lives as long as the launcher).
pub fn die_with_parent(cmd: &mut Command) -> &mut Command {
    // SAFETY: getpid(2) takes no arguments and touches no memory of ours.
    let parent = unsafe { libc::getpid() };
    // SAFETY: the closure runs in the forked child before exec, where only async-signal-safe
    // calls are allowed: it calls prctl(2) and getppid(2), both async-signal-safe system calls
    // on plain integers, and builds an io::Error from an errno value without allocating.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM, 0, 0, 0) != 0 {
                return Err(io::Error::last_os_error());
            }
            // The parent may have died between fork and prctl: then no signal would come.
            if libc::getppid() != parent {
                return Err(io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        })
    }
}

/// Makes every file and directory this process creates from now on its owner's only (umask
/// 077): a run's files (configuration copy, CSV, JSON, logs, histograms, recordings, plots)
/// are 0600 and its directories 0700, whatever the umask it was started with. Every
/// torqueloop binary calls it first thing.
pub fn owner_only_files() {
    // SAFETY: umask(2) only sets this process's file-mode mask; it cannot fail.
    unsafe {
        libc::umask(0o077);
    }
}

/// Sets `dir` (which this process created or was given for its files) to 0700.
pub fn owner_only_dir(dir: &Path) -> io::Result<()> {
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
}

/// Sends signal `sig` (a `libc::SIG*` number) to process `pid`.
pub fn send_signal(pid: u32, sig: i32) -> io::Result<()> {
    let pid = libc::pid_t::try_from(pid)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "pid out of range"))?;
    // SAFETY: kill(2) takes plain integers and touches no memory of ours.
    let rc = unsafe { libc::kill(pid, sig) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Why [`InstanceLock::acquire`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds the instance's lock.
    #[error("{} is held by pid {}", path.display(), pid.map_or("?".to_string(), |p| p.to_string()))]
    Held {
        /// The lock file.
        path: PathBuf,
        /// The pid the holder wrote into it, if it could be read.
        pid: Option<u32>,
    },
    /// The lock directory is not owned by this user or others can write it.
    #[error("{} {why}: remove it (or set XDG_RUNTIME_DIR to a directory only you can write) and retry", path.display())]
    UnsafeDirectory {
        /// The directory.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// The lock file or its directory could not be created, opened or locked.
    #[error("cannot lock {}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
}

/// An exclusive advisory lock (`flock(LOCK_EX)`) on `<dir>/<instance>.lock`, held until drop (or
/// until the process dies: the kernel releases it then, so a crash leaves no stale lock). The
/// holder's pid is written into the file for the message a second launcher prints.
///
/// The directory is `$XDG_RUNTIME_DIR/torqueloop` when that variable is set, else
/// `/tmp/torqueloop-<uid>`; it is created `0700` and refused if another user owns it or others
/// can write it.
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
    path: PathBuf,
}

impl InstanceLock {
    /// The directory lock files live in (see [`InstanceLock`]).
    pub fn directory() -> PathBuf {
        match std::env::var_os("XDG_RUNTIME_DIR") {
            Some(d) if !d.is_empty() => PathBuf::from(d).join("torqueloop"),
            // SAFETY: getuid(2) takes no arguments and cannot fail.
            _ => std::env::temp_dir().join(format!("torqueloop-{}", unsafe { libc::getuid() })),
        }
    }

    /// Where the launcher of `instance` keeps the run key while it runs (beside the lock;
    /// `torqueloop handover` and the bridge read it there to ask as the instance owner).
    pub fn key_path(instance: &str) -> PathBuf {
        Self::directory().join(format!("{instance}.key"))
    }

    /// Takes the lock of `instance` in [`InstanceLock::directory`], without waiting.
    pub fn acquire(instance: &str) -> Result<Self, LockError> {
        Self::acquire_in(&Self::directory(), instance)
    }

    /// Takes the lock of `instance` in `dir`, without waiting.
    pub fn acquire_in(dir: &Path, instance: &str) -> Result<Self, LockError> {
        let io_err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LockError::Io { path, source }
        };
        match std::fs::DirBuilder::new().mode(0o700).create(dir) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io_err(dir)(e)),
        }
        let meta = std::fs::symlink_metadata(dir).map_err(io_err(dir))?;
        // SAFETY: geteuid(2) takes no arguments and cannot fail.
        let uid = unsafe { libc::geteuid() };
        let unsafe_dir = |why: String| LockError::UnsafeDirectory {
            path: dir.to_path_buf(),
            why,
        };
        if !meta.is_dir() {
            return Err(unsafe_dir("is not a directory".into()));
        }
        if meta.uid() != uid {
            return Err(unsafe_dir(format!(
                "is owned by uid {}, not by you (uid {uid})",
                meta.uid()
            )));
        }
        if meta.permissions().mode() & 0o022 != 0 {
            return Err(unsafe_dir(format!(
                "is writable by others (mode {:o})",
                meta.permissions().mode() & 0o777
            )));
        }
        let path = dir.join(format!("{instance}.lock"));
        // The holder unlinks the file as it lets go (nothing stays behind): a lock taken on a
        // file that was unlinked meanwhile is no lock, so it is taken again on the new file.
        let mut file = loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
                .open(&path)
                .map_err(io_err(&path))?;
            // SAFETY: flock(2) on a descriptor we own, with plain integer flags.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let e = io::Error::last_os_error();
                if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                    let mut text = String::new();
                    let _ = file.read_to_string(&mut text);
                    return Err(LockError::Held {
                        path,
                        pid: text.trim().parse().ok(),
                    });
                }
                return Err(LockError::Io { path, source: e });
            }
            let held = file.metadata().map_err(io_err(&path))?;
            match std::fs::symlink_metadata(&path) {
                Ok(now) if now.dev() == held.dev() && now.ino() == held.ino() => break file,
                _ => continue,
            }
        };
        let write_pid = |file: &mut File| -> io::Result<()> {
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            writeln!(file, "{}", std::process::id())
        };
        write_pid(&mut file).map_err(io_err(&path))?;
        Ok(Self { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for InstanceLock {
    /// Unlinks the lock file while still holding it (a launcher that opened it meanwhile sees
    /// the unlink and takes the lock on a new file), then lets go.
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Restores the default action of SIGPIPE (Rust ignores it, so a `println!` into a closed pipe
/// panics): a command whose reader went away (`torqueloop run --json | head -c 200`) then ends
/// quietly with status 141, as a Unix filter does. For the command-line tools only: a process
/// of the loop keeps its writes' errors.
pub fn quiet_on_closed_pipe() {
    // SAFETY: signal(2) with SIG_DFL installs no handler of ours; it only resets the action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// `eprintln!` that never panics: a line the OS refuses — stderr redirected to a log on a full
/// disk, a closed pipe — is dropped, and the process goes on (`eprintln!` would panic, and a
/// supervisor or plant would die of its log).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stderr(), $($arg)*);
    }};
}

/// `println!` that never panics (see [`say!`]).
#[macro_export]
macro_rules! say_out {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stdout(), $($arg)*);
    }};
}

/// The `main` of a torqueloop process binary, written once: installs [`crate::CountingAllocator`]
/// as the global allocator (what `loop_allocations` counts), makes the process's files its
/// owner's only ([`owner_only_files`]) before anything else, runs `$run`
/// (`fn() -> Result<(), E>`, `E: Display`) and turns an error into one line on stderr,
/// `<name>: error: <e:#>` (with `anyhow`, the whole chain), and exit status 2.
///
/// ```ignore
/// torqueloop_rt::process_main!("torqueloop-plant", run);
/// fn run() -> anyhow::Result<()> { Ok(()) }
/// ```
#[macro_export]
macro_rules! process_main {
    // `$run` returns the process's exit code itself (a run that ended in a state to report).
    ($name:literal, $run:path, exit_code) => {
        #[global_allocator]
        static ALLOCATOR: $crate::CountingAllocator = $crate::CountingAllocator;

        fn main() -> ::std::process::ExitCode {
            $crate::process::owner_only_files();
            match $run() {
                Ok(code) => code,
                Err(e) => {
                    $crate::say!("{}: error: {e:#}", $name);
                    ::std::process::ExitCode::from(2)
                }
            }
        }
    };
    ($name:literal, $run:path) => {
        #[global_allocator]
        static ALLOCATOR: $crate::CountingAllocator = $crate::CountingAllocator;

        fn main() -> ::std::process::ExitCode {
            // Run files (JSON, CSV, logs, histograms, recordings) are the owner's only,
            // whatever the umask.
            $crate::process::owner_only_files();
            match $run() {
                Ok(()) => ::std::process::ExitCode::SUCCESS,
                Err(e) => {
                    $crate::say!("{}: error: {e:#}", $name);
                    ::std::process::ExitCode::from(2)
                }
            }
        }
    };
}
