//! The commands that travel over Zenoh (`fleet`, `watch`, `switch --connect`, `handover
//! --connect`) are carried out by the `torqueloop-bridge` binary, built apart (its network
//! stack takes minutes to build, and this binary stays free of it). Like git's subcommands,
//! `torqueloop` runs it from beside its own executable, with the same arguments.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

/// The bridge binary's file name.
pub const BRIDGE: &str = "torqueloop-bridge";

/// Where the bridge binary should be: beside this executable.
pub fn bridge_path() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find this executable's directory: {e}"))?;
    let dir = exe
        .parent()
        .ok_or_else(|| anyhow::anyhow!("{} has no directory", exe.display()))?;
    Ok(dir.join(BRIDGE))
}

/// Replaces this process with `torqueloop-bridge`, passing on every argument after the
/// program name (`torqueloop switch --connect …` runs `torqueloop-bridge switch --connect …`).
/// Returns only when it cannot: the bridge is not built, or could not be started.
pub fn exec_bridge() -> anyhow::Result<ExitCode> {
    let args: Vec<OsString> = std::env::args_os().skip(1).collect();
    exec_bridge_with(&args)
}

/// [`exec_bridge`] with the arguments given.
pub fn exec_bridge_with(args: &[OsString]) -> anyhow::Result<ExitCode> {
    use std::os::unix::process::CommandExt as _;
    let path = bridge_path()?;
    let what = args
        .first()
        .map_or_else(String::new, |a| a.to_string_lossy().into_owned());
    if !path.is_file() {
        anyhow::bail!(
            "`torqueloop {what}` goes through the Zenoh bridge, whose binary {} is not built; build it with cargo build --release -p torqueloop-bridge",
            path.display()
        );
    }
    let err = std::process::Command::new(&path).args(args).exec();
    anyhow::bail!("cannot start {}: {err}", path.display())
}

/// The arguments of `torqueloop fleet` and `torqueloop watch`, passed on to the bridge binary
/// as they are (`torqueloop fleet --help` shows the bridge's help).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct PassThrough {
    /// See `torqueloop-bridge fleet --help` / `torqueloop-bridge watch --help`.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    pub args: Vec<OsString>,
}

impl PassThrough {
    /// Runs `torqueloop-bridge <name> <args>…` in place of this process.
    pub fn run(&self, name: &str) -> anyhow::Result<ExitCode> {
        let mut args = vec![OsString::from(name)];
        args.extend(self.args.iter().cloned());
        exec_bridge_with(&args)
    }
}
