//! `torqueloop-plant`: the board and arm emulation, and the loop's clock master.

use clap::Parser;
use torqueloop_plant::cli::PlantArgs;

torqueloop_rt::process_main!("torqueloop-plant", run);

fn run() -> anyhow::Result<()> {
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
