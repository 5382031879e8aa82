//! `torqueloop completions SHELL` and `torqueloop man`: shell completions and man pages,
//! generated from the same clap definitions the binaries parse with, so they cannot drift.

use anyhow::Context;
use clap::{Args, CommandFactory, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The binaries whose command lines this one knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Binary {
    /// The command line.
    Torqueloop,
    /// The emulated rig.
    TorqueloopPlant,
    /// The hard-loop controller.
    TorqueloopController,
    /// The supervisor.
    TorqueloopSupervisor,
}

impl Binary {
    fn command(self, cli: clap::Command) -> clap::Command {
        match self {
            Binary::Torqueloop => cli,
            Binary::TorqueloopPlant => torqueloop_plant::cli::PlantArgs::command(),
            Binary::TorqueloopController => torqueloop_controller::cli::ControllerArgs::command(),
            Binary::TorqueloopSupervisor => torqueloop_supervisor::cli::SupervisorArgs::command(),
        }
    }
}

/// `torqueloop completions` arguments.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete in.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
    /// The binary to complete (default: this one).
    #[arg(long, value_enum, default_value_t = Binary::Torqueloop)]
    pub binary: Binary,
}

/// `torqueloop man` arguments.
#[derive(Debug, Args)]
pub struct ManArgs {
    /// Write every page (torqueloop.1, torqueloop-SUBCOMMAND.1 and one per process binary)
    /// into DIR; without it, print torqueloop.1.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Prints the completion script.
pub fn completions(args: &CompletionsArgs, cli: clap::Command) -> anyhow::Result<ExitCode> {
    let mut cmd = args.binary.command(cli);
    let name = cmd.get_name().to_owned();
    clap_complete::generate(args.shell, &mut cmd, name, &mut std::io::stdout());
    Ok(ExitCode::SUCCESS)
}

fn write_page(dir: &Path, cmd: clap::Command) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("{}.1", cmd.get_name()));
    let mut bytes = Vec::new();
    clap_mangen::Man::new(cmd).render(&mut bytes)?;
    std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// Prints torqueloop.1, or writes every page into `--out`.
pub fn man(args: &ManArgs, cli: clap::Command) -> anyhow::Result<ExitCode> {
    let Some(dir) = &args.out else {
        clap_mangen::Man::new(cli).render(&mut std::io::stdout())?;
        return Ok(ExitCode::SUCCESS);
    };
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let cli = cli.version(env!("CARGO_PKG_VERSION"));
    let mut pages = vec![write_page(dir, cli.clone())?];
    for sub in cli.get_subcommands().filter(|s| s.get_name() != "help") {
        // A subcommand's page is named and titled as its command line reads.
        let name = format!("{}-{}", cli.get_name(), sub.get_name());
        pages.push(write_page(dir, sub.clone().name(name))?);
    }
    for binary in [
        Binary::TorqueloopPlant,
        Binary::TorqueloopController,
        Binary::TorqueloopSupervisor,
    ] {
        pages.push(write_page(dir, binary.command(cli.clone()))?);
    }
    for p in pages {
        println!("{}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}
