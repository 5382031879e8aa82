//! `torqueloop-plant`: the board and arm emulation, and the loop's clock master.

use clap::Parser;
use std::process::ExitCode;
use torqueloop_plant::cli::PlantArgs;

#[global_allocator]
static ALLOCATOR: torqueloop_rt::CountingAllocator = torqueloop_rt::CountingAllocator;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            torqueloop_rt::say!("torqueloop-plant: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<()> {
    // Run files (plant.json, CSV, the recording) are the owner's only, whatever the umask.
    torqueloop_rt::process::owner_only_files();
    let args = PlantArgs::parse();
    let cfg = args.load()?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    torqueloop_plant::run(
        &cfg,
        &shutdown,
        args.wait_supervisor,
        args.out.as_deref(),
        args.record.as_deref(),
        &args.binding()?,
    )?;
    Ok(())
}
