//! `torqueloop-plant`: the board and arm emulation, and the loop's clock master.

use clap::Parser;
use torqueloop_plant::cli::PlantArgs;

torqueloop_rt::process_main!("torqueloop-plant", run, exit_code);

/// Ends the plant; exit [`torqueloop_plant::LOST_CONTROL_EXIT`] when the run ended without
/// control of the arm (at safe torque, 0.1 s or more without a valid command): a plant started
/// by hand fails closed as the launcher's run does.
fn run() -> anyhow::Result<std::process::ExitCode> {
    let args = PlantArgs::parse();
    let cfg = args.load()?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    let summary = torqueloop_plant::run(
        &cfg,
        &shutdown,
        args.wait_supervisor,
        args.out.as_deref(),
        args.record.as_deref(),
        &args.binding()?,
    )?;
    if summary.ended_in_control {
        return Ok(std::process::ExitCode::SUCCESS);
    }
    let cause = summary
        .uncontrolled
        .last()
        .map_or("no valid command".to_owned(), |u| u.cause.clone());
    torqueloop_rt::say!(
        "torqueloop-plant: the run lost control of the arm: it ended at safe torque after {} cycles without a valid command ({cause}); exit {}",
        summary.uncontrolled.last().map_or(0, |u| u.to_seq.saturating_sub(u.from_seq) + 1),
        torqueloop_plant::LOST_CONTROL_EXIT
    );
    Ok(std::process::ExitCode::from(
        torqueloop_plant::LOST_CONTROL_EXIT,
    ))
}
