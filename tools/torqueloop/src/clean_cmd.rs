//! `torqueloop clean [INSTANCE | --stale]`: remove what an instance left behind after a crash —
//! its files in /dev/shm and in iceoryx2's directories, and its run key — once none of its
//! processes runs. A clean stop of `torqueloop run` does this itself.

use anyhow::bail;
use clap::Args;
use std::process::ExitCode;
use torqueloop_proto::clean::{clean_instance, instances_with_files, CleanError};
use torqueloop_rt::process::InstanceLock;

/// `torqueloop clean` arguments.
#[derive(Debug, Args)]
pub struct CleanArgs {
    /// The instance to clean (`ipc.instance`).
    #[arg(required_unless_present = "stale", conflicts_with = "stale")]
    pub instance: Option<String>,
    /// Every instance with files left and no process running.
    #[arg(long)]
    pub stale: bool,
}

/// Cleans `instance`: its iceoryx2 files, and its run key when no launcher holds its lock.
/// Returns how many files went.
pub fn clean(instance: &str) -> Result<usize, CleanError> {
    // A launcher holds the lock for the whole run: while it does, the run is not stale.
    let lock = InstanceLock::acquire(instance).map_err(|e| CleanError::InUse {
        instance: instance.into(),
        who: format!("a torqueloop run ({e})"),
    })?;
    let mut removed = clean_instance(instance)?.len();
    let key = InstanceLock::key_path(instance);
    if std::fs::remove_file(&key).is_ok() {
        removed += 1;
    }
    drop(lock);
    Ok(removed)
}

/// Runs `torqueloop clean`.
pub fn run(args: &CleanArgs) -> anyhow::Result<ExitCode> {
    if let Some(instance) = &args.instance {
        let name_ok = !instance.is_empty()
            && instance.len() <= 40
            && instance
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
        if !name_ok {
            bail!("{instance:?} is not an instance name: 1–40 letters, digits, `-` or `_` (ipc.instance)");
        }
        let n = clean(instance)?;
        println!("instance `{instance}`: removed {n} file(s)");
        return Ok(ExitCode::SUCCESS);
    }
    let instances = instances_with_files();
    for instance in &instances {
        match clean(instance) {
            Ok(n) => println!("instance `{instance}`: removed {n} file(s)"),
            Err(e @ CleanError::InUse { .. }) => {
                println!("instance `{instance}`: kept: {e}");
            }
            Err(e) => bail!(e),
        }
    }
    if instances.is_empty() {
        println!("no instance has files left");
    }
    Ok(ExitCode::SUCCESS)
}
